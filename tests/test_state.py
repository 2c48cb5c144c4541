"""lane.geometry.state.RoadView: when the geometry is estimated, forgotten and re-aimed."""

import functools

import numpy as np
import pytest

from lane.config import LaneConfig
from lane.io.frames import BgrFrame
from lane.lines.detect import measure_lane
from lane.result import FrameStatus
from tests.synthetic import SyntheticRoad, draw_road

CFG = LaneConfig()


def view():
    from lane.geometry.state import RoadView

    return RoadView(CFG, measure=functools.partial(measure_lane, config=CFG))


def frame(w=640, h=360, i=0):
    return BgrFrame(draw_road(SyntheticRoad(width_px=w, height_px=h, supersample=1, travelled_m=float(i), seed=i)))


def test_estimates_during_the_warm_up_then_keeps_the_geometry():
    v = view()
    warm = CFG.geometry.warmup_frames
    estimated = []
    for i in range(warm + 5):
        v.update(frame(i=i), index=i, tracking=True)
        estimated.append(v.just_estimated)
    assert estimated[:warm] == [True] * warm and not any(estimated[warm:])
    assert v.geometry.source == "auto"


def test_a_new_frame_size_is_a_new_camera():
    v = view()
    assert not v.camera_changed((640, 360))            # nothing to forget yet
    v.update(frame(), index=0, tracking=False)
    assert not v.camera_changed((640, 360))
    assert v.camera_changed((960, 540)) and v.geometry is None
    g = v.update(frame(960, 540), index=1, tracking=False)
    assert g.image_size == (960, 540)


def test_only_measured_frames_re_aim_the_view():
    v = view()
    g = v.update(frame(), index=0, tracking=False)
    lane = type("Lane", (), {})()                       # what follow reads of a TrackedLane
    lane.left_fit, lane.right_fit = (0.0, 0.0, 0.4 * g.bev_size[0]), (0.0, 0.02, 0.6 * g.bev_size[0])
    lane.status = FrameStatus.PREDICTED
    for _ in range(3 * CFG.geometry.line_vp_samples):
        v.follow(lane, g)
    assert v.geometry is g                               # predicted lines never move the view
    lane.status = FrameStatus.MEASURED
    for _ in range(CFG.geometry.line_vp_samples):
        v.follow(lane, v.geometry)
    moved = v.geometry
    assert moved is not g and not np.allclose(moved.vanishing_point, g.vanishing_point)


def _still_view(config=CFG):
    from lane.geometry.state import RoadView

    return RoadView(config, measure=functools.partial(measure_lane, config=config))


def test_a_fresh_start_averages_the_pair_over_sub_pixel_phases():
    from lane.geometry.road import build_geometry

    for w, h in ((640, 360), (1280, 720)):
        spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, seed=3)
        f = BgrFrame(draw_road(spec))
        g = build_geometry((w, h), spec.vanishing_point(), cfg=CFG.geometry, bottom_y=h - 0.5,
                           lane_width_px=spec.bottom_lane_width_px())
        meas = measure_lane(f, g, config=CFG)
        v = _still_view()
        dithered = v._dithered(f, g, meas)
        phases = []
        for ph in (0.0, *CFG.geometry.still_dither_phases):
            gp = build_geometry((w, h), spec.vanishing_point(), cfg=CFG.geometry, bottom_y=h - 0.5,
                                lane_width_px=spec.bottom_lane_width_px(), phase_px=ph)
            m = measure_lane(f, gp, config=CFG)
            phases.append([np.subtract(m.left.bev_fit, (0, 0, ph)), np.subtract(m.right.bev_fit, (0, 0, ph))])
        mean = np.mean(np.asarray(phases), axis=0)
        assert np.allclose(dithered.left.bev_fit, mean[0]) and np.allclose(dithered.right.bev_fit, mean[1])
        # the same lines: the mean stays within a bird's-eye px of the first measurement at the car
        y0 = g.bev_size[1] - 1
        for lm, d in ((meas.left, dithered.left), (meas.right, dithered.right)):
            assert abs(np.polyval(lm.bev_fit, y0) - np.polyval(d.bev_fit, y0)) < 1.0
        no_dither = LaneConfig.from_dict({"geometry": {"still_dither_phases": []}})
        assert _still_view(no_dither)._dithered(f, g, meas) is meas


def test_dither_phases_must_be_fractions_of_a_pixel():
    for bad in ([0.0], [1.0], [0.5, 1.5]):
        with pytest.raises(ValueError, match="still_dither_phases"):
            LaneConfig.from_dict({"geometry": {"still_dither_phases": bad}})


def test_the_horizon_is_where_the_signed_spread_crosses_zero_between_rows():
    v = _still_view()
    gcfg = CFG.geometry
    calls = []

    def signed(zero, missing=()):
        def at(f):
            calls.append(f)
            if any(abs(f - m) < 1e-9 for m in missing):
                return np.nan, None
            return 0.5 * (f - zero), f                  # the "geometry" is its row: checkable
        return at

    for zero in (0.33, 0.45, 0.57):                      # below, between and above the middle rows
        calls.clear()
        f = v._horizon_by_sign(signed(zero), gcfg)
        assert f == pytest.approx(zero, abs=1e-6)       # interpolated, not one of the rows
        assert len(set(calls)) <= 5                      # a walk from the middle, not every row
    # no pair one row up: the step is halved towards it once
    f = v._horizon_by_sign(signed(0.45, missing=(0.48,)), gcfg)
    assert f == pytest.approx(0.45, abs=1e-6)
    # no sign change anywhere: no horizon (the caller keeps its fallback)
    assert v._horizon_by_sign(lambda f: (0.1 + f, f), gcfg) is None


def test_a_pair_one_lane_too_wide_is_no_lane():
    from lane.geometry.road import build_geometry
    from lane.result import LaneMeasurement, LineMeasurement

    w, h = 1280, 720
    g = build_geometry((w, h), (0.5 * w, 0.45 * h), cfg=CFG.geometry, bottom_y=h - 0.5)
    cx, px = g.camera_x_px, 1.0 / g.m_per_px

    def line(x):
        return LineMeasurement(bev_fit=(0.0, 0.0, x), n_pixels=500, y_range=(0.0, g.bev_size[1] - 1.0), coverage=1.0)

    def pair(width_m):
        return LaneMeasurement(left=line(cx - 0.5 * width_m * px), right=line(cx + 0.5 * width_m * px))

    v = _still_view()
    assert v._is_lane(pair(3.7), g) and not v._is_lane(pair(7.4), g)
    assert v._aim_at_measured_lines(None, g, pair(7.4))[0] is g   # no lane: it aims nothing


def test_a_horizon_view_takes_the_marking_scale_only_when_it_makes_the_pair_a_likelier_lane():
    from lane.geometry.road import build_geometry
    from lane.geometry.state import RoadView

    for w, h in ((640, 360), (1280, 720)):
        spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, seed=5)
        f = BgrFrame(draw_road(spec))
        g = build_geometry((w, h), spec.vanishing_point(), cfg=CFG.geometry, bottom_y=h - 0.5)   # default scale
        pair_m = 3.2                                     # the pair the search found, at this scale

        def scale_view(marking_px):
            return RoadView(CFG, measure=functools.partial(measure_lane, config=CFG),
                            measure_width=lambda frame, geometry: marking_px)

        nominal_px = g.lane_width_px * pair_m / 3.7       # the pair as a 3.7 m lane
        better = scale_view(nominal_px)._with_measured_width(f, g, pair_m)
        assert better.lane_width_px == pytest.approx(nominal_px, rel=0.01)
        # a marking width taken across the neighbour lane would make the pair 2.4 m: kept as is
        wide = scale_view(g.lane_width_px * pair_m / 2.4)
        assert wide._with_measured_width(f, g, pair_m) is g


def test_a_fresh_pair_that_is_no_lane_lets_the_lines_choose_the_horizon():
    # A view whose horizon is well off makes the two lines converge in the bird's-eye view
    # (slopes apart by more than parallel_max_rad): a pair that is no lane. Its lines, not
    # that view, then choose the horizon row (before, the view was kept with that pair).
    from lane.geometry.road import build_geometry
    from lane.geometry.state import pair_width_m

    for w, h in ((640, 360), (800, 450)):
        spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, seed=3)
        f = BgrFrame(draw_road(spec))
        vx, vy = spec.vanishing_point()
        tried = 0
        for d in np.arange(-0.12, -0.2, -0.01):      # the horizon this far (height frac) too high
            off = build_geometry((w, h), (vx, vy + d * h), cfg=CFG.geometry, bottom_y=h - 0.5,
                                 lane_width_px=spec.bottom_lane_width_px(), source="auto")
            meas = measure_lane(f, off, config=CFG)
            v = _still_view()
            if not meas.found_both or v._is_lane(meas, off):
                continue                              # not the case under test
            tried += 1
            g, m = v.fresh_start(f, off, meas)
            assert v._is_lane(m, g) and abs(pair_width_m(m, g)[1]) < 0.02
            assert g.vanishing_point[1] == pytest.approx(vy, abs=0.005 * h)
        assert tried >= 1


def test_a_blurred_dotted_road_without_a_segment_vp_takes_the_clearly_best_horizon_row():
    # Botts' dots on both sides, blurred, with the horizon below the searched rows: only the
    # nearest row (0.60 h) finds a lane pair, a little short of parallel (spread 0.04-0.08).
    # It is clearly the one lane and its lines meet near that row, so it is taken; before,
    # the default view (0.14 h off) was kept.
    import cv2

    from lane.geometry.road import default_geometry

    w, h = 640, 360
    spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, seed=3, pitch_rad=-0.10,
                         left_style="dots", right_style="dots")
    f = BgrFrame(cv2.GaussianBlur(draw_road(spec), (0, 0), 0.0025 * w))
    vy = spec.vanishing_point()[1]
    g0 = default_geometry((w, h), cfg=CFG.geometry)
    assert abs(g0.vanishing_point[1] - vy) > 0.1 * h        # the default view is far off
    g = _still_view()._pitch_from_lines(f, g0)
    assert g.source == "auto"
    assert g.vanishing_point[1] == pytest.approx(vy, abs=0.04 * h)


def test_the_horizon_search_takes_the_zero_next_to_the_segment_vp_row():
    """The pair's signed spread may cross zero several times (flat over many rows): the
    crossing next to the segment VP's row wins over one further off (14900 shifted 1 px)."""
    from lane.geometry.state import RoadView

    zeros = (0.34, 0.375)   # height fractions: one next to the prior row, one a step off

    def signed(f):
        value = (f - zeros[0]) * (f - zeros[1]) * 10.0   # two zeros, small |spread| between
        return value, ("view", round(f, 3))

    for prior, want in ((0.335, 0.34), (0.38, 0.375)):
        got = RoadView._crossing_near(signed, prior, CFG.geometry)
        assert got is not None and abs(got[1] - want) <= 0.003, (prior, got)   # linear interpolation of the zero
    # no sign change within two steps of the prior: no pick (the coarse walk decides)
    assert RoadView._crossing_near(lambda f: (1.0 + f, object()), 0.34, CFG.geometry) is None


def test_a_re_aimed_view_is_kept_only_when_its_pair_is_a_lane_too():
    """The re-aim at a lane's own VP measures the frame again; when the pair found there is
    no lane (2.1 m, clutter: TuSimple 14900 under noise), the first view and pair stay."""
    from lane.geometry.road import build_geometry
    from lane.geometry.state import RoadView
    from lane.result import LaneMeasurement, LineMeasurement

    w, h = 1280, 720
    g = build_geometry((w, h), (0.5 * w, 0.45 * h), cfg=CFG.geometry, bottom_y=h - 0.5)
    cx, px, y = g.camera_x_px, 1.0 / g.m_per_px, g.bev_size[1] - 1.0

    def pair(width_m, slope=0.0):   # lines meeting ahead (slope per bev row): a VP off the view's
        def line(x, b):
            return LineMeasurement(bev_fit=(0.0, b, x - b * y), n_pixels=500, y_range=(0.0, y), coverage=1.0)
        return LaneMeasurement(left=line(cx - 0.5 * width_m * px, slope), right=line(cx + 0.5 * width_m * px, -slope))

    first = pair(3.7, 0.02)
    for again, kept in ((pair(2.1), True), (pair(3.6), False)):
        v = RoadView(CFG, measure=lambda *a, again=again, **k: again)
        aimed, meas = v._aim_at_measured_lines(None, g, first)
        assert (aimed is g and meas is first) == kept


def test_the_horizon_search_on_a_one_line_view_may_add_the_other_line_not_drop_the_one_seen():
    """A one-line view (a faint night line missing) goes to the horizon search; a pair
    found there replaces the view only when it keeps the line seen (within
    ``lone_line_same_m`` at the bottom row) or is better seen than it (CULane 04800 under
    JPEG 20: a 1270 px line gave way to texture pairs of 200 and 541 px)."""
    from lane.geometry.road import build_geometry, image_from_bev_points
    from lane.geometry.state import RoadView, _bottom_x
    from lane.result import LaneMeasurement, LineMeasurement

    for w, h in ((1640, 590), (820, 295)):                      # two resolutions: sizes are fractions
        g = build_geometry((w, h), (0.47 * w, 0.45 * h), cfg=CFG.geometry, bottom_y=0.68 * h, source="auto")
        high = build_geometry((w, h), (0.47 * w, 0.36 * h), cfg=CFG.geometry, bottom_y=0.68 * h, source="auto")
        m_per_px = CFG.geometry.lane_width_m / g.lane_width_px   # metres per image px at the bottom row

        def line_at(view, x_img, n):   # a straight bird's-eye line at image x ``x_img`` on the nearest row
            y = view.bev_size[1] - 1.0
            xb = np.linspace(-view.bev_size[0], 2 * view.bev_size[0], 2001)
            xi = image_from_bev_points(np.column_stack([xb, np.full_like(xb, y)]), view)[:, 0]
            return LineMeasurement(bev_fit=(0.0, 0.0, float(np.interp(x_img, xi, xb))), n_pixels=n,
                                   y_range=(0.0, y), coverage=1.0)

        seen_x = 0.3 * w
        for seen_n, off_m, n_found, replaced in ((1270, 0.25, (200, 541), False),   # texture pair: the view stays
                                                 (1270, 0.02, (1200, 541), True),   # the line kept, the other added
                                                 (84, 0.25, (165, 118), True)):     # a weak lone line, better ones
            lone = LaneMeasurement(left=line_at(g, seen_x, seen_n), right=None)
            x_left = seen_x + off_m / m_per_px
            pair = LaneMeasurement(left=line_at(high, x_left, n_found[0]),
                                   right=line_at(high, x_left + CFG.geometry.lane_width_m / m_per_px, n_found[1]))
            v = RoadView(CFG, measure=lambda *a, pair=pair, **k: pair)
            v._geometry = g
            v._pitch_from_lines = lambda frame, geometry: high            # the search's view
            v._aim_at_measured_lines = lambda frame, geometry, meas: (geometry, meas)
            got, meas = v.fresh_start(BgrFrame(np.zeros((h, w, 3), np.uint8)), g, lone)
            assert (got is high and meas.found_both) == replaced, (w, seen_n, off_m)
            if not replaced:
                assert got is g and v.geometry is g and meas.right is None
                assert _bottom_x(meas.left.bev_fit, got) == pytest.approx(seen_x, abs=0.5)


def test_a_re_aimed_view_is_kept_only_when_its_pair_is_about_as_parallel():
    """Aimed at where two lines meet, those lines come out parallel: a pair that is a lane
    by width but much less parallel after the re-aim (0.17 against 0.04) is other lines
    (TuSimple 1755 at +1.5 stops: 0.006 -> 0.175, then lost by the tracker), and the first
    view and pair stay; a re-aimed pair less parallel by no more than
    ``aim_max_spread_gain`` (the fits' noise) is kept."""
    from lane.geometry.road import build_geometry
    from lane.geometry.state import RoadView, pair_width_m
    from lane.result import LaneMeasurement, LineMeasurement

    w, h = 1280, 720
    g = build_geometry((w, h), (0.5 * w, 0.45 * h), cfg=CFG.geometry, bottom_y=h - 0.5)
    cx, px, y = g.camera_x_px, 1.0 / g.m_per_px, g.bev_size[1] - 1.0

    def pair(width_m, slope=0.0):   # spread (right minus left slope) = -2 * slope
        def line(x, b):
            return LineMeasurement(bev_fit=(0.0, b, x - b * y), n_pixels=500, y_range=(0.0, y), coverage=1.0)
        return LaneMeasurement(left=line(cx - 0.5 * width_m * px, slope), right=line(cx + 0.5 * width_m * px, -slope))

    first = pair(3.7, 0.02)
    gain = CFG.geometry.aim_max_spread_gain
    assert abs(pair_width_m(first, g)[1]) == pytest.approx(0.04)
    cases = ((pair(4.9, 0.085), True),                   # 0.17: 0.13 less parallel, other lines
             (pair(3.6, 0.02 + 0.5 * gain + 0.01), True),    # 0.06 + 0.02 beyond the allowed gain
             (pair(3.6, 0.01), False),                   # more parallel than the first
             (pair(3.6, 0.02 + 0.5 * gain - 0.005), False))  # within the gain
    for again, kept in cases:
        v = RoadView(CFG, measure=lambda *a, again=again, **k: again)
        assert v._is_lane(again, g)                      # every candidate is a lane by width and spread
        aimed, meas = v._aim_at_measured_lines(None, g, first)
        assert (aimed is g and meas is first) == kept


def test_a_re_aimed_view_is_kept_only_when_its_pair_is_about_as_well_seen():
    """A re-aimed pair whose weaker line holds less than half (``aim_min_pixel_share``) of the
    first pair's weaker line's pixels is another, thinner pick (CULane 00810 under JPEG 95:
    276 / 131 px -> 298 / 54 px of specks): the first view and pair stay. One above the share
    (00810 clean: 284 / 203 -> 393 / 115 px, 0.57) is kept, and so is one that gained paint."""
    from lane.geometry.road import build_geometry
    from lane.geometry.state import RoadView
    from lane.result import LaneMeasurement, LineMeasurement

    for w, h in ((1280, 720), (640, 360)):                      # two resolutions
        g = build_geometry((w, h), (0.5 * w, 0.45 * h), cfg=CFG.geometry, bottom_y=h - 0.5)
        cx, px, y = g.camera_x_px, 1.0 / g.m_per_px, g.bev_size[1] - 1.0

        def pair(n_left, n_right, slope=0.0):
            def line(x, b, n):
                return LineMeasurement(bev_fit=(0.0, b, x - b * y), n_pixels=n, y_range=(0.0, y), coverage=1.0)
            return LaneMeasurement(left=line(cx - 1.85 * px, slope, n_left), right=line(cx + 1.85 * px, -slope, n_right))

        cases = ((pair(276, 131, 0.02), pair(298, 54), True),    # 0.41 of the weaker line: other specks
                 (pair(131, 276, 0.02), pair(54, 298), True),    # whichever side is the weaker one
                 (pair(190, 167, 0.02), pair(214, 79), True),    # 0.47 (00810 at -1.5 stops)
                 (pair(284, 203, 0.02), pair(393, 115), False),  # 0.57: the re-aim stands
                 (pair(284, 203, 0.02), pair(400, 260), False))  # more paint than the first
        for first, again, kept in cases:
            v = RoadView(CFG, measure=lambda *a, again=again, **k: again)
            assert v._is_lane(again, g) and v._as_parallel(again, g, first, g)   # only the evidence differs
            aimed, meas = v._aim_at_measured_lines(None, g, first)
            assert (aimed is g and meas is first) == kept, (w, again.left.n_pixels, again.right.n_pixels)


def test_the_coarse_walk_steps_past_rows_without_a_pair():
    """No pair at the middle bracket's upper row nor half way to it (1755 under motion blur:
    0.48 and 0.45 h): the walk goes on from the row with the pair and finds the crossing
    further down the list (before, it stopped there and every coarse row was measured)."""
    v = _still_view()

    def signed(f):
        if f >= 0.45 - 1e-9:
            return np.nan, None
        return 0.5 * (f - 0.33), f

    assert v._horizon_by_sign(signed, CFG.geometry) == pytest.approx(0.33, abs=1e-6)


def _pairs_at(rows_spread: dict, calls: list):
    """A ``measure`` whose pair (3.5 m apart) is found only at the horizon rows (height
    fractions) of ``rows_spread``, with that slope difference at the nearest row."""
    from lane.result import LaneMeasurement, LineMeasurement

    def measure(frame, g, **kw):
        f = g.vanishing_point[1] / g.image_size[1]
        calls.append(f)
        s = next((v for r, v in rows_spread.items() if abs(r - f) < 1e-4), None)
        if s is None:
            return LaneMeasurement(left=None, right=None)
        y0 = g.bev_size[1] - 1.0
        x0, width = 0.5 * g.bev_size[0], 3.5 / g.m_per_px

        def line(x, slope):
            return LineMeasurement(bev_fit=(0.0, slope, x - slope * y0), n_pixels=500,
                                   y_range=(0.0, y0), coverage=1.0)

        return LaneMeasurement(left=line(x0 - 0.5 * width, 0.0), right=line(x0 + 0.5 * width, s))
    return measure


def test_a_parallel_row_next_to_the_segment_vp_wins_before_the_coarse_rows():
    """No crossing next to the segment VP's row (its neighbours find no pair), but a row one
    step from it whose pair is parallel: it is the search's answer, found without the coarse
    rows (TuSimple 14900 under motion blur: the same row, 9 measurements instead of 17)."""
    from lane.geometry.road import build_geometry
    from lane.geometry.state import RoadView

    for w, h in ((640, 360), (1280, 720)):
        prior = 0.35
        calls = []
        v = RoadView(CFG, measure=_pairs_at({prior + CFG.geometry.pitch_prior_step: 0.01}, calls))
        g0 = build_geometry((w, h), (0.5 * w, prior * h), cfg=CFG.geometry, bottom_y=h - 0.5, source="auto")
        g = v._pitch_from_lines(None, g0)
        assert g is not g0 and g.vanishing_point[1] / h == pytest.approx(prior + CFG.geometry.pitch_prior_step, abs=1e-4)
        assert not any(abs(c - f) < 1e-4 for c in calls for f in CFG.geometry.fallback_horizon_fracs), calls
        assert len(calls) <= 5
        # two steps off, a parallel row is no answer by itself: the coarse rows are searched
        # and the most parallel of all wins (CULane 00810 under JPEG 80)
        far = prior - 2 * CFG.geometry.pitch_prior_step
        calls.clear()
        v = RoadView(CFG, measure=_pairs_at({far: 0.01, 0.3: 0.005}, calls))
        g = v._pitch_from_lines(None, g0)
        assert g.vanishing_point[1] / h == pytest.approx(0.3, abs=1e-4)
        assert any(abs(c - 0.3) < 1e-4 for c in calls)


@pytest.mark.parametrize("w, h", [(1280, 720), (640, 360)])
@pytest.mark.parametrize("confirmed", [False, True])
def test_a_rescale_that_makes_the_horizon_pair_less_parallel_needs_its_re_aim(w, h, confirmed):
    """The horizon search finds a parallel pair at the default scale; the marking width's
    rescale of that view measures a pair much less parallel (a scale leaves the angle between
    two road lines alone: another pick). That pick stays only when its own re-aim finds a lane
    (CULane 01950 under a colour cast); when the re-aim finds none, the search's view and its
    parallel pair stay (CULane 00810 under JPEG 95: the rescaled view's right line was a kerb's
    edge 0.08 rad off; before, it was kept)."""
    from lane.geometry.road import build_geometry, default_geometry
    from lane.geometry.state import RoadView, pair_width_m
    from lane.result import LaneMeasurement, LineMeasurement

    row = 0.40                                  # the horizon (height frac) where the pair is parallel
    f = BgrFrame(np.zeros((h, w, 3), np.uint8))   # flat: no segment VP, the lines choose the row
    state = {}

    def pair(g, width_m, spread):
        y0, x0 = g.bev_size[1] - 1.0, g.camera_x_px

        def line(x, b):
            return LineMeasurement(bev_fit=(0.0, b, x - b * y0), n_pixels=500, y_range=(0.0, y0), coverage=1.0)
        half = 0.5 * width_m / g.m_per_px
        return LaneMeasurement(left=line(x0 - half, 0.0), right=line(x0 + half, spread))

    def measure(frame, g, **_):
        at_row = abs(g.vanishing_point[1] / h - row) < 1e-3 and abs(g.vanishing_point[0] - 0.5 * w) < 1e-3
        scaled = abs(g.lane_width_px - state["scaled_px"]) < 1e-3
        if at_row and scaled:
            return pair(g, 3.7, 0.09)             # the rescaled view's pick: 0.09 less parallel
        if at_row or not scaled:
            if abs(g.vanishing_point[0] - 0.5 * w) < 1e-3:
                return pair(g, 3.2, 0.5 * (g.vanishing_point[1] / h - row))   # the horizon search's pair
        if confirmed:
            return pair(g, 3.7, 0.0)              # the re-aimed view finds the lane
        return LaneMeasurement(left=None, right=None)

    def measure_width(frame_bgr, g):
        return state["scaled_px"]

    bottom = default_geometry((w, h), cfg=CFG.geometry).bottom_y
    at_row = build_geometry((w, h), (0.5 * w, row * h), cfg=CFG.geometry, bottom_y=bottom)   # the default scale there
    state["scaled_px"] = at_row.lane_width_px * 3.2 / 3.7   # the marking width: the pair as a 3.7 m lane
    v = RoadView(CFG, measure=measure, measure_width=measure_width)
    g = v.update(f, index=0, tracking=False)        # no VP from segments: the lines choose the row
    assert g.lane_width_px == pytest.approx(state["scaled_px"])   # the search's view took the rescale
    final, meas = v.fresh_start(f, g, measure(f, g))
    if confirmed:
        assert final.vanishing_point != pytest.approx(g.vanishing_point)   # re-aimed from the rescaled pick
    else:
        assert final.vanishing_point[1] / h == pytest.approx(row, abs=1e-3)
        assert final.lane_width_px == pytest.approx(at_row.lane_width_px)
        assert abs(pair_width_m(meas, final)[1]) < 0.01 and v.geometry is final


@pytest.mark.parametrize("w, h", [(1280, 720), (640, 360)])
def test_a_fresh_start_re_aims_at_its_lines_vp_however_close_the_first_view_was(w, h):
    """On a fresh start the view is re-aimed at its own pair's VP at any distance: with a
    minimum shift (0.004 w, 5 px at 1280) a view 4.9 px off kept its VP and one 5.2 px off was
    re-aimed, so a JPEG 95 re-save or noise of sd 2 moved the far ends by 9-15 px (TuSimple
    8260). The final view is the same for every first view near it."""
    from lane.geometry.road import bev_from_image_points, build_geometry
    from lane.geometry.state import RoadView
    from lane.result import LaneMeasurement, LineMeasurement

    true_vp = (0.51 * w, 0.33 * h)
    bottom = h - 0.5
    base = build_geometry((w, h), true_vp, cfg=CFG.geometry, bottom_y=bottom)
    half = 0.5 * base.lane_width_px
    feet = (0.5 * w - half, 0.5 * w + half)       # the lines' image x on the bottom row

    def measure(frame, g, **_):   # the same two road lines, fitted in view ``g``
        lines = []
        for x0 in feet:
            t = np.linspace(0.05, 0.6, 40)
            pts = np.column_stack([x0 + t * (true_vp[0] - x0), bottom + t * (true_vp[1] - bottom)])
            bev = bev_from_image_points(pts, g)
            b, c = np.polyfit(bev[:, 1], bev[:, 0], 1)
            lines.append(LineMeasurement(bev_fit=(0.0, float(b), float(c)), n_pixels=500,
                                         y_range=(0.0, g.bev_size[1] - 1.0), coverage=1.0))
        return LaneMeasurement(left=lines[0], right=lines[1])

    for dx_frac in (0.0015, 0.003, 0.0045, 0.007):
        first = build_geometry((w, h), (true_vp[0] + dx_frac * w, true_vp[1]), cfg=CFG.geometry,
                               bottom_y=bottom, lane_width_px=base.lane_width_px, source="auto")
        v = RoadView(CFG, measure=measure)
        aimed, _ = v._aim_at_measured_lines(None, first, measure(None, first))
        assert aimed.vanishing_point == pytest.approx(true_vp, abs=0.002 * w), dx_frac
