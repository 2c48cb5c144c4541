"""Road geometry: the bird's-eye transform of one camera, and the warps that use it.

The camera is modelled as a pinhole with square pixels, principal point at the frame
centre and an assumed focal length (``GeometryConfig.focal_frac`` of the width). The road's
vanishing point (VP) then fixes the camera's pitch and yaw relative to the road, which
gives a homography from the road plane to the image up to one unknown: the camera height.
That scale is fixed by assuming the ego lane at the lowest road row is
``GeometryConfig.lane_width_m`` wide (measured from the lane-line segments, or a default
fraction of the frame width), so the bird's-eye view is metric and isotropic
(``m_per_px`` across and along the road) and straight road lines are parallel in it.
Estimating the VP, the hood and the width from frames is ``lane.geometry.horizon``.

Bird's-eye (bev) frame: x to the right, y down, bottom row = nearest visible road
(the row ``bottom_y`` of the image, above any hood), centre column = the camera's line
along the road. See ``lane/result.py`` for the other frames and the signs.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from ..config import GeometryConfig

_N_DRAW_POINTS = 48  # samples per reported line: smooth at any size, cheap to map


@dataclass(frozen=True, eq=False)
class RoadGeometry:
    """How one camera's image maps to a bird's-eye view of the road plane.

    Attributes
    ----------
    image_size : (int, int)
        (width, height) of the input frames, px.
    bev_size : (int, int)
        (width, height) of the bird's-eye image, px.
    bev_from_image, image_from_bev : ndarray (3, 3) float64
        Homographies mapping image px <-> bird's-eye px.
    m_per_px : float
        Metres per bird's-eye px (the view is built to be isotropic: the same scale
        across and along the road). A first estimate; the tracker refines it.
    camera_x_px : float
        Bird's-eye x of the camera's centre line at the bottom row (lateral position of
        the vehicle).
    vanishing_point : (float, float)
        Image px of the road's vanishing point.
    bottom_y : float
        Lowest image row of visible road (above any hood), px.
    source : str
        "auto" (estimated from frames), "config" (explicit override) or "default".
    """

    image_size: tuple[int, int]
    bev_size: tuple[int, int]
    bev_from_image: np.ndarray
    image_from_bev: np.ndarray
    m_per_px: float
    camera_x_px: float
    vanishing_point: tuple[float, float]
    bottom_y: float
    source: str = "default"
    # Added (defaults keep the agreed constructor): what the scale was derived from.
    lane_width_px: float = 0.0      # ego lane width at image row bottom_y, image px
    near_distance_m: float = 0.0    # road distance of the bev bottom row from the camera
    camera_height_m: float = 0.0    # implied camera height above the road (focal assumed)
    # (lo, hi) camera heights when the scale is the default height's (no lane width was
    # measured, so metres are only known up to height / camera_height_m); () when measured.
    prior_height_range_m: tuple = ()


# --------------------------------------------------------------------------------------
# Building a geometry from a vanishing point


def _camera_rotation(vp_xy: tuple[float, float], image_size: tuple[int, int], focal_px: float):
    """Return road axes (right, down, forward) as unit vectors in camera coordinates.

    Roll is assumed zero: the road's right axis has no vertical image component.
    """
    w, h = image_size
    fwd = np.array([(vp_xy[0] - w / 2.0) / focal_px, (vp_xy[1] - h / 2.0) / focal_px, 1.0])
    fwd /= np.linalg.norm(fwd)
    right = np.array([fwd[2], 0.0, -fwd[0]])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    return right, down, fwd


def _image_from_ground(vp_xy, image_size, focal_px, camera_height_m) -> np.ndarray:
    """Homography (3, 3): road-plane (X_m right, Z_m forward, 1) -> image px."""
    w, h = image_size
    k = np.array([[focal_px, 0.0, w / 2.0], [0.0, focal_px, h / 2.0], [0.0, 0.0, 1.0]])
    right, down, fwd = _camera_rotation(vp_xy, image_size, focal_px)
    return k @ np.column_stack([right, fwd, camera_height_m * down])


def apply_homography(hom: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Map points (N, 2) [x, y] through the 3x3 homography ``hom``; (N, 2) float64."""
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    ph = np.column_stack([pts, np.ones(len(pts))]) @ hom.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return ph[:, :2] / ph[:, 2:3]


def lane_width_px_for_height(vp, image_size, bottom_y: float, camera_height_m: float, *, cfg: GeometryConfig) -> float:
    """Image px a ``cfg.lane_width_m`` lane spans at row ``bottom_y`` for a camera this high."""
    w, _ = image_size
    g = _image_from_ground(vp, image_size, cfg.focal_frac * w, camera_height_m)
    z = float(apply_homography(np.linalg.inv(g), [[w / 2.0, bottom_y]])[0, 1])
    ends = apply_homography(g, [[-cfg.lane_width_m / 2, z], [cfg.lane_width_m / 2, z]])
    return float(abs(ends[1, 0] - ends[0, 0]))


def build_geometry(
    image_size: tuple[int, int],
    vanishing_point: tuple[float, float],
    *,
    cfg: GeometryConfig,
    bottom_y: float,
    lane_width_px: float | None = None,
    source: str = "auto",
    phase_px: float = 0.0,
) -> RoadGeometry:
    """Build the metric bird's-eye geometry for a camera.

    Parameters
    ----------
    image_size : (int, int)
        (width, height) of the frames, px.
    vanishing_point : (float, float)
        Image px of the road's vanishing point; must lie above ``bottom_y``.
    cfg : GeometryConfig
    bottom_y : float
        Lowest road row in the image (above a hood), px.
    lane_width_px : float, optional
        Ego lane width at row ``bottom_y``, image px; fixes the metre scale. Default:
        the width a lane has for a camera ``cfg.default_camera_height_m`` high.
    source : str
        Stored in the result.
    phase_px : float
        Shift of the bird's-eye grid, px to the right (a road point's bird's-eye x grows by
        it): the same view sampled at another sub-pixel phase (``measure_dithered``).

    Returns
    -------
    RoadGeometry

    Raises
    ------
    ValueError
        If the vanishing point is not above ``bottom_y`` (no road plane below it).
    """
    w, h = image_size
    focal_px = cfg.focal_frac * w
    vp = (float(vanishing_point[0]), float(vanishing_point[1]))
    if not bottom_y > vp[1] + 0.02 * h:
        raise ValueError("`vanishing_point` must lie above the lowest road row")
    # Camera height 1 (unit) first; the lane width at the bottom row then gives metres.
    g_unit = _image_from_ground(vp, image_size, focal_px, 1.0)
    cx = w / 2.0
    prior_range: tuple = ()
    if lane_width_px is None or not lane_width_px > 0:
        camera_height_m = cfg.default_camera_height_m
        prior_range = tuple(float(v) for v in cfg.camera_height_range_m)
        lane_width_px = lane_width_px_for_height(vp, image_size, bottom_y, camera_height_m, cfg=cfg)
    else:
        ends = apply_homography(np.linalg.inv(g_unit), [[cx - lane_width_px / 2, bottom_y], [cx + lane_width_px / 2, bottom_y]])
        width_units = float(np.hypot(*(ends[1] - ends[0])))
        camera_height_m = cfg.lane_width_m / max(width_units, 1e-9)
    image_from_ground = _image_from_ground(vp, image_size, focal_px, camera_height_m)
    ground_from_image = np.linalg.inv(image_from_ground)
    near_z_m = float(apply_homography(ground_from_image, [[cx, bottom_y]])[0, 1])

    s = cfg.bev_m_per_px
    half_w_m = cfg.bev_half_width_lanes * cfg.lane_width_m
    bev_w = max(8, round(2 * half_w_m / s))
    bev_h = max(8, round(cfg.bev_length_m / s))
    ground_from_bev = np.array(
        [[s, 0.0, -(bev_w / 2.0 + phase_px) * s], [0.0, -s, near_z_m + (bev_h - 1) * s], [0.0, 0.0, 1.0]]
    )
    image_from_bev = image_from_ground @ ground_from_bev
    image_from_bev /= image_from_bev[2, 2]
    bev_from_image = np.linalg.inv(image_from_bev)
    camera_x_px = float(apply_homography(bev_from_image, [[cx, bottom_y]])[0, 0])
    return RoadGeometry(
        image_size=(int(w), int(h)),
        bev_size=(bev_w, bev_h),
        bev_from_image=bev_from_image,
        image_from_bev=image_from_bev,
        m_per_px=float(s),
        camera_x_px=camera_x_px,
        vanishing_point=vp,
        bottom_y=float(bottom_y),
        source=source,
        lane_width_px=float(lane_width_px),
        near_distance_m=near_z_m,
        camera_height_m=float(camera_height_m),
        prior_height_range_m=prior_range,
    )


def default_geometry(image_size: tuple[int, int], *, cfg: GeometryConfig,
                     bottom_y: float | None = None) -> RoadGeometry:
    """Return the geometry from the configured default fractions (source="default").

    Works for any size >= 1 px: a degenerate frame still gets a valid (if useless) view.
    ``bottom_y`` (a hood's top, image px) is used when it leaves road below the VP.
    """
    w, h = max(int(image_size[0]), 1), max(int(image_size[1]), 1)
    fx, fy = cfg.default_vanishing_point_frac
    # max(): a 1-px-high frame still has its "road" row below the VP
    bottom = max(h - 0.5, (fy + 0.05) * h)
    if bottom_y is not None and bottom_y > (fy + 0.1) * h:
        bottom = float(bottom_y)
    return build_geometry((w, h), (fx * w, fy * h), cfg=cfg, bottom_y=bottom, source="default")


def config_geometry(image_size, *, cfg: GeometryConfig) -> RoadGeometry:
    """Return the geometry the config's ``override_*`` fractions give (source="config")."""
    w, h = image_size
    fx, fy = cfg.override_vanishing_point_frac
    bottom = cfg.override_bottom_frac * h if cfg.override_bottom_frac > 0 else h - 0.5
    width = cfg.override_lane_width_frac * w if cfg.override_lane_width_frac > 0 else None
    return build_geometry((w, h), (fx * w, fy * h), cfg=cfg, bottom_y=bottom, lane_width_px=width, source="config")



# --------------------------------------------------------------------------------------
# Using it


@functools.lru_cache(maxsize=4)
def _bev_float_maps(geometry: RoadGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Image (x, y) seen by each bird's-eye px, float32 (read-only); -1 where the view sees
    nothing. Cached: the luma and chroma tables of one geometry both start from them."""
    bw, bh = geometry.bev_size
    hm = geometry.image_from_bev
    u = np.arange(bw, dtype=np.float64)[None, :]
    v = np.arange(bh, dtype=np.float64)[:, None]
    # Broadcast the homography over the grid: no (N, 3) point arrays to build.
    den = hm[2, 0] * u + hm[2, 1] * v + hm[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        map_x = ((hm[0, 0] * u + hm[0, 1] * v + hm[0, 2]) / den).astype(np.float32)
        map_y = ((hm[1, 0] * u + hm[1, 1] * v + hm[1, 2]) / den).astype(np.float32)
    bad = ~np.isfinite(map_x) | ~np.isfinite(map_y) | (den <= 0)
    map_x[bad] = -1.0
    map_y[bad] = -1.0
    for arr in (map_x, map_y):
        arr.setflags(write=False)
    return map_x, map_y


@functools.lru_cache(maxsize=16)
def _bev_maps(geometry: RoadGeometry):
    """Fixed-point remap tables and the in-frame mask (cached per geometry: it is frozen)."""
    map_x, map_y = _bev_float_maps(geometry)
    w, h = geometry.image_size
    valid = (map_x >= 0) & (map_x <= w - 1) & (map_y >= 0) & (map_y <= h - 1)
    m1, m2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
    return m1, m2, valid


@functools.lru_cache(maxsize=16)
def _bev_nearest_map(geometry: RoadGeometry) -> np.ndarray:
    """``_bev_maps``' tables as the whole-px map of a nearest-neighbour warp (``_nearest_map``)."""
    m1, m2, _ = _bev_maps(geometry)
    return _nearest_map(m1, m2)


@functools.lru_cache(maxsize=16)
def _bev_chroma_map(geometry: RoadGeometry) -> np.ndarray:
    """Nearest-neighbour remap table into half-size chroma planes (each chroma sample
    centred on its 2x2 luma block, as OpenCV's I420 conversion treats it), at the full
    bird's-eye size: whole sample indices (``_nearest_map``)."""
    map_x, map_y = _bev_float_maps(geometry)
    far = map_x < 0
    cx, cy = 0.5 * map_x - 0.25, 0.5 * map_y - 0.25
    cx[far] = -1.0
    cy[far] = -1.0
    return _nearest_map(*cv2.convertMaps(cx, cy, cv2.CV_16SC2))


def _nearest_map(m1: np.ndarray, m2: np.ndarray) -> np.ndarray:
    """The whole-px CV_16SC2 map that ``cv2.remap`` reads for INTER_NEAREST from a
    fixed-point pair (``convertMaps``' integer part ``m1`` and fractional index ``m2``):
    each coordinate one px further where its fraction is half a px or more. remap makes
    it from the pair on every call, row by row; made once here, the same samples at half
    the cost."""
    frac = m2.astype(np.int16)
    half = cv2.INTER_TAB_SIZE // 2
    out = m1.copy()
    out[..., 0] += (frac & (cv2.INTER_TAB_SIZE - 1)) >= half
    out[..., 1] += (frac >> cv2.INTER_BITS) >= half
    out.setflags(write=False)
    return out


def warp_to_bev(image, geometry: RoadGeometry, *, interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Warp an image into the bird's-eye view.

    Parameters
    ----------
    image : ndarray (H, W) or (H, W, C), any dtype OpenCV remaps; same size as the geometry
    geometry : RoadGeometry

    Returns
    -------
    ndarray (bev_h, bev_w[, C]) of the same dtype; outside the frame is 0.
    """
    if interpolation == cv2.INTER_NEAREST:
        return cv2.remap(image, _bev_nearest_map(geometry), None, interpolation, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0)
    m1, m2, _ = _bev_maps(geometry)
    return cv2.remap(image, m1, m2, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def warp_chroma_to_bev(plane: np.ndarray, geometry: RoadGeometry) -> np.ndarray:
    """Warp a half-size (chroma) plane of an I420 frame into the full-size bird's-eye view.

    Nearest-neighbour: chroma is at half resolution already, so bilinear sampling adds no
    detail, and nearest costs half as much (0.08 vs 0.18 ms at 720p). On the three shared
    videos every frame keeps its status; offsets move by 0.8 mm (median).
    """
    return cv2.remap(plane, _bev_chroma_map(geometry), None, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=0)


@functools.lru_cache(maxsize=16)
def _bev_chroma_take(geometry: RoadGeometry, plane_shape: tuple[int, int]) -> tuple[int, int, np.ndarray]:
    """``warp_chroma_to_bev``'s samples of a ``plane_shape`` chroma plane as flat indices
    (``bev_h, bev_w``, read-only) into its rows ``first:last`` followed by one row of zeros (where the
    view sees nothing, the remap's constant border): ``(first, last, indices)``."""
    h, w = plane_shape
    cmap = _bev_chroma_map(geometry)
    xs, ys = cmap[..., 0], cmap[..., 1]
    # read as unsigned, a negative (outside) coordinate is above any plane size (int16 maps)
    inside = (xs.view(np.uint16) < w) & (ys.view(np.uint16) < h)
    first = last = 0
    if inside.any():
        lo, hi, _, _ = cv2.minMaxLoc(np.ascontiguousarray(ys), inside.view(np.uint8))
        first, last = int(lo), int(hi) + 1
    idx = ys.astype(np.intp)
    idx -= first
    idx *= w
    idx += xs
    idx[~inside] = (last - first) * w
    idx.setflags(write=False)
    return first, last, idx


def warp_chroma_rows_to_bev(make: Callable[[slice], np.ndarray], plane_shape: tuple[int, int],
                            geometry: RoadGeometry) -> np.ndarray:
    """``warp_chroma_to_bev`` of a chroma-size plane that ``make(rows)`` makes pixel by pixel
    (rows ``rows`` of it, ``(n, W)`` uint8): made only on the rows the view samples, and
    gathered by index (the same samples: a quarter to a third of a 720p frame's chroma rows
    reach the view, and a fancy-index gather reads them in ~half the time of remap's nearest
    loop).

    Parameters
    ----------
    make : callable ``make(rows: slice) -> ndarray (n, W) uint8``
    plane_shape : (H, W) of the whole chroma plane
    geometry : RoadGeometry

    Returns
    -------
    ndarray (bev_h, bev_w) uint8; outside the frame is 0.
    """
    first, last, idx = _bev_chroma_take(geometry, tuple(plane_shape))
    if last <= first:
        return np.zeros(idx.shape, np.uint8)
    rows = np.empty((last - first + 1, plane_shape[1]), np.uint8)
    rows[:-1] = make(slice(first, last))
    rows[-1] = 0
    return rows.reshape(-1)[idx]     # fancy indexing: a tight gather (np.take copies item by item)


def mask_bev_valid(geometry: RoadGeometry) -> np.ndarray:
    """Return (bev_h, bev_w) bool: bird's-eye px that see the frame (not outside it)."""
    return _bev_maps(geometry)[2]


@functools.lru_cache(maxsize=16)
def image_px_per_bev_px(geometry: RoadGeometry) -> np.ndarray:
    """Frame px per bird's-eye px across the road, per bird's-eye row (float64, bev_h): the
    view's scale in the frame, large near the car, small far ahead (the view is metric, the
    frame is not). Read-only: it is cached per geometry."""
    bw, bh = geometry.bev_size
    rows = np.arange(bh, dtype=np.float64)
    left = apply_homography(geometry.image_from_bev, np.column_stack([np.zeros_like(rows), rows]))
    right = apply_homography(geometry.image_from_bev, np.column_stack([np.full_like(rows, bw - 1.0), rows]))
    foot = np.abs(right[:, 0] - left[:, 0]) / max(bw - 1.0, 1.0)
    foot.setflags(write=False)
    return foot


def image_from_bev_points(pts_bev: np.ndarray, geometry: RoadGeometry) -> np.ndarray:
    """Map bird's-eye px (N, 2) [x, y] to image px (N, 2) float64."""
    return apply_homography(geometry.image_from_bev, pts_bev)


def bev_from_image_points(pts_image: np.ndarray, geometry: RoadGeometry) -> np.ndarray:
    """Map image px (N, 2) [x, y] to bird's-eye px (N, 2) float64."""
    return apply_homography(geometry.bev_from_image, pts_image)


def bev_y_at_distance(distance_m: float, geometry: RoadGeometry) -> float:
    """Bird's-eye row of the road ``distance_m`` ahead of the camera (may be < 0 or > h)."""
    bh = geometry.bev_size[1]
    return (bh - 1) - (distance_m - geometry.near_distance_m) / geometry.m_per_px



@functools.lru_cache(maxsize=16)
def _draw_rows(geometry: RoadGeometry, ahead_m: float) -> np.ndarray:
    """Bird's-eye rows a drawn line samples: from the lowest road row of the frame up to
    ``ahead_m`` ahead (fixed per geometry, so computed once)."""
    w, h = geometry.image_size
    # Down to the frame's last row, or to the hood edge when a hood hides the road there.
    last_row = h - 1.0 if geometry.bottom_y >= h - 0.03 * h else geometry.bottom_y
    y_img_bottom = float(bev_from_image_points(np.array([[w / 2.0, last_row]]), geometry)[0, 1])
    ys = np.linspace(y_img_bottom, bev_y_at_distance(ahead_m, geometry), _N_DRAW_POINTS)
    ys.setflags(write=False)
    return ys


def line_image_xy(fit: tuple[float, float, float], geometry: RoadGeometry, *, ahead_m: float,
                  far_y: float = 0.0) -> np.ndarray:
    """Map a bird's-eye fit to image px, from the lowest road row up to ``ahead_m`` ahead.

    Beyond the bird's-eye row ``far_y`` (default the view's far edge, 0; the farthest row
    the line was measured on, when given) the line goes on along its tangent there.

    Returns
    -------
    ndarray (N, 2) float32, ordered bottom-up (y decreasing); points outside the frame's
    columns are kept (the caller clips), points at or above the horizon are dropped.
    """
    ys = _draw_rows(geometry, ahead_m)
    a, b, c = fit
    xs = (a * ys + b) * ys + c
    # Beyond the view's far edge (y < 0), or the line's own farthest measured row, nothing
    # was measured: continue along the tangent there instead of letting the parabola's bend
    # grow with distance. The slope at the view's far edge, 30 m ahead, is the fit's least
    # certain number when the paint stopped short of it (a dash gap, a car): extrapolated,
    # it moved a line's far end 10-20 px under a JPEG 95 re-save (TuSimple 8260, 1755).
    fy = min(max(float(far_y), 0.0), float(geometry.bev_size[1] - 1))
    far = ys < fy
    xs[far] = (a * fy + b) * fy + c + (2.0 * a * fy + b) * (ys[far] - fy)
    pts = np.column_stack([xs, ys, np.ones_like(ys)]) @ geometry.image_from_bev.T
    ok = pts[:, 2] > 1e-9
    img = pts[ok, :2] / pts[ok, 2:3]
    img = img[np.isfinite(img).all(axis=1) & (img[:, 1] > geometry.vanishing_point[1])]
    return img.astype(np.float32)


__all__ = [
    "RoadGeometry",
    "apply_homography",
    "bev_from_image_points",
    "bev_y_at_distance",
    "build_geometry",
    "config_geometry",
    "default_geometry",
    "image_from_bev_points",
    "lane_width_px_for_height",
    "line_image_xy",
    "mask_bev_valid",
    "warp_chroma_rows_to_bev",
    "warp_chroma_to_bev",
    "warp_to_bev",
]
