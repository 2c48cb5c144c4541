"""Ego speed from the road's motion in the bird's-eye view (phase correlation).

The bird's-eye view is metric (``RoadGeometry.m_per_px`` across and along the road), so
when the car drives ``v * dt`` metres the road in it slides ``v * dt / m_per_px`` px
towards the bottom row. The shift between two frames is measured by phase correlation
on a strip of the nearest road (``MotionConfig.strip_length_m`` long, across the ego lane
and its two lines): dashes, road texture and patches all move with the road; each column's
and each row's mean are removed first, so solid lines, the lateral road profile and the
light falling off with distance (which do not move along) do not pull the peak to zero.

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
from ..io.frames import gray_plane


@functools.lru_cache(maxsize=8)
def _strip_maps(geometry: RoadGeometry, half_width_m: float, length_m: float, across_m: float):
    """Remap tables (fixed point) of the road strip, its rows and metres per column.

    Rows are the bird's-eye rows (``m_per_px`` along the road: the shift is measured in
    them); columns are ``across_m`` apart (the motion is along the road, so coarser
    columns lose nothing and halve the cost).
    """
    _bw, bh = geometry.bev_size
    k = max(across_m, geometry.m_per_px) / geometry.m_per_px      # bird's-eye px per strip column
    cols = cv2.getOptimalDFTSize(max(8, round(2 * half_width_m / (k * geometry.m_per_px))))
    rows = cv2.getOptimalDFTSize(max(8, min(bh, round(length_m / geometry.m_per_px))))
    u = geometry.camera_x_px + k * (np.arange(cols, dtype=np.float64)[None, :] - cols / 2.0)
    v = (bh - 1.0) - np.arange(rows, dtype=np.float64)[::-1, None]
    hm = geometry.image_from_bev
    den = hm[2, 0] * u + hm[2, 1] * v + hm[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        mx = ((hm[0, 0] * u + hm[0, 1] * v + hm[0, 2]) / den).astype(np.float32)
        my = ((hm[1, 0] * u + hm[1, 1] * v + hm[1, 2]) / den).astype(np.float32)
    bad = ~np.isfinite(mx) | ~np.isfinite(my)
    mx[bad] = -1.0
    my[bad] = -1.0
    m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
    return m1, m2, rows, k * geometry.m_per_px


def road_strip_bev(frame, geometry: RoadGeometry, *, cfg: MotionConfig) -> np.ndarray:
    """The nearest road as a bird's-eye strip: (rows, cols) float32 luma, bottom row nearest.

    Parameters
    ----------
    frame : BgrFrame or I420Frame (or an (H, W, 3) uint8 BGR / (H, W) gray array)
    geometry : RoadGeometry
    cfg : MotionConfig
    """
    m1, m2, *_ = _strip_maps(geometry, cfg.strip_half_width_m, cfg.strip_length_m, cfg.strip_m_per_px)
    plane = gray_plane(frame)
    strip = cv2.remap(plane, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return strip.astype(np.float32)


def prepare_strip(strip: np.ndarray, *, cfg: MotionConfig, rows: int | None = None) -> np.ndarray | None:
    """The nearest ``rows`` of a strip ready to correlate, or None without texture.

    Smoothed first: per-frame sensor noise (and noise a video encoder copies from frame to
    frame, which does not move with the road) must not count as texture. Then column
    means (solid lines, the lateral profile) and row means (light falling off with
    distance, haze), which do not move with the road, are removed. Fewer rows when a
    vehicle stands in the strip: only road is compared.
    """
    part = strip if rows is None or rows >= strip.shape[0] else strip[strip.shape[0] - rows:]
    a = cv2.GaussianBlur(part, (0, 0), cfg.smooth_px)
    a -= cv2.reduce(a, 0, cv2.REDUCE_AVG)
    a -= cv2.reduce(a, 1, cv2.REDUCE_AVG)
    if float(cv2.meanStdDev(a)[1][0, 0]) < cfg.min_texture:
        return None
    return a


def strip_spectrum(prepared: np.ndarray, taper: float) -> tuple[np.ndarray, float]:
    """Windowed (``_window``) spectrum of a prepared strip (OpenCV's packed real layout) and the
    windowed strip's energy (sum of squares, for the normalised peak)."""
    windowed = prepared * _window(*prepared.shape, taper)
    return cv2.dft(windowed), float(cv2.norm(windowed, cv2.NORM_L2SQR))


@functools.lru_cache(maxsize=64)
def _window(rows: int, cols: int, taper: float) -> np.ndarray:
    """Weights of a strip's px: a Tukey window along the road, flat across.

    Along: flat over the middle and a cosine taper over ``taper`` of the length (half at
    each end), so the strip ends add no edge. A Hanning window (all taper) gave the
    middle ~quarter of the strip most of the weight: with a dash every 12 m, the dash
    edges often sat where the weight was small and the shift was measured on noise
    (measured on rendered drives: per-frame max error 6.6 % against 2.3 % for a taper of
    half the length). Across: flat, the motion is along the road and the dashed line
    often runs near the strip's side, where a 2-D Hanning window nearly zeroed it.
    """
    x = (np.arange(rows) + 0.5) / rows
    edge = np.minimum(x, 1.0 - x)                       # 0 at the ends, 0.5 in the middle
    half = max(taper / 2.0, 1e-6)
    along = np.where(edge < half, 0.5 * (1.0 - np.cos(np.pi * edge / half)), 1.0).astype(np.float32)
    w = np.ascontiguousarray(np.broadcast_to(along[:, None], (rows, cols)))
    w.setflags(write=False)
    return w


@functools.lru_cache(maxsize=256)
def _fast_dft_rows(n: int) -> int:
    """The largest length <= ``n`` that OpenCV's DFT handles fast (a product of 2, 3, 5)."""
    m = n
    while m > 1 and cv2.getOptimalDFTSize(m) != m:
        m -= 1
    return m


def _peak_offset(c_m: float, c_0: float, c_p: float) -> float:
    """Sub-px peak position from three samples (parabola through them)."""
    den = c_m - 2.0 * c_0 + c_p
    return 0.0 if abs(den) < 1e-12 else min(0.5, max(-0.5, 0.5 * (c_m - c_p) / den))


def road_motion(previous: tuple[np.ndarray, float], current: tuple[np.ndarray, float], geometry: RoadGeometry, *,
                cfg: MotionConfig) -> tuple[float, float, float]:
    """Shift of the road between two strip spectra (``strip_spectrum``): (along_m, across_m,
    peak response).

    ``along_m`` > 0: the road moved towards the car (the car drove forward). The peak of
    the correlation is refined to a fraction of a px by a parabola through its neighbours
    along each axis; the response is the normalised correlation at the peak (0..1).
    """
    # Plain (unwhitened) cross-correlation: whitening lifts the per-frame sensor noise as
    # much as the road's own pattern, and measured worse on dashed roads (max error 15 %
    # vs 9 % a frame pair).
    (spec_p, energy_p), (spec_c, energy_c) = previous, current
    cross = cv2.mulSpectrums(spec_c, spec_p, 0, conjB=True)
    surf = cv2.idft(cross, flags=cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)
    rows, cols = surf.shape
    _, c0, _, (ix, iy) = cv2.minMaxLoc(surf)
    energy = math.sqrt(energy_p * energy_c)
    response = c0 / energy if energy > 0 else 0.0
    dy = iy + _peak_offset(float(surf[(iy - 1) % rows, ix]), c0, float(surf[(iy + 1) % rows, ix]))
    dx = ix + _peak_offset(float(surf[iy, (ix - 1) % cols]), c0, float(surf[iy, (ix + 1) % cols]))
    dy = dy - rows if dy > rows / 2 else dy
    dx = dx - cols if dx > cols / 2 else dx
    *_, across_m = _strip_maps(geometry, cfg.strip_half_width_m, cfg.strip_length_m, cfg.strip_m_per_px)
    return dy * geometry.m_per_px, dx * across_m, float(response)


_REFINE_REACH = 3    # whole rows searched either side of the aligned shift
_REFINE_PASSES = 3   # alignments at most: each one starts from the last answer


def _aligned_rest(pa: np.ndarray, pb: np.ndarray, k: int, taper: float) -> float | None:
    """Residual shift (rows) of two prepared strips aligned by ``k`` whole rows, or None."""
    n, c = pa.shape
    m = n - abs(k)
    if k == 0 or m < 16 + 2 * _REFINE_REACH:
        return None
    x, y = (pa[:m], pb[k:]) if k > 0 else (pa[-k:], pb[:m])
    win = _window(m, c, taper)
    xw, yw = (x * win).ravel(), (y * win).ravel()
    # corr[d] = sum_i X[i] Y[i + d] (rows): the aligned strips' residual shift peaks it
    corr = [float(xw[:len(xw) - d * c] @ yw[d * c:]) if d >= 0 else float(xw[-d * c:] @ yw[:len(yw) + d * c])
            for d in range(-_REFINE_REACH, _REFINE_REACH + 1)]
    i = int(np.argmax(corr))
    if i in (0, len(corr) - 1):
        return None
    return i - _REFINE_REACH + _peak_offset(corr[i - 1], corr[i], corr[i + 1])


def refine_shift(pa: np.ndarray, pb: np.ndarray, along_px: float, taper: float) -> float | None:
    """Refine a shift (rows) on the rows both prepared strips see, or None.

    A feature near the window's edge is weighted differently in the two windowed strips,
    which biases the first estimate (measured: up to 15 % as a dash enters or leaves). The
    strips are aligned by its whole-px part and the rest is measured between the rows both
    see, each windowed alike: their correlation along the road at a few whole shifts (dot
    products, no transform) and a parabola through the peak. That rest is biased towards
    the alignment in turn (a feature in a taper weighs less once shifted), so the strips
    are aligned again at the answer until it moves by under a quarter px (at most
    ``_REFINE_PASSES`` alignments; measured on rendered drives, per-frame max error: one
    pass 4.7 % closing on a lead, 4.4 % on a 20 -> 28 m/s ramp; three 4.0 % and 4.0 %).
    """
    est = along_px
    k_before = None
    for i in range(_REFINE_PASSES):
        k = int(round(est))
        if k == k_before:
            # the same alignment again gives the same rest, so this very answer: it has settled
            return est
        k_before = k
        rest = _aligned_rest(pa, pb, k, taper)
        if rest is None:
            return None if i == 0 else est     # no peak in reach: the first answer stands
        new = k + rest
        if abs(new - est) < 0.25:
            return new
        est = new
    return est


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
        strip = road_strip_bev(frame, geometry, cfg=cfg)
        rows = strip.shape[0]
        if clear_m is not None:
            rows = int((geometry.bev_size[1] - 1) - bev_y_at_distance(clear_m - 1.0, geometry))
        if rows * geometry.m_per_px < cfg.min_strip_m:
            rows = 0              # a vehicle close ahead hides the road: nothing to measure
        rows = _fast_dft_rows(min(rows, strip.shape[0])) if rows > 0 else 0
        prev, same = self._prev, self._prev_geometry is geometry
        cur = prepare_strip(strip, cfg=cfg, rows=rows) if rows > 0 else None
        cur_spec = None if cur is None else strip_spectrum(cur, cfg.window_taper)
        self._prev, self._prev_geometry = (strip, rows, cur, cur_spec), geometry
        raw = None
        if prev is not None and same and dt_s > 0 and cur is not None:
            p_strip, p_rows, p_a, p_spec = prev
            if p_rows != rows or p_a is None:   # a vehicle moved the cut: the same rows of both
                p_a = prepare_strip(p_strip, cfg=cfg, rows=rows)
                p_spec = None if p_a is None else strip_spectrum(p_a, cfg.window_taper)
            if p_a is not None:
                along, across, response = road_motion(p_spec, cur_spec, geometry, cfg=cfg)
                fine = refine_shift(p_a, cur, along / geometry.m_per_px, cfg.window_taper)
                if fine is not None:
                    along = fine * geometry.m_per_px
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
        return float(speed), float(min(max(conf, 0.0), 1.0))   # a scalar: np.clip's dispatch costs more


__all__ = ["SpeedEstimator", "prepare_strip", "refine_shift", "road_motion", "road_strip_bev", "strip_spectrum"]
