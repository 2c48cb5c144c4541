"""Find the two ego lane lines in a bird's-eye marking mask.

The window search works on per-row prefix sums of the mask (count and sum of x per row), so
the pixels inside any window cost O(its rows) to count, never a scan of all mask pixels per
window. The band search around a prior fit takes the lit pixels once and keeps those near
the fit in one vector pass per line. Each line is then fitted to per-row centroids weighted
by their pixel counts, and refitted in a narrow band around that first fit.

Sizes are given in metres (``SearchConfig``) and converted with the view's ``m_per_px``, so
the same defaults hold for any camera and view size.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import SearchConfig
from ..result import LaneMeasurement, LineMeasurement, SearchDebug
from .fit import eval_poly, fit_poly_robust

# Without a geometry the view is taken to span 2.5 lanes of 3.7 m (the GeometryConfig default).
_DEFAULT_VIEW_WIDTH_M = 2.5 * 3.7
_LANE_WIDTH_M = 3.7  # prior distance between the ego lines when picking histogram peaks


class _Prefix:
    """Row-wise prefix sums of a binary mask: counts and x-sums in any [lo, hi) band."""

    def __init__(self, mask: np.ndarray):
        on = (mask > 0).astype(np.int32)
        h, w = on.shape
        self.h, self.w = h, w
        self.n = np.zeros((h, w + 1), np.int32)
        self.sx = np.zeros((h, w + 1), np.int32)
        np.cumsum(on, axis=1, out=self.n[:, 1:])
        np.cumsum(on * np.arange(w, dtype=np.int32), axis=1, out=self.sx[:, 1:])

    def band(self, rows: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        """Counts and x-sums of rows ``rows`` between columns lo (incl.) and hi (excl.)."""
        lo = np.clip(np.asarray(lo, np.int64), 0, self.w)
        hi = np.clip(np.asarray(hi, np.int64), 0, self.w)
        hi = np.maximum(hi, lo)
        n = self.n[rows, hi] - self.n[rows, lo]
        sx = self.sx[rows, hi] - self.sx[rows, lo]
        return n, sx


class _Pixels:
    """The mask's lit pixels once (row, column); per-row counts in a curved band in O(lit).

    Used for band searches around a fit (one pass per line); the window search uses
    ``_Prefix`` instead, where each window costs O(its rows).
    """

    def __init__(self, mask: np.ndarray):
        self.h = mask.shape[0]
        self.rows = np.arange(self.h, dtype=np.float64)  # every row's y, for fits over all rows
        # Row-major flat indices from a boolean mask: numpy's bool nonzero is ~2x faster
        # than cv2.findNonZero here, and the order (by row, then column) is the same.
        lit = (mask != 0).reshape(-1).nonzero()[0]
        self.ys, xs = np.divmod(lit, mask.shape[1])
        self.xs = xs.astype(np.float64)
        # pixels a row: ys is sorted, so a per-row value repeated by these is its value at each pixel
        self.per_row = np.bincount(self.ys, minlength=self.h)

    def around(self, fit, band_px: float):
        """Counts and x-sums per row (all rows) of pixels within ``band_px`` of ``fit``."""
        return self.near(eval_poly(fit, self.rows), band_px)

    def near(self, x_pred: np.ndarray, band_px: float):
        """Counts and x-sums per row of pixels within ``band_px`` of ``x_pred`` (one x per row)."""
        dist = np.repeat(x_pred, self.per_row)    # x_pred[self.ys], without the gather
        np.subtract(self.xs, dist, out=dist)
        sel = (np.abs(dist, out=dist) <= band_px).nonzero()[0]  # indices: cheaper to gather than a mask
        ys = self.ys[sel]
        n = np.bincount(ys, minlength=self.h)
        sx = np.bincount(ys, weights=self.xs[sel], minlength=self.h)
        return n, sx


def _scales(shape, m_per_px: float | None, camera_x_px: float | None):
    _h, w = shape
    m = m_per_px if m_per_px and m_per_px > 0 else _DEFAULT_VIEW_WIDTH_M / max(w, 1)
    cam = camera_x_px if camera_x_px is not None and math.isfinite(camera_x_px) else w / 2.0
    return m, float(cam)


def _line_from_rows(rows, n, sx, shape, *, cfg: SearchConfig, m_per_px: float, iterations: int = 2) -> LineMeasurement | None:
    """Fit one line to per-row centroids; None when too little of the view supports it."""
    h, _ = shape
    lit = n.nonzero()[0]  # counts are >= 0
    n_lit = len(lit)
    if n_lit < max(3, cfg.min_rows_frac * h):
        return None
    ys = rows[lit].astype(np.float64, copy=False)
    n = n[lit]
    xs = sx[lit] / n
    wts = np.minimum(n, 8.0)  # a blob's width should not outvote the line's length
    span = float(ys.max() - ys.min())
    if span < cfg.min_span_frac * h:
        return None
    degree = 2 if span >= cfg.straight_if_short_frac * h else 1
    max_res = cfg.max_residual_m / m_per_px
    fit, inl = fit_poly_robust(xs, ys, weights=wts, max_residual=max_res, degree=degree, iterations=iterations)
    if degree == 2 and abs(fit[0]) > cfg.max_curvature_px:
        fit, inl = fit_poly_robust(xs, ys, weights=wts, max_residual=max_res, degree=1, iterations=iterations)
    n_inl = int(np.count_nonzero(inl))
    if n_inl < max(3, cfg.min_rows_frac * h):
        return None
    yi = ys[inl]
    y_top, y_bot = float(yi.min()), float(yi.max())
    res = eval_poly(fit, yi) - xs[inl]
    rms = math.sqrt(float(res @ res) / n_inl)
    # Paint gives centroids on a smooth curve; noise and clutter scatter them over the band.
    if rms > cfg.max_rms_m / m_per_px or n_inl < cfg.min_inlier_frac * n_lit:
        return None
    coverage = float(n_inl) / max(h - y_top, 1.0)
    return LineMeasurement(
        bev_fit=fit,
        n_pixels=int(n[inl].sum()),
        y_range=(y_top, y_bot),
        coverage=float(min(coverage, 1.0)),
        residual_px=rms,
    )


def _refine(pix: _Pixels, line: LineMeasurement | None, shape, *, cfg: SearchConfig, m_per_px: float) -> LineMeasurement | None:
    """Refit a line to the pixels in a narrow band around its first fit.

    Window or wide-band centroids mix paint with clutter inside the margin; a second
    pass over ``cfg.refine_band_m`` either side of the first fit keeps only the paint.
    """
    if line is None or cfg.refine_band_m <= 0:
        return line
    n, sx = pix.around(line.bev_fit, cfg.refine_band_m / m_per_px)
    # One robust pass is enough here: the narrow band has already dropped the clutter.
    better = _line_from_rows(pix.rows, n, sx, shape, cfg=cfg, m_per_px=m_per_px, iterations=1)
    return better if better is not None else line


def _shared_curvature(
    pix: _Pixels, left: LineMeasurement | None, right: LineMeasurement | None, shape, *, cfg: SearchConfig, m_per_px: float
):
    """Refit both lines with one shared quadratic term (they bound the same road).

    Each line keeps its own slope and position (the view may make them diverge a little),
    but the bend is the road's: clutter pulling one line's far end (a car, a shadow) is
    outvoted by the other line. Returns the two lines, unchanged when either is missing.
    """
    if left is None or right is None or not cfg.shared_curvature:
        return left, right
    h = shape[0]
    band = cfg.refine_band_m / m_per_px
    y_all, x_all, w_all = [], [], []
    for line in (left, right):
        n, sx = pix.around(line.bev_fit, band)
        lit = n > 0
        n = n[lit]
        y_all.append(pix.rows[lit])
        x_all.append(sx[lit] / n)
        w_all.append(np.minimum(n, 8.0))
    n_left = len(y_all[0])
    ys = np.concatenate(y_all)
    xs = np.concatenate(x_all)
    wt = np.concatenate(w_all)
    if len(ys) < 6:
        return left, right
    y0, ys_ = 0.5 * h, 0.5 * h     # t in [-1, 1] over the view
    t = (ys - y0) / ys_
    # Columns t**2 (shared), then t and 1 on the left line's rows, t and 1 on the right's.
    a_mat = np.zeros((len(t), 5))
    a_mat[:, 0] = t * t
    a_mat[:n_left, 1] = t[:n_left]
    a_mat[:n_left, 2] = 1.0
    a_mat[n_left:, 3] = t[n_left:]
    a_mat[n_left:, 4] = 1.0
    # Weighted normal equations (5x5): cheaper than lstsq, fine with t in [-1, 1].
    aw = a_mat * wt[:, None]
    try:
        coef = np.linalg.solve(aw.T @ a_mat, aw.T @ xs).tolist()
    except np.linalg.LinAlgError:
        return left, right
    p2 = coef[0]
    out = []
    for line, (p1, p0) in zip((left, right), ((coef[1], coef[2]), (coef[3], coef[4]))):
        a = p2 / ys_**2
        b = p1 / ys_ - 2.0 * p2 * y0 / ys_**2
        c = p0 - p1 * y0 / ys_ + p2 * y0**2 / ys_**2
        if abs(a) > cfg.max_curvature_px:
            return left, right
        out.append(
            LineMeasurement(bev_fit=(float(a), float(b), float(c)), n_pixels=line.n_pixels, y_range=line.y_range,
                            coverage=line.coverage, residual_px=line.residual_px)
        )
    return out[0], out[1]


def _histogram_peaks(pre: _Prefix, *, cfg: SearchConfig, m_per_px: float, camera_x_px: float):
    """Start columns of the left and right line (either None) from the lower-half histogram."""
    h, w = pre.h, pre.w
    lower = pre.n[h // 2:]
    hist = np.diff(lower, axis=1).sum(axis=0).astype(np.float64)  # pixels per column
    k = max(1, round(cfg.histogram_smooth_m / m_per_px))
    hist = np.convolve(hist, np.ones(k), mode="same")  # pixels within one marking-ish width
    xs = np.arange(w, dtype=np.float64)
    half_lane = 0.5 * _LANE_WIDTH_M / m_per_px
    min_px = cfg.peak_min_px_frac * (h - h // 2)
    peaks = []
    for side, expected in ((xs < camera_x_px, camera_x_px - half_lane), (xs >= camera_x_px, camera_x_px + half_lane)):
        # Prefer peaks near where an ego line would be; a strong far peak still wins.
        prior = 1.0 / (1.0 + ((xs - expected) / half_lane) ** 2)
        score = np.where(side & (hist >= min_px), hist * prior, 0.0)
        peaks.append(int(np.argmax(score)) if score.max() > 0 else None)
    return peaks[0], peaks[1]


def _windows(pre: _Prefix, x_start: int, *, cfg: SearchConfig, m_per_px: float):
    """Follow one line upwards with sliding windows; return rows, n, sx and the boxes."""
    h = pre.h
    n_win = max(1, cfg.n_windows)
    win_h = h / n_win
    margin = max(2, round(cfg.margin_m / m_per_px))
    x_c, drift = float(x_start), 0.0
    rows_all, n_all, sx_all, boxes = [], [], [], []
    for i in range(n_win):
        r1 = round(h - i * win_h)
        r0 = round(h - (i + 1) * win_h)
        rows = np.arange(r0, r1)
        lo, hi = round(x_c - margin), round(x_c + margin) + 1
        n, sx = pre.band(rows, np.full(len(rows), lo), np.full(len(rows), hi))
        boxes.append((lo, r0, hi, r1))
        if (n > 0).sum() >= cfg.recentre_min_rows_frac * len(rows):
            new_c = float(sx.sum()) / float(n.sum())
            drift = new_c - x_c
            x_c = new_c
            rows_all.append(rows)
            n_all.append(n)
            sx_all.append(sx)
        else:
            # A gap between dashes: keep going the way the line was heading.
            x_c += drift
            if n.sum() > 0:
                rows_all.append(rows)
                n_all.append(n)
                sx_all.append(sx)
        if not -margin < x_c < pre.w + margin:
            break
    if not rows_all:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), boxes
    return np.concatenate(rows_all), np.concatenate(n_all), np.concatenate(sx_all), boxes


def _band_boxes(x_pred: np.ndarray, band_px: float, *, step: int) -> list[tuple[int, int, int, int]]:
    """Boxes ``(x0, y0, x1, y1)`` (bev px) covering a band of ``step`` rows each, for the debug view."""
    h = len(x_pred)
    starts = np.arange(0, h, step)
    x0 = np.floor(np.minimum.reduceat(x_pred, starts) - band_px).tolist()
    x1 = np.ceil(np.maximum.reduceat(x_pred, starts) + band_px).tolist()
    return [(int(lo), r0, int(hi), min(h, r0 + step)) for lo, r0, hi in zip(x0, starts.tolist(), x1)]


def sliding_window_search(
    bev_mask: np.ndarray,
    *,
    cfg: SearchConfig,
    m_per_px: float | None = None,
    camera_x_px: float | None = None,
    debug: bool = False,
    sides: tuple[bool, bool] = (True, True),
    _pixels: _Pixels | None = None,
) -> LaneMeasurement:
    """Histogram + sliding-window search for the ego-left and ego-right lines.

    Parameters
    ----------
    bev_mask : ndarray (h, w) uint8, 0/255
        Bird's-eye marking mask.
    cfg : SearchConfig
    m_per_px : float, optional
        Metres per bird's-eye px; default assumes the view spans 2.5 lanes.
    camera_x_px : float, optional
        Bird's-eye x of the camera; lines are searched left and right of it. Default: centre.
    debug : bool
        Attach a ``SearchDebug`` with the mask and the window boxes.
    sides : (bool, bool)
        Which of (left, right) to search; an unsearched side is None.

    Returns
    -------
    LaneMeasurement
        Either line None when not found.
    """
    shape = bev_mask.shape[:2]
    m, cam = _scales(shape, m_per_px, camera_x_px)
    pre = _Prefix(bev_mask)
    pix = _pixels if _pixels is not None else _Pixels(bev_mask)
    starts = _histogram_peaks(pre, cfg=cfg, m_per_px=m, camera_x_px=cam)
    lines, boxes = [], []
    for start, wanted in zip(starts, sides):
        if start is None or not wanted:
            lines.append(None)
            continue
        rows, n, sx, bx = _windows(pre, start, cfg=cfg, m_per_px=m)
        boxes.extend(bx)
        line = _line_from_rows(rows, n, sx, shape, cfg=cfg, m_per_px=m) if len(rows) else None
        lines.append(_refine(pix, line, shape, cfg=cfg, m_per_px=m))
    if all(sides):
        lines = list(_shared_curvature(pix, lines[0], lines[1], shape, cfg=cfg, m_per_px=m))
    dbg = SearchDebug(bev_mask=bev_mask, windows=tuple(boxes)) if debug else None
    return LaneMeasurement(left=lines[0], right=lines[1], debug=dbg)


def search_around(
    bev_mask: np.ndarray,
    left_fit: tuple[float, float, float] | None,
    right_fit: tuple[float, float, float] | None,
    *,
    cfg: SearchConfig,
    m_per_px: float | None = None,
    camera_x_px: float | None = None,
    debug: bool = False,
    sides: tuple[bool, bool] = (True, True),
) -> LaneMeasurement:
    """Search a band around prior fits; a side without a prior gets a window search.

    Parameters
    ----------
    bev_mask : ndarray (h, w) uint8, 0/255
    left_fit, right_fit : (a, b, c) or None
        Prior fits in bird's-eye px (e.g. the tracker's prediction).
    cfg, m_per_px, camera_x_px, debug, sides
        As in :func:`sliding_window_search`; the band half-width is ``cfg.band_margin_m``.

    Returns
    -------
    LaneMeasurement
    """
    shape = bev_mask.shape[:2]
    h = shape[0]
    m, cam = _scales(shape, m_per_px, camera_x_px)
    pix = _Pixels(bev_mask)
    band = cfg.band_margin_m / m
    lines: list[LineMeasurement | None] = [None, None]
    boxes: list[tuple[int, int, int, int]] = []
    for i, fit in enumerate((left_fit, right_fit)):
        if fit is None or not sides[i]:
            continue
        x_pred = eval_poly(fit, pix.rows)
        n, sx = pix.near(x_pred, band)
        line = _line_from_rows(pix.rows, n, sx, shape, cfg=cfg, m_per_px=m)
        lines[i] = _refine(pix, line, shape, cfg=cfg, m_per_px=m)
        if debug:
            boxes.extend(_band_boxes(x_pred, band, step=max(1, h // max(1, cfg.n_windows))))
    missing = (left_fit is None and sides[0], right_fit is None and sides[1])
    if any(missing):
        found = sliding_window_search(bev_mask, cfg=cfg, m_per_px=m, camera_x_px=cam, debug=debug, sides=missing, _pixels=pix)
        if missing[0]:
            lines[0] = found.left
        if missing[1]:
            lines[1] = found.right
        if found.debug is not None:
            boxes.extend(found.debug.windows)
    if all(sides):
        lines = list(_shared_curvature(pix, lines[0], lines[1], shape, cfg=cfg, m_per_px=m))
    dbg = SearchDebug(bev_mask=bev_mask, windows=tuple(boxes)) if debug else None
    return LaneMeasurement(left=lines[0], right=lines[1], debug=dbg)


__all__ = ["search_around", "sliding_window_search"]
