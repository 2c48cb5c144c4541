"""One frame's lane measurement: warp -> threshold -> search (pure, no state)."""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np

from .config import LaneConfig, ThresholdConfig
from .perspective import RoadGeometry, mask_bev_valid, warp_to_bev
from .result import LaneMeasurement, SearchDebug
from .search import search_around, sliding_window_search
from .threshold import lane_mask, marking_half_width_px, sparse_cue_mask

Fit = tuple[float, float, float]


@functools.lru_cache(maxsize=16)
def _valid_core(geometry: RoadGeometry, cfg: ThresholdConfig) -> np.ndarray:
    """Bird's-eye px far enough inside the frame that both ridge sides see the road."""
    d = marking_half_width_px(geometry.m_per_px, cfg=cfg)
    valid = mask_bev_valid(geometry).astype(np.uint8)
    return cv2.erode(valid, np.ones((1, 2 * d + 3), np.uint8)) * np.uint8(255)   # uint8 0/255: cheap to AND


def bev_marking_mask(frame_bgr: np.ndarray, geometry: RoadGeometry, *, cfg: ThresholdConfig) -> np.ndarray:
    """Warp a frame to the bird's-eye view and return its marking mask.

    Parameters
    ----------
    frame_bgr : ndarray (H, W, 3) uint8, BGR; same size as ``geometry.image_size``
    geometry : RoadGeometry
    cfg : ThresholdConfig

    Returns
    -------
    ndarray (bev_h, bev_w) uint8, 0/255
    """
    bev = warp_to_bev(frame_bgr, geometry)
    return lane_mask(bev, cfg=cfg, m_per_px=geometry.m_per_px, valid=_valid_core(geometry, cfg))


def measure_lane(
    frame_bgr: np.ndarray,
    geometry: RoadGeometry,
    *,
    config: LaneConfig,
    prior: tuple[Fit | None, Fit | None] | None = None,
    debug: bool = False,
) -> LaneMeasurement:
    """Measure the ego lane lines of one frame in bird's-eye px.

    Parameters
    ----------
    frame_bgr : ndarray (H, W, 3) uint8, BGR; same size as ``geometry.image_size``
    geometry : RoadGeometry
    config : LaneConfig
    prior : (left_fit, right_fit), optional
        Predicted fits (bird's-eye px). With any prior a band search runs around it (a side
        without one gets a window search); without a prior, histogram + sliding windows.
    debug : bool
        Attach the bird's-eye mask and search windows (``SearchDebug``).

    Returns
    -------
    LaneMeasurement
    """
    tcfg = config.threshold
    bev = warp_to_bev(frame_bgr, geometry)
    valid = _valid_core(geometry, tcfg)
    mask = lane_mask(bev, cfg=tcfg, m_per_px=geometry.m_per_px, valid=valid)
    kw = {"cfg": config.search, "m_per_px": geometry.m_per_px, "camera_x_px": geometry.camera_x_px, "debug": debug}
    if cv2.countNonZero(mask) > tcfg.paint_max_fill * max(cv2.countNonZero(valid), 1):
        # Paint is a few thin lines; a view this full is noise or texture, not a road.
        return LaneMeasurement(left=None, right=None, debug=SearchDebug(bev_mask=mask) if debug else None)
    has_prior = prior is not None and (prior[0] is not None or prior[1] is not None)
    meas = search_around(mask, prior[0], prior[1], **kw) if has_prior else sliding_window_search(mask, **kw)
    if meas.found_both or not tcfg.use_joints:
        return meas
    # A side without paint may be a concrete road marked only by dots along the slab
    # joints: look for the joint on that side alone (paint always wins where present).
    missing = (meas.left is None, meas.right is None)
    joints = sparse_cue_mask(bev, cfg=tcfg, m_per_px=geometry.m_per_px, valid=valid)
    if cv2.countNonZero(joints) == 0:
        return meas
    kw["cfg"] = dataclasses.replace(config.search, min_rows_frac=config.search.sparse_min_rows_frac)
    if has_prior:
        extra = search_around(joints, prior[0], prior[1], sides=missing, **kw)
    else:
        extra = sliding_window_search(joints, sides=missing, **kw)
    left = meas.left if meas.left is not None else extra.left
    right = meas.right if meas.right is not None else extra.right
    dbg = meas.debug
    if dbg is not None and extra.debug is not None:
        dbg = SearchDebug(bev_mask=cv2.bitwise_or(mask, joints), windows=dbg.windows + extra.debug.windows)
    return LaneMeasurement(left=left, right=right, debug=dbg)


__all__ = ["bev_marking_mask", "measure_lane"]
