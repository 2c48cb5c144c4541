"""LaneTracker on synthetic measurements with known geometry (no frames needed).

Lines are built in metres (lateral position C, slope B, second derivative K at the car) and
turned into bird's-eye px fits by sampling and ``np.polyfit`` (independent of the tracker's
own conversion). Every test runs on two bird's-eye sizes with different scales.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from lane.config import LaneConfig, TrackingConfig
from lane.geometry.road import RoadGeometry
from lane.result import Departure, Direction, LaneMeasurement, LineMeasurement, LineType
from lane.tracking.model import line_to_metres, line_to_px, prior_scale_ratio
from lane.tracking.tracker import LaneTracker

DT = 0.04  # 25 fps


def make_geometry(bev_w: int, bev_h: int, lane_px: float) -> RoadGeometry:
    """Identity homographies; the lane is ``lane_px`` wide at the geometry's own scale."""
    return RoadGeometry(
        image_size=(bev_w, bev_h),
        bev_size=(bev_w, bev_h),
        bev_from_image=np.eye(3),
        image_from_bev=np.eye(3),
        m_per_px=3.7 / lane_px,
        camera_x_px=bev_w / 2.0,
        vanishing_point=(bev_w / 2.0, 0.0),
        bottom_y=bev_h - 1.0,
    )


@pytest.fixture(params=[(400, 600, 200.0), (960, 720, 330.0)], ids=["400x600", "960x720"])
def geom(request) -> RoadGeometry:
    return make_geometry(*request.param)


def line_fit(geom: RoadGeometry, c_m: float, b: float, k: float, s: float | None = None) -> tuple:
    """Bird's-eye px fit of the line ``X(d) = c + b*d + k/2*d**2`` (metres) at scale ``s``."""
    s = geom.m_per_px if s is None else s
    y0 = geom.bev_size[1] - 1.0
    y = np.linspace(0.0, y0, 40)
    d = (y0 - y) * s
    x = geom.camera_x_px + (c_m + b * d + 0.5 * k * d * d) / s
    return tuple(float(v) for v in np.polyfit(y, x, 2))


def lane(
    geom: RoadGeometry,
    offset: float = 0.0,
    width: float = 3.7,
    heading: float = 0.0,
    curv: float = 0.0,
    *,
    left: bool = True,
    right: bool = True,
    left_cov: float = 0.9,
    right_cov: float = 0.9,
    noise: tuple[np.ndarray, np.ndarray] | None = None,
) -> LaneMeasurement:
    """A measurement of the ego lane; ``noise`` = per-side (dC, dB, dK) perturbations."""
    y0 = geom.bev_size[1] - 1.0
    lines = []
    for i, (present, half, cov) in enumerate(((left, -0.5, left_cov), (right, 0.5, right_cov))):
        if not present:
            lines.append(None)
            continue
        dc, db, dk = (0.0, 0.0, 0.0) if noise is None else noise[i]
        fit = line_fit(geom, -offset + half * width + dc, heading + db, curv + dk)
        lines.append(LineMeasurement(bev_fit=fit, n_pixels=800, y_range=(0.0, y0), coverage=cov))
    return LaneMeasurement(left=lines[0], right=lines[1])


def x_bottom_m(geom: RoadGeometry, fit: tuple, s: float | None = None) -> float:
    """Lateral position (m from the camera) of a px fit at the bottom row."""
    s = geom.m_per_px if s is None else s
    y0 = geom.bev_size[1] - 1.0
    a, b, c = fit
    return (a * y0 * y0 + b * y0 + c - geom.camera_x_px) * s


def run(tracker: LaneTracker, geom: RoadGeometry, n: int, **kw):
    out = None
    for _ in range(n):
        out = tracker.update(lane(geom, **kw), geometry=geom, dt_s=DT)
    return out


# --- conversions ----------------------------------------------------------------------------


def test_conversion_round_trip_and_units(geom):
    s = geom.m_per_px
    y0 = geom.bev_size[1] - 1.0
    fit = line_fit(geom, -1.6, 0.03, 1 / 800)
    c_m, b, k = line_to_metres(fit, m_per_px=s, camera_x_px=geom.camera_x_px, y0_px=y0)
    assert c_m == pytest.approx(-1.6, abs=1e-6)
    assert b == pytest.approx(0.03, abs=1e-6)
    assert k == pytest.approx(1 / 800, rel=1e-4)
    back = line_to_px((c_m, b, k), m_per_px=s, camera_x_px=geom.camera_x_px, y0_px=y0)
    assert np.allclose(back, fit, rtol=1e-6, atol=1e-6)


def test_config_section_is_part_of_lane_config():
    cfg = LaneConfig.from_dict({"tracking": {"gate_lateral_m": 0.4, "max_predicted_frames": 8}})
    assert cfg.tracking.gate_lateral_m == 0.4
    assert cfg.tracking.max_predicted_frames == 8
    with pytest.raises(ValueError, match="tracking"):
        LaneConfig.from_dict({"tracking": {"gate_lateral": 0.4}})
    with pytest.raises(ValueError, match="tracking.width_min_m"):
        LaneConfig.from_dict({"tracking": {"width_min_m": 5.5}})
    with pytest.raises(ValueError, match="tracking.gate_lateral_m"):
        LaneConfig.from_dict({"tracking": {"gate_lateral_m": 0}})


# --- offset, curvature, direction ------------------------------------------------------------


@pytest.mark.parametrize("offset", [-0.6, -0.25, 0.0, 0.3, 0.7])
def test_offset_sign_and_value(geom, offset):
    out = run(LaneTracker(), geom, 15, offset=offset)
    assert out.status == "measured"
    assert out.offset_m == pytest.approx(offset, abs=0.02)
    assert out.lane_width_m == pytest.approx(3.7, abs=0.02)
    # The filtered fits put the lines where they were measured.
    assert x_bottom_m(geom, out.left_fit, out.m_per_px) == pytest.approx(-offset - 1.85, abs=0.03)
    assert x_bottom_m(geom, out.right_fit, out.m_per_px) == pytest.approx(-offset + 1.85, abs=0.03)


@pytest.mark.parametrize(
    ("curv", "expected"),
    [
        (0.0, Direction.STRAIGHT),
        (1 / 5000, Direction.STRAIGHT),
        (1 / 1500, Direction.SLIGHT_RIGHT),
        (-1 / 1500, Direction.SLIGHT_LEFT),
        (1 / 400, Direction.RIGHT),
        (-1 / 400, Direction.LEFT),
    ],
)
def test_curvature_sign_radius_and_direction(geom, curv, expected):
    out = run(LaneTracker(), geom, 15, curv=curv)
    assert out.direction is expected
    if abs(curv) < TrackingConfig().straight_curvature_per_m:
        assert math.isinf(out.radius_m)
    else:
        assert math.copysign(1.0, out.curvature_per_m) == math.copysign(1.0, curv)
        assert out.radius_m == pytest.approx(1 / abs(curv), rel=0.05)


def test_direction_does_not_flicker_under_noise(geom):
    rng = np.random.default_rng(7)
    sigma = np.array([0.05, 0.01, 0.0008])  # per line: m, slope, 1/m; a noisy real-world fit
    tracker = LaneTracker()
    directions = []
    # 8 s straight, then 8 s of a slight left curve (R = 1200 m), all with noise.
    for k in range(400):
        curv = 0.0 if k < 200 else -1 / 1200
        noise = (rng.normal(0, sigma), rng.normal(0, sigma))
        out = tracker.update(lane(geom, curv=curv, noise=noise), geometry=geom, dt_s=DT)
        directions.append(out.direction)
    changes = sum(a != b for a, b in itertools.pairwise(directions))
    assert changes <= 3, directions
    assert directions[190] is Direction.STRAIGHT
    assert directions[-1] is Direction.SLIGHT_LEFT
    # Radius is never a huge noisy number on the straight part: inf or a real curve.
    assert set(directions[20:200]) == {Direction.STRAIGHT}


def test_straight_road_reports_infinite_radius_under_noise(geom):
    rng = np.random.default_rng(3)
    sigma = np.array([0.03, 0.005, 0.0004])
    tracker = LaneTracker()
    radii = []
    for _ in range(200):
        out = tracker.update(lane(geom, noise=(rng.normal(0, sigma), rng.normal(0, sigma))), geometry=geom, dt_s=DT)
        radii.append(out.radius_m)
    assert sum(math.isinf(r) for r in radii[25:]) >= 0.95 * len(radii[25:])


# --- bridging, loss, re-acquisition ------------------------------------------------------------


def test_one_line_blanked_for_5_frames_is_carried_by_the_width(geom):
    tracker = LaneTracker()
    run(tracker, geom, 20, offset=0.2)
    for _ in range(5):
        out = tracker.update(lane(geom, offset=0.2, left=False), geometry=geom, dt_s=DT)
        assert out.status == "partial"
        assert out.right_measured and not out.left_measured
        assert x_bottom_m(geom, out.left_fit, out.m_per_px) == pytest.approx(-0.2 - 1.85, abs=0.05)
        assert out.lane_width_m == pytest.approx(3.7, abs=0.05)
        assert 0 < out.confidence < 0.75
    out = tracker.update(lane(geom, offset=0.2), geometry=geom, dt_s=DT)
    assert out.status == "measured"


def test_partial_follows_the_remaining_line_with_the_tracked_width(geom):
    tracker = LaneTracker()
    run(tracker, geom, 25, offset=0.0, width=3.5)
    width = tracker.update(lane(geom, width=3.5), geometry=geom, dt_s=DT).lane_width_m
    # The car drifts 0.3 m right while only the right line is seen.
    for k in range(1, 16):
        out = tracker.update(lane(geom, offset=0.02 * k, width=3.5, left=False), geometry=geom, dt_s=DT)
    assert out.status == "partial"
    assert out.lane_width_m == pytest.approx(width, abs=0.03)
    s = out.m_per_px
    gap = x_bottom_m(geom, out.right_fit, s) - x_bottom_m(geom, out.left_fit, s)
    assert gap == pytest.approx(out.lane_width_m, abs=0.01)
    assert out.offset_m == pytest.approx(0.3 * s / geom.m_per_px, abs=0.05)


def test_both_lines_blanked_for_5_frames_are_bridged(geom):
    tracker = LaneTracker()
    # The car drifts right at 0.25 m/s (0.01 m a frame); the prediction must follow.
    for k in range(25):
        tracker.update(lane(geom, offset=0.01 * k), geometry=geom, dt_s=DT)
    statuses = []
    for k in range(25, 30):
        out = tracker.update(LaneMeasurement(None, None), geometry=geom, dt_s=DT)
        statuses.append(out.status)
        assert out.offset_m == pytest.approx(0.01 * k, abs=0.04)
        assert out.left_fit is not None and out.right_fit is not None
        assert not out.left_measured and not out.right_measured
    assert statuses == ["predicted"] * 5
    confidences = [out.confidence]
    out = tracker.update(lane(geom, offset=0.30), geometry=geom, dt_s=DT)
    assert out.status == "measured"
    assert out.offset_m == pytest.approx(0.30, abs=0.03)
    assert confidences[0] < out.confidence


def test_confidence_falls_with_every_predicted_frame(geom):
    tracker = LaneTracker()
    run(tracker, geom, 10)
    conf = [tracker.update(LaneMeasurement(None, None), geometry=geom, dt_s=DT).confidence for _ in range(6)]
    assert all(a > b for a, b in itertools.pairwise(conf))
    assert conf[0] <= TrackingConfig().confidence_predicted


def test_both_lines_missing_too_long_is_lost_then_reacquired(geom):
    cfg = TrackingConfig()
    tracker = LaneTracker(cfg)
    run(tracker, geom, 10, offset=-0.3)
    outs = [tracker.update(LaneMeasurement(None, None), geometry=geom, dt_s=DT) for _ in range(cfg.max_predicted_frames + 1)]
    assert [o.status for o in outs[:-1]] == ["predicted"] * cfg.max_predicted_frames
    lost = outs[-1]
    assert lost.status == "lost" and not lost.detected
    assert lost.offset_m is None and lost.radius_m is None and lost.left_fit is None
    assert lost.confidence == 0.0
    assert tracker.predicted_fits() == (None, None)
    assert not tracker.is_tracking
    # A fresh pair somewhere else is accepted on its own (no prediction to compare with).
    out = tracker.update(lane(geom, offset=0.5), geometry=geom, dt_s=DT)
    assert out.status == "measured"
    assert out.offset_m == pytest.approx(0.5, abs=0.02)
    assert all(f is not None for f in tracker.predicted_fits())


def test_direction_becomes_unknown_when_lost_for_long(geom):
    tracker = LaneTracker()
    run(tracker, geom, 15, curv=1 / 500)
    n = TrackingConfig().max_predicted_frames + TrackingConfig().direction_window
    for _ in range(n):
        out = tracker.update(LaneMeasurement(None, None), geometry=geom, dt_s=DT)
    assert out.direction is Direction.UNKNOWN


def test_predicted_fits_are_the_prior_for_the_next_frame(geom):
    tracker = LaneTracker()
    assert tracker.predicted_fits() == (None, None)
    run(tracker, geom, 10, offset=0.1, curv=1 / 1000)
    left, right = tracker.predicted_fits()
    s = tracker.m_per_px
    assert x_bottom_m(geom, left, s) == pytest.approx(-0.1 - 1.85, abs=0.02)
    assert x_bottom_m(geom, right, s) == pytest.approx(-0.1 + 1.85, abs=0.02)
    assert left[0] == pytest.approx(0.5 / 1000 * s, rel=0.05)  # a = K*s/2


# --- gating --------------------------------------------------------------------------------------


def test_wrong_candidate_far_from_prediction_is_rejected_and_track_unchanged(geom):
    tracker = LaneTracker()
    before = run(tracker, geom, 20, offset=0.1)
    # A crack 1.4 m inside the lane replaces the right line.
    y0 = geom.bev_size[1] - 1.0
    crack = LineMeasurement(line_fit(geom, -0.1 + 1.85 - 1.4, 0.0, 0.0), 600, (0.0, y0), 0.9)
    good = lane(geom, offset=0.1)
    out = tracker.update(LaneMeasurement(good.left, crack), geometry=geom, dt_s=DT)
    assert out.status == "partial"
    assert not out.right_measured and out.left_measured
    assert any(r.startswith("right:") and "from prediction" in r for r in out.rejected), out.rejected
    assert out.offset_m == pytest.approx(before.offset_m, abs=0.01)
    assert out.lane_width_m == pytest.approx(before.lane_width_m, abs=0.01)
    assert x_bottom_m(geom, out.right_fit, out.m_per_px) == pytest.approx(-0.1 + 1.85, abs=0.02)


def test_car_edge_with_wrong_heading_is_rejected(geom):
    tracker = LaneTracker()
    before = run(tracker, geom, 20)
    y0 = geom.bev_size[1] - 1.0
    # A car edge starts near the left line but leans 0.3 rad across the lane.
    edge = LineMeasurement(line_fit(geom, -1.8, 0.3, 0.0), 500, (0.0, y0), 0.5)
    out = tracker.update(LaneMeasurement(edge, lane(geom).right), geometry=geom, dt_s=DT)
    assert any(r.startswith("left: heading") for r in out.rejected), out.rejected
    assert out.heading_rad == pytest.approx(before.heading_rad, abs=0.005)


def test_both_candidates_wrong_are_bridged_and_listed(geom):
    tracker = LaneTracker()
    before = run(tracker, geom, 20)
    wrong = lane(geom, offset=1.5)  # both lines 1.5 m off: a neighbouring structure
    out = tracker.update(wrong, geometry=geom, dt_s=DT)
    assert out.status == "predicted"
    assert len([r for r in out.rejected if "from prediction" in r]) == 2
    assert out.offset_m == pytest.approx(before.offset_m, abs=0.01)


def test_implausible_pair_is_not_acquired(geom):
    tracker = LaneTracker()
    out = tracker.update(lane(geom, width=7.0), geometry=geom, dt_s=DT)
    assert out.status == "lost"
    assert any("width" in r for r in out.rejected)
    out = tracker.update(lane(geom, curv=0.0, heading=0.0, width=3.7), geometry=geom, dt_s=DT)
    assert out.status == "measured"


def test_consistent_pair_that_keeps_disagreeing_replaces_the_track(geom):
    cfg = TrackingConfig()
    tracker = LaneTracker(cfg)
    run(tracker, geom, 20, offset=0.0)
    # The true lane is 0.8 m away from what the track holds (e.g. a wrong start).
    outs = [tracker.update(lane(geom, offset=0.8), geometry=geom, dt_s=DT) for _ in range(cfg.reacquire_frames)]
    assert outs[0].status == "predicted"
    assert "re-acquired" in outs[-1].events
    assert outs[-1].offset_m == pytest.approx(0.8, abs=0.02)


def test_lane_change_relabels_instead_of_losing(geom):
    tracker = LaneTracker()
    statuses, offsets = [], []
    # Drift left at 0.5 m/s (0.02 m a frame) from the centre across the left line.
    for k in range(200):
        off = -0.02 * k
        # Once the camera is past the left line the search sees the next lane (one lane to the left).
        if off < -1.85:
            off += 3.7
        out = tracker.update(lane(geom, offset=off), geometry=geom, dt_s=DT)
        statuses.append(out.status)
        offsets.append(out.offset_m)
        if k > 5:
            assert out.offset_m == pytest.approx(off, abs=0.1), k
    assert "lost" not in statuses
    assert statuses.count("measured") >= 190


def test_invalid_inputs(geom):
    tracker = LaneTracker()
    with pytest.raises(ValueError, match="dt_s"):
        tracker.update(lane(geom), geometry=geom, dt_s=-0.04)
    with pytest.raises(TypeError, match="meas"):
        tracker.update(None, geometry=geom, dt_s=DT)
    with pytest.raises(ValueError, match="geometry"):
        tracker.update(lane(geom), geometry=replace(geom, m_per_px=0.0), dt_s=DT)
    bad = LineMeasurement((float("nan"), 0.0, 1.0), 10, (0.0, 1.0), 0.5)
    out = tracker.update(LaneMeasurement(bad, None), geometry=geom, dt_s=DT)
    assert out.status == "lost" and "left: invalid fit" in out.rejected
    out = tracker.update(lane(geom), geometry=geom, dt_s=0.0)  # a repeated still
    assert out.status == "measured"


def test_reset_forgets_everything(geom):
    tracker = LaneTracker()
    run(tracker, geom, 20, curv=1 / 500, left_cov=0.3)
    tracker.reset()
    assert tracker.predicted_fits() == (None, None)
    out = tracker.update(LaneMeasurement(None, None), geometry=geom, dt_s=DT)
    assert out.status == "lost" and out.direction is Direction.UNKNOWN
    assert out.left_type is LineType.UNKNOWN


def test_single_line_start_uses_nominal_width(geom):
    tracker = LaneTracker()
    out = tracker.update(lane(geom, offset=0.2, left=False), geometry=geom, dt_s=DT)
    assert out.status == "partial" and out.right_measured and not out.left_measured
    assert out.lane_width_m == pytest.approx(3.7, abs=0.01)
    assert out.offset_m == pytest.approx(0.2, abs=0.01)
    no_single = LaneTracker(replace(TrackingConfig(), acquire_single_line=False))
    assert no_single.update(lane(geom, left=False), geometry=geom, dt_s=DT).status == "lost"


def test_prior_scale_ratio_takes_the_middle_of_the_plausible_heights(geom):
    prior = replace(geom, camera_height_m=1.4, prior_height_range_m=(1.0, 2.4), source="auto")
    bounds = (0.65, 3.1)
    assert prior_scale_ratio(1.9, bounds, prior) == 1.0          # in bounds: the scale stays
    assert prior_scale_ratio(3.38, bounds, geom) is None          # a measured scale: no way out
    assert prior_scale_ratio(3.38, bounds, None) is None
    assert prior_scale_ratio(3.38, bounds, replace(prior, source="default")) is None   # the VP a guess too
    # heights 1.0 .. 1.4 * 3.1 / 3.38 put it in bounds: their middle, as a ratio of 1.4 m
    assert prior_scale_ratio(3.38, bounds, prior) == pytest.approx(0.5 * (1.0 / 1.4 + 3.1 / 3.38), rel=1e-9)
    assert prior_scale_ratio(5.0, bounds, prior) is None          # needs a camera under 1.0 m
    assert prior_scale_ratio(-3.38, bounds, prior) is None        # wrong side: no scale helps
    assert prior_scale_ratio(0.5, bounds, prior) == pytest.approx(0.5 * (0.65 / 0.5 + 2.4 / 1.4), rel=1e-9)


def test_single_line_out_of_bounds_starts_at_a_plausible_height_on_a_prior_scale(geom):
    cfg = TrackingConfig()
    prior = replace(geom, camera_height_m=1.4, prior_height_range_m=(1.0, 2.4), source="auto")
    meas = lane(prior, offset=1.53, right=False)               # left line at -3.38 m
    out = LaneTracker(cfg).update(meas, geometry=prior, dt_s=DT)
    r = 0.5 * (1.0 / 1.4 + 3.1 / 3.38)
    assert out.status == "partial" and out.left_measured and not out.right_measured
    assert out.m_per_px == pytest.approx(prior.m_per_px * r, rel=1e-6)
    assert out.lane_width_m == pytest.approx(3.7, abs=0.01)
    # the measured line is drawn where it was measured; the inferred one a 3.7 m lane away
    assert x_bottom_m(prior, out.left_fit) == pytest.approx(-3.38, abs=0.01)
    assert x_bottom_m(prior, out.right_fit) == pytest.approx(-3.38 + 3.7 / r, abs=0.02)
    # a measured scale, or the option off: no lane line at -3.38 m
    assert LaneTracker(cfg).update(lane(geom, offset=1.53, right=False), geometry=geom, dt_s=DT).status == "lost"
    off = replace(TrackingConfig(), single_prior_scale=False)
    assert LaneTracker(off).update(meas, geometry=prior, dt_s=DT).status == "lost"
    assert TrackingConfig().single_prior_scale      # on by default


# --- departure -------------------------------------------------------------------------------------


def test_departure_on_drift_towards_a_line_with_hysteresis(geom):
    cfg = TrackingConfig()
    tracker = LaneTracker(cfg)
    run(tracker, geom, 25)
    states, ttcs, offsets = [], [], []
    # Drift towards the left line at 0.5 m/s for 1.6 s (to -0.8 m), then back to the centre.
    path = [-0.02 * k for k in range(41)] + [-0.8 + 0.02 * k for k in range(41)] + [0.0] * 20
    for off in path:
        out = tracker.update(lane(geom, offset=off), geometry=geom, dt_s=DT)
        states.append(out.departure)
        ttcs.append(out.time_to_crossing_s)
        offsets.append(off)
    first = states.index(Departure.LEFT)
    # Warned before the car edge reaches the line (half-lane 1.85 - half-car 0.9 = 0.95 m)...
    assert offsets[first] > -0.95 + 0.2
    # ...because the time to crossing fell below the threshold.
    assert ttcs[first] < cfg.departure_ttc_s + 0.2
    assert Departure.RIGHT not in states
    # One warning episode: no flicker, and it clears once the car is back in the centre.
    transitions = sum(a != b for a, b in itertools.pairwise(states))
    assert transitions == 2, states
    assert states[-1] is Departure.NONE
    assert all(math.isinf(t) for t in ttcs[-5:])


def test_departure_when_already_over_and_not_for_a_centred_car(geom):
    tracker = LaneTracker()
    out = run(tracker, geom, 10, offset=1.2)  # right edge 0.25 m over the right line
    assert out.departure is Departure.RIGHT
    assert out.time_to_crossing_s == 0.0
    tracker.reset()
    out = run(tracker, geom, 30, offset=0.1)
    assert out.departure is Departure.NONE


def test_departure_does_not_flicker_on_a_single_noisy_frame(geom):
    tracker = LaneTracker()
    run(tracker, geom, 25)
    outs = [tracker.update(lane(geom, offset=-0.45), geometry=geom, dt_s=DT)]
    outs += [tracker.update(lane(geom, offset=0.0), geometry=geom, dt_s=DT) for _ in range(10)]
    assert all(o.departure is Departure.NONE for o in outs)


# --- line type -------------------------------------------------------------------------------------


def test_solid_and_dashed_from_coverage(geom):
    rng = np.random.default_rng(11)
    cfg = TrackingConfig()
    tracker = LaneTracker(cfg)
    for k in range(30):
        m = lane(geom, left_cov=float(rng.uniform(0.25, 0.55)), right_cov=float(rng.uniform(0.85, 1.0)))
        out = tracker.update(m, geometry=geom, dt_s=DT)
        if k < cfg.line_type_min_frames - 1:
            assert out.left_type is LineType.UNKNOWN and out.right_type is LineType.UNKNOWN
    assert out.left_type is LineType.DASHED
    assert out.right_type is LineType.SOLID
    # A few low-coverage frames of the solid line (shadow) do not flip it.
    for _ in range(3):
        out = tracker.update(lane(geom, left_cov=0.4, right_cov=0.3), geometry=geom, dt_s=DT)
    assert out.right_type is LineType.SOLID


# --- metre scale -----------------------------------------------------------------------------------


def test_scale_refinement_converges_to_lane_width_without_jumps(geom):
    cfg = TrackingConfig()
    tracker = LaneTracker(cfg)
    # The geometry's first scale is 12% small: the lane looks 3.26 m wide at it.
    true_s = geom.m_per_px
    start = replace(geom, m_per_px=true_s * 3.26 / 3.7)
    rng = np.random.default_rng(5)
    widths, scales = [], []
    for _ in range(300):
        noise = (rng.normal(0, [0.04, 0.005, 0.0003]), rng.normal(0, [0.04, 0.005, 0.0003]))
        out = tracker.update(lane(start, noise=noise, width=3.26), geometry=start, dt_s=DT)
        widths.append(out.lane_width_m)
        scales.append(out.m_per_px)
    steps = np.abs(np.diff(np.log(scales)))
    assert steps.max() <= cfg.scale_max_step + 1e-9
    assert widths[0] == pytest.approx(3.26, abs=0.12)  # one noisy frame
    assert np.mean(widths[-50:]) == pytest.approx(3.7, abs=0.05)
    assert scales[-1] == pytest.approx(true_s, rel=0.02)
    assert np.max(np.abs(np.diff(widths))) < 0.05


def test_scale_correction_survives_a_new_geometry(geom):
    tracker = LaneTracker()
    start = replace(geom, m_per_px=geom.m_per_px * 0.9)
    for _ in range(300):
        tracker.update(lane(start, width=3.7 * 0.9), geometry=start, dt_s=DT)
    assert tracker.m_per_px == pytest.approx(geom.m_per_px, rel=0.01)
    # A new geometry (a coarser view with its own first estimate, as far off as the first)
    # keeps the learnt correction factor.
    again = _shifted(start, dx_px=0.0, zoom=0.5)
    out = tracker.update(lane(again, width=3.7 * 0.9), geometry=again, dt_s=DT)
    assert out.status == "measured"
    assert out.lane_width_m == pytest.approx(3.7, abs=0.03)
    assert out.m_per_px == pytest.approx(2 * geom.m_per_px, rel=0.01)


# --- acquisition details, new geometry ---------------------------------------------------------------


def test_patchy_lone_line_does_not_start_a_track(geom):
    """A chessboard edge or a crack alone is not a lane; a long solid line alone is."""
    y0 = geom.bev_size[1] - 1.0
    short = LineMeasurement(line_fit(geom, 1.2, 0.06, 0.0), 200, (y0 * 0.6, y0 * 0.9), 0.3)
    out = LaneTracker().update(LaneMeasurement(None, short), geometry=geom, dt_s=DT)
    assert out.status == "lost"
    assert any("patchy" in r for r in out.rejected), out.rejected
    far = LineMeasurement(line_fit(geom, 3.6, 0.0, 0.0), 900, (0.0, y0), 0.95)
    assert LaneTracker().update(LaneMeasurement(None, far), geometry=geom, dt_s=DT).status == "lost"


def test_a_blurred_row_of_dots_alone_starts_a_track(geom):
    """A row of raised dots, blurred, is lit over the near 6-7 m only and about half of its
    rows there (TuSimple 8260 under blur 0.003: coverage 0.50-0.57, extent 0.24): alone on a
    still it is still the best evidence of the lane, and starts a track one nominal lane from
    it. A crack's or a chessboard's coverage (0.3 above) stays out."""
    y0 = geom.bev_size[1] - 1.0
    dots = LineMeasurement(line_fit(geom, 1.4, 0.0, 0.0), 120, (y0 * 0.74, y0), 0.52)
    out = LaneTracker().update(LaneMeasurement(None, dots), geometry=geom, dt_s=DT)
    assert out.status == "partial" and out.right_measured, out.rejected
    assert abs(out.offset_m) == pytest.approx(0.5 * TrackingConfig().nominal_width_m - 1.4, abs=0.05)


def test_implausible_pair_falls_back_to_its_good_line(geom):
    """A start with a solid line and a wild partner keeps the solid line alone."""
    good = lane(geom, offset=0.1)
    y0 = geom.bev_size[1] - 1.0
    wild = LineMeasurement(line_fit(geom, 5.5, 0.0, 0.0), 300, (0.0, y0), 0.4)
    out = LaneTracker().update(LaneMeasurement(good.left, wild), geometry=geom, dt_s=DT)
    assert out.status == "partial" and out.left_measured
    assert out.offset_m == pytest.approx(0.1, abs=0.02)
    assert any(r.startswith("pair: width") for r in out.rejected)


def test_noisy_short_line_curvature_does_not_block_a_start(geom):
    """Curvatures must agree within their fit noise: a short dashed fit is allowed more."""
    y0 = geom.bev_size[1] - 1.0
    left = LineMeasurement(line_fit(geom, -1.8, 0.0, 0.0007), 1200, (0.0, y0), 0.7)
    right = LineMeasurement(line_fit(geom, 1.9, 0.0, 0.006), 300, (0.45 * y0, y0), 0.3)
    out = LaneTracker().update(LaneMeasurement(left, right), geometry=geom, dt_s=DT)
    assert out.status == "measured"
    # The long line's curvature dominates the estimate.
    assert abs(out.curvature_per_m - 0.0007) < abs(out.curvature_per_m - 0.006)


def _shifted(geom: RoadGeometry, dx_px: float, zoom: float = 1.0) -> RoadGeometry:
    """The same road in a bird's-eye view moved right by ``dx_px`` and scaled by ``zoom``."""
    h = geom.bev_size[1] - 1.0
    # x' = zoom*(x - cx) + cx + dx ; y' = zoom*(y - h) + h  (bottom row stays the bottom row)
    T = np.array([[zoom, 0.0, (1 - zoom) * geom.camera_x_px + dx_px], [0.0, zoom, (1 - zoom) * h], [0.0, 0.0, 1.0]])
    return replace(
        geom,
        bev_from_image=T @ geom.bev_from_image,
        image_from_bev=np.linalg.inv(T @ geom.bev_from_image),
        m_per_px=geom.m_per_px / zoom,
        camera_x_px=geom.camera_x_px,
    )


def test_new_geometry_carries_the_track_over(geom):
    tracker = LaneTracker()
    run(tracker, geom, 30, offset=0.2, curv=1 / 1000)
    before = tracker.update(lane(geom, offset=0.2, curv=1 / 1000), geometry=geom, dt_s=DT)
    # The view is re-aimed: the road moves 15 px right of the camera column (0.17-0.28 m).
    new = _shifted(geom, dx_px=15.0)
    shift_m = 15.0 * geom.m_per_px
    out = tracker.update(lane(new, offset=0.2 - shift_m, curv=1 / 1000), geometry=new, dt_s=DT)
    assert out.status == "measured" and not out.rejected
    assert out.offset_m == pytest.approx(0.2 - shift_m, abs=0.01)
    assert out.offset_rate_mps == pytest.approx(before.offset_rate_mps, abs=0.02)  # no fake lateral motion
    # A zoomed view (finer px) with its own scale: metres stay metres.
    zoomed = _shifted(new, dx_px=0.0, zoom=1.5)
    out = tracker.update(lane(zoomed, offset=0.2 - shift_m, curv=1 / 1000), geometry=zoomed, dt_s=DT)
    assert out.status == "measured" and not out.rejected
    assert out.lane_width_m == pytest.approx(3.7, abs=0.02)
    assert out.curvature_per_m == pytest.approx(1 / 1000, rel=0.05)


def test_a_side_unseen_for_long_gets_a_fresh_search(geom):
    cfg = TrackingConfig()
    tracker = LaneTracker(cfg)
    run(tracker, geom, 10)
    for k in range(cfg.prior_drop_frames):
        assert tracker.predicted_fits()[0] is not None, k  # short gaps keep the band search
        tracker.update(lane(geom, left=False), geometry=geom, dt_s=DT)
    left, right = tracker.predicted_fits()
    assert left is None and right is not None
    assert tracker.is_tracking
    tracker.update(lane(geom), geometry=geom, dt_s=DT)
    assert all(f is not None for f in tracker.predicted_fits())
    # A track started from one line asks for a search of the other side at once.
    single = LaneTracker(cfg)
    single.update(lane(geom, left=False), geometry=geom, dt_s=DT)
    assert single.predicted_fits()[0] is None and single.predicted_fits()[1] is not None


def test_a_less_lane_like_pair_does_not_replace_a_good_track_quickly(geom):
    """A car edge beside the dashes forms a self-consistent but skewed pair: it must persist
    much longer than a plausible alternative before it replaces the track."""
    cfg = TrackingConfig()
    tracker = LaneTracker(cfg)
    run(tracker, geom, 20)
    y0 = geom.bev_size[1] - 1.0
    right = lane(geom).right
    skewed = LineMeasurement(line_fit(geom, -2.5, 0.07, 0.0), 500, (0.0, y0), 0.3)  # 4.35 m, 0.07 rad
    outs = [tracker.update(LaneMeasurement(skewed, right), geometry=geom, dt_s=DT) for _ in range(cfg.reacquire_max_frames - 1)]
    assert all("re-acquired" not in o.events for o in outs)
    assert outs[-1].status == "partial" and outs[-1].lane_width_m == pytest.approx(3.7, abs=0.05)
    out = tracker.update(LaneMeasurement(skewed, right), geometry=geom, dt_s=DT)
    assert "re-acquired" in out.events  # in the end the persistent evidence wins


def test_direction_holds_when_curvature_hovers_at_a_threshold(geom):
    cfg = TrackingConfig()
    rng = np.random.default_rng(21)
    sigma = np.array([0.03, 0.006, 0.0005])
    tracker = LaneTracker(cfg)
    directions = []
    for _ in range(300):  # 12 s right at the slight/strong boundary (R = 700 m)
        noise = (rng.normal(0, sigma), rng.normal(0, sigma))
        out = tracker.update(lane(geom, curv=cfg.direction_strong_per_m, noise=noise), geometry=geom, dt_s=DT)
        directions.append(out.direction)
    assert set(directions) <= {Direction.SLIGHT_RIGHT, Direction.RIGHT}
    assert sum(a != b for a, b in itertools.pairwise(directions)) <= 2


def test_lane_change_when_the_search_keeps_following_the_same_lines(geom):
    """A band search sticks to the physical lines: past the left line the tracker re-labels.

    The car drifts left at 0.6 m/s; the measurements keep describing the old lane (offset
    beyond -w/2, the crossed line now right of the camera). Once the car centre is past the
    line the crossed line becomes the right line of the new ego lane, whose left line is
    measured again a few frames later.
    """
    tracker = LaneTracker()
    run(tracker, geom, 10)
    outs, truth = [], []
    changed_at = None
    for k in range(1, 130):
        off_old = -0.024 * k  # offset relative to the old lane
        if changed_at is None:
            meas = lane(geom, offset=off_old)
        else:
            # Right line = the crossed line; new left line found again 3 frames after the change.
            meas = lane(geom, offset=off_old + 3.7, left=k > changed_at + 3)
        out = tracker.update(meas, geometry=geom, dt_s=DT)
        if changed_at is None and "lane change to the left" in out.events:
            changed_at = k
            assert -0.024 * k < -1.85  # only once the car centre is past the line
            assert out.status == "partial" and out.right_measured and not out.left_measured
        outs.append(out)
        truth.append(off_old if changed_at is None else off_old + 3.7)
    assert changed_at is not None
    assert all(o.status != "lost" for o in outs)
    assert [o.offset_m for o in outs[-20:]] == pytest.approx(truth[-20:], abs=0.05)
    assert outs[-1].status == "measured"
    # Warned while crossing; no warning for the line being left behind afterwards.
    assert Departure.LEFT in [o.departure for o in outs[:changed_at]]
    assert all(o.departure is Departure.NONE for o in outs[changed_at + 10 :])
    assert all(o.time_to_crossing_s > 0 for o in outs[changed_at + 10 :])


# --- real footage (../shared/data) -----------------------------------------------------------------

# What is known about each shared clip by looking at it: the drivers stay in their lane, the
# line types of the ego lane, and whether the road is straight.
REAL_VIDEOS = {
    "carnd_p1_solidWhiteRight.mp4": {"types": (LineType.DASHED, LineType.SOLID), "straight": True},
    "carnd_p1_challenge_720x576.mp4": {"types": (LineType.SOLID, LineType.DASHED), "straight": False},
    "carnd_adv_project_video_shadow_segment.mp4": {"types": (LineType.SOLID, LineType.DASHED), "straight": None},
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(REAL_VIDEOS))
def test_tracking_on_real_video(shared_data, name):
    import cv2

    from lane import LanePipeline

    path = shared_data / "videos" / name
    if not path.is_file():
        pytest.skip(f"{path} not found")
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"cannot open {path}"
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    pipe = LanePipeline(fps=fps)
    results = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        results.append(pipe.process(frame))
    cap.release()
    assert len(results) > 100
    known = REAL_VIDEOS[name]
    # The gates do not refuse real lines: nearly every frame keeps both lines measured.
    assert sum(r.measured for r in results) >= 0.95 * len(results)
    assert all(r.departure is Departure.NONE for r in results)
    directions = [r.direction for r in results]
    assert sum(a != b for a, b in itertools.pairwise(directions)) <= 2
    if known["straight"] is True:
        assert directions.count(Direction.STRAIGHT) >= 0.9 * len(results)
    elif known["straight"] is False:
        assert Direction.STRAIGHT not in directions[len(results) // 2 :]
    last = results[-1]
    assert (last.left.line_type, last.right.line_type) == known["types"]
    widths = np.array([r.lane_width_m for r in results if r.measured])
    assert widths.std() <= 0.1
    assert np.median(np.abs(np.diff([r.offset_m for r in results]))) <= 0.02


def test_predicted_fits_in_a_new_geometry(geom):
    tracker = LaneTracker()
    run(tracker, geom, 10, offset=0.2)
    new = _shifted(geom, dx_px=12.0)
    left_old, right_old = tracker.predicted_fits()
    left, right = tracker.predicted_fits(new)
    # Same road lines, 12 px further right in the new view (a pure shift here).
    assert left[2] == pytest.approx(left_old[2] + 12.0, abs=0.05)
    assert right[2] == pytest.approx(right_old[2] + 12.0, abs=0.05)
    assert left[0] == pytest.approx(left_old[0], abs=1e-9)
    assert tracker.predicted_fits() == (left_old, right_old)  # nothing changed inside


# --- votes (lane/tracking/votes.py) -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("offset", "rate", "expected", "ttc"),
    [
        (-0.45, -0.6, Departure.LEFT, 0.5 / 0.6),  # left edge 0.5 m from the line, closing at 0.6 m/s
        (-0.45, -0.2, Departure.NONE, 2.5),    # same place, slower: 2.5 s away
        (0.45, 0.6, Departure.RIGHT, 0.5 / 0.6),
        (0.0, 0.05, Departure.NONE, math.inf),  # drift below the noise floor is no approach
        (-1.0, 0.0, Departure.LEFT, 0.0),      # edge 0.05 m over the left line, not moving
        (-1.0, 0.5, Departure.NONE, 3.9),      # over it but moving back: 3.9 s to the right line
    ],
)
def test_departure_assessment_and_time_to_crossing(offset, rate, expected, ttc):
    from lane.tracking.votes import DepartureMonitor

    raw, t = DepartureMonitor(TrackingConfig()).assess(offset, rate, 3.7)
    assert raw is expected
    assert t == pytest.approx(ttc)


def test_direction_vote_needs_a_majority_to_change():
    from lane.tracking.votes import DirectionVote

    cfg = TrackingConfig()
    vote = DirectionVote(cfg)
    assert vote.update(0.0) is Direction.STRAIGHT  # the first answer at once
    shown = [vote.update(-1 / 1000) for _ in range(cfg.direction_min_votes)]
    assert shown[: cfg.direction_min_votes - 1] == [Direction.STRAIGHT] * (cfg.direction_min_votes - 1)
    assert shown[-1] is Direction.SLIGHT_LEFT
    assert vote.update(None) is Direction.SLIGHT_LEFT  # one frame without a lane changes nothing
