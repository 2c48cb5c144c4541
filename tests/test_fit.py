"""lane.lines.fit: exact on exact data, robust to a few outliers, clear about too few points."""

import numpy as np
import pytest

from lane.lines.fit import eval_poly, fit_poly, fit_poly_robust

SEED = 7
TRUE = (2e-4, -0.3, 412.0)     # x = a*y**2 + b*y + c, bird's-eye px


def points(n: int = 60, noise_px: float = 0.0):
    rng = np.random.default_rng(SEED)
    ys = np.linspace(0.0, 599.0, n)
    return eval_poly(TRUE, ys) + rng.normal(0.0, noise_px, n) if noise_px else eval_poly(TRUE, ys), ys


def test_exact_points_give_the_exact_parabola_and_a_line_gives_a_zero():
    xs, ys = points()
    assert np.allclose(fit_poly(xs, ys), TRUE, rtol=1e-6, atol=1e-9)
    a, b, c = fit_poly(3.0 * ys + 5.0, ys, degree=1)
    assert a == 0.0 and b == pytest.approx(3.0) and c == pytest.approx(5.0)


def test_weights_pull_the_fit_towards_heavy_points():
    xs, ys = points()
    xs = xs.copy()
    xs[:30] += 10.0                                   # the far half is shifted by 10 px
    w = np.r_[np.full(30, 0.01), np.ones(30)]
    truth = eval_poly(TRUE, ys[30:])
    weighted = np.abs(eval_poly(fit_poly(xs, ys, weights=w), ys[30:]) - truth).max()
    plain = np.abs(eval_poly(fit_poly(xs, ys), ys[30:]) - truth).max()
    assert plain > 3.0 and weighted < 1.5          # px on the near half


def test_the_robust_fit_drops_outliers_the_plain_one_follows():
    xs, ys = points(noise_px=0.5)
    xs = xs.copy()
    xs[::10] += 80.0                                  # 6 of 60 points on another line
    plain = eval_poly(fit_poly(xs, ys), ys)
    fit, inliers = fit_poly_robust(xs, ys, max_residual=3.0)
    robust = eval_poly(fit, ys)
    truth = eval_poly(TRUE, ys)
    assert np.abs(plain - truth).max() > 5.0
    assert np.abs(robust - truth).max() < 1.5
    assert not inliers[::10].any() and inliers.sum() == 54


def test_too_few_points_is_a_value_error():
    with pytest.raises(ValueError):
        fit_poly(np.array([1.0, 2.0]), np.array([0.0, 1.0]))
