"""One frame's lane measurement: warp -> threshold -> search (pure, no state)."""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import cv2
import numpy as np

from ..config import LaneConfig, ThresholdConfig
from ..geometry.horizon import frame_blur_px
from ..geometry.road import (RoadGeometry, image_px_per_bev_px, mask_bev_valid, warp_chroma_rows_to_bev,
                             warp_to_bev)
from ..io.frames import Frame, as_frame
from ..markings.cues import sparse_cues_bev, view_black
from ..markings.threshold import (blurred_paint_config, marking_half_width_px, marking_mask, night_view_config,
                                  paint_spread_px)
from ..result import LaneMeasurement, LineMeasurement, SearchDebug
from .fit import eval_poly
from .search import search_around, sliding_window_search

Fit = tuple[float, float, float]


@functools.lru_cache(maxsize=16)
def valid_core(geometry: RoadGeometry, cfg: ThresholdConfig) -> np.ndarray:
    """Bird's-eye px far enough inside the frame that both ridge sides see the road."""
    d = marking_half_width_px(geometry.m_per_px, cfg=cfg)
    valid = mask_bev_valid(geometry).astype(np.uint8)
    return cv2.erode(valid, np.ones((1, 2 * d + 3), np.uint8)) * np.uint8(255)   # uint8 0/255: cheap to AND


def bev_features(frame: Frame, geometry: RoadGeometry) -> tuple[np.ndarray, np.ndarray, Callable[[], np.ndarray],
                                                                 Callable[[], np.ndarray]]:
    """The bird's-eye (lightness, yellowness, darkest-channel maker, unsmoothed-gray maker) of a frame, in its own
    colour space (``threshold.marking_mask`` takes them in this order)."""
    return frame.bev_features(functools.partial(warp_to_bev, geometry=geometry),
                              functools.partial(warp_chroma_rows_to_bev, geometry=geometry))


def measure_lane(
    frame,
    geometry: RoadGeometry,
    *,
    config: LaneConfig,
    prior: tuple[Fit | None, Fit | None] | None = None,
    debug: bool = False,
    blur_px: float | None = None,
    unsmeared=None,
) -> LaneMeasurement:
    """Measure the ego lane lines of one frame in bird's-eye px.

    Parameters
    ----------
    frame : BgrFrame or I420Frame (or an array ``as_frame`` takes); same size as
        ``geometry.image_size``
    geometry : RoadGeometry
    config : LaneConfig
    prior : (left_fit, right_fit), optional
        Predicted fits (bird's-eye px). With any prior a band search runs around it (a side
        without one gets a window search); without a prior, histogram + sliding windows.
    debug : bool
        Attach the bird's-eye mask and search windows (``SearchDebug``).
    blur_px : float, optional
        The frame's defocus (``road_blur_px``, frame px), when the caller measured it
        already (else measured here); the paint test samples the road beyond a blurred
        line's spread (``threshold.paint_spread_px``).
    unsmeared : BgrFrame or I420Frame, optional
        ``frame`` before a motion streak was taken out of it, when one was
        (``markings.cues.sparse_cues_bev``: the weak dot test follows its blur).

    Returns
    -------
    LaneMeasurement
    """
    frame = as_frame(frame)
    valid = valid_core(geometry, config.threshold)
    # a night view's margins (markings.threshold.night_config) for the paint and the dots alike
    tcfg = night_view_config(config.threshold, frame, geometry.bottom_y / geometry.image_size[1])
    sharp = tcfg.cue_sharp_blur_frac * geometry.image_size[0]
    if blur_px is None and (tcfg.paint_follows_blur or tcfg.paint_blur_power > 0):
        blur_px = road_blur_px(frame, geometry.bottom_y, config=config, sharp_px=sharp)
    # a blurred frame's paint is a wider, lower ridge: sampled beyond its spread, against the
    # fixed margins lowered as its contrast is (the texture floor, measured, is kept)
    mask = marking_mask(*bev_features(frame, geometry), cfg=blurred_paint_config(tcfg, blur_px or 0.0, sharp),
                        m_per_px=geometry.m_per_px, valid=valid, black=view_black(frame, geometry, cfg=tcfg),
                        spread_px=_paint_spread(frame, geometry, config, tcfg, blur_px))
    kw = {"cfg": config.search, "m_per_px": geometry.m_per_px, "camera_x_px": geometry.camera_x_px, "debug": debug}
    if cv2.countNonZero(mask) > tcfg.paint_max_fill * max(cv2.countNonZero(valid), 1):
        # Paint is a few thin lines; a view this full is noise or texture, not a road.
        return LaneMeasurement(left=None, right=None, debug=SearchDebug(bev_mask=mask) if debug else None)
    has_prior = prior is not None and (prior[0] is not None or prior[1] is not None)
    meas = search_around(mask, prior[0], prior[1], **kw) if has_prior else sliding_window_search(mask, **kw)
    if not tcfg.use_joints or (meas.found_both and _plausible_pair(meas.left, meas.right, geometry, config)):
        return meas
    # A side without paint, or a pair of "paint" lines that cannot be one lane (a car's
    # bright edge, a kerb), may be a concrete road marked only by dots along the slab
    # joints: search those cues too, and keep paint wherever it makes a plausible lane.
    joints = sparse_cues_bev(frame, geometry, cfg=tcfg, valid=valid, unsmeared=unsmeared)
    if cv2.countNonZero(joints) == 0:
        return meas
    # The paint lines found are candidates already: the cues must offer other lines.
    joints = _without_lines(joints, (meas.left, meas.right), half_width_px=0.5 / geometry.m_per_px)
    kw["cfg"] = dataclasses.replace(config.search, min_rows_frac=config.search.sparse_min_rows_frac)
    if has_prior:
        extra = search_around(joints, prior[0], prior[1], **kw)
    else:
        extra = sliding_window_search(joints, **kw)
    left, right = _choose_pair((meas.left, extra.left), (meas.right, extra.right), geometry, config)
    dbg = meas.debug
    if dbg is not None and extra.debug is not None:
        dbg = SearchDebug(bev_mask=cv2.bitwise_or(mask, joints), windows=dbg.windows + extra.debug.windows)
    return LaneMeasurement(left=left, right=right, debug=dbg)


def road_blur_px(frame: Frame, bottom_y: float, *, config: LaneConfig, sharp_px: float = 0.0) -> float:
    """The frame's defocus (frame px): the lesser of its edge blur and its blur across the lines
    (``horizon.frame_blur_px``, either way) on the rows the VP is looked for in
    (``vp_search_top_frac`` of the height down), above ``bottom_y`` (a hood's top): the blur the
    paint test follows (``measure_lane``), the frame's whichever view is tried on it.

    Defocus blurs both alike (the shared frames: within 15 %). A smear does not: along the rows
    it leaves the edges sharp, and down the columns (shake up and down) it leaves the x gradients
    sharp, which is what the paint test reads across the lines (TuSimple, vertical smear of 0.012
    of the width, followed by the edge blur: 0.870 -> 0.834).

    A frame whose blur across the lines is no more than ``sharp_px`` (the paint test's sharp
    reference) is as sharp as that whatever its edge blur: the across blur alone is returned
    (the edge blur costs twice as much, and sharp footage is most footage)."""
    h = frame.size[1]
    top = int(config.geometry.vp_search_top_frac * h)
    bottom = int(min(max(bottom_y, top + 8), h))
    gray = frame.gray(top)[:bottom - top]
    across = frame_blur_px(gray, across=True)
    return across if across <= sharp_px else min(frame_blur_px(gray), across)


def _paint_spread(frame: Frame, geometry: RoadGeometry, config: LaneConfig, cfg: ThresholdConfig,
                  blur_px: float | None) -> np.ndarray | None:
    """``threshold.paint_spread_px`` of the frame's defocus ``blur_px`` (None: measured here,
    ``road_blur_px``) against sharp footage's (``cfg.cue_sharp_blur_frac`` of the width)."""
    if not cfg.paint_follows_blur:
        return None
    sharp = cfg.cue_sharp_blur_frac * geometry.image_size[0]
    blur = road_blur_px(frame, geometry.bottom_y, config=config, sharp_px=sharp) if blur_px is None else blur_px
    return paint_spread_px(image_px_per_bev_px(geometry), blur, sharp, sigmas=cfg.paint_spread_sigmas)


def _without_lines(mask: np.ndarray, lines, *, half_width_px: float) -> np.ndarray:
    """Return a copy of ``mask`` with a band around each line's bird's-eye fit cleared."""
    out = mask.copy()
    y = np.arange(0, mask.shape[0], 4, dtype=np.float64)
    for line in lines:
        if line is None:
            continue
        pts = np.column_stack([eval_poly(line.bev_fit, y), y]).round().astype(np.int32)
        cv2.polylines(out, [pts], False, 0, thickness=max(1, round(2 * half_width_px)))
    return out


def _pair_shape(left: LineMeasurement, right: LineMeasurement, geometry: RoadGeometry) -> tuple[float, float]:
    """(width m, spread rad) of two lines at the view's nearest row: their distance and the
    difference of their directions (lane lines are parallel; a car's edge is not)."""
    y = np.array([geometry.bev_size[1] - 1.0])
    width_m = float(eval_poly(right.bev_fit, y)[0] - eval_poly(left.bev_fit, y)[0]) * geometry.m_per_px
    spread = float((2 * right.bev_fit[0] - 2 * left.bev_fit[0]) * y[0] + right.bev_fit[1] - left.bev_fit[1])
    return width_m, spread


def _plausible_pair(left: LineMeasurement, right: LineMeasurement, geometry: RoadGeometry, config: LaneConfig) -> bool:
    """Whether two lines can bound one lane: their distance at the nearest row (metres)
    and their directions there."""
    width_m, spread = _pair_shape(left, right, geometry)
    return (config.tracking.width_min_m <= width_m <= config.tracking.width_max_m
            and abs(spread) <= config.tracking.parallel_max_rad)


def _lane_unlikeness(left: LineMeasurement, right: LineMeasurement, geometry: RoadGeometry, config: LaneConfig) -> float:
    """How unlike a typical lane two lines are, in squared sigmas of the lane priors
    (``nominal_width_m`` give or take ``width_prior_sd_m``, parallel give or take
    ``spread_prior_rad``): the tracker's ``lane_cost`` of the pair as measured."""
    tcfg = config.tracking
    width_m, spread = _pair_shape(left, right, geometry)
    return ((width_m - tcfg.nominal_width_m) / tcfg.width_prior_sd_m) ** 2 + (spread / tcfg.spread_prior_rad) ** 2


def _choose_pair(lefts, rights, geometry: RoadGeometry, config: LaneConfig):
    """Pick (left, right) from (paint, sparse) candidates per side: of the plausible lanes
    that take the sparse cues on a side, the most lane-like (``_lane_unlikeness``); else
    paint where found, sparse cues where not.

    A side's paint candidate may be clutter the paint test let through (the bright edge of a
    car beside the lane, a smeared streak) and still make a plausible, if wide, lane with the
    other side's sparse line: taking paint first, such a pair won over the two sparse lines
    that bound the lane (TuSimple 14900 at low-res 0.25 with the weak joints: paint 23 px +
    sparse 126 px, a 5 m "lane", over sparse 61 + 126 px)."""
    plausible = [(left, right) for left, right in ((lefts[0], rights[1]), (lefts[1], rights[0]), (lefts[1], rights[1]))
                 if left is not None and right is not None and _plausible_pair(left, right, geometry, config)]
    if plausible:   # min keeps the first of equals: paint first, as before
        return min(plausible, key=lambda pair: _lane_unlikeness(pair[0], pair[1], geometry, config))
    if lefts[0] is not None and rights[0] is not None:
        return lefts[0], rights[0]          # paint on both sides: the tracker judges the pair
    return (lefts[0] if lefts[0] is not None else lefts[1]), (rights[0] if rights[0] is not None else rights[1])


__all__ = ["bev_features", "measure_lane", "road_blur_px"]
