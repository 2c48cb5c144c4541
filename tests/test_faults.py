"""The fault suite: real ``python app.py`` processes killed, restarted and doubled.

Each test asserts that nothing is lost (every job ends done), nothing is stuck (no job
left running, no process left behind) and that a data dir has one consumer at a time.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import psutil
import pytest

from tests.faulthelpers import running_app
from tests.webhelpers import ROOT, WAIT_S, Api, free_port, make_app, worker_env
from web.store import JobStore

pytest_plugins = ("tests.webfixtures",)

# The bounds: workers gone after their app died, and a killed worker's job running again.
ORPHAN_GONE_S = 5.0
REQUEUE_S = 10.0
# "a Redis outage gives 503 within a few seconds": a bound that catches a hang, not a speed
REDIS_ANSWER_S = 10.0


def processes_using(marker: str) -> list[psutil.Process]:
    found = []
    for proc in psutil.process_iter(["cmdline", "status"]):
        try:
            if any(marker in part for part in proc.info["cmdline"] or []) and \
                    proc.info["status"] != psutil.STATUS_ZOMBIE:
                found.append(proc)
        except psutil.Error:
            pass
    return found


def wait_gone(marker: str, timeout_s: float) -> float | None:
    """Seconds until no process mentions ``marker``; None if some still do after ``timeout_s``."""
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        if not processes_using(marker):
            return time.monotonic() - start
        time.sleep(0.05)
    return None


def http_json(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=10) as r:
        return json.load(r)


def worker_of(app_pid: int) -> psutil.Process:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        for child in psutil.Process(app_pid).children():
            if "web.worker" in " ".join(child.cmdline()):
                return child
        time.sleep(0.05)
    raise AssertionError("app.py has no worker process")


def wait_status(store: JobStore, job_id: str, pred, timeout_s: float = WAIT_S):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = store.get(job_id)
        if job is not None and pred(job):
            return job
        time.sleep(0.02)
    raise AssertionError(f"job {job_id}: condition not met, last {store.get(job_id)}")


def upload_direct(data: Path, clip: Path, n: int = 1) -> list[str]:
    """Create jobs through the app object on the same data dir (as a web process would)."""
    api = Api(make_app(data).test_client())
    return [api.upload(clip).get_json()["id"] for _ in range(n)]


@pytest.mark.slow
def test_sigkill_of_the_apps_group_leaves_no_worker_and_loses_no_job(tmp_path, clips):
    data = tmp_path / "data"
    with running_app(tmp_path, data=data) as app:
        store = JobStore(data / "jobs.sqlite3")
        (job_id,) = upload_direct(data, clips.long)
        wait_status(store, job_id, lambda j: j.status == "running" and j.frames_done > 0)
        os.killpg(app.proc.pid, signal.SIGKILL)  # the app's own group: the worker has its own session
        app.proc.wait(timeout=10)
        gone = wait_gone(str(data), ORPHAN_GONE_S)
        print(f"\nworker and its children gone {gone:.2f} s after SIGKILL of the app" if gone else "")
        assert gone is not None, f"still running: {[p.info['cmdline'] for p in processes_using(str(data))]}"
    assert store.get(job_id).status in ("queued", "running")
    with running_app(tmp_path, data=data, name="app2") as app2:
        final = wait_status(store, job_id, lambda j: j.status in ("done", "failed"))
        assert final.status == "done", final.error
        assert http_json(app2.url("/api/health"))["workers"]["count"] == 1
        assert app.temp_files() == [] and app2.temp_files() == []
    assert not [p for p in (data / "jobs" / job_id).iterdir() if ".part" in p.name]


@pytest.mark.slow
def test_a_second_consumer_on_the_same_data_dir_refuses_to_start(tmp_path):
    with running_app(tmp_path) as app:
        second = subprocess.run([sys.executable, "app.py", "--port", "0", "--data-dir", str(app.data)],
                                cwd=ROOT, env=worker_env(), capture_output=True, text=True, timeout=120)
        worker = subprocess.run([sys.executable, "-m", "web.worker", "--data-dir", str(app.data)],
                                cwd=ROOT, env=worker_env(), capture_output=True, text=True, timeout=120)
        assert second.returncode == 2 and "another worker already consumes the queue" in second.stderr
        assert worker.returncode != 0 and "another worker already consumes the queue" in worker.stderr
        assert "serving on" not in second.stdout
        assert http_json(app.url("/api/health"))["workers"]["count"] == 1


@pytest.mark.slow
def test_a_killed_workers_job_runs_again_within_seconds_from_a_clean_folder(tmp_path, clips):
    data = tmp_path / "data"
    with running_app(tmp_path, data=data) as app:
        store = JobStore(data / "jobs.sqlite3")
        (job_id,) = upload_direct(data, clips.long)
        first = wait_status(store, job_id, lambda j: j.status == "running" and j.frames_done > 0)
        folder = data / "jobs" / job_id
        parts = {p.name for p in folder.iterdir() if ".part" in p.name}
        assert parts, "expected the running attempt's .part files"
        worker_of(app.proc.pid).kill()
        killed = time.monotonic()
        again = wait_status(store, job_id, lambda j: j.status in ("running", "done", "failed")
                            and j.attempts == 2, timeout_s=30)
        took = time.monotonic() - killed
        # once the retry is under way (it clears the folder before its first frame)
        wait_status(store, job_id, lambda j: j.frames_done > 0 or j.status in ("done", "failed"))
        print(f"\nkilled worker's job running again after {took:.2f} s")
        assert again.status != "failed", again.error
        assert took <= REQUEUE_S
        left = {p.name for p in folder.iterdir()} & parts
        assert not left, f"files of the killed attempt are still there: {left}"
        final = wait_status(store, job_id, lambda j: j.status in ("done", "failed"))
        assert final.status == "done" and final.attempts == 2 and first.started_at != final.started_at
        assert not [p for p in folder.iterdir() if ".part" in p.name]
        assert "its worker died; queued again" in app.output()
        assert app.temp_files() == []


@pytest.mark.slow
def test_sigterm_with_queued_jobs_loses_none(tmp_path, clips):
    data = tmp_path / "data"
    with running_app(tmp_path, data=data) as app:
        store = JobStore(data / "jobs.sqlite3")
        ids = upload_direct(data, clips.long, n=3)
        wait_status(store, ids[0], lambda j: j.status == "running" and j.frames_done > 0)
        app.proc.send_signal(signal.SIGTERM)
        assert app.proc.wait(timeout=45) == 0
    assert wait_gone(str(data), ORPHAN_GONE_S) is not None
    assert {store.get(i).status for i in ids} == {"queued"}  # the running one was handed back
    with running_app(tmp_path, data=data, name="app2"):
        for job_id in ids:
            final = wait_status(store, job_id, lambda j: j.status in ("done", "failed"))
            assert final.status == "done" and final.attempts == 1, final


class OwnRedis:
    """A redis-server of this test's own on a spare port (the machine's is never touched)."""

    def __init__(self, folder: Path):
        self.exe = shutil.which("redis-server")
        if self.exe is None:
            pytest.skip("redis-server is not installed: the Redis outage test needs one of its own")
        self.folder, self.port = folder, free_port()
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        import redis

        self.proc = subprocess.Popen([self.exe, "--port", str(self.port), "--bind", "127.0.0.1", "--save", "",
                                      "--appendonly", "no", "--dir", str(self.folder)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 20
        while True:
            try:
                with redis.Redis.from_url(self.url, socket_connect_timeout=1) as client:
                    client.ping()
                return
            except redis.RedisError:
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise AssertionError("our redis-server did not start") from None
                time.sleep(0.05)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=20)


@pytest.fixture
def own_redis(tmp_path):
    server = OwnRedis(tmp_path)
    server.start()
    try:
        yield server
    finally:
        server.stop()


@pytest.mark.slow
def test_redis_stopped_mid_run_loses_nothing(tmp_path, clips, own_redis):
    data = tmp_path / "data"
    settings = {"QUEUE": own_redis.url, "QUEUE_NAME": "faults"}
    with running_app(tmp_path, data=data, **settings) as app:
        api = Api(make_app(data, **settings).test_client())
        store = JobStore(data / "jobs.sqlite3")
        running = api.upload(clips.long).get_json()["id"]
        waiting = api.upload(clips.small).get_json()["id"]  # its task is in Redis only
        wait_status(store, running, lambda j: j.status == "running" and j.frames_done > 0)
        own_redis.stop()
        start = time.monotonic()
        refused = api.upload(clips.small)
        took = time.monotonic() - start
        print(f"\nupload during the Redis outage answered {refused.status_code} in {took:.2f} s")
        assert refused.status_code == 503 and refused.get_json()["error"]["code"] == "queue_unavailable"
        assert took < REDIS_ANSWER_S
        with pytest.raises(urllib.error.HTTPError) as health:
            http_json(app.url("/api/health"))
        assert health.value.code == 503
        health.value.close()
        assert http_json(app.url("/api/jobs"))["total"] == 2  # the refused upload left nothing
        final = wait_status(store, running, lambda j: j.status in ("done", "failed"))
        assert final.status == "done"  # a running job needs no queue
        own_redis.start()  # empty: the waiting job's task is gone with the old server
        later = api.upload(clips.small).get_json()["id"]
        for job_id in (waiting, later):
            final = wait_status(store, job_id, lambda j: j.status in ("done", "failed"))
            assert final.status == "done", final
        assert store.count("queued", "running") == 0
        assert app.temp_files() == []
        api.client.application.extensions["lane"].queue.huey.storage.pool.disconnect()


@pytest.mark.slow
def test_hung_redis_is_503_within_seconds_not_a_hung_request(tmp_path, clips, own_redis):
    app = make_app(tmp_path / "data", QUEUE=own_redis.url, QUEUE_NAME="hung")
    api = Api(app.test_client())
    assert api.upload(clips.small).status_code == 202
    own_redis.proc.send_signal(signal.SIGSTOP)  # accepts connections, answers nothing
    try:
        for call in (lambda: api.upload(clips.small), lambda: api.get("/api/health")):
            start = time.monotonic()
            response = call()
            took = time.monotonic() - start
            print(f"\nhung Redis: {response.status_code} after {took:.2f} s")
            assert response.status_code == 503 and response.get_json()["error"]["code"] == "queue_unavailable"
            assert took < REDIS_ANSWER_S
    finally:
        own_redis.proc.send_signal(signal.SIGCONT)
    assert api.upload(clips.small).status_code == 202
    assert api.get("/api/jobs").get_json()["total"] == 2
    app.extensions["lane"].queue.huey.storage.pool.disconnect()


@pytest.mark.slow
def test_a_killed_job_process_hands_its_job_back_at_once(tmp_path, clips):
    """SIGKILL of the job process only (a native crash): the consumer requeues, no lease wait."""
    data = tmp_path / "data"
    with running_app(tmp_path, data=data) as app:
        store = JobStore(data / "jobs.sqlite3")
        (job_id,) = upload_direct(data, clips.long)
        wait_status(store, job_id, lambda j: j.status == "running" and j.frames_done > 0)
        worker = worker_of(app.proc.pid)
        children = [c for c in worker.children() if "ffmpeg" not in " ".join(c.cmdline())]
        target = children
        # the job process is the one with ffmpeg children (the scheduler has none)
        target = [c for c in target if c.children()] or target
        target[0].kill()
        killed = time.monotonic()
        again = wait_status(store, job_id, lambda j: j.attempts == 2, timeout_s=30)
        took = time.monotonic() - killed
        print(f"\nkilled job process's job running again after {took:.2f} s")
        assert took <= REQUEUE_S and again.status != "failed"
        final = wait_status(store, job_id, lambda j: j.status in ("done", "failed"))
        assert final.status == "done"
        assert worker.is_running()  # the consumer itself lived on
        assert app.temp_files() == []
