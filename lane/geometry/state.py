"""The road geometry of one video as it settles: the small stateful object beside the tracker.

``RoadView`` owns the current ``RoadGeometry`` and decides when it changes:

- it is estimated from segment votes on the first ``warmup_frames`` frames (each blended
  into the previous estimate), and again every ``reestimate_every`` frames unless the
  tracked lines keep the view aimed;
- when a fresh estimate gives no lane pair, a short search over horizon rows finds the
  one that makes the two measured lines parallel (``_pitch_from_lines``: the zero of their
  signed spread, interpolated between rows), its scale from the marking width;
- on a fresh start that measures a lane, the view is re-aimed at the VP of those two
  lines (``fresh_start``): a single still needs no earlier frames; the pair is then
  measured on sub-pixel shifted grids and averaged (``_dithered``), so a view a pixel
  off gives the same lines;
- while tracking, the median VP of the tracked lines over ``line_vp_samples`` measured
  frames re-aims it (``follow``).

Measuring a frame is the lines stage's job: the view is handed a ``measure`` callable
(``lane.lines.detect.measure_lane`` with the config bound), and the lane width on marking
pixels likewise (``measure_width``), so geometry imports no later stage.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..config import LaneConfig
from ..result import FrameStatus
from .horizon import WidthMeasure, estimate_geometry, plausible_width, refined_width, vanishing_point_from_lines
from .road import RoadGeometry, build_geometry, image_from_bev_points

Measure = Callable[..., Any]
"""``measure(frame, geometry, *, prior=None, debug=False) -> LaneMeasurement``."""


class RoadView:
    """The geometry of one video's camera, re-estimated and re-aimed as frames come in.

    Parameters
    ----------
    config : LaneConfig
    measure : callable
        ``measure(frame, geometry, *, prior=None, debug=False) -> LaneMeasurement``.
    measure_width : callable, optional
        ``measure_width(frame_bgr, geometry) -> image px | None``, given to
        ``estimate_geometry``.
    """

    def __init__(self, config: LaneConfig, *, measure: Measure, measure_width: WidthMeasure | None = None):
        self.config = config
        self._measure = measure
        self._measure_width = measure_width
        self.reset()

    @property
    def geometry(self) -> RoadGeometry | None:
        """The current road geometry (None before the first frame)."""
        return self._geometry

    @property
    def just_estimated(self) -> bool:
        """The last ``update`` ran a fresh segment-vote estimate."""
        return self._since_estimate == 0

    def reset(self) -> None:
        """Forget the geometry (new video)."""
        self._geometry: RoadGeometry | None = None
        self._since_estimate = 0
        self._line_vps: deque[tuple[float, float]] = deque(maxlen=max(1, self.config.geometry.line_vp_samples))
        self._aimed_by_lines = False
        self._unscaled = None   # (rescaled view, the horizon search's own view) while a rescale awaits its re-aim

    def camera_changed(self, size: tuple[int, int]) -> bool:
        """Forget the geometry and return True when frames of ``size`` come from a new camera."""
        g = self._geometry
        if g is None or tuple(g.image_size) == tuple(size):
            return False
        self._geometry = None
        self._line_vps.clear()
        self._aimed_by_lines = False
        return True

    def update(self, frame, *, index: int, tracking: bool) -> RoadGeometry:
        """The geometry to measure frame number ``index`` in (re-estimated when due).

        Parameters
        ----------
        frame : BgrFrame or I420Frame
        index : int
            Frames processed before this one.
        tracking : bool
            The tracker has a track (``LaneTracker.is_tracking``).
        """
        g = self._geometry
        gcfg = self.config.geometry
        self._unscaled = None
        # Once the tracked lines have aimed the view, they keep it aimed (see follow);
        # segment votes then only run when the track is lost for good.
        periodic = self._since_estimate >= gcfg.reestimate_every and not (self._aimed_by_lines and tracking)
        due = (
            g is None
            or (index < gcfg.warmup_frames and not self._aimed_by_lines)
            or periodic
            or (g.source == "default" and self._since_estimate >= gcfg.warmup_frames)
        )
        if due:
            g = estimate_geometry(frame.to_bgr(), cfg=gcfg, previous=g, measure_width=self._measure_width)
            self._since_estimate = 0
        else:
            self._since_estimate += 1
        self._geometry = g
        if g.source == "default" and due:
            g = self._pitch_from_lines(frame, g)
        return g

    def fresh_start(self, frame, geometry: RoadGeometry, meas):
        """Settle the view on a frame measured without a prior; return ``(geometry, meas)``.

        When the segment VP gave no lane pair, or a pair that is no lane (too narrow or
        wide, or not parallel, after ``_scale_to_measured_pair``), the lines choose the
        horizon (``_pitch_from_lines``); a pair that is no lane at this scale may set it
        (``_scale_to_measured_pair``); a pair that is a lane re-aims the view at its own VP
        (``_aim_at_measured_lines``); a horizon view whose marking-width rescale made its pair
        much less parallel goes back to the search's own view and pair when the rescaled
        pick's re-aim finds no lane (``_with_measured_width``). On a frame whose view was just estimated (a still,
        the warm-up) the final pair is the mean over sub-pixel phases (``_dithered``; a
        configured geometry too). A no-op once the tracked lines aimed the view.
        """
        if self._aimed_by_lines:
            return geometry, meas
        if geometry.source != "config":
            # a view that saw one line only: the searches below may add the other, not lose it
            lone = (self._geometry, geometry, meas) if (meas.left is None) != (meas.right is None) else None
            if meas.found_both and self.config.geometry.override_lane_width_frac <= 0:
                geometry, meas = self._scale_to_measured_pair(frame, geometry, meas)
            if not self._is_lane(meas, geometry) and self.just_estimated and geometry.source == "auto":
                # A pair that is no lane (or no pair) says the view or the pick is off: the
                # horizon row that makes the lines parallel decides, unless it finds no pair
                # where this view found one.
                kept = self._geometry
                searched = self._pitch_from_lines(frame, geometry)
                if searched is not geometry:
                    again = self._measure(frame, searched, prior=None, debug=self.config.search.debug)
                    if again.found_both or not meas.found_both:
                        geometry, meas = searched, again
                    else:
                        self._geometry = kept
            if meas.found_both:
                aimed, again = self._aim_at_measured_lines(frame, geometry, meas)
                unscaled = self._unscaled
                if aimed is geometry and unscaled is not None and unscaled[0] is geometry:
                    # the rescaled pick is neither as parallel as the horizon search's pair nor
                    # confirmed by its own re-aim: the search's view and pair stay
                    first = self._measure(frame, unscaled[1], prior=None, debug=self.config.search.debug)
                    if self._is_lane(first, unscaled[1]):
                        self._geometry = unscaled[1]
                        aimed, again = self._aim_at_measured_lines(frame, unscaled[1], first)
                geometry, meas = aimed, again
            self._unscaled = None
            if lone is not None and not self._keeps_line(lone[1], lone[2], geometry, meas):
                self._geometry, geometry, meas = lone
        return geometry, self._dithered(frame, geometry, meas) if self.just_estimated else meas

    def _keeps_line(self, view: RoadGeometry, seen, geometry: RoadGeometry, meas) -> bool:
        """Whether ``meas`` (in ``geometry``) keeps the evidence of the one line ``seen``
        measured in ``view``: a line of it within ``lone_line_same_m`` of that line at the
        bottom row, or one with at least its pixels.

        The horizon search on a one-line view looks for the row whose view makes a pair
        parallel; where the other line is missing from the frame (a faint night line) a row
        can pair texture with texture and drop the line that was seen (CULane 04800 under
        JPEG 20: a 1270 px line at 497 px gave way to 200 px and 541 px ones, the first at
        473 px, and the re-aim followed them 100 px off). A search that finds the missing
        line keeps the one seen within a few cm (TuSimple 120 under every condition: 0-3 px
        of 1070; 8260 blurred: 9 px, 0.03 m); one that finds two lines better seen than a
        weak lone one (8260 under noise: 84 px) may replace it."""
        line = seen.left if seen.left is not None else seen.right
        x0 = _bottom_x(line.bev_fit, view)
        found = [lm for lm in (meas.left, meas.right) if lm is not None]
        m_per_image_px = self.config.geometry.lane_width_m / view.lane_width_px
        return any(abs(_bottom_x(lm.bev_fit, geometry) - x0) * m_per_image_px <= self.config.geometry.lone_line_same_m
                   or lm.n_pixels >= line.n_pixels for lm in found)

    def _is_lane(self, meas, geometry: RoadGeometry) -> bool:
        """Both lines measured, a plausible lane width apart and near-parallel."""
        if not meas.found_both:
            return False
        tcfg = self.config.tracking
        width_m, spread = pair_width_m(meas, geometry)
        return tcfg.width_min_m <= width_m <= tcfg.width_max_m and abs(spread) <= tcfg.parallel_max_rad

    def _dithered(self, frame, geometry: RoadGeometry, meas):
        """The pair measured again on bird's-eye grids shifted by sub-pixel phases
        (``still_dither_phases``), the fits averaged in this view.

        The bird's-eye px is 5 cm, a dozen image px near the car: which px a marking's edge
        falls in decides its fit to half a px, so the same road in a view a few px off (a
        VP that moved by a pixel) gave lines 5-10 image px apart at the bottom row. The mean
        over evenly spread phases is a smooth function of the view. A phase whose pair is
        not the same two lines (``dither_same_line_m``) is left out.
        """
        gcfg = self.config.geometry
        if not meas.found_both or not gcfg.still_dither_phases:
            return meas
        fits = [[meas.left.bev_fit], [meas.right.bev_fit]]
        tol = gcfg.dither_same_line_m / geometry.m_per_px
        rows = np.array([0.0, 0.5, 1.0]) * (geometry.bev_size[1] - 1)
        base = (meas.left.bev_fit, meas.right.bev_fit)
        for ph in gcfg.still_dither_phases:
            try:
                g = build_geometry(geometry.image_size, geometry.vanishing_point, cfg=gcfg,
                                   bottom_y=geometry.bottom_y, lane_width_px=geometry.lane_width_px,
                                   source=geometry.source, phase_px=ph)
            except ValueError:
                continue
            m = self._measure(frame, g, prior=None, debug=False)
            if not m.found_both:
                continue
            back = [(a, b, c - ph) for a, b, c in (m.left.bev_fit, m.right.bev_fit)]   # into this view
            if all(np.abs(np.polyval(f, rows) - np.polyval(f0, rows)).max() < tol for f, f0 in zip(back, base)):
                fits[0].append(back[0])
                fits[1].append(back[1])
        if len(fits[0]) == 1:
            return meas
        avg = [tuple(float(v) for v in np.mean(np.asarray(f), axis=0)) for f in fits]
        return replace(meas, left=replace(meas.left, bev_fit=avg[0]), right=replace(meas.right, bev_fit=avg[1]))

    def _scale_to_measured_pair(self, frame, geometry: RoadGeometry, meas):
        """On a fresh start, let two parallel measured lines set the metre scale when the
        current scale makes them no lane (narrower than ``width_min_m`` or wider than
        ``width_max_m``) and a nominal lane between them implies a camera height in
        ``camera_height_range_m``: of the two hypotheses (this scale with no lane, or a
        nominal lane at another scale), the second is the plausible one. The view is kept
        when both lines are measured again and now bound a lane.
        """
        tcfg = self.config.tracking
        width_m, spread = pair_width_m(meas, geometry)
        if tcfg.width_min_m <= width_m <= tcfg.width_max_m or abs(spread) > tcfg.parallel_max_rad or width_m <= 0:
            return geometry, meas
        width_px = geometry.lane_width_px * width_m / tcfg.nominal_width_m   # the pair, as a nominal lane
        gcfg = self.config.geometry
        if not plausible_width(width_px, geometry.vanishing_point, geometry.image_size, geometry.bottom_y, cfg=gcfg):
            return geometry, meas
        try:
            scaled = build_geometry(geometry.image_size, geometry.vanishing_point, cfg=gcfg,
                                    bottom_y=geometry.bottom_y, lane_width_px=width_px, source=geometry.source)
        except ValueError:
            return geometry, meas
        again = self._measure(frame, scaled, prior=None, debug=self.config.search.debug)
        if not again.found_both or not tcfg.width_min_m <= pair_width_m(again, scaled)[0] <= tcfg.width_max_m:
            return geometry, meas
        self._geometry = scaled
        return scaled, again

    def follow(self, lane, geometry: RoadGeometry) -> None:
        """Re-aim the bird's-eye view at the VP where the tracked lane lines meet.

        Only measured frames count, and never a configured geometry. The median over
        ``line_vp_samples`` measured frames replaces the segment-vote VP (the lines are
        the best evidence of the road's own direction); the geometry is rebuilt only when
        it moved, so the remap tables are not rebuilt every frame.
        """
        if lane.status is not FrameStatus.MEASURED or geometry.source == "config":
            return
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

    def _pitch_from_lines(self, frame, geometry: RoadGeometry) -> RoadGeometry:
        """No (usable) VP from line segments: search the horizon row whose view makes the
        two measured lines parallel at a plausible lane width.

        Only the true horizon makes road-parallel lines parallel in the bird's-eye view,
        so this needs no segment votes, just the two lines. The row is where their signed
        spread crosses zero between two coarse rows (``_horizon_by_sign``); failing that,
        the best coarse row and its neighbours (``fallback_horizon_step``). A row wins only
        when its lines are parallel within ``fallback_max_spread``, or a little less when it
        is clearly the one lane (``_parallel_enough``). Runs only on frames
        where a fresh estimate gave no pair or one that is no lane (a few measurements, a few
        ms each).
        """
        w, h = geometry.image_size
        gcfg = self.config.geometry
        tcfg = self.config.tracking
        # An estimated VP keeps its column (the road's direction); a default one is centred.
        vx = geometry.vanishing_point[0] if geometry.source == "auto" else 0.5 * w
        tried: dict[float, tuple[float, RoadGeometry | None, float, float]] = {}
        pairs: dict[float, Any] = {}      # the measured pair of each row in ``tried``

        def spread(vy_frac: float) -> float:
            if vy_frac in tried:
                return tried[vy_frac][0]
            tried[vy_frac] = (np.inf, None, np.nan, np.nan)
            try:
                g = build_geometry((w, h), (vx, vy_frac * h), cfg=gcfg, bottom_y=geometry.bottom_y,
                                   lane_width_px=gcfg.override_lane_width_frac * w or None, source="auto")
            except ValueError:
                return np.inf
            meas = self._measure(frame, g, debug=False)
            if not meas.found_both:
                return np.inf
            y0 = g.bev_size[1] - 1.0
            slopes = [2 * lm.bev_fit[0] * y0 + lm.bev_fit[1] for lm in (meas.left, meas.right)]
            xs = [(lm.bev_fit[0] * y0 + lm.bev_fit[1]) * y0 + lm.bev_fit[2] for lm in (meas.left, meas.right)]
            width_m = (xs[1] - xs[0]) * g.m_per_px
            if not tcfg.width_min_m <= width_m <= tcfg.width_max_m:
                return np.inf
            tried[vy_frac] = (abs(slopes[1] - slopes[0]), g, slopes[1] - slopes[0], width_m)
            pairs[vy_frac] = meas
            return tried[vy_frac][0]

        def pair_width_of(g: RoadGeometry) -> float:
            return next(t[3] for t in tried.values() if t[1] is g)

        def row_of(g: RoadGeometry) -> float:
            return next(f for f, t in tried.items() if t[1] is g)

        def signed(vy_frac: float) -> tuple[float, RoadGeometry | None]:
            spread(vy_frac)
            return tried[vy_frac][2], tried[vy_frac][1]

        # A segment VP's row is the prior: a crossing next to it wins over one the coarse
        # walk finds further off (the spread is flat, with several zeros, over many rows),
        # and so does a row next to it whose pair is parallel already (``_parallel_next_to``).
        best = None
        if geometry.source == "auto":
            prior = geometry.vanishing_point[1] / h
            best = self._crossing_near(signed, prior, gcfg)
            if best is None:
                best = _parallel_next_to(tried, prior, gcfg)
        if best is None:
            best = self._horizon_by_sign(signed, gcfg)
        if best is not None:
            best = self._with_measured_width(frame, best, pair_width_of(best), pairs[row_of(best)])
            self._geometry = best
            return best
        coarse = min(gcfg.fallback_horizon_fracs, key=spread)
        if np.isfinite(spread(coarse)):
            step = gcfg.fallback_horizon_step
            min((coarse - step, coarse, coarse + step), key=spread)
        score, best, _, width_m = min(tried.values(), key=lambda t: t[0])
        if best is None:
            return geometry
        row = row_of(best)
        if not self._parallel_enough(score, best, pairs[row], [t[0] for f, t in tried.items() if f != row]):
            return geometry
        best = self._with_measured_width(frame, best, width_m, pairs[row])
        self._geometry = best
        return best

    def _parallel_enough(self, spread: float, view: RoadGeometry, meas, others: list[float]) -> bool:
        """Whether the most parallel row's pair (slopes ``spread`` apart in ``view``) sets the
        horizon: when within ``fallback_max_spread``; or within ``fallback_clear_spread`` when
        it is clearly the one lane among the rows tried (every other row's lane, ``others``
        up to ``parallel_max_rad``, is ``fallback_clear_margin`` times less parallel) and its
        own lines meet within ``fallback_clear_agree_frac`` of the row. A blurred dotted line
        is found at one row and lost at the next, so the row nearest the true horizon may
        hold the only pair; a rival about as parallel, or lines meeting far from the row, say
        the pair or the row is wrong."""
        gcfg = self.config.geometry
        if spread <= gcfg.fallback_max_spread:
            return True
        rivals = [s for s in others if s <= self.config.tracking.parallel_max_rad]
        if spread > gcfg.fallback_clear_spread or any(s < gcfg.fallback_clear_margin * spread for s in rivals):
            return False
        vp = vanishing_point_from_lines(meas.left.bev_fit, meas.right.bev_fit, view)
        return vp is not None and abs(vp[1] - view.vanishing_point[1]) <= gcfg.fallback_clear_agree_frac * view.image_size[1]

    def _with_measured_width(self, frame, geometry: RoadGeometry, pair_m: float, pair=None) -> RoadGeometry:
        """The view with its scale from the lane width measured on marking pixels (as a
        segment-vote view gets it), when the config does not fix the scale and that scale
        makes the pair found in this view (``pair_m`` wide here) more like a nominal lane:
        of two scale hypotheses the more plausible one (a marking width taken across the
        neighbour lane, as under haze, makes the pair too narrow and is not used).

        ``pair``, the search's pair in ``geometry``: a scale moves neither the VP nor the
        angle between two road lines, so a rescaled pair less parallel than it by more than
        the fit noise (``aim_max_spread_gain``) is another pick; the rescaled view is still
        returned, and remembered with ``geometry`` for ``fresh_start``, which keeps it only
        when its own re-aim confirms it (CULane 00810 under JPEG 95: -0.008 -> -0.084, a
        kerb-side right line, its re-aim lost the left line; 01950 under a colour cast:
        0.023 -> 0.073, re-aimed to -0.009 and kept)."""
        gcfg = self.config.geometry
        if gcfg.override_lane_width_frac > 0 or self._measure_width is None:
            return geometry
        width = refined_width(frame.to_bgr(), geometry.vanishing_point, geometry.bottom_y, None,
                              geometry.image_size, cfg=gcfg, measure=self._measure_width)
        nominal = self.config.tracking.nominal_width_m
        if width is None or not abs(pair_m * geometry.lane_width_px / width - nominal) < abs(pair_m - nominal):
            return geometry
        try:
            scaled = build_geometry(geometry.image_size, geometry.vanishing_point, cfg=gcfg,
                                    bottom_y=geometry.bottom_y, lane_width_px=width, source=geometry.source)
        except ValueError:
            return geometry
        # the pair must still be found, and be a lane, in the rescaled view
        again = self._measure(frame, scaled, debug=False)
        if not self._is_lane(again, scaled):
            return geometry
        if pair is not None and not self._as_parallel(again, scaled, pair, geometry):
            # a scale leaves the angle between two road lines alone: a pair much less parallel
            # here is another pick, kept only if its own re-aim confirms it (``fresh_start``)
            self._unscaled = (scaled, geometry)
        return scaled

    @staticmethod
    def _crossing_near(signed, vy_frac: float, gcfg) -> RoadGeometry | None:
        """The view at the zero of the pair's signed spread in the bracket of height
        ``pitch_prior_step`` nearest the row ``vy_frac`` (just below, just above, then the
        next ones out), or None when the spread keeps its sign over those four brackets."""
        step = gcfg.pitch_prior_step
        if step <= 0:
            return None
        for k0, k1 in ((0, 1), (-1, 0), (1, 2), (-2, -1)):
            f0, f1 = round(vy_frac + k0 * step, 6), round(vy_frac + k1 * step, 6)
            s0, s1 = signed(f0)[0], signed(f1)[0]
            if not (np.isfinite(s0) and np.isfinite(s1)) or s0 * s1 > 0:
                continue
            f = _zero_between(f0, s0, f1, s1)
            spread_f, g = signed(round(f, 6))
            if g is not None and abs(spread_f) <= gcfg.fallback_max_spread:
                return g
        return None

    def _horizon_by_sign(self, signed, gcfg) -> RoadGeometry | None:
        """The horizon row where the pair's signed spread crosses zero, interpolated between
        the two coarse rows that bracket it (a continuous estimate, not a pick among rows).

        The spread changes monotonically with the horizon row, so the walk starts at the
        middle rows and steps towards the smaller spread: two to four measurements on a
        typical frame instead of all rows.
        """
        fracs = sorted(gcfg.fallback_horizon_fracs)
        if len(fracs) < 2:
            return None
        i = (len(fracs) - 1) // 2
        visited = set()
        while 0 <= i < len(fracs) - 1 and i not in visited:
            visited.add(i)
            (f0, s0), (f1, s1) = [(f, signed(f)[0]) for f in fracs[i:i + 2]]
            toward = 0                     # the way to the end with a pair, when only one has
            if np.isfinite(s0) != np.isfinite(s1):
                # no pair at one end (out of view, or no lane): halve the step once towards it
                toward = -1 if np.isfinite(s0) else 1
                fm = round(0.5 * (f0 + f1), 6)
                if np.isfinite(s0):
                    f1, s1 = fm, signed(fm)[0]
                else:
                    f0, s0 = fm, signed(fm)[0]
            if not (np.isfinite(s0) and np.isfinite(s1)):
                if toward == 0:
                    break
                i += toward                # still none: walk on past the end with the pair
                continue
            if s0 * s1 <= 0:
                f = _zero_between(f0, s0, f1, s1)
                spread_f, g = signed(round(f, 6))
                return g if g is not None and abs(spread_f) <= gcfg.fallback_max_spread else None
            i += -1 if abs(s0) < abs(s1) else 1
        return None

    def _as_parallel(self, again, aimed: RoadGeometry, meas, geometry: RoadGeometry) -> bool:
        """Whether the pair measured in the view re-aimed at ``meas``' own VP is the same
        pair: aimed at where two lines meet, those lines come out parallel there, so the
        new pair may be less parallel than the first by at most the fit noise
        (``aim_max_spread_gain``). One that is much less parallel is other lines that the new
        view made the pick (TuSimple at +1.5 stops: 1755 0.006 -> 0.175, 14900 0.002 ->
        0.097; 8260 under sensor noise 0.001 -> 0.073: all then wrong; a right re-aim, CULane
        04800 under JPEG 20, 0.016 -> 0.045)."""
        gain = abs(pair_width_m(again, aimed)[1]) - abs(pair_width_m(meas, geometry)[1])
        return gain <= self.config.geometry.aim_max_spread_gain

    def _as_well_seen(self, again, meas) -> bool:
        """Whether the pair measured in the re-aimed view rests on at least
        ``aim_min_pixel_share`` of the evidence the first pair did: its weaker line's pixels
        against the first pair's weaker line's. Aimed at where its own two lines meet, the view
        straightens them and the windows keep their paint (152 re-aims on the shared stills
        under 14 conditions: median 1.0 of it, 0.57 the least but two); a pair whose weaker
        line holds less than half is another, thinner pick the new view made (CULane 00810
        under JPEG 95: a 131 px night line gave way to 54 px of specks fitted 300 px off at
        the bottom row), and the first view and pair, the better supported hypothesis, stay."""
        first = min(meas.left.n_pixels, meas.right.n_pixels)
        return min(again.left.n_pixels, again.right.n_pixels) >= self.config.geometry.aim_min_pixel_share * first

    def _aim_at_measured_lines(self, frame, geometry: RoadGeometry, meas):
        """On a fresh start, re-aim the view at the VP of the two lines just measured.

        A single still has no track to learn from; its own two lines are the best VP
        evidence (segment votes are easily pulled by clutter). The frame is measured once
        more in the re-aimed view, which is kept when its pair is a lane too (``_is_lane``),
        about as parallel (``_as_parallel``) and about as well seen (``_as_well_seen``): a
        re-aim that turns a lane into a 2 m pair, or into a pair on half the paint, was
        pulled by clutter.
        """
        if not self._is_lane(meas, geometry):
            return geometry, meas   # no lane: its lines say nothing about the road's direction
        vp = vanishing_point_from_lines(meas.left.bev_fit, meas.right.bev_fit, geometry)
        if vp is None:
            return geometry, meas
        w = geometry.image_size[0]
        shift = float(np.hypot(vp[0] - geometry.vanishing_point[0], vp[1] - geometry.vanishing_point[1]))
        if shift < self.config.geometry.aim_min_shift_frac * w:
            return geometry, meas
        try:
            aimed = build_geometry(
                geometry.image_size, vp, cfg=self.config.geometry, bottom_y=geometry.bottom_y,
                lane_width_px=geometry.lane_width_px, source="auto",
            )
        except ValueError:
            return geometry, meas
        again = self._measure(frame, aimed, prior=None, debug=self.config.search.debug)
        if not self._is_lane(again, aimed) or not self._as_parallel(again, aimed, meas, geometry) \
                or not self._as_well_seen(again, meas):
            return geometry, meas   # the lane measured here is kept unless the re-aimed view has one too
        self._geometry = aimed
        return aimed, again


def _bottom_x(fit, geometry: RoadGeometry) -> float:
    """Image x (px) of a bird's-eye fit at the view's nearest row."""
    y = geometry.bev_size[1] - 1.0
    a, b, c = fit
    return float(image_from_bev_points(np.array([[(a * y + b) * y + c, y]]), geometry)[0, 0])


def pair_width_m(meas, geometry: RoadGeometry) -> tuple[float, float]:
    """(width in metres, slope difference) of a measured pair at the nearest bird's-eye row."""
    y = geometry.bev_size[1] - 1.0
    (al, bl, cl), (ar, br, cr) = meas.left.bev_fit, meas.right.bev_fit
    width_px = (ar * y + br) * y + cr - ((al * y + bl) * y + cl)
    return width_px * geometry.m_per_px, (2 * ar * y + br) - (2 * al * y + bl)


def _parallel_next_to(tried: dict, vy_frac: float, gcfg) -> RoadGeometry | None:
    """The view of the most parallel pair (slopes within ``fallback_max_spread``) among the
    rows ``tried`` (height fraction -> (|spread|, view, ...)) at most one ``pitch_prior_step``
    from the segment VP's row ``vy_frac``, or None.

    When no crossing lies next to the prior row, the coarse walk and the fallback would look
    further off for the most parallel row and mostly find this one again (TuSimple 14900 under
    4 conditions: the winner among 13-16 rows, measured 2nd or 3rd; the rows are not searched
    after it). Two steps off, a row is as likely another pair's: CULane 00810 under JPEG 80
    took the prior row 2 steps down (0.0103) for the top coarse row (0.0071) and lost 0.29."""
    near = [t for f, t in tried.items() if abs(f - vy_frac) <= gcfg.pitch_prior_step + 1e-6]
    score, g = min(((t[0], t[1]) for t in near), key=lambda t: t[0], default=(np.inf, None))
    return g if score <= gcfg.fallback_max_spread else None


def _zero_between(f0: float, s0: float, f1: float, s1: float) -> float:
    """The row between ``f0`` and ``f1`` where a spread ``s0`` there and ``s1`` here of
    opposite signs crosses zero, interpolated linearly (``f0`` when both are 0)."""
    return f0 if s0 == s1 else f0 + (f1 - f0) * s0 / (s0 - s1)


__all__ = ["RoadView", "pair_width_m"]

