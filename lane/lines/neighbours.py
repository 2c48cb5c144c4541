"""The lines of the neighbouring lanes, one lane width outside the ego lines (pure).

The pipeline tracks the ego lane only; its bird's-eye view reaches about a lane either
side. Benchmarks such as TuSimple label every visible lane line, so this module looks
for the next line out on each side in a wider view of the same camera: the ego lines,
shifted by the lane's own width, are the priors of a band search, and a candidate is
kept only when it runs parallel to its ego line about one lane width away.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import LaneConfig
from ..geometry.road import RoadGeometry, bev_from_image_points, build_geometry, line_image_xy, warp_to_bev
from ..markings.cues import sparse_cues_bev, view_black
from ..markings.threshold import lane_mask
from ..result import FrameResult, Line
from .detect import valid_core
from .fit import eval_poly, fit_poly
from .search import search_around

WIDE_VIEW_LANES = 2.75       # half-width of the wide view, in lanes: the next lines and a margin
BAND_M = 0.6                 # search band around a shifted ego line: lanes differ in width
SPACING_RANGE = (0.75, 1.3)  # a neighbour line lies this many ego lane widths out
MAX_SPREAD = 0.08            # slope difference (rad) to its ego line at the nearest row


def _fit_in_view(line: Line, geometry: RoadGeometry) -> tuple[float, float, float] | None:
    """Fit a reported line's image points in this view's bird's-eye px (within the view)."""
    if line is None or line.image_xy is None or len(line.image_xy) < 4:
        return None
    pts = bev_from_image_points(np.asarray(line.image_xy, np.float64), geometry)
    bh = geometry.bev_size[1]
    keep = np.isfinite(pts).all(axis=1) & (pts[:, 1] >= 0) & (pts[:, 1] <= bh - 1)
    if keep.sum() < 4:
        return None
    return fit_poly(pts[keep, 0], pts[keep, 1], degree=2)


def neighbour_lines(frame_bgr: np.ndarray, geometry: RoadGeometry | None, result: FrameResult,
                    *, config: LaneConfig) -> tuple[Line, ...]:
    """Return the measured lines of the lanes left and right of the ego lane (0 to 2).

    Parameters
    ----------
    frame_bgr : ndarray (H, W, 3) uint8, BGR; the frame ``result`` was measured on
    geometry : RoadGeometry or None
        The pipeline's geometry for this frame (its VP, hood row and scale); None: no lines.
    result : FrameResult
        Needs both ego lines; otherwise there is nothing to measure from.
    config : LaneConfig

    Returns
    -------
    tuple of Line
        Outer-left first when both are found. ``bev_fit`` is in the wide view's px.
    """
    if geometry is None or not result.detected or result.left is None or result.right is None:
        return ()
    gcfg = dataclasses.replace(config.geometry, bev_half_width_lanes=WIDE_VIEW_LANES)
    try:
        wide = build_geometry(geometry.image_size, geometry.vanishing_point, cfg=gcfg,
                              bottom_y=geometry.bottom_y, lane_width_px=geometry.lane_width_px,
                              source=geometry.source)
    except ValueError:
        return ()
    fits = [_fit_in_view(line, wide) for line in (result.left, result.right)]
    if None in fits:
        return ()
    bh = wide.bev_size[1]
    y0 = bh - 1.0
    xl, xr = (float(eval_poly(f, np.array([y0]))[0]) for f in fits)
    width_px = xr - xl
    if not width_px > 0:
        return ()
    priors = ((fits[0][0], fits[0][1], fits[0][2] - width_px), (fits[1][0], fits[1][1], fits[1][2] + width_px))
    valid = valid_core(wide, config.threshold)
    mask = lane_mask(warp_to_bev(frame_bgr, wide), cfg=config.threshold, m_per_px=wide.m_per_px, valid=valid,
                     black=view_black(frame_bgr, wide, cfg=config.threshold))
    search_cfg = dataclasses.replace(config.search, band_margin_m=BAND_M, shared_curvature=False)
    kw = {"m_per_px": wide.m_per_px, "camera_x_px": wide.camera_x_px}
    found = search_around(mask, priors[0], priors[1], cfg=search_cfg, **kw)
    cands = [found.left, found.right]
    if config.threshold.use_joints and None in cands:
        # a side without paint may be marked by dots along a slab joint, as the ego lane may
        sides = tuple(c is None for c in cands)
        sparse = sparse_cues_bev(frame_bgr, wide, cfg=config.threshold, valid=valid)
        extra = search_around(sparse, priors[0], priors[1], sides=sides, **kw,
                              cfg=dataclasses.replace(search_cfg, min_rows_frac=config.search.sparse_min_rows_frac))
        cands = [c if c is not None else e for c, e in zip(cands, (extra.left, extra.right))]
    out = []
    for cand, ego, ego_x, side in ((cands[0], fits[0], xl, -1.0), (cands[1], fits[1], xr, 1.0)):
        if cand is None:
            continue
        gap = side * (float(eval_poly(cand.bev_fit, np.array([y0]))[0]) - ego_x)
        spread = (2 * cand.bev_fit[0] * y0 + cand.bev_fit[1]) - (2 * ego[0] * y0 + ego[1])
        if not (SPACING_RANGE[0] * width_px <= gap <= SPACING_RANGE[1] * width_px and abs(spread) <= MAX_SPREAD):
            continue
        xy = line_image_xy(cand.bev_fit, wide, ahead_m=config.geometry.draw_ahead_m)
        out.append(Line(bev_fit=cand.bev_fit, image_xy=xy, n_pixels=cand.n_pixels, measured=True))
    return tuple(out)


__all__ = ["neighbour_lines"]
