"""JPEG's 8x8 block grid: how strongly a frame shows it, and the frame with its steps taken out.

A JPEG (and an MPEG intra frame without a deblocking filter) is coded in 8x8 blocks of
quantised cosine coefficients. On a dark, smooth road the quantisation leaves each block
nearly flat, so a gradient becomes a staircase of steps on the block grid: edges a few
levels high, one pixel wide and 8 px apart, which the lane stages read as short
segments and paint edges, and which a re-encode at another quality moves by a level or
two where the real picture does not change. ``block_excess`` measures the steps (the
mean step across the grid's lines above the mean step between other pixels, levels);
``deblocked`` takes the excess out of the two pixels either side of each grid line,
leaving the rest of the frame as it is.
"""

from __future__ import annotations

import cv2
import numpy as np

from .frames import BgrFrame, Frame, gray_grid
from .yuv import I420Frame

BLOCK_PX = 8          # JPEG's (and MPEG's intra) transform block
_STAT_STEP = 2        # the excess from every other row (x steps) or column (y steps): the same figure, half the cost


def _phase_steps(step_sums: np.ndarray, count: int) -> np.ndarray:
    """Mean absolute step of each of the 8 phases of the grid: entry p is over the steps
    between pixel ``8k + p - 1`` and ``8k + p``, from ``step_sums[i]``, the sum of the
    ``count`` steps between pixels i and i + 1 along the axis."""
    n = step_sums.size // BLOCK_PX * BLOCK_PX
    if n == 0:
        return np.zeros(BLOCK_PX)
    # step i is between pixels i and i + 1: the step into phase (i + 1) % 8
    per = step_sums[:n].reshape(n // BLOCK_PX, BLOCK_PX).sum(axis=0) / float(count * (n // BLOCK_PX))
    return np.roll(per, 1)


def _step_sums(gray: np.ndarray, axis: int) -> tuple[np.ndarray, int]:
    """Sums of the absolute steps between neighbours along ``axis`` (1: between columns,
    over every ``_STAT_STEP``-th row; 0: between rows, over every ``_STAT_STEP``-th column),
    one per pixel pair, and how many steps each sums (integers: exact)."""
    g = gray[::_STAT_STEP] if axis == 1 else gray[:, ::_STAT_STEP]
    diff = cv2.absdiff(g[:, 1:], g[:, :-1]) if axis == 1 else cv2.absdiff(g[1:], g[:-1])
    sums = cv2.reduce(diff, 1 - axis, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel()
    return sums, g.shape[1 - axis]


def _axis_excess(step_sums: np.ndarray, count: int) -> tuple[int, float]:
    """(phase, excess) of one axis: the phase whose steps are largest, and how far its mean
    step stands above the median of the other phases' (levels; ~0 without a grid)."""
    per = _phase_steps(step_sums, count)
    phase = int(np.argmax(per))
    others = np.delete(per, phase)
    return phase, float(per[phase] - np.median(others))


def block_excess(gray: np.ndarray) -> tuple[tuple[int, float], tuple[int, float]]:
    """Return ((phase_x, excess_x), (phase_y, excess_y)) of a gray image's 8x8 block grid.

    ``excess`` (levels) is the mean step across the grid's lines of one direction (the
    vertical lines for x) less the typical step between other pixels; ``phase_x`` is the
    first column of a block (mod 8), ``phase_y`` its first row: a cropped or shifted frame
    keeps its grid where the coder put it, not at the origin. Sensor noise, blur and
    rescaling leave no grid (~0 each way); shared frames, each way: CULane and TuSimple
    stills as saved 0.1-0.3 (TuSimple 0601 and 120: 0.9-1.5), re-encoded at quality 80
    0.6-1.0, at 50 1.1-2.3, at 20 1.3-3.7.
    """
    if gray.shape[0] < 2 * BLOCK_PX or gray.shape[1] < 2 * BLOCK_PX:
        return (0, 0.0), (0, 0.0)
    return _axis_excess(*_step_sums(gray, 1)), _axis_excess(*_step_sums(gray, 0))


def frame_block_excess(frame: Frame) -> tuple[tuple[int, float], tuple[int, float]]:
    """``block_excess`` of a frame's gray (an I420 frame's luma)."""
    return block_excess(gray_grid(frame, 1))


def _line_starts(n: int, phase: int) -> tuple[int, int]:
    """(first q0 line, count) of the grid lines of one direction with two pixels either
    side of them, along ``n`` px."""
    first = phase if phase >= 2 else phase + BLOCK_PX        # q0 lines with two pixels before them
    return first, len(range(first, n - 1, BLOCK_PX))


def _line_sets(first: int, m: int) -> list[slice]:
    """The pixels -2, -1, 0 and +1 from every q0 line (p1, p0, q0, q1), one strided slice each."""
    return [slice(first + o, first + o + BLOCK_PX * (m - 1) + 1, BLOCK_PX) for o in (-2, -1, 0, 1)]


def _remove_steps(p1, p0, q0, q1, share: float, max_step: float) -> None:
    """Take the step excess across a set of grid lines out of the float32 pixels either side
    of them (in place): p0 | q0 the pixels at each line, p1 and q1 the next ones out, four
    arrays of one shape. At a line the excess is ``e = (q0 - p0) - ((q1 - q0) + (p0 - p1)) /
    2``, the step beyond what the gradient on either side continues, and ``share`` of it is
    spread over the four pixels (1/8, 3/8 each side: the excess then vanishes). Excesses
    above ``max_step`` levels are real edges and are kept, and so are the four pixels where
    one of them is clipped (0 or 255)."""
    e = (q0 - p0) - 0.5 * ((q1 - q0) + (p0 - p1))
    # a clipped pixel (0 or 255) keeps its value: its step is the clip's, not the coder's
    # (over-exposed paint and road stay at 255, where the saturation tests look for them)
    keep = (np.abs(e) <= max_step) & (cv2.min(cv2.min(p1, p0), cv2.min(q0, q1)) > 0.5) \
        & (cv2.max(cv2.max(p1, p0), cv2.max(q0, q1)) < 254.5)
    e = np.where(keep, e * np.float32(share), np.float32(0.0))   # a new array: the views change below
    p1 += 0.125 * e
    p0 += 0.375 * e
    q0 -= 0.375 * e
    q1 -= 0.125 * e


def _rounded(values: np.ndarray) -> np.ndarray:
    """float32 levels rounded and saturated to uint8 (no negative left to fold)."""
    return cv2.convertScaleAbs(cv2.max(values, 0.0))


def _deblock_lines(out: np.ndarray, plane: np.ndarray, grid, max_step: tuple[float, float]) -> None:
    """Write ``deblocked_plane(plane)``'s changed pixels into ``out`` (a copy of the 2-D uint8
    ``plane``). Only the four pixels around each grid line change, so only those are taken to
    float: the vertical lines' columns (read as rows of the transposed plane, contiguous),
    then the horizontal lines' rows with the column pass's results where they cross, so every
    value is the very float the whole-plane pass computes and rounds."""
    (px, sx), (py, sy) = grid
    h, w = plane.shape
    fx, mx = _line_starts(w, px) if sx > 0 else (0, 0)
    fy, my = _line_starts(h, py) if sy > 0 else (0, 0)
    cols_done = []
    if mx:
        turned = cv2.transpose(plane)                      # (w, h): the columns as rows
        cols = [turned[c].astype(np.float32) for c in _line_sets(fx, mx)]
        _remove_steps(*cols, min(sx, 1.0), max_step[0])
        cols_done = list(zip(_line_sets(fx, mx), cols))
        for c, vals in cols_done:
            out[:, c] = _rounded(vals).T
    if my:
        rows = [plane[r].astype(np.float32) for r in _line_sets(fy, my)]
        for r, vals in zip(_line_sets(fy, my), rows):
            for c, col_vals in cols_done:                 # where a column line crosses: its new value
                vals[:, c] = col_vals[:, r].T
        _remove_steps(*rows, min(sy, 1.0), max_step[1])
        for r, vals in zip(_line_sets(fy, my), rows):
            out[r] = _rounded(vals)


def deblocked_plane(plane: np.ndarray, grid: tuple[tuple[int, float], tuple[int, float]], *,
                    max_step: tuple[float, float]) -> np.ndarray:
    """``plane`` (uint8, 2-D or with channels) with the step excess across its block grid's
    lines taken out (``_remove_steps``), the vertical lines first, then the horizontal ones;
    ``grid``: ((phase_x, share_x), (phase_y, share_y)), each direction by its share (0:
    none), ``max_step`` (levels) the largest excess each way that is the coder's. Only the
    two pixels either side of a line change, and a thin mark that straddles one keeps its
    contrast (its sides' steps cancel). A new array."""
    if plane.ndim == 3:   # channel by channel: strided columns of an interleaved plane are ~10x slower
        return cv2.merge([deblocked_plane(c, grid, max_step=max_step) for c in cv2.split(plane)])
    out = plane.copy()
    _deblock_lines(out, plane, grid, max_step)
    return out


def deblocked(frame: Frame, grid: tuple[tuple[int, float], tuple[int, float]], *,
              max_step: tuple[float, float]) -> Frame:
    """A new frame of ``frame``'s kind with its block grid's steps taken out (``deblocked_plane``;
    ``grid``: ((phase_x, share_x), (phase_y, share_y))), the frame itself when both shares
    are 0. A BGR frame's three channels share the luma grid (JPEG's half-size chroma
    blocks end on every other luma line); an I420 frame's luma alone is smoothed (its
    chroma grid is the coder's, in half-size px)."""
    if grid[0][1] <= 0 and grid[1][1] <= 0:
        return frame
    if isinstance(frame, I420Frame):
        out = I420Frame(frame.data.copy())
        _deblock_lines(out.y, frame.y, grid, max_step)
        return out
    return BgrFrame(deblocked_plane(frame.data, grid, max_step=max_step))


__all__ = ["BLOCK_PX", "block_excess", "deblocked", "deblocked_plane", "frame_block_excess"]
