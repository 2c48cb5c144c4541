"""The tracker's state model: what the state means, how it moves, how a line measures it.

Pure functions over the state vector ``x`` and its covariance ``P``; the one stateful
object is ``tracker.LaneTracker``.

Model
-----
Each lane line is described in metres in a vehicle frame whose origin is the camera's
centre line at the bottom row of the bird's-eye view (the road point nearest the car):
``X(d) = C + B*d + K/2 * d**2`` with X the lateral position (m, > 0 to the right) and d the
distance ahead (m). A bird's-eye fit ``x_px = a*y**2 + b*y + c`` with scale ``s`` (m/px),
camera column ``cx`` and bottom row ``y0`` gives (y grows towards the car, d = (y0 - y)*s)::

    C = s * (x(y0) - cx)        lateral position at the car, m
    B = -(2*a*y0 + b)           slope dX/dd (dimensionless; heading = atan(B))
    K = 2*a / s                 second derivative d2X/dd2, 1/m

A linear Kalman filter tracks the state, in metres and radians::

    [offset_m, offset_rate_mps, heading, curvature_k, width_m, spread]

with ``offset`` the vehicle position relative to the lane centre (> 0 right of it),
``heading`` the lane's slope at the car (> 0: lane heads to the right of the camera axis),
``curvature_k`` the shared second derivative K, ``width`` the lane width at the car and
``spread`` the slope difference right minus left (lines that diverge in the bird's-eye
view because its pitch is not perfect, or a lane that widens). Each accepted line is one
3-vector measurement ``(C, B, K)``::

    left:  C = -offset - width/2   B = heading - spread/2   K = curvature_k
    right: C = -offset + width/2   B = heading + spread/2   K = curvature_k

The offset follows a damped constant-velocity model (its rate gives the time to line
crossing); heading, curvature, width and spread are random walks. Measurement noise grows
when a fit is short or has to be extrapolated down to the car. The reported curvature is
``K / (1 + B**2)**1.5`` (the exact formula at the bottom row) and the radius its inverse,
``inf`` below ``straight_curvature_per_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import TrackingConfig
from ..geometry.road import RoadGeometry
from ..result import Departure, Direction, FrameStatus, LaneMeasurement, LineMeasurement, LineType

Fit = tuple[float, float, float]

# State indices.
OFF, RATE, HEAD, CURV, WIDTH, SPREAD = range(6)
N_STATE = 6

# Measurement matrices of one line, rows (C, B, K).
H_LEFT = np.array(
    [
        [-1.0, 0.0, 0.0, 0.0, -0.5, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0, -0.5],
        [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
    ]
)
H_RIGHT = np.array(
    [
        [-1.0, 0.0, 0.0, 0.0, 0.5, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0, 0.5],
        [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
    ]
)
H_BOTH = np.vstack([H_LEFT, H_RIGHT])
EYE = np.eye(N_STATE)


@dataclass(frozen=True)
class TrackedLane:
    """The tracker's answer for one frame.

    Attributes
    ----------
    status : FrameStatus
        "measured" (both lines measured and accepted), "partial" (one measured, the other
        inferred from the tracked width), "predicted" (bridged on the prediction) or "lost".
    left_fit, right_fit : tuple of 3 float or None
        Filtered ``(a, b, c)`` of ``x_px = a*y**2 + b*y + c`` in bird's-eye px; None only
        when lost.
    left_measured, right_measured : bool
        The side was measured and accepted in this frame.
    left_type, right_type : LineType
        Solid or dashed from the smoothed coverage; UNKNOWN until enough evidence.
    offset_m : float or None
        Vehicle position relative to the lane centre, m, > 0 right of it.
    offset_rate_mps : float or None
        Rate of change of ``offset_m``, m/s.
    heading_rad : float or None
        Lane direction at the car relative to the camera axis, rad, > 0 to the right.
    curvature_per_m : float or None
        Road curvature at the car, 1/m, > 0 bending right.
    radius_m : float or None
        ``1/|curvature|`` in m; ``inf`` when straight.
    lane_width_m : float or None
        Filtered lane width at the car with the current scale, m.
    time_to_crossing_s : float or None
        Time until a car edge reaches the line it approaches, s; ``inf`` when not
        approaching, 0 when already over.
    direction : Direction
        Voted over recent frames.
    departure : Departure
        With hysteresis.
    confidence : float
        0..1; 0 when lost, falls with every bridged frame, lower for partial.
    rejected : tuple of str
        Candidates rejected in this frame and why.
    events : tuple of str
        Track events in this frame ("acquired", "re-acquired", "lane change to the left", ...).
    m_per_px : float
        The refined metres per bird's-eye px used for this frame.
    frames_predicted : int
        Consecutive frames without any accepted line.
    """

    status: FrameStatus
    left_fit: Fit | None
    right_fit: Fit | None
    left_measured: bool
    right_measured: bool
    left_type: LineType
    right_type: LineType
    offset_m: float | None
    offset_rate_mps: float | None
    heading_rad: float | None
    curvature_per_m: float | None
    radius_m: float | None
    lane_width_m: float | None
    time_to_crossing_s: float | None
    direction: Direction
    departure: Departure
    confidence: float
    rejected: tuple[str, ...]
    events: tuple[str, ...]
    m_per_px: float
    frames_predicted: int = 0

    @property
    def detected(self) -> bool:
        """A lane is reported (measured, partial or predicted)."""
        return self.status is not FrameStatus.LOST


# --- conversions (pure) -------------------------------------------------------------------


def line_to_metres(fit: Fit, *, m_per_px: float, camera_x_px: float, y0_px: float) -> tuple[float, float, float]:
    """Convert a bird's-eye px fit to ``(C, B, K)`` in metres at row ``y0_px``.

    Parameters
    ----------
    fit : tuple of 3 float
        ``(a, b, c)`` of ``x_px = a*y**2 + b*y + c``.
    m_per_px : float
        Isotropic bird's-eye scale, m/px.
    camera_x_px : float
        Bird's-eye column of the vehicle centre line.
    y0_px : float
        Evaluation row (the bottom row, nearest the car).

    Returns
    -------
    C : float
        Lateral position at the car, m, > 0 right of the camera.
    B : float
        Slope dX/dd, dimensionless (> 0: the line heads right).
    K : float
        Second derivative d2X/dd2, 1/m (> 0: bends right).
    """
    a, b, c = fit
    x0 = (a * y0_px + b) * y0_px + c
    return m_per_px * (x0 - camera_x_px), -(2.0 * a * y0_px + b), 2.0 * a / m_per_px


def line_to_px(cbk: tuple[float, float, float], *, m_per_px: float, camera_x_px: float, y0_px: float) -> Fit:
    """Inverse of :func:`line_to_metres`: ``(C, B, K)`` in metres to an ``(a, b, c)`` px fit."""
    c_m, b_m, k_m = cbk
    a = 0.5 * k_m * m_per_px
    b = -b_m - 2.0 * a * y0_px
    x0 = camera_x_px + c_m / m_per_px
    return (float(a), float(b), float(x0 - (a * y0_px + b) * y0_px))


def fits_from_state(x: np.ndarray, geometry: RoadGeometry, m_per_px: float) -> tuple[Fit, Fit]:
    """The (left, right) bird's-eye px fits that state ``x`` describes in ``geometry``."""
    kw = {"m_per_px": m_per_px, "camera_x_px": float(geometry.camera_x_px), "y0_px": float(geometry.bev_size[1] - 1)}
    off, _rate, head, curv, width, spread = x.tolist()
    half_w, half_s = 0.5 * width, 0.5 * spread
    left = line_to_px((-off - half_w, head - half_s, curv), **kw)
    right = line_to_px((-off + half_w, head + half_s, curv), **kw)
    return left, right


def same_view(a: RoadGeometry, b: RoadGeometry) -> bool:
    """The two geometries give the same bird's-eye view."""
    return a is b or (
        tuple(a.bev_size) == tuple(b.bev_size)
        and a.m_per_px == b.m_per_px
        and a.camera_x_px == b.camera_x_px
        and np.array_equal(a.bev_from_image, b.bev_from_image)
    )


def state_in_view(x: np.ndarray, old: RoadGeometry, new: RoadGeometry, *, scale_corr: float) -> np.ndarray | None:
    """Return state ``x`` (expressed in view ``old``) expressed in view ``new``; None if unmappable.

    The tracked lines are mapped old bird's-eye -> image -> new bird's-eye and refitted,
    so the state describes the same road lines in the new view.
    """
    if same_view(old, new):
        return x
    h_old = float(old.bev_size[1] - 1)
    ys = np.linspace(0.0, h_old, 9)
    to_new = np.asarray(new.bev_from_image, dtype=np.float64) @ np.asarray(old.image_from_bev, dtype=np.float64)
    s_new = new.m_per_px * scale_corr
    y0_new = float(new.bev_size[1] - 1)
    z = []
    for a, b, c in fits_from_state(x, old, old.m_per_px * scale_corr):
        pts = np.column_stack([(a * ys + b) * ys + c, ys, np.ones_like(ys)]) @ to_new.T
        if not np.all(pts[:, 2] > 1e-9):
            return None  # the old view reaches beyond the new horizon
        xy = pts[:, :2] / pts[:, 2:3]
        if not np.all(np.isfinite(xy)):
            return None
        fit = np.polyfit(xy[:, 1], xy[:, 0], 2)
        z.append(line_to_metres(tuple(fit), m_per_px=s_new, camera_x_px=float(new.camera_x_px), y0_px=y0_new))
    (cl, bl, kl), (cr, br, kr) = z
    x = x.copy()
    x[OFF], x[WIDTH] = -0.5 * (cl + cr), cr - cl
    x[HEAD], x[SPREAD] = 0.5 * (bl + br), br - bl
    x[CURV] = 0.5 * (kl + kr)
    return x


# --- measurements and plausibility (pure) ------------------------------------------------


def measurement_noise(
    lm: LineMeasurement, y0: float, bev_h: float, cfg: TrackingConfig
) -> tuple[tuple[float, float, float], float]:
    """Measurement variances of ``(C, B, K)`` for one line (short/far fits are noisier), and its extent."""
    y_top, y_bot = map(float, lm.y_range)
    if not (math.isfinite(y_top) and math.isfinite(y_bot)):
        y_top, y_bot = 0.0, y0
    extent = min(abs(y_bot - y_top) / bev_h, 1.0)
    ext = max(extent, 0.15)
    gap = min(max((y0 - max(y_top, y_bot)) / bev_h, 0.0), 1.0)
    sc = cfg.meas_lateral_m * (1.0 + 2.0 * gap / ext)
    # Slope and curvature need support along the line: a dashed line has less of it.
    patchy = 1.0 / math.sqrt(min(max(float(lm.coverage), 0.1), 1.0))
    sb = cfg.meas_heading_rad / ext * patchy
    sk = cfg.meas_curvature_per_m / (ext * ext) * patchy
    return (sc * sc, sb * sb, sk * sk), extent


def pair_problems(cl, cr, cfg: TrackingConfig, *, tracked: np.ndarray | None = None) -> list[str]:
    """Why a (left, right) pair of candidates is implausible; empty when it is fine.

    ``tracked``: the track's state, when the pair must also agree with it.
    """
    zl, zr = cl[0], cr[0]
    out = []
    width = zr[0] - zl[0]
    if not cfg.width_min_m <= width <= cfg.width_max_m:
        out.append(f"width {width:.2f} m implausible")
    spread = zr[1] - zl[1]
    if tracked is not None:
        d = spread - tracked[SPREAD]
        if abs(d) > cfg.parallel_gate_rad:
            out.append(f"not parallel ({d:+.3f} rad vs tracked spread)")
        dw = width - tracked[WIDTH]
        if abs(dw) > cfg.width_gate_m:
            out.append(f"width {width:.2f} m vs tracked {tracked[WIDTH]:.2f} m")
    elif abs(spread) > cfg.parallel_max_rad:
        out.append(f"not parallel ({spread:+.3f} rad)")
    # Curvature of a short or dashed fit is poorly known: disagreement must be significant.
    tol_k = max(cfg.curvature_agree_per_m, cfg.gate_sigma * math.sqrt(cl[1][2] + cr[1][2]))
    if abs(zl[2] - zr[2]) > tol_k:
        out.append(f"curvatures disagree ({zl[2]:+.4f} vs {zr[2]:+.4f} 1/m)")
    if tracked is None and (zl[0] > cfg.camera_outside_m or zr[0] < -cfg.camera_outside_m):
        out.append("camera not between the lines")
    return out


def lane_cost(width: float, spread: float, cfg: TrackingConfig) -> float:
    """How unlike a typical lane a (width m, spread rad) pair is, in squared sigmas."""
    dw = (width - cfg.scale_lane_width_m) / cfg.width_prior_sd_m
    return dw * dw + (spread / cfg.spread_prior_rad) ** 2


# --- the metre scale (pure) ----------------------------------------------------------------


def scale_ratio(x: np.ndarray, scale_corr: float, zl: Fit, zr: Fit, cfg: TrackingConfig) -> float:
    """The factor a measured pair ``(zl, zr)`` moves the scale correction by (1.0: none).

    ``m_per_px`` starts at the geometry's estimate and is refined from each measured pair's
    lane width (perpendicular to the lines) towards ``scale_lane_width_m`` by a slow, clipped
    exponential average in log scale: every frame moves the scale by at most
    ``scale_max_step`` (relative), which bounds the influence of any outlier and never jumps.
    The correction is kept as a factor on the geometry's own estimate, so a new geometry (a
    refined bird's-eye view) keeps the learnt correction.
    """
    width = (zr[0] - zl[0]) / math.sqrt(1.0 + x[HEAD] ** 2)
    if width <= 0:
        return 1.0
    # log(true/measured): > 0 means the current scale is too small.
    err = math.log(cfg.scale_lane_width_m / width)
    step = min(max(cfg.scale_gain * err, -cfg.scale_max_step), cfg.scale_max_step)
    lim = math.log(cfg.scale_max_correction)
    new = min(max(math.log(scale_corr) + step, -lim), lim)
    return math.exp(new) / scale_corr


def prior_scale_ratio(outward_m: float, bounds_m: tuple[float, float], geometry: RoadGeometry | None) -> float | None:
    """The scale factor that makes a lone line a lane line: 1.0 when it already sits in
    ``bounds_m`` (its distance out of the camera), else None, unless the view's scale is the
    prior one (``geometry.prior_height_range_m``: no lane width measured, metres known only
    up to the camera height) and its VP was estimated (``source`` "auto"). Then of the
    heights in that range, those placing the line in bounds are the plausible ones and the
    middle of them is taken (None when none do).
    No ``geometry``: the bounds alone.
    """
    lo_b, hi_b = bounds_m
    if lo_b <= outward_m <= hi_b:
        return 1.0
    # only the scale may be the prior: a default view's road direction is a guess too
    rng = geometry.prior_height_range_m if geometry is not None and geometry.source == "auto" else ()
    if len(rng) != 2 or outward_m <= 0 or not geometry.camera_height_m > 0:
        return None
    r_lo = max(rng[0] / geometry.camera_height_m, lo_b / outward_m)
    r_hi = min(rng[1] / geometry.camera_height_m, hi_b / outward_m)
    return 0.5 * (r_lo + r_hi) if r_lo <= r_hi else None


def rescaled_candidate(c, r: float):
    """A candidate ``((C, B, K), variances, coverage, extent)`` under a scale r times larger."""
    (cc, b, k), (vc, vb, vk) = c[0], c[1]
    return ((cc * r, b, k / r), (vc * r * r, vb, vk / (r * r)), c[2], c[3])


def rescaled(x: np.ndarray, P: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """``(x, P)`` under a scale ``r`` times larger: lateral lengths scale with r, K with 1/r."""
    d = np.array([r, r, 1.0, 1.0 / r, r, 1.0])
    return x * d, P * (d[:, None] * d)


# --- the Kalman filter (pure) ---------------------------------------------------------------


def transition(dt: float, cfg: TrackingConfig) -> np.ndarray:
    """State transition F over ``dt`` s: damped constant-velocity offset, random walks."""
    F = EYE.copy()
    F[OFF, RATE] = dt
    F[RATE, RATE] = math.exp(-dt / cfg.rate_decay_s)
    return F


def process_noise(dt: float, cfg: TrackingConfig) -> np.ndarray:
    """Process noise Q over ``dt`` s."""
    Q = np.zeros((N_STATE, N_STATE))
    qa = cfg.proc_lateral_accel_mps2**2
    Q[OFF, OFF] = qa * dt**3 / 3.0
    Q[OFF, RATE] = Q[RATE, OFF] = qa * dt**2 / 2.0
    Q[RATE, RATE] = qa * dt
    Q[HEAD, HEAD] = cfg.proc_heading_rad_per_s**2 * dt
    Q[CURV, CURV] = cfg.proc_curvature_per_m_per_s**2 * dt
    Q[WIDTH, WIDTH] = cfg.proc_width_m_per_s**2 * dt
    Q[SPREAD, SPREAD] = cfg.proc_spread_rad_per_s**2 * dt
    return Q


def kalman_correct(x: np.ndarray, P: np.ndarray, cand, accepted) -> tuple[np.ndarray, np.ndarray]:
    """Correct ``(x, P)`` with the accepted candidates' ``(C, B, K)`` and their variances."""
    if all(accepted):
        H = H_BOTH
        z = np.array(cand[0][0] + cand[1][0])
        R = np.diag(cand[0][1] + cand[1][1])
    else:
        i = 0 if accepted[0] else 1
        H = H_LEFT if i == 0 else H_RIGHT
        z = np.array(cand[i][0])
        R = np.diag(cand[i][1])
    PHt = P @ H.T
    S = H @ PHt + R
    K = np.linalg.solve(S, PHt.T).T
    x = x + K @ (z - H @ x)
    IKH = EYE - K @ H
    # Joseph form: stays symmetric positive definite whatever the gain.
    return x, IKH @ P @ IKH.T + K @ R @ K.T


__all__ = [
    "prior_scale_ratio",
    "rescaled_candidate",
    "CURV",
    "HEAD",
    "OFF",
    "RATE",
    "SPREAD",
    "WIDTH",
    "Fit",
    "TrackedLane",
    "fits_from_state",
    "kalman_correct",
    "lane_cost",
    "line_to_metres",
    "line_to_px",
    "measurement_noise",
    "pair_problems",
    "process_noise",
    "rescaled",
    "same_view",
    "state_in_view",
    "transition",
]


def check_update(meas: LaneMeasurement, geometry: RoadGeometry, dt_s: float) -> None:
    """Raise for what ``LaneTracker.update`` cannot take (the messages name the argument)."""
    if not isinstance(meas, LaneMeasurement):
        raise TypeError(f"`meas` must be a LaneMeasurement, got {type(meas).__name__}")
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s >= 0):
        raise ValueError(f"`dt_s` must be a finite number >= 0 s, got {dt_s!r}")
    if not (math.isfinite(geometry.m_per_px) and geometry.m_per_px > 0 and geometry.bev_size[1] >= 2):
        raise ValueError(
            f"`geometry` needs m_per_px > 0 and a bird's-eye view at least 2 rows high, "
            f"got m_per_px={geometry.m_per_px!r}, bev_size={tuple(geometry.bev_size)!r}"
        )
