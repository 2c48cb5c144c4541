"""A streak (motion blur, shake) measured as a box and taken out along its direction
(geometry.smear.box_length_px / frame_box_smear, io.desmear)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from lane.config import LaneConfig
from lane.evaluation.conditions import parse_condition
from lane.geometry.smear import box_length_px, frame_box_smear, frame_smear
from lane.io.desmear import desmear_kernel, desmeared
from lane.io.frames import BgrFrame
from tests.test_smear import SHARP, _scene

CFG = LaneConfig().threshold


def _gray(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


def _streak_px(length: float, w: int) -> int:
    return max(1, round(length * w)) | 1      # the condition's box: odd, centred


def _box(gray: np.ndarray) -> tuple[float, float]:
    return frame_box_smear(gray, sharp_anisotropy_frac=SHARP, max_frac=CFG.desmear_max_frac,
                           agree=tuple(CFG.desmear_agree), min_prominence=CFG.desmear_min_prominence)


@pytest.mark.parametrize("size", [(640, 360), (1640, 400)])
@pytest.mark.parametrize("angle,length", [(0, 0.012), (90, 0.012), (45, 0.012), (0, 0.02), (135, 0.012), (60, 0.012)])
def test_a_streak_is_read_as_its_box_length(size, angle, length):
    # (a diagonal streak's cepstral peak is the weakest: 3.5 deviations at 640 px, 5.5-8.5 at 1640;
    # at 640x240 a 0.016 one at 135 degrees stands 2 out and is left alone, as defocus is)
    w, h = size
    gray = _gray(parse_condition(f"motion:length={length},angle={angle}").apply(_scene(w, h), key="scene"))
    sm = frame_smear(gray, sharp_anisotropy_frac=SHARP)
    # the cepstrum along the measured direction finds the streak's length to a px or two
    assert abs(box_length_px(gray, sm.angle_rad, max_px=0.04 * w) - _streak_px(length, w)) <= 2
    found, direction = _box(gray)
    assert abs(found - _streak_px(length, w)) <= 2, found
    d = abs(direction - math.radians(180 - angle)) % math.pi
    assert math.degrees(min(d, math.pi - d)) < 10


@pytest.mark.parametrize("size", [(640, 240), (1640, 400)])
@pytest.mark.parametrize("spec", ["exposure:stops=0", "blur:sigma=0.003", "blur:sigma=0.004", "lowres:scale=0.35",
                                  "noise:sigma=10", "jpeg:quality=20"])
def test_frames_without_a_streak_are_left_alone(size, spec):
    # sharp, defocused (no sinc zeros: the cepstrum's pick is not the gradients' smear), upscaled
    # (a resampling grid gives a cepstral peak the gradients do not confirm), noisy, blocky
    w, h = size
    gray = _gray(parse_condition(spec).apply(_scene(w, h, seed=1), key="scene"))
    assert _box(gray) == (0.0, 0.0)


@pytest.mark.parametrize("angle", [0, 45, 90, 120])
def test_the_inverse_brings_a_streaked_frame_back(angle):
    w, h = 960, 300
    sharp = _scene(w, h, seed=2)
    streaked = parse_condition(f"motion:length=0.012,angle={angle}").apply(sharp, key="scene")
    length, direction = _box(_gray(streaked))
    assert length > 0
    back = desmeared(BgrFrame(streaked), length, direction, reg=CFG.desmear_reg).data
    inner = (slice(40, h - 40), slice(40, w - 40))       # away from the replicated borders

    def err(img):
        return float(np.sqrt(np.mean((img[inner].astype(np.float64) - sharp[inner]) ** 2)))

    assert err(back) < 0.8 * err(streaked), (err(back), err(streaked))   # measured 0.66 (0, 90), 0.71 (45, 120)
    k = desmear_kernel(length, direction, reg=CFG.desmear_reg)
    assert k.sum() == pytest.approx(1.0, abs=1e-5) and k.shape[0] % 2 == 1 and k.shape[1] % 2 == 1


def test_no_streak_no_change():
    frame = BgrFrame(_scene(320, 120))
    assert desmeared(frame, 0.0, 0.3, reg=CFG.desmear_reg) is frame


def test_motion_blurred_shared_frames(shared_data: Path):
    """The suite's motion blur row: 0.756 on TuSimple, and CULane's longest streak 0.43, before
    the streak was taken out (0.864 / 0.758 since; 0.888 with the weak dots ramped in, 0.8996 with
    the dot test reading the blur before the inverse, goal 0.90)."""
    from lane.evaluate import evaluate_conditions
    from lane.evaluation.labels import read_ground_truth

    ts = shared_data / "tusimple"
    rows = evaluate_conditions(read_ground_truth(ts / "labels.json", ts), ts,
                               [parse_condition("motion:length=0.012,angle=0"), parse_condition("motion:length=0.012,angle=45")],
                               seed=0, time_limit=False)
    assert rows[0]["ego"]["accuracy"] >= 0.895, rows[0]
    assert rows[1]["ego"]["accuracy"] >= 0.90, rows[1]
    cu = shared_data / "culane"
    rows = evaluate_conditions(read_ground_truth(cu), cu, [parse_condition("motion:length=0.02,angle=0")],
                               seed=0, time_limit=False)
    assert rows[0]["ego"]["accuracy"] >= 0.70, rows[0]


@pytest.mark.parametrize("size", [(960, 300), (1280, 720)])
def test_the_dot_test_reads_the_blur_of_the_frame_before_its_streak_was_taken_out(size, monkeypatch):
    # The inverse gives the edges their steepness back, so the desmeared frame reads about as
    # sharp as the sharp reference (0.89-0.99x here; TuSimple 8260 0.96-0.98x) and would get no
    # weak dot test; a dot a few px across lost most of its contrast to the streak all the same.
    # The pipeline hands every lane measurement the frame as it came (after the deblock and
    # denoise, before the inverse), and the dot test's blur read on it is the streak's (1.6-1.7x).
    import lane.pipeline as pipeline_module
    from lane.markings.cues import _dot_blur_px, weak_dot_share
    from lane.pipeline import LanePipeline

    w, h = size
    sharp = _scene(w, h, seed=2)
    streaked = parse_condition("motion:length=0.012,angle=0").apply(sharp, key="scene")
    seen = []
    real = pipeline_module.measure_lane

    def spy(frame, geometry, **kw):
        seen.append((frame, kw.get("unsmeared")))
        return real(frame, geometry, **kw)

    monkeypatch.setattr(pipeline_module, "measure_lane", spy)
    LanePipeline(LaneConfig()).process(streaked)
    assert seen and all(un is not None and np.array_equal(un.to_bgr(), streaked) for _, un in seen)
    ref = CFG.cue_sharp_blur_frac * w
    desmeared_frame = seen[0][0]
    assert weak_dot_share(_dot_blur_px(desmeared_frame, 0), ref, cfg=CFG) > CFG.dot_weak_share + 0.1
    assert weak_dot_share(_dot_blur_px(seen[0][1], 0), ref, cfg=CFG) == pytest.approx(CFG.dot_weak_share)
    # a frame with no streak is measured as it is, and its dot test reads its own blur
    seen.clear()
    LanePipeline(LaneConfig()).process(sharp)
    assert seen and all(un is None for _, un in seen)


def test_a_video_frame_stays_a_video_frame():
    from lane.io.yuv import I420Frame

    sharp = _scene(640, 240, seed=3)
    streaked = parse_condition("motion:length=0.016,angle=0").apply(sharp, key="scene")
    length, direction = _box(_gray(streaked))
    back = desmeared(I420Frame.from_bgr(streaked), length, direction, reg=CFG.desmear_reg)
    assert isinstance(back, I420Frame) and back.size == (640, 240)
    y_sharp = I420Frame.from_bgr(sharp).y.astype(np.float64)
    y_streaked = I420Frame.from_bgr(streaked).y.astype(np.float64)
    inner = (slice(30, 210), slice(30, 610))
    assert np.sqrt(np.mean((back.y[inner] - y_sharp[inner]) ** 2)) < 0.8 * np.sqrt(np.mean((y_streaked[inner] - y_sharp[inner]) ** 2))


@pytest.mark.parametrize("size", [(640, 360), (1280, 720), (720, 1280)])
def test_a_sharp_drawn_road_is_no_streak(size):
    # a drawn road's few edge directions read as a smear to the gradient measure (720x1280:
    # sigma 3.1 px at 99 degrees) and its cepstrum's pick agrees within 2x, but the pick is no
    # clear peak (1.0-2.1 median deviations): left as it is, the pipeline measures it as before
    from tests.synthetic import SyntheticRoad, draw_road

    w, h = size
    frame = draw_road(SyntheticRoad(width_px=w, height_px=h))
    assert _box(_gray(frame)[int(0.25 * h):]) == (0.0, 0.0)

