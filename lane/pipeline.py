"""The lane pipeline: the README's stages, one frame at a time, with two small states.

``LanePipeline.process`` takes the frames of one video in order:

1. Road geometry (``geometry.state.RoadView``): estimated from segment votes during the
   warm-up and when due, re-aimed at the lines' own vanishing point on a fresh start and
   while tracking.
2. Marking mask (``markings``) and 3. line search (``lines``), both inside
   ``lines.detect.measure_lane``: a band search around the tracker's prediction when it
   has one, histogram + sliding windows otherwise.
4. Tracking and 5. decisions (``tracking.tracker.LaneTracker`` with its votes): what is
   reported (measured, partial, predicted or lost) and the metric values; the pipeline
   maps the tracked fits to image px.
6. Drawing (``render.hud``) is the caller's: ``lane.annotate`` draws each result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import LaneConfig
from .geometry.road import RoadGeometry, line_image_xy
from .geometry.smear import frame_box_smear
from .geometry.state import RoadView
from .io.blocks import deblocked
from .io.desmear import desmeared
from .io.frames import as_frame
from .lines.detect import measure_lane, road_blur_px
from .markings.threshold import deblock_grid, denoise_share, denoised_frame, least_clipped_frame
from .markings.width import marking_lane_width
from .result import FrameResult, FrameStatus, Line, LineMeasurement
from .tracking.ahead import AheadTracker
from .tracking.model import TrackedLane
from .tracking.tracker import LaneTracker


def _blur_cadence(blur_px: float, sharp_px: float, tcfg) -> int:
    """Frames until a video's frame blur is measured again: ``frame_denoise_every`` from
    ``blur_idle_below`` of the paint test's sharp reference up, ``blur_idle_every`` below
    (such a blur changes nothing: ``markings.threshold.blurred_paint_config`` and
    ``paint_spread_px`` follow only a blur above the reference)."""
    idle = blur_px < tcfg.blur_idle_below * sharp_px
    return max(1, tcfg.blur_idle_every if idle else tcfg.frame_denoise_every)


def _streak_cadence(streak: tuple[float, float], tcfg) -> int:
    """Frames until a video's streak is measured again: ``desmear_every`` while one is taken
    out, ``desmear_idle_every`` after a measurement found none."""
    return max(1, tcfg.desmear_every if streak[0] > 0 else tcfg.desmear_idle_every)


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
        self._view = RoadView(
            self.config,
            measure=self._measure,
            measure_width=self._measure_width,
        )
        self._ahead = AheadTracker(self.config)   # issue 12: vehicle ahead, ego speed, far field
        self.reset()

    @classmethod
    def from_file(cls, path: str | Path, **kwargs) -> LanePipeline:
        return cls(LaneConfig.from_file(path), **kwargs)

    @property
    def geometry(self) -> RoadGeometry | None:
        """The current road geometry (None before the first frame)."""
        return self._view.geometry

    def reset(self) -> None:
        """Forget the geometry and the tracking state (new video)."""
        self._index = 0
        self._denoise = 0.0   # the share of the frame denoise, re-measured every few frames
        self._blocks = (((0, 0.0), (0, 0.0)), (0.0, 0.0))   # the block grid's deblock (deblock_grid), likewise
        self._blur = None     # the frame's edge blur (frame px) the paint test follows, likewise (None: due)
        self._unsmeared = None   # this frame before its streak was taken out (None: no streak)
        self._blur_due = 0    # the frame index the blur is next measured on (_blur_cadence)
        self._streak = (0.0, 0.0)   # the streak (length px, direction rad) taken out of the frames, likewise
        self._fresh = (None, {})    # this frame's prior-free measurements by view (``_measure``)
        self._streak_due = 0  # the frame index the streak is next measured on (_streak_cadence)
        self._view.reset()
        self._tracker.reset()
        self._ahead.reset()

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
        raw = as_frame(frame)     # the one check, and the one frame type from here on
        # the lane stages see a JPEG's block-grid steps and low-light sensor noise smoothed (a
        # clean frame as it is); the vehicle and speed stages the frame itself (the road's fine
        # texture is what speed tracks)
        size = raw.size
        index = self._index
        self._index += 1
        changed = self._view.camera_changed(size)
        if changed:
            self._tracker.reset()
            self._ahead.reset()
        if changed or index % max(1, self.config.threshold.frame_denoise_every) == 0:
            self._denoise = denoise_share(raw, cfg=self.config.threshold)
            self._blocks = deblock_grid(raw, cfg=self.config.threshold)
            # defocus follows the lens and the focus, not the frame: measured as the noise is, by
            # the first view this frame is measured in (above its hood: ``_measure``), less often
            # while it is well below the blur the paint test follows (``_blur_cadence``)
            if changed or index >= self._blur_due:
                self._blur = None
        if changed or index >= self._streak_due:
            self._streak = self._frame_streak(raw)
            self._streak_due = index + _streak_cadence(self._streak, self.config.threshold)
        # the block-grid steps out first (io.blocks): they are the coder's, not the road's
        frame = deblocked(raw, self._blocks[0], max_step=self._blocks[1])
        frame = denoised_frame(frame, cfg=self.config.threshold, share=self._denoise)
        # a streak (motion blur, shake) taken out along its direction, where one is measured
        smeared = frame
        frame = desmeared(frame, *self._streak, reg=self.config.threshold.desmear_reg)
        # the inverse gives edges their steepness back, not a few-cm dot's contrast: the dot
        # test reads the blur a dot suffered on the frame as it came (markings.cues._dot_blur_px)
        self._unsmeared = smeared if frame is not smeared else None
        # an over-exposed frame's lane stages see its least-clipped channel (a frame not clipped as it is)
        frame = least_clipped_frame(frame, cfg=self.config.threshold)
        self._fresh = (frame, {})   # measurements are kept for this frame only (a reused buffer is a new frame)
        # 1. road geometry
        geometry = self._view.update(frame, index=index, tracking=self._tracker.is_tracking)
        # 2.-3. marking mask and line search (around the prediction, mapped into this view)
        prior = self._tracker.predicted_fits(geometry)
        meas = self._measure(frame, geometry, prior=prior, debug=self.config.search.debug)
        if prior[0] is None and prior[1] is None:
            geometry, meas = self._view.fresh_start(frame, geometry, meas)
        # 4.-5. tracking and the decisions (direction, departure, line types)
        dt = (1.0 / self.fps) if dt_s is None else float(dt_s)
        far = self._ahead.far_curvature(frame, geometry, prior)   # issue 12: the road beyond the view
        lane = self._tracker.update(meas, geometry=geometry, dt_s=dt,
                                    ahead_curvature_per_m=None if far is None else far.curvature_per_m)
        self._view.follow(lane, geometry)   # the tracked lines aim the next frame's view
        result = self._result(index, size, geometry, meas.left, meas.right, lane, meas.debug,
                              fresh=prior[0] is None and prior[1] is None)
        # issue 12: the vehicle ahead, the car's own speed, the headway
        scale = lane.m_per_px / geometry.m_per_px if lane.m_per_px else 1.0
        # (6., drawing, is the caller's: lane.render.hud)
        return self._ahead.update(raw, geometry, result, dt_s=dt, far=far, scale=scale)

    def _frame_streak(self, frame) -> tuple[float, float]:
        """(length px, image direction rad) of the streak ``frame``'s road rows are smeared by
        (``geometry.smear.frame_box_smear``, on the rows the VP is looked for in), (0, 0): none."""
        tcfg = self.config.threshold
        if not tcfg.desmear:
            return 0.0, 0.0
        top = int(self.config.geometry.vp_search_top_frac * frame.size[1])
        return frame_box_smear(frame.gray(top), sharp_anisotropy_frac=self.config.geometry.vp_smear_sharp_frac,
                               max_frac=tcfg.desmear_max_frac, agree=tuple(tcfg.desmear_agree),
                               min_prominence=tcfg.desmear_min_prominence)

    def _measure(self, frame, geometry: RoadGeometry, *, prior=None, debug: bool = False):
        """``measure_lane`` with this video's config and its frame blur (``road_blur_px``).

        A measurement without a prior is a function of the frame and the view alone, and a
        still's searches ask for some views twice (the horizon search's winning row again by
        the fresh start, the frame's own view after the search ran in ``RoadView.update``):
        those of the frame being processed are kept by view and handed out again."""
        if self._blur is None:
            sharp = self.config.threshold.cue_sharp_blur_frac * frame.size[0]   # the paint test's reference
            self._blur = road_blur_px(frame, geometry.bottom_y, config=self.config, sharp_px=sharp)
            self._blur_due = self._index - 1 + _blur_cadence(self._blur, sharp, self.config.threshold)
        if prior is not None and (prior[0] is not None or prior[1] is not None):
            return measure_lane(frame, geometry, config=self.config, prior=prior, debug=debug, blur_px=self._blur,
                                unsmeared=self._unsmeared)
        if self._fresh[0] is not frame:
            self._fresh = (frame, {})
        key = (geometry, bool(debug))       # a view is keyed by identity (RoadGeometry has eq=False)
        seen = self._fresh[1]
        if key not in seen:
            seen[key] = measure_lane(frame, geometry, config=self.config, prior=None, debug=debug, blur_px=self._blur,
                                     unsmeared=self._unsmeared)
        return seen[key]

    def _measure_width(self, frame_bgr, geometry: RoadGeometry) -> float | None:
        """``markings.width.marking_lane_width`` with this video's config (the frame's own
        unsmeared copy for the dots' weak test, as ``_measure`` hands it on)."""
        return marking_lane_width(frame_bgr, geometry, cfg=self.config.geometry, tcfg=self.config.threshold,
                                  unsmeared=self._unsmeared)

    def _result(
        self, index, size, geometry, meas_left: LineMeasurement | None, meas_right, lane: TrackedLane, debug,
        *, fresh: bool = False,
    ) -> FrameResult:
        base = {"frame_index": index, "image_size": size, "image_from_bev": geometry.image_from_bev, "debug": debug}
        if not lane.detected or lane.left_fit is None or lane.right_fit is None:
            return FrameResult(**base)
        ahead = self.config.geometry.draw_ahead_m
        # A fresh start's lines are one frame's fits: beyond their farthest measured row they go
        # on along its tangent. A tracked line's bend is the filter's, averaged over frames, and
        # its measured extent changes with every dash (the far end 15-35 % less steady so).
        tops = (_measured_tops(lane, meas_left, meas_right) if fresh and self.config.geometry.tangent_beyond_measured
                else (0.0, 0.0))
        lines = []
        for fit, measured, ltype, lm, top in (
            (lane.left_fit, lane.left_measured, lane.left_type, meas_left, tops[0]),
            (lane.right_fit, lane.right_measured, lane.right_type, meas_right, tops[1]),
        ):
            lines.append(
                Line(
                    bev_fit=tuple(float(v) for v in fit),
                    image_xy=line_image_xy(fit, geometry, ahead_m=ahead, far_y=top),
                    n_pixels=int(lm.n_pixels) if (measured and lm is not None) else 0,
                    line_type=ltype,
                    measured=bool(measured),
                )
            )
        return FrameResult(
            **base,
            detected=True,
            measured=lane.status is FrameStatus.MEASURED,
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


def _measured_tops(lane: TrackedLane, left: LineMeasurement | None, right: LineMeasurement | None) -> tuple[float, float]:
    """The farthest bird's-eye row each reported line was measured on (0, the view's far edge,
    when it was not): beyond it a line goes on along its tangent. A line drawn from the
    other at the lane width (``partial``) takes that line's row."""
    own = [float(lm.y_range[0]) if measured and lm is not None else None
           for measured, lm in ((lane.left_measured, left), (lane.right_measured, right))]
    return (own[0] if own[0] is not None else (own[1] or 0.0),
            own[1] if own[1] is not None else (own[0] or 0.0))


__all__ = ["LanePipeline"]
