"""The road beyond the bird's-eye view: lines followed in far image rows, straight then bending.

The near field (the bird's-eye view, ~30 m) is fitted by the lane search; beyond it the
markings are a few px wide, so they are looked for directly in the image rows between
the view's far edge and ``FarFieldConfig.max_distance_m``. Each line is followed from its
near-field tangent outwards, one row at a time (the window re-centred on the last paint
found, extrapolated), and every paint centre is mapped onto the road (metres).

Model (seed 003's straight near field joined to a bending far field, with a constant
curvature from the bend on): the lateral deviation from the near tangent is
``e(z) = e0 + e1 * (z - z_edge) + 0.5 * k * max(z - z_bend, 0)**2``; ``e0``, ``e1`` per
line absorb a slightly wrong tangent, ``k`` and ``z_bend`` are shared by both lines. It
extrapolates nothing: no points, no answer. The fit is kept when enough rows hold paint,
the points lie near the model and the bend moves the lines at least ``min_deviation_m``
off a straight continuation; a far field that fits without a bend is reported straight.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..config import FarFieldConfig
from ..geometry.road import RoadGeometry, apply_homography, bev_y_at_distance
from ..io.frames import gray_plane

Fit = tuple[float, float, float]


@dataclass(frozen=True)
class FarField:
    """The road beyond the near field (units and signs as lane/result.py)."""

    curvature_per_m: float     # > 0 bends right; 0.0: measured straight
    bend_m: float | None       # road distance where the bend starts (None when straight)
    n_points: int              # paint centres that support the fit
    rms_m: float


@functools.lru_cache(maxsize=16)
def _far_rows(geometry: RoadGeometry, far_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image rows beyond the view (near to far), their road distance and bird's-eye row."""
    bh = geometry.bev_size[1]
    cx = geometry.camera_x_px
    ends = apply_homography(geometry.image_from_bev, [[cx, 0.0], [cx, bev_y_at_distance(far_m, geometry)]])
    v0, v1 = int(np.floor(ends[0, 1])), int(np.ceil(ends[1, 1]))
    ys = np.arange(v0, v1 - 1, -1, dtype=np.float64)
    if len(ys) == 0:
        return ys, ys, ys
    bev = apply_homography(geometry.bev_from_image, np.column_stack([np.full_like(ys, geometry.image_size[0] / 2.0), ys]))
    dist = geometry.near_distance_m + (bh - 1 - bev[:, 1]) * geometry.m_per_px
    return ys, dist, bev[:, 1].copy()


_BLOCK_ROWS = 6   # rows searched together: the window follows the line block by block


def _follow(plane, geometry: RoadGeometry, fit: Fit, ys, dist, bev_y, *, cfg: FarFieldConfig, stop_m: float | None):
    """Paint centres of one line in the far rows: (distance_m, deviation_m) arrays.

    Rows are searched in blocks of ``_BLOCK_ROWS`` (one vectorised gather each); each block's
    windows are centred on the deviation extrapolated from the paint found so far.
    """
    h, w = plane.shape[:2]
    s = geometry.m_per_px
    _a, b, c = fit
    hm = geometry.image_from_bev
    if stop_m is not None:
        keep = dist < stop_m - 1.0
        ys, dist, bev_y = ys[keep], dist[keep], bev_y[keep]
    x_tan = c + b * bev_y
    # image px per bird's-eye px across the road at each row (for the window width)
    den0 = hm[2, 0] * x_tan + hm[2, 1] * bev_y + hm[2, 2]
    u_tan = (hm[0, 0] * x_tan + hm[0, 1] * bev_y + hm[0, 2]) / den0
    u_next = (hm[0, 0] * (x_tan + 1) + hm[0, 1] * bev_y + hm[0, 2]) / (den0 + hm[2, 0])
    du_dx = np.abs(u_next - u_tan)
    half = np.maximum(3, np.round(cfg.search_m / s * du_dx)).astype(int)
    found_z: list[float] = []
    found_e: list[float] = []
    for start in range(0, len(ys), _BLOCK_ROWS):
        sl = slice(start, start + _BLOCK_ROWS)
        z = dist[sl]
        if len(found_z) >= 2:
            slope = (found_e[-1] - found_e[-2]) / max(found_z[-1] - found_z[-2], 1e-3)
            e_pred = found_e[-1] + slope * (z - found_z[-1])
        else:
            e_pred = np.full(len(z), found_e[-1] if found_e else 0.0)
        xb = x_tan[sl] + e_pred / s
        yb = bev_y[sl]
        u = (hm[0, 0] * xb + hm[0, 1] * yb + hm[0, 2]) / (hm[2, 0] * xb + hm[2, 1] * yb + hm[2, 2])
        width = 2 * int(half[sl].max()) + 1      # one scale per block: its rows are close
        offs = np.arange(width) - width // 2
        cols = np.round(u).astype(int)[:, None] + offs[None, :]
        inside = (cols[:, 0] >= 0) & (cols[:, -1] < w)
        rows = ys[sl].astype(int)
        seg = plane[np.clip(rows, 0, h - 1)[:, None], np.clip(cols, 0, w - 1)].astype(np.float32)
        road = np.partition(seg, width // 2, axis=1)[:, width // 2]     # the median, cheaply
        k = np.argmax(seg, axis=1)
        peak = seg[np.arange(len(k)), k]
        ok = inside & (peak - road >= cfg.min_contrast)
        if not ok.any():
            continue
        i = np.nonzero(ok)[0]
        taps = np.clip(k[i, None] + np.arange(-1, 2)[None, :], 0, width - 1)      # centroid of 3 px
        wts = np.maximum(seg[i[:, None], taps] - road[i, None], 0.0)
        uc = cols[i, 0] + (taps * wts).sum(axis=1) / np.maximum(wts.sum(axis=1), 1e-6)
        x_bev = xb[i] + (uc - u[i]) / np.maximum(du_dx[sl][i], 1e-6)
        found_z.extend(z[i].tolist())
        found_e.extend(((x_bev - x_tan[sl][i]) * s).tolist())
    return np.asarray(found_z), np.asarray(found_e)


def _solve(lines, z_edge: float, zb: float | None) -> tuple[float, float]:
    """Least squares of the model for one bend start (None: no bend): (k, rms)."""
    blocks, rhs = [], []
    for j, (z, e) in enumerate(lines):
        block = np.zeros((len(z), 2 * len(lines) + 1))
        block[:, 2 * j] = 1.0
        block[:, 2 * j + 1] = z - z_edge
        if zb is not None:
            block[:, -1] = 0.5 * np.maximum(z - zb, 0.0) ** 2
        blocks.append(block)
        rhs.append(e)
    amat, y = np.vstack(blocks), np.concatenate(rhs)
    if zb is None:
        amat = amat[:, :-1]
    # normal equations: a handful of unknowns, well conditioned by construction
    ata = amat.T @ amat + 1e-9 * np.eye(amat.shape[1])
    sol = np.linalg.solve(ata, amat.T @ y)
    return (0.0 if zb is None else float(sol[-1])), float(np.sqrt(np.mean((amat @ sol - y) ** 2)))


def _fit(lines, z_edge: float, *, cfg: FarFieldConfig) -> tuple[float, float | None, float]:
    """Best shared bend (k, z_bend or None, rms) over a grid of bend starts.

    A bend must earn its two extra numbers: it is kept only when it leaves 20 % less
    residual than a straight far field.
    """
    _, rms0 = _solve(lines, z_edge, None)
    z_far = max(float(z.max()) for z, _ in lines)
    best = (0.0, None, rms0)
    for zb in np.arange(z_edge - 2 * cfg.bend_step_m, z_far - cfg.bend_step_m, cfg.bend_step_m):
        k, rms = _solve(lines, z_edge, float(zb))
        if rms < 0.8 * rms0 and rms < best[2]:
            best = (k, float(zb), rms)
    return best


def far_field(frame, geometry: RoadGeometry, fits: tuple[Fit | None, Fit | None], *, cfg: FarFieldConfig,
              stop_m: float | None = None) -> FarField | None:
    """Fit the road beyond the near field from the far image rows.

    Parameters
    ----------
    frame : BgrFrame or I420Frame (or an (H, W, 3) uint8 BGR / (H, W) gray array)
    geometry : RoadGeometry
    fits : (left, right) bird's-eye fits of the tracked lines (either may be None)
    cfg : FarFieldConfig
    stop_m : float, optional
        Road distance of a vehicle ahead: rows beyond it show the car, not the road.

    Returns
    -------
    FarField or None (no far paint found, or the points fit no model).
    """
    if all(f is None for f in fits):
        return None
    ys, dist, bev_y = _far_rows(geometry, cfg.max_distance_m)
    if len(ys) < 3:
        return None
    plane = gray_plane(frame)
    lines = [_follow(plane, geometry, f, ys, dist, bev_y, cfg=cfg, stop_m=stop_m) for f in fits if f is not None]
    lines = [(z, e) for z, e in lines if len(z) >= 3]
    n = sum(len(z) for z, _ in lines)
    if n < cfg.min_points:
        return None
    z_edge = geometry.near_distance_m + (geometry.bev_size[1] - 1) * geometry.m_per_px
    k, zb, rms = _fit(lines, z_edge, cfg=cfg)
    if rms > cfg.max_rms_m:
        return None
    z_max = max(float(z.max()) for z, _ in lines)
    if zb is None or abs(0.5 * k * (z_max - zb) ** 2) < cfg.min_deviation_m:
        return FarField(curvature_per_m=0.0, bend_m=None, n_points=n, rms_m=rms)
    return FarField(curvature_per_m=k, bend_m=zb, n_points=n, rms_m=rms)


__all__ = ["FarField", "far_field"]
