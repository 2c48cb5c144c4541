"""The far field (lane/lines/farfield.py) on rendered frames with the true view, and its fit."""

from __future__ import annotations

import numpy as np
import pytest

from lane.config import LaneConfig
from lane.geometry.road import apply_homography, build_geometry
from lane.io.yuv import I420Frame
from lane.lines.farfield import _fit, far_field
from tests.synthetic import SyntheticRoad, draw_road

CFG = LaneConfig()


def _view(spec: SyntheticRoad):
    """The true metric view of a rendered road and the near-field fits of its two lines."""
    geometry = build_geometry((spec.width_px, spec.height_px), spec.vanishing_point(), cfg=CFG.geometry,
                              bottom_y=spec.height_px - 0.5, lane_width_px=spec.bottom_lane_width_px())
    rows = np.linspace(spec.height_px - 1.0, 0.8 * spec.height_px, 6)     # the straight near road
    fits = []
    for xs in spec.line_x_at_rows(rows):
        bev = apply_homography(geometry.bev_from_image, np.column_stack([xs, rows]))
        b, c = np.polyfit(bev[:, 1], bev[:, 0], 1)
        fits.append((0.0, float(b), float(c)))
    return geometry, tuple(fits)


@pytest.mark.parametrize("size", [(1280, 720), (960, 540)])
@pytest.mark.parametrize("curvature", [1 / 400, -1 / 500, 0.0])
def test_bend_beyond_the_view_is_measured_with_its_sign(size, curvature):
    spec = SyntheticRoad(width_px=size[0], height_px=size[1], seed=2, bend_at_m=45.0 if curvature else None,
                         curvature_per_m=curvature)
    geometry, fits = _view(spec)
    far = far_field(I420Frame.from_bgr(draw_road(spec)), geometry, fits, cfg=CFG.far_field)
    assert far is not None and far.n_points >= CFG.far_field.min_points
    if curvature == 0.0:
        assert far.curvature_per_m == 0.0 and far.bend_m is None       # measured straight
    else:
        # sign always; size within 25 % (measured 0.86-0.98 of the truth: paint a few px wide at
        # 60-90 m); the bend start on its 10 m grid
        assert np.sign(far.curvature_per_m) == np.sign(curvature)
        assert abs(far.curvature_per_m / curvature - 1.0) < 0.25, far
        assert abs(far.bend_m - 45.0) <= 15.0, far


def test_a_car_ahead_stops_the_search():
    spec = SyntheticRoad(seed=2, bend_at_m=45.0, curvature_per_m=1 / 400)
    geometry, fits = _view(spec)
    frame = I420Frame.from_bgr(draw_road(spec))
    full = far_field(frame, geometry, fits, cfg=CFG.far_field)
    near = far_field(frame, geometry, fits, cfg=CFG.far_field, stop_m=50.0)
    assert full is not None and (near is None or near.n_points < full.n_points)
    assert far_field(frame, geometry, (None, None), cfg=CFG.far_field) is None


def test_the_bend_grid_is_the_joint_least_squares():
    """All bend starts solved at once (Schur complement) = each start's own least squares."""
    rng = np.random.default_rng(4)
    z_edge, k_true, zb_true = 35.0, 1 / 350, 55.0
    lines = []
    for e0, e1 in ((0.2, 0.01), (-0.1, -0.02)):
        z = np.sort(rng.uniform(36.0, 90.0, 30))
        e = e0 + e1 * (z - z_edge) + 0.5 * k_true * np.maximum(z - zb_true, 0.0) ** 2 + rng.normal(0, 0.03, len(z))
        lines.append((z, e))
    k, zb, rms = _fit(lines, z_edge, cfg=CFG.far_field)
    assert zb == pytest.approx(zb_true) and k == pytest.approx(k_true, rel=0.1)
    # the same start solved directly
    z = np.concatenate([zl for zl, _ in lines])
    y = np.concatenate([el for _, el in lines])
    a = np.zeros((len(z), 5))
    a[:30, 0], a[30:, 2] = 1.0, 1.0
    a[:30, 1], a[30:, 3] = lines[0][0] - z_edge, lines[1][0] - z_edge
    a[:, 4] = 0.5 * np.maximum(z - zb, 0.0) ** 2
    sol, *_ = np.linalg.lstsq(a, y, rcond=None)
    assert k == pytest.approx(sol[4], rel=1e-6)
    assert rms == pytest.approx(np.sqrt(np.mean((a @ sol - y) ** 2)), rel=1e-6)
    # a straight far field keeps no bend
    flat = [(zl, 0.1 + 0.01 * (zl - z_edge) + rng.normal(0, 0.03, len(zl))) for zl, _ in lines]
    assert _fit(flat, z_edge, cfg=CFG.far_field)[1] is None


def test_a_video_measures_the_far_field_every_other_frame_and_carries_it(monkeypatch):
    """With ``far_field.every`` 2 the far field is measured on every other frame with lines
    (the last result carried between), from the first frame again after a frame without."""
    import dataclasses

    import lane.tracking.ahead as ahead

    calls = []

    def fake(frame, geometry, fits, *, cfg, stop_m):
        calls.append(frame)
        return ("far", frame)

    monkeypatch.setattr(ahead, "far_field", fake)
    config = dataclasses.replace(CFG, far_field=dataclasses.replace(CFG.far_field, every=2))
    tracker = ahead.AheadTracker(config)
    fits = ((0.0, 0.0, 10.0), (0.0, 0.0, 20.0))
    got = [tracker.far_curvature(i, None, fits) for i in range(5)]
    assert calls == [0, 2, 4] and got == [("far", 0), ("far", 0), ("far", 2), ("far", 2), ("far", 4)]
    assert tracker.far_curvature(5, None, (None, None)) is None              # no lines: nothing carried
    assert tracker.far_curvature(6, None, fits) == ("far", 6) and calls[-1] == 6
    tracker.reset()
    assert tracker.far_curvature(7, None, fits) == ("far", 7)
