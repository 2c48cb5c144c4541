"""The single-frame vehicle detector and the per-frame fields, on rendered frames (fast)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from lane.config import LaneConfig
from lane.geometry.road import build_geometry
from lane.io.telemetry import CSV_FIELDS, TelemetryRecorder, csv_row, frame_record
from lane.io.yuv import I420Frame
from lane.render.text import hud_text
from lane.result import FrameResult, Line, VehicleAhead
from lane.vehicles import find_vehicles
from lane.vehicles.lights import red_blobs, scene_gray
from lane.vehicles.symmetry import body_symmetry
from tests.nightscenes import NIGHT, night_lead, night_road, oncoming, red_decoys, street_lights, wet_reflections
from tests.synthetic import SyntheticRoad, Vehicle, draw_road, vehicle_box

CFG = LaneConfig()


def _geometry(spec: SyntheticRoad):
    return build_geometry((spec.width_px, spec.height_px), spec.vanishing_point(), cfg=CFG.geometry,
                          bottom_y=spec.height_px - 0.5, lane_width_px=spec.bottom_lane_width_px())


@pytest.mark.parametrize("size", [(1280, 720), (960, 540)])
@pytest.mark.parametrize(("distance", "lane"), [(9.0, 0), (20.0, 0), (45.0, 0), (20.0, -1), (30.0, 1)])
def test_contact_row_gives_the_distance(size, distance, lane):
    spec = SyntheticRoad(width_px=size[0], height_px=size[1], seed=1)
    car = Vehicle(distance_m=distance, lane=lane)
    found = find_vehicles(I420Frame.from_bgr(draw_road(spec.with_(vehicles=(car,)))), _geometry(spec), cfg=CFG.vehicles)
    want = {0: "ego", -1: "left", 1: "right"}[lane]
    assert [c.lane for c in found] == [want]
    assert found[0].distance_m == pytest.approx(distance, rel=0.05)
    x0, _, x1, y1 = vehicle_box(spec, car)
    px_per_m = (x1 - x0) / car.width_m
    assert found[0].box[3] == pytest.approx(y1, abs=2.0)                 # the contact row
    # the sides within a lateral sample (~0.23 m) for the ego lane; a car beside reads up
    # to ~0.5 m wide on its outer side (the band's rows see its face further out)
    tol = (0.3 if lane == 0 else 0.6) * px_per_m + 2
    assert found[0].box[0] == pytest.approx(x0, abs=tol)
    assert found[0].box[2] == pytest.approx(x1, abs=tol)


def test_empty_road_and_a_shadow_across_it_are_no_vehicle():
    spec = SyntheticRoad(seed=2)
    g = _geometry(spec)
    assert find_vehicles(draw_road(spec), g, cfg=CFG.vehicles) == ()
    # a bridge's shadow: a dark band across the whole road (12 m deep) 25 m ahead
    frame = draw_road(spec).copy()
    _, y_far = spec.image_from_ground(np.array([0.0]), np.array([37.0]))
    _, y_near = spec.image_from_ground(np.array([0.0]), np.array([25.0]))
    frame[int(y_far[0]):int(y_near[0])] = (frame[int(y_far[0]):int(y_near[0])] * 0.35).astype(np.uint8)
    assert find_vehicles(frame, g, cfg=CFG.vehicles) == ()


def test_lane_fill_stops_at_the_contact_row_and_fields_reach_telemetry_and_hud():
    ys = np.linspace(700.0, 420.0, 20)
    left = Line(bev_fit=(0.0, 0.0, 50.0), image_xy=np.column_stack([400 + 0 * ys, ys]).astype(np.float32))
    right = Line(bev_fit=(0.0, 0.0, 120.0), image_xy=np.column_stack([800 + 0 * ys, ys]).astype(np.float32))
    car = VehicleAhead(distance_m=23.4, lane="ego", closing_mps=9.0, ttc_s=2.2, box=(560.0, 420.0, 700.0, 500.0),
                       confidence=0.8)
    r = FrameResult(frame_index=0, detected=True, left=left, right=right, vehicle_ahead=car,
                    forward_collision_warning=True, speed_mps=25.0, headway_s=0.94)
    poly = r.lane_polygon()
    assert poly[:, 1].min() == 500 and poly[:, 1].max() == 700
    rec = frame_record(0, 0.0, r)
    assert rec["vehicle_ahead"]["distance_m"] == 23.4 and rec["vehicle_ahead"]["box"] == [560.0, 420.0, 700.0, 500.0]
    row = dict(zip(CSV_FIELDS, csv_row(rec)))
    assert row["vehicle_distance_m"] == 23.4 and row["forward_collision_warning"] == 1 and row["headway_s"] == 0.94
    text = hud_text(r)
    assert text.alert == "FORWARD COLLISION WARNING" and text.ahead == "Speed: 90 km/h  Headway: 0.9 s"
    assert hud_text(FrameResult(frame_index=0)).ahead == "Speed: --"
    rec_none = frame_record(1, 0.04, FrameResult(frame_index=1))
    assert rec_none["vehicle_ahead"] is None and rec_none["speed_mps"] is None and rec_none["headway_s"] is None


def test_flag_runs_become_events():
    rec = TelemetryRecorder(fps=25.0)
    for i in range(40):
        rec.add(i, FrameResult(frame_index=i, forward_collision_warning=10 <= i < 20, following_too_closely=i >= 30))
    s = rec.summary()
    assert s["collision_warning_events"] == [{"start_frame": 10, "start_s": 0.4, "end_frame": 19, "end_s": 0.76,
                                              "duration_s": 0.4}]
    assert s["following_events"][0]["start_frame"] == 30 and s["following_events"][0]["end_frame"] == 39


# --- night: tail lights; symmetry; the body's sides -------------------------------------------

DEEP_NIGHT = dict(scene_gain=0.02, headlight_reach_m=8.0)   # the band under a far car is as black as the road


@pytest.mark.parametrize("distance", [15.0, 40.0, 58.0])
def test_tail_light_pair_gives_the_vehicle_when_the_band_is_not_seen(distance):
    spec = night_road(seed=11, **DEEP_NIGHT).with_(vehicles=(night_lead(distance_m=distance),))
    found = find_vehicles(I420Frame.from_bgr(draw_road(spec)), _geometry(spec), cfg=CFG.vehicles)
    assert [c.lane for c in found] == ["ego"]
    c = found[0]
    # the synthetic lamps are 1.49 m apart, the nominal spacing 1.45 m: a few per cent
    assert c.distance_m == pytest.approx(distance, rel=0.10)
    if c.cue == "lights":     # the distance rests on a nominal car: said so in the score
        assert c.score <= 0.5
    x0, _, x1, _ = vehicle_box(spec, spec.vehicles[0])
    assert x0 - 0.3 * (x1 - x0) < 0.5 * (c.box[0] + c.box[2]) < x1 - 0.3 * (x1 - x0) + (x1 - x0) * 0.6


@pytest.mark.parametrize("gain", [NIGHT["scene_gain"], DEEP_NIGHT["scene_gain"]])
def test_night_lights_that_are_not_a_car_are_no_vehicle(gain):
    lamps = tuple(street_lights()(0.0, 7.0)) + oncoming(30.0) + oncoming(60.0, x_m=-4.0) + wet_reflections() + red_decoys()
    spec = night_road(seed=12, scene_gain=gain, lamps=lamps)
    assert find_vehicles(I420Frame.from_bgr(draw_road(spec)), _geometry(spec), cfg=CFG.vehicles) == ()


def test_red_lamps_by_day_are_not_the_light_cue():
    day = SyntheticRoad(seed=13, vehicles=(Vehicle(distance_m=30.0), Vehicle(distance_m=22.0, lane=-1, lights_on=True)))
    frame = I420Frame.from_bgr(draw_road(day))
    assert scene_gray(frame) > CFG.vehicles.light_max_scene_gray        # daylight: the cue is off
    unlit = I420Frame.from_bgr(draw_road(day.with_(vehicles=day.vehicles[:1])))
    assert red_blobs(unlit, (0, day.height_px, 0, day.width_px), cfg=CFG.vehicles) == []   # red, but not lit
    night = night_road(seed=13, vehicles=(night_lead(distance_m=30.0),))
    frame = I420Frame.from_bgr(draw_road(night))
    assert scene_gray(frame) < CFG.vehicles.light_max_scene_gray
    blobs = red_blobs(frame, (0, night.height_px, 0, night.width_px), cfg=CFG.vehicles)
    assert len(blobs) == 2 and abs(blobs[0].y - blobs[1].y) < 2.0


def test_symmetry_scores_a_car_high_and_one_sided_edges_low():
    spec = SyntheticRoad(seed=14, vehicles=(Vehicle(distance_m=20.0),))
    plane = I420Frame.from_bgr(draw_road(spec)).y
    x0, _, x1, y1 = vehicle_box(spec, spec.vehicles[0])
    ppm = (x1 - x0) / 1.8
    face = (x0, y1 - 1.2 * ppm, x1, y1 - 0.2 * ppm)
    score, (sl, sr) = body_symmetry(plane, face, 1.3 * ppm)
    assert score > 0.5
    assert sl == pytest.approx(x0, abs=0.15 * ppm) and sr == pytest.approx(x1, abs=0.15 * ppm)
    # a tree's shadow across the lane, car-wide, with its trunk at the left end and a shrub
    # at the right: vertical edges at both ends (the edge test passes), nothing mirrors
    road = draw_road(SyntheticRoad(seed=14)).copy()
    u, v = spec.image_from_ground(np.array([-0.9, 0.9, 0.9, -0.9]), np.array([20.0, 20.0, 23.0, 23.0]))
    cv2.fillConvexPoly(road, np.round(np.column_stack([u, v])).astype(np.int32), (25, 25, 25))
    r0 = int(y1 - 1.5 * ppm)
    road[r0:int(y1), int(x0):int(x0 + 0.25 * ppm)] = 30
    shrub = road[r0:int(y1), int(x1 - 0.2 * ppm):int(x1 + 0.2 * ppm)]
    shrub[:] = np.random.default_rng(1).integers(30, 200, size=shrub.shape[:2])[..., None]
    score, _ = body_symmetry(cv2.cvtColor(road, cv2.COLOR_BGR2GRAY), face, 1.3 * ppm)
    assert score < CFG.vehicles.min_symmetry
    assert find_vehicles(road, _geometry(spec), cfg=CFG.vehicles) == ()
    # without the symmetry check it would be a car
    loose = dataclasses.replace(CFG.vehicles, min_symmetry=-1.0)
    assert [c.lane for c in find_vehicles(road, _geometry(spec), cfg=loose)] == ["ego"]


@pytest.mark.parametrize(("lane", "shadow"), [(0, 0.6), (0, -0.6), (1, 0.6), (-1, -0.6)])
@pytest.mark.parametrize("distance", [12.0, 25.0])
def test_box_is_the_body_not_its_cast_shadow(lane, shadow, distance):
    spec = SyntheticRoad(seed=15, right_style="dashed")
    car = Vehicle(distance_m=distance, lane=lane, shadow_m=shadow)
    spec = spec.with_(vehicles=(car,))
    found = find_vehicles(I420Frame.from_bgr(draw_road(spec)), _geometry(spec), cfg=CFG.vehicles)
    assert len(found) == 1
    x0, _, x1, _ = vehicle_box(spec, car)
    ppm = (x1 - x0) / car.width_m
    # the dark run holds the shadow (0.6 m; before the symmetry trim the box was 0.7 m too
    # wide on that side); the body's sides are within 0.2 m
    assert found[0].box[0] == pytest.approx(x0, abs=0.2 * ppm)
    assert found[0].box[2] == pytest.approx(x1, abs=0.2 * ppm)
    assert found[0].width_m == pytest.approx(car.width_m, abs=0.3)


def test_tracker_searches_every_other_frame_and_predicts_between():
    """With ``search_every`` 2 the tracker asks for a search on every other frame; a held
    frame gives no track a hit or a miss, and reports each confirmed track at now: its
    distance on the line through its measured history once it has one (before: the last
    measured distance), its last box."""
    from lane.vehicles.detect import VehicleCandidate
    from lane.vehicles.track import VehicleTracker

    cfg = dataclasses.replace(CFG.vehicles, search_every=2)
    tracker = VehicleTracker(cfg)
    dt, closing = 0.04, 8.0
    due, reports = [], []
    for i in range(40):
        due.append(tracker.search_due())
        distance = 50.0 - closing * dt * i
        if due[-1]:
            seen = VehicleCandidate(lane="ego", distance_m=distance, lateral_m=0.0, width_m=1.8,
                                    box=(600.0, 300.0, 680.0, 360.0 + i), score=0.8)
            reports.append((distance, tracker.update((seen,), dt_s=dt)))
        else:
            reports.append((distance, tracker.hold(dt_s=dt)))
    assert due == [i % 2 == 0 for i in range(40)]
    assert not any(r for _, r in reports[:4])                 # three searched frames confirm: frame 4
    for i, (distance, report) in enumerate(reports[4:], start=4):
        (car,) = report
        want = distance if car.closing_mps is not None else reports[i - i % 2][0]
        assert car.measured and abs(car.distance_m - want) < 0.05, (i, car.distance_m, want)
        assert car.box[3] == 360.0 + (i - i % 2)             # the last searched frame's box
    assert abs(reports[-1][1][0].closing_mps - closing) < 0.05
    tracker.reset()
    assert tracker.search_due()
