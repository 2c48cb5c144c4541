"""Issue 12 on rendered roads with known truth: vehicle distance, ego speed, far-field lead.

Goals (issue 12): distance error <= 10 % between 8 and 60 m; the vehicle found on >= 90 %
of in-view frames and none reported on >= 98 % of frames without one; speed error <= 5 %
on dashed roads; the direction changes >= 1.5 s before a bend and never on a straight.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lane.config import LaneConfig
from lane.io.yuv import I420Frame
from lane.pipeline import LanePipeline
from lane.result import Direction
from tests.synthetic import SyntheticRoad, Vehicle, drive

FPS = 25.0


def _run(spec, n, **kw):
    pipe = LanePipeline(LaneConfig(), fps=FPS)
    out = []
    for frame, truth in drive(spec, n, fps=FPS, **kw):
        out.append((pipe.process(I420Frame.from_bgr(frame)), truth))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("size", [(1280, 720), (960, 540)])
def test_lead_vehicle_distance_closing_and_speed(size):
    spec = SyntheticRoad(width_px=size[0], height_px=size[1], seed=3)
    # lead closes from 58 m to 10 m at 8 m/s while the car slows from 26 to 20 m/s
    runs = _run(spec, 150, speed_mps=lambda t: 26.0 - t, lead_distance_m=lambda t: 58.0 - 8.0 * t)
    in_view = [(r, t) for r, t in runs[5:] if 8.0 <= t["lead_distance_m"] <= 60.0]
    found = [(r, t) for r, t in in_view if r.vehicle_ahead is not None]
    assert len(found) >= 0.9 * len(in_view)
    err = [abs(r.vehicle_ahead.distance_m - t["lead_distance_m"]) / t["lead_distance_m"] for r, t in found]
    assert max(err) <= 0.10, max(err)
    closing = [r.vehicle_ahead.closing_mps for r, _ in found if r.vehicle_ahead.closing_mps is not None]
    assert abs(float(np.median(closing)) - 8.0) < 1.0
    assert any(r.forward_collision_warning for r, _ in found)   # ttc < 2.5 s once nearer than 20 m
    assert all(not r.forward_collision_warning for r, t in found if t["lead_distance_m"] > 8.0 * 4)
    speeds = [(r.speed_mps, t["speed_mps"]) for r, t in runs if r.speed_mps is not None]
    assert len(speeds) >= 0.5 * len(runs)
    rel = np.array([abs(v - tv) / tv for v, tv in speeds])
    # every frame within the goal, also behind a lead at ~16 m where only ~10 m of road are
    # left to correlate (measured max 4.0 % at 1280x720, 3.5 % at 960x540; median 0.6-0.7 %)
    assert float(rel.max()) <= 0.05, float(rel.max())
    assert float(np.median(rel)) <= 0.015


@pytest.mark.slow
def test_no_vehicle_no_report_and_neighbour_lane():
    spec = SyntheticRoad(seed=5)
    runs = _run(spec, 100, speed_mps=27.0)
    assert sum(r.vehicle_ahead is None for r, _ in runs) >= 0.98 * len(runs)
    speeds = [r.speed_mps for r, _ in runs if r.speed_mps is not None]
    assert len(speeds) >= 0.8 * len(runs)
    rel = np.array([abs(v - 27.0) / 27.0 for v in speeds])
    # the view is aimed by the pipeline itself (not given) and a little off (camera height
    # 1.54 m for 1.5 m): measured max 2.4 %, p95 1.6 %, median 0.6 % (150 frames)
    assert rel.max() <= 0.05 and float(np.percentile(rel, 95)) <= 0.03 and float(np.median(rel)) <= 0.01, rel.max()
    # a car in the left lane is not the vehicle ahead
    side = _run(spec.with_(vehicles=(Vehicle(distance_m=25.0, lane=-1),)), 30, speed_mps=27.0)
    assert all(r.vehicle_ahead is None for r, _ in side)
    assert sum(any(v.lane == "left" for v in r.vehicles_beside) for r, _ in side[5:]) >= 0.9 * 25


@pytest.mark.slow
def test_speed_follows_a_ramp():
    """20 m/s, then +8 m/s over 3 s (2.7 m/s2), then 28 m/s: the speed must follow, not be smoothed flat."""
    runs = _run(SyntheticRoad(seed=6), 150, speed_mps=lambda t: 20.0 + 8.0 * min(max(t - 1.0, 0.0) / 3.0, 1.0))
    got = [(t["time_s"], r.speed_mps, t["speed_mps"]) for r, t in runs if r.speed_mps is not None]
    assert len(got) >= 0.9 * len(runs)
    rel = np.array([v / tv - 1.0 for _, v, tv in got])
    assert float(np.abs(rel).max()) <= 0.05, float(np.abs(rel).max())          # measured 4.0 %
    ramp = [e for (t, _, _), e in zip(got, rel) if 1.5 <= t <= 4.0]
    # a median of 9 frames lags ~0.16 s: ~2 % low while accelerating (measured median -1.4 %);
    # a speed held at 20 m/s would read 17 % low here
    assert -0.03 <= float(np.median(ramp)) <= 0.01
    before = [v for t, v, _ in got if t < 0.96]
    after = [v for t, v, _ in got if t >= 4.5]
    assert abs(float(np.median(after)) / 28.0 - 1.0) <= 0.015                  # measured +0.1 %
    assert float(np.mean(after)) - float(np.mean(before)) >= 7.0               # true: 8 m/s


@pytest.mark.slow
@pytest.mark.parametrize("curvature", [1 / 400, -1 / 500])
def test_direction_announced_before_the_bend(curvature):
    speed = 25.0
    spec = SyntheticRoad(seed=7, bend_at_m=90.0, curvature_per_m=curvature)
    runs = _run(spec, 100, speed_mps=speed)
    first = next((t for r, t in runs if r.direction not in (Direction.STRAIGHT, Direction.UNKNOWN)), None)
    assert first is not None
    lead_s = first["bend_distance_m"] / speed
    assert lead_s >= 1.5, lead_s
    side = "right" if curvature > 0 else "left"
    assert side in runs[-1][0].direction.value


@pytest.mark.slow
def test_direction_never_flips_on_a_straight():
    runs = _run(SyntheticRoad(seed=9), 100, speed_mps=30.0)
    assert all(r.direction in (Direction.STRAIGHT, Direction.UNKNOWN) for r, _ in runs)
    assert all(r.lookahead_curvature_per_m in (None, 0.0) or abs(r.lookahead_curvature_per_m) < 1 / 2500
               for r, _ in runs)


def test_headway_and_following_events():
    from lane.config import VehicleConfig
    from lane.vehicles.track import FollowingMonitor

    mon = FollowingMonitor(VehicleConfig())
    states = [mon.update(0.8, dt_s=1 / FPS) for _ in range(int(3.5 * FPS))]
    assert not any(states[: int(2.9 * FPS)]) and states[-1]
    assert mon.update(None, dt_s=1 / FPS)   # a one-frame gap does not end the run
    assert mon.update(0.8, dt_s=1 / FPS)
    for _ in range(int(FPS)):
        mon.update(2.0, dt_s=1 / FPS)
    assert not mon.update(2.0, dt_s=1 / FPS)
    assert math.isfinite(VehicleConfig().follow_min_s)
