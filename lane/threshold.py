"""Binary mask of lane-marking pixels.

Meant for the small metric bird's-eye colour image (``perspective.warp_to_bev``), where a
10-15 cm marking has the same width in px on every row, so one width test serves the
whole view and the cost scales with the small view, not the input frame.

The test is the "feature line section" rule of the brief, written as a separable filter:
a pixel is paint when it is brighter than the road a marking-width to its LEFT and to its
RIGHT (a rising edge before it and a falling edge after it, no further apart than a
marking is wide). Wide bright areas (sunlit concrete, sky, car bodies) fail because one of
the two sides is bright too; shadows fail because their bright gaps are not brighter
than the local road level by the relative margin. Yellow paint, which can be as light as
concrete, is found the same way on a yellowness channel, (R + G) / 2 - B.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from .config import ThresholdConfig


def _side_contrast(channel: np.ndarray, d_px: int) -> np.ndarray:
    """Return ``min(c - c[x - d], c - c[x + d])`` per pixel, saturated to uint8 (0 at borders).

    Saturating subtraction keeps it all in uint8 OpenCV calls: only positive contrast
    (brighter than both sides) matters.
    """
    out = np.zeros_like(channel)
    if d_px <= 0 or channel.shape[1] <= 2 * d_px:
        return out
    mid = channel[:, d_px:-d_px]
    out[:, d_px:-d_px] = cv2.min(cv2.subtract(mid, channel[:, : -2 * d_px]), cv2.subtract(mid, channel[:, 2 * d_px:]))
    return out


def marking_half_width_px(m_per_px: float, *, cfg: ThresholdConfig) -> int:
    """Distance (px) from a marking's centre at which the road is sampled on each side."""
    return max(2, math.ceil(0.5 * cfg.marking_max_width_m / max(m_per_px, 1e-6)) + 1)


def lane_mask(
    image_bgr: np.ndarray,
    *,
    cfg: ThresholdConfig,
    m_per_px: float | None = None,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """Return the lane-marking mask of a colour image.

    Parameters
    ----------
    image_bgr : ndarray (H, W, 3) uint8, BGR
        Best a metric bird's-eye view; a plain frame works with a width-based guess.
    cfg : ThresholdConfig
    m_per_px : float, optional
        Metres per px across the road (bird's-eye view). Default: a marking is taken to be
        about 1 % of the image width wide (a near-field guess for plain frames).
    valid : ndarray (H, W) bool or uint8 0/255, optional
        Pixels that see the road (e.g. ``perspective.mask_bev_valid``); others are never paint.

    Returns
    -------
    mask : ndarray (H, W) uint8, 0 or 255
    """
    h, w = image_bgr.shape[:2]
    if m_per_px is None:
        m_per_px = cfg.marking_max_width_m / max(0.01 * w, 1.0)
    d = marking_half_width_px(m_per_px, cfg=cfg)
    # A 3-px horizontal smoothing first: single-pixel JPEG noise is not an edge.
    img = cv2.blur(image_bgr, (3, 1))
    light = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    # Yellowness (R + G) / 2 - B: ~0 on grey asphalt, concrete and white paint, high on
    # yellow paint. Cheaper than LAB b and without OpenCV's first-call LAB table set-up.
    b, g, r = cv2.split(img)
    yel = cv2.subtract(cv2.addWeighted(r, 0.5, g, 0.5, 0.0), b)   # saturates at 0

    # Local road level: a wide box (about 6 marking widths) mostly sees road, so the
    # relative margin follows lighting (bright concrete needs more contrast than asphalt).
    level = cv2.blur(light, (max(3, 6 * d) | 1, max(3, 2 * d) | 1))
    need = cv2.max(cv2.convertScaleAbs(level, alpha=cfg.ridge_rel_contrast), float(cfg.ridge_min_contrast))
    white = cv2.bitwise_and(
        cv2.compare(_side_contrast(light, d), need, cv2.CMP_GT),
        cv2.compare(light, float(cfg.dark_floor_l), cv2.CMP_GT),
    )
    yellow = cv2.bitwise_and(
        cv2.compare(_side_contrast(yel, d), float(cfg.yellow_min_b), cv2.CMP_GT),
        cv2.compare(yel, float(cfg.yellow_abs_b), cv2.CMP_GT),
    )
    mask = cv2.bitwise_or(white, yellow)
    if valid is not None:
        mask = cv2.bitwise_and(mask, valid if valid.dtype == np.uint8 else valid.astype(np.uint8) * 255)
    # Paint is elongated along the road (vertical in the bird's-eye view): an opening
    # with a short vertical bar drops specks but keeps every marking.
    run_px = round(cfg.min_length_m / max(m_per_px, 1e-6))
    if run_px > 1 and h > run_px:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((run_px, 1), np.uint8))
    return mask


def joint_mask(
    image_bgr: np.ndarray,
    *,
    cfg: ThresholdConfig,
    m_per_px: float,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """Return a mask of thin DARK lines on bright road: concrete slab joints.

    Concrete highways often mark lanes only with raised dots (Botts' dots) along the slab
    joints; the joint is a continuous thin line darker than the slab on both sides. Tar
    seams and cracks look alike, so the pipeline uses this only for a side where no
    paint was found, and only on bright (concrete) road.

    Parameters
    ----------
    image_bgr : ndarray (H, W, 3) uint8, BGR (a metric bird's-eye view)
    cfg : ThresholdConfig
    m_per_px : float
        Metres per px across the road.
    valid : ndarray (H, W) bool or uint8 0/255, optional

    Returns
    -------
    mask : ndarray (H, W) uint8, 0 or 255
    """
    h = image_bgr.shape[0]
    d = marking_half_width_px(m_per_px, cfg=cfg)
    light = cv2.cvtColor(cv2.blur(image_bgr, (3, 1)), cv2.COLOR_BGR2GRAY)
    level = cv2.blur(light, (max(3, 6 * d) | 1, max(3, 2 * d) | 1))
    need = cv2.max(cv2.convertScaleAbs(level, alpha=0.5 * cfg.ridge_rel_contrast), float(cfg.joint_min_contrast))
    mask = cv2.bitwise_and(
        cv2.compare(_side_contrast(cv2.bitwise_not(light), d), need, cv2.CMP_GT),
        cv2.compare(level, float(cfg.joint_min_level), cv2.CMP_GT),
    )
    if valid is not None:
        mask = cv2.bitwise_and(mask, valid if valid.dtype == np.uint8 else valid.astype(np.uint8) * 255)
    run_px = round(cfg.joint_min_length_m / max(m_per_px, 1e-6))
    if run_px > 1 and h > run_px:
        # A joint is long and straight; an opening with a longer bar than for paint
        # keeps it and drops the texture's dark specks.
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((run_px, 1), np.uint8))
    return mask


def sparse_cue_mask(
    image_bgr: np.ndarray,
    *,
    cfg: ThresholdConfig,
    m_per_px: float,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """Return raised dots + slab joints, the cues of roads marked without paint lines.

    Dots are the paint test without its length rule (a dot is short); joints come from
    :func:`joint_mask`. The mask is returned empty when it lights more than
    ``cfg.sparse_max_fill`` of the view: sparse cues are trusted only where they are sparse
    (road texture, noise and gravel light up everywhere).

    Parameters and returns as :func:`joint_mask`.
    """
    dots = lane_mask(image_bgr, cfg=dataclasses.replace(cfg, min_length_m=0.0), m_per_px=m_per_px, valid=valid)
    mask = cv2.bitwise_or(dots, joint_mask(image_bgr, cfg=cfg, m_per_px=m_per_px, valid=valid))
    area = mask.size if valid is None else int(np.count_nonzero(valid))
    if cv2.countNonZero(mask) > cfg.sparse_max_fill * max(area, 1):
        return np.zeros_like(mask)
    return mask


__all__ = ["joint_mask", "lane_mask", "marking_half_width_px", "sparse_cue_mask"]
