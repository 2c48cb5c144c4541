"""Unauthenticated and over-size requests cost nothing; an upload lands once, in the data dir.

Real ``python app.py`` processes; the server's system temp folder (``TMPDIR``) is a folder
of the test's own, so anything the server spools there is seen.
"""

from __future__ import annotations

import threading
import time

from werkzeug.datastructures import FileStorage, MultiDict
from werkzeug.test import encode_multipart

from tests.faulthelpers import DiskWatch, json_error, raw_post, running_app

pytest_plugins = ("tests.webfixtures",)

TOKEN = "s3cret-token"
MB = 1000 * 1000
UNAUTH_CLIENTS, UNAUTH_BYTES = 20, 50 * MB
UNAUTH_DISK_LIMIT = 5 * MB  # the goal for all 20 together


def _env(tmp_path):
    systmp = tmp_path / "systmp"
    systmp.mkdir()
    return systmp, {"TMPDIR": str(systmp), "LANE_API_TOKEN": TOKEN}


def test_twenty_unauthenticated_50mb_uploads_cost_no_disk(tmp_path):
    systmp, env = _env(tmp_path)
    with running_app(tmp_path, env=env) as app:
        answers = [None] * UNAUTH_CLIENTS
        variants = [{}, {"Authorization": "Bearer wrong"}, {"X-API-Token": ""}, {"Cookie": "lane_token=nope"}]

        def client(i: int) -> None:
            answers[i] = raw_post(app.port, "/api/jobs", size=UNAUTH_BYTES, headers=variants[i % len(variants)],
                                  chunked=i % 5 == 4)

        with DiskWatch(systmp, app.data) as watch:
            threads = [threading.Thread(target=client, args=(i,)) for i in range(UNAUTH_CLIENTS)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(timeout=120)
        sent = sum(a.sent for a in answers)
        print(f"\n{UNAUTH_CLIENTS} unauthenticated {UNAUTH_BYTES // MB} MB uploads: disk peak {watch.peak} bytes "
              f"(system temp + data dir); {sent / MB:.1f} MB sent in all before the 401s")
        for a in answers:
            assert a.status == 401 and json_error(a)["code"] == "unauthorized", a
            assert a.headers.get("connection") == "close"
        assert watch.peak < UNAUTH_DISK_LIMIT
        assert not any(f.startswith(str(systmp)) for f in watch.files_seen)
        assert not list((app.data / "tmp").iterdir())
        # the server is still fine
        ok = raw_post(app.port, "/api/jobs", size=10, headers={"Authorization": f"Bearer {TOKEN}"})
        assert ok.status == 400  # authenticated, and 10 bytes are no multipart upload


def test_oversize_bodies_are_refused_before_they_are_stored(tmp_path):
    systmp, env = _env(tmp_path)
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with running_app(tmp_path, "--max-upload", "1M", env=env) as app:
        with DiskWatch(systmp, app.data) as watch:
            by_length = raw_post(app.port, "/api/jobs", size=50 * MB, headers=auth)
            chunked = raw_post(app.port, "/api/jobs", size=50 * MB, headers=auth, chunked=True)
        for a in (by_length, chunked):
            assert a.status == 413 and json_error(a)["code"] == "too_large", a
        assert by_length.sent < 50 * MB and chunked.sent < 50 * MB
        # at most the limit itself may have been spooled (into the data dir) before the refusal
        assert watch.peak < 2 * MB
        assert not any(f.startswith(str(systmp)) for f in watch.files_seen)
        assert not list((app.data / "tmp").iterdir())
        assert not list((app.data / "jobs").iterdir())


def test_an_upload_lands_once_in_the_data_dirs_temp_folder(tmp_path, clips):
    systmp, env = _env(tmp_path)
    video = clips.long.read_bytes()
    boundary, body = encode_multipart(MultiDict({"video": FileStorage(
        __import__("io").BytesIO(video), filename="long.mp4", content_type="video/mp4")}))
    with running_app(tmp_path, env=env) as app:
        with DiskWatch(systmp, app.data, every_s=0.005) as watch:
            # paced, so the upload is seen in flight
            answer = raw_post(app.port, "/api/jobs", body=body, chunk=16 << 10, pace_s=0.01,
                              headers={"Authorization": f"Bearer {TOKEN}"},
                              content_type=f"multipart/form-data; boundary={boundary}")
        assert answer.status == 202, answer
        spooled = [f for f in watch.files_seen if f.startswith(str(app.data / "tmp"))]
        assert spooled, "the upload was never seen in the data dir's temp folder"
        assert not any(f.startswith(str(systmp)) for f in watch.files_seen), "the upload was spooled to TMPDIR"
        job_id = __import__("json").loads(answer.body)["id"]
        stored = app.data / "jobs" / job_id / "input"
        assert stored.read_bytes() == video
        assert stored.stat().st_nlink == 1 and not list((app.data / "tmp").iterdir())
        # one copy: never more on disk than about the upload itself (plus the job database)
        assert watch.peak < len(video) + 1 * MB


def test_uploads_over_the_slots_are_503_busy_and_the_api_keeps_answering(tmp_path, clips):
    import json
    import urllib.request

    video = clips.long.read_bytes()
    boundary, body = encode_multipart(MultiDict({"video": FileStorage(
        __import__("io").BytesIO(video), filename="long.mp4", content_type="video/mp4")}))
    ctype = f"multipart/form-data; boundary={boundary}"
    with running_app(tmp_path, "--threads", "4", env={"LANE_MAX_UPLOADS": "2"}) as app:
        slow = [None, None]

        def send(i: int) -> None:  # ~6 s each: both slots held
            slow[i] = raw_post(app.port, "/api/jobs", body=body, chunk=4 << 10, pace_s=6 / (len(body) / (4 << 10)),
                               content_type=ctype)

        threads = [threading.Thread(target=send, args=(i,)) for i in range(2)]
        for t in threads:
            t.start()
        deadline = time.monotonic() + 60
        while len(list((app.data / "tmp").glob("upload-*"))) < 2:  # both are streaming in: slots held
            assert time.monotonic() < deadline, "the slow uploads never started"
            time.sleep(0.01)
        busy = raw_post(app.port, "/api/jobs", body=body, content_type=ctype)
        assert busy.status == 503, busy
        assert json_error(busy)["code"] == "busy" and busy.headers.get("retry-after") == "5"
        with urllib.request.urlopen(app.url("/api/jobs"), timeout=10) as r:  # the API still has threads
            assert json.load(r)["total"] >= 0
        for t in threads:
            t.join(timeout=60)
        assert [a.status for a in slow] == [202, 202]


def _expect_continue(port: int, body: bytes, headers: dict[str, str]) -> tuple[bytes, bytes]:
    """Send headers with ``Expect: 100-continue``; the body only after a 100. Return (first, final)."""
    import socket

    head = "POST /api/jobs HTTP/1.1\r\nHost: t\r\nExpect: 100-continue\r\n" + "".join(
        f"{k}: {v}\r\n" for k, v in {**headers, "Content-Length": str(len(body))}.items()) + "\r\n"
    with socket.create_connection(("127.0.0.1", port), timeout=30) as conn:
        conn.sendall(head.encode())
        first = conn.recv(65536)
        if not first.startswith(b"HTTP/1.1 100"):
            return first, b""
        conn.sendall(body)
        final = b""
        while b"\r\n\r\n" not in final or len(final.partition(b"\r\n\r\n")[2]) < 10:
            chunk = conn.recv(65536)
            if not chunk:
                break
            final += chunk
        return first, final


def test_100_continue_is_sent_only_to_a_request_that_will_be_read(tmp_path, clips):
    _, env = _env(tmp_path)
    boundary, body = encode_multipart(MultiDict({"video": FileStorage(
        __import__("io").BytesIO(clips.small.read_bytes()), filename="small.mp4", content_type="video/mp4")}))
    ctype = {"Content-Type": f"multipart/form-data; boundary={boundary}"}
    with running_app(tmp_path, env=env) as app:
        first, _ = _expect_continue(app.port, body, ctype)  # no token: 401 instead of 100, body never sent
        assert first.startswith(b"HTTP/1.1 401") and b"100 Continue" not in first
        first, final = _expect_continue(app.port, body, {**ctype, "Authorization": f"Bearer {TOKEN}"})
        assert first.startswith(b"HTTP/1.1 100 Continue")
        assert final.startswith(b"HTTP/1.1 202"), final[:200]
