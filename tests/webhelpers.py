"""Fixtures and helpers for the web tests: the app on a temporary data dir, a real worker
process, a tiny API client (upload, wait, download) and the clips the tests upload.

The fixtures built on these (``app``, ``client``, ``api``, ``clips``) are in
``tests/webfixtures.py``, which test modules load with ``pytest_plugins``.
Clips are real files encoded by the bundled ffmpeg (``tests.media``), made once a session.
"""

from __future__ import annotations

import io
import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from werkzeug.datastructures import FileStorage, MultiDict
from werkzeug.test import encode_multipart

from lane.io.video import ffmpeg_exe
from tests.media import make_clip, make_road_clip, truncate_file

ROOT = Path(__file__).resolve().parent.parent
# Longest wait for a job or a process; generous because CI machines are shared.
WAIT_S = 90.0
POLL_S = 0.02
SEED = 1234
# Frames of the "long" clip: about two seconds of work, long enough to catch a job mid-run.
LONG_FRAMES = 400


# --- clips ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Clips:
    road: Path        # synthetic road, lanes the pipeline finds: 320x180, 25 fps
    road_frames: int
    curve: Path       # synthetic right curve (R 500 m), car 0.35 m right: 480x270, 150 frames
    small: Path       # testsrc, 160x120, 10 frames: the quickest valid video
    long: Path        # testsrc, 320x180, LONG_FRAMES frames: a job that runs for a few seconds
    jpeg: Path
    audio_only: Path
    random_bytes: Path
    truncated_index: Path     # MP4 cut before its index (moov at the end, lost)
    header_only: Path         # +faststart MP4 cut right after the index: no frame data


def _ffmpeg(*args: str) -> None:
    proc = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-y", "-v", "error", *args],
                          capture_output=True, timeout=60)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.decode(errors="replace")[-1000:])


def make_clips(folder: Path) -> Clips:
    folder.mkdir(parents=True, exist_ok=True)
    road_frames = 150
    road = make_road_clip(folder / "road.mp4", size=(320, 180), frames=road_frames, fps=25)
    curve = make_road_clip(folder / "curve.mp4", size=(480, 270), frames=road_frames, fps=25,
                           curvature_per_m=1 / 500, offset_m=0.35)
    small = make_clip(folder / "small.mp4", size=(160, 120), fps=10, frames=10)
    long = make_clip(folder / "long.mp4", size=(320, 180), fps=25, frames=LONG_FRAMES)
    jpeg = folder / "photo.jpg"
    _ffmpeg("-f", "lavfi", "-i", "testsrc=size=160x120", "-frames:v", "1", str(jpeg))
    audio = folder / "sound.m4a"
    _ffmpeg("-f", "lavfi", "-i", "sine=frequency=440:duration=1", "-c:a", "aac", str(audio))
    rnd = folder / "random.bin"
    rnd.write_bytes(random.Random(SEED).randbytes(64 * 1024))
    # moov at the end (ffmpeg's default): the first half holds frames but no index
    late_index = make_clip(folder / "late-index.mp4", size=(160, 120), fps=10, frames=30, faststart=False)
    truncated = truncate_file(late_index, folder / "truncated-index.mp4", 0.5)
    # +faststart: the index comes first; cut where the media data begins
    data = small.read_bytes()
    mdat = data.find(b"mdat")
    assert mdat > 0, "expected an mdat box in the faststart clip"
    header_only = folder / "header-only.mp4"
    header_only.write_bytes(data[: mdat + 4])
    return Clips(road=road, road_frames=road_frames, curve=curve, small=small, long=long, jpeg=jpeg, audio_only=audio,
                 random_bytes=rnd, truncated_index=truncated, header_only=header_only)


# --- app and client -------------------------------------------------------------------


def make_app(data_dir: Path, **config: Any):
    from app import create_app

    return create_app({"DATA_DIR": str(data_dir), "TESTING": True, **config})


@dataclass
class Api:
    """The handful of calls every test makes, over a Flask test client."""

    client: Any
    headers: dict[str, str] = field(default_factory=dict)

    def upload(self, path: Path | None = None, *, name: str | None = None, data: bytes | None = None,
               options: str | None = None, field_name: str = "video"):
        form: dict[str, Any] = {}
        if path is not None or data is not None:
            body = data if data is not None else Path(path).read_bytes()
            filename = name or (Path(path).name if path else "upload.mp4")
            form[field_name] = FileStorage(io.BytesIO(body), filename=filename,
                                           content_type="application/octet-stream")
        if options is not None:
            form["options"] = options
        # encoded in memory: the test client would spool a large body to a temporary file
        # and leave it open when the app refuses the request unread (413)
        boundary, body = encode_multipart(MultiDict(form))
        return self.client.post("/api/jobs", data=body, headers=self.headers,
                                content_type=f"multipart/form-data; boundary={boundary}")

    def job(self, job_id: str) -> dict[str, Any]:
        response = self.client.get(f"/api/jobs/{job_id}", headers=self.headers)
        assert response.status_code == 200, response.get_data(as_text=True)
        return response.get_json()

    def wait(self, job_id: str, *, until: tuple[str, ...] = ("done", "failed"),
             timeout_s: float = WAIT_S) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """Poll until the job reaches one of ``until``; return it and every state seen."""
        seen: list[dict[str, Any]] = []
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.job(job_id)
            if not seen or (job["status"], job["frames_done"]) != (seen[-1]["status"], seen[-1]["frames_done"]):
                seen.append(job)
            if job["status"] in until:
                return job, seen
            if time.monotonic() > deadline:
                raise AssertionError(f"job {job_id} still {job['status']} after {timeout_s} s: {seen[-3:]}")
            time.sleep(POLL_S)

    def get(self, url: str, **headers: str):
        """GET with the body read and the response closed (file responses hold the file open)."""
        response = self.client.get(url, headers={**self.headers, **headers})
        response.get_data()
        response.close()
        return response

    def wait_running(self, job_id: str, timeout_s: float = WAIT_S) -> dict[str, Any]:
        """Poll until the worker reported progress on the job (it is mid-run)."""
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.job(job_id)
            if job["status"] == "running" and job["frames_done"] > 0:
                return job
            if job["status"] in ("done", "failed") or time.monotonic() > deadline:
                raise AssertionError(f"job {job_id} was never seen mid-run: {job}")
            time.sleep(POLL_S)


# --- a real worker process ------------------------------------------------------------


def worker_env(**settings: Any) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("LANE_")}
    env.update({f"LANE_{k}": str(v) for k, v in settings.items()})
    env.setdefault("LANE_PROGRESS_INTERVAL_S", "0.1")  # several progress writes per test clip
    env["PYTHONUNBUFFERED"] = "1"
    return env


@contextmanager
def running_worker(data_dir: Path, log_path: Path, **settings: Any) -> Iterator[subprocess.Popen]:
    """Run ``python -m web.worker`` on ``data_dir`` until the block ends (then SIGTERM)."""
    from web.store import JobStore

    log = open(log_path, "ab")
    proc = subprocess.Popen([sys.executable, "-m", "web.worker", "--data-dir", str(data_dir)],
                            cwd=ROOT, env=worker_env(**settings), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        store = JobStore(Path(data_dir) / "jobs.sqlite3")
        deadline = time.monotonic() + WAIT_S
        while not store.live_workers(within_s=30):  # it has written its first heartbeat
            if proc.poll() is not None:
                raise AssertionError(f"worker exited with {proc.returncode}:\n{Path(log_path).read_text()[-3000:]}")
            if time.monotonic() > deadline:
                raise AssertionError("worker did not start")
            time.sleep(0.05)
        yield proc
    finally:
        stop_process(proc)
        log.close()


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout_s: float = 30) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # the process group we created for it
            proc.wait(timeout=10)
    return proc.returncode


def wait_for_app(port: int, proc: subprocess.Popen) -> dict:
    """Wait until ``python app.py`` answers /api/health with a live worker; return the health."""
    deadline = time.monotonic() + WAIT_S
    while True:
        if proc.poll() is not None:
            raise AssertionError(f"app.py exited with {proc.returncode}")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=2) as r:
                health = json.load(r)
            if health["workers"]["alive"]:
                return health
        except OSError:
            pass  # not listening yet
        if time.monotonic() > deadline:
            raise AssertionError("app.py did not become healthy")
        time.sleep(0.1)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def redis_url_or_skip() -> str:
    """Return the test Redis URL, or skip when no server answers there."""
    url = os.environ.get("LANE_TEST_REDIS", "redis://127.0.0.1:6379/0")
    try:
        import redis

        redis.Redis.from_url(url, socket_connect_timeout=1).ping()
    except Exception as exc:  # any failure means: no usable Redis here
        pytest.skip(f"Redis not reachable at {url} ({exc}); start redis-server to test the Redis queue")
    return url


def postgres_admin_url() -> str:
    """The PostgreSQL server the tests may create databases on (LANE_TEST_POSTGRES)."""
    return os.environ.get("LANE_TEST_POSTGRES", "postgresql://postgres@127.0.0.1:5432/postgres")


@contextmanager
def postgres_database() -> Iterator[str]:
    """Create a database of its own for this test run, yield its URL, drop it afterwards.

    Skips the test with a message when no PostgreSQL answers (or psycopg is missing).
    """
    admin = postgres_admin_url()
    try:
        import psycopg

        conn = psycopg.connect(admin, autocommit=True, connect_timeout=3)
    except Exception as exc:  # any failure means: no usable PostgreSQL here
        pytest.skip(f"PostgreSQL not reachable at {admin} ({exc}); start it or set LANE_TEST_POSTGRES")
    name = f"lane_test_{os.getpid()}_{random.Random().randrange(1 << 30):x}"
    with conn:
        conn.execute(f'CREATE DATABASE "{name}"')
        try:
            yield admin.rsplit("/", 1)[0] + f"/{name}"
        finally:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


# --- the many-machine mode: web app and workers as separate processes -------------------

# The worker token of the many-machine tests.
TOKEN = "worker-test-token"


@contextmanager
def web_app(data: Path, log: Path, **settings) -> Iterator[str]:
    port = free_port()
    with open(log, "ab") as out:
        proc = subprocess.Popen([sys.executable, "app.py", "--no-worker", "--port", str(port), "--data-dir", str(data)],
                                cwd=ROOT, env=worker_env(**settings), stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            url = f"http://127.0.0.1:{port}"
            deadline = time.monotonic() + WAIT_S
            while True:
                try:
                    urllib.request.urlopen(url + "/api/health", timeout=2).close()
                    break
                except OSError:
                    assert proc.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
                    time.sleep(0.1)
            yield url
        finally:
            stop_process(proc)


@contextmanager
def remote_worker(scratch: Path, log: Path, server_url: str, **settings) -> Iterator[subprocess.Popen]:
    with open(log, "ab") as out:
        proc = subprocess.Popen([sys.executable, "-m", "web.worker", "--data-dir", str(scratch)], cwd=ROOT,
                                env=worker_env(SERVER_URL=server_url, **settings), stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
        try:
            from web.store import JobStore

            store = JobStore(settings["DATABASE_URL"])
            deadline = time.monotonic() + WAIT_S
            while not any(w["pid"] == proc.pid for w in store.live_workers(within_s=30)):
                assert proc.poll() is None and time.monotonic() < deadline, log.read_text()[-3000:]
                time.sleep(0.05)
            store.close()
            yield proc
        finally:
            stop_process(proc)


def upload(url: str, path: Path, options: str | None = None) -> dict:
    form = {"video": FileStorage(io.BytesIO(path.read_bytes()), filename=path.name)}
    if options:
        form["options"] = options
    boundary, body = encode_multipart(MultiDict(form))
    req = urllib.request.Request(url + "/api/jobs", data=body, method="POST",
                                 headers={"Content-Type": f"multipart/form-data; boundary={boundary}"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.load(r)


def wait_done(url: str, job_id: str) -> dict:
    deadline = time.monotonic() + WAIT_S * 2
    while True:
        with urllib.request.urlopen(f"{url}/api/jobs/{job_id}", timeout=10) as r:
            job = json.load(r)
        if job["status"] in ("done", "failed"):
            return job
        assert time.monotonic() < deadline, job
        time.sleep(0.05)
