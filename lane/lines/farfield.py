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
import math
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


def _window_halves(geometry: RoadGeometry, x_tan: np.ndarray, bev_y: np.ndarray, cfg: FarFieldConfig):
    """Image px per bird's-eye px across the road at each (line, row), and the search half-widths."""
    hm = geometry.image_from_bev
    den0 = hm[2, 0] * x_tan + hm[2, 1] * bev_y + hm[2, 2]
    u_tan = (hm[0, 0] * x_tan + hm[0, 1] * bev_y + hm[0, 2]) / den0
    u_next = (hm[0, 0] * (x_tan + 1) + hm[0, 1] * bev_y + hm[0, 2]) / (den0 + hm[2, 0])
    du_dx = np.abs(u_next - u_tan)
    return du_dx, np.maximum(3, np.round(cfg.search_m / geometry.m_per_px * du_dx)).astype(int)


def _predict(last: list[list[tuple[float, float]]], z: np.ndarray) -> np.ndarray:
    """Deviation (lines, rows) expected at distances ``z``: the last two paint centres of each
    line extrapolated (one: held; none: the tangent)."""
    # one (lines, 3) array of (base, slope, z_last): a single conversion a block
    par = np.array([(p[-1][1] if p else 0.0,
                     (p[-1][1] - p[-2][1]) / max(p[-1][0] - p[-2][0], 1e-3) if len(p) >= 2 else 0.0,
                     p[-1][0] if p else 0.0) for p in last])
    return par[:, :1] + par[:, 1:2] * (z[None, :] - par[:, 2:])


_TAPS = np.arange(-1, 2)


def _block_centres(pixels, w: int, row_starts, u, width: int, min_contrast: float):
    """Paint in windows of ``width`` px centred on ``u`` (lines, m) in the image rows that
    start at ``row_starts`` (m) of the flat plane ``pixels`` (``w`` px a row):
    (ok mask, sub-px column of the paint centre) per (line, row)."""
    half = width // 2
    cols = np.rint(u).astype(np.intp) - half           # each window's first column
    # a window off the frame is never ok: its start is clipped, whatever it then holds
    # (np.minimum / np.maximum: np.clip costs ~10 us a call on arrays this small)
    first = np.minimum(np.maximum(cols, 0), max(0, w - width))
    inside = first == cols if w >= width else np.zeros(cols.shape, bool)
    seg = pixels[(first + row_starts[None, :])[..., None] + np.arange(min(width, w))].astype(np.float32)
    flat = seg.reshape(-1, seg.shape[-1])
    road = np.partition(flat, half, axis=1)[:, half, None]     # the median, cheaply
    k = np.argmax(flat, axis=1)
    # centroid of 3 px around the peak, above the road level
    taps = np.minimum(np.maximum(k[:, None] + _TAPS, 0), flat.shape[1] - 1)
    wts = flat[np.arange(len(flat))[:, None], taps] - road
    np.maximum(wts, 0.0, out=wts)
    ok = inside.reshape(-1) & (wts[:, 1] >= min_contrast)
    centre = cols.reshape(-1) + (taps * wts).sum(axis=1) / np.maximum(wts.sum(axis=1), 1e-6)
    return ok.reshape(u.shape), centre.reshape(u.shape)


def _follow(plane, geometry: RoadGeometry, fits: list[Fit], ys, dist, bev_y, *, cfg: FarFieldConfig,
            stop_m: float | None):
    """Paint centres of each line in the far rows: a (distance_m, deviation_m) pair of arrays a line.

    Rows are searched in blocks of ``_BLOCK_ROWS``, all lines at once (one vectorised
    gather a block); each block's windows are centred on the deviation extrapolated from
    the last two paint centres found on that line.
    """
    s = geometry.m_per_px
    hm = geometry.image_from_bev
    if stop_m is not None:
        keep = dist < stop_m - 1.0
        ys, dist, bev_y = ys[keep], dist[keep], bev_y[keep]
    x_tan = np.array([[c] for _a, _b, c in fits]) + np.array([[b] for _a, b, _c in fits]) * bev_y[None, :]
    du_dx, half = _window_halves(geometry, x_tan, bev_y[None, :], cfg)
    m_per_u = s / np.maximum(du_dx, 1e-6)                 # metres across per image px
    w = plane.shape[1]
    pixels = np.ascontiguousarray(plane).reshape(-1)
    row_starts = np.minimum(np.maximum(ys.astype(np.intp), 0), plane.shape[0] - 1) * w
    # u = (h00 x + h01 y + h02) / (h20 x + h21 y + h22): the parts fixed by the row, once
    num_y, den_y = hm[0, 1] * bev_y + hm[0, 2], hm[2, 1] * bev_y + hm[2, 2]
    h00, h20 = float(hm[0, 0]), float(hm[2, 0])
    last: list[list[tuple[float, float]]] = [[] for _ in fits]     # the last two paint centres a line
    oks, devs = [], []
    starts = range(0, len(ys), _BLOCK_ROWS)
    # one scale per block (its rows are close): the widest window of its rows, all blocks at once
    widths = (2 * np.maximum.reduceat(half.max(axis=0), starts) + 1).tolist() if len(ys) else []
    for start, width in zip(starts, widths):
        sl = slice(start, start + _BLOCK_ROWS)
        z = dist[sl]
        e_pred = _predict(last, z)
        xb = x_tan[:, sl] + e_pred / s
        u = (h00 * xb + num_y[sl]) / (h20 * xb + den_y[sl])
        ok, uc = _block_centres(pixels, w, row_starts[sl], u, width, cfg.min_contrast)
        e = e_pred + (uc - u) * m_per_u[:, sl]
        oks.append(ok)
        devs.append(e)
        # a few values a block: plain lists cost less than a numpy call per line
        z_list = z.tolist()
        for j, (ok_j, e_j) in enumerate(zip(ok.tolist(), e.tolist())):
            new = [i for i, hit in enumerate(ok_j) if hit][-2:]
            last[j] = (last[j] + [(z_list[i], e_j[i]) for i in new])[-2:]
    if not oks:
        return [(np.empty(0), np.empty(0)) for _ in fits]
    ok, e = np.concatenate(oks, axis=1), np.concatenate(devs, axis=1)
    return [(dist[ok[j]], e[j][ok[j]]) for j in range(len(fits))]


def _fit(lines, z_edge: float, *, cfg: FarFieldConfig) -> tuple[float, float | None, float]:
    """Best shared bend (k, z_bend or None, rms) over a grid of bend starts.

    Least squares of the model, for every bend start at once: the straight part (``e0``,
    ``e1`` per line) is solved first and each candidate bend column is fitted to what it
    leaves (the same answer as the joint fit, by the Schur complement). A bend must earn
    its two extra numbers: it is kept only when it leaves 20 % less residual than a
    straight far field.
    """
    z = np.concatenate([zl for zl, _ in lines])
    y = np.concatenate([el for _, el in lines])
    line = np.repeat(np.arange(len(lines)), [len(zl) for zl, _ in lines])
    a0 = np.zeros((len(z), 2 * len(lines)))
    a0[np.arange(len(z)), 2 * line] = 1.0
    a0[np.arange(len(z)), 2 * line + 1] = z - z_edge
    z_far = max(float(zl.max()) for zl, _ in lines)
    starts = np.arange(z_edge - 2 * cfg.bend_step_m, z_far - cfg.bend_step_m, cfg.bend_step_m)
    # the data and one bend column a start, each with what the straight part explains removed
    cols = np.column_stack([y, 0.5 * np.maximum(z[:, None] - starts[None, :], 0.0) ** 2])
    gram = a0.T @ a0
    gram.flat[::gram.shape[0] + 1] += 1e-9
    rest = cols - a0 @ np.linalg.solve(gram, a0.T @ cols)
    r0, q_rest = rest[:, 0], rest[:, 1:]
    rss0 = float(r0 @ r0)
    qq = np.einsum("ij,ij->j", q_rest, q_rest)
    qr = q_rest.T @ r0
    k = np.where(qq > 1e-12, qr / np.maximum(qq, 1e-12), 0.0)
    rms = np.sqrt(np.maximum(rss0 - k * qr, 0.0) / len(z))
    rms0 = math.sqrt(rss0 / len(z))
    if len(starts) == 0:
        return 0.0, None, rms0
    # starts before every point give the same model (the difference is linear in z): the
    # latest of such ties, the bend as near to the paint as the data allow
    best = int(np.flatnonzero(rms <= rms.min() * (1 + 1e-9) + 1e-12)[-1])
    if rms[best] < 0.8 * rms0:
        return float(k[best]), float(starts[best]), float(rms[best])
    return 0.0, None, rms0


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
    lines = _follow(plane, geometry, [f for f in fits if f is not None], ys, dist, bev_y, cfg=cfg, stop_m=stop_m)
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
