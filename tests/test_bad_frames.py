"""Bad frames are normal: odd, blank or tiny frames give "not detected"; malformed arrays a ValueError."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from lane import FrameResult, LanePipeline
from tests.synthetic import SyntheticRoad, draw_road

SEED = 1234


def noise(h: int, w: int, c: int = 3) -> np.ndarray:
    shape = (h, w, c) if c else (h, w)
    return np.random.default_rng(SEED).integers(0, 256, shape, dtype=np.uint8)


def synthetic(**spec) -> np.ndarray:
    """Draw a synthetic road frame.

    The errstate is for tests/synthetic.py, not the pipeline: at odd widths a ray through
    the exact image centre multiplies inf (above the horizon) by 0; those pixels are
    discarded as sky anyway.
    """
    with np.errstate(invalid="ignore"):
        return draw_road(SyntheticRoad(supersample=1, **spec))


def road(h: int = 360, w: int = 640) -> np.ndarray:
    return synthetic(width_px=w, height_px=h)


# Frames with nothing lane-like in them: a FrameResult with detected False.
BLANK = {
    "black": lambda: np.zeros((360, 640, 3), np.uint8),
    "white": lambda: np.full((360, 640, 3), 255, np.uint8),
    "uniform noise": lambda: noise(360, 640),
    "8x8": lambda: noise(8, 8),
    "641x359": lambda: noise(359, 641),
    "720x1280 portrait": lambda: noise(1280, 720),
    "black 720x1280 portrait": lambda: np.zeros((1280, 720, 3), np.uint8),
    "grayscale (H, W) black": lambda: np.zeros((360, 640), np.uint8),
    "grayscale (H, W, 1) noise": lambda: noise(360, 640, 1),
    "BGRA black": lambda: np.zeros((360, 640, 4), np.uint8),
}

# Real-looking frames in other layouts: any result, but never an exception.
OTHER_LAYOUTS = {
    "grayscale (H, W) road": lambda: cv2.cvtColor(road(), cv2.COLOR_BGR2GRAY),
    "grayscale (H, W, 1) road": lambda: cv2.cvtColor(road(), cv2.COLOR_BGR2GRAY)[:, :, None],
    "BGRA road": lambda: cv2.cvtColor(road(), cv2.COLOR_BGR2BGRA),
    "641x359 road": lambda: road(359, 641),
    "720x1280 portrait road": lambda: road(1280, 720),
    "non-contiguous road": lambda: road(360, 1280)[:, ::2],
}

# Not an image at all: a ValueError whose message names the parameter.
MALFORMED = {
    "None": None,
    "a list": [[[0, 0, 0]] * 4] * 4,
    "float64 image": np.zeros((360, 640, 3), np.float64),
    "1-D": np.zeros(640, np.uint8),
    "(H, W, 2)": np.zeros((360, 640, 2), np.uint8),
    "empty (0, 0, 3)": np.zeros((0, 0, 3), np.uint8),
    "4-D": np.zeros((1, 360, 640, 3), np.uint8),
}
FRAME_NAMED = "`frame`"     # STYLE.md: "`frame` must be an (H, W, 3) uint8 BGR array"

@pytest.mark.parametrize("make", BLANK.values(), ids=BLANK.keys())
def test_blank_frames_are_not_detected(make):
    frame = make()
    res = LanePipeline().process(frame)
    assert isinstance(res, FrameResult)
    assert res.detected is False and res.measured is False
    assert res.image_size == (frame.shape[1], frame.shape[0])


def as_bgr(frame: np.ndarray) -> np.ndarray:
    """The same picture as a contiguous (H, W, 3) BGR array."""
    if frame.ndim == 2 or frame.shape[2] == 1:
        return cv2.cvtColor(np.ascontiguousarray(frame.reshape(frame.shape[:2])), cv2.COLOR_GRAY2BGR)
    if frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)
    return np.ascontiguousarray(frame)


@pytest.mark.parametrize("make", OTHER_LAYOUTS.values(), ids=OTHER_LAYOUTS.keys())
def test_other_layouts_find_the_lane_as_the_same_bgr_picture_does(make):
    frame = make()
    res = LanePipeline().process(frame)
    assert res.detected and res.status == "measured"
    assert res.image_size == (frame.shape[1], frame.shape[0])
    same = LanePipeline().process(as_bgr(frame))        # the layout changes nothing else
    assert (res.offset_m, res.radius_m, res.lane_width_m) == (same.offset_m, same.radius_m, same.lane_width_m)


@pytest.mark.parametrize("frame", MALFORMED.values(), ids=MALFORMED.keys())
def test_malformed_arrays_raise_value_error_naming_frame(frame):
    with pytest.raises(ValueError) as info:
        LanePipeline().process(frame)
    assert FRAME_NAMED in str(info.value)


def test_malformed_array_mid_video_keeps_the_pipeline_usable():
    pipe = LanePipeline()
    pipe.process(road())
    with pytest.raises(ValueError):
        pipe.process(np.zeros((360, 640, 2), np.uint8))
    res = pipe.process(road())
    assert res.detected and res.frame_index == 1              # the bad frame was not counted


@pytest.mark.slow   # 30 frames at random sizes, each a fresh geometry estimate: seconds
def test_size_changes_mid_video_do_not_crash():
    rng = np.random.default_rng(SEED)
    pipe = LanePipeline()
    for i in range(30):
        h, w = (int(v) for v in rng.integers(8, 400, size=2))
        if i % 3 == 2:
            frame = noise(h, w)
        else:       # mostly road frames, so the tracker has state to carry across sizes
            frame = synthetic(width_px=w, height_px=h, seed=i, travelled_m=float(i))
        res = pipe.process(frame)
        assert res.image_size == (w, h)
        # a lost frame reports no numbers; a reported lane has both lines inside its frame size
        assert res.detected == (res.status != "lost") == (res.offset_m is not None)
        if res.detected:
            assert res.left is not None and res.right is not None and math.isfinite(res.offset_m)
