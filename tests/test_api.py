"""The API with a real worker process (SQLite queue in a temporary data dir) on real clips."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from tests.media import probe_stream
from tests.webhelpers import LONG_FRAMES, Api, make_app, running_worker

ORDER = ("queued", "running", "done")

# fixtures: app, client, api, clips
pytest_plugins = ("tests.webfixtures",)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("api") / "data"


@pytest.fixture(scope="module")
def worker(data_dir, tmp_path_factory):
    make_app(data_dir)  # creates the data dir and the databases before the worker opens them
    with running_worker(data_dir, tmp_path_factory.mktemp("logs") / "worker.log") as proc:
        yield proc


@pytest.fixture
def api(data_dir, worker) -> Api:
    return Api(make_app(data_dir).test_client())


def test_upload_runs_to_done_with_progress_and_results(api, clips, tmp_path):
    response = api.upload(clips.road)
    assert response.status_code == 202
    job = response.get_json()
    assert job["status"] == "queued"

    final, seen = api.wait(job["id"])
    assert final["status"] == "done", final
    statuses = [s["status"] for s in seen]
    assert statuses == sorted(statuses, key=ORDER.index), "status went backwards"
    assert statuses[-1] == "done"
    done_counts = [s["frames_done"] for s in seen]
    assert done_counts == sorted(done_counts), "progress went backwards"
    assert all(0.0 <= s["progress"] < 1.0 for s in seen if s["status"] != "done")
    assert final["progress"] == 1.0
    assert final["frames_done"] == final["frames_total"] == clips.road_frames
    assert final["error"] is None and final["attempts"] == 1
    assert final["created_at"] <= final["started_at"] <= final["finished_at"]
    summary = final["summary"]
    assert summary["frames_total"] == clips.road_frames
    assert summary["input"]["name"] == "road.mp4"
    assert sum(summary["frames_by_status"].values()) == clips.road_frames
    assert sum(summary["direction_time_s"].values()) == pytest.approx(clips.road_frames / 25, abs=0.05)

    # the video: whole, as H.264 a browser plays, with every frame
    video = api.get(final["links"]["video"])
    assert video.status_code == 200 and video.mimetype == "video/mp4"
    assert video.headers["Accept-Ranges"] == "bytes"
    out = tmp_path / "out.mp4"
    out.write_bytes(video.data)
    stream = probe_stream(out)
    assert (stream["codec"], stream["pix_fmt"]) == ("h264", "yuv420p")
    assert (stream["width"], stream["height"], stream["frames"]) == (320, 180, clips.road_frames)
    assert stream["faststart"] is True

    # range requests, as <video> seeking sends them
    size = len(video.data)
    part = api.get(final["links"]["video"], Range="bytes=0-1023")
    assert part.status_code == 206
    assert part.headers["Content-Range"] == f"bytes 0-1023/{size}"
    assert part.data == video.data[:1024]
    tail = api.get(final["links"]["video"], Range=f"bytes={size - 100}-")
    assert tail.status_code == 206 and tail.data == video.data[-100:]
    assert api.get(final["links"]["video"], Range=f"bytes={size + 10}-").status_code == 416

    download = api.get(final["links"]["download"])
    assert download.headers["Content-Disposition"].startswith('attachment; filename="road-lanes.mp4"')

    # telemetry matches the frames
    telemetry = api.get(final["links"]["telemetry"]).get_json()
    frames = telemetry["frames"]
    assert [f["index"] for f in frames] == list(range(clips.road_frames))
    assert frames[-1]["time_s"] == pytest.approx((clips.road_frames - 1) / 25, abs=1e-3)
    assert telemetry["frames_total"] == clips.road_frames
    rows = list(csv.DictReader(io.StringIO(api.get(final["links"]["telemetry_csv"]).get_data(as_text=True))))
    assert len(rows) == clips.road_frames
    for row, frame in zip(rows, frames, strict=True):
        assert int(row["index"]) == frame["index"]
        assert (float(row["offset_m"]) if row["offset_m"] else None) == frame["offset_m"]
    # the synthetic road has lanes: the numbers are real, not all empty
    assert sum(f["detected"] for f in frames) > 0.8 * clips.road_frames


@pytest.mark.slow   # a real process and a signal or a whole job: seconds each
def test_progress_moves_while_the_job_runs(api, clips):
    # a clip of a few seconds' work: the worker writes progress every 0.1 s meanwhile
    job = api.upload(clips.long).get_json()
    final, seen = api.wait(job["id"])
    assert final["status"] == "done" and final["frames_done"] == LONG_FRAMES
    partial = [s for s in seen if s["status"] == "running" and 0 < s["frames_done"] < LONG_FRAMES]
    assert len(partial) >= 2, seen
    assert [s["frames_done"] for s in partial] == sorted({s["frames_done"] for s in partial})
    # frames_total is the container's estimate: progress stops short of 1 until the job is done
    assert all(s["progress"] == round(min(s["frames_done"] / s["frames_total"], 0.99), 4) for s in partial)
    assert final["progress"] == 1.0


def test_failing_job_fails_alone_and_the_worker_goes_on(data_dir, api, clips, worker):
    # a calibration of a square camera cannot undistort a 160x120 video: refused at upload...
    square = {"image_size": [100, 100], "camera_matrix": [[90, 0, 50], [0, 90, 50], [0, 0, 1]],
              "dist_coeffs": [0.1, 0, 0, 0, 0]}
    refused = api.upload(clips.small, options=json.dumps({"camera": square}))
    assert refused.status_code == 400 and "aspect ratio" in refused.get_json()["error"]["message"]
    # ...and if the job's file is swapped for it afterwards, the job fails inside, alone
    fitting = {**square, "image_size": [160, 120], "camera_matrix": [[90, 0, 80], [0, 90, 60], [0, 0, 1]]}
    bad = api.upload(clips.small, options=json.dumps({"camera": fitting})).get_json()
    (data_dir / "jobs" / bad["id"] / "camera.json").write_text(json.dumps(square))
    good = api.upload(clips.small).get_json()
    bad_final, _ = api.wait(bad["id"])
    good_final, _ = api.wait(good["id"])
    assert bad_final["status"] == "failed"
    assert bad_final["error"].startswith("bad options: ") and "aspect ratio" in bad_final["error"]
    assert bad_final["links"] == {"self": f"/api/jobs/{bad['id']}", "page": f"/jobs/{bad['id']}"}
    assert good_final["status"] == "done"
    assert worker.poll() is None


def test_options_reach_the_job(api, clips):
    job = api.upload(clips.small, options=json.dumps({"inset": False, "preset": "ultrafast"})).get_json()
    final, _ = api.wait(job["id"])
    assert final["status"] == "done"
    assert final["summary"]["processing"]["inset"] is False
    assert final["summary"]["processing"]["preset"] == "ultrafast"
    assert final["summary"]["processing"]["camera"] is None


def test_camera_calibration_is_applied(api, clips):
    camera = {"image_size": [320, 240], "camera_matrix": [[300, 0, 160], [0, 300, 120], [0, 0, 1]],
              "dist_coeffs": [-0.2, 0.05, 0, 0, 0]}
    job = api.upload(clips.small, options=json.dumps({"camera": camera})).get_json()
    assert job["options"] == {"camera": True}
    final, _ = api.wait(job["id"])
    assert final["status"] == "done", final["error"]
    assert final["summary"]["processing"]["camera"] == "uploaded calibration"
    # the downloaded telemetry says the same as the job (lane writes both; the worker edits neither)
    doc = api.get(final["links"]["telemetry"]).get_json()
    assert doc["input"]["name"] == final["summary"]["input"]["name"] == "small.mp4"
    assert doc["processing"]["camera"] == "uploaded calibration"


def test_jobs_are_listed_newest_first_in_pages(api, clips):
    ids = [api.upload(clips.small).get_json()["id"] for _ in range(3)]
    page1 = api.get("/api/jobs?per_page=2").get_json()
    assert [j["id"] for j in page1["jobs"]] == ids[::-1][:2]
    assert page1["total"] >= 3 and page1["links"]["next"] == "/api/jobs?page=2&per_page=2"
    page2 = api.get(page1["links"]["next"]).get_json()
    assert page2["jobs"][0]["id"] == ids[0]
    assert page2["links"]["prev"] == "/api/jobs?page=1&per_page=2"
    for job_id in ids:
        api.wait(job_id)


def test_delete_of_a_done_job_removes_its_files(api, clips, data_dir):
    job = api.upload(clips.small).get_json()
    final, _ = api.wait(job["id"])
    folder = data_dir / "jobs" / job["id"]
    assert {p.name for p in folder.iterdir()} >= {"input", "output.mp4", "telemetry.json", "telemetry.csv"}
    assert api.client.delete(final["links"]["self"]).status_code == 204
    assert not folder.exists()
    assert api.client.get(final["links"]["video"]).status_code == 404


def test_delete_of_a_running_job_cancels_it(api, clips, data_dir, worker):
    job = api.upload(clips.long).get_json()
    api.wait_running(job["id"])
    assert api.client.delete(f"/api/jobs/{job['id']}").status_code == 204
    assert api.client.get(f"/api/jobs/{job['id']}").status_code == 404
    # the worker notices within a heartbeat, stops, and takes the next job
    after = api.upload(clips.small).get_json()
    final, _ = api.wait(after["id"])
    assert final["status"] == "done"
    assert not (data_dir / "jobs" / job["id"]).exists()
    assert worker.poll() is None


def test_health_reports_queue_and_live_worker(api):
    health = api.get("/api/health").get_json()
    assert health["status"] == "ok"
    assert health["workers"]["alive"] is True and health["workers"]["processes"] == 1
    assert health["queue"]["backend"] == "sqlite"
    assert isinstance(health["queue"]["depth"], int)


def test_openapi_lists_exactly_the_real_routes(client):
    spec = client.get("/api/openapi.json").get_json()
    assert spec["openapi"].startswith("3.")
    documented = {(path, method.upper()) for path, item in spec["paths"].items()
                  for method in item if method != "parameters"}
    real = set()
    for rule in client.application.url_map.iter_rules():
        if rule.rule.startswith("/api/"):
            path = rule.rule.replace("<", "{").replace(">", "}")
            real |= {(path, m) for m in rule.methods - {"HEAD", "OPTIONS"}}
    assert documented == real
