"""The sparse marking cues: raised dots and concrete slab joints, found band by band in
the frame and warped into the bird's-eye view (paint is ``lane.markings.threshold``)."""

from __future__ import annotations

import dataclasses
import functools
import math

import cv2
import numpy as np

from ..config import ThresholdConfig
from ..geometry.horizon import frame_blurs_px
from ..geometry.road import RoadGeometry, apply_homography, warp_to_bev
from ..io.frames import as_frame, coarse_gray
from .threshold import _ramp, as_mask, haze_black, noise_sigma, percentile_u8, thin_cue_sets


@functools.lru_cache(maxsize=16)
def _cue_bands(geometry: RoadGeometry, max_ratio: float = 1.5) -> tuple[tuple[int, int, int, int, float], ...]:
    """Image regions of the bird's-eye view's road, each with one scale.

    Returns ((y0, y1, x0, x1, px_per_bev_px), ...): image rows [y0, y1) and columns
    [x0, x1) that the view sees, banded so that the image px per bird's-eye px (across
    the road) changes by at most ``max_ratio`` within a band.
    """
    bw, bh = geometry.bev_size
    rows = np.arange(bh - 1, -1, -1, dtype=np.float64)     # nearest road first
    left = apply_homography(geometry.image_from_bev, np.column_stack([np.zeros_like(rows), rows]))
    right = apply_homography(geometry.image_from_bev, np.column_stack([np.full_like(rows, bw - 1.0), rows]))
    foot = (right[:, 0] - left[:, 0]) / (bw - 1.0)
    img_y = left[:, 1]
    w, h = geometry.image_size
    bands = []
    start = 0
    for i in range(1, len(rows) + 1):
        if i == len(rows) or not foot[i] > foot[start] / max_ratio:
            part = slice(start, i)
            y1 = min(h, math.ceil(img_y[start]) + 2)
            y0 = max(0, math.floor(img_y[i - 1]) - 1)
            if y1 - y0 >= 2 and np.isfinite(foot[part]).all() and foot[start] > 0:
                # a margin of 0.6 m: the two-sided tests look that far beside a line
                margin = 0.6 * foot[start] / geometry.m_per_px
                x0 = max(0, math.floor(left[part, 0].min() - margin))
                x1 = min(w, math.ceil(right[part, 0].max() + margin))
                if x1 - x0 >= 8:
                    bands.append((y0, y1, x0, x1, float(np.median(foot[part]))))
            start = i
    return tuple(bands)


_WEAK_DOT_BLURS = 4.0   # a dot wider than this many blur sigmas keeps > 95 % of its peak: no weak test there


def _without_paint(bev_dots: np.ndarray, *, cfg: ThresholdConfig, m_per_px: float) -> np.ndarray:
    """Drop bright runs longer than ``cfg.dot_max_length_m``: painted lines (the paint
    mask's business), not dots."""
    paint_px = round(cfg.dot_max_length_m / max(m_per_px, 1e-6))
    if paint_px > 1 and bev_dots.shape[0] > paint_px:
        return cv2.subtract(bev_dots, cv2.morphologyEx(bev_dots, cv2.MORPH_OPEN, np.ones((paint_px, 1), np.uint8)))
    return bev_dots


def _runs(bev_mask: np.ndarray, length_px: int) -> np.ndarray:
    """The parts of a bird's-eye mask that run ``length_px`` rows along the road in one column."""
    if length_px > 1 and bev_mask.shape[0] > length_px:
        return cv2.morphologyEx(bev_mask, cv2.MORPH_OPEN, np.ones((length_px, 1), np.uint8))
    return bev_mask


def weak_joint_share(across_px: float, sharp_px: float, *, cfg: ThresholdConfig) -> float:
    """The share of every joint margin the weak joint test asks on a frame blurred across its
    lines by ``across_px`` (``horizon.line_blur_px``'s across part) against sharp footage's
    ``sharp_px``: 1 (no weak test) up to ``cfg.joint_weak_ramp[0]`` times the reference,
    ``cfg.joint_weak_share`` from ``cfg.joint_weak_ramp[1]`` times it, linear between.

    A slab joint is a cut 1-3 cm wide: blur across it flattens it below the joint test's
    margins long before it flattens paint (TuSimple 8260: 7-17 levels sharp; a smear of 0.012
    of the width leaves ~10 spread over 15 px). Only the blur across the lines counts: shake up
    and down leaves the joints as they are and draws the road's texture into runs along them."""
    lo, hi = cfg.joint_weak_ramp
    return 1.0 - (1.0 - cfg.joint_weak_share) * _ramp(across_px / max(sharp_px, 1e-6), lo, hi)


def weak_dot_share(blur_px: float, sharp_px: float, *, cfg: ThresholdConfig) -> float:
    """The share of the dot test's relative margin the weak dot test asks on a frame of blur
    ``blur_px`` (the larger of the edge and across-line blurs) against sharp footage's
    ``sharp_px``: 1 (no weak test) up to ``cfg.dot_weak_ramp[0]`` times the reference,
    ``cfg.dot_weak_share`` from ``cfg.dot_weak_ramp[1]`` times it, linear between.

    A step at the reference put a frame whose measured blur sits there on a knife edge
    (TuSimple 1755 at a defocus of 0.002 of the width reads 3.1 px against 3.7 and keeps 47
    cues near its lines, 0.00225 reads 3.8 and keeps 198): the margin follows the measured
    blur, so a small change of the blur changes the test by little."""
    lo, hi = cfg.dot_weak_ramp
    return 1.0 - (1.0 - cfg.dot_weak_share) * _ramp(blur_px / max(sharp_px, 1e-6), lo, hi)


def weak_dot_rel_contrast(blur_px: float, sharp_px: float, *, cfg: ThresholdConfig) -> float:
    """The relative margin the weak dot test asks (``weak_dot_share`` of the view's), never
    below a night view's (``cfg.night_rel_contrast``: ``night_config`` relieved that one
    already, as the weak joint test): ``cfg.ridge_rel_contrast`` itself means no weak test.
    Ramped in from 0.7x the sharp blur, the weak test flipped CULane 00810 (night, its left
    line unlit) under low-res 0.5 to a wrong line."""
    rel = cfg.ridge_rel_contrast
    return max(rel * weak_dot_share(blur_px, sharp_px, cfg=cfg), min(rel, cfg.night_rel_contrast))


def _in_rows(bev_dots: np.ndarray, *, cfg: ThresholdConfig, m_per_px: float) -> np.ndarray:
    """The dots of a bird's-eye mask that belong to a row of at least ``cfg.dot_row_min``
    dots along the road, each at most ``cfg.dot_row_gap_m`` from the next (end to end) and
    beside it by at most ``cfg.dot_row_lateral_m`` plus ``cfg.dot_row_heading`` per metre
    of that gap. Raised dots repeat a metre or so apart along their line (one may be
    missing); texture specks that pass a weak contrast test do not line up.

    Parameters
    ----------
    bev_dots : ndarray (h, w) uint8, 0/255
    cfg : ThresholdConfig
    m_per_px : float

    Returns
    -------
    ndarray (h, w) uint8, 0/255
    """
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(bev_dots, connectivity=8)
    if n - 1 < cfg.dot_row_min:
        return np.zeros_like(bev_dots)
    top = stats[1:, cv2.CC_STAT_TOP].astype(np.float64)
    bottom = top + stats[1:, cv2.CC_STAT_HEIGHT] - 1
    x = centroids[1:, 0]
    gap = np.maximum(top[:, None] - bottom[None, :], top[None, :] - bottom[:, None])   # rows between two dots (n x n:
    # at most a few hundred dots, sparse_cues_bev's fill rule)
    beside = np.abs(x[:, None] - x[None, :])
    near = (gap > 0) & (gap <= cfg.dot_row_gap_m / m_per_px) \
        & (beside <= cfg.dot_row_lateral_m / m_per_px + cfg.dot_row_heading * gap)
    parent = list(range(n - 1))      # union-find over the "next dot" pairs: one group per row of dots

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(near))):
        parent[root(int(i))] = root(int(j))
    groups = np.array([root(i) for i in range(n - 1)])
    in_row = np.bincount(groups, minlength=n - 1)[groups] >= cfg.dot_row_min
    return np.where(np.concatenate([[False], in_row])[labels], np.uint8(255), np.uint8(0))


def _lifted_black(gray: np.ndarray, bright_ref: float, *, cfg: ThresholdConfig) -> float:
    """``haze_black`` of a gray road region (rows from the view's top) whose bright end is ``bright_ref``."""
    return haze_black(percentile_u8(gray, cfg.black_ref_quantile, step=4), bright_ref, cfg=cfg)


def view_black(frame, geometry: RoadGeometry, *, cfg: ThresholdConfig) -> float:
    """The lifted black level (``haze_black``) of the frame's road region, the rows the
    view sees (those of the dot bands): the level paint's relative margin counts from
    (``threshold.marking_mask``), the one the dots and joints count from."""
    bands = _cue_bands(geometry)
    top = min((b[0] for b in bands), default=0)
    # percentile_u8's step-2 grid of the region's gray, once: its every other row is the
    # step-4 grid _lifted_black reads (the same two statistics, one strided copy)
    grid = np.ascontiguousarray(coarse_gray(as_frame(frame), 2)[top // 2::2, ::2])
    bright = percentile_u8(grid, cfg.bright_ref_quantile)
    return haze_black(percentile_u8(grid[::2], cfg.black_ref_quantile), bright, cfg=cfg)


def _dot_blur_px(unsmeared, top: int) -> float:
    """The blur (px, the larger of the edge and across-line blurs, ``horizon.frame_blurs_px``) of
    a frame before its motion streak was taken out, on the cue region's rows from ``top``.

    The inverse filter (``io.desmear``) gives the strongest edges their steepness back, and the
    blur measures read those: a desmeared frame reads as sharp (TuSimple 8260 under a smear of
    0.012 of the width: 0.96-0.98x the sharp reference, so no weak dot test). A raised dot a few
    px across is narrower than the streak: most of its contrast lay beyond the first zero of the
    streak's spectrum, which a regularised inverse cannot give back (its far dots stay near the
    road's texture). How much blur a dot has suffered is read where it happened, on the frame
    as it came."""
    return max(frame_blurs_px(as_frame(unsmeared).gray(top)))


def sparse_cues_bev(
    frame,
    geometry: RoadGeometry,
    *,
    cfg: ThresholdConfig,
    valid: np.ndarray | None = None,
    unsmeared=None,
) -> np.ndarray:
    """Return the bird's-eye mask of raised dots and slab joints, found in the frame.

    Roads marked only with dots along the concrete slab joints: both cues are a few cm
    wide, below one bird's-eye px near the car, so warping the colour frame would alias
    them away. They are found in the frame band by band (``threshold.thin_cues``), each
    band's mask widened to one bird's-eye px before it is warped. Joints must run
    ``cfg.joint_min_length_m`` along the road; bright runs longer than
    ``cfg.dot_max_length_m`` are paint, not dots, and are left out. On a frame blurrier than
    sharp footage, dots that keep only ``cfg.dot_weak_share`` of the contrast needed are
    added where they line up along the road (``_in_rows``): blur flattens the far dots most,
    and a row of them survives where single ones cannot be told from texture. Likewise on a frame
    blurred across its lines, joints that keep ``weak_joint_share`` of every joint margin are
    added where they run ``cfg.joint_weak_run_m`` along the road (not on a night view). The mask is returned
    empty when it lights more than ``cfg.sparse_max_fill`` of the view: such cues are
    trusted only where they are sparse (road texture, noise and gravel light up everywhere).

    Parameters
    ----------
    frame : BgrFrame or I420Frame (or an array ``as_frame`` takes); same size as
        ``geometry.image_size``
    geometry : RoadGeometry
    cfg : ThresholdConfig
    valid : ndarray (bev_h, bev_w) bool or uint8 0/255, optional
    unsmeared : BgrFrame or I420Frame (or an array), optional
        ``frame`` before a motion streak was taken out of it (``io.desmear``), when one was:
        the weak dot test follows this frame's blur (``_dot_blur_px``).

    Returns
    -------
    ndarray (bev_h, bev_w) uint8, 0 or 255
    """
    bands = _cue_bands(geometry)
    w, h = geometry.image_size
    dots = np.zeros((h, w), np.uint8)
    joints = np.zeros_like(dots)
    if not bands:
        return warp_to_bev(dots, geometry, interpolation=cv2.INTER_NEAREST)
    top = min(b[0] for b in bands)
    gray = as_frame(frame).gray(top)
    s = geometry.m_per_px
    bright_ref = percentile_u8(gray, cfg.bright_ref_quantile, step=4)   # exposure: the road region's bright end
    black_ref = _lifted_black(gray, bright_ref, cfg=cfg)
    # Defocus and shake spread thin cues (``spread``: the edges' blur, any direction) and flatten
    # them (``blur``: across the lines too, where a smear along the rows leaves other edges sharp:
    # ``horizon.line_blur_px``, its edge part measured once)
    spread, across = frame_blurs_px(gray)
    blur = max(spread, across)
    sharp = cfg.cue_sharp_blur_frac * w
    noise = noise_sigma(gray)                                            # sensor noise: strips averaged along rows
    # blurred: a second, weaker dot test whose dots count only in rows of dots (below)
    weak_rel = weak_dot_rel_contrast(blur if unsmeared is None else _dot_blur_px(unsmeared, top), sharp, cfg=cfg)
    weak_cfg = dataclasses.replace(cfg, ridge_rel_contrast=weak_rel) if weak_rel < cfg.ridge_rel_contrast else None
    weak = np.zeros_like(dots) if weak_cfg is not None else None
    # blurred across the lines: a second, weaker joint test whose joints count only in long runs
    # (below); never below a night view's relative margin (night_config relieved that one already)
    share = weak_joint_share(across, sharp, cfg=cfg)
    joint_cfg = dataclasses.replace(cfg, ridge_rel_contrast=cfg.ridge_rel_contrast * share,
                                    joint_min_contrast=cfg.joint_min_contrast * share,
                                    joint_noise_share=cfg.joint_noise_share * share) \
        if share < 1.0 and cfg.ridge_rel_contrast * cfg.joint_weak_share >= cfg.night_rel_contrast - 1e-9 else None
    weak_joints = np.zeros_like(dots) if joint_cfg is not None else None
    for y0, y1, x0, x1, foot in bands:
        strip = gray[y0 - top:y1 - top, x0:x1]
        kw = {"px_per_m": foot / s, "bright_ref": bright_ref, "black_ref": black_ref, "blur_px": blur, "sharp_px": sharp, "spread_blur_px": spread,
              "noise_sd": noise}
        # the weak dots only where they are small against the blur: larger ones keep their contrast
        small = weak is not None and cfg.dot_size_m * foot / s < _WEAK_DOT_BLURS * blur
        sets = thin_cue_sets(strip, cfgs=(cfg, *((weak_cfg,) if small else ()),
                                          *((joint_cfg,) if weak_joints is not None else ())), **kw)
        found = list(sets[0])
        if weak is not None:
            found.append(sets[1][0] if small else np.zeros_like(found[0]))
        if weak_joints is not None:
            found.append(sets[-1][1])
        k = math.ceil(foot)
        if k > 1:   # one bird's-eye px wide: a nearest-neighbour warp cannot miss it
            kernel = np.ones((1, k), np.uint8)
            found = [cv2.dilate(m, kernel) for m in found]
        dots[y0:y1, x0:x1] = found[0]
        joints[y0:y1, x0:x1] = found[1]
        if weak is not None:
            weak[y0:y1, x0:x1] = found[2]
        if weak_joints is not None:
            weak_joints[y0:y1, x0:x1] = found[-1]
    bev_joints = _runs(warp_to_bev(joints, geometry, interpolation=cv2.INTER_NEAREST),
                       round(cfg.joint_min_length_m / max(s, 1e-6)))
    if weak_joints is not None:
        bev_joints = cv2.bitwise_or(bev_joints, _runs(warp_to_bev(weak_joints, geometry, interpolation=cv2.INTER_NEAREST),
                                                      round(cfg.joint_weak_run_m / max(s, 1e-6))))
    bev_dots = _without_paint(warp_to_bev(dots, geometry, interpolation=cv2.INTER_NEAREST), cfg=cfg, m_per_px=s)
    area = bev_dots.size if valid is None else int(np.count_nonzero(valid))
    if weak is not None:
        bev_weak = _without_paint(warp_to_bev(weak, geometry, interpolation=cv2.INTER_NEAREST), cfg=cfg, m_per_px=s)
        if valid is not None:
            bev_weak = cv2.bitwise_and(bev_weak, as_mask(valid))
        if cv2.countNonZero(bev_weak) <= cfg.sparse_max_fill * max(area, 1):   # else texture, not dots
            bev_dots = cv2.bitwise_or(bev_dots, _in_rows(bev_weak, cfg=cfg, m_per_px=s))
    mask = cv2.bitwise_or(bev_dots, bev_joints)
    if valid is not None:
        mask = cv2.bitwise_and(mask, as_mask(valid))
    if cv2.countNonZero(mask) > cfg.sparse_max_fill * max(area, 1):
        return np.zeros_like(mask)
    return mask



__all__ = ["sparse_cues_bev", "view_black", "weak_dot_rel_contrast", "weak_dot_share", "weak_joint_share"]
