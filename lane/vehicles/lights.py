"""Night: a vehicle ahead from its pair of lit red tail lights (pure, no state).

At night the dark band under a car far ahead is as black as the unlit road around it; what
is seen is its two tail lights: red, lit (much brighter than what surrounds them), at the
same image row, as far apart as the lamps of a 1.4-2.0 m wide car at the distance where
they stand at a plausible lamp height above the road. The road geometry ties the two:
at every searched road row the pair's pixel spacing is a spacing in metres and the
lights' row a height above that row's road, so only the rows where both are plausible
(``light_spacing_m``, ``light_height_m``) can hold the car's contact.

Distance, honestly:

- the contact row, when the dark band under the car is seen in those rows (the road in
  front of it lit by our own headlights): as exact as the day cue, confidence as high;
- else the row where the spacing is ``light_nominal_spacing_m`` (a nominal car): lamp
  spacings of real cars spread +-25 % around it, so the confidence is halved.

Red is taken from the chroma (Cr well above neutral and dominating Cb: sodium street
lights are orange, headlights and their reflections white); the search covers only the
image rows and columns where a lamp of a car in the three lanes 6-80 m ahead can be.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..config import VehicleConfig
from ..io.frames import BgrFrame
from ..io.yuv import I420Frame


@dataclass(frozen=True)
class Blob:
    """One red lamp: centre and size in full-size image px, peak gray, lit ratio."""

    x: float
    y: float
    w: float
    h: float
    area: float
    lit: float


def _chroma_roi(frame, r0: int, r1: int, c0: int, c1: int):
    """(Y, Cb, Cr) of the half-size region (full-size rows r0:r1, cols c0:c1), or None."""
    r0, c0 = r0 // 2, c0 // 2
    r1, c1 = (r1 + 1) // 2, (c1 + 1) // 2
    if isinstance(frame, I420Frame):
        y = frame.y[2 * r0:2 * r1:2, 2 * c0:2 * c1:2]
        return cv2.LUT(y, _GRAY_LUT), frame.u[r0:r1, c0:c1], frame.v[r0:r1, c0:c1]
    data = frame.data if isinstance(frame, BgrFrame) else frame
    if data.ndim != 3:
        return None            # gray: no colour, no tail lights
    ycc = cv2.cvtColor(np.ascontiguousarray(data[2 * r0:2 * r1:2, 2 * c0:2 * c1:2]), cv2.COLOR_BGR2YCrCb)
    return ycc[..., 0], ycc[..., 2], ycc[..., 1]


# limited-range luma (I420 from a decoder) to full-range gray
_GRAY_LUT = np.clip(np.round((np.arange(256) - 16) * 255.0 / 219.0), 0, 255).astype(np.uint8)


def scene_gray(frame) -> float:
    """Median gray of the frame on a coarse grid (every 16th px): ~10-30 at night, 55+ by day."""
    if isinstance(frame, I420Frame):
        return _median_u8(cv2.LUT(np.ascontiguousarray(frame.y[::16, ::16]), _GRAY_LUT))
    data = frame.data if isinstance(frame, BgrFrame) else frame
    sub = np.ascontiguousarray(data[::16, ::16])
    return _median_u8(cv2.cvtColor(sub, cv2.COLOR_BGR2GRAY) if sub.ndim == 3 else sub)


def _median_u8(values: np.ndarray) -> float:
    """``np.median`` of a non-empty uint8 array (any shape), the same value: a partition and
    the mean of the two middle values in float64 (np.median's dispatch costs ~4x more)."""
    flat = values.reshape(-1)
    half = len(flat) // 2
    if len(flat) % 2:
        return float(np.partition(flat, half)[half])
    part = np.partition(flat, (half - 1, half))
    return (float(part[half - 1]) + float(part[half])) / 2


def red_blobs(frame, roi: tuple[int, int, int, int], *, cfg: VehicleConfig) -> list[Blob]:
    """Lit red lamps in the full-size region ``roi`` = (r0, r1, c0, c1), biggest first."""
    r0, r1, c0, c1 = roi
    if r1 - r0 < 4 or c1 - c0 < 4:
        return []
    planes = _chroma_roi(frame, r0, r1, c0, c1)
    if planes is None:
        return []
    gray, cb, cr = planes
    _, mask = cv2.threshold(cr, 128 + cfg.light_min_cr, 255, cv2.THRESH_BINARY)
    if cv2.countNonZero(mask) == 0:
        return []              # the common case (day): one threshold, nothing more
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))   # a saturated white core
    n, labels, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
    order = np.argsort(-stats[1:, cv2.CC_STAT_AREA])[: cfg.light_max_blobs] + 1
    out = []
    hh, ww = mask.shape
    for k in order:
        x, y, w, h, area = (int(v) for v in stats[k])
        sel = labels[y:y + h, x:x + w] == k
        red = float(cr[y:y + h, x:x + w][sel].mean()) - 128.0
        blue = abs(float(cb[y:y + h, x:x + w][sel].mean()) - 128.0)
        if red < cfg.light_hue_ratio * blue:
            continue           # orange (sodium), pink-white: not a tail light
        peak = float(gray[y:y + h, x:x + w].max())
        m = max(w, h)
        ring = gray[max(0, y - m):min(hh, y + h + m), max(0, x - m):min(ww, x + w + m)]
        lit = peak / max(float(np.median(ring)), 8.0)
        if peak < cfg.light_min_gray or lit < cfg.light_lit_ratio:
            continue           # an unlit red lamp, a red car, a red sign by day
        out.append(Blob(x=2.0 * (c0 // 2 + cents[k][0]) + 0.5, y=2.0 * (r0 // 2 + cents[k][1]) + 0.5,
                        w=2.0 * w, h=2.0 * h, area=4.0 * area, lit=lit))
    return out


def light_roi(ys, px_per_m, map_x, cfg: VehicleConfig, image_size) -> tuple[int, int, int, int]:
    """Image rows and columns where a lamp of a car on the searched road rows can be."""
    w, h = image_size
    lo, hi = cfg.light_height_m
    r0 = int(np.clip(np.floor((ys - hi * px_per_m).min()), 0, h))
    r1 = int(np.clip(np.ceil((ys - lo * px_per_m).max()) + 1, 0, h))
    c0 = int(np.clip(np.floor(map_x.min()), 0, w))
    c1 = int(np.clip(np.ceil(map_x.max()) + 1, 0, w))
    return r0, r1, c0, c1


def _pairs(blobs: list[Blob]):
    """Pairs of blobs at the same row and of a like size, left first."""
    for i, a in enumerate(blobs):
        for b in blobs[i + 1:]:
            left, right = (a, b) if a.x < b.x else (b, a)
            if right.x - left.x < max(left.w, right.w) + 2:
                continue
            if abs(a.y - b.y) > max(2.0, 0.6 * max(a.h, b.h)):
                continue       # not at the same height
            if max(a.area, b.area) > 4.0 * min(a.area, b.area):
                continue
            yield left, right


@dataclass(frozen=True)
class LightVehicle:
    """A vehicle found from its tail lights (see ``light_vehicles``)."""

    lane_index: int            # 0 left, 1 ego, 2 right
    row: float                 # fractional strip row of its road contact
    x0: float
    x1: float
    top: float
    from_contact: bool         # the contact row was seen (else: nominal spacing)
    score: float


def light_vehicles(frame, ys, dist, px_per_m, map_x, contact, ratio, lanes_free, *, cfg: VehicleConfig,
                   image_size) -> list[LightVehicle]:
    """Vehicles from tail-light pairs, the nearest per lane in ``lanes_free`` (indices 0..2)."""
    if not cfg.lights_enabled or not lanes_free or len(ys) < 4:
        return []
    if scene_gray(frame) > cfg.light_max_scene_gray:
        return []              # daylight (or a lit tunnel): the contact band is seen, lamps do not stand out
    blobs = red_blobs(frame, light_roi(ys, px_per_m, map_x, cfg, image_size), cfg=cfg)
    if len(blobs) < 2:
        return []
    n3 = map_x.shape[1]
    k = (np.arange(n3) + 0.5) * 3.0 / n3 - 1.5
    best: dict[int, LightVehicle] = {}
    for left, right in _pairs(blobs):
        v = _place(left, right, ys, px_per_m, map_x, contact, ratio, k, cfg)
        if v is None or v.lane_index not in lanes_free:
            continue
        if v.lane_index not in best or v.row > best[v.lane_index].row:
            best[v.lane_index] = v
    return list(best.values())


def _place(left: Blob, right: Blob, ys, px_per_m, map_x, contact, ratio, k, cfg: VehicleConfig) -> LightVehicle | None:
    """Where the pair's car stands: its contact row (seen or nominal), lane and box; or None."""
    s = right.x - left.x
    yc = 0.5 * (left.y + right.y)
    spacing = s / px_per_m
    height = (ys - yc) / px_per_m
    ok = ((spacing >= cfg.light_spacing_m[0]) & (spacing <= cfg.light_spacing_m[1])
          & (height >= cfg.light_height_m[0]) & (height <= cfg.light_height_m[1]))
    lamp = max(left.w, right.w) / px_per_m            # lamp width in metres if the car stood at each row
    ok &= (lamp >= cfg.light_lamp_width_m[0]) & (lamp <= cfg.light_lamp_width_m[1])
    rows = np.nonzero(ok)[0]
    if len(rows) == 0:
        return None            # too wide or narrow for a car at any plausible lamp height
    # nominal: spacing falls with the row's px per metre (rows far -> near: spacing rises)
    i_nom = float(np.interp(cfg.light_nominal_spacing_m, spacing[rows][::-1], rows[::-1].astype(np.float64)))
    xc = 0.5 * (left.x + right.x)
    i_lane = int(round(i_nom))
    kc = float(np.interp(xc, map_x[i_lane], k, left=np.nan, right=np.nan))
    if not np.isfinite(kc):
        return None
    lane_index = int(np.clip(np.floor(kc + 1.5), 0, 2))
    seen = rows[contact[rows, lane_index]]
    from_contact = len(seen) > 0
    row = float(seen[np.argmin(ratio[seen, lane_index])]) if from_contact else i_nom   # the darkest band
    ppm = float(np.interp(row, np.arange(len(ys)), px_per_m))
    half = 0.5 * s / 0.82                               # lamp centres sit at ~0.82 of a car's width
    lit = min(left.lit, right.lit)
    score = float(np.clip(0.5 + 0.1 * lit, 0.0, 1.0)) * (0.9 if from_contact else 0.5)
    return LightVehicle(lane_index=lane_index, row=row, x0=xc - half, x1=xc + half,
                        top=yc - 0.8 * ppm, from_contact=from_contact, score=score)


__all__ = ["Blob", "LightVehicle", "light_roi", "light_vehicles", "red_blobs", "scene_gray"]
