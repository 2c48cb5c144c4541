"""The VP's segment finders (lane.geometry.horizon.line_segments): the chain finder is a
function of the edge set (the same segments on a flipped or transposed image, mapped back),
finds a road's VP and none in noise; the measurement tool maps segments back exactly."""

import dataclasses
import math
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from lane.config import GeometryConfig
from lane.evaluation.conditions import parse_condition
from lane.geometry.horizon import chain_segments, estimate_geometry, line_segments
from tests.synthetic import SyntheticRoad, draw_road

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
import hough_draws  # noqa: E402

FINDERS = ("hough_p", "chains")
VARIANTS = ("lr", "ud", "t", "r180")


def cfg_for(finder: str) -> GeometryConfig:
    return dataclasses.replace(GeometryConfig(), vp_segment_finder=finder)


def canonical(seg: np.ndarray) -> np.ndarray:
    """Segments with their ends ordered (top first) and the rows sorted: a set, comparable."""
    seg = np.array(seg, dtype=np.float64).reshape(-1, 4)
    swap = (seg[:, 1] > seg[:, 3]) | ((seg[:, 1] == seg[:, 3]) & (seg[:, 0] > seg[:, 2]))
    seg[swap] = seg[swap][:, [2, 3, 0, 1]]
    return seg[np.lexsort(seg.T[::-1])]


def work_edges(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A road region as ``_segments`` sees it: (Canny edges, the blurred gray they came from)."""
    gray = cv2.cvtColor(cv2.resize(frame, (640, round(frame.shape[0] * 640 / frame.shape[1])),
                                   interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2GRAY)
    roi = cv2.GaussianBlur(gray[gray.shape[0] // 4:], (5, 5), 0)
    med = float(np.median(roi))
    return cv2.Canny(roi, 0.5 * med, 1.2 * med), roi


@pytest.fixture(scope="module")
def textured_road():
    # a road with sensor noise: texture chains, splits and overlapping windows all occur
    frame = draw_road(SyntheticRoad(width_px=960, height_px=540, supersample=1, seed=3))
    return parse_condition("noise:sigma=12").apply(frame, key="textured")


@pytest.mark.parametrize("variant", VARIANTS)
def test_chain_segments_are_the_same_on_the_flipped_or_transposed_image(textured_road, variant):
    edges, roi = work_edges(textured_road)
    plain = chain_segments(edges, roi, 16, 1.6)
    assert len(plain) >= 4
    seen = hough_draws.mapped_back(chain_segments(hough_draws.transformed(edges, variant),
                                                  hough_draws.transformed(roi, variant), 16, 1.6),
                                   edges.shape, variant)
    a, b = canonical(plain), canonical(seen)
    assert a.shape == b.shape
    assert np.allclose(a, b, rtol=0, atol=1e-9)


def test_a_few_changed_edge_pixels_change_the_chain_segments_only_near_them(textured_road):
    # The probabilistic Hough redraws its whole set when a few pixels change; the chains
    # are local: pieces away from the changed pixels stay exactly the same.
    edges, roi = work_edges(textured_road)
    plain = canonical(chain_segments(edges, roi, 16, 1.6))
    changed = edges.copy()
    ys, xs = np.nonzero(edges[:, :100])                   # drop 20 edge pixels in the left 100 columns
    changed[ys[::max(1, len(ys) // 20)][:20], xs[::max(1, len(xs) // 20)][:20]] = 0
    after = canonical(chain_segments(changed, roi, 16, 1.6))
    far = lambda s: s[np.minimum(s[:, 0], s[:, 2]) > 110]   # noqa: E731
    assert len(far(plain)) >= 3
    assert np.array_equal(far(plain), far(after))


@pytest.mark.parametrize("variant", VARIANTS)
def test_joined_chain_segments_are_the_same_on_the_flipped_or_transposed_image(textured_road, variant):
    # the joining step is a function of the pieces (a symmetric relation, its components, exact
    # sums): no order in which pieces meet, so the flips map the joined set onto itself too
    edges, roi = work_edges(textured_road)
    plain = chain_segments(edges, roi, 16, 1.6, max_gap=19.0, join_min_len=4.0)
    assert len(plain) >= 4
    seen = hough_draws.mapped_back(chain_segments(hough_draws.transformed(edges, variant),
                                                  hough_draws.transformed(roi, variant), 16, 1.6,
                                                  max_gap=19.0, join_min_len=4.0),
                                   edges.shape, variant)
    a, b = canonical(plain), canonical(seen)
    assert a.shape == b.shape
    assert np.allclose(a, b, rtol=0, atol=1e-9)


def broken_line(gap_px: int, piece_px: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """(edges, gray) of one dark-to-bright straight edge drawn in pieces ``piece_px`` long with
    ``gap_px`` gaps (a dashed or noisy line's edge): every piece is shorter than 16 px."""
    h, w = 120, 200
    yy, xx = np.mgrid[0:h, 0:w]
    p, q = np.array([30.0, 100.0]), np.array([150.0, 20.0])
    normal = np.array([-(q - p)[1], (q - p)[0]]) / np.hypot(*(q - p))
    gray = np.where((xx - p[0]) * normal[0] + (yy - p[1]) * normal[1] > 0, 160, 60).astype(np.uint8)
    full = cv2.Canny(cv2.GaussianBlur(gray, (5, 5), 0), 50, 100)
    along = ((xx - p[0]) * (q - p)[0] + (yy - p[1]) * (q - p)[1]) / np.hypot(*(q - p))
    keep = (along >= 0) & (along <= np.hypot(*(q - p))) & (np.mod(along, piece_px + gap_px) < piece_px)
    return np.where(keep, full, 0).astype(np.uint8), cv2.GaussianBlur(gray, (5, 5), 0)


def test_chain_pieces_on_one_line_are_joined_across_gaps_up_to_the_gap():
    edges, gray = broken_line(gap_px=4)
    assert len(chain_segments(edges, gray, 16, 1.6)) == 0            # no piece is long enough alone
    joined = chain_segments(edges, gray, 16, 1.6, max_gap=6.0, join_min_len=4.0)
    length = np.hypot(joined[:, 2] - joined[:, 0], joined[:, 3] - joined[:, 1])
    assert len(joined) == 1 and length[0] >= 0.9 * np.hypot(120, 80)
    wide, gray = broken_line(gap_px=9)                                # gaps beyond the gap: apart
    assert len(chain_segments(wide, gray, 16, 1.6, max_gap=6.0, join_min_len=4.0)) == 0


def test_parallel_chain_pieces_further_apart_than_the_tolerance_are_not_joined():
    edges, gray = broken_line(gap_px=4)
    shifted = np.zeros_like(edges)
    shifted[4:, :] = edges[:-4, :]                                    # every other piece 4 px lower
    ys, xs = np.nonzero(edges)
    along = (xs - 30.0) * 120 / np.hypot(120, 80) - (ys - 100.0) * 80 / np.hypot(120, 80)
    odd = (np.floor(along / 14).astype(int) % 2) == 1
    mixed = edges.copy()
    mixed[ys[odd], xs[odd]] = 0
    sy, sx = np.nonzero(shifted)
    salong = (sx - 30.0) * 120 / np.hypot(120, 80) - (sy - 4 - 100.0) * 80 / np.hypot(120, 80)
    sodd = (np.floor(salong / 14).astype(int) % 2) == 1
    mixed[sy[sodd], sx[sodd]] = 255
    gray2 = np.maximum(gray, np.roll(gray, 4, axis=0))
    seg = chain_segments(mixed, gray2, 16, 1.6, max_gap=6.0, join_min_len=4.0)
    assert len(seg) == 0                                              # a staircase is no line


def test_the_line_a_finder_sees_flipped_maps_back_to_where_it_is():
    edges = np.zeros((120, 200), np.uint8)
    cv2.line(edges, (30, 100), (150, 20), 255, 1)
    p, q = np.array([30.0, 100.0]), np.array([150.0, 20.0])
    normal = np.array([-(q - p)[1], (q - p)[0]]) / np.hypot(*(q - p))
    for variant in ("identity", *VARIANTS):
        finder = hough_draws.wrapped_finder(line_segments, variant)
        seg = finder(edges, 16, 5, cfg=cfg_for("hough_p"))
        ends = seg.reshape(-1, 2)
        assert np.abs((ends - p) @ normal).max() <= 1.5, variant                       # on the line
        assert np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]).sum() >= 0.8 * np.hypot(*(q - p)), variant


@pytest.mark.parametrize("finder", FINDERS)
@pytest.mark.parametrize("size", [(960, 540), (1640, 590), (1280, 720)])
def test_a_synthetic_road_gives_its_vanishing_point(finder, size):
    spec = SyntheticRoad(width_px=size[0], height_px=size[1], supersample=1, seed=3)
    g = estimate_geometry(draw_road(spec), cfg=cfg_for(finder))
    assert g.source == "auto"
    vx, vy = spec.vanishing_point()
    assert math.hypot(g.vanishing_point[0] - vx, g.vanishing_point[1] - vy) <= 0.01 * size[0]


@pytest.mark.parametrize("finder", FINDERS)
def test_noise_gives_no_vanishing_point(finder):
    rng = np.random.default_rng(5)
    noise = np.clip(rng.normal(110, 25, (540, 960, 3)), 0, 255).astype(np.uint8)
    cfg = cfg_for(finder)
    assert estimate_geometry(noise, cfg=cfg).source == "default"
    assert estimate_geometry(parse_condition("haze:amount=0.6").apply(noise, key="noise"), cfg=cfg).source == "default"
    for sigma in (3.0, 6.0, 9.0):
        assert estimate_geometry(cv2.GaussianBlur(noise, (0, 0), sigma), cfg=cfg).source == "default"
