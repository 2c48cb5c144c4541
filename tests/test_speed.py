"""Ego speed from the road's motion (lane/motion/speed.py): the shift measurement on strips
with a known shift, and the estimator on a rendered drive seen through the true view (fast)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lane.config import LaneConfig, MotionConfig
from lane.geometry.road import build_geometry
from lane.io.yuv import I420Frame
from lane.motion.speed import SpeedEstimator, _window, prepare_strip, refine_shift, road_motion, strip_spectrum
from tests.synthetic import SyntheticRoad, drive

CFG = MotionConfig()


def _strips(shift_px: float, *, rows: int = 256, cols: int = 54, seed: int = 0):
    """Two prepared strips of one dashed road, the second moved ``shift_px`` rows towards the
    bottom: a dash near each end (where a window weighs least) and faint sensor noise."""
    rng = np.random.default_rng(seed)
    road = np.full((rows + 80, cols), 100.0, np.float32)
    road[10:70, 3:5] = 160.0           # a dash near the far end
    road[rows - 20:rows + 40, 3:5] = 160.0   # one leaving at the near end
    road[:, 48:50] = 170.0             # a solid line: does not move
    ys = np.arange(rows, dtype=np.float32)[:, None] + 40.0
    xs = np.broadcast_to(np.arange(cols, dtype=np.float32), (rows, cols))
    prev = cv2.remap(road, xs, np.broadcast_to(ys, (rows, cols)).astype(np.float32), cv2.INTER_LINEAR)
    cur = cv2.remap(road, xs, np.broadcast_to(ys - shift_px, (rows, cols)).astype(np.float32), cv2.INTER_LINEAR)
    out = []
    for s in (prev, cur):
        s = s + rng.normal(0.0, 1.0, s.shape).astype(np.float32)
        out.append(prepare_strip(s, cfg=CFG))
    return out


@pytest.mark.parametrize("shift", [6.3, 17.3, 25.8])
def test_known_shift_is_measured_to_a_tenth_of_a_px(shift):
    pa, pb = _strips(shift)
    first, across, response = road_motion(strip_spectrum(pa, CFG.window_taper), strip_spectrum(pb, CFG.window_taper),
                                          _GEOMETRY, cfg=CFG)
    assert response > CFG.min_response and abs(across) < 0.05
    # the first answer is pulled towards no shift (a dash in a taper weighs less once moved:
    # measured 0.3-1.0 px); the refinement on the aligned rows removes that (measured <= 0.06 px)
    assert first / _GEOMETRY.m_per_px < shift
    fine = refine_shift(pa, pb, first / _GEOMETRY.m_per_px, CFG.window_taper)
    assert fine == pytest.approx(shift, abs=0.1)
    for start in (shift - 1.5, shift + 1.5):          # from either side, a px and a half off
        assert refine_shift(pa, pb, start, CFG.window_taper) == pytest.approx(shift, abs=0.1)


def _refine_every_pass(pa, pb, along_px, taper):
    """refine_shift as it was: every pass aligns again, the same whole shift too."""
    from lane.motion import speed

    est = along_px
    for i in range(speed._REFINE_PASSES):
        k = int(round(est))
        rest = speed._aligned_rest(pa, pb, k, taper)
        if rest is None:
            return None if i == 0 else est
        new = k + rest
        if abs(new - est) < 0.25:
            return new
        est = new
    return est


@pytest.mark.parametrize("shift", [6.4, 17.3, 25.6])
def test_refinement_never_aligns_twice_at_one_shift_and_answers_the_same(shift, monkeypatch):
    """A pass that rounds to the whole shift the last pass aligned at would measure the same
    rest again (the same answer): refine_shift stops there instead, with the very same answer."""
    from lane.motion import speed

    pa, pb = _strips(shift)
    starts = [shift - 1.5, float(round(shift)), shift, shift + 1.5]
    expected = [_refine_every_pass(pa, pb, s, CFG.window_taper) for s in starts]
    aligned = []
    real = speed._aligned_rest
    monkeypatch.setattr(speed, "_aligned_rest", lambda a, b, k, t: aligned.append(k) or real(a, b, k, t))
    for start, want in zip(starts, expected):
        aligned.clear()
        assert refine_shift(pa, pb, start, CFG.window_taper) == want
        assert all(a != b for a, b in zip(aligned, aligned[1:]))
        assert aligned


def test_window_is_flat_across_and_tapers_along():
    w = _window(200, 50, 0.4)
    assert np.all(w == w[:, :1])                      # columns weigh alike: a dash at the side counts
    assert w[0, 0] < 0.01 and w[-1, 0] < 0.01 and np.all(w[45:155, 0] == 1.0)
    assert np.all(np.diff(w[:100, 0]) >= 0)


def test_blank_road_has_no_speed():
    flat = np.full((256, 54), 100.0, np.float32) + np.random.default_rng(1).normal(0, 0.3, (256, 54)).astype(np.float32)
    assert prepare_strip(flat, cfg=CFG) is None


_SPEC = SyntheticRoad(seed=11)
_GEOMETRY = build_geometry((_SPEC.width_px, _SPEC.height_px), _SPEC.vanishing_point(), cfg=LaneConfig().geometry,
                           bottom_y=_SPEC.height_px - 0.5, lane_width_px=_SPEC.bottom_lane_width_px())


@pytest.mark.parametrize("speed", [12.0, 27.0, 38.0])
def test_speed_of_a_rendered_drive_through_the_true_view(speed):
    est = SpeedEstimator(CFG)
    got = []
    for frame, truth in drive(_SPEC, 24, speed_mps=speed, fps=25.0):
        v, conf = est.update(I420Frame.from_bgr(frame), _GEOMETRY, dt_s=1 / 25.0)
        if v is not None:
            got.append((v, conf))
    assert len(got) >= 20                             # every frame after the first pair
    err = np.array([abs(v / speed - 1.0) for v, _ in got])
    # the true metric view: only the measurement's own error is left (measured max 1.7 %)
    assert err.max() <= 0.025, err.max()
    assert all(0.0 < c <= 1.0 for _, c in got)


def test_a_changed_view_or_a_close_car_gives_no_speed():
    est = SpeedEstimator(CFG)
    frames = [I420Frame.from_bgr(f) for f, _ in drive(_SPEC, 4, speed_mps=25.0, fps=25.0)]
    assert est.update(frames[0], _GEOMETRY, dt_s=0.04) == (None, 0.0)     # no pair yet
    assert est.update(frames[1], _GEOMETRY, dt_s=0.04)[0] is not None
    other = build_geometry((_SPEC.width_px, _SPEC.height_px), _SPEC.vanishing_point(), cfg=LaneConfig().geometry,
                           bottom_y=_SPEC.height_px - 0.5, lane_width_px=_SPEC.bottom_lane_width_px() * 1.02)
    assert est.update(frames[2], other, dt_s=0.04) == (None, 0.0)         # re-aimed view: no pair
    # a vehicle 12 m ahead leaves under min_strip_m of road in the strip
    assert est.update(frames[3], other, dt_s=0.04, clear_m=12.0) == (None, 0.0)
