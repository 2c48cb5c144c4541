"""Where the web app keeps a job's files, behind one small interface.

``Storage`` is everything ``web.internal`` (the worker file transfer) needs: read a file
with its SHA-256, and write one by resumable appends that only become visible once the
whole file's checksum matched. ``LocalStorage`` keeps them in ``<data>/jobs/<id>/``.

An S3-compatible object store fits the same interface (docs/deployment.md): ``checksum``
from the object's stored ``x-amz-checksum-sha256``, reads as a presigned GET the worker
follows, ``append``/``commit`` as a multipart upload (one part an append, ``commit`` =
CompleteMultipartUpload after comparing the checksum).
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Protocol

# File names a worker may ask for: letters, digits, dot, dash, underscore; never a path.
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,80}$")
# Job ids (``secrets.token_urlsafe``) may start with "-" or "_"; they never hold a dot.
JOB = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
BLOCK = 1 << 20


class ChecksumMismatch(ValueError):
    """The bytes received are not the file the worker meant to send."""


class Storage(Protocol):
    def path(self, job_id: str, name: str) -> Path | None: ...

    def checksum(self, job_id: str, name: str) -> str: ...

    def partial_size(self, job_id: str, name: str) -> int: ...

    def append(self, job_id: str, name: str, offset: int, chunks: Iterable[bytes]) -> int: ...

    def commit(self, job_id: str, name: str, *, size: int, sha256: str) -> None: ...

    def remove(self, job_id: str, name: str) -> None: ...


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(BLOCK):
            digest.update(block)
    return digest.hexdigest()


class LocalStorage:
    """Job files on the web app's disk: ``<jobs dir>/<job id>/<name>``.

    A checksum is computed once per file version and cached beside it
    (``.<name>.sha256``, keyed by size and mtime); uploads grow ``.<name>.upload``.
    """

    def __init__(self, jobs_dir: str | os.PathLike):
        self.jobs_dir = Path(jobs_dir)

    def _file(self, job_id: str, name: str) -> Path:
        if not NAME.match(name) or not JOB.match(job_id):
            raise ValueError(f"bad file name {job_id!r}/{name!r}")
        return self.jobs_dir / job_id / name

    def path(self, job_id: str, name: str) -> Path | None:
        """The file to send, or None when the job has no such file."""
        file = self._file(job_id, name)
        return file if file.is_file() else None

    def checksum(self, job_id: str, name: str) -> str:
        file = self._file(job_id, name)
        stat = file.stat()
        key = f"{stat.st_size}:{stat.st_mtime_ns}"
        cache = file.with_name(f".{name}.sha256")
        try:
            cached_key, digest = cache.read_text().split()
            if cached_key == key:
                return digest
        except (OSError, ValueError):
            pass  # no cache yet, or a stale or damaged one
        digest = sha256_file(file)
        cache.write_text(f"{key} {digest}\n")
        return digest

    def _partial(self, job_id: str, name: str) -> Path:
        file = self._file(job_id, name)
        return file.with_name(f".{name}.upload")

    def partial_size(self, job_id: str, name: str) -> int:
        partial = self._partial(job_id, name)
        return partial.stat().st_size if partial.is_file() else 0

    def append(self, job_id: str, name: str, offset: int, chunks: Iterable[bytes]) -> int:
        """Write ``chunks`` at ``offset`` of the upload (0 starts it afresh); return its new size.

        Raises ``ValueError`` when ``offset`` is not the size received so far (the caller
        asks for that size and resumes from it).
        """
        partial = self._partial(job_id, name)
        if not partial.parent.is_dir():
            raise FileNotFoundError(f"job {job_id} has no folder")
        if offset != 0 and offset != self.partial_size(job_id, name):
            raise ValueError("offset")
        with open(partial, "wb" if offset == 0 else "ab") as out:
            for chunk in chunks:
                out.write(chunk)
        return partial.stat().st_size

    def commit(self, job_id: str, name: str, *, size: int, sha256: str) -> None:
        """Make the upload the file ``name`` if its size and SHA-256 match (else discard it)."""
        partial = self._partial(job_id, name)
        if not partial.is_file():
            raise ChecksumMismatch(f"nothing was uploaded as {name}")
        got_size, got = partial.stat().st_size, sha256_file(partial)
        if got_size != size or got != sha256.lower():
            partial.unlink(missing_ok=True)
            raise ChecksumMismatch(f"{name}: received {got_size} bytes with SHA-256 {got[:12]}..., "
                                   f"expected {size} bytes with {sha256[:12]}...")
        final = self._file(job_id, name)
        os.replace(partial, final)
        stat = final.stat()  # the checksum is known: cache it for the downloads to come
        final.with_name(f".{name}.sha256").write_text(f"{stat.st_size}:{stat.st_mtime_ns} {got}\n")

    def remove(self, job_id: str, name: str) -> None:
        file = self._file(job_id, name)
        for path in (file, file.with_name(f".{name}.sha256"), file.with_name(f".{name}.upload")):
            path.unlink(missing_ok=True)
