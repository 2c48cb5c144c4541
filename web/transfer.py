"""How a worker gets a job's files and gives results back: shared disk or HTTP.

``job_files(settings)`` picks one. Both offer the same three steps around a run:
``workspace(job_id)`` (a local folder to work in), ``fetch(job_id, name, folder)`` (a
job file as a local path) and ``publish(job_id, name, folder)`` (a result handed to the
web app), plus ``discard`` for intermediates.

``SharedDisk``
    The embedded default: the worker sees the web app's data dir and works inside the
    job's folder, as it always did; fetch and publish move nothing.
``HttpFiles``
    A worker on another machine (``SERVER_URL`` + ``WORKER_TOKEN``): its workspace is a
    fresh folder under its own ``<data dir>/scratch``, removed when the run ends whatever
    happened. Downloads and uploads are streamed in blocks (never whole in memory),
    checked by SHA-256 on both sides, and resumed from the last byte received after a
    dropped connection (``Range`` downloads, offset uploads), up to ``ATTEMPTS`` tries.
"""

from __future__ import annotations

import hashlib
import json
import logging
import secrets
import shutil
import time
import urllib.error
import urllib.request
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import quote

from .jobs import JobFolder
from .settings import data_paths
from .storage import BLOCK, sha256_file

log = logging.getLogger("lane.worker")

# Tries of one transfer before the run fails (a connection that keeps dropping).
ATTEMPTS = 6
# Pause before retry n: BACKOFF_S * 2**n, s.
BACKOFF_S = 0.25
# Upload part size: one PUT, resumable at its boundaries (and inside one via the offset).
PART_BYTES = 16 << 20
TIMEOUT_S = 60.0
SHA_HEADER = "X-Lane-Sha256"


class TransferError(RuntimeError):
    """A file could not be moved after every retry (or its checksum never matched)."""


class JobFiles(Protocol):
    def workspace(self, job_id: str) -> Any: ...

    def fetch(self, job_id: str, name: str, folder: Path) -> Path | None: ...

    def publish(self, job_id: str, name: str, folder: Path) -> None: ...

    def discard(self, job_id: str, name: str) -> None: ...


class SharedDisk:
    """Work inside ``<data>/jobs/<id>/`` (the web app's own folder)."""

    remote = False

    def __init__(self, jobs_dir: Path):
        self.jobs_dir = Path(jobs_dir)

    @contextmanager
    def workspace(self, job_id: str) -> Iterator[Path]:
        yield JobFolder.of(self.jobs_dir, job_id).root

    def fetch(self, job_id: str, name: str, folder: Path) -> Path | None:
        path = folder / name
        return path if path.is_file() else None

    def publish(self, job_id: str, name: str, folder: Path) -> None:
        pass  # written in place

    def discard(self, job_id: str, name: str) -> None:
        (JobFolder.of(self.jobs_dir, job_id).root / name).unlink(missing_ok=True)


class HttpFiles:
    """Files over the web app's ``/internal`` API, a scratch folder of our own meanwhile."""

    remote = True

    def __init__(self, server_url: str, token: str, scratch: Path):
        self.base = server_url.rstrip("/") + "/internal/jobs"
        self.token = token
        self.scratch = Path(scratch)

    @contextmanager
    def workspace(self, job_id: str) -> Iterator[Path]:
        folder = self.scratch / f"{job_id}-{secrets.token_hex(4)}"
        folder.mkdir(parents=True)
        try:
            yield folder
        finally:
            shutil.rmtree(folder, ignore_errors=True)

    def _url(self, job_id: str, kind: str, name: str, tail: str = "") -> str:
        return f"{self.base}/{quote(job_id, safe='')}/{kind}/{quote(name, safe='')}{tail}"

    def _open(self, method: str, url: str, *, data=None, headers: Mapping[str, str] | None = None):
        req = urllib.request.Request(url, data=data, method=method,
                                     headers={"Authorization": f"Bearer {self.token}", **(headers or {})})
        return urllib.request.urlopen(req, timeout=TIMEOUT_S)

    def _retry(self, what: str, step) -> Any:
        """Run ``step()`` until it returns; a dropped connection or a 5xx is tried again."""
        for attempt in range(ATTEMPTS):
            try:
                return step()
            except urllib.error.HTTPError as exc:
                body = exc.read()[:300]
                # 409 bad_offset: a part went missing, resume from the web app's offset; any
                # other 4xx (job deleted, not running, bad token) will not get better by trying
                if exc.code < 500 and not (exc.code == 409 and b"bad_offset" in body):
                    raise TransferError(f"{what}: HTTP {exc.code} {body[:200]!r}") from exc
                error: Exception = exc
            except (OSError, ValueError) as exc:  # reset, timeout, short read, checksum mismatch
                error = exc
            log.warning("%s: %s (try %d of %d)", what, error, attempt + 1, ATTEMPTS)
            time.sleep(BACKOFF_S * 2 ** attempt)
        raise TransferError(f"{what}: gave up after {ATTEMPTS} tries: {error}")

    def fetch(self, job_id: str, name: str, folder: Path) -> Path | None:
        """Download a job file into ``folder``; None when the job has no such file."""
        dst = folder / name
        url = self._url(job_id, "files", name)
        dst.unlink(missing_ok=True)
        try:
            self._retry(f"download {name}", lambda: self._download(url, dst))
        except TransferError as exc:
            if "HTTP 404" in str(exc) and "file_not_found" in str(exc):
                return None
            raise
        return dst

    def _download(self, url: str, dst: Path) -> None:
        have = dst.stat().st_size if dst.exists() else 0
        headers = {"Range": f"bytes={have}-"} if have else {}
        try:
            response = self._open("GET", url, headers=headers)
        except urllib.error.HTTPError as exc:
            if exc.code != 416:  # 416: we already hold every byte
                raise
            response = None
        expected = None
        if response is not None:
            with response:
                expected = response.headers.get(SHA_HEADER)
                resumed = response.status == 206
                length = int(response.headers.get("Content-Length", -1))
                got = 0
                with open(dst, "ab" if resumed else "wb") as out:
                    while block := response.read(BLOCK):
                        out.write(block)
                        got += len(block)
                if 0 <= length != got:
                    raise ConnectionError(f"connection dropped after {got} of {length} bytes")
        if expected is None:
            expected = self._open("HEAD", url).headers.get(SHA_HEADER)
        actual = sha256_file(dst)
        if actual != expected:
            dst.unlink(missing_ok=True)
            raise ValueError(f"checksum mismatch ({actual[:12]} != {str(expected)[:12]}); downloading again")

    def publish(self, job_id: str, name: str, folder: Path) -> None:
        """Upload ``folder/name`` as the job's ``name``: parts, resumed at the offset the web app has."""
        src = folder / name
        size, digest = src.stat().st_size, sha256_file(src)
        state = {"fresh": True}

        def send() -> None:
            offset = 0 if state["fresh"] else self._offset(job_id, name)
            state["fresh"] = False
            while True:
                part = min(PART_BYTES, size - offset)
                if part <= 0 and offset > 0:
                    break
                with self._open("PUT", self._url(job_id, "uploads", name, f"?offset={offset}"),
                                data=_read_part(src, offset, part),
                                headers={"Content-Length": str(part),
                                         "Content-Type": "application/octet-stream"}) as r:
                    offset = json.load(r)["offset"]
                if part == 0:
                    break
            body = json.dumps({"size": size, "sha256": digest}).encode()
            try:
                self._open("POST", self._url(job_id, "uploads", name, "/commit"), data=body,
                           headers={"Content-Type": "application/json"}).close()
            except urllib.error.HTTPError as exc:
                if exc.code == 422:  # corrupted on the way: the web app dropped it, send it all again
                    state["fresh"] = True
                    raise ValueError(f"checksum mismatch at the web app: {exc.read()[:200]!r}") from exc
                raise

        self._retry(f"upload {name}", send)

    def _offset(self, job_id: str, name: str) -> int:
        with self._open("GET", self._url(job_id, "uploads", name)) as r:
            return int(json.load(r)["offset"])

    def discard(self, job_id: str, name: str) -> None:
        self._retry(f"delete {name}", lambda: self._open("DELETE", self._url(job_id, "files", name)).close())


def _read_part(path: Path, offset: int, length: int) -> Iterator[bytes]:
    with open(path, "rb") as f:
        f.seek(offset)
        left = length
        while left > 0:
            block = f.read(min(BLOCK, left))
            if not block:
                break
            left -= len(block)
            yield block


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def job_files(settings: Mapping[str, Any]) -> SharedDisk | HttpFiles:
    """``HttpFiles`` when ``SERVER_URL`` is set (then ``WORKER_TOKEN`` is required), else ``SharedDisk``."""
    paths = data_paths(settings)
    if not settings.get("SERVER_URL"):
        return SharedDisk(paths["jobs"])
    if not settings.get("WORKER_TOKEN"):
        raise ValueError("SERVER_URL is set but WORKER_TOKEN is not: the web app needs it from workers")
    return HttpFiles(settings["SERVER_URL"], settings["WORKER_TOKEN"], paths["root"] / "scratch")
