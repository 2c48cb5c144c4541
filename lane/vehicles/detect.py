"""Vehicles ahead in one frame: the dark band where a car meets the road (pure, no state).

A car standing on the road shows, at the row where its tyres touch the road, a band
darker than the road just in front of it (tyres, the shadow under the car, the dark
underbody), bounded left and right by near-vertical edges of its body. The distance of
that contact row follows from the road geometry alone (``RoadGeometry`` is metric), so
no car size is assumed.

How (cost: a few image rows, not the frame):

1. A *road strip*: for every image row between ``max_distance_m`` and ``min_distance_m``
   ahead, the gray values at ``3 * samples_per_lane`` points across the ego lane and its
   two neighbours (the lanes follow the tracked lane lines when there are any, else the
   camera's straight-ahead lane). One ``cv2.remap`` of a (rows, 48) grid.
2. Per lane, the mean of its centre strip per row; the mean over ``band_height_m`` above a
   row against the mean over ``road_window_m`` of road in front of it gives a darkness
   ratio. Rows where the band is darker than ``dark_ratio`` and the row just nearer is not
   are contact candidates, nearest first.
3. A candidate is kept when the dark run across the strip at that row is as wide as a car
   (``min_width_m``..``max_width_m``: shadows across the whole road are wider) and both of
   its ends carry a vertical edge over most of ``edge_height_m`` above it.

Distances are road distances from the camera along the road (as ``bev_y_at_distance``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..config import VehicleConfig
from ..geometry.road import RoadGeometry, bev_from_image_points, bev_y_at_distance
from ..io.frames import gray_plane
from ..io.yuv import I420Frame, gray_from_luma
from .lights import LightVehicle, light_vehicles
from .symmetry import body_symmetry

LANES = ("left", "ego", "right")
_SIDE_SLACK_M = 0.5    # the face's symmetric sides make the box when within this of the dark run's ends
                       # (the run holds a cast shadow; its rows see a car beside shifted outwards)
Fit = tuple[float, float, float]


@dataclass(frozen=True)
class VehicleCandidate:
    """One vehicle seen in one frame.

    Attributes
    ----------
    lane : str
        "ego", "left" or "right": the lane its contact centre lies in.
    distance_m : float
        Road distance of its contact row from the camera, m.
    lateral_m : float
        Its centre relative to the ego lane centre at that distance, m, > 0 right.
    width_m : float
        Width of its dark contact run, m.
    box : (float, float, float, float)
        (x0, y0, x1, y1) image px; y1 is the contact row, y0 the top of its side edges.
    score : float
        0..1, how dark the band, how complete and how symmetric the side edges are (from
        tail lights: how lit, halved when the distance rests on a nominal lamp spacing).
    cue : str
        "band" (the dark contact band), "lights+contact" (tail lights, contact row seen
        under them) or "lights" (tail lights, distance from a nominal lamp spacing).
    """

    lane: str
    distance_m: float
    lateral_m: float
    width_m: float
    box: tuple[float, float, float, float]
    score: float
    cue: str = "band"


@functools.lru_cache(maxsize=16)
def _rows(geometry: RoadGeometry, near_m: float, far_m: float):
    """Image rows searched (far to near), their road distance and bird's-eye row."""
    w, h = geometry.image_size
    bh = geometry.bev_size[1]
    cx = geometry.camera_x_px
    ends = np.array([[cx, bev_y_at_distance(d, geometry)] for d in (far_m, max(near_m, geometry.near_distance_m))])
    img = _to_image(ends, geometry)
    top = int(np.clip(np.ceil(img[0, 1]), 0, h - 1))
    bottom = int(np.clip(np.floor(min(img[1, 1], geometry.bottom_y - 1)), 0, h - 1))
    ys = np.arange(top, bottom + 1, dtype=np.float64)
    bev = bev_from_image_points(np.column_stack([np.full_like(ys, w / 2.0), ys]), geometry)
    dist = geometry.near_distance_m + (bh - 1 - bev[:, 1]) * geometry.m_per_px
    for a in (ys, dist, bev):
        a.setflags(write=False)
    return ys, dist, bev[:, 1].copy()


@functools.lru_cache(maxsize=16)
def _row_map(geometry: RoadGeometry, near_m: float, far_m: float, cols: int) -> np.ndarray:
    """The strip's remap rows: each searched image row repeated ``cols`` times (float32)."""
    ys = _rows(geometry, near_m, far_m)[0]
    out = np.repeat(ys[:, None], cols, axis=1).astype(np.float32)
    out.setflags(write=False)
    return out


def _to_image(pts: np.ndarray, geometry: RoadGeometry) -> np.ndarray:
    ph = np.column_stack([pts, np.ones(len(pts))]) @ geometry.image_from_bev.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return ph[:, :2] / ph[:, 2:3]


def _lane_frame(geometry: RoadGeometry, bev_y: np.ndarray, fits: tuple[Fit | None, Fit | None] | None, lane_m: float):
    """Ego lane centre and width (bird's-eye px) at each bird's-eye row."""
    s = geometry.m_per_px
    if fits is None or fits[0] is None or fits[1] is None:
        return np.full_like(bev_y, geometry.camera_x_px), np.full_like(bev_y, lane_m / s)
    xs = []
    for a, b, c in fits:
        x = (a * bev_y + b) * bev_y + c
        far = bev_y < 0   # beyond the view nothing was measured: along the tangent (as line_image_xy)
        x[far] = c + b * bev_y[far]
        xs.append(x)
    width = np.minimum(np.maximum(xs[1] - xs[0], 2.5 / s), 5.0 / s)   # np.clip's dispatch costs more
    return 0.5 * (xs[0] + xs[1]), width


def road_strip(frame, geometry: RoadGeometry, fits, *, cfg: VehicleConfig):
    """Sample the three lanes' road: (rows, 3 * samples_per_lane) float32 gray, plus grids.

    Returns
    -------
    strip : ndarray (R, K) float32 gray (0..255); R image rows far to near
    ys, dist : ndarray (R,) image row and road distance, m
    map_x : ndarray (R, K) float32 image x of each sample
    sample_m : float
        lateral spacing of the samples, m
    """
    ys, dist, bev_y = _rows(geometry, cfg.min_distance_m, cfg.max_distance_m)
    n = max(2, cfg.samples_per_lane)
    if len(ys) == 0:   # a frame too small to hold one road row in range: nothing to sample
        empty = np.zeros((0, 3 * n), np.float32)
        return empty, ys, dist, empty, 0.0
    k = (np.arange(3 * n, dtype=np.float64) + 0.5) / n - 1.5      # lane widths from the ego centre
    centre, width = _lane_frame(geometry, bev_y, fits, cfg.default_lane_width_m)
    bx = centre[:, None] + k[None, :] * width[:, None]
    by = bev_y[:, None]      # the row's terms once a row, added in the same order
    hm = geometry.image_from_bev
    den = hm[2, 0] * bx + hm[2, 1] * by + hm[2, 2]
    map_x = ((hm[0, 0] * bx + hm[0, 1] * by + hm[0, 2]) / den).astype(np.float32)
    map_y = _row_map(geometry, cfg.min_distance_m, cfg.max_distance_m, 3 * n)
    plane = gray_plane(frame)
    strip = cv2.remap(plane, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if isinstance(frame, I420Frame):
        strip = gray_from_luma(strip)
    sample_m = _median(width) * geometry.m_per_px / n
    return strip.astype(np.float32), ys, dist, map_x, sample_m


def _median(values: np.ndarray) -> float:
    """``np.median`` of a non-empty 1-D array, the same value at a fraction of its cost on
    the few values a frame has here (np.median's generic dispatch is ~20 us a call)."""
    n = len(values)
    half = n // 2
    if n % 2:
        return float(np.partition(values, half)[half])
    part = np.partition(values, (half - 1, half))
    return float((part[half - 1] + part[half]) / 2)


def _prefix(m: np.ndarray) -> np.ndarray:
    """Running sums of the rows of m (R, L), float64, with a zero row first."""
    c = np.zeros((m.shape[0] + 1, m.shape[1]))
    c[1:] = np.cumsum(m, axis=0)
    return c


def _window_means(c: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Mean of rows lo[i]..hi[i]-1 for each i, from their ``_prefix`` c (empty windows give NaN)."""
    n = (hi - lo).astype(np.float64)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):   # np.take: the same rows as c[hi], ~2x cheaper
        return np.where(n > 0, (np.take(c, hi, axis=0) - np.take(c, lo, axis=0)) / n, np.nan)


def _edge_extent(plane, x: float, y1: float, px_per_m: float, *, cfg: VehicleConfig, ref: float):
    """Share of rows above the contact with a vertical edge near column x, and the edges' top row."""
    h, w = plane.shape[:2]
    half = max(2, round(0.2 * px_per_m))
    rows = max(3, round(cfg.edge_height_m * px_per_m))
    y_hi = int(min(h, round(y1)))
    y_lo = max(0, y_hi - rows)
    x0, x1 = max(0, round(x) - half), min(w, round(x) + half + 1)
    if y_hi - y_lo < 3 or x1 - x0 < 3:
        return 0.0, float(y_lo)
    patch = plane[y_lo:y_hi, x0:x1].astype(np.int16)
    step = np.abs(patch[:, 2:] - patch[:, :-2]).max(axis=1)
    strong = step > cfg.edge_contrast * max(ref, 20.0)
    if not strong.any():
        return 0.0, float(y_hi)
    return float(strong.mean()), float(y_lo + np.argmax(strong))


def find_vehicles(frame, geometry: RoadGeometry, *, fits=None, lanes: tuple[str, ...] = LANES,
                  cfg: VehicleConfig) -> tuple[VehicleCandidate, ...]:
    """Find the nearest vehicle in each of the ego and neighbouring lanes.

    Parameters
    ----------
    frame : BgrFrame or I420Frame (or an (H, W, 3) uint8 BGR / (H, W) gray array)
    geometry : RoadGeometry
    fits : (left, right) bird's-eye fits of the tracked ego lines, optional
        The lanes follow them; without them the camera's straight-ahead lane is used.
    lanes : tuple of str
        The lanes searched ("left", "ego", "right"); the caller leaves out a side beyond a
        solid line (a shoulder or a barrier more often than a lane).
    cfg : VehicleConfig

    Returns
    -------
    tuple of VehicleCandidate, at most one per lane, nearest first.
    """
    strip, ys, dist, map_x, sample_m = road_strip(frame, geometry, fits, cfg=cfg)
    if len(ys) < 4:
        return ()
    px_per_m, band_rows, road, ratio, contact = _bands(strip, ys, dist, map_x, sample_m, cfg)
    plane = None
    found: list[VehicleCandidate] = []
    for j in range(len(LANES)):
        if LANES[j] not in lanes:
            continue
        rows = np.nonzero(contact[:, j])[0]
        # darkest first: under a car the band is near black; a lit road's own fall-off (our
        # headlights at night) makes marginal contacts just in front of it, which must not
        # use up the candidates (a nearer car hides the road behind it: no two real ones)
        rows = rows[np.argsort(ratio[rows, j], kind="stable")][: cfg.max_candidates]
        for i in rows:
            if plane is None:
                plane = gray_plane(frame)   # luma for I420: edges are relative steps
            cand = _check(strip, i, j, ys, dist, map_x, sample_m, px_per_m[i], band_rows[i], road[i, j], ratio[i, j],
                          plane, cfg=cfg)
            if cand is not None:
                found.append(cand)
                break
    free = [j for j in range(len(LANES)) if LANES[j] in lanes and not any(c.lane == LANES[j] for c in found)]
    lit = light_vehicles(frame, ys, dist, px_per_m, map_x, contact, ratio, free, cfg=cfg, image_size=geometry.image_size)
    found += [_from_lights(v, ys, dist, px_per_m, map_x, sample_m, cfg) for v in lit]
    return _dedupe(found)


def _bands(strip, ys, dist, map_x, sample_m, cfg: VehicleConfig):
    """Per row and lane: px per metre, band rows, road level, band/road ratio, contact flags."""
    n = max(2, cfg.samples_per_lane)
    core = max(1, round(cfg.core_half_width_m / max(sample_m, 1e-6)))
    if core <= n // 2:   # each lane's core within its own samples
        # the strip holds whole grey levels, so these float32 sums are exact in any order: one
        # small matrix product gives the very means of three column slices, several times cheaper
        m = (strip @ _core_picker(n, core)) / np.float32(2 * core)     # (R, 3)
    else:
        cols = [slice(j * n + n // 2 - core, j * n + n // 2 + core) for j in range(3)]
        m = np.column_stack([strip[:, c].mean(axis=1) for c in cols])
    r = len(ys)
    idx = np.arange(r)
    # Image px per metre at each row (lateral; the car's rear face is as far, so vertical too).
    px_per_m = np.abs(map_x[:, -1] - map_x[:, 0]) / (3 * n * sample_m)
    band_rows = np.maximum(1, np.round(cfg.band_height_m * px_per_m)).astype(int)
    sums = _prefix(m)
    band = _window_means(sums, np.maximum(0, idx - band_rows + 1), idx + 1)
    near_lo = np.searchsorted(-dist, -(dist - cfg.road_window_m[0]))   # rows are far->near: dist falls
    near_hi = np.searchsorted(-dist, -(dist - cfg.road_window_m[1]))
    road = _window_means(sums, np.minimum(near_lo, r), np.minimum(np.maximum(near_hi, near_lo + 2), r))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = band / np.maximum(road, 1.0)
        below = np.vstack([m[1:], m[-1:]]) / np.maximum(road, 1.0)
        here = m / np.maximum(road, 1.0)
    mid = 0.5 * (1.0 + cfg.dark_ratio)
    # The contact row: the band above it is dark, the row itself darker than half-way, the
    # row just nearer is road.
    contact = (ratio < cfg.dark_ratio) & (here < mid) & (below > mid) & (road > cfg.min_road_gray)
    return px_per_m, band_rows, road, ratio, contact


@functools.lru_cache(maxsize=8)
def _core_picker(n: int, core: int) -> np.ndarray:
    """(3 n, 3) float32 of 0 / 1: column j sums lane j's ``2 core`` centre samples of a strip row."""
    pick = np.zeros((3 * n, 3), np.float32)
    for j in range(3):
        pick[j * n + n // 2 - core:j * n + n // 2 + core, j] = 1.0
    pick.setflags(write=False)
    return pick


def _from_lights(v: LightVehicle, ys, dist, px_per_m, map_x, sample_m, cfg: VehicleConfig) -> VehicleCandidate:
    """A VehicleCandidate from a tail-light pair (lane/vehicles/lights.py)."""
    idx = np.arange(len(ys), dtype=np.float64)
    y1 = float(np.interp(v.row, idx, ys))
    ppm = float(np.interp(v.row, idx, px_per_m))
    n3 = map_x.shape[1]
    k = (np.arange(n3) + 0.5) * 3.0 / n3 - 1.5
    row_x = map_x[int(round(v.row))]
    kc = float(np.interp(0.5 * (v.x0 + v.x1), row_x, k))
    lane_m = n3 * sample_m / 3.0
    return VehicleCandidate(lane=LANES[v.lane_index], distance_m=float(np.interp(v.row, idx, dist)),
                            lateral_m=kc * lane_m, width_m=float((v.x1 - v.x0) / max(ppm, 1e-6)),
                            box=(v.x0, v.top, v.x1, y1), score=v.score, cue="lights" if not v.from_contact
                            else "lights+contact")


def _check(strip, i, j, ys, dist, map_x, sample_m, px_per_m, nb, road_level, ratio, plane, *, cfg: VehicleConfig):
    """Width and side-edge tests of one contact candidate; a VehicleCandidate or None."""
    n = max(2, cfg.samples_per_lane)
    if i < nb:
        return None               # the band above runs off the searched rows (beyond max_distance_m)
    row = strip[i - nb + 1:i + 1].mean(axis=0)
    # dark: below half-way between the band's own level (its core) and the road, and at
    # most the day's fixed share of the road (at night the road beside the band falls off
    # with our headlights' reach: a fixed share of the nearer road would take it in)
    core = _median(row[j * n + n // 2 - 2:j * n + n // 2 + 2])
    dark = row < min(0.5 * (1.0 + cfg.dark_ratio) * road_level, 0.5 * (core + road_level))
    seed = j * n + n // 2
    if not dark[seed]:
        seed = j * n + n // 2 - 1 + int(np.argmin(row[j * n + n // 2 - 1:j * n + n // 2 + 2]))
        if not dark[seed]:
            return None
    lo = seed
    while lo > 0 and dark[lo - 1]:
        lo -= 1
    hi = seed
    while hi < len(dark) - 1 and dark[hi + 1]:
        hi += 1
    if lo == 0 or hi == len(dark) - 1:
        return None            # runs off the strip: a shadow across the road, not a car
    width_m = (hi - lo + 1) * sample_m
    if not cfg.min_width_m <= width_m <= cfg.max_width_m:
        return None
    # Sub-row edge: the dark share of the contact row's px (its upper part) moves the edge.
    contact = float(strip[i, lo:hi + 1].mean())
    level = float(strip[i - nb + 1:i, lo:hi + 1].mean()) if nb > 1 else contact
    frac = _unit((road_level - contact) / max(road_level - level, 1.0)) if nb > 1 else 0.5
    y1 = float(ys[i]) - 0.5 + frac
    distance = float(np.interp(y1, ys, dist))
    xl = float(map_x[i, lo]) - 0.5 * (map_x[i, 1] - map_x[i, 0])
    xr = float(map_x[i, hi]) + 0.5 * (map_x[i, 1] - map_x[i, 0])
    y_band = y1 - nb
    fl, top_l = _edge_extent(plane, xl, y_band, px_per_m, cfg=cfg, ref=road_level)
    fr, top_r = _edge_extent(plane, xr, y_band, px_per_m, cfg=cfg, ref=road_level)
    if min(fl, fr) < cfg.min_edge_frac:
        return None
    face_top = y_band - cfg.edge_height_m * px_per_m
    sym, (sl, sr) = body_symmetry(plane, (xl, face_top, xr, y_band), cfg.min_width_m * px_per_m)
    if sym < cfg.min_symmetry:
        return None            # edges that do not mirror: a tree's or a bridge's shadow, a barrier
    slack = _SIDE_SLACK_M * px_per_m
    if sl > xl - slack and sr < xr + slack:
        xl, xr = sl, sr        # the body's sides: without its cast shadow beside it
    k = (np.arange(map_x.shape[1]) + 0.5) / n - 1.5
    centre_k = float(np.interp(0.5 * (xl + xr), map_x[i], k))     # lane widths from the ego centre
    lane = LANES[min(max(math.floor(centre_k + 1.5), 0), 2)]
    darkness = _unit((cfg.dark_ratio - ratio) / cfg.dark_ratio + 0.5)
    score = _unit(0.4 * darkness + 0.3 * min(fl, fr) + 0.3 * sym)
    return VehicleCandidate(
        lane=lane, distance_m=distance, lateral_m=float(centre_k * n * sample_m),
        width_m=float((xr - xl) / px_per_m), box=(xl, min(top_l, top_r), xr, y1), score=score,
    )


def _unit(x: float) -> float:
    """``x`` clipped to 0..1 (a scalar: np.clip costs ~5 us a call)."""
    return float(min(max(x, 0.0), 1.0))


def _dedupe(found: list[VehicleCandidate]) -> tuple[VehicleCandidate, ...]:
    """One candidate per lane (a car straddling two lanes is found from both): nearest wins."""
    best: dict[str, VehicleCandidate] = {}
    for c in sorted(found, key=lambda c: c.distance_m):
        if c.lane not in best and not any(abs(c.box[0] - b.box[0]) < 2 and abs(c.box[3] - b.box[3]) < 2 for b in best.values()):
            best[c.lane] = c
    return tuple(sorted(best.values(), key=lambda c: c.distance_m))


__all__ = ["LANES", "VehicleCandidate", "find_vehicles", "road_strip"]
