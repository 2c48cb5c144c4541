"""Benchmark rows beyond a line's drawn far end: continued towards the horizon, never past it."""

from __future__ import annotations

import numpy as np
import pytest

from lane.config import GeometryConfig
from lane.evaluate import horizon_row, lanes_from_result, line_to_row
from lane.geometry.road import build_geometry
from lane.result import FrameResult, Line

SIZES = [(1280, 720), (1640, 590)]


def _straight(x0: float, y0: float, x1: float, y1: float, n: int = 40) -> Line:
    """A line drawn from (x0, y0) at the bottom up to (x1, y1)."""
    t = np.linspace(0.0, 1.0, n)
    xy = np.column_stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0)]).astype(np.float32)
    return Line(bev_fit=(0.0, 0.0, 0.0), image_xy=xy)


@pytest.mark.parametrize("w,h", SIZES)
def test_horizon_row_is_the_views_vanishing_point(w, h):
    vp = (0.48 * w, 0.44 * h)
    g = build_geometry((w, h), vp, cfg=GeometryConfig(), bottom_y=0.9 * h)
    assert horizon_row(g.image_from_bev) == pytest.approx(vp[1], abs=1e-6 * h)
    assert horizon_row(None) is None


@pytest.mark.parametrize("w,h", SIZES)
def test_rows_beyond_the_far_end_continue_straight_and_stop_below_the_horizon(w, h):
    horizon = 0.4 * h
    bottom, top = 0.9 * h, 0.55 * h
    # a line heading for the point (0.5 w, horizon): x = 0.5 w + k (y - horizon)
    k = -0.8
    line = _straight(0.5 * w + k * (bottom - horizon), bottom, 0.5 * w + k * (top - horizon), top)
    stop = horizon + 0.05 * (bottom - horizon)
    ys = np.array([0.3 * h, stop - 1.0, stop + 1.0, 0.5 * h, 0.6 * h, 0.8 * h])
    row = line_to_row(line, ys, image_width=w, horizon_y=horizon)
    expect = 0.5 * w + k * (ys - horizon)
    assert row[:2] == [-2, -2]                       # at and above the horizon: no lane point
    assert np.allclose(row[2:], expect[2:], atol=1.0)   # beyond the far end: its straight continuation
    # without a horizon the far rows stay absent (as before)
    assert line_to_row(line, ys, image_width=w)[2:4] == [-2, -2]


def test_result_rows_use_the_results_view():
    w, h = SIZES[0]
    g = build_geometry((w, h), (0.5 * w, 0.4 * h), cfg=GeometryConfig(), bottom_y=0.9 * h)
    line = _straight(0.3 * w, 0.9 * h, 0.45 * w, 0.6 * h)
    res = FrameResult(frame_index=0, left=line, image_from_bev=g.image_from_bev)
    rows = lanes_from_result(res, [0.5 * h, 0.7 * h], image_width=w)
    assert rows[0][0] != -2 and rows[0][1] != -2
