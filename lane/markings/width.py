"""The lane width measured on the marking pixels of a bird's-eye view.

Given as the ``measure`` of ``lane.geometry.horizon.estimate_geometry`` by the pipeline,
so the geometry stage needs no marking code of its own.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..config import GeometryConfig, ThresholdConfig
from ..geometry.road import RoadGeometry, mask_bev_valid, warp_to_bev
from .cues import sparse_cues_bev, view_black
from .threshold import lane_mask, night_view_config


def marking_lane_width(
    frame_bgr: np.ndarray, geometry: RoadGeometry, *, cfg: GeometryConfig, tcfg: ThresholdConfig,
    unsmeared=None,
) -> float | None:
    """Rescale ``geometry.lane_width_px`` so the two ego marking peaks are one lane apart.

    The marking mask of the bird's-eye view is summed over its lower 60 % per column; the
    strongest peak each side of the camera (favouring one half lane out) gives the lane
    width in metres under the current scale. Returns the corrected image-px width, or None.
    ``unsmeared``: the frame before a motion streak was taken out of it, as ``measure_lane``
    gets it (the dots' weak test follows its blur).
    """
    bw, bh = geometry.bev_size
    s = geometry.m_per_px
    valid = cv2.erode(mask_bev_valid(geometry).astype(np.uint8), np.ones((1, 9), np.uint8)) * np.uint8(255)
    bev = warp_to_bev(frame_bgr, geometry)
    k = max(1, round(0.3 / s))

    def column_hist(mask):
        hist = (mask[int(0.4 * bh):] > 0).sum(axis=0).astype(np.float64)
        return np.convolve(hist, np.ones(k), mode="same")

    # the line search's paint and dot tests, a night view's margins included (lines.detect.measure_lane)
    tcfg = night_view_config(tcfg, frame_bgr, geometry.bottom_y / geometry.image_size[1])
    hists = [column_hist(lane_mask(bev, cfg=tcfg, m_per_px=s, valid=valid,
                                  black=view_black(frame_bgr, geometry, cfg=tcfg)))]
    xs = np.arange(bw, dtype=np.float64)
    cam = geometry.camera_x_px
    half = 0.5 * cfg.lane_width_m / s
    min_px = 0.05 * bh
    peaks = []
    for side, expected in ((xs < cam, cam - half), (xs >= cam, cam + half)):
        peak = None
        for i in range(2):
            if i == 1:
                if not tcfg.use_joints:
                    break
                if len(hists) == 1:   # the sparse cues (dots, joints) only when paint is missing
                    hists.append(column_hist(sparse_cues_bev(frame_bgr, geometry, cfg=tcfg, valid=valid,
                                                                unsmeared=unsmeared)))
            score = np.where(side & (hists[i] >= min_px), hists[i] / (1.0 + ((xs - expected) / half) ** 2), 0.0)
            if score.max() > 0:
                peak = float(np.argmax(score))
                break
        if peak is None:
            return None
        peaks.append(peak)
    ratio = (peaks[1] - peaks[0]) * s / cfg.lane_width_m
    if not 0.5 <= ratio <= 2.0:
        return None
    return geometry.lane_width_px * ratio



__all__ = ["marking_lane_width"]
