"""Helpers of the fault tests: ``python app.py`` as a real process, a raw HTTP uploader that
streams a body the way curl does (stops when an early answer arrives), and a disk watcher.
"""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from tests.webhelpers import ROOT, WAIT_S, free_port, stop_process, wait_for_app, worker_env


@dataclass
class RunningApp:
    proc: subprocess.Popen
    port: int
    data: Path
    log: Path
    systmp: Path  # the app's TMPDIR: nothing of ours may land there

    def temp_files(self) -> list[str]:
        return [str(p) for p in self.systmp.rglob("*")]

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def output(self) -> str:
        return self.log.read_text(errors="replace")


@contextmanager
def running_app(tmp_path: Path, *args: str, env: dict[str, str] | None = None, wait_worker: bool = True,
                name: str = "app", data: Path | None = None, **settings) -> Iterator[RunningApp]:
    """Run ``python app.py`` on a free port and ``tmp_path/data``; SIGTERM it afterwards.

    Its ``TMPDIR`` is a folder of its own (``RunningApp.systmp``) unless ``env`` names one.
    """
    port = free_port()
    data = data or tmp_path / "data"
    log_path = tmp_path / f"{name}.log"
    log = open(log_path, "ab")
    systmp = tmp_path / f"systmp-{name}"
    systmp.mkdir(exist_ok=True)
    full_env = {**worker_env(**settings), "TMPDIR": str(systmp), **(env or {})}
    proc = subprocess.Popen([sys.executable, "app.py", "--port", str(port), "--data-dir", str(data), *args],
                            cwd=ROOT, env=full_env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        if wait_worker:
            wait_for_app(port, proc)
        else:
            _wait_listening(port, proc)
        yield RunningApp(proc, port, data, log_path, Path(full_env["TMPDIR"]))
    finally:
        stop_process(proc)
        log.close()


def _wait_listening(port: int, proc: subprocess.Popen) -> None:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"app.py exited with {proc.returncode}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.05)
    raise AssertionError("app.py did not listen")


@dataclass
class RawAnswer:
    status: int
    headers: dict[str, str]
    body: bytes
    sent: int  # body bytes the client managed to send before it stopped


def _parse(raw: bytes) -> tuple[int, dict[str, str], bytes]:
    head, _, body = raw.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1]) if lines and len(lines[0].split()) > 1 else 0
    headers = {}
    for line in lines[1:]:
        key, _, value = line.partition(":")
        headers[key.strip().lower()] = value.strip()
    return status, headers, body


def raw_post(port: int, path: str, *, size: int = 0, body: bytes | None = None,
             headers: dict[str, str] | None = None, chunked: bool = False,
             pace_s: float = 0.0, timeout_s: float = 60.0, chunk: int = 64 << 10,
             content_type: str = "multipart/form-data; boundary=XyZ") -> RawAnswer:
    """POST ``body`` (or ``size`` zero bytes), stopping as soon as the server answers; return the answer."""
    if body is not None:
        size = len(body)
    hdrs = {"Host": "t", "Content-Type": content_type, **(headers or {})}
    if chunked:
        hdrs["Transfer-Encoding"] = "chunked"
    else:
        hdrs["Content-Length"] = str(size)
    head = f"POST {path} HTTP/1.1\r\n" + "".join(f"{k}: {v}\r\n" for k, v in hdrs.items()) + "\r\n"
    piece = b"\0" * chunk
    sent, raw = 0, b""
    deadline = time.monotonic() + timeout_s
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as conn:
        conn.sendall(head.encode("latin-1"))
        answered = False
        while time.monotonic() < deadline:
            readable, writable, _ = select.select([conn], [conn] if sent < size else [], [], 1.0)
            if readable:
                try:
                    data = conn.recv(65536)
                except OSError:
                    break  # reset after the answer: keep what was read
                if not data:
                    break
                raw += data
                answered = True
                continue
            if answered and not readable:
                break
            if writable:
                n = min(chunk, size - sent)
                out = piece[:n] if body is None else body[sent:sent + n]
                if chunked:
                    out = f"{n:x}\r\n".encode() + out + b"\r\n" + (b"0\r\n\r\n" if sent + n >= size else b"")
                try:
                    conn.sendall(out)
                except OSError:
                    break  # the server closed: read what it said
                sent += n
                if pace_s:
                    time.sleep(pace_s)
        conn.settimeout(2)
        try:
            while data := conn.recv(65536):
                raw += data
        except OSError:
            pass
    status, headers_out, body = _parse(raw)
    return RawAnswer(status, headers_out, body, sent)


def json_error(answer: RawAnswer) -> dict:
    return json.loads(answer.body)["error"]


def disk_bytes(*folders: Path) -> int:
    """Bytes of disk used by the files under ``folders`` (allocated blocks)."""
    total = 0
    for folder in folders:
        for root, _, files in os.walk(folder):
            for name in files:
                try:
                    total += os.lstat(os.path.join(root, name)).st_blocks * 512
                except OSError:
                    pass  # removed while walking
    return total


class DiskWatch:
    """Sample the disk used under some folders in a thread; ``peak`` is the most seen above the start."""

    def __init__(self, *folders: Path, every_s: float = 0.01):
        self.folders, self.every_s = folders, every_s
        self.base = disk_bytes(*folders)
        self.peak = 0
        self.files_seen: set[str] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, disk_bytes(*self.folders) - self.base)
            for folder in self.folders:
                for root, _, files in os.walk(folder):
                    self.files_seen.update(os.path.join(root, f) for f in files)
            self._stop.wait(self.every_s)

    def __enter__(self) -> DiskWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
