"""Workers with no shared disk: real ``python app.py --no-worker`` and ``python -m web.worker``
processes, each with its own data dir, on a real Redis queue and a real PostgreSQL job store,
files over real HTTP (through a proxy that drops connections, for the resume test)."""

from __future__ import annotations

import io
import json
import socket
import threading
import time
import urllib.request
from pathlib import Path

from tests.webhelpers import TOKEN, make_app, remote_worker, upload, wait_done, web_app
from web.store import JobStore

# fixtures: clips, services (a Redis queue name and a PostgreSQL database of the test's own)
pytest_plugins = ("tests.webfixtures",)



def leftovers(scratch: Path) -> list[str]:
    """Files a worker left in its own data dir (its databases excepted: it has none here)."""
    return sorted(str(p.relative_to(scratch)) for p in scratch.rglob("*") if p.is_file())


def test_workers_with_no_shared_disk_run_jobs_over_http(tmp_path, clips, services):
    web_dir, w1, w2 = tmp_path / "web", tmp_path / "w1", tmp_path / "w2"
    with web_app(web_dir, tmp_path / "web.log", **services) as url, \
            remote_worker(w1, tmp_path / "w1.log", url, SEGMENT_S=2, SEGMENT_LEAD_S=1, **services), \
            remote_worker(w2, tmp_path / "w2.log", url, SEGMENT_S=2, SEGMENT_LEAD_S=1, **services):
        small = upload(url, clips.small)  # 1 s: one run
        road = upload(url, clips.road, options='{"preset": "ultrafast"}')  # 6 s: three segments
        jobs = [wait_done(url, small["id"]), wait_done(url, road["id"])]
        assert [j["status"] for j in jobs] == ["done", "done"], jobs
        assert "segments" not in jobs[0]["summary"]["processing"]
        assert jobs[1]["summary"]["processing"]["segments"] == 3
        with urllib.request.urlopen(f"{url}/api/jobs/{road['id']}/telemetry", timeout=10) as r:
            frames = json.load(r)["frames"]
        assert [f["index"] for f in frames] == list(range(150))
        with urllib.request.urlopen(f"{url}/api/jobs/{small['id']}/video", timeout=10) as r:
            assert r.read(12)[4:8] == b"ftyp"
    for job in (small, road):
        folder = web_dir / "jobs" / job["id"]
        assert {"input", "output.mp4", "telemetry.json", "telemetry.csv"} <= {p.name for p in folder.iterdir()}
    # the workers' own folders: scratch emptied after each job, nothing of the user's kept
    assert leftovers(w1) == [] and leftovers(w2) == []


def test_internal_transfer_needs_the_worker_token(tmp_path, clips):
    open_app = make_app(tmp_path / "a")
    assert open_app.test_client().get("/internal/jobs/x/files/input").status_code == 404  # no token: no route
    app = make_app(tmp_path / "b", WORKER_TOKEN=TOKEN, API_TOKEN="user-token")
    client = app.test_client()
    user = {"Authorization": "Bearer user-token"}
    job = client.post("/api/jobs", headers=user,
                      data={"video": (io.BytesIO(clips.small.read_bytes()), "s.mp4")}).get_json()
    files = f"/internal/jobs/{job['id']}/files/input"
    assert client.get(files).status_code == 401
    assert client.get(files, headers=user).status_code == 401, "the user token must not open /internal"
    worker = {"Authorization": f"Bearer {TOKEN}"}
    got = client.get(files, headers=worker)
    data = got.get_data()
    got.close()  # a file response holds the file open until closed
    import hashlib

    assert got.status_code == 200 and got.headers["X-Lane-Sha256"] == hashlib.sha256(data).hexdigest()
    part = client.get(files, headers={**worker, "Range": "bytes=10-"})
    assert part.status_code == 206 and part.get_data() == data[10:]
    part.close()
    # writes: only to a running job, never the user's input, checked by size and SHA-256
    up = f"/internal/jobs/{job['id']}/uploads/output.mp4"
    assert client.put(up + "?offset=0", data=b"x", headers=worker).status_code == 409  # queued, not running
    JobStore(tmp_path / "b" / "jobs.sqlite3").claim(job["id"], "l")
    assert client.put(f"/internal/jobs/{job['id']}/uploads/input?offset=0", data=b"x",
                      headers=worker).status_code == 409
    assert client.put(up + "?offset=0", data=b"hello ", headers=worker).get_json() == {"offset": 6}
    assert client.put(up + "?offset=3", data=b"no", headers=worker).status_code == 409
    assert client.put(up + "?offset=6", data=b"world", headers=worker).get_json() == {"offset": 11}
    bad = client.post(up + "/commit", json={"size": 11, "sha256": "0" * 64}, headers=worker)
    assert bad.status_code == 422 and bad.get_json()["error"]["code"] == "checksum_mismatch"
    assert client.get(up, headers=worker).get_json() == {"offset": 0}, "a corrupt upload must be dropped"
    client.put(up + "?offset=0", data=b"hello world", headers=worker)
    ok = client.post(up + "/commit", json={"size": 11, "sha256": hashlib.sha256(b"hello world").hexdigest()},
                     headers=worker)
    assert ok.status_code == 204
    assert (tmp_path / "b" / "jobs" / job["id"] / "output.mp4").read_bytes() == b"hello world"


class DroppingProxy(threading.Thread):
    """A TCP proxy that cuts the first large download and the first large upload halfway."""

    def __init__(self, target_port: int, cut_after: int = 32 * 1024):
        super().__init__(daemon=True)
        self.target_port, self.cut_after = target_port, cut_after
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.cuts = {"down": 1, "up": 1}
        self.lock = threading.Lock()

    def run(self) -> None:
        while True:
            try:
                client, _ = self.sock.accept()
            except OSError:
                return
            server = socket.create_connection(("127.0.0.1", self.target_port))
            for src, dst, way in ((client, server, "up"), (server, client, "down")):
                threading.Thread(target=self._pipe, args=(src, dst, way, (client, server)), daemon=True).start()

    def _pipe(self, src, dst, way, both) -> None:
        sent = 0
        try:
            while block := src.recv(16384):
                dst.sendall(block)
                sent += len(block)
                if sent > self.cut_after:
                    with self.lock:
                        cut = self.cuts[way] > 0
                        self.cuts[way] -= cut
                    if cut:
                        break
        except OSError:
            pass
        for s in both:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def close(self) -> None:
        self.sock.close()


def test_transfers_resume_after_dropped_connections(tmp_path, clips, services):
    web_dir, scratch = tmp_path / "web", tmp_path / "w"
    with web_app(web_dir, tmp_path / "web.log", **services) as url:
        proxy = DroppingProxy(int(url.rsplit(":", 1)[1]))
        proxy.start()
        try:
            with remote_worker(scratch, tmp_path / "w.log", f"http://127.0.0.1:{proxy.port}", **services):
                job = upload(url, clips.long, options='{"preset": "ultrafast"}')
                final = wait_done(url, job["id"])
        finally:
            proxy.close()
    assert final["status"] == "done", final
    assert proxy.cuts == {"down": 0, "up": 0}, "the proxy never cut a transfer"
    log = (tmp_path / "w.log").read_text()
    assert "download input: " in log and "upload " in log and "(try 1 of" in log, log[-3000:]
    out = web_dir / "jobs" / job["id"] / "output.mp4"
    from lane.io.video import count_frames

    assert count_frames(out, decode=True) == final["frames_done"]
    assert leftovers(scratch) == []


def test_job_ids_starting_with_a_dash_or_underscore_transfer_too(tmp_path):
    # token_urlsafe ids start with "-" or "_" one time in 32: a real load run found it
    app = make_app(tmp_path / "d", WORKER_TOKEN=TOKEN)
    worker = {"Authorization": f"Bearer {TOKEN}"}
    store = JobStore(tmp_path / "d" / "jobs.sqlite3")
    for job_id in ("-" + "a" * 21, "_" + "b" * 21):
        (tmp_path / "d" / "jobs" / job_id).mkdir(parents=True)
        (tmp_path / "d" / "jobs" / job_id / "input").write_bytes(b"video bytes")
        store.create(job_id, input_meta={}, options={}, frames_total=1)
        response = app.test_client().get(f"/internal/jobs/{job_id}/files/input", headers=worker)
        assert response.status_code == 200 and response.get_data() == b"video bytes"
        response.close()


def test_a_failing_job_leaves_the_workers_scratch_empty_too(tmp_path, clips, services):
    web_dir, scratch = tmp_path / "web", tmp_path / "w"
    with web_app(web_dir, tmp_path / "web.log", **services) as url:
        job = upload(url, clips.small)  # no worker yet: it waits in the queue
        (web_dir / "jobs" / job["id"] / "input").write_bytes(b"not a video any more" * 100)
        with remote_worker(scratch, tmp_path / "w.log", url, **services):
            final = wait_done(url, job["id"])
    assert final["status"] == "failed" and final["error"], final
    assert leftovers(scratch) == []


def test_with_remote_workers_the_web_app_deletes_expired_jobs_itself(tmp_path):
    app = make_app(tmp_path / "d", WORKER_TOKEN=TOKEN, RETENTION_HOURS=1)
    store = JobStore(tmp_path / "d" / "jobs.sqlite3")
    old = store.now() - 3 * 3600
    store.create("x" * 22, input_meta={}, options={}, frames_total=1, now=old)
    store.claim("x" * 22, "l", now=old)
    store.finish("x" * 22, "l", summary={}, frames_done=1)
    store.db.execute("UPDATE jobs SET finished_at = ? WHERE id = ?", (old, "x" * 22))
    (tmp_path / "d" / "jobs" / ("x" * 22)).mkdir()
    app.test_client().get("/api/health")  # any request starts the clean-up (at most every 10 min)
    deadline = time.monotonic() + 10
    while store.get("x" * 22) is not None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert store.get("x" * 22) is None
    assert not (tmp_path / "d" / "jobs" / ("x" * 22)).exists()
