"""Process lifetime: children that die with their parent, one consumer per data dir, lease owners.

Parent death
    Every process ``python app.py`` starts gets ``PR_SET_PDEATHSIG`` (Linux): when the app
    dies, by any signal including SIGKILL, the kernel sends its worker SIGTERM, which hands
    the running jobs back to the queue. Elsewhere this is a no-op and a worker outliving its
    app is stopped by the data-dir lock of the next start instead of double-consuming.

One consumer per data dir
    With the embedded (SQLite) queue, ``python app.py`` holds an exclusive ``flock`` on
    ``<data>/worker.lock``: it takes it before it starts its worker and hands the open file
    to the worker, so the lock outlives the app exactly as long as the worker does. A second
    app, or a standalone ``python -m web.worker``, on the same data dir waits a few seconds
    (a killed predecessor's worker is finishing its hand-back) and then refuses with a
    message naming the holder. Standalone workers take the lock shared: several of them may
    consume one data dir on purpose, but never beside an app's workers. A Redis queue is
    meant for many workers: no lock.

Lease owners
    A job's lease token starts with ``<host>:<consumer pid>:<job process pid>:``, so the
    supervisor that sees its worker exit, and the consumer that sees one of its job processes
    die, hand the running jobs back at once (``JobStore.requeue_owned``) instead of waiting
    for the lease to go stale (still the fallback for workers on other machines).
"""

from __future__ import annotations

import fcntl
import os
import signal
import socket
import sqlite3
import time
from collections.abc import Callable
from pathlib import Path

LOCK_NAME = "worker.lock"
# How long a new consumer waits for the lock of a data dir before refusing, s: long enough
# for the worker of a killed app to hand its jobs back and exit.
LOCK_WAIT_S = 15.0
_PR_SET_PDEATHSIG = 1
# Exit status of a worker that found its data dir taken (the supervisor does not restart it).
EXIT_LOCKED = 3


class DataDirBusy(RuntimeError):
    """Another consumer holds this data dir's lock (the message names it)."""


def set_parent_death_signal(sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies; False where unsupported."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def die_with(parent_pid: int, sig: int = signal.SIGTERM) -> Callable[[], None]:
    """Return a ``preexec_fn`` making the child get ``sig`` when ``parent_pid`` dies.

    A parent that died between ``fork`` and the ``prctl`` call is caught by comparing
    ``getppid``: the child then exits at once instead of running orphaned.
    """
    def preexec() -> None:
        set_parent_death_signal(sig)
        if os.getppid() != parent_pid:
            os._exit(1)
    return preexec


def lease_owner(consumer_pid: int | None = None) -> str:
    """Return the lease prefix of jobs run under the consumer ``consumer_pid`` on this host."""
    return f"{socket.gethostname()}:{os.getppid() if consumer_pid is None else consumer_pid}:"


class DataDirLock:
    """The exclusive lock of one data dir's consumer (``flock`` on ``<data>/worker.lock``)."""

    def __init__(self, fd: int, path: Path):
        self.fd, self.path = fd, path

    @classmethod
    def acquire(cls, data_dir: str | Path, *, wait_s: float = LOCK_WAIT_S, what: str = "worker",
                shared: bool = False) -> DataDirLock:
        """Take the lock: exclusive for an app's worker set, ``shared`` for a standalone worker.

        Standalone workers may share a data dir with each other (the operator scales on
        purpose), never with an app's workers, and an app never with anyone.
        """
        path = Path(data_dir) / LOCK_NAME
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    holder = _read_holder(fd)
                    os.close(fd)
                    raise DataDirBusy(
                        f"another worker already consumes the queue of {data_dir} ({holder}); "
                        f"stop it first, or give this {what} another --data-dir "
                        "(a Redis queue, --queue redis://..., allows many workers)") from None
                time.sleep(0.1)
        lock = cls(fd, path)
        lock.note_holder(os.getpid(), "standalone worker" if shared else what)
        return lock

    @classmethod
    def inherited(cls, fd: int, data_dir: str | Path) -> DataDirLock:
        """Adopt the lock a parent handed over (its file descriptor); checks that it is held."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # same open file: succeeds only if ours
        except OSError as exc:
            raise DataDirBusy(f"the lock handed over for {data_dir} is not held ({exc})") from exc
        return cls(fd, Path(data_dir) / LOCK_NAME)

    def note_holder(self, pid: int, what: str = "worker") -> None:
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, f"{what} pid {pid} on {socket.gethostname()}\n".encode(), 0)

    def release(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    return text or "pid unknown"


def hold_sqlite_open(path: str | Path) -> sqlite3.Connection | None:
    """Open ``path`` for the life of this process so its WAL files are never deleted.

    SQLite removes ``-wal`` and ``-shm`` when its last connection closes, and a later
    reader must create them again: on a full disk that fails ("disk I/O error") and even
    listing jobs breaks. One idle connection per web process keeps them; the WAL keeps its
    size, so the small writes that record a failure reuse its space. None for no file.
    """
    if not Path(path).is_file():
        return None
    db = sqlite3.connect(path, timeout=15, isolation_level=None, check_same_thread=False)
    db.execute("SELECT 1 FROM sqlite_master LIMIT 1").fetchall()  # attaches to the WAL
    return db
