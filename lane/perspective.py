"""Road geometry: the bird's-eye transform, found from the video itself.

The camera is modelled as a pinhole with square pixels, principal point at the frame
centre and an assumed focal length (``GeometryConfig.focal_frac`` of the width). The road's
vanishing point (VP) then fixes the camera's pitch and yaw relative to the road, which
gives a homography from the road plane to the image up to one unknown: the camera height.
That scale is fixed by assuming the ego lane at the lowest road row is
``GeometryConfig.lane_width_m`` wide (measured from the lane-line segments, or a default
fraction of the frame width), so the bird's-eye view is metric and isotropic
(``m_per_px`` across and along the road) and straight road lines are parallel in it.

Bird's-eye (bev) frame: x to the right, y down, bottom row = nearest visible road
(the row ``bottom_y`` of the image, above any hood), centre column = the camera's line
along the road. See ``lane/result.py`` for the other frames and the signs.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .config import GeometryConfig, ThresholdConfig
from .threshold import as_mask, lane_mask, thin_cues
from .yuv import I420Frame, gray_from_luma

# VP estimation and hood detection run on a copy of this width: the Hough and edge
# parameters are then in stable units, and the cost does not grow with the frame.
_WORK_WIDTH_PX = 640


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


def _apply_h(hom: np.ndarray, pts: np.ndarray) -> np.ndarray:
    pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    ph = np.column_stack([pts, np.ones(len(pts))]) @ hom.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return ph[:, :2] / ph[:, 2:3]


def lane_width_px_for_height(vp, image_size, bottom_y: float, camera_height_m: float, *, cfg: GeometryConfig) -> float:
    """Image px a ``cfg.lane_width_m`` lane spans at row ``bottom_y`` for a camera this high."""
    w, _ = image_size
    g = _image_from_ground(vp, image_size, cfg.focal_frac * w, camera_height_m)
    z = float(_apply_h(np.linalg.inv(g), [[w / 2.0, bottom_y]])[0, 1])
    ends = _apply_h(g, [[-cfg.lane_width_m / 2, z], [cfg.lane_width_m / 2, z]])
    return float(abs(ends[1, 0] - ends[0, 0]))


def _plausible_width(width_px, vp, image_size, bottom_y, *, cfg: GeometryConfig) -> bool:
    """True when a lane this wide implies a camera height in ``cfg.camera_height_range_m``."""
    lo, hi = cfg.camera_height_range_m
    # Width in px is inversely proportional to camera height.
    w_at_lo = lane_width_px_for_height(vp, image_size, bottom_y, lo, cfg=cfg)
    w_at_hi = lane_width_px_for_height(vp, image_size, bottom_y, hi, cfg=cfg)
    return w_at_hi <= width_px <= w_at_lo


def build_geometry(
    image_size: tuple[int, int],
    vanishing_point: tuple[float, float],
    *,
    cfg: GeometryConfig,
    bottom_y: float,
    lane_width_px: float | None = None,
    source: str = "auto",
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
    if lane_width_px is None or not lane_width_px > 0:
        camera_height_m = cfg.default_camera_height_m
        lane_width_px = lane_width_px_for_height(vp, image_size, bottom_y, camera_height_m, cfg=cfg)
    else:
        ends = _apply_h(np.linalg.inv(g_unit), [[cx - lane_width_px / 2, bottom_y], [cx + lane_width_px / 2, bottom_y]])
        width_units = float(np.hypot(*(ends[1] - ends[0])))
        camera_height_m = cfg.lane_width_m / max(width_units, 1e-9)
    image_from_ground = _image_from_ground(vp, image_size, focal_px, camera_height_m)
    ground_from_image = np.linalg.inv(image_from_ground)
    near_z_m = float(_apply_h(ground_from_image, [[cx, bottom_y]])[0, 1])

    s = cfg.bev_m_per_px
    half_w_m = cfg.bev_half_width_lanes * cfg.lane_width_m
    bev_w = max(8, round(2 * half_w_m / s))
    bev_h = max(8, round(cfg.bev_length_m / s))
    ground_from_bev = np.array(
        [[s, 0.0, -bev_w / 2.0 * s], [0.0, -s, near_z_m + (bev_h - 1) * s], [0.0, 0.0, 1.0]]
    )
    image_from_bev = image_from_ground @ ground_from_bev
    image_from_bev /= image_from_bev[2, 2]
    bev_from_image = np.linalg.inv(image_from_bev)
    camera_x_px = float(_apply_h(bev_from_image, [[cx, bottom_y]])[0, 0])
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
    )


def default_geometry(image_size: tuple[int, int], *, cfg: GeometryConfig) -> RoadGeometry:
    """Return the geometry from the configured default fractions (source="default").

    Works for any size >= 1 px: a degenerate frame still gets a valid (if useless) view.
    """
    w, h = max(int(image_size[0]), 1), max(int(image_size[1]), 1)
    fx, fy = cfg.default_vanishing_point_frac
    # max(): a 1-px-high frame still has its "road" row below the VP
    return build_geometry((w, h), (fx * w, fy * h), cfg=cfg, bottom_y=max(h - 0.5, (fy + 0.05) * h), source="default")


def _config_geometry(image_size, *, cfg: GeometryConfig) -> RoadGeometry:
    w, h = image_size
    fx, fy = cfg.override_vanishing_point_frac
    bottom = cfg.override_bottom_frac * h if cfg.override_bottom_frac > 0 else h - 0.5
    width = cfg.override_lane_width_frac * w if cfg.override_lane_width_frac > 0 else None
    return build_geometry((w, h), (fx * w, fy * h), cfg=cfg, bottom_y=bottom, lane_width_px=width, source="config")


# --------------------------------------------------------------------------------------
# Estimating it from one frame


def _segments(gray: np.ndarray, *, cfg: GeometryConfig, bottom_y: float, edge_scale: float = 1.0) -> np.ndarray:
    """Return road-like line segments (N, 4) float64 [x0, y0, x1, y1], work px."""
    h, w = gray.shape
    top = int(cfg.vp_search_top_frac * h)
    bottom = int(min(h, bottom_y))
    if bottom - top < 8:
        return np.zeros((0, 4))
    roi = cv2.GaussianBlur(gray[top:bottom], (5, 5), 0)
    med = float(np.median(roi))
    # Canny thresholds follow the frame's own level (dark and bright footage alike).
    edges = cv2.Canny(roi, max(10.0, edge_scale * cfg.vp_canny_low * med), max(20.0, edge_scale * cfg.vp_canny_high * med))
    min_len = max(4, int(cfg.vp_min_segment_frac * w))
    found = cv2.HoughLinesP(edges, 1, np.pi / 180, threshold=max(8, min_len // 2), minLineLength=min_len,
                            maxLineGap=max(2, int(cfg.vp_max_gap_frac * w)))
    if found is None:  # OpenCV hands back None, not an empty array
        return np.zeros((0, 4))
    seg = found.reshape(-1, 4).astype(np.float64)
    seg[:, [1, 3]] += top
    ang = np.degrees(np.arctan2(np.abs(seg[:, 3] - seg[:, 1]), np.abs(seg[:, 2] - seg[:, 0])))
    keep = (ang >= cfg.vp_min_angle_deg) & (ang <= cfg.vp_max_angle_deg)
    return seg[keep]


def _vote_vanishing_point(seg: np.ndarray, size: tuple[int, int], *, cfg: GeometryConfig):
    """Vote for the VP over a grid of candidates; return ((x, y), support_px) or (None, 0)."""
    w, h = size
    if len(seg) < 2:
        return None, 0.0
    p0, p1 = seg[:, :2], seg[:, 2:]
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    normal = np.column_stack([-d[:, 1], d[:, 0]]) / length[:, None]
    offs = -(normal * p0).sum(axis=1)
    mid_y = 0.5 * (p0[:, 1] + p1[:, 1])
    # Dash-cams look ahead: the road's VP is near the middle, never in a corner.
    gx = np.linspace(0.3 * w, 0.7 * w, 41)
    gy = np.linspace(0.25 * h, 0.7 * h, 46)
    cx, cy = np.meshgrid(gx, gy)
    cand = np.column_stack([cx.ravel(), cy.ravel()])
    dist = np.abs(cand @ normal.T + offs)                     # (n_cand, n_seg)
    tol = cfg.vp_tolerance_frac * w
    below = mid_y[None, :] > cand[:, 1:2]                     # road lines lie below their VP
    # Left-of-VP and right-of-VP support counted apart: a pair of converging lines beats
    # one long line through many candidates.
    left = (0.5 * (p0[:, 0] + p1[:, 0]))[None, :] < cand[:, 0:1]
    # Road lines fill the region below their VP; clutter (trees, cars) sits just under a
    # wrong, high candidate. Weight each segment by its relative depth below the candidate.
    depth = np.clip((mid_y[None, :] - cand[:, 1:2]) / np.maximum(h - cand[:, 1:2], 1.0), 0.0, 1.0)
    vote = np.where((dist < tol) & below, length[None, :] * depth, 0.0)
    sup_l = (vote * left).sum(axis=1)
    sup_r = (vote * ~left).sum(axis=1)
    score = np.sqrt(sup_l * sup_r) + 0.25 * (sup_l + sup_r)
    best = int(np.argmax(score))
    # A VP needs converging lines from both sides; one long line is met by every point on it.
    if min(sup_l[best], sup_r[best]) < cfg.vp_min_side_frac * w:
        return None, 0.0
    inl = (dist[best] < 2 * tol) & below[best]
    # Noise and clutter give many segments but few through any one point.
    if inl.sum() < 2 or length[inl].sum() < cfg.vp_min_inlier_frac * length.sum():
        return None, 0.0
    # Least-squares intersection of the inlier lines, weighted by length.
    nrm, off, wt = normal[inl], offs[inl], length[inl]
    a = (nrm * wt[:, None]).T @ nrm
    b = -(nrm * wt[:, None]).T @ off
    if abs(np.linalg.det(a)) < 1e-6 * (wt.sum() ** 2):
        return tuple(cand[best]), float(score[best])
    vp = np.linalg.solve(a, b)
    if np.hypot(*(vp - cand[best])) > 4 * tol:   # ill-conditioned refit: keep the grid vote
        vp = cand[best]
    return (float(vp[0]), float(vp[1])), float(min(sup_l[best], sup_r[best]) + 0.25 * (sup_l[best] + sup_r[best]))


def _lane_width_from_segments(seg: np.ndarray, vp, bottom_y: float, size, *, cfg: GeometryConfig) -> float | None:
    """Ego lane width (px) at ``bottom_y`` from segments through the VP, or None."""
    w, _ = size
    if len(seg) == 0:
        return None
    p0, p1 = seg[:, :2], seg[:, 2:]
    d = p1 - p0
    length = np.hypot(d[:, 0], d[:, 1])
    normal = np.column_stack([-d[:, 1], d[:, 0]]) / length[:, None]
    offs = -(normal * p0).sum(axis=1)
    through = np.abs(normal @ np.asarray(vp) + offs) < 2 * cfg.vp_tolerance_frac * w
    if through.sum() < 2:
        return None
    # x where each line through the VP crosses the bottom row
    mid = 0.5 * (p0 + p1)
    t = (bottom_y - vp[1]) / np.maximum(mid[:, 1] - vp[1], 1e-6)
    xb = vp[0] + t * (mid[:, 0] - vp[0])
    cx = w / 2.0
    bins = np.linspace(-1.0 * w, 2.0 * w, 151)  # 0.02 w bins, lines may leave the frame sides
    hist, _ = np.histogram(xb[through], bins=bins, weights=length[through])
    hist = np.convolve(hist, [0.5, 1.0, 0.5], mode="same")
    centres = 0.5 * (bins[1:] + bins[:-1])

    def nearest(side_mask):
        hs = np.where(side_mask, hist, 0.0)
        if hs.max() <= 0:
            return None
        strong = np.nonzero(hs >= 0.4 * hs.max())[0]
        i = strong[np.argmin(np.abs(centres[strong] - cx))]
        return float(centres[i])

    xl = nearest((centres < cx - 0.1 * w) & (centres > cx - 1.0 * w))
    xr = nearest((centres > cx + 0.1 * w) & (centres < cx + 1.0 * w))
    if xl is None or xr is None:
        return None
    width = xr - xl
    if not 0.3 * w <= width <= 1.6 * w:
        return None
    return width


def detect_hood_top(gray: np.ndarray, *, cfg: GeometryConfig) -> float | None:
    """Return the image row (work px) where a hood starts, or None when there is none.

    The hood edge is a strong horizontal edge lit across the whole middle of the bottom
    band (a median over columns: a lane marking lights only a few of them).
    """
    h, w = gray.shape
    band = max(4, int(cfg.hood_search_frac * h))
    sub = cv2.GaussianBlur(gray[h - band:], (5, 5), 0).astype(np.float32)
    x0, x1 = int(0.3 * w), int(0.7 * w)
    dy = np.abs(cv2.Sobel(sub, cv2.CV_32F, 0, 1, ksize=3))[:, x0:x1]
    row_edge = np.median(dy, axis=1)
    row_edge[:2] = 0   # Sobel rows at the band border see the cut, not the scene
    row_edge[-2:] = 0
    r = int(np.argmax(row_edge))
    if row_edge[r] < cfg.hood_min_edge or r >= band - 3:
        return None
    return float(h - band + r)


def _estimate_auto(frame_bgr: np.ndarray, *, cfg: GeometryConfig):
    """Return (vp, bottom_y, lane_width_px) in frame px, or None when not found."""
    h, w = frame_bgr.shape[:2]
    if w < 32 or h < 32 or w < 0.8 * h:   # tiny or portrait: no road estimate from this
        return None
    scale = _WORK_WIDTH_PX / w
    small = cv2.resize(frame_bgr, (_WORK_WIDTH_PX, max(8, round(h * scale))), interpolation=cv2.INTER_AREA)
    gray = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY) if small.ndim == 3 else small
    sh, sw = gray.shape
    if float(gray.std()) < 3.0:   # flat frame: nothing to see
        return None
    if cfg.override_bottom_frac > 0:
        bottom = cfg.override_bottom_frac * sh
    else:
        hood = detect_hood_top(gray, cfg=cfg)
        bottom = (hood - 0.01 * sh) if hood is not None else sh - 0.5
    # Low-contrast frames (concrete, haze) give too few edges at the normal thresholds:
    # one retry with lower ones before giving up.
    for edge_scale in (1.0, cfg.vp_retry_edge_scale):
        seg = _segments(gray, cfg=cfg, bottom_y=bottom, edge_scale=edge_scale)
        vp, support = _vote_vanishing_point(seg, (sw, sh), cfg=cfg)
        if vp is not None and support >= cfg.vp_min_support_frac * sw and vp[1] < bottom - 0.1 * sh:
            break
    else:
        return None
    width = _lane_width_from_segments(seg, vp, bottom, (sw, sh), cfg=cfg)
    sx, sy = w / sw, h / sh
    return (vp[0] * sx, vp[1] * sy), bottom * sy, (width * sx if width is not None else None)


def _lane_width_from_markings(
    frame_bgr: np.ndarray, geometry: RoadGeometry, *, cfg: GeometryConfig, tcfg: ThresholdConfig
) -> float | None:
    """Rescale ``geometry.lane_width_px`` so the two ego marking peaks are one lane apart.

    The marking mask of the bird's-eye view is summed over its lower 60 % per column; the
    strongest peak each side of the camera (favouring one half lane out) gives the lane
    width in metres under the current scale. Returns the corrected image-px width, or None.
    """
    bw, bh = geometry.bev_size
    s = geometry.m_per_px
    valid = cv2.erode(mask_bev_valid(geometry).astype(np.uint8), np.ones((1, 9), np.uint8)) * np.uint8(255)
    bev = warp_to_bev(frame_bgr, geometry)
    k = max(1, round(0.3 / s))

    def column_hist(mask):
        hist = (mask[int(0.4 * bh):] > 0).sum(axis=0).astype(np.float64)
        return np.convolve(hist, np.ones(k), mode="same")

    hists = [column_hist(lane_mask(bev, cfg=tcfg, m_per_px=s, valid=valid))]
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
                    hists.append(column_hist(sparse_cues_bev(frame_bgr, geometry, cfg=tcfg, valid=valid)))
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


def _refined_width(frame_bgr, vp, bottom: float, width: float | None, size, *, cfg: GeometryConfig,
                   tcfg: ThresholdConfig) -> float | None:
    """The lane width (image px at ``bottom``) after two marking-peak passes (the view
    changes with the scale); ``width`` is the segment-based first guess, None if none."""
    try:
        if width is not None and not _plausible_width(width, vp, size, bottom, cfg=cfg):
            width = None
        for _ in range(2):
            g = build_geometry(size, vp, cfg=cfg, bottom_y=bottom, lane_width_px=width, source="auto")
            better = _lane_width_from_markings(frame_bgr, g, cfg=cfg, tcfg=tcfg) if frame_bgr.ndim == 3 else None
            if better is None or not _plausible_width(better, vp, size, bottom, cfg=cfg):
                break
            width = better
    except ValueError:
        pass
    return width


def estimate_geometry(
    frame_bgr: np.ndarray,
    *,
    cfg: GeometryConfig,
    previous: RoadGeometry | None = None,
    threshold_cfg: ThresholdConfig | None = None,
) -> RoadGeometry:
    """Estimate the road geometry from one frame, optionally blended with ``previous``.

    The VP is voted from line segments; the lane width at the bottom row (the metre
    scale) comes from the two ego marking peaks in the bird's-eye view, else from the
    segments, else from a camera ``cfg.default_camera_height_m`` high.

    Parameters
    ----------
    frame_bgr : ndarray (H, W, 3) uint8, BGR (gray (H, W) / (H, W, 1) and BGRA accepted)
    cfg : GeometryConfig
    previous : RoadGeometry, optional
        Earlier estimate for the same video; the new one is blended into it
        (``cfg.vp_blend``) and it is kept when this frame gives no estimate.
    threshold_cfg : ThresholdConfig, optional
        Marking mask settings for the lane-width measurement (defaults when omitted).

    Returns
    -------
    RoadGeometry
        source "config" when the config overrides the VP, "auto" when estimated (now or
        before), "default" when nothing could be estimated. Never raises for bad frames.
    """
    h, w = frame_bgr.shape[:2]
    size = (max(int(w), 1), max(int(h), 1))
    if frame_bgr.ndim == 3 and frame_bgr.shape[2] in (1, 4) and frame_bgr.size:
        # gray (H, W, 1) and BGRA are accepted like the pipeline accepts them
        code = cv2.COLOR_GRAY2BGR if frame_bgr.shape[2] == 1 else cv2.COLOR_BGRA2BGR
        frame_bgr = cv2.cvtColor(np.ascontiguousarray(frame_bgr), code)
    elif frame_bgr.ndim == 2 and frame_bgr.size:
        frame_bgr = cv2.cvtColor(np.ascontiguousarray(frame_bgr), cv2.COLOR_GRAY2BGR)
    if previous is not None and tuple(previous.image_size) != size:
        previous = None
    if len(cfg.override_vanishing_point_frac) == 2:
        if previous is not None and previous.source == "config":
            return previous
        return _config_geometry(size, cfg=cfg)
    try:
        found = _estimate_auto(frame_bgr, cfg=cfg) if frame_bgr.size else None
    except cv2.error:  # OpenCV rejects odd inputs (e.g. 1-px images): treat as no estimate
        found = None
    if found is None:
        return previous if previous is not None else default_geometry(size, cfg=cfg)
    vp, bottom, width = found
    # The segment-based width is a first guess; the marking pixels in the bird's-eye view
    # (two refinement passes: the view changes with the scale) decide.
    tcfg = threshold_cfg or ThresholdConfig()
    if cfg.override_lane_width_frac > 0:
        width = cfg.override_lane_width_frac * size[0]   # the scale is given: nothing to measure
    else:
        width = _refined_width(frame_bgr, vp, bottom, width, size, cfg=cfg, tcfg=tcfg)
    if previous is not None and previous.source == "auto":
        a = cfg.vp_blend
        pvx, pvy = previous.vanishing_point
        if math.hypot(vp[0] - pvx, vp[1] - pvy) > cfg.vp_jump_frac * size[0]:
            return previous   # a single frame's VP far from the settled one is clutter, not a new pitch
        vp = (pvx + a * (vp[0] - pvx), pvy + a * (vp[1] - pvy))
        bottom = previous.bottom_y + a * (bottom - previous.bottom_y)
        width = previous.lane_width_px if width is None else previous.lane_width_px + a * (width - previous.lane_width_px)
    try:
        return build_geometry(size, vp, cfg=cfg, bottom_y=bottom, lane_width_px=width, source="auto")
    except (ValueError, np.linalg.LinAlgError):
        return previous if previous is not None else default_geometry(size, cfg=cfg)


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
def _bev_chroma_maps(geometry: RoadGeometry):
    """Remap tables into half-size chroma planes (each chroma sample centred on its 2x2
    luma block, as OpenCV's I420 conversion treats it), at the full bird's-eye size."""
    map_x, map_y = _bev_float_maps(geometry)
    far = map_x < 0
    cx, cy = 0.5 * map_x - 0.25, 0.5 * map_y - 0.25
    cx[far] = -1.0
    cy[far] = -1.0
    return cv2.convertMaps(cx, cy, cv2.CV_16SC2)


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
    m1, m2, _ = _bev_maps(geometry)
    return cv2.remap(image, m1, m2, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def warp_chroma_to_bev(plane: np.ndarray, geometry: RoadGeometry) -> np.ndarray:
    """Warp a half-size (chroma) plane of an I420 frame into the full-size bird's-eye view.

    Nearest-neighbour: chroma is at half resolution already, so bilinear sampling adds no
    detail, and nearest costs half as much (0.08 vs 0.18 ms at 720p). On the three shared
    videos every frame keeps its status; offsets move by 0.8 mm (median).
    """
    c1, c2 = _bev_chroma_maps(geometry)
    return cv2.remap(plane, c1, c2, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def gray_rows(frame, top: int) -> np.ndarray:
    """Gray rows ``top:`` of a BGR/gray array or an ``I420Frame`` (no full conversion)."""
    if isinstance(frame, I420Frame):
        return gray_from_luma(frame.y[top:])
    region = frame[top:]
    return cv2.cvtColor(region, cv2.COLOR_BGR2GRAY) if region.ndim == 3 else region


@functools.lru_cache(maxsize=16)
def _cue_bands(geometry: RoadGeometry, max_ratio: float = 1.5) -> tuple[tuple[int, int, int, int, float], ...]:
    """Image regions of the bird's-eye view's road, each with one scale.

    Returns ((y0, y1, x0, x1, px_per_bev_px), ...): image rows [y0, y1) and columns
    [x0, x1) that the view sees, banded so that the image px per bird's-eye px (across
    the road) changes by at most ``max_ratio`` within a band.
    """
    bw, bh = geometry.bev_size
    rows = np.arange(bh - 1, -1, -1, dtype=np.float64)     # nearest road first
    left = _apply_h(geometry.image_from_bev, np.column_stack([np.zeros_like(rows), rows]))
    right = _apply_h(geometry.image_from_bev, np.column_stack([np.full_like(rows, bw - 1.0), rows]))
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
    frame : ndarray (H, W, 3) uint8 BGR (or (H, W) gray) or I420Frame; same size as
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
    gray = gray_rows(frame, top)
    s = geometry.m_per_px
    for y0, y1, x0, x1, foot in bands:
        band_dots, band_joints = thin_cues(gray[y0 - top:y1 - top, x0:x1], cfg=cfg, px_per_m=foot / s)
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


def bev_to_image_points(pts_bev: np.ndarray, geometry: RoadGeometry) -> np.ndarray:
    """Map bird's-eye px (N, 2) [x, y] to image px (N, 2) float64."""
    return _apply_h(geometry.image_from_bev, pts_bev)


def image_to_bev_points(pts_image: np.ndarray, geometry: RoadGeometry) -> np.ndarray:
    """Map image px (N, 2) [x, y] to bird's-eye px (N, 2) float64."""
    return _apply_h(geometry.bev_from_image, pts_image)


def vanishing_point_from_lines(left_fit, right_fit, geometry: RoadGeometry) -> tuple[float, float] | None:
    """Intersect the near-field tangents of two bird's-eye line fits in the image.

    Lane lines are parallel on the road, so their tangents at the car meet on the horizon
    (at the VP of the car's current heading). Returns image px (x, y), or None when the
    tangents are near-parallel in the image or meet outside the frame's middle band.
    """
    _bw, bh = geometry.bev_size
    y0, y1 = bh - 1.0, 0.5 * bh
    ends = []
    for a, b, c in (left_fit, right_fit):
        x0 = (a * y0 + b) * y0 + c
        slope = 2 * a * y0 + b
        ends += [[x0, y0], [x0 + slope * (y1 - y0), y1]]
    pts = _apply_h(geometry.image_from_bev, ends)
    if not np.isfinite(pts).all():
        return None
    # homogeneous lines through each pair of image points, then their intersection
    # (cross products written out: np.cross costs ~20 us a call on 3-vectors)
    (px, py), (qx, qy), (rx, ry), (sx, sy) = pts.tolist()
    l1 = (py - qy, qx - px, px * qy - qx * py)
    l2 = (ry - sy, sx - rx, rx * sy - sx * ry)
    x = (l1[1] * l2[2] - l1[2] * l2[1], l1[2] * l2[0] - l1[0] * l2[2], l1[0] * l2[1] - l1[1] * l2[0])
    if abs(x[2]) < 1e-9:
        return None
    vx, vy = x[0] / x[2], x[1] / x[2]
    w, h = geometry.image_size
    if not (0.2 * w < vx < 0.8 * w and 0.2 * h < vy < min(0.8 * h, geometry.bottom_y - 0.05 * h)):
        return None
    return float(vx), float(vy)


def bev_y_at_distance(distance_m: float, geometry: RoadGeometry) -> float:
    """Bird's-eye row of the road ``distance_m`` ahead of the camera (may be < 0 or > h)."""
    bh = geometry.bev_size[1]
    return (bh - 1) - (distance_m - geometry.near_distance_m) / geometry.m_per_px


def mask_bev_valid(geometry: RoadGeometry) -> np.ndarray:
    """Return (bev_h, bev_w) bool: bird's-eye px that see the frame (not outside it)."""
    return _bev_maps(geometry)[2]


__all__ = [
    "RoadGeometry",
    "bev_to_image_points",
    "bev_y_at_distance",
    "build_geometry",
    "default_geometry",
    "detect_hood_top",
    "estimate_geometry",
    "gray_rows",
    "image_to_bev_points",
    "mask_bev_valid",
    "sparse_cues_bev",
    "vanishing_point_from_lines",
    "warp_chroma_to_bev",
    "warp_to_bev",
]
