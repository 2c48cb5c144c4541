"""The sparse marking cues: raised dots and concrete slab joints, found band by band in
the frame and warped into the bird's-eye view (paint is ``lane.markings.threshold``)."""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from ..config import ThresholdConfig
from ..geometry.horizon import frame_blur_px
from ..geometry.road import RoadGeometry, apply_homography, warp_to_bev
from ..io.frames import as_frame
from .threshold import as_mask, haze_black, noise_sigma, percentile_u8, thin_cues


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


def sparse_cues_bev(
    frame,
    geometry: RoadGeometry,
    *,
    cfg: ThresholdConfig,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """Return the bird's-eye mask of raised dots and slab joints, found in the frame.

    Roads marked only with dots along the concrete slab joints: both cues are a few cm
    wide, below one bird's-eye px near the car, so warping the colour frame would alias
    them away. They are found in the frame band by band (``threshold.thin_cues``), each
    band's mask widened to one bird's-eye px before it is warped. Joints must run
    ``cfg.joint_min_length_m`` along the road; bright runs longer than
    ``cfg.dot_max_length_m`` are paint, not dots, and are left out. The mask is returned
    empty when it lights more than ``cfg.sparse_max_fill`` of the view: such cues are
    trusted only where they are sparse (road texture, noise and gravel light up everywhere).

    Parameters
    ----------
    frame : BgrFrame or I420Frame (or an array ``as_frame`` takes); same size as
        ``geometry.image_size``
    geometry : RoadGeometry
    cfg : ThresholdConfig
    valid : ndarray (bev_h, bev_w) bool or uint8 0/255, optional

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
    black_ref = haze_black(percentile_u8(gray, cfg.black_ref_quantile, step=4), bright_ref, cfg=cfg)
    blur = frame_blur_px(gray)                                           # defocus / shake: thin cues are spread
    sharp = cfg.cue_sharp_blur_frac * w
    noise = noise_sigma(gray)                                            # sensor noise: strips averaged along rows
    for y0, y1, x0, x1, foot in bands:
        band_dots, band_joints = thin_cues(gray[y0 - top:y1 - top, x0:x1], cfg=cfg, px_per_m=foot / s,
                                           bright_ref=bright_ref, black_ref=black_ref, blur_px=blur, sharp_px=sharp,
                                           noise_sd=noise)
        k = math.ceil(foot)
        if k > 1:   # one bird's-eye px wide: a nearest-neighbour warp cannot miss it
            kernel = np.ones((1, k), np.uint8)
            band_dots = cv2.dilate(band_dots, kernel)
            band_joints = cv2.dilate(band_joints, kernel)
        dots[y0:y1, x0:x1] = band_dots
        joints[y0:y1, x0:x1] = band_joints
    bev_joints = warp_to_bev(joints, geometry, interpolation=cv2.INTER_NEAREST)
    run_px = round(cfg.joint_min_length_m / max(s, 1e-6))
    if run_px > 1 and bev_joints.shape[0] > run_px:
        bev_joints = cv2.morphologyEx(bev_joints, cv2.MORPH_OPEN, np.ones((run_px, 1), np.uint8))
    bev_dots = warp_to_bev(dots, geometry, interpolation=cv2.INTER_NEAREST)
    paint_px = round(cfg.dot_max_length_m / max(s, 1e-6))
    if paint_px > 1 and bev_dots.shape[0] > paint_px:
        # Long bright runs are painted lines (the paint mask's business), not dots.
        bev_dots = cv2.subtract(bev_dots, cv2.morphologyEx(bev_dots, cv2.MORPH_OPEN, np.ones((paint_px, 1), np.uint8)))
    mask = cv2.bitwise_or(bev_dots, bev_joints)
    if valid is not None:
        mask = cv2.bitwise_and(mask, as_mask(valid))
    area = mask.size if valid is None else int(np.count_nonzero(valid))
    if cv2.countNonZero(mask) > cfg.sparse_max_fill * max(area, 1):
        return np.zeros_like(mask)
    return mask



__all__ = ["sparse_cues_bev"]
