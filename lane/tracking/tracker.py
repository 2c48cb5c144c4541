"""Lane tracking across frames: the one stateful object for time.

The pipeline owns one ``LaneTracker`` per video and calls it once per frame, in order::

    tracker = LaneTracker(cfg.tracking)
    prior_left, prior_right = tracker.predicted_fits()     # bird's-eye px fits or (None, None)
    meas = measure_lane(bev_mask, prior=...)                # LaneMeasurement (single frame)
    lane = tracker.update(meas, geometry=geometry, dt_s=1 / fps)   # TrackedLane (frozen)
    tracker.reset()                                         # new video

``predicted_fits()`` is the prior for ``search_around``; ``(None, None)`` means the track is
lost (or not started) and the pipeline must run a fresh window search.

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

Gating
------
With a prediction, a candidate line is accepted only when its lateral position, heading and
curvature are within the configured gates (widened to ``gate_sigma`` predicted sigmas while
bridging, capped); a pair must also have a plausible width that agrees with the tracked one,
be near-parallel relative to the tracked spread, and agree in curvature, else the less
consistent line is dropped. Without a prediction (start, after a loss) a pair is accepted
when plausible on its own (width, parallel, curvature within their fit noise, camera
between the lines); a lone line (or the good line of an implausible pair) may start a track
with the nominal width when it is long and solid-like. A self-consistent pair that keeps
being refused replaces the track after ``reacquire_frames`` frames when it is at least as
lane-like (width near nominal, parallel) as the track, and after ``reacquire_max_frames``
in any case (the track had locked onto something wrong). When the vehicle is near a line
and the candidates match the neighbouring lane, the track is re-labelled (lane change)
instead of rejecting them. A side not accepted for ``prior_drop_frames`` frames gets no
prior from ``predicted_fits`` so the pipeline window-searches it afresh.

Direction, departure, line type (lane/votes.py)
-----------------------------------------------
Direction: the filtered curvature is classed per frame (thresholds in 1/m; the class shown
keeps a ``direction_hysteresis`` wider interval), then voted over ``direction_window``
frames; a new class needs ``direction_min_votes`` (the first answer comes at once). Lost
frames vote UNKNOWN. Departure: the margin between each car edge (``car_width_m``) and
its line, and the offset rate, give the time to line crossing; a warning needs
``departure_enter_frames`` consecutive raw warnings and clears after
``departure_exit_frames`` clear frames. Line type: a running average of each side's
coverage on measured frames, solid above ``solid_above``, dashed below ``dashed_below``.

Metre scale
-----------
``m_per_px`` starts at the geometry's estimate and is refined from each measured pair's
lane width (perpendicular to the lines) towards ``scale_lane_width_m`` by a slow, clipped
exponential average in log scale: every frame moves the scale by at most
``scale_max_step`` (relative), which bounds the influence of any outlier and never jumps.
The correction is kept as a factor on the geometry's own estimate, so a new geometry (a
refined bird's-eye view) keeps the learnt correction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import TrackingConfig
from ..geometry.road import RoadGeometry
from ..result import Departure, Direction, LaneMeasurement, LineMeasurement, LineType
from .votes import DepartureMonitor, DirectionVote, LineTypeVote

Fit = tuple[float, float, float]

# State indices.
OFF, RATE, HEAD, CURV, WIDTH, SPREAD = range(6)
_N = 6

# Measurement matrices of one line, rows (C, B, K).
_H_LEFT = np.array(
    [
        [-1.0, 0.0, 0.0, 0.0, -0.5, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0, -0.5],
        [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
    ]
)
_H_RIGHT = np.array(
    [
        [-1.0, 0.0, 0.0, 0.0, 0.5, 0.0],
        [0.0, 0.0, 1.0, 0.0, 0.0, 0.5],
        [0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
    ]
)
_H_BOTH = np.vstack([_H_LEFT, _H_RIGHT])
_EYE = np.eye(_N)


@dataclass(frozen=True)
class TrackedLane:
    """The tracker's answer for one frame.

    Attributes
    ----------
    status : str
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

    status: str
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
        return self.status != "lost"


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


# --- the tracker --------------------------------------------------------------------------


class LaneTracker:
    """Kalman tracking of the ego lane in metres, with gating, bridging and voting.

    Parameters
    ----------
    cfg : TrackingConfig, optional
        Gates, noise levels and thresholds; defaults when omitted.
    """

    def __init__(self, cfg: TrackingConfig | None = None):
        self.cfg = cfg or TrackingConfig()
        self.reset()

    # -- public ----------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget everything (new video)."""
        self._x: np.ndarray | None = None  # state, or None when lost / not started
        self._P: np.ndarray | None = None
        self._geometry: RoadGeometry | None = None
        self._scale_corr = 1.0             # refined m_per_px = geometry.m_per_px * this
        self._last_dt = 0.04
        self._n_predicted = 0
        self._n_measured = 0               # consecutive frames with both lines accepted
        self._missed = [0, 0]              # consecutive frames each side was not accepted
        self._reject_streak = 0            # consecutive frames a self-consistent pair was refused
        self._direction = DirectionVote(self.cfg)
        self._ahead_k: float | None = None
        self._departure = DepartureMonitor(self.cfg)
        self._types = [LineTypeVote(), LineTypeVote()]
        self._fq_dt = -1.0  # cache key of (F, Q, F.T)
        self._fq: tuple[np.ndarray, np.ndarray, np.ndarray] = (_EYE, _EYE, _EYE)

    @property
    def is_tracking(self) -> bool:
        """A track exists (measured, partial or bridged); False when lost or not started.

        Use this, not ``predicted_fits()[0] is not None``: one side's prior is dropped
        after ``prior_drop_frames`` unseen frames while the track goes on.
        """
        return self._x is not None

    @property
    def m_per_px(self) -> float | None:
        """The refined scale, m per bird's-eye px (None before the first frame)."""
        if self._geometry is None:
            return None
        return self._geometry.m_per_px * self._scale_corr

    def predicted_fits(self, geometry: RoadGeometry | None = None) -> tuple[Fit | None, Fit | None]:
        """Return the predicted ``(left, right)`` bird's-eye px fits for the next frame.

        Parameters
        ----------
        geometry : RoadGeometry, optional
            The view the next frame will be measured in, when it may differ from the last
            one passed to ``update`` (a re-estimated geometry); the fits are mapped into it.

        Returns
        -------
        tuple
            Two ``(a, b, c)`` fits (the prior for a search around them), or
            ``(None, None)`` when the track is lost or not started. A side that has not
            been accepted for ``prior_drop_frames`` frames is None too (its band may sit on
            nothing, e.g. after a wrong start): the pipeline window-searches that side and
            the gate still checks what it finds.
        """
        if self._x is None or self._geometry is None:
            return None, None
        x = self._F(self._last_dt) @ self._x
        view = self._geometry
        if geometry is not None and tuple(geometry.image_size) == tuple(view.image_size):
            mapped = self._state_in(x, view, geometry)
            if mapped is not None:
                x, view = mapped, geometry
        left, right = self._fits_from_state(x, view)
        drop = self.cfg.prior_drop_frames
        return (None if self._missed[0] >= drop else left), (None if self._missed[1] >= drop else right)

    def update(self, meas: LaneMeasurement, *, geometry: RoadGeometry, dt_s: float,
               ahead_curvature_per_m: float | None = None) -> TrackedLane:
        """Fold one frame's measurement into the track.

        Parameters
        ----------
        meas : LaneMeasurement
            Candidate lines of this frame in bird's-eye px (either may be None).
        geometry : RoadGeometry
            The bird's-eye geometry the fits are expressed in.
        dt_s : float
            Time since the previous frame, s (>= 0; 0 for a repeated still).
        ahead_curvature_per_m : float, optional
            Curvature of the road beyond the near field (``lines.farfield``); when given,
            the direction is voted with it (the road ahead) instead of the curvature at the car.

        Returns
        -------
        TrackedLane
        """
        if not isinstance(meas, LaneMeasurement):
            raise TypeError(f"`meas` must be a LaneMeasurement, got {type(meas).__name__}")
        if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s >= 0):
            raise ValueError(f"`dt_s` must be a finite number >= 0 s, got {dt_s!r}")
        if not (math.isfinite(geometry.m_per_px) and geometry.m_per_px > 0 and geometry.bev_size[1] >= 2):
            raise ValueError(
                f"`geometry` needs m_per_px > 0 and a bird's-eye view at least 2 rows high, "
                f"got m_per_px={geometry.m_per_px!r}, bev_size={tuple(geometry.bev_size)!r}"
            )
        self._ahead_k = ahead_curvature_per_m
        cfg = self.cfg
        if self._geometry is not None and geometry is not self._geometry and self._x is not None:
            self._rebase(self._geometry, geometry)
        self._geometry = geometry
        if dt_s > 0:
            self._last_dt = float(dt_s)
        s = geometry.m_per_px * self._scale_corr
        cx = float(geometry.camera_x_px)
        y0 = float(geometry.bev_size[1] - 1)
        bev_h = float(max(geometry.bev_size[1], 1))
        rejected: list[str] = []
        events: list[str] = []

        # Candidates (C,B,K in metres, their variances, coverage, extent as a fraction of the
        # view height); invalid fits count as missing.
        # Plain float tuples: element-wise numpy on 3-vectors costs more than it saves.
        cand: list[tuple[tuple[float, float, float], tuple[float, float, float], float, float] | None] = [None, None]
        for i, (name, lm) in enumerate((("left", meas.left), ("right", meas.right))):
            if lm is None:
                continue
            if len(lm.bev_fit) != 3 or not all(map(math.isfinite, lm.bev_fit)):
                rejected.append(f"{name}: invalid fit")
                continue
            z = line_to_metres(lm.bev_fit, m_per_px=s, camera_x_px=cx, y0_px=y0)
            var, ext = self._noise(lm, y0, bev_h)
            cand[i] = (z, var, float(lm.coverage), ext)

        accepted = [False, False]
        lms = [meas.left, meas.right]
        if self._x is not None:
            self._predict(float(dt_s))
            self._maybe_lane_change(cand, events)
            accepted = self._gate(cand, rejected)
            pair_ok = cand[0] is not None and cand[1] is not None and not self._pair_problems(cand[0], cand[1])
            if pair_ok and not all(accepted):
                self._reject_streak += 1
                # A refused pair replaces the track when it is at least as lane-like (width
                # near nominal, lines parallel) as the track, or when it simply persists.
                zl, zr = cand[0][0], cand[1][0]
                new_cost = self._lane_cost(zr[0] - zl[0], zr[1] - zl[1])
                old_cost = self._lane_cost(self._x[WIDTH], self._x[SPREAD])
                if (self._reject_streak >= cfg.reacquire_frames and new_cost <= old_cost + 1.0) or (
                    self._reject_streak >= cfg.reacquire_max_frames
                ):
                    self._init_pair(cand[0], cand[1])
                    accepted = [True, True]
                    rejected.clear()
                    events.append("re-acquired")
            else:
                self._reject_streak = 0
            if any(accepted) and "re-acquired" not in events:
                self._correct(cand, accepted)
            # The band search follows the physical lines: once the car centre is past one,
            # re-label so the lane the car is in is the ego lane (the crossed line changes side).
            j = self._follow_lane_change(events)
            if j < 0:
                accepted, cand, lms = [False, accepted[0]], [None, cand[0]], [None, lms[0]]
            elif j > 0:
                accepted, cand, lms = [accepted[1], False], [cand[1], None], [lms[1], None]
        else:
            accepted = self._acquire(cand, rejected, events)

        # Status and bookkeeping.
        if self._x is None:
            status = "lost"
        elif all(accepted):
            status = "measured"
        elif any(accepted):
            status = "partial"
        else:
            self._n_predicted += 1
            if self._n_predicted > cfg.max_predicted_frames:
                self._x = self._P = None
                status = "lost"
                events.append("lost")
            else:
                status = "predicted"
        if any(accepted):
            self._n_predicted = 0
        self._n_measured = self._n_measured + 1 if status == "measured" else 0
        if "acquired (one line)" not in events:
            self._missed = [0 if accepted[i] else self._missed[i] + 1 for i in range(2)]
        else:  # the other side was never seen: search for it afresh at once
            self._missed = [0 if accepted[i] else self.cfg.prior_drop_frames for i in range(2)]
        for i, lm in enumerate(lms):
            if accepted[i] and lm is not None:
                self._types[i].add(lm.coverage, cfg)
        if status == "measured":
            self._refine_scale(cand[0][0], cand[1][0])
        return self._report(status, accepted, geometry, rejected, events)

    # -- Kalman filter -----------------------------------------------------------------------

    def _F(self, dt: float) -> np.ndarray:
        # dt is the same every frame of a video: build F and Q once per distinct dt.
        if dt == self._fq_dt:
            return self._fq[0]
        F = _EYE.copy()
        F[OFF, RATE] = dt
        F[RATE, RATE] = math.exp(-dt / self.cfg.rate_decay_s)
        self._fq_dt, self._fq = dt, (F, self._Q(dt), F.T.copy())
        return F

    def _Q(self, dt: float) -> np.ndarray:
        cfg = self.cfg
        Q = np.zeros((_N, _N))
        qa = cfg.proc_lateral_accel_mps2**2
        Q[OFF, OFF] = qa * dt**3 / 3.0
        Q[OFF, RATE] = Q[RATE, OFF] = qa * dt**2 / 2.0
        Q[RATE, RATE] = qa * dt
        Q[HEAD, HEAD] = cfg.proc_heading_rad_per_s**2 * dt
        Q[CURV, CURV] = cfg.proc_curvature_per_m_per_s**2 * dt
        Q[WIDTH, WIDTH] = cfg.proc_width_m_per_s**2 * dt
        Q[SPREAD, SPREAD] = cfg.proc_spread_rad_per_s**2 * dt
        return Q

    def _predict(self, dt: float) -> None:
        F = self._F(dt)
        _, Q, Ft = self._fq
        self._x = F @ self._x
        self._P = F @ self._P @ Ft + Q

    def _correct(self, cand, accepted) -> None:
        if all(accepted):
            H = _H_BOTH
            z = np.array(cand[0][0] + cand[1][0])
            R = np.diag(cand[0][1] + cand[1][1])
        else:
            i = 0 if accepted[0] else 1
            H = _H_LEFT if i == 0 else _H_RIGHT
            z = np.array(cand[i][0])
            R = np.diag(cand[i][1])
        P = self._P
        PHt = P @ H.T
        S = H @ PHt + R
        K = np.linalg.solve(S, PHt.T).T
        self._x = self._x + K @ (z - H @ self._x)
        IKH = _EYE - K @ H
        # Joseph form: stays symmetric positive definite whatever the gain.
        self._P = IKH @ P @ IKH.T + K @ R @ K.T

    def _noise(self, lm: LineMeasurement, y0: float, bev_h: float) -> tuple[tuple[float, float, float], float]:
        """Measurement variances of ``(C, B, K)`` for one line (short/far fits are noisier), and its extent."""
        cfg = self.cfg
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

    # -- acquisition, gating -----------------------------------------------------------------

    def _pair_problems(self, cl, cr, *, tracked: bool = False) -> list[str]:
        """Why a (left, right) pair of candidates is implausible; empty when it is fine."""
        cfg = self.cfg
        zl, zr = cl[0], cr[0]
        out = []
        width = zr[0] - zl[0]
        if not cfg.width_min_m <= width <= cfg.width_max_m:
            out.append(f"width {width:.2f} m implausible")
        spread = zr[1] - zl[1]
        if tracked:
            d = spread - self._x[SPREAD]
            if abs(d) > cfg.parallel_gate_rad:
                out.append(f"not parallel ({d:+.3f} rad vs tracked spread)")
            dw = width - self._x[WIDTH]
            if abs(dw) > cfg.width_gate_m:
                out.append(f"width {width:.2f} m vs tracked {self._x[WIDTH]:.2f} m")
        elif abs(spread) > cfg.parallel_max_rad:
            out.append(f"not parallel ({spread:+.3f} rad)")
        # Curvature of a short or dashed fit is poorly known: disagreement must be significant.
        tol_k = max(cfg.curvature_agree_per_m, cfg.gate_sigma * math.sqrt(cl[1][2] + cr[1][2]))
        if abs(zl[2] - zr[2]) > tol_k:
            out.append(f"curvatures disagree ({zl[2]:+.4f} vs {zr[2]:+.4f} 1/m)")
        if not tracked and (zl[0] > cfg.camera_outside_m or zr[0] < -cfg.camera_outside_m):
            out.append("camera not between the lines")
        return out

    def _lane_cost(self, width: float, spread: float) -> float:
        """How unlike a typical lane a (width m, spread rad) pair is, in squared sigmas."""
        cfg = self.cfg
        dw = (width - cfg.scale_lane_width_m) / cfg.width_prior_sd_m
        return dw * dw + (spread / cfg.spread_prior_rad) ** 2

    def _init_from(self, cand, use: list[bool], *, width_sd_m: float, spread_sd: float) -> None:
        """Start a track: a vague prior corrected by the chosen lines (proper weighting).

        With both lines, offset/width/heading/spread follow exactly and the curvature is the
        variance-weighted mean of the two fits; with one line the width (and spread) come
        from the prior around the nominal lane.
        """
        x = np.zeros(_N)
        x[WIDTH] = self.cfg.nominal_width_m
        # 1-sigma prior: anywhere across 5 m, any heading, any curvature above R = 20 m.
        sd = np.array([5.0, 0.5, 1.0, 0.05, width_sd_m, spread_sd])  # rate: lateral speed unknown
        self._x, self._P = x, np.diag(sd * sd)
        self._correct(cand, use)
        self._n_predicted = 0
        self._reject_streak = 0

    def _init_pair(self, cl, cr) -> None:
        self._init_from([cl, cr], [True, True], width_sd_m=5.0, spread_sd=0.5)

    def _init_single(self, i: int, c) -> None:
        cand = [c, None] if i == 0 else [None, c]
        self._init_from(cand, [i == 0, i == 1], width_sd_m=0.4, spread_sd=0.05)

    def _acquire(self, cand, rejected: list[str], events: list[str]) -> list[bool]:
        cfg = self.cfg
        cl, cr = cand
        if cl is not None and cr is not None:
            problems = self._pair_problems(cl, cr)
            if not problems:
                self._init_pair(cl, cr)
                events.append("acquired")
                return [True, True]
            rejected.append("pair: " + "; ".join(problems))
        if not cfg.acquire_single_line:
            return [False, False]
        # A lone line (or the better line of an implausible pair) may start a track when it
        # looks like a real marking: long, well covered, a half-lane or so beside the camera.
        best, best_cov = None, -1.0
        for i, c in enumerate(cand):
            if c is None:
                continue
            name = ("left", "right")[i]
            outward = -c[0][0] if i == 0 else c[0][0]  # > 0 when on its own side of the camera
            if c[2] < cfg.single_min_coverage or c[3] < cfg.single_min_extent:
                rejected.append(f"{name}: too patchy to start a track alone (coverage {c[2]:.2f}, extent {c[3]:.2f})")
            elif not (0.5 * cfg.width_min_m - cfg.camera_outside_m <= outward <= 0.5 * cfg.width_max_m + cfg.camera_outside_m):
                rejected.append(f"{name}: at {c[0][0]:+.2f} m, not where a lane line starts")
            elif c[2] > best_cov:
                best, best_cov = i, c[2]
        if best is None:
            return [False, False]
        self._init_single(best, cand[best])
        events.append("acquired (one line)")
        return [best == 0, best == 1]

    def _gate(self, cand, rejected: list[str]) -> list[bool]:
        cfg = self.cfg
        ok = [False, False]
        maha = [0.0, 0.0]
        # Predicted (C, B, K) of both lines and their prior variances, in one go (plain floats
        # below: element-wise numpy on 3-vectors costs more than it saves).
        zp_all = (_H_BOTH @ self._x).tolist()
        pv_all = ((_H_BOTH @ self._P) * _H_BOTH).sum(axis=1).tolist()
        for i, name in enumerate(("left", "right")):
            c = cand[i]
            if c is None:
                continue
            z, var = c[0], c[1]
            zp, pv = zp_all[3 * i : 3 * i + 3], pv_all[3 * i : 3 * i + 3]
            s2 = [pv[k] + var[k] for k in range(3)]
            d = [z[k] - zp[k] for k in range(3)]
            g_lat = max(cfg.gate_lateral_m, min(cfg.gate_sigma * math.sqrt(s2[0]), cfg.gate_lateral_max_m))
            g_head = max(cfg.gate_heading_rad, min(cfg.gate_sigma * math.sqrt(s2[1]), 2.0 * cfg.gate_heading_rad))
            g_curv = max(cfg.gate_curvature_per_m, cfg.gate_sigma * math.sqrt(s2[2]))
            dh = math.atan(z[1]) - math.atan(zp[1])
            if abs(d[0]) > g_lat:
                rejected.append(f"{name}: {abs(d[0]):.2f} m from prediction")
            elif abs(dh) > g_head:
                rejected.append(f"{name}: heading {abs(dh):.3f} rad from prediction")
            elif abs(d[2]) > g_curv:
                rejected.append(f"{name}: curvature {d[2]:+.4f} 1/m from prediction")
            else:
                ok[i] = True
                maha[i] = d[0] * d[0] / s2[0] + d[1] * d[1] / s2[1] + d[2] * d[2] / s2[2]
        if all(ok):
            problems = self._pair_problems(cand[0], cand[1], tracked=True)
            if problems:
                worse = 0 if maha[0] > maha[1] else 1
                ok[worse] = False
                rejected.append(f"{('left', 'right')[worse]}: pair " + "; ".join(problems))
        return ok

    def _maybe_lane_change(self, cand, events: list[str]) -> None:
        """Re-label the track by one lane when the candidates fit the neighbouring lane better."""
        cfg = self.cfg
        x = self._x
        w = x[WIDTH]
        if abs(x[OFF]) < cfg.lane_change_offset_frac * w or (cand[0] is None and cand[1] is None):
            return
        # Near the left line (offset < 0) the car can only move into the left lane (shift -1).
        j = -1 if x[OFF] < 0 else 1

        def err(off: float) -> float:
            e = 0.0
            for i, half in ((0, -0.5), (1, 0.5)):
                if cand[i] is not None:
                    e = max(e, abs(cand[i][0][0] - (-off + half * w)))
            return e

        e_stay, e_shift = err(x[OFF]), err(x[OFF] - j * w)
        if e_shift < cfg.gate_lateral_m and e_shift < e_stay:
            self._shift_lane(j, events)

    def _shift_lane(self, j: int, events: list[str]) -> None:
        """Make the lane ``j`` lanes to the right (-1: left) the ego lane."""
        x = self._x
        x[OFF] -= j * x[WIDTH]
        # The crossed line changes side and takes its line-type history and gap count along;
        # the new far line has never been seen.
        if j < 0:
            self._types = [LineTypeVote(), self._types[0]]
            self._missed = [0, self._missed[0]]
        else:
            self._types = [self._types[1], LineTypeVote()]
            self._missed = [self._missed[1], 0]
        events.append("lane change to the " + ("left" if j < 0 else "right"))

    def _follow_lane_change(self, events: list[str]) -> int:
        """Re-label once the car centre is past a line; return the shift (-1 left, 0, +1 right)."""
        x = self._x
        half = 0.5 * x[WIDTH] + self.cfg.lane_change_margin_m
        j = -1 if x[OFF] < -half else 1 if x[OFF] > half else 0
        if j:
            self._shift_lane(j, events)
        return j

    def _rebase(self, old: RoadGeometry, new: RoadGeometry) -> None:
        """Carry the state over to a new bird's-eye view (re-aimed or rescaled geometry).

        The tracked lines are mapped old bird's-eye -> image -> new bird's-eye and refitted,
        so the state describes the same road lines in the new view and the next measurement
        agrees with the prediction (no step that the filter would smear into a fake motion).
        """
        if tuple(old.image_size) != tuple(new.image_size):
            self._x = self._P = None  # another camera: nothing carries over
            return
        x = self._state_in(self._x, old, new)
        if x is not None:
            self._x = x

    @staticmethod
    def _same_view(a: RoadGeometry, b: RoadGeometry) -> bool:
        return a is b or (
            tuple(a.bev_size) == tuple(b.bev_size)
            and a.m_per_px == b.m_per_px
            and a.camera_x_px == b.camera_x_px
            and np.array_equal(a.bev_from_image, b.bev_from_image)
        )

    def _state_in(self, x: np.ndarray, old: RoadGeometry, new: RoadGeometry) -> np.ndarray | None:
        """Return state ``x`` (expressed in view ``old``) expressed in view ``new``; None if unmappable."""
        if self._same_view(old, new):
            return x
        h_old = float(old.bev_size[1] - 1)
        ys = np.linspace(0.0, h_old, 9)
        to_new = np.asarray(new.bev_from_image, dtype=np.float64) @ np.asarray(old.image_from_bev, dtype=np.float64)
        s_new = new.m_per_px * self._scale_corr
        y0_new = float(new.bev_size[1] - 1)
        z = []
        for a, b, c in self._fits_from_state(x, old):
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

    # -- scale -------------------------------------------------------------------------------

    def _refine_scale(self, zl: tuple[float, float, float], zr: tuple[float, float, float]) -> None:
        cfg = self.cfg
        width = (zr[0] - zl[0]) / math.sqrt(1.0 + self._x[HEAD] ** 2)
        if width <= 0:
            return
        # log(true/measured): > 0 means the current scale is too small.
        err = math.log(cfg.scale_lane_width_m / width)
        step = min(max(cfg.scale_gain * err, -cfg.scale_max_step), cfg.scale_max_step)
        lim = math.log(cfg.scale_max_correction)
        new = min(max(math.log(self._scale_corr) + step, -lim), lim)
        r = math.exp(new) / self._scale_corr
        if r == 1.0:
            return
        self._scale_corr *= r
        # Keep the state consistent with the new scale: lateral lengths scale with r, K with 1/r.
        d = np.array([r, r, 1.0, 1.0 / r, r, 1.0])
        self._x = self._x * d
        self._P = self._P * (d[:, None] * d)

    # -- reporting ---------------------------------------------------------------------------

    def _fits_from_state(self, x: np.ndarray, geometry: RoadGeometry) -> tuple[Fit, Fit]:
        s = geometry.m_per_px * self._scale_corr
        kw = {"m_per_px": s, "camera_x_px": float(geometry.camera_x_px), "y0_px": float(geometry.bev_size[1] - 1)}
        off, _rate, head, curv, width, spread = x.tolist()
        half_w, half_s = 0.5 * width, 0.5 * spread
        left = line_to_px((-off - half_w, head - half_s, curv), **kw)
        right = line_to_px((-off + half_w, head + half_s, curv), **kw)
        return left, right

    def _report(self, status, accepted, geometry, rejected, events) -> TrackedLane:
        cfg = self.cfg
        s = geometry.m_per_px * self._scale_corr
        types = (self._types[0].kind, self._types[1].kind)
        if status == "lost":
            self._departure.clear()
            return TrackedLane(
                status=status, left_fit=None, right_fit=None, left_measured=False, right_measured=False,
                left_type=types[0], right_type=types[1], offset_m=None, offset_rate_mps=None,
                heading_rad=None, curvature_per_m=None, radius_m=None, lane_width_m=None,
                time_to_crossing_s=None, direction=self._direction.update(None),
                departure=Departure.NONE, confidence=0.0, rejected=tuple(rejected), events=tuple(events),
                m_per_px=s, frames_predicted=self._n_predicted,
            )
        x = self._x
        left, right = self._fits_from_state(x, geometry)
        slope = float(x[HEAD])
        curvature = float(x[CURV]) / (1.0 + slope * slope) ** 1.5
        radius = math.inf if abs(curvature) < cfg.straight_curvature_per_m else 1.0 / abs(curvature)
        departure, ttc = self._departure.update(float(x[OFF]), float(x[RATE]), float(x[WIDTH]))
        if status == "measured":
            conf = 0.75 + 0.25 * min(1.0, self._n_measured / 5.0)
        elif status == "partial":
            conf = cfg.confidence_partial
        else:
            conf = cfg.confidence_predicted * (1.0 - (self._n_predicted - 1) / max(cfg.max_predicted_frames, 1))
        return TrackedLane(
            status=status, left_fit=left, right_fit=right,
            left_measured=bool(accepted[0]), right_measured=bool(accepted[1]),
            left_type=types[0], right_type=types[1],
            offset_m=float(x[OFF]), offset_rate_mps=float(x[RATE]), heading_rad=math.atan(slope),
            curvature_per_m=curvature, radius_m=radius, lane_width_m=float(x[WIDTH]),
            time_to_crossing_s=ttc,
            direction=self._direction.update(curvature if self._ahead_k is None else self._ahead_k),
            departure=departure, confidence=float(min(max(conf, 0.0), 1.0)),
            rejected=tuple(rejected), events=tuple(events), m_per_px=s, frames_predicted=self._n_predicted,
        )
