"""JPEG's block grid: measured where the coder put it, smoothed across only where it shows."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from lane.config import ThresholdConfig
from lane.io.blocks import block_excess, deblocked, deblocked_plane
from lane.io.frames import BgrFrame
from lane.io.yuv import I420Frame
from lane.markings.threshold import deblock_grid


def _dark_road(w: int = 320, h: int = 160) -> np.ndarray:
    """A dark lit road: a smooth gradient (what JPEG quantises into a staircase) with two
    thin bright lines and a little sensor grain."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    gray = 20.0 + 40.0 * yy / h + 10.0 * np.sin(xx / 37.0)
    img = np.dstack([gray] * 3)
    for x0 in (0.3 * w, 0.7 * w):
        cv2.line(img, (int(x0), h - 1), (int(0.5 * w), 0), (110, 110, 110), 3)
    img += np.random.default_rng(3).normal(0, 1.5, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def _jpeg(img: np.ndarray, quality: int) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def _gray(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)


def test_the_grid_and_its_phase_are_measured():
    """A heavy JPEG shows its grid both ways at phase (0, 0), and where it was moved to after
    a shift; the same picture never encoded shows none."""
    road = _dark_road()
    (px, ex), (py, ey) = block_excess(_gray(road))
    assert ex < 0.3 and ey < 0.3
    coded = _jpeg(road, 20)
    (px, ex), (py, ey) = block_excess(_gray(coded))
    assert (px, py) == (0, 0) and ex > 1.0 and ey > 1.0
    shifted = np.roll(np.roll(coded, 3, axis=1), 2, axis=0)
    (px, ex), (py, ey) = block_excess(_gray(shifted))
    assert (px, py) == (3, 2) and ex > 1.0 and ey > 1.0


def test_deblocking_takes_the_grid_away_and_keeps_the_lines():
    """With its grid's steps taken out, a heavy JPEG's step excess falls to under half (the
    steps too large to be the coder's stay), its lines keep their contrast, and a frame
    with no grid is left as it is; an I420 frame stays I420."""
    cfg = ThresholdConfig()
    road = _dark_road()
    frame = BgrFrame(road)
    grid, steps = deblock_grid(frame, cfg=cfg)
    assert deblocked(frame, grid, max_step=steps) is frame
    coded = BgrFrame(_jpeg(road, 20))
    grid, steps = deblock_grid(coded, cfg=cfg)
    assert grid[0][1] == 1.0 and grid[1][1] == 1.0
    (_, ex0), (_, ey0) = block_excess(coded.gray(0))
    for kind in (lambda f: f, lambda f: I420Frame.from_bgr(f.data)):
        before = kind(coded)
        after = deblocked(before, grid, max_step=steps)
        assert type(after) is type(before) and after.size == before.size
        (_, ex), (_, ey) = block_excess(after.gray(0))
        assert ex < 0.5 * ex0 and ey < 0.5 * ey0
        row, row0 = (f.gray(0)[80].astype(np.float32) for f in (after, before))
        assert row.max() - np.median(row) > 0.9 * (row0.max() - np.median(row0))   # the 3 px lines kept


def _whole_plane_reference(plane: np.ndarray, grid, max_step) -> np.ndarray:
    """The deblock as first written: the whole plane in float32, the four pixels around each
    vertical line, then around each horizontal one, changed in place, then rounded."""
    out = plane.astype(np.float32)
    for axis, (phase, share), top in ((1, grid[0], max_step[0]), (0, grid[1], max_step[1])):
        if share <= 0:
            continue
        n = out.shape[axis]
        first = phase if phase >= 2 else phase + 8
        m = len(range(first, n - 1, 8))
        if m == 0:
            continue
        idx = [slice(first + o, first + o + 8 * (m - 1) + 1, 8) for o in (-2, -1, 0, 1)]
        p1, p0, q0, q1 = (out[:, i] if axis == 1 else out[i] for i in idx)
        e = (q0 - p0) - 0.5 * ((q1 - q0) + (p0 - p1))
        keep = (np.abs(e) <= top) & (np.minimum(np.minimum(p1, p0), np.minimum(q0, q1)) > 0.5) \
            & (np.maximum(np.maximum(p1, p0), np.maximum(q0, q1)) < 254.5)
        e = np.where(keep, e * np.float32(min(share, 1.0)), np.float32(0.0))
        p1 += 0.125 * e
        p0 += 0.375 * e
        q0 -= 0.375 * e
        q1 -= 0.125 * e
    return cv2.convertScaleAbs(cv2.max(out, 0.0))


@pytest.mark.parametrize("grid", [((3, 0.7), (5, 0.6)), ((0, 1.4), (1, 0.3)), ((7, 0.5), (0, 0.0)),
                                  ((0, 0.0), (6, 0.9)), ((2, 1.0), (7, 1.0))])
@pytest.mark.parametrize("shape", [(160, 320), (77, 93), (9, 12)])
def test_deblocking_touches_only_the_lines_and_computes_what_the_whole_plane_does(grid, shape):
    """Only the four pixels around each grid line are taken to float, and each gets the very
    value (to the level) that deblocking the whole plane in float gives, crossings included;
    a clipped pixel keeps its value."""
    rng = np.random.default_rng(sum(shape))
    plane = cv2.GaussianBlur(rng.integers(0, 256, shape, dtype=np.uint8), (0, 0), 2)
    plane[::5] = 255
    plane[:, ::7] = 0
    coded = _gray(_jpeg(cv2.merge([plane] * 3), 30))
    for img in (plane, coded):
        want = _whole_plane_reference(img, grid, (3.0, 4.0))
        got = deblocked_plane(img, grid, max_step=(3.0, 4.0))
        assert np.array_equal(got, want)
        h2, w2 = img.shape[0] // 2 * 2, img.shape[1] // 2 * 2
        i420 = I420Frame(np.vstack([img[:h2, :w2], np.full((h2 // 2, w2), 128, np.uint8)]))
        assert np.array_equal(deblocked(i420, grid, max_step=(3.0, 4.0)).y,
                              _whole_plane_reference(i420.y, grid, (3.0, 4.0)))


@pytest.mark.slow
def test_culane_lone_line_under_heavy_jpeg(shared_data: Path):
    """CULane 04800 (one line seen at night) under JPEG 20: the lane width was taken from
    block-edge segments and the missing line placed 30-60 px off (ego 0.86); deblocked, both
    boundaries match."""
    from lane.evaluate import evaluate_conditions
    from lane.evaluation.conditions import parse_condition
    from lane.evaluation.labels import read_ground_truth

    root = shared_data / "culane"
    truth = [t for t in read_ground_truth(root) if t[0].raw_file.endswith("04800.jpg")]
    rows = evaluate_conditions(truth, root, [parse_condition("jpeg:quality=20")], seed=0, time_limit=False)
    ego = rows[0]["ego"]
    assert ego["accuracy"] >= 0.95 and ego["fp"] == 0.0, ego
