"""Road geometry on synthetic frames with a known camera, at two resolutions."""

from __future__ import annotations

import numpy as np
import pytest

from lane.config import GeometryConfig
from lane.geometry.horizon import estimate_geometry
from lane.geometry.road import bev_from_image_points, build_geometry, image_from_bev_points, warp_to_bev
from tests.synthetic import SyntheticRoad, draw_road

SIZES = [(640, 360), (960, 540)]
CFG = GeometryConfig()
VP_TOL_FRAC = 0.02   # estimated VP within 2 % of the width / height of the drawn one


def spec(w, h, **kw):
    return SyntheticRoad(width_px=w, height_px=h, supersample=1, left_style="solid", **kw)


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize("pitch", [-0.04, 0.05])
def test_vanishing_point_is_found(w, h, pitch):
    s = spec(w, h, pitch_rad=pitch)
    g = estimate_geometry(draw_road(s), cfg=CFG)
    vx, vy = s.vanishing_point()
    assert g.source == "auto"
    assert abs(g.vanishing_point[0] - vx) < VP_TOL_FRAC * w
    assert abs(g.vanishing_point[1] - vy) < VP_TOL_FRAC * h


@pytest.mark.parametrize("w,h", SIZES)
def test_scale_comes_from_the_lane_width(w, h):
    s = spec(w, h)
    g = estimate_geometry(draw_road(s), cfg=CFG)
    # the lane drawn 3.7 m wide must be ~3.7 m in the bird's-eye view (10 %)
    ys = np.array([h - 2.0])
    left, right = s.line_x_at_rows(ys)
    pts = bev_from_image_points(np.array([[left[0], ys[0]], [right[0], ys[0]]]), g)
    width_m = (pts[1, 0] - pts[0, 0]) * g.m_per_px
    assert width_m == pytest.approx(3.7, rel=0.1)
    assert g.camera_height_m == pytest.approx(s.camera_height_m, rel=0.1)


@pytest.mark.parametrize("w,h", SIZES)
def test_straight_lines_are_parallel_and_vertical_in_the_view(w, h):
    s = spec(w, h)
    g = build_geometry((w, h), s.vanishing_point(), cfg=CFG, bottom_y=h - 0.5, lane_width_px=s.bottom_lane_width_px())
    ys = np.linspace(s.vanishing_point()[1] + 0.1 * h, h - 1, 8)
    for xs in s.line_x_at_rows(ys):
        bev = bev_from_image_points(np.column_stack([xs, ys]), g)
        assert np.ptp(bev[:, 0]) < 1.0          # bev px: vertical within a pixel
    assert g.m_per_px == pytest.approx(CFG.bev_m_per_px)


@pytest.mark.parametrize("w,h", SIZES)
def test_hood_sets_the_bottom_row(w, h):
    s = spec(w, h, hood_frac=0.08)
    g = estimate_geometry(draw_road(s), cfg=CFG)
    assert g.bottom_y == pytest.approx(h * 0.92, abs=0.03 * h)


def test_points_round_trip_and_warp_size():
    w, h = SIZES[0]
    g = estimate_geometry(draw_road(spec(w, h)), cfg=CFG)
    pts = np.array([[10.0, 20.0], [90.0, 500.0]])
    assert np.allclose(bev_from_image_points(image_from_bev_points(pts, g), g), pts, atol=1e-6)
    bev = warp_to_bev(draw_road(spec(w, h)), g)
    assert bev.shape == (g.bev_size[1], g.bev_size[0], 3) and bev.dtype == np.uint8
    # camera centre column maps near the middle of the view (no yaw in the drawing)
    assert abs(g.camera_x_px - g.bev_size[0] / 2) < 0.05 * g.bev_size[0]


@pytest.mark.parametrize(
    "frame",
    [np.zeros((360, 640, 3), np.uint8), np.full((360, 640, 3), 255, np.uint8),
     np.random.default_rng(0).integers(0, 256, (360, 640, 3), dtype=np.uint8),
     np.zeros((8, 8, 3), np.uint8), np.zeros((1280, 720, 3), np.uint8), np.zeros((360, 640), np.uint8),
     np.zeros((360, 640, 4), np.uint8), np.zeros((1, 1, 3), np.uint8)],
    ids=["black", "white", "noise", "8x8", "portrait", "gray 2-D", "BGRA", "1x1"],
)
def test_bad_frames_fall_back_to_defaults(frame):
    g = estimate_geometry(frame, cfg=CFG)
    assert g.source == "default"
    assert g.image_size == (frame.shape[1], frame.shape[0])


def test_config_override_uses_fractions():
    cfg = GeometryConfig(override_vanishing_point_frac=(0.5, 0.45), override_bottom_frac=0.9)
    for w, h in SIZES:
        g = estimate_geometry(np.zeros((h, w, 3), np.uint8), cfg=cfg)
        assert g.source == "config"
        assert g.vanishing_point == pytest.approx((0.5 * w, 0.45 * h))
        assert g.bottom_y == pytest.approx(0.9 * h)


def test_previous_estimate_is_kept_on_a_bad_frame():
    w, h = SIZES[0]
    g = estimate_geometry(draw_road(spec(w, h)), cfg=CFG)
    assert estimate_geometry(np.zeros((h, w, 3), np.uint8), cfg=CFG, previous=g) is g


@pytest.mark.parametrize("w,h", SIZES)
def test_lines_give_the_vanishing_point_even_in_a_mis_aimed_view(w, h):
    from lane.geometry.horizon import vanishing_point_from_lines
    from lane.lines.fit import fit_poly

    s = spec(w, h)
    vx, vy = s.vanishing_point()
    wrong = build_geometry((w, h), (vx + 0.05 * w, vy - 0.04 * h), cfg=CFG, bottom_y=h - 0.5,
                           lane_width_px=s.bottom_lane_width_px())
    ys = np.linspace(vy + 0.15 * h, h - 1, 12)
    fits = []
    for xs in s.line_x_at_rows(ys):
        bev = bev_from_image_points(np.column_stack([xs, ys]), wrong)
        fits.append(fit_poly(bev[:, 0], bev[:, 1]))
    got = vanishing_point_from_lines(fits[0], fits[1], wrong)
    assert got is not None
    assert abs(got[0] - vx) < 0.01 * w and abs(got[1] - vy) < 0.01 * h


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize("road_bgr", [(95, 95, 100), (40, 40, 45)])   # day asphalt, a night road in the headlights
def test_a_deep_hood_is_found_and_no_line_is_drawn_on_it(w, h, road_bgr):
    from lane.pipeline import LanePipeline

    s = spec(w, h, hood_frac=0.3, road_bgr=road_bgr, noise_sigma=2.0)   # CULane's hood covers ~31 %
    frame = draw_road(s)
    frame[round(h * 0.7):] //= 3                          # the hood is darker than the road at night too
    g = estimate_geometry(frame, cfg=CFG)
    assert g.bottom_y == pytest.approx(h * 0.7, abs=0.03 * h)
    res = LanePipeline().process(frame)
    assert res.detected
    for line in (res.left, res.right):
        assert line.image_xy[:, 1].max() <= h * 0.7 + 0.02 * h     # drawn down to the hood edge, not over it


@pytest.mark.parametrize("w,h", SIZES)
def test_a_dark_shadow_band_across_the_road_is_not_a_hood(w, h):
    s = spec(w, h, noise_sigma=2.0)
    frame = draw_road(s)
    band = slice(round(h * 0.72), round(h * 0.8))        # a bridge's shadow: the road goes on below it
    frame[band] = (frame[band] * 0.5).astype(np.uint8)
    g = estimate_geometry(frame, cfg=CFG)
    assert g.bottom_y > 0.95 * h


@pytest.mark.parametrize("w,h", SIZES)
def test_a_fresh_start_takes_the_scale_from_a_pair_that_is_no_lane_at_the_current_one(w, h):
    import functools

    from lane.config import LaneConfig
    from lane.geometry.state import RoadView, pair_width_m
    from lane.lines.detect import measure_lane

    config = LaneConfig()
    s = spec(w, h, neighbour_lines=False)
    frame = draw_road(s)
    true_px = s.bottom_lane_width_px()
    # a scale 1.6x off: the drawn 3.7 m lane measures ~5.9 m, wider than any lane
    wrong = build_geometry((w, h), s.vanishing_point(), cfg=CFG, bottom_y=h - 0.5, lane_width_px=true_px / 1.6)
    measure = functools.partial(measure_lane, config=config)
    meas = measure(frame, wrong)
    assert meas.found_both and pair_width_m(meas, wrong)[0] > config.tracking.width_max_m
    view = RoadView(config, measure=measure)
    g, again = view._scale_to_measured_pair(frame, wrong, meas)
    assert g.lane_width_px == pytest.approx(true_px, rel=0.08)
    assert pair_width_m(again, g)[0] == pytest.approx(3.7, rel=0.08)
    # a pair that is a lane at the current scale is left alone
    right = build_geometry((w, h), s.vanishing_point(), cfg=CFG, bottom_y=h - 0.5, lane_width_px=true_px)
    ok = measure(frame, right)
    assert view._scale_to_measured_pair(frame, right, ok)[0] is right


@pytest.mark.parametrize("w,h", SIZES)
def test_a_phase_shifted_view_is_the_same_view_moved_by_the_phase(w, h):
    s = spec(w, h)
    plain = build_geometry((w, h), s.vanishing_point(), cfg=CFG, bottom_y=h - 0.5)
    shifted = build_geometry((w, h), s.vanishing_point(), cfg=CFG, bottom_y=h - 0.5, phase_px=1 / 3)
    pts = np.array([[0.3 * w, 0.9 * h], [0.6 * w, 0.75 * h], [0.5 * w, 0.62 * h]])
    a, b = bev_from_image_points(pts, plain), bev_from_image_points(pts, shifted)
    assert np.allclose(b[:, 0] - a[:, 0], 1 / 3, atol=1e-6) and np.allclose(b[:, 1], a[:, 1], atol=1e-6)
    assert shifted.bev_size == plain.bev_size and shifted.m_per_px == plain.m_per_px
    assert shifted.camera_x_px == pytest.approx(plain.camera_x_px + 1 / 3)


@pytest.mark.parametrize("w,h", SIZES)
def test_nearest_warps_sample_as_remap_does_from_the_fixed_point_tables(w, h):
    """The cached whole-px maps of the nearest warps (luma view, chroma planes) pick the very
    samples cv2.remap picks from the fixed-point pair it was given before (rounding each
    coordinate on every call), outside the frame included."""
    import cv2

    from lane.geometry import road

    g = estimate_geometry(draw_road(spec(w, h)), cfg=CFG)
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (h, w), dtype=np.uint8)
    chroma = rng.integers(0, 256, (h // 2, w // 2), dtype=np.uint8)
    m1, m2, _ = road._bev_maps(g)
    kw = {"borderMode": cv2.BORDER_CONSTANT, "borderValue": 0}
    assert np.array_equal(warp_to_bev(image, g, interpolation=cv2.INTER_NEAREST),
                          cv2.remap(image, m1, m2, cv2.INTER_NEAREST, **kw))
    map_x, map_y = road._bev_float_maps(g)
    cx, cy = 0.5 * map_x - 0.25, 0.5 * map_y - 0.25
    cx[map_x < 0] = cy[map_x < 0] = -1.0
    c1, c2 = cv2.convertMaps(cx, cy, cv2.CV_16SC2)
    assert np.array_equal(road.warp_chroma_to_bev(chroma, g), cv2.remap(chroma, c1, c2, cv2.INTER_NEAREST, **kw))
    # one table each, made once per geometry (remap no longer rounds the pair on every call)
    assert road._bev_chroma_map(g).shape == (g.bev_size[1], g.bev_size[0], 2)
    assert road._bev_chroma_map(g) is road._bev_chroma_map(g)


@pytest.mark.parametrize("w,h", SIZES)
def test_chroma_rows_warp_samples_what_the_whole_plane_remap_does(w, h):
    """``warp_chroma_rows_to_bev`` makes the chroma plane only on the rows the view reaches and
    gathers by index: the same bird's-eye image as remapping the whole plane, outside the frame
    (0) included; its table is one per (geometry, plane shape), so a re-aimed view (a new
    geometry) samples its own rows, not the last view's."""
    from lane.geometry import road

    rng = np.random.default_rng(2)
    chroma = rng.integers(0, 256, (h // 2, w // 2), dtype=np.uint8)
    asked = []

    def make(rows):
        asked.append(rows)
        return chroma[rows] ^ np.uint8(0)     # a per-pixel function of the rows

    views = [estimate_geometry(draw_road(spec(w, h, pitch_rad=p)), cfg=CFG) for p in (-0.04, 0.05)]
    views.append(build_geometry((w, h), (0.3 * w, 0.3 * h), cfg=CFG, bottom_y=h - 0.5))   # aimed aside: sees outside the frame
    for g in views:
        ref = road.warp_chroma_to_bev(chroma, g)
        got = road.warp_chroma_rows_to_bev(make, chroma.shape, g)
        assert got.shape == ref.shape and got.dtype == np.uint8
        assert np.array_equal(got, ref)
        first, last, _ = road._bev_chroma_take(g, chroma.shape)
        assert asked[-1] == slice(first, last) and 0 <= first < last <= h // 2
    # the two estimated views reach different rows: each geometry has its own table
    assert road._bev_chroma_take(views[0], chroma.shape)[:2] != road._bev_chroma_take(views[1], chroma.shape)[:2]
    assert road._bev_chroma_take(views[0], chroma.shape) is road._bev_chroma_take(views[0], chroma.shape)


def test_chroma_rows_warp_of_a_plane_it_never_reaches_is_black():
    """Where no sample falls inside the plane, no row is made and the view is all 0 (the remap's border)."""
    from lane.geometry import road

    w, h = SIZES[0]
    g = estimate_geometry(draw_road(spec(w, h)), cfg=CFG)
    got = road.warp_chroma_rows_to_bev(lambda rows: pytest.fail("no rows to make"), (0, 0), g)
    assert got.shape == (g.bev_size[1], g.bev_size[0]) and not got.any()
