"""Worker processes for real: restart survival, dead workers, shutdown, Redis, ``python app.py``."""

from __future__ import annotations

import json
import signal
import socket
import sqlite3
import subprocess
import sys
import time
import urllib.request
import uuid
from pathlib import Path

import psutil
import pytest

from tests.webhelpers import (
    LONG_FRAMES,
    ROOT,
    WAIT_S,
    Api,
    free_port,
    make_app,
    redis_url_or_skip,
    running_worker,
    stop_process,
    wait_for_app,
    worker_env,
)
from web.store import JobStore

# fixtures: app, client, api, clips
pytest_plugins = ("tests.webfixtures",)


def db(data_dir: Path) -> JobStore:
    return JobStore(data_dir / "jobs.sqlite3")


def wait_until_gone(marker: str, timeout_s: float = 20) -> bool:
    """Wait until no process has ``marker`` in its command line."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = []
        for proc in psutil.process_iter(["cmdline", "status"]):
            cmdline = proc.info["cmdline"] or []
            if any(marker in part for part in cmdline) and proc.info["status"] != psutil.STATUS_ZOMBIE:
                alive.append(proc)
        if not alive:
            return True
        time.sleep(0.1)
    return False


def test_job_queued_while_no_worker_runs_is_processed_when_one_starts(tmp_path, clips):
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    job = api.upload(clips.small).get_json()
    # the app "restarts": a new app object on the same files, still no worker
    api = Api(make_app(data).test_client())
    assert api.job(job["id"])["status"] == "queued"
    assert api.get("/api/health").get_json()["workers"]["alive"] is False
    with running_worker(data, tmp_path / "worker.log"):
        final, _ = api.wait(job["id"])
    assert final["status"] == "done" and final["attempts"] == 1


@pytest.mark.slow   # a real process and a signal or a whole job: seconds each
def test_job_of_a_killed_worker_is_retried_by_the_next_one(tmp_path, clips):
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    job = api.upload(clips.long).get_json()
    with running_worker(data, tmp_path / "w1.log") as first:
        api.wait_running(job["id"])
        first.send_signal(signal.SIGKILL)  # the consumer only, no clean-up at all
        first.wait(timeout=10)
        # its job and scheduler processes die with it instead of running on unsupervised
        assert wait_until_gone(str(data)), "processes of the killed worker are still running"
    assert api.job(job["id"])["status"] == "running"
    # a short lease so the next worker gives up on the dead one quickly, yet long enough that a
    # loaded machine (the heartbeat every 0.1 s held up) never takes the live retry away too
    with running_worker(data, tmp_path / "w2.log", JOB_LEASE_S=3):
        final, _ = api.wait(job["id"])
    assert (final["status"], final["attempts"]) == ("done", 2), \
        f"{final['error']}\n{(tmp_path / 'w2.log').read_text()[-3000:]}"
    assert final["frames_done"] == final["frames_total"] == LONG_FRAMES


def test_job_whose_worker_died_twice_is_failed_with_a_reason(tmp_path, clips):
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    job = api.upload(clips.small).get_json()
    store = db(data)
    # as a dead worker leaves it on its second attempt: running, heartbeat long stale
    assert store.claim(job["id"], "dead-worker", now=time.time() - 3600) is not None
    with sqlite3.connect(data / "jobs.sqlite3") as conn:
        conn.execute("UPDATE jobs SET attempts = 2 WHERE id = ?", (job["id"],))
    with running_worker(data, tmp_path / "worker.log", JOB_LEASE_S=1):
        final, _ = api.wait(job["id"])
    assert final["status"] == "failed"
    assert final["error"] == "the worker processing this video stopped (twice); giving up"


@pytest.mark.slow   # a real process and a signal or a whole job: seconds each
def test_sigterm_puts_the_running_job_back_in_the_queue(tmp_path, clips):
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    job = api.upload(clips.long).get_json()
    with running_worker(data, tmp_path / "w1.log") as first:
        api.wait_running(job["id"])
        assert stop_process(first, signal.SIGTERM) == 0
    back = api.job(job["id"])
    assert (back["status"], back["attempts"], back["frames_done"]) == ("queued", 0, 0)
    assert not list((data / "jobs" / job["id"]).glob("*.part*")), "partial output left behind"
    with running_worker(data, tmp_path / "w2.log"):
        final, _ = api.wait(job["id"])
    assert final["status"] == "done" and final["attempts"] == 1


def test_redis_queue_runs_the_same_job_flow(tmp_path, clips):
    url = redis_url_or_skip()
    import redis

    name = f"lanetest{uuid.uuid4().hex[:12]}"  # this run's own keys, removed afterwards
    data = tmp_path / "data"
    app = make_app(data, QUEUE=url, QUEUE_NAME=name)
    api = Api(app.test_client())
    try:
        job = api.upload(clips.small).get_json()
        health = api.get("/api/health").get_json()
        assert health["queue"]["backend"] == "redis" and health["queue"]["depth"] == 1
        with running_worker(data, tmp_path / "worker.log", QUEUE=url, QUEUE_NAME=name):
            final, _ = api.wait(job["id"])
        assert final["status"] == "done" and final["frames_done"] == 10
        assert api.get(final["links"]["video"], Range="bytes=0-99").status_code == 206
    finally:
        client = redis.Redis.from_url(url)
        keys = list(client.scan_iter(match=f"huey.*{name}*"))
        if keys:
            client.delete(*keys)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_app_py_serves_and_stops_cleanly(tmp_path, sig):
    port = free_port()
    data = tmp_path / "data"
    log = open(tmp_path / "app.log", "wb")
    proc = subprocess.Popen([sys.executable, "app.py", "--port", str(port), "--data-dir", str(data),
                             "--max-upload", "1M"],
                            cwd=ROOT, env=worker_env(), stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        health = wait_for_app(port, proc)
        assert health["queue"]["backend"] == "sqlite"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as r:
            assert "Drop a video here" in r.read().decode()
        # far over the limit: refused by the server from the headers alone, still in the JSON shape
        with socket.create_connection(("127.0.0.1", port), timeout=10) as conn:
            conn.sendall(b"POST /api/jobs HTTP/1.1\r\nHost: t\r\nContent-Type: multipart/form-data; boundary=b\r\n"
                         b"Content-Length: 50000000\r\n\r\n")
            answer = b""
            while chunk := conn.recv(65536):  # "Connection: close": read to the end
                answer += chunk
            head, _, body = answer.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 413") and b"Content-Type: application/json" in head
        assert json.loads(body)["error"] == {"code": "too_large",
                                             "message": "the upload is larger than the limit of 1.0 MiB"}
        proc.send_signal(sig)  # what Ctrl-C or a service manager sends
        assert proc.wait(timeout=45) == 0
    finally:
        stop_process(proc)
        log.close()
    output = (tmp_path / "app.log").read_text()
    assert f"serving on http://127.0.0.1:{port}" in output and "lane: stopped" in output
    # the worker went too: it removed its heartbeat on the way out
    assert db(data).live_workers(within_s=3600) == []


def test_finished_jobs_past_the_retention_time_are_removed(tmp_path, clips):
    from web.settings import load_settings
    from web.tasks import remove_expired

    data = tmp_path / "data"
    api = Api(make_app(data, RETENTION_HOURS=1).test_client())
    old, active = (api.upload(clips.small).get_json()["id"] for _ in range(2))
    store = db(data)
    store.claim(old, "lease")
    store.finish(old, "lease", summary={}, frames_done=10)
    settings = load_settings({"DATA_DIR": str(data), "RETENTION_HOURS": 1})
    assert remove_expired(store, settings, now=time.time() + 1800) == 0   # half an hour: kept
    assert remove_expired(store, settings, now=time.time() + 7200) == 1   # two hours: gone
    assert store.get(old) is None and not (data / "jobs" / old).exists()
    assert store.get(active).status == "queued" and (data / "jobs" / active / "input").exists()


@pytest.mark.slow   # a real process and a signal or a whole job: seconds each
def test_two_worker_processes_run_two_jobs_at_once(tmp_path, clips):
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    ids = [api.upload(clips.long).get_json()["id"] for _ in range(2)]
    with running_worker(data, tmp_path / "worker.log", WORKERS=2):
        deadline = time.monotonic() + WAIT_S
        while not all(api.job(i)["status"] == "running" for i in ids):
            assert not any(api.job(i)["status"] == "done" for i in ids), "jobs ran one after the other"
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert api.get("/api/health").get_json()["workers"]["processes"] == 2
        finals = [api.wait(i)[0] for i in ids]
    assert [f["status"] for f in finals] == ["done", "done"]
