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
