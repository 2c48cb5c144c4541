"""lane.lines.detect: one frame's measurement finds the two painted lines where the geometry puts them."""

import numpy as np
import pytest

from lane.config import LaneConfig
from lane.geometry.road import bev_from_image_points, build_geometry
from lane.io.frames import BgrFrame
from lane.io.yuv import I420Frame
from lane.lines.detect import measure_lane
from lane.lines.fit import eval_poly
from tests.synthetic import SyntheticRoad, draw_road

CFG = LaneConfig()
SPEC = SyntheticRoad(width_px=640, height_px=360, supersample=1, offset_m=0.3)


@pytest.fixture(scope="module")
def scene():
    frame = draw_road(SPEC)
    geometry = build_geometry((640, 360), SPEC.vanishing_point(), cfg=CFG.geometry, bottom_y=359.0)
    # where the painted lines cross the lowest road row, in bird's-eye px
    lx, rx = SPEC.line_x_at_rows(np.array([359.0]))
    truth = bev_from_image_points(np.array([[lx[0], 359.0], [rx[0], 359.0]]), geometry)[:, 0]
    return frame, geometry, truth


def bottom_x(meas, geometry):
    y0 = geometry.bev_size[1] - 1.0
    return np.array([eval_poly(lm.bev_fit, np.array([y0]))[0] for lm in (meas.left, meas.right)])


def test_both_lines_are_found_where_the_geometry_puts_them(scene):
    frame, geometry, truth = scene
    meas = measure_lane(frame, geometry, config=CFG)
    assert meas.found_both
    # within 0.1 m on the road at the car
    assert np.abs(bottom_x(meas, geometry) - truth).max() * geometry.m_per_px < 0.1


def test_a_prior_band_search_finds_the_same_lines(scene):
    frame, geometry, truth = scene
    first = measure_lane(frame, geometry, config=CFG)
    again = measure_lane(frame, geometry, config=CFG, prior=(first.left.bev_fit, first.right.bev_fit))
    assert again.found_both
    assert np.abs(bottom_x(again, geometry) - bottom_x(first, geometry)).max() < 2.0      # bird's-eye px


def test_an_i420_frame_measures_like_its_bgr_picture(scene):
    frame, geometry, _ = scene
    bgr = measure_lane(BgrFrame(frame), geometry, config=CFG)
    yuv = measure_lane(I420Frame.from_bgr(frame), geometry, config=CFG)
    assert bgr.found_both and yuv.found_both
    assert np.abs(bottom_x(bgr, geometry) - bottom_x(yuv, geometry)).max() < 1.0       # bird's-eye px


def test_a_blank_road_has_no_lines_and_debug_shows_the_mask(scene):
    _, geometry, _ = scene
    meas = measure_lane(np.full((360, 640, 3), 100, np.uint8), geometry, config=CFG, debug=True)
    assert meas.left is None and meas.right is None
    assert meas.debug is not None and meas.debug.bev_mask.shape == geometry.bev_size[::-1]
    assert not meas.debug.bev_mask.any()


@pytest.mark.parametrize("size", [(960, 540), (1640, 590)])
def test_the_paint_blur_reads_defocus_but_not_shake_up_and_down(size):
    # Bars across the rows (lines) and along them (car bodies, the horizon). Defocus blurs both;
    # a vertical smear blurs only the edges along the rows and leaves the lines' x gradients
    # sharp: the paint test, which reads across the lines, must not widen for it.
    import cv2

    from lane.evaluation.conditions import parse_condition
    from lane.io.frames import as_frame
    from lane.lines.detect import road_blur_px

    w, h = size
    img = np.full((h, w), 90, np.uint8)
    for x0 in range(0, w, 48):
        img[:, x0:x0 + 16] = 200
    for y0 in range(int(0.3 * h), h, 40):
        img[y0:y0 + 12, ::2] = 30
    bgr = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    cfg = LaneConfig()

    def read(spec: str) -> float:
        return road_blur_px(as_frame(parse_condition(spec).apply(bgr, key="bars")), h, config=cfg)

    defocus = read("blur:sigma=0.004")
    assert defocus > 0.5 * 0.004 * w                                  # measured 0.62-0.91 of it
    assert read("motion:length=0.012,angle=90") < 0.3 * defocus        # measured 0
    assert read("exposure:stops=0") < 0.3 * defocus                    # measured 0


@pytest.mark.parametrize("size", [(640, 360), (1280, 720)])
def test_the_pair_choice_takes_the_most_lane_like_of_the_plausible_pairs(size):
    """Paint on the left that is clutter 2.9 m out (a car's bright edge) still makes a plausible,
    wide lane (4.75 m) with the sparse right line; the two sparse lines 3.7 m apart are the lane.
    With no sparse line on the left, the paint pair is kept."""
    from lane.lines.detect import _choose_pair
    from lane.result import LineMeasurement

    w, h = size
    g = build_geometry(size, (0.5 * w, 0.45 * h), cfg=CFG.geometry, bottom_y=h - 1.0)

    def line(x_m: float, slope: float = 0.0) -> LineMeasurement:
        y0 = g.bev_size[1] - 1.0
        return LineMeasurement(bev_fit=(0.0, slope, g.camera_x_px + x_m / g.m_per_px - slope * y0), n_pixels=200,
                               y_range=(0.0, y0), coverage=0.5)

    clutter, left, right = line(-2.9), line(-1.85), line(1.85)
    assert _choose_pair((clutter, left), (None, right), g, CFG) == (left, right)
    assert _choose_pair((clutter, None), (None, right), g, CFG) == (clutter, right)
    # a sparse left line that is no lane with the right one (not parallel) does not replace the paint pair
    skew = line(-1.85, slope=0.3)
    assert _choose_pair((clutter, skew), (None, right), g, CFG) == (clutter, right)
