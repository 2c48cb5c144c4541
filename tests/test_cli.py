"""``python -m lane video|image|calibrate`` as a user runs them (real subprocesses)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

from tests.media import make_road_clip, probe_stream
from tests.synthetic import SyntheticRoad, draw_road

ROOT = Path(__file__).resolve().parent.parent


def run_lane(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lane", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    return make_road_clip(tmp_path_factory.mktemp("cli") / "road.mp4", size=(320, 180), frames=25,
                          curvature_per_m=-1 / 500)


@pytest.mark.parametrize("command", ["video", "image", "calibrate"])
def test_help(command):
    proc = run_lane(command, "--help")
    assert proc.returncode == 0 and proc.stdout.startswith(f"usage: python -m lane {command}")


def test_video_with_both_telemetry_files(clip, tmp_path):
    out, jp, cp = tmp_path / "out.mp4", tmp_path / "t.json", tmp_path / "t.csv"
    proc = run_lane("video", clip, out, "--telemetry", jp, "--telemetry", cp, "--no-inset",
                    "--preset", "ultrafast")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"{out}: 25 frames in ")
    frames = probe_stream(out)["frames"]
    doc = json.loads(jp.read_text())
    assert frames == 25 == doc["frames_total"] == len(doc["frames"])
    assert doc["output"]["frames"] == 25 and doc["processing"]["inset"] is False
    assert doc["processing"]["preset"] == "ultrafast"
    assert [f["index"] for f in doc["frames"]] == list(range(25))
    assert doc["frames"][24]["time_s"] == pytest.approx(24 / 25)
    assert sum(doc["frames_by_status"].values()) == 25
    with cp.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 25
    assert [r["status"] for r in rows] == [f["status"] for f in doc["frames"]]
    assert [r["direction"] for r in rows] == [f["direction"] for f in doc["frames"]]


def test_video_summary_json(clip, tmp_path):
    proc = run_lane("video", clip, tmp_path / "o.mp4", "--summary")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["input"]["name"] == "road.mp4" and "frames" not in summary
    # what produced these numbers: the version and the full config, which loads back as it ran
    import lane
    from lane.config import LaneConfig

    produced_by = summary["processing"]["pipeline"]
    assert produced_by["version"] == lane.__version__
    assert LaneConfig.from_dict(produced_by["config"]) == LaneConfig()


def _camera(width: int, height: int):
    """A mild barrel-distortion model at ``width x height`` (no chessboards needed)."""
    import numpy as np

    from lane.geometry.calibration import CameraModel

    f = 0.8 * width
    k = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], np.float64)
    return CameraModel(image_size=(width, height), camera_matrix=k,
                       dist_coeffs=np.array([-0.05, 0.0, 0.0, 0.0, 0.0]))


def test_camera_is_named_without_its_server_path(clip, tmp_path):
    camera = tmp_path / "server" / "jobs" / "cam.json"
    camera.parent.mkdir(parents=True)
    _camera(320, 180).save(camera)
    jp = tmp_path / "t.json"
    proc = run_lane("video", clip, tmp_path / "o.mp4", "--camera", camera, "--telemetry", jp,
                    "--summary", "--preset", "ultrafast")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["processing"]["camera"] == "cam.json"
    assert json.loads(jp.read_text())["processing"]["camera"] == "cam.json"
    assert str(camera.parent) not in proc.stdout and str(camera.parent) not in jp.read_text()


def test_inline_camera_is_recorded_as_inline(clip, tmp_path):
    from lane.annotate import annotate_video, describe_camera

    model = _camera(320, 180)
    assert describe_camera(None) is None
    assert describe_camera(str(tmp_path / "a" / "cam.json")) == "cam.json"
    assert describe_camera(model) == describe_camera(model.to_dict()) == "inline"
    for camera in (model, model.to_dict()):
        summary = annotate_video(clip, tmp_path / "o.mp4", camera=camera, preset="ultrafast")
        assert summary["processing"]["camera"] == "inline"
        assert summary["output"]["frames"] == 25


def test_image_command(tmp_path):
    src, dst = tmp_path / "road.png", tmp_path / "out.png"
    cv2.imwrite(str(src), draw_road(SyntheticRoad(width_px=640, height_px=360, supersample=1)))
    proc = run_lane("image", src, dst, "--json")
    assert proc.returncode == 0, proc.stderr
    record = json.loads(proc.stdout)
    assert record["index"] == 0 and "status" in record
    out = cv2.imread(str(dst))
    assert out.shape == (360, 640, 3)
    assert (out != cv2.imread(str(src))).any()


@pytest.mark.parametrize("args, message", [
    (["video", "{missing}", "{tmp}/o.mp4"], "error: no such file: {missing}"),
    (["video", "{text}", "{tmp}/o.mp4"],  # ffmpeg tries MP4 for a .mp4 name and finds no index
     "error: notes.mp4 is not a readable video (no MP4/MOV index (moov atom): the file is truncated "
     "or not a video)"),
    (["video", "{textmkv}", "{tmp}/o.mp4"],
     "error: notes.mkv is not a readable video (Invalid data found when processing input)"),
    (["video", "{clip}", "{tmp}/o.mp4", "--telemetry", "{tmp}/t.txt"],
     "error: --telemetry must end in .json or .csv, got t.txt"),
    (["video", "{clip}", "{tmp}/o.mp4", "--config", "{tmp}/nope.json"], "error: no such config file: {tmp}/nope.json"),
    (["video", "{clip}", "{tmp}/o.mp4", "--config", "{badconfig}"], "error: unknown key(s) in `config`: colour"),
    (["video", "{clip}", "{tmp}/o.mp4", "--camera", "{badconfig}"],
     "error: {badconfig} is not a camera calibration file ('camera_matrix')"),
    (["video", "{clip}", "{tmp}/no/such/dir/o.mp4"], "error: no such folder for OUT: {tmp}/no/such/dir"),
    (["video", "{clip}", "{clip}"], "error: OUT must differ from IN"),
    (["image", "{missing}", "{tmp}/o.png"], "error: no such file: {missing}"),
    (["image", "{text}", "{tmp}/o.png"], "error: cannot read {text} as an image"),
    (["calibrate", "{tmp}/none", "--out", "{tmp}/c.json"], "error: no such folder: {tmp}/none"),
])
def test_user_mistakes_are_one_line(clip, tmp_path, args, message):
    text = tmp_path / "notes.mp4"
    text.write_text("hello\n" * 100)
    textmkv = tmp_path / "notes.mkv"
    textmkv.write_text("hello\n" * 100)
    badconfig = tmp_path / "bad.json"
    badconfig.write_text('{"colour": 1}')
    names = {"tmp": tmp_path, "missing": tmp_path / "missing.mp4", "text": text, "textmkv": textmkv, "clip": clip,
             "badconfig": badconfig}
    proc = run_lane(*[a.format(**names) for a in args])
    assert proc.returncode == 1
    assert proc.stderr == message.format(**names) + "\n"
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o.mp4").exists()


def test_an_unknown_preset_is_refused_before_any_work(clip, tmp_path):
    proc = run_lane("video", str(clip), str(tmp_path / "o.mp4"), "--preset", "bogus")
    assert proc.returncode == 2                       # argparse's usage error
    assert "argument --preset: invalid choice: 'bogus'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o.mp4").exists()


@pytest.mark.slow   # a real process and a signal or a whole job: seconds each
@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_interrupt_stops_ffmpeg_and_leaves_no_file(tmp_path, signame):
    import signal
    import time

    import psutil

    from tests.media import make_clip

    clip = make_clip(tmp_path / "long.mp4", size=(1280, 720), frames=400)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "lane", "video", str(clip), str(out_dir / "o.mp4")],
                            cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        # wait until the encoder has started writing (its temporary file exists)
        for _ in range(600):
            if list(out_dir.iterdir()) or proc.poll() is not None:
                break
            time.sleep(0.05)
        kids = psutil.Process(proc.pid).children()
        assert kids, "the ffmpeg processes should be running"
        proc.send_signal(getattr(signal, signame))
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and err == "interrupted\n"
    assert list(out_dir.iterdir()) == []
    psutil.wait_procs(kids, timeout=10)
    assert not [k for k in kids if k.is_running() and k.status() != psutil.STATUS_ZOMBIE]
