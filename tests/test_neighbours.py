"""Neighbouring lane lines: found one lane out and parallel, never invented."""

from __future__ import annotations

import numpy as np
import pytest

from lane import LanePipeline
from lane.lines.neighbours import neighbour_lines
from tests.synthetic import SyntheticRoad, road_sequence


def _track(spec: SyntheticRoad, n: int = 8):
    pipe = LanePipeline()
    with np.errstate(invalid="ignore"):
        for frame in road_sequence(spec, n):
            res = pipe.process(frame)
    return pipe, frame, res


def _outer_x(spec: SyntheticRoad, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image x of the lines 1.5 lane widths either side of the lane centre."""
    wide = spec.with_(lane_width_m=3 * spec.lane_width_m)
    return wide.line_x_at_rows(rows)


@pytest.mark.parametrize("w,h", [(1280, 720), (960, 540)])
def test_the_next_line_out_is_found_on_both_sides(w, h):
    spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, left_style="solid", left_colour="white",
                         neighbour_lines=True, dash_gap_m=3.0)     # dashed outer lines, short gaps
    pipe, frame, res = _track(spec)
    assert res.measured
    found = neighbour_lines(frame, pipe.geometry, res, config=pipe.config)
    assert len(found) == 2
    rows = np.linspace(spec.vanishing_point()[1] + 0.05 * h, h - 2, 16)   # the outer lines leave the frame low down
    truth = _outer_x(spec, rows)
    for line, xs in zip(found, truth):
        got = line.x_at_image_y(rows)
        ok = np.isfinite(got) & np.isfinite(xs) & (xs > 0) & (xs < w)
        assert ok.sum() >= 4
        assert np.abs(got[ok] - xs[ok]).max() < 0.02 * w       # within 2 % of the width


def test_no_neighbours_are_invented_on_a_two_line_road():
    spec = SyntheticRoad(supersample=1, neighbour_lines=False)
    pipe, frame, res = _track(spec)
    assert res.measured
    assert neighbour_lines(frame, pipe.geometry, res, config=pipe.config) == ()


def test_nothing_without_an_ego_lane():
    pipe = LanePipeline()
    frame = np.zeros((360, 640, 3), np.uint8)
    res = pipe.process(frame)
    assert neighbour_lines(frame, pipe.geometry, res, config=pipe.config) == ()


def test_neighbours_marked_by_dots_on_concrete_are_found():
    from tests.synthetic import draw_road

    ego = SyntheticRoad(supersample=1, left_style="solid", left_colour="white", neighbour_lines=False,
                        road_bgr=(150, 155, 155))
    # 10 cm dots: shorter than paint's 15 cm minimum, so only the dots fallback sees them
    outer = ego.with_(lane_width_m=3 * ego.lane_width_m, left_style="dots", right_style="dots", marking_width_m=0.10)
    frame = np.maximum(draw_road(ego), draw_road(outer))       # same road and noise: dots added
    pipe = LanePipeline()
    with np.errstate(invalid="ignore"):
        for _ in range(5):
            res = pipe.process(frame)
    assert res.measured
    found = neighbour_lines(frame, pipe.geometry, res, config=pipe.config)
    assert len(found) == 2
    rows = np.linspace(ego.vanishing_point()[1] + 0.05 * ego.height_px, ego.height_px - 2, 16)
    for line, xs in zip(found, outer.line_x_at_rows(rows)):
        got = line.x_at_image_y(rows)
        ok = np.isfinite(got) & np.isfinite(xs) & (xs > 0) & (xs < ego.width_px)
        assert ok.sum() >= 4
        assert np.abs(got[ok] - xs[ok]).max() < 0.02 * ego.width_px
