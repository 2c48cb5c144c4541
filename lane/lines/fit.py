"""Polynomial fits of lane lines, x as a function of y (lines are near-vertical)."""

from __future__ import annotations

import numpy as np
import numpy.ma  # np.median imports it lazily (~30 ms): pay at import, not in the first frame


def fit_poly(
    xs: np.ndarray,
    ys: np.ndarray,
    *,
    weights: np.ndarray | None = None,
    degree: int = 2,
) -> tuple[float, float, float]:
    """Least-squares fit of ``x = a*y**2 + b*y + c``.

    Parameters
    ----------
    xs, ys : ndarray (N,) float
        Pixel coordinates (any frame), N >= degree + 1.
    weights : ndarray (N,) float, optional
        Non-negative weight per point (e.g. mask pixels behind a row centroid).
    degree : int
        2 (parabola) or 1 (straight line; ``a`` is then 0).

    Returns
    -------
    (a, b, c) : tuple of float

    Raises
    ------
    ValueError
        With fewer points than coefficients.
    """
    xs, ys, w = _checked(xs, ys, weights, degree)
    return _fit(xs, ys, w, degree)


def _checked(xs, ys, weights, degree: int):
    """Return xs, ys and the clipped weights as float64 arrays, or raise ValueError."""
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    if xs.shape != ys.shape or xs.ndim != 1:
        raise ValueError("`xs` and `ys` must be 1-D arrays of the same length")
    if len(xs) < degree + 1:
        raise ValueError(f"need at least {degree + 1} points to fit, got {len(xs)}")
    w = np.ones_like(xs) if weights is None else np.maximum(np.asarray(weights, np.float64), 0.0)
    return xs, ys, w


def _fit(xs: np.ndarray, ys: np.ndarray, w: np.ndarray, degree: int) -> tuple[float, float, float]:
    """:func:`fit_poly` on checked float64 arrays and non-negative weights ``w``."""
    # Centre and scale y first: a raw y**2 column in px is badly conditioned.
    y0 = float(ys.sum()) / len(ys)
    ys_ = max(float(ys.max() - ys.min()), 1.0)
    t = (ys - y0) / ys_
    # Weighted normal equations from power sums (dot products), solved in closed form:
    # far cheaper than lstsq on (N, 3) (or a LAPACK call on 3x3), and well conditioned
    # because t is in [-1, 1].
    wt = w * t
    s0, s1 = float(w.sum()), float(wt.sum())
    r0, r1 = float(w @ xs), float(wt @ xs)
    if degree == 2:
        wt2 = wt * t
        s2, s3, s4 = float(wt2.sum()), float(wt2 @ t), float(wt2 @ (t * t))
        p0, p1, p2 = _solve_sym3(s0, s1, s2, s3, s4, r0, r1, float(wt2 @ xs))
    else:
        s2 = float(wt @ t)
        det = s0 * s2 - s1 * s1
        if det != 0.0:
            p0, p1 = (s2 * r0 - s1 * r1) / det, (s0 * r1 - s1 * r0) / det
        else:  # singular (e.g. all rows equal): the least-squares answer, as before
            p0, p1 = np.linalg.lstsq(np.array([[s0, s1], [s1, s2]]), np.array([r0, r1]), rcond=None)[0]
        p2 = 0.0
    # Back to x = a*y^2 + b*y + c in the original y.
    a = p2 / ys_**2
    b = p1 / ys_ - 2.0 * p2 * y0 / ys_**2
    c = p0 - p1 * y0 / ys_ + p2 * y0**2 / ys_**2
    return float(a), float(b), float(c)


def _solve_sym3(s0: float, s1: float, s2: float, s3: float, s4: float, r0: float, r1: float, r2: float):
    """Solve ``[[s0, s1, s2], [s1, s2, s3], [s2, s3, s4]] @ p = r`` (a Hankel matrix of power sums).

    Cramer's rule on plain floats (NaN in, NaN out, as with LAPACK); a singular system
    (e.g. all rows equal, so t == 0) gets the least-squares solution.
    """
    c00, c01, c02 = s2 * s4 - s3 * s3, s2 * s3 - s1 * s4, s1 * s3 - s2 * s2
    c11, c12, c22 = s0 * s4 - s2 * s2, s1 * s2 - s0 * s3, s0 * s2 - s1 * s1
    det = s0 * c00 + s1 * c01 + s2 * c02
    if det == 0.0:
        ata = np.array([[s0, s1, s2], [s1, s2, s3], [s2, s3, s4]])
        return tuple(np.linalg.lstsq(ata, np.array([r0, r1, r2]), rcond=None)[0])
    return (
        (c00 * r0 + c01 * r1 + c02 * r2) / det,
        (c01 * r0 + c11 * r1 + c12 * r2) / det,
        (c02 * r0 + c12 * r1 + c22 * r2) / det,
    )


def fit_poly_robust(
    xs: np.ndarray,
    ys: np.ndarray,
    *,
    weights: np.ndarray | None = None,
    max_residual: float,
    degree: int = 2,
    iterations: int = 2,
) -> tuple[tuple[float, float, float], np.ndarray]:
    """Fit, drop points further than ``max_residual`` (same units as x), refit.

    Returns
    -------
    fit : (a, b, c)
    inliers : ndarray (N,) bool
    """
    xs, ys, w = _checked(xs, ys, weights, degree)
    inl = np.ones(len(xs), dtype=bool)
    fit = _fit(xs, ys, w, degree)
    for _ in range(iterations):
        res = np.abs(eval_poly(fit, ys) - xs)
        # The gate widens to the residual spread's own scale when the first fit is poor
        # (``inl`` is never empty: it keeps at least degree + 1 points; res[inl] is a copy).
        gate = max(max_residual, 2.5 * _median(res[inl]))
        new = res <= gate
        if np.count_nonzero(new) < degree + 1 or (new == inl).all():
            break
        inl = new
        fit = _fit(xs[inl], ys[inl], w[inl], degree)
    return fit, inl


def _median(values: np.ndarray) -> float:
    """Median of a non-empty 1-D array, partitioned in place (pass a scratch copy).

    np.median's dispatch costs ~7x more on short arrays.
    """
    n = len(values)
    half = n // 2
    if n % 2:
        values.partition(half)
        return float(values[half])
    values.partition((half - 1, half))
    return 0.5 * float(values[half - 1] + values[half])


def eval_poly(fit: tuple[float, float, float], ys: np.ndarray) -> np.ndarray:
    """Return x = a*y**2 + b*y + c at ``ys``."""
    a, b, c = fit
    ys = np.asarray(ys, dtype=np.float64)
    x = a * ys
    x += b
    x *= ys
    x += c
    return x


__all__ = ["eval_poly", "fit_poly", "fit_poly_robust"]
