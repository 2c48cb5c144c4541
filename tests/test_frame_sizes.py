"""Every frame size from 1x1 up: the pipeline and the whole video path never raise, and the
web refuses videos under the documented minimum with 422 naming it.

Videos are real files made by the bundled ffmpeg (raw BGR in AVI, which takes any size).
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from lane.annotate import annotate_video
from lane.io.video import ffmpeg_exe, probe_video
from lane.pipeline import LanePipeline
from tests.webhelpers import Api, make_app
from web.uploads import MIN_SIDE_PX

pytest_plugins = ("tests.webfixtures",)

SEED = 9
# odd and even, below and around every size where a layout rule changes (pads, insets, panels)
SIDES = (1, 2, 3, 5, 8, 15, 16, 17, 31, 33, 63, 64, 65, 97)
VIDEO_SIZES = [(w, h) for w in (1, 2, 3, 15, 16, 17, 33, 65) for h in (1, 2, 5, 16, 17, 36)]


def make_video(path: Path, w: int, h: int, frames: int = 5) -> Path:
    subprocess.run([ffmpeg_exe(), "-v", "error", "-y", "-f", "lavfi", "-i", f"testsrc=size={w}x{h}:rate=10",
                    "-frames:v", str(frames), "-c:v", "rawvideo", "-pix_fmt", "bgr24", str(path)],
                   check=True, capture_output=True, timeout=60)
    return path


@pytest.mark.slow
def test_pipeline_takes_every_frame_size(tmp_path):
    rng = np.random.default_rng(SEED)
    for w in SIDES:
        for h in SIDES:
            pipeline = LanePipeline()
            for _ in range(2):
                result = pipeline.process(rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
            assert result is not None, (w, h)


@pytest.mark.slow
def test_video_path_takes_every_frame_size(tmp_path):
    for w, h in VIDEO_SIZES:
        src = make_video(tmp_path / f"in{w}x{h}.avi", w, h)
        info = probe_video(src)
        assert (info.width, info.height) == (w, h)
        summary = annotate_video(src, tmp_path / f"out{w}x{h}.mp4")
        out = probe_video(tmp_path / f"out{w}x{h}.mp4")
        # odd sides are padded by one pixel for yuv420p, nothing else changes
        assert (out.width, out.height) == (w + w % 2, h + h % 2), (w, h)
        assert summary is not None


@pytest.mark.parametrize("w,h,accepted", [(16, 16, False), (MIN_SIDE_PX - 1, 200, False),
                                           (200, MIN_SIDE_PX - 1, False), (MIN_SIDE_PX, MIN_SIDE_PX, True)])
def test_uploads_under_the_minimum_size_are_422_naming_it(tmp_path, w, h, accepted):
    api = Api(make_app(tmp_path / "data").test_client())
    response = api.upload(make_video(tmp_path / "v.avi", w, h), name="tiny.avi")
    if accepted:
        assert response.status_code == 202, response.get_json()
        return
    assert response.status_code == 422, response.get_json()
    error = response.get_json()["error"]
    assert error["code"] == "too_small"
    assert f"{w}x{h}" in error["message"] and f"at least {MIN_SIDE_PX} px" in error["message"]
    assert list((tmp_path / "data" / "jobs").iterdir()) == []
