"""Where the road is in a frame: vanishing point, hood edge and lane width, estimated.

The VP is voted from line segments (Canny + probabilistic Hough on a copy
``_WORK_WIDTH_PX`` wide), the hood is a strong horizontal edge across the bottom band,
and the lane width at the lowest road row (the metre scale) comes first from the
segments through the VP, then from a caller-given measurement in the bird's-eye view
(the pipeline passes ``lane.markings.width.marking_lane_width``: geometry does not
depend on the marking stage). ``vanishing_point_from_lines`` re-aims a view at the VP
of two tracked lines.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np

from ..config import GeometryConfig
from ..io.frames import as_frame
from .smear import frame_smear, lane_edge_blur_px
from .road import RoadGeometry, apply_homography, build_geometry, config_geometry, default_geometry, lane_width_px_for_height

# VP estimation and hood detection run on a copy of this width: the Hough and edge
# parameters are then in stable units, and the cost does not grow with the frame.
_WORK_WIDTH_PX = 640
_BLUR_PROBE_PX = 2.0   # the known extra blur (sigma, work px) that ``edge_blur_px`` measures against
_ACROSS_TOP_SHARE = 0.02   # ``across_blur_px`` reads the strongest 2 % of x gradients: edges, not the road's texture
_ACROSS_SHARP_EXCESS_PX = 1.5   # ...which read sharp footage this much blurrier than edge_blur_px (quadrature; work px)

WidthMeasure = Callable[[np.ndarray, RoadGeometry], "float | None"]
"""``measure(frame_bgr, geometry) -> image px`` of the ego lane at ``geometry.bottom_y``, or None."""


def plausible_width(width_px, vp, image_size, bottom_y, *, cfg: GeometryConfig) -> bool:
    """True when a lane this wide implies a camera height in ``cfg.camera_height_range_m``."""
    lo, hi = cfg.camera_height_range_m
    # Width in px is inversely proportional to camera height.
    w_at_lo = lane_width_px_for_height(vp, image_size, bottom_y, lo, cfg=cfg)
    w_at_hi = lane_width_px_for_height(vp, image_size, bottom_y, hi, cfg=cfg)
    return w_at_hi <= width_px <= w_at_lo


def _segments(gray: np.ndarray, *, cfg: GeometryConfig, bottom_y: float, edge_scale: float = 1.0,
              black: float = 0.0, floor_scale: float = 1.0, memo: dict | None = None) -> np.ndarray:
    """Return road-like line segments (N, 4) float64 [x0, y0, x1, y1], work px; Canny's
    thresholds are ``edge_scale`` times the median's multiples above ``black``, their
    minimums ``floor_scale`` times the fixed ones, scaled to the levels above ``black``.
    ``memo`` (a dict the caller keeps for one ``gray`` and ``bottom_y``) holds the segments
    per Canny threshold pair: the retries often meet the same pair (the floors bind)."""
    h, w = gray.shape
    top = int(cfg.vp_search_top_frac * h)
    bottom = int(min(h, bottom_y))
    if bottom - top < 8:
        return np.zeros((0, 4))
    roi = cv2.GaussianBlur(gray[top:bottom], (5, 5), 0)
    # Canny thresholds follow the frame's own level (dark and bright footage alike), counted
    # from ``black`` (a hazed frame's lifted black level, see ``_vote_with_retries``): haze adds
    # to every level and scales every contrast, so the median and the floors are taken above it.
    # On a bright (over-exposed) road the edges can rise no further than 255: the level they
    # follow is capped at ``cfg.vp_canny_headroom`` times the levels left above the median
    # (TuSimple 1755 at +1.5 stops: median 205, no VP at the thresholds of 205).
    med = float(np.median(roi)) - black
    med = min(med, cfg.vp_canny_headroom * (255.0 - black - med))
    floor = floor_scale * (1.0 - black / 255.0) * _dim_share(roi, black, cfg=cfg)
    thresholds = (max(10.0 * floor, edge_scale * cfg.vp_canny_low * med), max(20.0 * floor, edge_scale * cfg.vp_canny_high * med))
    if memo is not None and thresholds in memo:
        return memo[thresholds].copy()
    edges = cv2.Canny(roi, *thresholds)
    min_len = max(4, int(cfg.vp_min_segment_frac * w))
    seg = line_segments(edges, min_len, max(2, int(cfg.vp_max_gap_frac * w)), cfg=cfg, gray=roi,
                        straight_px=cfg.vp_chain_tolerance_frac * w)
    if len(seg) == 0:
        seg = np.zeros((0, 4))
    seg[:, [1, 3]] += top
    ang = np.degrees(np.arctan2(np.abs(seg[:, 3] - seg[:, 1]), np.abs(seg[:, 2] - seg[:, 0])))
    seg = seg[(ang >= cfg.vp_min_angle_deg) & (ang <= cfg.vp_max_angle_deg)]
    if memo is not None:
        memo[thresholds] = seg.copy()
    return seg


def line_segments(edges: np.ndarray, min_len: int, max_gap: int, *, cfg: GeometryConfig,
                  gray: np.ndarray | None = None, straight_px: float = 1.0) -> np.ndarray:
    """The straight segments (N, 4) float64 [x0, y0, x1, y1] of a binary edge image, at least
    ``min_len`` px long: ``cfg.vp_segment_finder`` "hough_p" (OpenCV's probabilistic Hough,
    joining collinear pieces over gaps up to ``max_gap`` px) or "chains" (``chain_segments``
    on the gradient directions of ``gray``, the image the edges were found on; pieces straight
    within ``straight_px``)."""
    if cfg.vp_segment_finder == "chains" and gray is not None:
        join = cfg.vp_chain_join
        gap = cfg.vp_chain_join_gap_frac * edges.shape[1] if join else 0.0
        return chain_segments(edges, gray, min_len, straight_px, max_gap=gap,
                              join_min_len=cfg.vp_chain_join_min_frac * edges.shape[1])
    found = cv2.HoughLinesP(edges, 1, np.pi / 180, threshold=max(8, min_len // 2), minLineLength=min_len,
                            maxLineGap=max_gap)
    if found is None:  # OpenCV hands back None, not an empty array
        return np.zeros((0, 4))
    return found.reshape(-1, 4).astype(np.float64)


# Gradient-direction windows of ``chain_segments``: 16 windows 45 deg wide, 22.5 deg apart, their
# edges at 11.25 + k * 22.5 deg (a set the flips and the transpose map onto itself, and no
# integer Sobel gradient lies on: tan 11.25 deg is irrational), so every edge pixel is in two.
_DIR_BINS = 16
_DIR_OFFSET_DEG = 11.25
_SPLIT_ROUNDS = 4


def chain_segments(edges: np.ndarray, gray: np.ndarray, min_len: int, straight_px: float,
                   max_gap: float = 0.0, join_min_len: float | None = None) -> np.ndarray:
    """The straight segments (N, 4) float64 of a binary edge image, a function of the set of
    edge pixels and their gradient directions (Sobel on ``gray``) alone: the same segments,
    mapped back, on the image flipped or transposed; no visiting order, no random draw.

    The pixels of an 8-connected edge chain whose gradient directions lie in one 45 deg window
    (``_DIR_BINS``; a dark-to-bright and a bright-to-dark edge are different directions: the
    two sides of a dash part) are one piece; a piece is fitted by its principal axis and split at its
    centroid while any pixel lies further than ``straight_px`` off it (``_SPLIT_ROUNDS`` times at most); pieces of at least ``min_len`` px and
    ``max(8, min_len // 2)`` pixels are segments, from the pixels' extreme projections. Each
    pixel is in two overlapping windows, so a line is found whole in one of them: a piece
    most of whose pixels lie in a larger piece of the other window set is left out, and
    identical pieces are counted once.

    With ``max_gap`` > 0 the straight pieces (down to ``join_min_len`` px and 3 pixels) that lie
    on one line are joined first (``_joined_pieces``: a broken or noisy edge is one segment, as
    the probabilistic Hough joins it over gaps), and the lengths are asked of the joined ones."""
    h, w = edges.shape
    ys, xs = np.nonzero(edges)
    if len(xs) < 2:
        return np.zeros((0, 4))
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)[ys, xs].astype(np.float64) + 0.0   # no -0.0
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)[ys, xs].astype(np.float64) + 0.0
    has_dir = (gx != 0) | (gy != 0)                   # Canny's own border may mark a flat corner
    ys, xs, gx, gy = ys[has_dir], xs[has_dir], gx[has_dir], gy[has_dir]
    if len(xs) < 2:
        return np.zeros((0, 4))
    step = 360.0 / _DIR_BINS
    base = np.floor((np.degrees(np.arctan2(gy, gx)) - _DIR_OFFSET_DEG) / step).astype(np.int64) % _DIR_BINS
    _, chain = cv2.connectedComponents(edges, connectivity=8, ltype=cv2.CV_32S)
    chain = chain[ys, xs].astype(np.int64)
    pix, lab, layer = [], [], []
    for parity in (0, 1):
        # the window of this parity each pixel is in: base bins 2k-1 and 2k (even), 2k and 2k+1 (odd)
        win = (base + ((base + parity) & 1)) % _DIR_BINS
        pix.append(np.arange(len(xs)))
        lab.append((2 * chain + parity) * _DIR_BINS + win)
        layer.append(np.full(len(xs), parity))
    pix, lab, layer = np.concatenate(pix), np.concatenate(lab), np.concatenate(layer)
    min_count = max(8, min_len // 2)
    joining = max_gap > 0
    keep_len = min_len if not joining else max(2.0, min(min_len, join_min_len if join_min_len is not None else min_len))
    keep_count = min_count if not joining else 3
    big = np.bincount(lab) >= keep_count               # pieces too small for a segment are done
    pix, lab, layer = pix[big[lab]], lab[big[lab]], layer[big[lab]]
    tol = max(1.0, straight_px)
    done = []                                         # (segments, sizes, entry pixels, layers, entry piece)
    n_done = 0
    for rnd in range(_SPLIT_ROUNDS + 1):
        if len(lab) == 0:
            break
        lab = (np.cumsum(np.bincount(lab) > 0) - 1)[lab]
        # centred coordinates: a flip negates them exactly, and every sum with them
        x, y = xs[pix] - 0.5 * (w - 1), ys[pix] - 0.5 * (h - 1)
        count, mx, my, c, s, t, worst, lo, hi = _axis_spans(x, y, lab)
        big = (count >= keep_count) & (hi - lo >= keep_len)
        straight = big & (worst <= tol)
        if straight.any():
            idx = np.nonzero(straight)[0]
            cx, cy = mx[idx] + 0.5 * (w - 1), my[idx] + 0.5 * (h - 1)
            seg = np.column_stack([cx + lo[idx] * c[idx], cy + lo[idx] * s[idx],
                                   cx + hi[idx] * c[idx], cy + hi[idx] * s[idx]])
            renum = np.cumsum(straight) - 1 + n_done
            sel = straight[lab]
            done.append((seg, count[idx], pix[sel], layer[sel], renum[lab[sel]]))
            n_done += len(idx)
        split = big & ~straight
        if rnd == _SPLIT_ROUNDS or not split.any():
            break
        # split at the centroid (pixels on it go to both halves: no side is preferred)
        sp = split[lab]
        first = np.nonzero(sp & (t <= 1e-9))[0]
        second = np.nonzero(sp & (t >= -1e-9))[0]
        idx = np.concatenate([first, second])
        lab = np.concatenate([2 * lab[first], 2 * lab[second] + 1])
        pix, layer = pix[idx], layer[idx]
    if not done:
        return np.zeros((0, 4))
    seg, size, p, ly, piece = (np.concatenate(parts) for parts in zip(*done))
    # a piece most of whose pixels lie in a larger piece of the other window set is a part
    # of the line that piece holds whole
    entry_size = size[piece]
    largest = np.zeros((2, len(xs)))
    np.maximum.at(largest, (ly, p), entry_size)
    covered = np.bincount(piece, weights=largest[1 - ly, p] > entry_size, minlength=len(size))
    kept = covered <= 0.5 * size
    if joining:
        seg = _joined_pieces(seg, kept, p, piece, xs, ys, (w, h), max_gap, tol, min_len, min_count)
    else:
        seg = seg[kept]
    return np.unique(seg, axis=0) if len(seg) else np.zeros((0, 4))


def _joined_pieces(seg: np.ndarray, kept: np.ndarray, p: np.ndarray, piece: np.ndarray, xs: np.ndarray,
                   ys: np.ndarray, size: tuple[int, int], max_gap: float, tol: float, min_len: float,
                   min_count: int) -> np.ndarray:
    """The kept pieces ``seg`` (their pixels: ``xs[p], ys[p]`` of ``piece``) joined where they lie on
    one line: two pieces are joinable when each one's ends lie within ``tol`` of the other's axis
    and the gap between them along it is at most ``max_gap``; the connected components of that
    (symmetric) relation are refitted from their pixels' exact sums (no order matters) and taken
    when straight within ``tol``, else their pieces stay apart. Segments of at least ``min_len``
    px and ``min_count`` pixels are returned."""
    w, h = size
    idx = np.nonzero(kept)[0]
    out = []
    if len(idx) == 0:
        return np.zeros((0, 4))
    s = seg[idx]
    n = len(s)
    # centred coordinates (a flip negates them exactly)
    ox, oy = 0.5 * (w - 1), 0.5 * (h - 1)
    a = s[:, 0:2] - (ox, oy)
    b = s[:, 2:4] - (ox, oy)
    d = b - a
    ln = np.hypot(d[:, 0], d[:, 1])
    u = d / np.maximum(ln, 1e-12)[:, None]
    # ends of j in i's frame: along (t) and across (r) i's axis from i's first end
    def frame(pt):
        rel = pt[None, :, :] - a[:, None, :]
        t = rel[..., 0] * u[:, None, 0] + rel[..., 1] * u[:, None, 1]
        r = np.abs(rel[..., 1] * u[:, None, 0] - rel[..., 0] * u[:, None, 1])
        return t, r
    ta, ra = frame(a)
    tb, rb = frame(b)
    across = np.maximum(ra, rb)
    lo_t, hi_t = np.minimum(ta, tb), np.maximum(ta, tb)
    gap = np.maximum(lo_t - ln[:, None], -hi_t)          # > 0: j lies beyond i's ends by this much
    ok = (across <= tol) & (gap <= max_gap)
    ok = ok & ok.T                                        # symmetric: both ways
    np.fill_diagonal(ok, True)
    comp = np.arange(n)
    while True:                                           # connected components: the least index reached
        nxt = np.where(ok, comp[None, :], n).min(axis=1)
        if np.array_equal(nxt, comp):
            break
        comp = nxt
    comp = np.unique(comp, return_inverse=True)[1]
    # the components' pixels (each pixel once)
    where = np.full(len(seg), -1)
    where[idx] = comp
    sel = where[piece] >= 0
    pairs = np.unique(np.column_stack([where[piece[sel]], p[sel]]), axis=0)
    lab, px = pairs[:, 0], pairs[:, 1]
    x, y = xs[px] - ox, ys[px] - oy
    count, mx, my, c, sn, _, worst, lo, hi = _axis_spans(x, y, lab)
    members = np.bincount(comp, minlength=len(count))
    straight = (worst <= tol) | (members == 1)
    good = straight & (count >= min_count) & (hi - lo >= min_len)
    gi = np.nonzero(good)[0]
    cx, cy = mx[gi] + ox, my[gi] + oy
    out.append(np.column_stack([cx + lo[gi] * c[gi], cy + lo[gi] * sn[gi], cx + hi[gi] * c[gi], cy + hi[gi] * sn[gi]]))
    # a bent component: its pieces stay apart, with the lengths asked of each
    apart = ~straight[comp]
    if apart.any():
        one = s[apart]
        pc = np.bincount(piece, minlength=len(seg))[idx][apart]
        one = one[(np.hypot(one[:, 2] - one[:, 0], one[:, 3] - one[:, 1]) >= min_len) & (pc >= min_count)]
        out.append(one)
    return np.concatenate(out)


def _principal_axes(x: np.ndarray, y: np.ndarray, lab: np.ndarray):
    """Per label: (count, mean x, mean y, cos, sin) of its pixels' principal axis, from sums
    of (half-)integer coordinates (exact: the same whatever order the pixels come in)."""
    m = int(lab.max()) + 1
    count = np.bincount(lab, minlength=m).astype(np.float64)
    n = np.maximum(count, 1.0)
    sx, sy = np.bincount(lab, x, m), np.bincount(lab, y, m)
    sxx, syy, sxy = np.bincount(lab, x * x, m), np.bincount(lab, y * y, m), np.bincount(lab, x * y, m)
    mx, my = sx / n, sy / n
    cxx, cyy, cxy = sxx - sx * mx, syy - sy * my, sxy - sx * my
    ang = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    return count, mx, my, np.cos(ang), np.sin(ang)


def _axis_spans(x: np.ndarray, y: np.ndarray, lab: np.ndarray):
    """Per label: ``_principal_axes``, each pixel's place along its label's axis, and per label
    its pixels' farthest distance off the axis and extent along it: (count, mean x, mean y,
    cos, sin, t per pixel, worst, lo, hi)."""
    count, mx, my, c, s = _principal_axes(x, y, lab)
    t = (x - mx[lab]) * c[lab] + (y - my[lab]) * s[lab]
    r = np.abs((y - my[lab]) * c[lab] - (x - mx[lab]) * s[lab])
    m = len(count)
    worst, lo, hi = np.zeros(m), np.full(m, np.inf), np.full(m, -np.inf)
    np.maximum.at(worst, lab, r)
    np.minimum.at(lo, lab, t)
    np.maximum.at(hi, lab, t)
    return count, mx, my, c, s, t, worst, lo, hi


def _dim_share(roi: np.ndarray, black: float, *, cfg: GeometryConfig) -> float:
    """How far an under-exposed region's bright end (its ``cfg.vp_bright_quantile`` level
    above ``black``) falls short of ``cfg.vp_dim_bright_level``: 1 on a normally exposed
    frame, less on one whose every contrast a dark exposure has scaled down (the Canny
    floors are grey levels: on a night frame 2.5 stops darker they alone would decide)."""
    flat = roi[::2, ::2].ravel()
    if flat.size < 16:
        return 1.0
    k = int(cfg.vp_bright_quantile * (flat.size - 1))
    bright = float(np.partition(flat, k)[k]) - black
    return min(1.0, max(bright, 1.0) / cfg.vp_dim_bright_level)


def haze_black_level(roi: np.ndarray, *, cfg: GeometryConfig) -> float:
    """The road region's black level (its ``cfg.vp_black_quantile`` gray level) where haze
    has lifted it against the bright end (the opposite quantile): ramped in over
    ``cfg.vp_haze_black_ratio`` of that ratio; 0 on a clear frame with real blacks (tyres,
    shadows: TuSimple <= 0.21, CULane night 0). A flat road with no dark pixel may read as
    hazed: it only lowers the thresholds of a retry that must confirm its VP."""
    flat = roi[::2, ::2].ravel()
    if flat.size < 16:
        return 0.0
    k = int(cfg.vp_black_quantile * (flat.size - 1))
    black, bright = (float(v) for v in np.partition(flat, (k, flat.size - 1 - k))[[k, flat.size - 1 - k]])
    return lifted_black(black, bright, cfg.vp_haze_black_ratio)


def lifted_black(black: float, bright: float, ratio: tuple) -> float:
    """``black`` where haze has lifted it against ``bright`` (their ratio past ``ratio[0]``,
    ramped in to ``ratio[1]`` so that no frame sits on an edge), else 0."""
    lo, hi = ratio
    ramp = min(1.0, max(0.0, (black / max(bright, 1.0) - lo) / max(hi - lo, 1e-6)))
    return ramp * black


def edge_blur_px(gray: np.ndarray) -> float:
    """Return the blur (Gaussian sigma, px) of a gray image's edges, as Canny sees them.

    A blurred edge's gradient peak falls as 1 / sigma; blurring it again by a known
    ``_BLUR_PROBE_PX`` lowers it by sigma / hypot(sigma, probe), whatever its contrast, so
    the ratio of the two peaks (a high percentile of the L1 gradient: the strongest edges)
    gives sigma. Noise raises the first peak more than the second, so it reads as sharp,
    never as blurred.
    """
    if gray.size < 64:
        return 0.0
    return _edge_blur_of(_canny_input(gray))


def _canny_input(gray: np.ndarray) -> np.ndarray:
    """The gray image as Canny is given it (5 x 5 Gaussian), float32: what both blur measures read."""
    return cv2.GaussianBlur(gray, (5, 5), 0).astype(np.float32)


def _edge_blur_of(src: np.ndarray) -> float:
    """``edge_blur_px`` of an image already smoothed as Canny's input (``_canny_input``)."""

    def peak(image: np.ndarray) -> float:
        grad = cv2.add(cv2.absdiff(cv2.Sobel(image, cv2.CV_32F, 1, 0), 0), cv2.absdiff(cv2.Sobel(image, cv2.CV_32F, 0, 1), 0))
        flat = grad[::2].ravel()
        pos = 0.99 * (flat.size - 1)          # the 99th percentile (linear), by partition: no full sort
        k = int(pos)
        lo, hi = np.partition(flat, (k, min(k + 1, flat.size - 1)))[[k, min(k + 1, flat.size - 1)]]
        return float(lo + (pos - k) * (hi - lo))

    p1 = peak(src)
    ratio = min(peak(cv2.GaussianBlur(src, (0, 0), _BLUR_PROBE_PX)) / max(p1, 1e-6), 0.99)
    return _BLUR_PROBE_PX * ratio / math.sqrt(1.0 - ratio * ratio)


def across_blur_px(gray: np.ndarray) -> float:
    """Return the blur (Gaussian sigma, px) of a gray image ACROSS its lane lines: along its rows.

    Each of the strongest x-gradient pixels (``_ACROSS_TOP_SHARE`` of them) is blurred
    again by ``_BLUR_PROBE_PX`` along x only, and the median ratio of the two gradients
    gives sigma as in ``edge_blur_px``. Thin lines read blurrier than steps (their two
    edges meet under the probe): ``line_blur_px`` takes that excess off.
    """
    if gray.size < 64:
        return 0.0
    return _across_blur_of(_canny_input(gray))


def _across_blur_of(src: np.ndarray) -> float:
    """``across_blur_px`` of an image already smoothed as Canny's input (``_canny_input``)."""
    first = cv2.absdiff(cv2.Sobel(src, cv2.CV_32F, 1, 0), 0)
    again = cv2.absdiff(cv2.Sobel(cv2.GaussianBlur(src, (int(6 * _BLUR_PROBE_PX) | 1, 1), _BLUR_PROBE_PX),
                                  cv2.CV_32F, 1, 0), 0)
    flat = first[::2].ravel()
    k = int((1.0 - _ACROSS_TOP_SHARE) * (flat.size - 1))
    strong = first >= max(float(np.partition(flat, k)[k]), 1e-3)
    if not strong.any():   # a flat region: no edge to read a blur from
        return 0.0
    ratio = min(float(np.median(again[strong] / first[strong])), 0.99)
    return _BLUR_PROBE_PX * ratio / math.sqrt(1.0 - ratio * ratio)


def line_blur_px(gray: np.ndarray) -> float:
    """Return the blur (Gaussian sigma, px) lane lines see in a gray image: ``edge_blur_px``,
    or the blur across the lines (``across_blur_px``, less its sharp-footage excess
    ``_ACROSS_SHARP_EXCESS_PX`` in quadrature) where that is more.

    ``edge_blur_px`` reads the strongest edges in any direction, and a smear along the rows
    (camera shake, motion blur) leaves the horizontal ones (car bodies, bridge decks, the
    horizon) as sharp as before: it reads such a frame as sharp while every lane line,
    which crosses the rows, is spread (shared frames at 640 px, road region: clean 1.2-1.7
    either way; a smear of 0.012 of the width: edge 1.4-1.9, this 2.3-3.2)."""
    return max(edge_blur_px(gray), _across_line_blur_px(gray))


def _across_line_blur_px(gray: np.ndarray) -> float:
    """``across_blur_px`` less its sharp-footage excess ``_ACROSS_SHARP_EXCESS_PX`` (quadrature)."""
    return _less_sharp_excess(across_blur_px(gray))


def _less_sharp_excess(across: float) -> float:
    """An ``across_blur_px`` less its sharp-footage excess ``_ACROSS_SHARP_EXCESS_PX`` (quadrature)."""
    return math.sqrt(max(0.0, across * across - _ACROSS_SHARP_EXCESS_PX ** 2))


def frame_blur_px(gray: np.ndarray, *, across: bool = False) -> float:
    """``edge_blur_px`` (with ``across``: the across-line part of ``line_blur_px`` alone, for a
    caller that has the edge blur already) of a gray frame region measured on
    its ``_WORK_WIDTH_PX`` copy (the units the sharp references ``cfg.vp_sharp_blur_frac``,
    ``cfg.cue_sharp_blur_frac`` are in), in the region's own px."""
    h, w = gray.shape[:2]
    measure = _across_line_blur_px if across else edge_blur_px
    if w <= _WORK_WIDTH_PX:
        return measure(gray)
    small = cv2.resize(gray, (_WORK_WIDTH_PX, max(8, round(h * _WORK_WIDTH_PX / w))), interpolation=cv2.INTER_AREA)
    return measure(small) * w / _WORK_WIDTH_PX


def frame_blurs_px(gray: np.ndarray) -> tuple[float, float]:
    """(``frame_blur_px(gray)``, ``frame_blur_px(gray, across=True)``), the two from one work
    copy of the region and one smoothing of it (each alone makes both)."""
    h, w = gray.shape[:2]
    small = gray if w <= _WORK_WIDTH_PX else \
        cv2.resize(gray, (_WORK_WIDTH_PX, max(8, round(h * _WORK_WIDTH_PX / w))), interpolation=cv2.INTER_AREA)
    if small.size < 64:
        return 0.0, 0.0
    src = _canny_input(small)
    edge, across = _edge_blur_of(src), _less_sharp_excess(_across_blur_of(src))
    return (edge, across) if w <= _WORK_WIDTH_PX else (edge * w / _WORK_WIDTH_PX, across * w / _WORK_WIDTH_PX)


def support_unit_px(size: tuple[int, int], *, cfg: GeometryConfig) -> float:
    """The length VP support is measured in: the frame width, or ``cfg.vp_support_aspect``
    times its height when that is less. Road lines span a share of the frame's height, so
    on a wide frame (CULane's 1640x590) they are short against its width."""
    w, h = size
    return min(float(w), cfg.vp_support_aspect * float(h))


def _vote_vanishing_point(seg: np.ndarray, size: tuple[int, int], *, cfg: GeometryConfig, bottom_y: float | None = None):
    """Vote for the VP over a grid of candidates; return ((x, y), support_px) or (None, 0)."""
    w, h = size
    road_end = float(h) if bottom_y is None else float(bottom_y)
    if len(seg) < 2:
        return None, 0.0
    p0, p1 = seg[:, :2], seg[:, 2:]
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    normal = np.column_stack([-d[:, 1], d[:, 0]]) / length[:, None]
    offs = -(normal * p0).sum(axis=1)
    mid_y = 0.5 * (p0[:, 1] + p1[:, 1])
    # Dash-cams look ahead: the road's VP is near the middle, never in a corner.
    gx = np.linspace(0.3 * w, 0.7 * w, 41)
    gy = np.linspace(0.25 * h, 0.7 * h, 46)
    cx, cy = np.meshgrid(gx, gy)
    cand = np.column_stack([cx.ravel(), cy.ravel()])
    dist = np.abs(cand @ normal.T + offs)                     # (n_cand, n_seg)
    tol = cfg.vp_tolerance_frac * w
    below = mid_y[None, :] > cand[:, 1:2]                     # road lines lie below their VP
    # Left-of-VP and right-of-VP support counted apart: a pair of converging lines beats
    # one long line through many candidates.
    left = (0.5 * (p0[:, 0] + p1[:, 0]))[None, :] < cand[:, 0:1]
    # Road lines fill the region below their VP; clutter (trees, cars) sits just under a
    # wrong, high candidate. Weight each segment by its relative depth below the candidate.
    depth = np.clip((mid_y[None, :] - cand[:, 1:2]) / np.maximum(h - cand[:, 1:2], 1.0), 0.0, 1.0)
    vote = np.where((dist < tol) & below, length[None, :] * depth, 0.0)
    sup_l = (vote * left).sum(axis=1)
    sup_r = (vote * ~left).sum(axis=1)
    score = np.sqrt(sup_l * sup_r) + 0.25 * (sup_l + sup_r)
    # A VP needs converging lines from both sides; one long line is met by every point on it.
    # The side test is the road's (``_road_support``), taken over every candidate before the
    # pick: a long line alone outscores a pair with one faint side (a night frame's dashes),
    # and whether it wins would decide, by a threshold's hair, between that pair's VP and none.
    road_depth = np.clip((mid_y[None, :] - cand[:, 1:2]) / np.maximum(road_end - cand[:, 1:2], 1.0), 0.0, 1.0)
    road_vote = np.where((dist < tol) & below, length[None, :] * road_depth, 0.0)
    sides_ok = np.minimum((road_vote * left).sum(axis=1), (road_vote * ~left).sum(axis=1)) \
        >= cfg.vp_min_side_frac * support_unit_px(size, cfg=cfg)
    if not sides_ok.any():
        return None, 0.0
    best = int(np.argmax(np.where(sides_ok, score, -1.0)))
    sup_l, sup_r = _road_support(length, mid_y, (dist[best] < tol) & below[best], left[best], cand[best, 1], road_end)
    inl = (dist[best] < 2 * tol) & below[best]
    # Noise and clutter give many segments but few through any one point.
    if inl.sum() < 2 or length[inl].sum() < cfg.vp_min_inlier_frac * length.sum():
        return None, 0.0
    # Least-squares intersection of the inlier lines, weighted by length.
    nrm, off, wt = normal[inl], offs[inl], length[inl]
    a = (nrm * wt[:, None]).T @ nrm
    b = -(nrm * wt[:, None]).T @ off
    if abs(np.linalg.det(a)) < 1e-6 * (wt.sum() ** 2):
        return tuple(cand[best]), float(score[best])
    vp = np.linalg.solve(a, b)
    if np.hypot(*(vp - cand[best])) > 4 * tol:   # ill-conditioned refit: keep the grid vote
        vp = cand[best]
    return (float(vp[0]), float(vp[1])), float(min(sup_l, sup_r) + 0.25 * (sup_l + sup_r))


def _road_support(length: np.ndarray, mid_y: np.ndarray, through: np.ndarray, left: np.ndarray, vp_y: float,
                  road_end: float) -> tuple[float, float]:
    """The support (left, right of the VP) of the segments ``through`` a VP at row ``vp_y``:
    their lengths weighted by their depth below it as a share of the road's, which ends at
    ``road_end`` (the hood's top, else the frame's bottom).

    A deep hood (CULane's covers 31 % of the frame) hides the near road, and a night frame
    shows its lines only as far as the headlights reach: counted against the frame's
    height, the lines it does show (CULane 00810: 34 of the 49 needed) weigh as if most of
    them were missing. The pick among candidates keeps the frame's depth weights."""
    depth = np.clip((mid_y - vp_y) / max(road_end - vp_y, 1.0), 0.0, 1.0)
    vote = np.where(through, length * depth, 0.0)
    return float(vote[left].sum()), float(vote[~left].sum())


def _lane_width_from_segments(seg: np.ndarray, vp, bottom_y: float, size, *, cfg: GeometryConfig) -> float | None:
    """Ego lane width (px) at ``bottom_y`` from segments through the VP, or None."""
    w, _ = size
    if len(seg) == 0:
        return None
    p0, p1 = seg[:, :2], seg[:, 2:]
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    normal = np.column_stack([-d[:, 1], d[:, 0]]) / length[:, None]
    offs = -(normal * p0).sum(axis=1)
    through = np.abs(normal @ np.asarray(vp) + offs) < 2 * cfg.vp_tolerance_frac * w
    if through.sum() < 2:
        return None
    # x where each line through the VP crosses the bottom row
    mid = 0.5 * (p0 + p1)
    t = (bottom_y - vp[1]) / np.maximum(mid[:, 1] - vp[1], 1e-6)
    xb = vp[0] + t * (mid[:, 0] - vp[0])
    cx = w / 2.0
    bins = np.linspace(-1.0 * w, 2.0 * w, 151)  # 0.02 w bins, lines may leave the frame sides
    hist, _ = np.histogram(xb[through], bins=bins, weights=length[through])
    hist = np.convolve(hist, [0.5, 1.0, 0.5], mode="same")
    centres = 0.5 * (bins[1:] + bins[:-1])

    def nearest(side_mask):
        hs = np.where(side_mask, hist, 0.0)
        if hs.max() <= 0:
            return None
        strong = np.nonzero(hs >= 0.4 * hs.max())[0]
        i = strong[np.argmin(np.abs(centres[strong] - cx))]
        return float(centres[i])

    xl = nearest((centres < cx - 0.1 * w) & (centres > cx - 1.0 * w))
    xr = nearest((centres > cx + 0.1 * w) & (centres < cx + 1.0 * w))
    if xl is None or xr is None:
        return None
    width = xr - xl
    if not 0.3 * w <= width <= 1.6 * w:
        return None
    return width


def _row_edges(gray: np.ndarray, band: int) -> tuple[np.ndarray, np.ndarray]:
    """The bottom ``band`` rows blurred, and per row the median |d/dy| over the middle
    columns (a lane marking lights only a few of them; a hood edge all)."""
    h, w = gray.shape
    sub = cv2.GaussianBlur(gray[h - band:], (5, 5), 0).astype(np.float32)
    x0, x1 = int(0.3 * w), int(0.7 * w)
    dy = np.abs(cv2.Sobel(sub[:, x0:x1], cv2.CV_32F, 0, 1, ksize=3))
    row_edge = np.median(dy, axis=1)
    row_edge[:3] = 0   # Sobel rows at the band border see the cut, not the scene
    row_edge[-3:] = 0
    return sub[:, x0:x1], row_edge


def detect_hood_top(gray: np.ndarray, *, cfg: GeometryConfig) -> float | None:
    """Return the image row (work px) where a hood starts, or None when there is none.

    The hood edge is a strong horizontal edge lit across the whole middle of the bottom
    band (``cfg.hood_search_frac``). A deeper hood (a camera mounted low or far back, as
    CULane's: a third of the frame) is looked for up to ``cfg.hood_deep_frac``, where shadow
    and road edges are common, so it must stand out: ``cfg.hood_deep_rel`` times the band's
    median row edge, and every row below it (nearly: 90 %) darker than the road above it
    (``cfg.hood_dark_ratio``) - true of a hood in daylight and at night alike, when its top
    edge is the end of the headlight cone, but not of a shadow band across the road.
    A glossy hood at night mirrors the lit road and street lamps, so its edge may not
    stand out from its own reflections: then the topmost edge row below which the image
    stays dark (90 %) and is mostly unlit (``_unlit_hood_row``) is the hood.
    On a night view the dark tests count levels from the frame's own black level
    (``night_black_level``): haze and veiling glare lift a dark hood towards the airlight,
    but not above the lifted black.
    """
    h = gray.shape[0]
    band = max(8, int(cfg.hood_search_frac * h))
    deep = max(8, int(cfg.hood_deep_frac * h))
    # A dark deep hood first: its own lower rows (dashboard, reflections) may hold an edge as
    # strong as a shallow hood's. A bright (daylight CarND) hood never passes its dark tests.
    if deep > band:
        black = night_black_level(gray, deep, cfg=cfg)
        top = _deep_hood_row(cv2.subtract(gray, black) if black >= 1 else gray, deep, cfg=cfg)
    else:
        top = None
    if top is not None:
        return top
    _, row_edge = _row_edges(gray, band)
    r = int(np.argmax(row_edge))
    if row_edge[r] >= cfg.hood_min_edge and r < band - 3:
        return float(h - band + r)
    return None


def night_black_level(gray: np.ndarray, deep: int, *, cfg: GeometryConfig) -> float:
    """The black level the dark-hood tests count from: the frame's ``cfg.hood_black_quantile``
    gray level on a night view, else 0.

    Haze ``(1 - A) * frame + A * airlight`` lifts the black level by as much as every other
    level and scales every contrast above it by ``1 - A``, so shares of the level above it
    do not change with haze (a clear night frame's black level is 0: nothing changes). A
    night view is one whose top band (``cfg.hood_sky_frac``, the sky) sits nearer the black
    level than ``cfg.hood_night_sky_share`` of the road just above the ``deep`` bottom rows.
    In daylight the darkest pixels may be the road itself (a flat grey road under a bright
    sky): counted from them, any darker stretch of road would look like a hood.
    """
    h = gray.shape[0]
    flat = gray[::2, ::2].ravel()
    k = min(flat.size - 1, int(cfg.hood_black_quantile * flat.size))
    black = float(np.partition(flat, k)[k])
    top = h - deep
    road = float(gray[max(0, top - max(3, int(0.03 * h))):top].mean()) if top > 0 else 0.0
    sky = float(np.median(gray[: max(1, int(cfg.hood_sky_frac * h))]))
    return black if sky - black < cfg.hood_night_sky_share * (road - black) else 0.0


def _deep_hood_row(gray: np.ndarray, deep: int, *, cfg: GeometryConfig) -> float | None:
    """The top row (work px) of a dark hood in the bottom ``deep`` rows of ``gray`` (levels
    above the frame's black level), or None (see ``detect_hood_top``)."""
    h = gray.shape[0]
    sub, row_edge = _row_edges(gray, deep)
    # Edges against the road's level, darkness as shares of it: the tests follow exposure.
    m = max(3, int(0.03 * h))
    r = int(np.argmax(row_edge))
    typical = float(np.median(row_edge[3:-3]))
    shares = _below_shares(sub, r, m)
    if shares is not None and row_edge[r] >= cfg.hood_deep_min_edge * shares[2] \
            and row_edge[r] >= cfg.hood_deep_rel * typical and shares[0] <= cfg.hood_dark_ratio:
        return float(h - deep + r)
    # The top band's level: the night sky is darker than the lit road, a daylight sky is not.
    sky = float(np.median(gray[: max(1, int(cfg.hood_sky_frac * h))]))
    r = _unlit_hood_row(sub, row_edge, m, sky_level=sky, cfg=cfg)
    return None if r is None else float(h - deep + r)


def _below_shares(sub: np.ndarray, r: int, m: int) -> tuple[float, float, float] | None:
    """(90th percentile, median) of the row means below row ``r`` of ``sub``, as shares of
    the mean of the ``m`` rows just above it, and that mean (>= 1); None when either side
    is empty."""
    above, below = sub[max(0, r - m):max(1, r - 2)], sub[r + 3:]
    if above.size == 0 or below.size == 0:
        return None
    rows_below = below.mean(axis=1)
    level = max(float(above.mean()), 1.0)
    return float(np.percentile(rows_below, 90)) / level, float(np.median(rows_below)) / level, level


def _unlit_hood_row(sub: np.ndarray, row_edge: np.ndarray, m: int, *, sky_level: float,
                    cfg: GeometryConfig) -> int | None:
    """The topmost local maximum of the row edge (at least ``cfg.hood_deep_min_edge`` of the
    road level above it) below which the rows stay darker than ``cfg.hood_dark_ratio`` (90 %)
    and are mostly (median) darker than ``cfg.hood_unlit_ratio`` of the road just above: an
    unlit hood. A shadow band ends in lit road (the 90 % test), a darker stretch of road is
    not this dark. Only at night (the road above lit brighter than ``sky_level``, the frame's
    top band): a glossy hood mirrors a lit road in the dark; in daylight a tree's shadow
    reaching a dark hood would pass the darkness tests too."""
    for r in range(m + 2, len(row_edge) - 4):
        e = row_edge[r]
        if e < row_edge[r - 1] or e < row_edge[r + 1]:
            continue
        shares = _below_shares(sub, r, m)
        if shares is not None and e >= cfg.hood_deep_min_edge * shares[2] and shares[2] > sky_level \
                and shares[0] <= cfg.hood_dark_ratio and shares[1] <= cfg.hood_unlit_ratio:
            return r
    return None


def bar_gradient_keep(width_px: float, blur_px: float, sharp_px: float) -> float:
    """How much of its steepest gradient a bright bar ``width_px`` wide keeps under blur
    ``blur_px`` against a sharp frame's ``sharp_px`` (Gaussian sigmas): a bar's edge under
    sigma s peaks at about (1 - exp(-w^2 / 2 s^2)) / s of its contrast, so a wide bar (a
    step) falls as 1 / s, a bar thinner than the blur as w / s^2: both its edges flatten
    and meet. 1 for a frame as sharp as the reference or sharper."""
    if blur_px <= sharp_px or width_px <= 0:
        return 1.0

    def peak(s: float) -> float:
        return (1.0 - math.exp(-width_px * width_px / (2.0 * s * s))) / s

    return peak(blur_px) / max(peak(max(sharp_px, 1e-3)), 1e-9)


def _vote_with_retries(gray: np.ndarray, bottom: float, blur_scale: float, line_scale: float | None = None, *,
                       cfg: GeometryConfig):
    """The VP (work px) and the segments it was voted from, or (None, None).

    Low-contrast frames (concrete, haze) give too few edges at the normal thresholds: one
    retry with lower ones (``cfg.vp_retry_edge_scale``, ``blur_scale`` for a blurred frame).
    A frame with a hood above ``bottom`` that gives none is voted again with the support
    counted against the road above the hood (``_road_support``): only frames that had no VP
    at all take this path, and its VP must clear the support needed by ``cfg.vp_hood_margin``
    and be voted again by thresholds that much higher (a clutter VP a little over the need,
    or one that moves with the threshold, is not taken: CULane 02250 darker, 02250 JPEG 95).
    A hazed frame (``haze_black_level`` > 0) that still gives none is tried again with the
    thresholds counted from its lifted black level. Those are low, and where the headlight
    cone's texture and banding pass them the vote follows the threshold chaotically: a VP
    found there is kept only when the thresholds (floors too) raised by ``cfg.vp_haze_margin``
    vote for the same one (within twice the vote tolerance; with fewer edges, its support
    need not reach ``cfg.vp_min_support_frac``). A blurred frame that gives none at all is
    voted again the same three ways with Canny scaled by ``line_scale``, the share of its
    gradient a far line keeps under the blur (``bar_gradient_keep``: thin lines fall as
    1 / sigma^2, the retry's ``blur_scale`` follows steps, 1 / sigma); earlier VPs are kept.
    """
    sh, sw = gray.shape
    top = int(cfg.vp_search_top_frac * sh)
    black = haze_black_level(gray[top:max(top + 8, int(bottom))], cfg=cfg)
    memo: dict = {}   # segments per Canny threshold pair, for this frame's region
    # (edge scale, floor scale) pairs
    passes = [((1.0, 1.0), (blur_scale * cfg.vp_retry_edge_scale, 1.0))]
    if line_scale is not None and line_scale < blur_scale:
        passes.append(((line_scale * cfg.vp_retry_edge_scale, 1.0),))   # a far line's share (``bar_gradient_keep``)
    lowered = blurred_floor_passes(blur_scale, line_scale, cfg=cfg)
    if lowered:   # the last: the blurred retries with Canny's floors lowered as the edges are
        passes.append(lowered)

    def vote(scales: tuple[float, float], blk: float, margin: float = 1.0, road_end: float | None = None,
             need: float = 1.0):
        edge_scale, floor_scale = scales
        seg = _segments(gray, cfg=cfg, bottom_y=bottom, edge_scale=edge_scale, black=blk,
                        floor_scale=margin * floor_scale, memo=memo)
        vp, support = _vote_vanishing_point(seg, (sw, sh), cfg=cfg, bottom_y=road_end)
        if vp is None or support < need * cfg.vp_min_support_frac * support_unit_px((sw, sh), cfg=cfg) \
                or vp[1] >= bottom - 0.1 * sh:
            return None, seg
        return vp, seg

    def confirmed(vp, scales: tuple[float, float], blk: float, margin: float, road_end: float | None = None) -> bool:
        """Thresholds (floors too) ``margin`` times higher vote for the same VP."""
        check, _ = _vote_vanishing_point(_segments(gray, cfg=cfg, bottom_y=bottom, edge_scale=margin * scales[0],
                                                   black=blk, floor_scale=margin * scales[1], memo=memo), (sw, sh),
                                         cfg=cfg, bottom_y=road_end)
        return check is not None and math.hypot(vp[0] - check[0], vp[1] - check[1]) <= 2 * cfg.vp_tolerance_frac * sw

    for pairs in passes:
        for scales in pairs:
            vp, seg = vote(scales, 0.0)
            if vp is not None:
                return vp, seg
        if bottom < sh - 1:
            # a hood: the road's lines can only fill the rows above it (``_road_support``)
            m = cfg.vp_hood_margin
            for scales in pairs:
                vp, seg = vote(scales, 0.0, road_end=bottom, need=m)
                if vp is not None and confirmed(vp, scales, 0.0, m, road_end=bottom):
                    return vp, seg
        if black <= 0:
            continue
        for scales in pairs:
            vp, seg = vote(scales, black)
            if vp is not None and confirmed(vp, scales, black, cfg.vp_haze_margin):
                return vp, seg
    return None, None


def blurred_floor_passes(blur_scale: float, line_scale: float | None = None, *,
                         cfg: GeometryConfig) -> tuple[tuple[float, float], ...]:
    """The (edge scale, floor scale) pairs of a blurred frame's last VP retries: the step and
    far-line retries (``cfg.vp_retry_edge_scale`` times ``blur_scale``, ``line_scale``) with
    Canny's fixed floors scaled by the same share of the gradient the blur leaves; none on a
    frame as sharp as the reference or without ``cfg.vp_floor_follows_blur``.

    The floors are grey levels for a sharp frame's noise and JPEG steps; on a dark frame
    (a night road's median 12-18 levels) they, not the median's multiples, set both
    thresholds, so retries that lower only the multiples meet the same floors and find the
    same edges (CULane night frames at blur 0.004 of the width: 7-10 segments in every pass,
    no VP). Blur lowers the noise's gradients more than an edge's (a pixel's noise spreads
    over sigma^2 px, an edge's step over sigma), and a noisy frame reads as sharp
    (``edge_blur_px``): floors lowered as the edges are keep their margin over the noise."""
    if not cfg.vp_floor_follows_blur or blur_scale >= 1.0:
        return ()
    r = cfg.vp_retry_edge_scale
    out = [(blur_scale * r, blur_scale)]
    if line_scale is not None and line_scale < blur_scale:
        out.append((line_scale * r, line_scale))
    return tuple(out)


def _canny_scales(blur: float, sharp: float, width: float, *, cfg: GeometryConfig) -> tuple[float, float]:
    """(step, far line) Canny scales of a frame with edge blur ``blur`` against sharp footage's
    ``sharp``: an edge's gradient falls as 1 / sigma, a far line's as ``bar_gradient_keep``."""
    blur_scale = min(1.0, sharp / blur) if blur > 0 else 1.0
    return blur_scale, min(blur_scale, bar_gradient_keep(cfg.vp_far_line_frac * width, blur, sharp))


def _estimate_auto(frame_bgr: np.ndarray, *, cfg: GeometryConfig):
    """Return (vp, bottom_y, lane_width_px) in frame px; vp None when no VP is found (the
    hood is still reported); None when the frame shows nothing to estimate from."""
    h, w = frame_bgr.shape[:2]
    if w < 32 or h < 32 or w < 0.8 * h:   # tiny or portrait: no road estimate from this
        return None
    scale = _WORK_WIDTH_PX / w
    small = cv2.resize(frame_bgr, (_WORK_WIDTH_PX, max(8, round(h * scale))), interpolation=cv2.INTER_AREA)
    gray = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY) if small.ndim == 3 else small
    sh, sw = gray.shape
    if float(gray.std()) < 3.0:   # flat frame: nothing to see
        return None
    if cfg.override_bottom_frac > 0:
        bottom = cfg.override_bottom_frac * sh
    else:
        hood = detect_hood_top(gray, cfg=cfg)
        bottom = (hood - 0.01 * sh) if hood is not None else sh - 0.5
    # A blurred frame's edges are as long but less steep (gradient ~ 1 / sigma): the Canny
    # thresholds follow the blur measured on the road region, never above their sharp value.
    top = int(cfg.vp_search_top_frac * sh)
    region = gray[top:max(top + 8, int(bottom))]
    blur = edge_blur_px(region)
    sharp = cfg.vp_sharp_blur_frac * sw
    vp, seg = _vote_with_retries(gray, bottom, *_canny_scales(blur, sharp, sw, cfg=cfg), cfg=cfg)
    if vp is None and cfg.vp_follows_smear:
        # a smear blurs the lane lines' edges, which the strongest edges (a frame shaken up and
        # down: its poles, its lights' sides) need not show: voted again at the lines' blur
        smeared = lane_edge_blur_px(frame_smear(region, sharp_anisotropy_frac=cfg.vp_smear_sharp_frac))
        if smeared > max(blur, sharp):   # (as sharp as the reference: the same thresholds, the same vote)
            vp, seg = _vote_with_retries(gray, bottom, *_canny_scales(smeared, sharp, sw, cfg=cfg), cfg=cfg)
    if vp is None:
        return None, bottom * h / sh, None
    width = _lane_width_from_segments(seg, vp, bottom, (sw, sh), cfg=cfg)
    sx, sy = w / sw, h / sh
    return (vp[0] * sx, vp[1] * sy), bottom * sy, (width * sx if width is not None else None)


def refined_width(frame_bgr, vp, bottom: float, width: float | None, size, *, cfg: GeometryConfig,
                   measure: WidthMeasure | None) -> float | None:
    """The lane width (image px at ``bottom``) after two ``measure`` passes (the view
    changes with the scale); ``width`` is the segment-based first guess, None if none.

    The second pass confirms the first: a width whose own view measures no plausible lane
    (on 14900 under a colour cast the first pass spans a line and a neighbour's dots,
    1706 px, and its view then measures 2697) is a knife-edge pick, not a scale, and the
    first guess is kept. The first pass confirms the segment guess likewise: when its view
    measures no lane (one line seen, at night), the guess is the nearest strong segment
    peaks each side (a kerb, a railing: CULane 04800 at low-res 0.5 took 492 px for a
    418 px lane) and None is returned, so the default camera height sets the scale.
    Without a ``measure`` the segment guess is the width."""
    try:
        if width is not None and not plausible_width(width, vp, size, bottom, cfg=cfg):
            width = None
        guess = width
        for attempt in range(2):
            g = build_geometry(size, vp, cfg=cfg, bottom_y=bottom, lane_width_px=width, source="auto")
            better = measure(frame_bgr, g) if measure is not None and frame_bgr.ndim == 3 else None
            if better is None or not plausible_width(better, vp, size, bottom, cfg=cfg):
                # not confirmed in its own view: the first measurement falls back to the
                # segment guess, the segment guess itself to none (the default camera height)
                width = guess if attempt or measure is None else None
                break
            width = better
    except ValueError:
        pass
    return width


def estimate_geometry(
    frame_bgr: np.ndarray,
    *,
    cfg: GeometryConfig,
    previous: RoadGeometry | None = None,
    measure_width: WidthMeasure | None = None,
) -> RoadGeometry:
    """Estimate the road geometry from one frame, optionally blended with ``previous``.

    The VP is voted from line segments; the lane width at the bottom row (the metre
    scale) comes from ``measure_width`` (the pipeline measures the two ego marking peaks
    in the bird's-eye view), else from the segments, else from a camera
    ``cfg.default_camera_height_m`` high.

    Parameters
    ----------
    frame_bgr : ndarray (H, W, 3) uint8, BGR (gray (H, W) / (H, W, 1) and BGRA accepted)
    cfg : GeometryConfig
    previous : RoadGeometry, optional
        Earlier estimate for the same video; the new one is blended into it
        (``cfg.vp_blend``) and it is kept when this frame gives no estimate.
    measure_width : callable ``(frame_bgr, geometry) -> float | None``, optional
        Measures the ego lane's width (image px at ``geometry.bottom_y``) in a candidate
        view; without it the segment-based width is kept.

    Returns
    -------
    RoadGeometry
        source "config" when the config overrides the VP, "auto" when estimated (now or
        before), "default" when nothing could be estimated. Never raises for bad frames.
    """
    h, w = frame_bgr.shape[:2]
    size = (max(int(w), 1), max(int(h), 1))
    if frame_bgr.size:   # gray and BGRA are accepted as the pipeline accepts them
        frame_bgr = as_frame(frame_bgr).to_bgr()
    if previous is not None and tuple(previous.image_size) != size:
        previous = None
    if len(cfg.override_vanishing_point_frac) == 2:
        if previous is not None and previous.source == "config":
            return previous
        return config_geometry(size, cfg=cfg)
    try:
        found = _estimate_auto(frame_bgr, cfg=cfg) if frame_bgr.size else None
    except cv2.error:  # OpenCV rejects odd inputs (e.g. 1-px images): treat as no estimate
        found = None
    if found is None or found[0] is None:
        if previous is not None:
            return previous
        # no VP, but a hood found is still no road: the default view starts above it
        return default_geometry(size, cfg=cfg, bottom_y=found[1] if found is not None else None)
    vp, bottom, width = found
    # The segment-based width is a first guess; the measurement in the bird's-eye view
    # (two refinement passes: the view changes with the scale) decides.
    if cfg.override_lane_width_frac > 0:
        width = cfg.override_lane_width_frac * size[0]   # the scale is given: nothing to measure
    else:
        width = refined_width(frame_bgr, vp, bottom, width, size, cfg=cfg, measure=measure_width)
    if previous is not None and previous.source == "auto":
        a = cfg.vp_blend
        pvx, pvy = previous.vanishing_point
        if math.hypot(vp[0] - pvx, vp[1] - pvy) > cfg.vp_jump_frac * size[0]:
            return previous   # a single frame's VP far from the settled one is clutter, not a new pitch
        vp = (pvx + a * (vp[0] - pvx), pvy + a * (vp[1] - pvy))
        bottom = previous.bottom_y + a * (bottom - previous.bottom_y)
        width = previous.lane_width_px if width is None else previous.lane_width_px + a * (width - previous.lane_width_px)
    try:
        return build_geometry(size, vp, cfg=cfg, bottom_y=bottom, lane_width_px=width, source="auto")
    except (ValueError, np.linalg.LinAlgError):
        return previous if previous is not None else default_geometry(size, cfg=cfg)


def vanishing_point_from_lines(left_fit, right_fit, geometry: RoadGeometry) -> tuple[float, float] | None:
    """Intersect the near-field tangents of two bird's-eye line fits in the image.

    Lane lines are parallel on the road, so their tangents at the car meet on the horizon
    (at the VP of the car's current heading). Returns image px (x, y), or None when the
    tangents are near-parallel in the image or meet outside the frame's middle band.
    """
    _bw, bh = geometry.bev_size
    y0, y1 = bh - 1.0, 0.5 * bh
    ends = []
    for a, b, c in (left_fit, right_fit):
        x0 = (a * y0 + b) * y0 + c
        slope = 2 * a * y0 + b
        ends += [[x0, y0], [x0 + slope * (y1 - y0), y1]]
    pts = apply_homography(geometry.image_from_bev, ends)
    if not np.isfinite(pts).all():
        return None
    # homogeneous lines through each pair of image points, then their intersection
    # (cross products written out: np.cross costs ~20 us a call on 3-vectors)
    (px, py), (qx, qy), (rx, ry), (sx, sy) = pts.tolist()
    l1 = (py - qy, qx - px, px * qy - qx * py)
    l2 = (ry - sy, sx - rx, rx * sy - sx * ry)
    x = (l1[1] * l2[2] - l1[2] * l2[1], l1[2] * l2[0] - l1[0] * l2[2], l1[0] * l2[1] - l1[1] * l2[0])
    if abs(x[2]) < 1e-9:
        return None
    vx, vy = x[0] / x[2], x[1] / x[2]
    w, h = geometry.image_size
    if not (0.2 * w < vx < 0.8 * w and 0.2 * h < vy < min(0.8 * h, geometry.bottom_y - 0.05 * h)):
        return None
    return float(vx), float(vy)



__all__ = ["WidthMeasure", "detect_hood_top", "estimate_geometry", "plausible_width", "refined_width", "support_unit_px",
           "vanishing_point_from_lines"]
