"""The default pipeline on every real image and video in ../shared/data: never an exception."""

from __future__ import annotations

import json
import subprocess
import sys
import traceback
from pathlib import Path

import cv2
import pytest

from lane import FrameResult, LanePipeline

pytestmark = pytest.mark.slow

VIDEO_FRAMES = 100          # enough for the tracker to settle and be exercised, still quick
IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png"}


def images_under(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES)


def test_every_image_runs_without_exception(shared_data: Path):
    paths = images_under(shared_data / "images")
    assert len(paths) >= 40, f"expected the shared images, found {len(paths)}"
    failures = []
    for path in paths:
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        assert frame is not None, f"cannot decode {path}"
        try:
            res = LanePipeline().process(frame)     # a still: fresh pipeline, nothing learnt
        except Exception:  # noqa: BLE001 - collected so one run names every failing image
            failures.append(f"{path.relative_to(shared_data)}:\n{traceback.format_exc()}")
            continue
        assert isinstance(res, FrameResult)
    assert not failures, "\n".join(failures)


def test_chessboards_are_not_detected(shared_data: Path):
    paths = images_under(shared_data / "images" / "carnd_advanced" / "camera_cal")
    assert len(paths) == 20
    detected = [p.name for p in paths
                if LanePipeline().process(cv2.imread(str(p), cv2.IMREAD_COLOR)).detected]
    assert detected == [], f"lane reported on chessboard shots: {detected}"


@pytest.mark.parametrize("name", [
    "carnd_p1_solidWhiteRight.mp4",
    "carnd_adv_project_video_shadow_segment.mp4",
    "carnd_p1_challenge_720x576.mp4",
])
def test_video_first_frames_run_without_exception(shared_data: Path, name: str):
    cap = cv2.VideoCapture(str(shared_data / "videos" / name))
    assert cap.isOpened(), f"cannot open {name}"
    pipe = LanePipeline()
    try:
        n = 0
        while n < VIDEO_FRAMES:
            ok, frame = cap.read()
            if not ok:
                break
            res = pipe.process(frame)
            assert res.image_size == (frame.shape[1], frame.shape[0])
            n += 1
    finally:
        cap.release()
    assert n == VIDEO_FRAMES, f"{name}: only {n} frames decoded"


def test_survey_script_reports_every_video_and_folder(shared_data: Path):
    script = Path(__file__).resolve().parent.parent / "bench" / "survey.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--data", str(shared_data), "--max-frames", "20", "--json"],
        capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    report = json.loads(proc.stdout)
    assert sorted(v["name"] for v in report["videos"]) == sorted(
        p.name for p in (shared_data / "videos").glob("*.mp4"))
    assert all(v["frames"] == 20 and v["exceptions"] == 0 for v in report["videos"])
    folders = {f["name"]: f for f in report["image_folders"]}
    assert folders["carnd_advanced/camera_cal"]["count"] == 20
    assert report["failures"] == []
