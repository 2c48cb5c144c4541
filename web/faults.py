"""Faults as values: telling a full disk from a bug, and what the user is told about each.

Flask-free: the web process (``web.errors``) and the job code (``web.tasks``) both use it.
A full disk is reported as such ("disk full", 507 for an upload); any other unexpected
exception reaches the user only as "internal error, reference <id>", the same id logged
with the traceback.
"""

from __future__ import annotations

import errno
import logging
import os
import secrets
import sqlite3
import time
from pathlib import Path
from typing import Any

log = logging.getLogger("lane.web")

DISK_FULL_MESSAGE = "the server's disk is full; nothing was kept, try again later"
_DISK_FULL_ERRNOS = {errno.ENOSPC, errno.EDQUOT}
_DISK_FULL_TEXT = ("No space left on device", "database or disk is full", "Disk quota exceeded")


def is_disk_full(exc: BaseException | None) -> bool:
    """Tell whether ``exc`` (or an exception it was raised from) means the disk is full.

    Covers ``OSError`` ENOSPC/EDQUOT, SQLite's "database or disk is full" and errors that
    only carry the text (ffmpeg's stderr in an ``EncoderError``).
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, OSError) and exc.errno in _DISK_FULL_ERRNOS:
            return True
        if isinstance(exc, (OSError, sqlite3.Error, RuntimeError, ValueError)) and \
                any(t in str(exc) for t in _DISK_FULL_TEXT):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def internal_error_message(exc: BaseException, where: str, logger: logging.Logger = log) -> str:
    """Log ``exc`` with its traceback under a fresh reference; return the user's message."""
    reference = secrets.token_hex(4)
    logger.error("internal error, reference %s (%s)", reference, where, exc_info=exc)
    return f"internal error, reference {reference}"


JOB_DISK_FULL_MESSAGE = "disk full: the server ran out of disk space while processing this video; try again later"

# A file of this size is kept in the data dir and given up when the disk is full, so the
# few small database writes that record a failure always find room (then made again).
RESERVE_NAME = "reserve.bin"
RESERVE_BYTES = 4 << 20


def ensure_reserve(data_dir: str | Path) -> bool:
    """Create the data dir's reserve when it is missing and the disk has room for it twice."""
    path = Path(data_dir) / RESERVE_NAME
    if path.exists():
        return True
    try:
        stat = os.statvfs(data_dir)
        if stat.f_bavail * stat.f_frsize < 2 * RESERVE_BYTES:
            return False
        fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o600)
        try:
            os.posix_fallocate(fd, 0, RESERVE_BYTES)  # real blocks, not a sparse file
        finally:
            os.close(fd)
        return True
    except OSError:
        Path(path).unlink(missing_ok=True)
        return False


def release_reserve(data_dir: str | Path) -> bool:
    """Give the reserve's space back to the disk; True when there was one."""
    path = Path(data_dir) / RESERVE_NAME
    try:
        path.unlink()
    except FileNotFoundError:
        return False
    log.warning("disk full: released the %d-byte reserve in %s to record a failure", RESERVE_BYTES, data_dir)
    return True

# How long recording a job's failure is retried (disk full, database busy), s.
FAIL_WRITE_S = 10.0


def record_failure(store: Any, job_id: str, lease: str, message: str, *, data_dir: str | Path | None = None) -> bool:
    """Mark the run failed (``store.fail``), retrying a write that fails (a full disk, a busy database).

    The write is one small UPDATE, tried for about ``FAIL_WRITE_S`` so a job never stays
    ``running`` because recording its failure failed once. On a full disk the data dir's
    reserve is given up first to make room.
    """
    delay, deadline = 0.05, time.monotonic() + FAIL_WRITE_S
    while True:
        try:
            return store.fail(job_id, lease, message)
        except Exception as exc:
            if data_dir is not None and is_disk_full(exc) and release_reserve(data_dir):
                continue
            if time.monotonic() >= deadline:
                log.exception("job %s: could not record its failure; the lease will retry it", job_id)
                return False
            time.sleep(delay)
            delay = min(delay * 2, 1.0)
