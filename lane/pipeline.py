"""The lane pipeline: road geometry + single-frame measurement + one tracker.

``LanePipeline.process`` takes the frames of one video in order:

1. Geometry. The vanishing point (VP) is voted from line segments on the first
   ``warmup_frames`` frames (each blended into the previous estimate), and again every
   ``reestimate_every`` frames while no track aims the view. When a fresh estimate gives
   no lane pair, a short search over horizon rows picks the one that makes the two
   measured lines parallel; when a fresh start measures both lines, the view is re-aimed
   at the VP of those two lines (a single still needs no earlier frames). While tracking,
   the median VP of the tracked lines over ``line_vp_samples`` frames re-aims the view.
2. Measurement (``lines.detect.measure_lane``): a band search around the tracker's prediction
   when it has one, histogram + sliding windows otherwise.
3. Tracking (``tracking.tracker.LaneTracker``): decides what is reported (measured, partial,
   predicted or lost) and the metric values; the pipeline maps its fits to image px.
"""

from __future__ import annotations

import functools
from collections import deque
from pathlib import Path

import cv2
import numpy as np

from .config import LaneConfig
from .geometry.horizon import estimate_geometry, vanishing_point_from_lines
from .geometry.road import RoadGeometry, build_geometry, line_image_xy
from .io.yuv import I420Frame, as_bgr, frame_size
from .lines.detect import measure_lane
from .markings.width import marking_lane_width
from .result import FrameResult, Line, LineMeasurement
from .tracking.ahead import AheadTracker
from .tracking.tracker import LaneTracker, TrackedLane


def check_frame(frame: object) -> np.ndarray | I420Frame:
    """Return ``frame`` as an (H, W, 3) uint8 BGR array, or raise ValueError naming it.

    Grayscale (H, W) / (H, W, 1) and BGRA (H, W, 4) are converted; an ``I420Frame`` (a
    decoded video frame) is used as it is.
    """
    if isinstance(frame, I420Frame):
        return frame
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"`frame` must be an (H, W, 3) uint8 BGR array, got {type(frame).__name__}")  # noqa: TRY004 (the agreed contract: ValueError for every bad frame)
    if frame.dtype != np.uint8:
        raise ValueError(f"`frame` must be an (H, W, 3) uint8 BGR array, got dtype {frame.dtype}")
    if frame.ndim not in (2, 3):
        raise ValueError(f"`frame` must be an (H, W, 3) uint8 BGR array, got {frame.ndim} dimensions")
    if frame.size == 0:
        raise ValueError(f"`frame` must be a non-empty (H, W, 3) uint8 BGR array, got shape {frame.shape}")
    if frame.ndim == 2 or frame.shape[2] == 1:
        return cv2.cvtColor(np.ascontiguousarray(frame.reshape(frame.shape[:2])), cv2.COLOR_GRAY2BGR)
    if frame.shape[2] == 4:
        return cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_BGRA2BGR)
    if frame.shape[2] != 3:
        raise ValueError(f"`frame` must be an (H, W, 3) uint8 BGR array, got {frame.shape[2]} channels")
    return np.ascontiguousarray(frame)


class LanePipeline:
    """Process the frames of one video in order; see the module docstring.

    Parameters
    ----------
    config : LaneConfig, optional
        Defaults work on any camera and resolution.
    fps : float
        Frame rate of the video, for the tracker's time steps (25 when unknown).
    """

    def __init__(self, config: LaneConfig | None = None, *, fps: float = 25.0):
        self.config = config or LaneConfig()
        self.fps = float(fps) if fps and fps > 0 else 25.0
        self._tracker = LaneTracker(self.config.tracking)
        self._ahead = AheadTracker(self.config)   # issue 12: vehicle ahead, ego speed, far field
        self.reset()

    @classmethod
    def from_file(cls, path: str | Path, **kwargs) -> LanePipeline:
        return cls(LaneConfig.from_file(path), **kwargs)

    @property
    def geometry(self) -> RoadGeometry | None:
        """The current road geometry (None before the first frame)."""
        return self._geometry

    def reset(self) -> None:
        """Forget the geometry and the tracking state (new video)."""
        self._index = 0
        self._geometry: RoadGeometry | None = None
        self._since_estimate = 0
        self._line_vps: deque[tuple[float, float]] = deque(maxlen=max(1, self.config.geometry.line_vp_samples))
        self._aimed_by_lines = False
        self._tracker.reset()
        self._ahead.reset()

    def _update_geometry(self, frame) -> RoadGeometry:
        w, h = frame_size(frame)
        g = self._geometry
        gcfg = self.config.geometry
        if g is not None and tuple(g.image_size) != (w, h):
            g = None                      # new frame size: a different camera
            self._tracker.reset()
            self._line_vps.clear()
            self._aimed_by_lines = False
        # Once the tracked lines have aimed the view, they keep it aimed (see _aim_from_lines);
        # segment votes then only run when the track is lost for good.
        tracking = any(f is not None for f in self._tracker.predicted_fits())
        periodic = self._since_estimate >= gcfg.reestimate_every and not (self._aimed_by_lines and tracking)
        due = (
            g is None
            or (self._index < gcfg.warmup_frames and not self._aimed_by_lines)
            or periodic
            or (g.source == "default" and self._since_estimate >= gcfg.warmup_frames)
        )
        if due:
            measure = functools.partial(marking_lane_width, cfg=gcfg, tcfg=self.config.threshold)
            g = estimate_geometry(as_bgr(frame), cfg=gcfg, previous=g, measure_width=measure)
            self._since_estimate = 0
        else:
            self._since_estimate += 1
        self._geometry = g
        return g

    def process(self, frame: np.ndarray, *, dt_s: float | None = None) -> FrameResult:
        """Measure and track the lane in the next frame.

        Parameters
        ----------
        frame : ndarray (H, W, 3) uint8, BGR (also (H, W), (H, W, 1) gray or (H, W, 4) BGRA),
            or an ``I420Frame`` (video frames straight from the decoder)
        dt_s : float, optional
            Time since the previous frame, s; default 1 / fps.

        Returns
        -------
        FrameResult

        Raises
        ------
        ValueError
            When ``frame`` is not an image array (the message names ``frame``).
        """
        frame = check_frame(frame)
        w, h = frame_size(frame)
        geometry = self._update_geometry(frame)
        just_estimated = self._since_estimate == 0
        if geometry.source == "default" and just_estimated:
            geometry = self._pitch_from_lines(frame, geometry)
        index = self._index
        self._index += 1
        prior = self._tracker.predicted_fits(geometry)  # mapped into this view if it was re-aimed
        debug = self.config.search.debug
        meas = measure_lane(frame, geometry, config=self.config, prior=prior, debug=debug)
        fresh = prior[0] is None and prior[1] is None and not self._aimed_by_lines and geometry.source != "config"
        if fresh and not meas.found_both and just_estimated and geometry.source == "auto":
            # The segment VP gave no lane pair: let the lines themselves choose the horizon.
            searched = self._pitch_from_lines(frame, geometry)
            if searched is not geometry:
                geometry = searched
                meas = measure_lane(frame, geometry, config=self.config, prior=prior, debug=debug)
        if fresh and meas.found_both:
            geometry, meas = self._aim_at_measured_lines(frame, geometry, meas)
        dt = (1.0 / self.fps) if dt_s is None else float(dt_s)
        far = self._ahead.far_curvature(frame, geometry, prior)   # issue 12: the road beyond the view
        lane = self._tracker.update(meas, geometry=geometry, dt_s=dt,
                                    ahead_curvature_per_m=None if far is None else far.curvature_per_m)
        result = self._result(index, (w, h), geometry, meas.left, meas.right, lane, meas.debug)
        scale = lane.m_per_px / geometry.m_per_px if lane.m_per_px else 1.0
        result = self._ahead.update(frame, geometry, result, dt_s=dt, far=far, scale=scale)   # issue 12: vehicle, speed
        if lane.status == "measured" and geometry.source != "config":
            self._aim_from_lines(lane, geometry)
        return result

    def _pitch_from_lines(self, frame, geometry: RoadGeometry) -> RoadGeometry:
        """No (usable) VP from line segments: search the horizon row whose view makes the
        two measured lines parallel at a plausible lane width.

        Only the true horizon makes road-parallel lines parallel in the bird's-eye view,
        so this needs no segment votes, just the two lines. Coarse rows first, then the
        neighbours of the best one (``fallback_horizon_step``); a row wins only when its
        lines are parallel within ``fallback_max_spread``. Runs only on frames where a
        fresh estimate gave no lane pair (a few measurements, a few ms each).
        """
        w, h = geometry.image_size
        gcfg = self.config.geometry
        # An estimated VP keeps its column (the road's direction); a default one is centred.
        vx = geometry.vanishing_point[0] if geometry.source == "auto" else 0.5 * w
        tried: dict[float, tuple[float, RoadGeometry | None]] = {}

        def spread(vy_frac: float) -> float:
            if vy_frac in tried:
                return tried[vy_frac][0]
            tried[vy_frac] = (np.inf, None)
            try:
                g = build_geometry((w, h), (vx, vy_frac * h), cfg=gcfg, bottom_y=geometry.bottom_y,
                                   lane_width_px=gcfg.override_lane_width_frac * w or None, source="auto")
            except ValueError:
                return np.inf
            meas = measure_lane(frame, g, config=self.config, debug=False)
            if not meas.found_both:
                return np.inf
            y0 = g.bev_size[1] - 1.0
            slopes = [2 * lm.bev_fit[0] * y0 + lm.bev_fit[1] for lm in (meas.left, meas.right)]
            xs = [(lm.bev_fit[0] * y0 + lm.bev_fit[1]) * y0 + lm.bev_fit[2] for lm in (meas.left, meas.right)]
            width_m = (xs[1] - xs[0]) * g.m_per_px
            if not self.config.tracking.width_min_m <= width_m <= self.config.tracking.width_max_m:
                return np.inf
            tried[vy_frac] = (abs(slopes[1] - slopes[0]), g)
            return tried[vy_frac][0]

        coarse = min(gcfg.fallback_horizon_fracs, key=spread)
        if np.isfinite(spread(coarse)):
            step = gcfg.fallback_horizon_step
            min((coarse - step, coarse, coarse + step), key=spread)
        score, best = min(tried.values(), key=lambda t: t[0])
        if best is None or score > gcfg.fallback_max_spread:
            return geometry
        self._geometry = best
        return best

    def _aim_at_measured_lines(self, frame, geometry: RoadGeometry, meas):
        """On a fresh start, re-aim the view at the VP of the two lines just measured.

        A single still has no track to learn from; its own two lines are the best VP
        evidence (segment votes are easily pulled by clutter). The frame is measured once
        more in the re-aimed view, which is kept when both lines are found again.
        """
        vp = vanishing_point_from_lines(meas.left.bev_fit, meas.right.bev_fit, geometry)
        if vp is None or geometry.source == "config":
            return geometry, meas
        w = geometry.image_size[0]
        shift = float(np.hypot(vp[0] - geometry.vanishing_point[0], vp[1] - geometry.vanishing_point[1]))
        if shift < self.config.geometry.line_vp_min_shift_frac * w:
            return geometry, meas
        try:
            aimed = build_geometry(
                geometry.image_size, vp, cfg=self.config.geometry, bottom_y=geometry.bottom_y,
                lane_width_px=geometry.lane_width_px, source="auto",
            )
        except ValueError:
            return geometry, meas
        again = measure_lane(frame, aimed, config=self.config, prior=None, debug=self.config.search.debug)
        if not again.found_both:
            return geometry, meas
        self._geometry = aimed
        return aimed, again

    def _aim_from_lines(self, lane: TrackedLane, geometry: RoadGeometry) -> None:
        """Re-aim the bird's-eye view at the VP where the tracked lane lines meet.

        The median over ``line_vp_samples`` measured frames replaces the segment-vote VP
        (the lines are the best evidence of the road's own direction); the geometry is
        rebuilt only when it moved, so the remap tables are not rebuilt every frame.
        """
        vp = vanishing_point_from_lines(lane.left_fit, lane.right_fit, geometry)
        if vp is None:
            return
        self._line_vps.append(vp)
        gcfg = self.config.geometry
        if len(self._line_vps) < self._line_vps.maxlen:
            return
        med = np.median(np.asarray(self._line_vps), axis=0)
        self._line_vps.clear()
        w = geometry.image_size[0]
        if float(np.hypot(*(med - np.asarray(geometry.vanishing_point)))) < gcfg.line_vp_min_shift_frac * w:
            self._aimed_by_lines = True
            return
        try:
            self._geometry = build_geometry(
                geometry.image_size, (float(med[0]), float(med[1])), cfg=gcfg, bottom_y=geometry.bottom_y,
                lane_width_px=geometry.lane_width_px, source="auto",
            )
            self._aimed_by_lines = True
        except ValueError:
            return

    def _result(
        self, index, size, geometry, meas_left: LineMeasurement | None, meas_right, lane: TrackedLane, debug
    ) -> FrameResult:
        base = {"frame_index": index, "image_size": size, "image_from_bev": geometry.image_from_bev, "debug": debug}
        if not lane.detected or lane.left_fit is None or lane.right_fit is None:
            return FrameResult(**base)
        ahead = self.config.geometry.draw_ahead_m
        lines = []
        for fit, measured, ltype, lm in (
            (lane.left_fit, lane.left_measured, lane.left_type, meas_left),
            (lane.right_fit, lane.right_measured, lane.right_type, meas_right),
        ):
            lines.append(
                Line(
                    bev_fit=tuple(float(v) for v in fit),
                    image_xy=line_image_xy(fit, geometry, ahead_m=ahead),
                    n_pixels=int(lm.n_pixels) if (measured and lm is not None) else 0,
                    line_type=ltype,
                    measured=bool(measured),
                )
            )
        return FrameResult(
            **base,
            detected=True,
            measured=lane.status == "measured",
            left=lines[0],
            right=lines[1],
            radius_m=lane.radius_m,
            curvature_per_m=lane.curvature_per_m,
            offset_m=lane.offset_m,
            lane_width_m=lane.lane_width_m,
            heading_rad=lane.heading_rad,
            time_to_crossing_s=lane.time_to_crossing_s,
            direction=lane.direction,
            departure=lane.departure,
            confidence=float(lane.confidence),
            status=lane.status,
        )


__all__ = ["LanePipeline", "check_frame"]
