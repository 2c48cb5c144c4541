"""The TuSimple benchmark's scoring rule, for all lanes and for the two ego boundaries.

Pure functions on x lists (image px per h_sample row, < 0 = absent); files and commands
are in ``lane.evaluate``. Frames of any size are scored alike: the 20 px match distance
is the benchmark's at 1280 px wide and scales with the frame width (25.6 px on CULane's
1640 px frames), and the ego boundaries are chosen at that width's centre.

The scoring rule (``score_frame``), re-implemented from the benchmark's description
------------------------------------------------------------------------------------
Per GT lane, ``angle = arctan(k)`` where ``x = k*y + c`` is the least-squares line through
its valid points (fewer than two points: angle 0); its threshold is
``20 px * (width / 1280) / cos(angle)``. A prediction's point ratio against that GT lane is
the fraction of rows where ``|x_pred - x_gt| < threshold``; with ``points="official"`` every h_sample row
counts and a row where both are absent (< 0) is a match, a row where only one is present is
a miss (this is what the benchmark does); with ``points="valid"`` only the GT's valid rows
count. Each GT lane takes the best ratio over all predicted lanes; it is matched when that
ratio is >= 0.85. Per frame::

    accuracy = sum(best ratios) / max(min(4, n_gt), 1)
    FP       = max(n_pred - n_matched_gt, 0) / n_pred     (0 when n_pred == 0)
    FN       = n_unmatched_gt / max(min(4, n_gt), 1)

with the benchmark's caps: more than 4 GT lanes drops the worst ratio from the sum and
forgives one FN; a frame whose ``run_time`` exceeds 200 ms or that has more than
``n_gt + 2`` predicted lanes scores accuracy 0, FP 0, FN 1. Figures are means over frames.

Deviations, on purpose: predicted and GT lanes with no valid point at all are dropped
before scoring (our writer always emits the two ego rows, all -2 when a boundary is not
found, and such a row is "no lane", not a false positive).

Ego boundaries (``score_ego``)
    The GT ego-left/right lanes are the nearest GT lanes left / right of the image centre
    at the bottom, where a lane's bottom x is the least-squares line through its lowest
    (up to 10) valid points evaluated at the frame's lowest h_sample (extrapolated when the
    lane ends higher up, so lanes leaving through the image side land far out). x < centre
    is left, x >= centre is right. Prediction row 0 is scored against the GT ego-left lane
    only and row 1 against the GT ego-right lane only, with the same threshold and 0.85
    rule; accuracy and FN are over the GT ego lanes present, FP over the non-empty
    predicted ego rows. Frames with no GT ego lane are left out of the ego means.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

ABSENT = -2                 # TuSimple's "no lane at this row"
PIXEL_THRESH_PX = 20.0      # benchmark's match distance for a vertical lane, at 1280 px wide
POINT_MATCH_RATIO = 0.85    # benchmark's share of points for a lane to count as matched
MAX_RUN_TIME_MS = 200.0     # benchmark's per-frame time limit; slower frames score 0
MAX_GT_LANES = 4            # benchmark normalises by at most 4 GT lanes
EXTRA_PRED_LANES = 2        # more than n_gt + 2 predicted lanes scores the frame 0
EGO_FIT_POINTS = 10         # lowest points used to place a GT lane at the bottom
TUSIMPLE_WIDTH_PX = 1280    # width of every TuSimple frame: the default, and the threshold's reference


def pixel_threshold_px(image_width: int) -> float:
    """Return the match distance for a vertical lane in a frame ``image_width`` px wide."""
    return PIXEL_THRESH_PX * image_width / TUSIMPLE_WIDTH_PX


@dataclass(frozen=True)
class FrameScore:
    """Score of one frame.

    Attributes
    ----------
    accuracy, fp, fn : float
        The benchmark's per-frame figures (see the module docstring).
    n_gt, n_pred, n_matched : int
        GT lanes scored, predicted lanes scored, GT lanes matched.
    capped : str or None
        ``"run_time"`` or ``"too_many_lanes"`` when a cap rule scored the frame 0.
    """

    accuracy: float
    fp: float
    fn: float
    n_gt: int
    n_pred: int
    n_matched: int
    capped: str | None = None


def lane_angle_rad(xs: Sequence[float], ys: Sequence[float]) -> float:
    """Return the angle from vertical of the least-squares line ``x = k*y + c``.

    Parameters
    ----------
    xs, ys : sequence of float
        Lane x (image px, < 0 = absent) at rows ``ys`` (image px).

    Returns
    -------
    float
        ``arctan(k)`` in radians; 0 when fewer than two points are valid.
    """
    x = np.asarray(xs, dtype=np.float64)
    y = np.asarray(ys, dtype=np.float64)
    valid = x >= 0
    if np.count_nonzero(valid) < 2 or np.ptp(y[valid]) == 0:
        return 0.0
    k, _ = np.polyfit(y[valid], x[valid], 1)
    return float(math.atan(k))


def match_threshold_px(xs: Sequence[float], ys: Sequence[float],
                       *, pixel_thresh_px: float = PIXEL_THRESH_PX) -> float:
    """Return the benchmark's match distance for a GT lane: ``pixel_thresh / cos(angle)``."""
    return pixel_thresh_px / math.cos(lane_angle_rad(xs, ys))


def point_ratio(pred_xs: Sequence[float], gt_xs: Sequence[float], threshold_px: float,
                *, points: str = "official") -> float:
    """Return the share of rows where a predicted lane agrees with a GT lane.

    Parameters
    ----------
    pred_xs, gt_xs : sequence of float
        x (image px) per h_sample row; any value < 0 means absent.
    threshold_px : float
        A row matches when ``|pred - gt| < threshold_px``.
    points : {"official", "valid"}
        ``"official"``: all rows count, both-absent rows match, one-sided rows miss.
        ``"valid"``: only rows where the GT lane is present count.
    """
    pred = np.asarray(pred_xs, dtype=np.float64)
    gt = np.asarray(gt_xs, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"lane lengths differ: {pred.shape[0]} predicted vs {gt.shape[0]} GT")
    pred_ok, gt_ok = pred >= 0, gt >= 0
    hit = pred_ok & gt_ok & (np.abs(pred - gt) < threshold_px)
    if points == "official":
        hit |= ~pred_ok & ~gt_ok
        return float(np.count_nonzero(hit)) / max(gt.size, 1)
    if points == "valid":
        n_valid = np.count_nonzero(gt_ok)
        return float(np.count_nonzero(hit)) / n_valid if n_valid else 0.0
    raise ValueError(f"`points` must be 'official' or 'valid', got {points!r}")


def _non_empty(lanes: Iterable[Sequence[float]]) -> list[np.ndarray]:
    """Drop lanes with no valid point (see the module docstring for why)."""
    arrays = [np.asarray(lane, dtype=np.float64) for lane in lanes]
    return [a for a in arrays if np.any(a >= 0)]


def score_frame(pred_lanes: Sequence[Sequence[float]], gt_lanes: Sequence[Sequence[float]],
                h_samples: Sequence[float], *, image_width: int = TUSIMPLE_WIDTH_PX,
                run_time_ms: float | None = None, points: str = "official",
                time_limit: bool = True) -> FrameScore:
    """Score all predicted lanes of one frame against all its GT lanes (benchmark rule).

    Parameters
    ----------
    pred_lanes, gt_lanes : sequence of sequence of float
        One x list (image px, < 0 = absent) per lane, each as long as ``h_samples``.
    h_samples : sequence of float
        Image rows (px) the x values refer to.
    image_width : int
        Frame width (px): the match distance is ``pixel_threshold_px(image_width)``.
    run_time_ms : float, optional
        The frame's reported run time; above 200 ms the frame scores 0 when ``time_limit``.
    points : {"official", "valid"}
        Which rows a point ratio counts; see ``point_ratio``.
    time_limit : bool
        Apply the benchmark's 200 ms cap.
    """
    preds, gts = _non_empty(pred_lanes), _non_empty(gt_lanes)
    n_gt, n_pred = len(gts), len(preds)
    if time_limit and run_time_ms is not None and run_time_ms > MAX_RUN_TIME_MS:
        return FrameScore(0.0, 0.0, 1.0, n_gt, n_pred, 0, capped="run_time")
    if n_pred > n_gt + EXTRA_PRED_LANES:
        return FrameScore(0.0, 0.0, 1.0, n_gt, n_pred, 0, capped="too_many_lanes")
    best = []
    for gt in gts:
        thresh = match_threshold_px(gt, h_samples, pixel_thresh_px=pixel_threshold_px(image_width))
        best.append(max((point_ratio(p, gt, thresh, points=points) for p in preds), default=0.0))
    n_matched = sum(r >= POINT_MATCH_RATIO for r in best)
    n_missed = n_gt - n_matched
    total = sum(best)
    if n_gt > MAX_GT_LANES:
        # the benchmark forgives the worst of 5+ labelled lanes (usually a faint far one)
        total -= min(best)
        n_missed = max(n_missed - 1, 0)
    norm = max(min(MAX_GT_LANES, n_gt), 1)
    fp = max(n_pred - n_matched, 0) / n_pred if n_pred else 0.0
    return FrameScore(total / norm, fp, n_missed / norm, n_gt, n_pred, n_matched)


def bottom_x(xs: Sequence[float], ys: Sequence[float], *, bottom_y: float,
             n_points: int = EGO_FIT_POINTS) -> float | None:
    """Return a lane's x at row ``bottom_y`` from a line through its lowest valid points.

    Parameters
    ----------
    xs, ys : sequence of float
        Lane x (image px, < 0 = absent) at rows ``ys`` (image px).
    bottom_y : float
        Row to evaluate at, image px (extrapolates when the lane ends higher up).
    n_points : int
        How many of the lowest valid points the line is fitted to.

    Returns
    -------
    float or None
        None when the lane has no valid point; its only x when it has one.
    """
    x = np.asarray(xs, dtype=np.float64)
    y = np.asarray(ys, dtype=np.float64)
    valid = x >= 0
    if not np.any(valid):
        return None
    order = np.argsort(y[valid])[::-1][:n_points]     # lowest rows first
    xv, yv = x[valid][order], y[valid][order]
    if xv.size < 2 or np.ptp(yv) == 0:
        return float(xv[0])
    k, c = np.polyfit(yv, xv, 1)
    return float(k * bottom_y + c)


def ego_indices(gt_lanes: Sequence[Sequence[float]], h_samples: Sequence[float],
                *, image_width: int = TUSIMPLE_WIDTH_PX) -> tuple[int | None, int | None]:
    """Return the indices of the GT ego-left and ego-right lanes (None when absent).

    The nearest lane left (bottom x < centre) and right (bottom x >= centre) of the image
    centre ``image_width / 2`` at the frame's lowest h_sample; see ``bottom_x``.
    """
    centre = image_width / 2.0
    bottom_y = float(max(h_samples)) if len(h_samples) else 0.0
    left = right = None
    left_x, right_x = -math.inf, math.inf
    for i, lane in enumerate(gt_lanes):
        x = bottom_x(lane, h_samples, bottom_y=bottom_y)
        if x is None:
            continue
        if x < centre and x > left_x:
            left, left_x = i, x
        elif x >= centre and x < right_x:
            right, right_x = i, x
    return left, right


def score_ego(pred_lanes: Sequence[Sequence[float]], gt_lanes: Sequence[Sequence[float]],
              h_samples: Sequence[float], *, image_width: int = TUSIMPLE_WIDTH_PX,
              run_time_ms: float | None = None, points: str = "official",
              time_limit: bool = True) -> FrameScore | None:
    """Score prediction rows 0/1 against the GT ego-left/right lanes, side by side.

    Returns None when the frame has no GT ego lane. Parameters as in ``score_frame``.
    """
    gt_idx = ego_indices(gt_lanes, h_samples, image_width=image_width)
    n_rows = len(h_samples)
    absent = np.full(n_rows, float(ABSENT))
    pred_rows = [np.asarray(pred_lanes[s], dtype=np.float64) if s < len(pred_lanes) else absent
                 for s in (0, 1)]
    pred_ok = [bool(np.any(p >= 0)) for p in pred_rows]
    sides = [s for s in (0, 1) if gt_idx[s] is not None]
    n_gt, n_pred = len(sides), sum(pred_ok)
    if not sides:
        return None
    if time_limit and run_time_ms is not None and run_time_ms > MAX_RUN_TIME_MS:
        return FrameScore(0.0, 0.0, 1.0, n_gt, n_pred, 0, capped="run_time")
    ratios = {}
    for s in sides:
        gt = gt_lanes[gt_idx[s]]
        thresh = match_threshold_px(gt, h_samples, pixel_thresh_px=pixel_threshold_px(image_width))
        ratios[s] = point_ratio(pred_rows[s], gt, thresh, points=points) if pred_ok[s] else 0.0
    matched = {s for s, r in ratios.items() if r >= POINT_MATCH_RATIO}
    false_pos = sum(1 for s in (0, 1) if pred_ok[s] and s not in matched)
    fp = false_pos / n_pred if n_pred else 0.0
    return FrameScore(sum(ratios.values()) / n_gt, fp, (n_gt - len(matched)) / n_gt,
                      n_gt, n_pred, len(matched))


def mean_scores(scores: Iterable[FrameScore | None]) -> dict:
    """Return ``{"accuracy", "fp", "fn", "frames", "gt_lanes", "pred_lanes", "capped"}``.

    Means over the frames given; None entries (frames without GT ego lanes) are skipped.
    """
    s = [x for x in scores if x is not None]
    n = len(s)

    def mean(values: list[float]) -> float | None:
        return float(np.mean(values)) if values else None

    return {
        "accuracy": mean([x.accuracy for x in s]),
        "fp": mean([x.fp for x in s]),
        "fn": mean([x.fn for x in s]),
        "frames": n,
        "gt_lanes": sum(x.n_gt for x in s),
        "pred_lanes": sum(x.n_pred for x in s),
        "matched_lanes": sum(x.n_matched for x in s),
        "capped": sum(x.capped is not None for x in s),
    }
