"""lane.geometry.horizon: the metre scale comes from the width measurement the caller hands in."""

import dataclasses
import functools
import math

import numpy as np
import pytest

from lane.config import GeometryConfig, ThresholdConfig
from lane.evaluation.conditions import parse_condition
from lane.geometry.horizon import estimate_geometry
from lane.geometry.road import lane_width_px_for_height
from lane.markings.width import marking_lane_width
from tests.synthetic import SyntheticRoad, draw_road

CFG = GeometryConfig()
MARKINGS = functools.partial(marking_lane_width, cfg=CFG, tcfg=ThresholdConfig())


@pytest.fixture(scope="module")
def road():
    spec = SyntheticRoad(width_px=960, height_px=540, supersample=1)
    return spec, draw_road(spec)


def true_width_px(spec, row: float) -> float:
    lx, rx = spec.line_x_at_rows(np.array([row]))
    return float(rx[0] - lx[0])     # between the marking centres, image px


def test_the_marking_measurement_gives_the_lane_width_at_the_bottom_row(road):
    spec, frame = road
    g = estimate_geometry(frame, cfg=CFG, measure_width=MARKINGS)
    assert g.source == "auto"
    truth = true_width_px(spec, g.bottom_y)
    assert g.lane_width_px == pytest.approx(truth, rel=0.05)


def test_a_measurement_that_finds_nothing_leaves_the_scale_to_the_camera_height(road):
    # Without a measurement the segment estimate is the scale; a measurement that finds no
    # lane in the segment estimate's view does not confirm it (the nearest strong segment
    # peaks may be a kerb or a railing: CULane 04800 at low-res 0.5), so the default camera
    # height sets it. The VP is the segments' either way.
    spec, frame = road
    segments_only = estimate_geometry(frame, cfg=CFG)
    nothing = estimate_geometry(frame, cfg=CFG, measure_width=lambda frame_bgr, geometry: None)
    assert nothing.vanishing_point == segments_only.vanishing_point
    assert segments_only.lane_width_px == pytest.approx(true_width_px(spec, segments_only.bottom_y), rel=0.1)
    default = lane_width_px_for_height(nothing.vanishing_point, nothing.image_size, nothing.bottom_y,
                                       CFG.default_camera_height_m, cfg=CFG)
    assert nothing.lane_width_px == pytest.approx(default, rel=1e-6)
    assert abs(default - segments_only.lane_width_px) > 0.02 * segments_only.lane_width_px   # a different scale


def test_the_measured_width_is_the_scale_when_it_is_plausible(road):
    _, frame = road
    base = estimate_geometry(frame, cfg=CFG)
    g = estimate_geometry(frame, cfg=CFG, measure_width=lambda frame_bgr, geometry: 1.05 * base.lane_width_px)
    assert g.lane_width_px == pytest.approx(1.05 * base.lane_width_px)
    assert g.camera_height_m == pytest.approx(base.camera_height_m / 1.05, rel=0.02)   # width ~ 1 / height


def test_a_width_its_own_view_does_not_confirm_is_not_the_scale(road):
    # The first pass measures a plausible width (1.3 x); in the view built with it the same
    # measurement spans a neighbour lane (3 x, no camera height gives it): not confirmed,
    # so the segment estimate stays. A measurement its view confirms is taken (test above).
    _, frame = road
    base = estimate_geometry(frame, cfg=CFG)

    def drifting(frame_bgr, geometry):
        first_view = abs(geometry.lane_width_px - base.lane_width_px) < 1.0
        return (1.3 if first_view else 3.0) * base.lane_width_px

    g = estimate_geometry(frame, cfg=CFG, measure_width=drifting)
    assert g.lane_width_px == pytest.approx(base.lane_width_px, rel=1e-6)


@pytest.mark.parametrize("size", [(960, 540), (1640, 590)])
@pytest.mark.parametrize("amount", [0.6, 0.75])
def test_a_hazed_road_still_gives_its_vanishing_point(size, amount):
    # Haze lifts the median the Canny thresholds follow while it scales every edge by
    # 1 - amount: counted from the lifted black level the road's lines are found again.
    spec = SyntheticRoad(width_px=size[0], height_px=size[1], supersample=1, seed=3)
    hazed = parse_condition(f"haze:amount={amount}").apply(draw_road(spec), key="synthetic")
    g = estimate_geometry(hazed, cfg=CFG)
    assert g.source == "auto"
    vx, vy = spec.vanishing_point()
    assert math.hypot(g.vanishing_point[0] - vx, g.vanishing_point[1] - vy) <= 0.01 * size[0]


@pytest.mark.parametrize("size", [(960, 540), (1640, 590)])
def test_a_dim_blurred_road_still_gives_its_vanishing_point(size):
    # A night frame: every level scaled to 12 % (the brightest paint at 27 of 255) and
    # softened by a 2 px blur (at 960 wide). Its edges' gradients fall under Canny's fixed
    # floors (grey levels), which now scale with the frame's bright end.
    import cv2

    spec = SyntheticRoad(width_px=size[0], height_px=size[1], supersample=1, seed=3)
    soft = cv2.GaussianBlur(draw_road(spec), (0, 0), 2.0 * size[0] / 960)
    dim = np.round(soft.astype(np.float32) * 0.12).astype(np.uint8)
    g = estimate_geometry(dim, cfg=CFG)
    assert g.source == "auto"
    vx, vy = spec.vanishing_point()
    assert math.hypot(g.vanishing_point[0] - vx, g.vanishing_point[1] - vy) <= 0.01 * size[0]


def test_blurred_retries_lower_canny_s_floors_by_the_share_of_the_gradient_the_blur_leaves():
    from lane.geometry.horizon import blurred_floor_passes

    r = CFG.vp_retry_edge_scale
    assert blurred_floor_passes(1.0, 1.0, cfg=CFG) == ()                   # sharp: no extra pass
    assert np.allclose(blurred_floor_passes(0.6, 0.3, cfg=CFG), ((0.6 * r, 0.6), (0.3 * r, 0.3)))
    assert np.allclose(blurred_floor_passes(0.6, 0.6, cfg=CFG), ((0.6 * r, 0.6),))
    assert blurred_floor_passes(0.6, 0.3, cfg=dataclasses.replace(CFG, vp_floor_follows_blur=False)) == ()


@pytest.mark.parametrize("sigma", [0.003, 0.004])
def test_a_defocused_night_frame_under_canny_s_floors_gives_its_vanishing_point(shared_data, sigma):
    # CULane 02640 (night, road median ~12 levels in the work copy): Canny's fixed floors set
    # both thresholds, so the blurred retries that lower only the median's multiples found the
    # same 7 segments and no VP; the retries with the floors lowered as the edges find it
    # within 1 % of the width of the labelled ego lines' crossing (measured 5-6 px at 1640).
    import json

    import cv2

    name = "nightblur05312336_0004.MP4/02640.jpg"
    frame = cv2.imread(str(shared_data / "culane" / name), cv2.IMREAD_COLOR)
    label = next(rec for rec in map(json.loads, (shared_data / "culane" / "labels.json").read_text().splitlines())
                 if rec["raw_file"] == name)
    ys = np.asarray(label["h_samples"], float)
    fits = [np.polyfit(ys[np.asarray(xs) >= 0], np.asarray(xs, float)[np.asarray(xs) >= 0], 1) for xs in label["lanes"]]
    bottom = [np.polyval(f, ys[-1]) for f in fits]
    mid = 0.5 * frame.shape[1]
    (a1, b1), (a2, b2) = (fits[max((i for i in range(len(fits)) if bottom[i] < mid), key=lambda i: bottom[i])],
                          fits[min((i for i in range(len(fits)) if bottom[i] >= mid), key=lambda i: bottom[i])])
    vy = (b2 - b1) / (a1 - a2)
    blurred = parse_condition(f"blur:sigma={sigma}").apply(frame, key=name)
    off = dataclasses.replace(CFG, vp_floor_follows_blur=False)
    assert estimate_geometry(blurred, cfg=off).source == "default"
    g = estimate_geometry(blurred, cfg=CFG)
    assert g.source == "auto"
    assert math.hypot(g.vanishing_point[0] - (a1 * vy + b1), g.vanishing_point[1] - vy) <= 0.01 * frame.shape[1]


def test_a_hazed_noise_frame_gives_no_vanishing_point():
    # The lower thresholds of a hazed frame must not turn texture into a road.
    rng = np.random.default_rng(5)
    noise = np.clip(rng.normal(110, 25, (540, 960, 3)), 0, 255).astype(np.uint8)
    hazed = parse_condition("haze:amount=0.6").apply(noise, key="noise")
    assert estimate_geometry(hazed, cfg=CFG).source == "default"


def test_lines_seen_only_above_a_deep_hood_count_against_the_road_they_can_fill():
    # Work-size frame (640x230, CULane's aspect) with a hood from row 158 and a VP at (300, 100):
    # one segment each side, 80 px long, ending just above the hood (rows 115-155). Counted
    # against the frame's depth below the VP (130 rows) they hold about 0.3 of their length: a
    # support of 37, under the 49 a VP needs; against the road's (58 rows down to the hood) 0.6.
    from lane.geometry.horizon import _vote_vanishing_point, support_unit_px

    need = CFG.vp_min_support_frac * support_unit_px((640, 230), cfg=CFG)
    vp, rows = np.array([300.0, 100.0]), (115.0, 155.0)
    seg = []
    for side in (-1.0, 1.0):
        ends = [vp + (y - vp[1]) * np.array([side * 69.0 / 40.0, 1.0]) for y in rows]
        seg.append([*ends[0], *ends[1]])
    seg = np.asarray(seg)
    _, frame_support = _vote_vanishing_point(seg, (640, 230), cfg=CFG)
    assert frame_support < 0.8 * need
    found, road_support = _vote_vanishing_point(seg, (640, 230), cfg=CFG, bottom_y=158.0)
    assert road_support > 1.3 * need
    assert math.hypot(found[0] - vp[0], found[1] - vp[1]) < 1.0
    # the need stays: half the length (rows 115-135) is too little, hood or not
    half = seg.copy()
    half[:, 2:] = 0.5 * (seg[:, :2] + seg[:, 2:])
    assert _vote_vanishing_point(half, (640, 230), cfg=CFG, bottom_y=158.0)[1] < 0.7 * need


@pytest.mark.parametrize("size", [(960, 540), (1640, 590)])
def test_a_smear_along_the_rows_reads_as_blur_across_the_lines(size):
    # Camera shake smears along the rows: the horizontal edges (horizon, car bodies) stay
    # sharp, so the edge blur barely moves, while every lane line crosses the rows and is
    # spread. Measured on the road region of the work-size copy, as the cue search does.
    import cv2

    from lane.geometry.horizon import edge_blur_px, line_blur_px

    w, h = size
    frame = draw_road(SyntheticRoad(width_px=w, height_px=h, supersample=2, seed=3))

    def road_gray(image):
        gray = cv2.resize(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), (640, round(h * 640 / w)), interpolation=cv2.INTER_AREA)
        return gray[int(0.55 * gray.shape[0]):]

    clean = road_gray(frame)
    smeared = road_gray(parse_condition("motion:length=0.012").apply(frame, key="synthetic"))
    assert edge_blur_px(smeared) <= 1.25 * edge_blur_px(clean)      # measured 1.13-1.15x
    assert line_blur_px(smeared) >= 1.4 * line_blur_px(clean)       # measured 1.5-1.75x


def test_an_over_exposed_road_still_gives_its_vanishing_point(shared_data):
    """TuSimple 1755 at +2 stops, seen as the pipeline sees it (its least-clipped channel):
    the road's median is ~240 and its lines stand out by the few levels left to 255, under
    Canny thresholds that followed the median (none found, before they were capped by the
    headroom, ``vp_canny_headroom``). Now a VP ~25 px from where the labelled lines meet."""
    import json

    import cv2

    from lane.geometry.horizon import _estimate_auto
    from lane.io.frames import as_frame
    from lane.markings.threshold import least_clipped_frame

    root = shared_data / "tusimple"
    spec = next(json.loads(line) for line in (root / "labels.json").read_text().splitlines()
                if "0313-2/1755/" in line)
    frame = cv2.imread(str(root / spec["raw_file"]))
    seen = least_clipped_frame(as_frame(parse_condition("exposure:stops=2").apply(frame, key=spec["raw_file"])),
                               cfg=ThresholdConfig()).to_bgr()
    # where the two ego lines (labels, their lowest 8 rows) meet
    hs = np.asarray(spec["h_samples"], float)
    fits = []
    for xs in spec["lanes"]:
        xs = np.asarray(xs, float)
        ok = xs >= 0
        if ok.sum() >= 8:
            fits.append(np.polyfit(hs[ok][-8:], xs[ok][-8:], 1))
    bottom = sorted(fits, key=lambda p: np.polyval(p, hs[-1]))
    left = max((p for p in bottom if np.polyval(p, hs[-1]) < frame.shape[1] / 2), key=lambda p: np.polyval(p, hs[-1]))
    right = min((p for p in bottom if np.polyval(p, hs[-1]) >= frame.shape[1] / 2), key=lambda p: np.polyval(p, hs[-1]))
    vy = (right[1] - left[1]) / (left[0] - right[0])
    vx = np.polyval(left, vy)
    found = _estimate_auto(seen, cfg=CFG)
    assert found is not None and found[0] is not None
    assert math.hypot(found[0][0] - vx, found[0][1] - vy) <= 0.03 * frame.shape[1]


@pytest.mark.parametrize("size", [(960, 540), (1640, 590)])
def test_a_heavily_defocused_road_still_gives_its_vanishing_point(size):
    # Defocus of 0.008 of the width: the far lines, a few px wide, are thinner than the blur,
    # and their edges fall as 1 / sigma^2, faster than the 1 / sigma the blur retry scales
    # Canny by (no VP before: the default geometry). The last retry scales by what such a line keeps.
    import cv2

    spec = SyntheticRoad(width_px=size[0], height_px=size[1], supersample=1, seed=3)
    soft = cv2.GaussianBlur(draw_road(spec), (0, 0), 0.008 * size[0])
    g = estimate_geometry(soft, cfg=CFG)
    assert g.source == "auto"
    vx, vy = spec.vanishing_point()
    assert math.hypot(g.vanishing_point[0] - vx, g.vanishing_point[1] - vy) <= 0.01 * size[0]   # measured 0.002-0.007


def test_a_defocused_noise_frame_gives_no_vanishing_point():
    # The blur's lower thresholds must not turn texture into a road.
    import cv2

    rng = np.random.default_rng(5)
    noise = np.clip(rng.normal(110, 25, (540, 960, 3)), 0, 255).astype(np.uint8)
    for sigma in (3.0, 6.0, 9.0):
        assert estimate_geometry(cv2.GaussianBlur(noise, (0, 0), sigma), cfg=CFG).source == "default"


def test_a_thin_bar_loses_its_gradient_faster_than_a_step():
    from lane.geometry.horizon import bar_gradient_keep

    assert bar_gradient_keep(3.0, 1.0, 1.5) == 1.0                   # sharper than the reference
    wide, thin = bar_gradient_keep(60.0, 4.0, 2.0), bar_gradient_keep(2.0, 4.0, 2.0)
    assert wide == pytest.approx(0.5, abs=0.01)                       # a step: 1 / sigma
    assert thin < 0.35                                                # thinner than the blur: ~ 1 / sigma^2


@pytest.mark.parametrize("w,h", [(480, 200), (1280, 400)])
def test_both_blur_measures_of_a_region_are_each_alone(w, h):
    """``frame_blurs_px`` shares the work copy and the smoothing of the two measures."""
    import cv2

    from lane.geometry.horizon import frame_blur_px, frame_blurs_px

    rng = np.random.default_rng(2)
    gray = np.clip(rng.normal(100, 20, (h, w)), 0, 255).astype(np.uint8)
    for x in range(20, w - 20, 60):
        cv2.line(gray, (x, 0), (x + h // 3, h - 1), 230, 3)
    gray = cv2.GaussianBlur(gray, (0, 0), 1.5)
    assert frame_blurs_px(gray) == (frame_blur_px(gray), frame_blur_px(gray, across=True))
    assert frame_blurs_px(gray)[0] > 0
