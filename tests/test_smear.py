"""The frame's smear (geometry.smear): direction and length of motion blur, and what it does
to the lines the VP is voted from."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from lane.evaluation.conditions import parse_condition
from lane.geometry.smear import NO_SMEAR, Smear, frame_smear, lane_edge_blur_px, row_smear_px, smear_from_blurs

SHARP = 0.0025   # the config's vp_smear_sharp_frac / smear_sharp_frac


def _scene(w: int, h: int, seed: int = 0) -> np.ndarray:
    """Discs of every size and level on grey: edges in every direction, as a road scene has."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 100, np.uint8)
    for _ in range(w * h // 2000):
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        cv2.circle(img, (x, y), int(rng.integers(2, max(3, w // 60))), int(rng.integers(20, 235)), -1,
                   lineType=cv2.LINE_AA)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)


def _smear_of(bgr: np.ndarray, spec: str) -> Smear:
    gray = cv2.cvtColor(parse_condition(spec).apply(bgr, key="scene"), cv2.COLOR_BGR2GRAY)
    return frame_smear(gray, sharp_anisotropy_frac=SHARP)


def _angle_apart_deg(a: float, b: float) -> float:
    d = abs(a - b) % math.pi
    return math.degrees(min(d, math.pi - d))


@pytest.mark.parametrize("size", [(640, 240), (1640, 400)])
@pytest.mark.parametrize("angle,length", [(0, 0.012), (90, 0.012), (30, 0.016), (135, 0.012)])
def test_a_smear_is_read_in_its_direction_and_length(size, angle, length):
    w, h = size
    sm = _smear_of(_scene(w, h), f"motion:length={length},angle={angle}")
    # the condition's angle counts up the image (y up); the measure's down it (y down)
    assert _angle_apart_deg(sm.angle_rad, math.radians(180 - angle)) < 10, math.degrees(sm.angle_rad)
    box_sigma = length * w / math.sqrt(12.0)        # a box of length L has sigma L / sqrt(12)
    assert 0.6 * box_sigma < sm.sigma_px < 1.6 * box_sigma, (sm.sigma_px, box_sigma)   # measured 0.9-1.35


@pytest.mark.parametrize("spec", ["exposure:stops=0", "blur:sigma=0.003", "noise:sigma=10", "jpeg:quality=20"])
def test_sharp_or_defocused_frames_read_no_smear(spec):
    w, h = 960, 300
    sm = _smear_of(_scene(w, h, seed=1), spec)
    assert sm.sigma_px == 0.0, sm
    if spec.startswith("blur"):
        assert sm.defocus_px > 0.6 * 0.003 * w     # defocus is every direction's blur (measured ~1.3 of it)


def test_the_fit_of_four_directions():
    # d^2 + s^2 cos^2(phi - theta) sampled at 0, 45, 90, 135 degrees gives theta, s and d back
    d, s, theta = 1.0, 3.0, math.radians(60)
    blurs = tuple(math.sqrt(d * d + (s * math.cos(p - theta)) ** 2) for p in np.radians([0, 45, 90, 135]))
    sm = smear_from_blurs(blurs, sharp_anisotropy_px=0.0)
    assert sm.angle_rad == pytest.approx(theta, abs=1e-6)
    assert sm.sigma_px == pytest.approx(s, rel=1e-6) and sm.defocus_px == pytest.approx(d, rel=1e-6)
    assert smear_from_blurs(blurs, sharp_anisotropy_px=3.5).sigma_px == 0.0   # within sharp footage's


def test_what_a_smear_does_to_lines():
    along_rows, up_down = Smear(0.0, 2.0, 1.0), Smear(0.5 * math.pi, 2.0, 1.0)
    # along the rows: every line is moved along the rows by the full smear; a vertical line's
    # edges are across it, a horizontal line's not at all
    assert row_smear_px(along_rows, math.radians(45)) == pytest.approx(2.0)
    assert row_smear_px(up_down, 0.5 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert row_smear_px(up_down, math.radians(45)) == pytest.approx(2.0)
    assert row_smear_px(NO_SMEAR, math.radians(45)) == 0.0
    # the ~45 degree lines the VP votes on: up and down blurs their edges as much as along the rows
    assert lane_edge_blur_px(up_down) == pytest.approx(lane_edge_blur_px(along_rows))
    assert lane_edge_blur_px(Smear(math.radians(45), 2.0, 1.0)) < lane_edge_blur_px(up_down)
    assert lane_edge_blur_px(Smear(0.0, 0.0, 1.0)) == pytest.approx(1.0)


@pytest.mark.parametrize("size,road,length", [((960, 540), (195, 197, 197), 0.012), ((1280, 720), (185, 187, 187), 0.010)])
def test_a_smeared_faint_road_still_gives_its_vanishing_point(size, road, length):
    # Pale concrete with white lines, smeared along the rows: the frame's strongest edges (the
    # horizon, the lines' far ends) read no blurrier than sharp footage, so the vote's Canny
    # thresholds stayed sharp and the smeared lines gave no VP. The retry at the lines' blur
    # (vp_follows_smear) finds it within a few px (measured 2 px at both sizes).
    import dataclasses

    from lane.config import LaneConfig
    from lane.geometry.horizon import estimate_geometry
    from tests.synthetic import SyntheticRoad, draw_road

    w, h = size
    spec = SyntheticRoad(width_px=w, height_px=h, road_bgr=road)
    frame = parse_condition(f"motion:length={length},angle=0").apply(draw_road(spec), key="syn")
    cfg = LaneConfig().geometry
    found = estimate_geometry(frame, cfg=cfg)
    assert found.source == "auto"
    vx, vy = spec.vanishing_point()
    assert math.hypot(found.vanishing_point[0] - vx, found.vanishing_point[1] - vy) < 0.01 * w
    assert estimate_geometry(frame, cfg=dataclasses.replace(cfg, vp_follows_smear=False)).source == "default"


@pytest.mark.parametrize("spec", ["exposure:stops=0", "blur:sigma=0.003"])
def test_an_unsmeared_frame_votes_as_before(spec):
    # no smear, no second vote: the sharp pale road gives no VP and keeps none, the defocused one
    # keeps the VP it gives
    import dataclasses

    from lane.config import LaneConfig
    from lane.geometry.horizon import estimate_geometry
    from tests.synthetic import SyntheticRoad, draw_road

    road = SyntheticRoad(width_px=960, height_px=540, road_bgr=(195, 197, 197))
    frame = parse_condition(spec).apply(draw_road(road), key="syn")
    cfg = LaneConfig().geometry
    on, off = estimate_geometry(frame, cfg=cfg), estimate_geometry(frame, cfg=dataclasses.replace(cfg, vp_follows_smear=False))
    assert (on.source, on.vanishing_point) == (off.source, off.vanishing_point)
