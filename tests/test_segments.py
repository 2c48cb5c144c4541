"""Long videos split into segments across real worker processes: seams, retries, cancel."""

from __future__ import annotations

import json
import re
import signal
import time
from pathlib import Path

import pytest

from lane.annotate import annotate_video
from lane.io.video import count_frames, probe_video
from tests.media import make_road_clip
from tests.webhelpers import WAIT_S, Api, make_app, running_worker
from web.segments import plan_bounds
from web.store import JobStore

FPS = 25
FRAMES = 300            # 12 s
SPLIT = {"SEGMENT_S": 4, "SEGMENT_LEAD_S": 2}   # three segments, 2 s lead-in each
# The bar for invisible seams.
OFFSET_TOL_M, SHARE = 0.05, 0.95


@pytest.fixture(scope="module")
def long_road(tmp_path_factory) -> Path:
    # a right curve, the car off-centre, with audio: 12 s, 480x270
    folder = tmp_path_factory.mktemp("long")
    return make_road_clip(folder / "long-road.mp4", size=(480, 270), frames=FRAMES, fps=FPS, audio=True,
                          curvature_per_m=1 / 600, offset_m=0.3)


@pytest.fixture(scope="module")
def reference(long_road, tmp_path_factory) -> list[dict]:
    """The unsplit run's telemetry frames."""
    out = tmp_path_factory.mktemp("ref")
    annotate_video(long_road, out / "ref.mp4", telemetry_json=out / "ref.json", preset="ultrafast")
    return json.loads((out / "ref.json").read_text())["frames"]


def test_plan_bounds_cover_every_frame_in_pieces_of_about_the_asked_length():
    for frames, fps, seconds in ((300, 25, 4), (1921, 30, 16), (27000, 30, 120), (100, 25, 10), (60, 25, 2)):
        bounds = plan_bounds(frames, fps, seconds)
        starts = [s for s, _ in bounds]
        ends = [e for _, e in bounds[:-1]] + [frames]
        assert starts[0] == 0 and bounds[-1][1] is None
        assert starts[1:] == ends[:-1], "segments must follow one another with no gap or overlap"
        sizes = [e - s for s, e in zip(starts, ends)]
        want = seconds * fps
        assert all(0.5 * want <= n <= 1.5 * want for n in sizes) or len(bounds) == 1, sizes


def test_a_long_video_split_over_two_workers_shows_no_seams(tmp_path, long_road, reference):
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    job = api.upload(long_road, options='{"preset": "ultrafast"}').get_json()
    with running_worker(data, tmp_path / "w1.log", **SPLIT), running_worker(data, tmp_path / "w2.log", **SPLIT):
        final, seen = api.wait(job["id"])
    assert final["status"] == "done", final
    assert final["summary"]["processing"]["segments"] == 3
    progress = [s["frames_done"] for s in seen if s["status"] == "running"]
    assert progress == sorted(progress), "progress (the sum of the segments') went backwards"

    folder = data / "jobs" / job["id"]
    frames = json.loads((folder / "telemetry.json").read_text())["frames"]
    assert len(frames) == len(reference) == FRAMES == final["frames_done"]
    assert [f["index"] for f in frames] == list(range(FRAMES))
    assert all(abs(f["time_s"] - f["index"] / FPS) < 1e-3 for f in frames)
    close = sum(abs(a["offset_m"] - b["offset_m"]) <= OFFSET_TOL_M
                for a, b in zip(frames, reference) if a["offset_m"] is not None and b["offset_m"] is not None)
    assert close >= SHARE * FRAMES, f"offset within {OFFSET_TOL_M} m on {close}/{FRAMES} frames"
    same = sum(a["direction"] == b["direction"] for a, b in zip(frames, reference))
    assert same >= SHARE * FRAMES, f"same direction class on {same}/{FRAMES} frames"

    # one H.264 stream of exactly the input's frames, joined without re-encoding, audio once
    info = probe_video(folder / "output.mp4")
    assert count_frames(folder / "output.mp4", decode=True) == FRAMES
    assert info.has_audio and info.audio_codec == "aac" and info.codec == "h264"
    assert abs(info.duration_s - FRAMES / FPS) < 0.1
    assert sorted(p.name for p in folder.iterdir() if not p.name.startswith(".")) == [
        "input", "output.mp4", "telemetry.csv", "telemetry.json"], "segment files left behind"
    rows = (folder / "telemetry.csv").read_text().splitlines()
    assert len(rows) == FRAMES + 1


def test_a_segment_whose_worker_died_is_retried_alone(tmp_path, long_road):
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    job = api.upload(long_road, options='{"preset": "ultrafast"}').get_json()
    store = JobStore(data / "jobs.sqlite3")
    with running_worker(data, tmp_path / "w1.log", **SPLIT) as first:
        deadline = time.monotonic() + WAIT_S
        while True:  # one worker: segment 0 done, segment 1 mid-run
            segs = store.segments(job["id"])
            if len(segs) == 3 and segs[0].status == "done" and segs[1].frames_done > 0:
                break
            assert time.monotonic() < deadline, segs
            time.sleep(0.02)
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=10)
    # short enough to take the dead worker's segment soon, long enough to spare the live ones
    with running_worker(data, tmp_path / "w2.log", JOB_LEASE_S=3, **SPLIT):
        final, _ = api.wait(job["id"])
    assert final["status"] == "done" and final["frames_done"] == FRAMES, \
        f"{final['error']}\n{(tmp_path / 'w2.log').read_text()[-3000:]}"
    assert final["attempts"] == 1, "the job itself was not run again"
    attempts = [s.attempts for s in store.segments(job["id"])]
    assert attempts[0] == 1 and attempts[1] == 2 and attempts[2] >= 1


def test_deleting_a_split_job_stops_all_its_segments(tmp_path, long_road):
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    job = api.upload(long_road, options='{"preset": "ultrafast"}').get_json()
    store = JobStore(data / "jobs.sqlite3")
    with running_worker(data, tmp_path / "w1.log", **SPLIT), running_worker(data, tmp_path / "w2.log", **SPLIT):
        deadline = time.monotonic() + WAIT_S
        while sum(s.status == "running" for s in store.segments(job["id"])) < 2:
            assert time.monotonic() < deadline, store.segments(job["id"])
            time.sleep(0.02)
        assert api.client.delete(f"/api/jobs/{job['id']}").status_code == 204
        time.sleep(2.0)  # a few heartbeats: both runs notice and stop, and take nothing more
        logs = (tmp_path / "w1.log").read_text() + (tmp_path / "w2.log").read_text()
    assert store.get(job["id"]) is None and store.segments(job["id"]) == []
    started = len(re.findall(r"segment \d+ started", logs))
    # every run that had begun ended: stopped at a heartbeat, or failing to find the deleted input
    ended = logs.count("stopped (deleted or failed elsewhere)") + len(re.findall(r"segment \d+ failed", logs))
    assert started >= 2 and ended == started, logs[-3000:]
    assert "joined" not in logs
    assert not (data / "jobs" / job["id"]).exists(), "files of the deleted job came back"


def test_the_embedded_single_worker_never_splits_unless_asked():
    from web.segments import segment_seconds
    from web.settings import load_settings

    assert segment_seconds(load_settings({}, environ={})) == 0  # ./run.sh: exactly as before
    assert segment_seconds(load_settings({"QUEUE": "redis://127.0.0.1:6379/0"}, environ={})) == 120
    assert segment_seconds(load_settings({"WORKERS": 2}, environ={})) == 120
    assert segment_seconds(load_settings({}, environ={"LANE_SEGMENT_S": "16"})) == 16
    assert segment_seconds(load_settings({"QUEUE": "redis://x"}, environ={"LANE_SEGMENT_S": "0"})) == 0
