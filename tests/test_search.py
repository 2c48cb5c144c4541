"""Histogram + sliding windows and the band search on drawn bird's-eye masks."""

from __future__ import annotations

import numpy as np
import pytest

from lane.config import SearchConfig
from lane.lines.fit import eval_poly, fit_poly
from lane.lines.search import search_around, sliding_window_search

CFG = SearchConfig()
M = 0.05
H, W = 600, 185
LEFT = (2e-5, -0.01, 60.0)      # x = a y^2 + b y + c, bev px
RIGHT = (2e-5, -0.01, 134.0)


def draw(fits, *, dashed=(False, False), h=H, w=W):
    mask = np.zeros((h, w), np.uint8)
    ys = np.arange(h)
    for fit, dash in zip(fits, dashed):
        xs = np.round(eval_poly(fit, ys)).astype(int)
        on = ((h - ys) % 240) < 60 if dash else np.ones(h, bool)   # 3 m dashes, 12 m period
        for dx in (-1, 0, 1):
            ok = on & (xs + dx >= 0) & (xs + dx < w)
            mask[ys[ok], xs[ok] + dx] = 255
    return mask


def test_fit_poly_recovers_coefficients():
    ys = np.linspace(0, 600, 50)
    xs = eval_poly((3e-5, -0.02, 70.0), ys)
    assert fit_poly(xs, ys) == pytest.approx((3e-5, -0.02, 70.0), rel=1e-6, abs=1e-9)
    with pytest.raises(ValueError, match="at least 3"):
        fit_poly(xs[:2], ys[:2])


@pytest.mark.parametrize("dashed", [(False, False), (True, False), (True, True)])
def test_window_search_finds_both_lines(dashed):
    m = sliding_window_search(draw([LEFT, RIGHT], dashed=dashed), cfg=CFG, m_per_px=M, camera_x_px=W / 2, debug=True)
    assert m.found_both
    ys = np.arange(0, H, 50)
    for got, want in ((m.left, LEFT), (m.right, RIGHT)):
        assert np.abs(eval_poly(got.bev_fit, ys) - eval_poly(want, ys)).max() < 2.0   # bev px
    assert m.debug is not None and m.debug.bev_mask is not None and len(m.debug.windows) >= CFG.n_windows
    # coverage tells solid from dashed
    if dashed[0] and not dashed[1]:
        assert m.left.coverage < 0.5
        assert m.right.coverage > 0.9


def test_band_search_follows_the_prior_and_ignores_far_clutter():
    mask = draw([LEFT, RIGHT, (0.0, 0.0, 100.0)])           # a crack in the middle of the lane
    shifted = (LEFT[0], LEFT[1], LEFT[2] + 4)               # prior 20 cm off
    m = search_around(mask, shifted, RIGHT, cfg=CFG, m_per_px=M, camera_x_px=W / 2)
    assert m.found_both
    assert abs(eval_poly(m.left.bev_fit, [H - 1])[0] - eval_poly(LEFT, [H - 1])[0]) < 1.5


def test_band_search_without_a_prior_side_falls_back_to_windows():
    m = search_around(draw([LEFT, RIGHT]), None, RIGHT, cfg=CFG, m_per_px=M, camera_x_px=W / 2)
    assert m.found_both


@pytest.mark.parametrize("kind", ["empty", "noise"])
def test_nothing_lane_like_gives_no_lines(kind):
    if kind == "empty":
        mask = np.zeros((H, W), np.uint8)
    else:
        mask = (np.random.default_rng(0).random((H, W)) < 0.1).astype(np.uint8) * 255
    m = sliding_window_search(mask, cfg=CFG, m_per_px=M, camera_x_px=W / 2)
    assert m.left is None and m.right is None
