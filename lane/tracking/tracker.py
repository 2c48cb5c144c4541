"""Lane tracking across frames: the one stateful object for time.

The pipeline owns one ``LaneTracker`` per video and calls it once per frame, in order::

    tracker = LaneTracker(cfg.tracking)
    prior_left, prior_right = tracker.predicted_fits()     # bird's-eye px fits or (None, None)
    meas = measure_lane(bev_mask, prior=...)                # LaneMeasurement (single frame)
    lane = tracker.update(meas, geometry=geometry, dt_s=1 / fps)   # TrackedLane (frozen)
    tracker.reset()                                         # new video

``predicted_fits()`` is the prior for ``search_around``; ``(None, None)`` means the track is
lost (or not started) and the pipeline must run a fresh window search. The state, its
Kalman filter and the metre scale are ``tracking.model``; direction, departure and line
type are ``tracking.votes``.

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
"""

from __future__ import annotations

import math

import numpy as np

from ..config import TrackingConfig
from ..geometry.road import RoadGeometry
from ..result import Departure, FrameStatus, LaneMeasurement
from .model import (
    CURV,
    EYE,
    H_BOTH,
    HEAD,
    N_STATE,
    OFF,
    RATE,
    SPREAD,
    WIDTH,
    Fit,
    TrackedLane,
    check_update,
    fits_from_state,
    kalman_correct,
    lane_cost,
    line_to_metres,
    measurement_noise,
    pair_problems,
    prior_scale_ratio,
    process_noise,
    rescaled,
    rescaled_candidate,
    scale_ratio,
    state_in_view,
    transition,
)
from .votes import DepartureMonitor, DirectionVote, LineTypeVote, voting_curvature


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
        self._fq: tuple[np.ndarray, np.ndarray, np.ndarray] = (EYE, EYE, EYE)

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
            mapped = state_in_view(x, view, geometry, scale_corr=self._scale_corr)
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
            Curvature of the road beyond the near field (``lines.farfield``); when given and
            stronger than the curvature at the car, the direction is voted with it (a curve ahead).

        Returns
        -------
        TrackedLane
        """
        check_update(meas, geometry, dt_s)
        self._ahead_k = ahead_curvature_per_m
        if self._geometry is not None and geometry is not self._geometry and self._x is not None:
            self._rebase(self._geometry, geometry)
        self._geometry = geometry
        if dt_s > 0:
            self._last_dt = float(dt_s)
        rejected: list[str] = []
        events: list[str] = []
        cand = self._candidates(meas, geometry, rejected)
        lms = [meas.left, meas.right]
        if self._x is not None:
            accepted, cand, lms = self._follow(cand, lms, float(dt_s), rejected, events)
        else:
            accepted = self._acquire(cand, rejected, events)
        status = self._status(accepted, events)
        self._count(status, accepted, lms, events)
        if status is FrameStatus.MEASURED:
            self._refine_scale(cand[0][0], cand[1][0])
        return self._report(status, accepted, geometry, rejected, events)

    def _candidates(self, meas: LaneMeasurement, geometry: RoadGeometry, rejected: list[str]) -> list:
        """The measured lines as candidates ``((C, B, K) m, their variances, coverage,
        extent as a fraction of the view height)``; invalid fits count as missing."""
        s = geometry.m_per_px * self._scale_corr
        cx = float(geometry.camera_x_px)
        y0 = float(geometry.bev_size[1] - 1)
        bev_h = float(max(geometry.bev_size[1], 1))
        # Plain float tuples: element-wise numpy on 3-vectors costs more than it saves.
        cand: list[tuple[tuple[float, float, float], tuple[float, float, float], float, float] | None] = [None, None]
        for i, (name, lm) in enumerate((("left", meas.left), ("right", meas.right))):
            if lm is None:
                continue
            if len(lm.bev_fit) != 3 or not all(map(math.isfinite, lm.bev_fit)):
                rejected.append(f"{name}: invalid fit")
                continue
            z = line_to_metres(lm.bev_fit, m_per_px=s, camera_x_px=cx, y0_px=y0)
            var, ext = measurement_noise(lm, y0, bev_h, self.cfg)
            cand[i] = (z, var, float(lm.coverage), ext)
        return cand

    def _follow(self, cand, lms, dt: float, rejected: list[str], events: list[str]):
        """One step of an existing track: predict, gate, re-acquire or correct, follow a
        lane change; return ``(accepted, cand, lms)`` (re-labelled after a lane change)."""
        cfg = self.cfg
        self._predict(dt)
        self._maybe_lane_change(cand, events)
        accepted = self._gate(cand, rejected)
        pair_ok = cand[0] is not None and cand[1] is not None and not pair_problems(cand[0], cand[1], cfg)
        if pair_ok and not all(accepted):
            self._reject_streak += 1
            # A refused pair replaces the track when it is at least as lane-like (width
            # near nominal, lines parallel) as the track, or when it simply persists.
            zl, zr = cand[0][0], cand[1][0]
            new_cost = lane_cost(zr[0] - zl[0], zr[1] - zl[1], cfg)
            old_cost = lane_cost(self._x[WIDTH], self._x[SPREAD], cfg)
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
            return [False, accepted[0]], [None, cand[0]], [None, lms[0]]
        if j > 0:
            return [accepted[1], False], [cand[1], None], [lms[1], None]
        return accepted, cand, lms

    def _status(self, accepted: list[bool], events: list[str]) -> FrameStatus:
        """This frame's status; drops the track after ``max_predicted_frames`` bridged frames."""
        if self._x is None:
            return FrameStatus.LOST
        if all(accepted):
            return FrameStatus.MEASURED
        if any(accepted):
            return FrameStatus.PARTIAL
        self._n_predicted += 1
        if self._n_predicted > self.cfg.max_predicted_frames:
            self._x = self._P = None
            events.append("lost")
            return FrameStatus.LOST
        return FrameStatus.PREDICTED

    def _count(self, status: FrameStatus, accepted: list[bool], lms, events: list[str]) -> None:
        """Bookkeeping after a frame: streaks, unseen sides, line-type evidence."""
        if any(accepted):
            self._n_predicted = 0
        self._n_measured = self._n_measured + 1 if status is FrameStatus.MEASURED else 0
        if "acquired (one line)" not in events:
            self._missed = [0 if accepted[i] else self._missed[i] + 1 for i in range(2)]
        else:  # the other side was never seen: search for it afresh at once
            self._missed = [0 if accepted[i] else self.cfg.prior_drop_frames for i in range(2)]
        for i, lm in enumerate(lms):
            if accepted[i] and lm is not None:
                self._types[i].add(lm.coverage, self.cfg)

    # -- Kalman filter -----------------------------------------------------------------------

    def _F(self, dt: float) -> np.ndarray:
        # dt is the same every frame of a video: build F and Q once per distinct dt.
        if dt == self._fq_dt:
            return self._fq[0]
        F = transition(dt, self.cfg)
        self._fq_dt, self._fq = dt, (F, process_noise(dt, self.cfg), F.T.copy())
        return F

    def _predict(self, dt: float) -> None:
        F = self._F(dt)
        _, Q, Ft = self._fq
        self._x = F @ self._x
        self._P = F @ self._P @ Ft + Q

    def _correct(self, cand, accepted) -> None:
        self._x, self._P = kalman_correct(self._x, self._P, cand, accepted)

    # -- acquisition, gating -----------------------------------------------------------------

    def _init_from(self, cand, use: list[bool], *, width_sd_m: float, spread_sd: float) -> None:
        """Start a track: a vague prior corrected by the chosen lines (proper weighting).

        With both lines, offset/width/heading/spread follow exactly and the curvature is the
        variance-weighted mean of the two fits; with one line the width (and spread) come
        from the prior around the nominal lane.
        """
        x = np.zeros(N_STATE)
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
            problems = pair_problems(cl, cr, self.cfg)
            if not problems:
                self._init_pair(cl, cr)
                events.append("acquired")
                return [True, True]
            rejected.append("pair: " + "; ".join(problems))
        if not cfg.acquire_single_line:
            return [False, False]
        # A lone line (or the better line of an implausible pair) may start a track when it
        # looks like a real marking: long, well covered, a half-lane or so beside the camera.
        # On a view with the prior scale a line out of bounds may be in them at another
        # plausible camera height (prior_scale_ratio); the track then starts at that scale.
        bounds = (0.5 * cfg.width_min_m - cfg.camera_outside_m, 0.5 * cfg.width_max_m + cfg.camera_outside_m)
        best, best_cov, best_r = None, -1.0, 1.0
        for i, c in enumerate(cand):
            if c is None:
                continue
            name = ("left", "right")[i]
            outward = -c[0][0] if i == 0 else c[0][0]  # > 0 when on its own side of the camera
            r = prior_scale_ratio(outward, bounds, self._geometry if cfg.single_prior_scale else None)
            if c[2] < cfg.single_min_coverage or c[3] < cfg.single_min_extent:
                rejected.append(f"{name}: too patchy to start a track alone (coverage {c[2]:.2f}, extent {c[3]:.2f})")
            elif r is None:
                rejected.append(f"{name}: at {c[0][0]:+.2f} m, not where a lane line starts")
            elif c[2] > best_cov:
                best, best_cov, best_r = i, c[2], r
        if best is None:
            return [False, False]
        self._scale_corr *= best_r
        self._init_single(best, rescaled_candidate(cand[best], best_r))
        events.append("acquired (one line)")
        return [best == 0, best == 1]

    def _gate(self, cand, rejected: list[str]) -> list[bool]:
        cfg = self.cfg
        ok = [False, False]
        maha = [0.0, 0.0]
        # Predicted (C, B, K) of both lines and their prior variances, in one go (plain floats
        # below: element-wise numpy on 3-vectors costs more than it saves).
        zp_all = (H_BOTH @ self._x).tolist()
        pv_all = ((H_BOTH @ self._P) * H_BOTH).sum(axis=1).tolist()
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
            problems = pair_problems(cand[0], cand[1], self.cfg, tracked=self._x)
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
        x = state_in_view(self._x, old, new, scale_corr=self._scale_corr)
        if x is not None:
            self._x = x

    def _refine_scale(self, zl: tuple[float, float, float], zr: tuple[float, float, float]) -> None:
        r = scale_ratio(self._x, self._scale_corr, zl, zr, self.cfg)
        if r != 1.0:
            self._scale_corr *= r
            self._x, self._P = rescaled(self._x, self._P, r)

    # -- reporting ---------------------------------------------------------------------------

    def _fits_from_state(self, x: np.ndarray, geometry: RoadGeometry) -> tuple[Fit, Fit]:
        return fits_from_state(x, geometry, geometry.m_per_px * self._scale_corr)

    def _report(self, status, accepted, geometry, rejected, events) -> TrackedLane:
        cfg = self.cfg
        s = geometry.m_per_px * self._scale_corr
        types = (self._types[0].kind, self._types[1].kind)
        if status is FrameStatus.LOST:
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
        if status is FrameStatus.MEASURED:
            conf = 0.75 + 0.25 * min(1.0, self._n_measured / 5.0)
        elif status is FrameStatus.PARTIAL:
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
            direction=self._direction.update(voting_curvature(curvature, self._ahead_k)),
            departure=departure, confidence=float(min(max(conf, 0.0), 1.0)),
            rejected=tuple(rejected), events=tuple(events), m_per_px=s, frames_predicted=self._n_predicted,
        )
