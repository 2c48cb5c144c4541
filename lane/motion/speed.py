"""Ego speed from the road's motion in the bird's-eye view (phase correlation).

The bird's-eye view is metric (``RoadGeometry.m_per_px`` across and along the road), so
when the car drives ``v * dt`` metres the road in it slides ``v * dt / m_per_px`` px
towards the bottom row. The shift between two frames is measured by phase correlation
on a strip of the nearest road (``MotionConfig.strip_length_m`` long, across the ego lane
and its two lines): dashes, road texture and patches all move with the road; each column's
mean is removed first, so solid lines and the lateral road profile (which do not move
along) do not pull the peak to zero.

Nothing to measure (no texture, a weak peak, a sideways or too large shift, a changed
view) gives ``None``: never a speed from a prior.
"""

from __future__ import annotations

import functools
import math
from collections import deque

import cv2
import numpy as np

from ..config import MotionConfig
from ..geometry.road import RoadGeometry, bev_y_at_distance
from ..io.yuv import I420Frame


@functools.lru_cache(maxsize=8)
def _strip_maps(geometry: RoadGeometry, half_width_m: float, length_m: float, step_m: float):
    """Remap tables (fixed point) of the road strip and its Hanning window."""
    bw, bh = geometry.bev_size
    k = max(step_m, geometry.m_per_px) / geometry.m_per_px      # strip px per bird's-eye px
    cols = cv2.getOptimalDFTSize(max(8, round(2 * half_width_m / (k * geometry.m_per_px))))
    rows = cv2.getOptimalDFTSize(max(8, min(round(bh / k), round(length_m / (k * geometry.m_per_px)))))
    u = geometry.camera_x_px + k * (np.arange(cols, dtype=np.float64)[None, :] - cols / 2.0)
    v = (bh - 1.0) - k * np.arange(rows, dtype=np.float64)[::-1, None]
    hm = geometry.image_from_bev
    den = hm[2, 0] * u + hm[2, 1] * v + hm[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        mx = ((hm[0, 0] * u + hm[0, 1] * v + hm[0, 2]) / den).astype(np.float32)
        my = ((hm[1, 0] * u + hm[1, 1] * v + hm[1, 2]) / den).astype(np.float32)
    bad = ~np.isfinite(mx) | ~np.isfinite(my)
    mx[bad] = -1.0
    my[bad] = -1.0
    m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
    window = cv2.createHanningWindow((cols, rows), cv2.CV_32F)
    return m1, m2, window, rows


def road_strip_bev(frame, geometry: RoadGeometry, *, cfg: MotionConfig) -> np.ndarray:
    """The nearest road as a bird's-eye strip: (rows, cols) float32 luma, bottom row nearest.

    Parameters
    ----------
    frame : ndarray (H, W, 3) uint8 BGR, (H, W) gray, or I420Frame
    geometry : RoadGeometry
    cfg : MotionConfig
    """
    m1, m2, _, _ = _strip_maps(geometry, cfg.strip_half_width_m, cfg.strip_length_m, cfg.strip_m_per_px)
    if isinstance(frame, I420Frame):
        plane = frame.y
    else:
        plane = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
    strip = cv2.remap(plane, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return strip.astype(np.float32)


def road_motion(previous: np.ndarray, current: np.ndarray, geometry: RoadGeometry, *, cfg: MotionConfig,
                clear_rows: int | None = None) -> tuple[float, float, float] | None:
    """Shift of the road between two strips: (along_m, across_m, response) or None.

    ``along_m`` > 0: the road moved towards the car (the car drove forward). Rows above
    ``clear_rows`` from the bottom (a vehicle stands there) are left out. None when the
    strips have no texture.
    """
    _, _, window, rows = _strip_maps(geometry, cfg.strip_half_width_m, cfg.strip_length_m, cfg.strip_m_per_px)
    a = previous - previous.mean(axis=0, keepdims=True)
    b = current - current.mean(axis=0, keepdims=True)
    if clear_rows is not None and clear_rows < rows:
        cut = rows - max(clear_rows, 0)
        a[:cut] = 0.0
        b[:cut] = 0.0
    if float(b.std()) < cfg.min_texture or float(a.std()) < cfg.min_texture:
        return None
    (dx, dy), response = cv2.phaseCorrelate(a, b, window)
    s = max(cfg.strip_m_per_px, geometry.m_per_px)
    return float(dy) * s, float(dx) * s, float(response)


class SpeedEstimator:
    """Per-frame speed from consecutive strips, median over ``smooth_frames``.

    The one state of the motion stage: the previous strip (with its geometry: a re-aimed
    view breaks the pair, that frame has no speed) and the last speeds.
    """

    def __init__(self, cfg: MotionConfig):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._prev: np.ndarray | None = None
        self._prev_geometry: RoadGeometry | None = None
        self._recent: deque[tuple[int, float, float]] = deque(maxlen=max(1, self.cfg.smooth_frames))
        self._frame = 0

    def update(self, frame, geometry: RoadGeometry, *, dt_s: float, clear_m: float | None = None):
        """Return ``(speed_mps or None, confidence 0..1)`` for this frame.

        ``clear_m``: road distance of the nearest vehicle in the ego lane (its rows are left
        out of the strip).
        """
        cfg = self.cfg
        self._frame += 1
        cur = road_strip_bev(frame, geometry, cfg=cfg)
        prev, same = self._prev, self._prev_geometry is geometry
        self._prev, self._prev_geometry = cur, geometry
        raw = None
        if prev is not None and same and dt_s > 0:
            clear_rows = None
            if clear_m is not None:
                bh = geometry.bev_size[1]
                step = max(cfg.strip_m_per_px, geometry.m_per_px) / geometry.m_per_px
                clear_rows = int(((bh - 1) - bev_y_at_distance(clear_m - 1.0, geometry)) / step)
            got = road_motion(prev, cur, geometry, cfg=cfg, clear_rows=clear_rows)
            if got is not None:
                along, across, response = got
                v = along / dt_s
                if response >= cfg.min_response and abs(across) <= cfg.max_lateral_m and 0.0 <= v <= cfg.max_speed_mps:
                    raw = (v, response)
        if raw is not None:
            self._recent.append((self._frame, raw[0], raw[1]))
        fresh = [(v, r) for f, v, r in self._recent if self._frame - f < 2 * cfg.smooth_frames]
        if raw is None or not fresh:
            return None, 0.0
        speeds = sorted(v for v, _ in fresh)
        speed = speeds[len(speeds) // 2] if len(speeds) % 2 else 0.5 * (speeds[len(speeds) // 2 - 1] + speeds[len(speeds) // 2])
        spread = (speeds[-1] - speeds[0]) / max(speed, 1.0) if len(speeds) > 1 else 0.5
        conf = min(1.0, raw[1] / (4 * cfg.min_response)) * math.exp(-spread)
        return float(speed), float(np.clip(conf, 0.0, 1.0))


__all__ = ["SpeedEstimator", "road_motion", "road_strip_bev"]
