"""TuSimple-style measurement: write predictions for labelled frames and score them.

Two commands (registered with ``python -m lane``):

``tusimple LABELS --root DIR --out PRED.jsonl``
    Runs the pipeline on every labelled frame and writes one prediction line per frame.
    Only ``raw_file`` and ``h_samples`` are read from LABELS, never ``lanes``. When the
    frame's folder holds ``1.jpg`` .. ``n-1.jpg`` (``n.jpg`` labelled) they are fed first, in
    numeric order, to a fresh pipeline per clip. A labelled image that does not exist stops
    the command before any work (one-line error: usually a wrong ``--root``); one that exists
    but cannot be decoded is warned about on stderr and written as two all -2 rows.
``eval LABELS --root DIR [--pred PRED.jsonl]``
    Scores predictions (or runs the pipeline first) with the benchmark's rule, for all
    labelled lanes and for the two ego boundaries.

The scoring rule (``score_frame``), re-implemented from the benchmark's description
------------------------------------------------------------------------------------
Per GT lane, ``angle = arctan(k)`` where ``x = k*y + c`` is the least-squares line through
its valid points (fewer than two points: angle 0); its threshold is
``20 px / cos(angle)``. A prediction's point ratio against that GT lane is the fraction of
rows where ``|x_pred - x_gt| < threshold``; with ``points="official"`` every h_sample row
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

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from .config import LaneConfig
from .lines.neighbours import neighbour_lines
from .pipeline import LanePipeline
from .result import FrameResult, Line

ABSENT = -2                 # TuSimple's "no lane at this row"
PIXEL_THRESH_PX = 20.0      # benchmark's match distance for a vertical lane
POINT_MATCH_RATIO = 0.85    # benchmark's share of points for a lane to count as matched
MAX_RUN_TIME_MS = 200.0     # benchmark's per-frame time limit; slower frames score 0
MAX_GT_LANES = 4            # benchmark normalises by at most 4 GT lanes
EXTRA_PRED_LANES = 2        # more than n_gt + 2 predicted lanes scores the frame 0
EGO_FIT_POINTS = 10         # lowest points used to place a GT lane at the bottom
TUSIMPLE_WIDTH_PX = 1280    # width of every TuSimple frame, for the ego centre by default


# --- pure scoring -------------------------------------------------------------------------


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
                h_samples: Sequence[float], *, run_time_ms: float | None = None,
                points: str = "official", time_limit: bool = True) -> FrameScore:
    """Score all predicted lanes of one frame against all its GT lanes (benchmark rule).

    Parameters
    ----------
    pred_lanes, gt_lanes : sequence of sequence of float
        One x list (image px, < 0 = absent) per lane, each as long as ``h_samples``.
    h_samples : sequence of float
        Image rows (px) the x values refer to.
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
        thresh = match_threshold_px(gt, h_samples)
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
        thresh = match_threshold_px(gt, h_samples)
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


# --- prediction rows from pipeline results ------------------------------------------------


def line_to_row(line: Line | None, h_samples: Sequence[float], *, image_width: int) -> list[int]:
    """Return a line's x (rounded int px) at each h_sample; -2 where absent or off-image."""
    if line is None:
        return [ABSENT] * len(h_samples)
    xs = line.x_at_image_y(np.asarray(h_samples, dtype=np.float64))
    # x outside the frame is not a visible lane point; the labels use -2 there too
    ok = np.isfinite(xs) & (xs >= 0) & (xs <= image_width - 1)
    return [round(float(x)) if k else ABSENT for x, k in zip(xs, ok)]


def lanes_from_result(result: FrameResult, h_samples: Sequence[float],
                      *, image_width: int, neighbours: Sequence[Line] = ()) -> list[list[int]]:
    """Return the prediction rows: ego-left, ego-right, then any neighbouring lines.

    Rows 0 and 1 are always present (all -2 when that boundary is not reported) so that a
    reader can rely on their meaning; ``neighbours`` (``lane.lines.neighbours``) follow.
    """
    rows = [line_to_row(result.left, h_samples, image_width=image_width),
            line_to_row(result.right, h_samples, image_width=image_width)]
    for extra in neighbours:
        row = line_to_row(extra, h_samples, image_width=image_width)
        if any(x != ABSENT for x in row):
            rows.append(row)
    return rows


# --- files --------------------------------------------------------------------------------


@dataclass(frozen=True)
class FrameSpec:
    """What the writer may know about a labelled frame: its path and rows, not its answer."""

    raw_file: str
    h_samples: tuple[float, ...]


def _json_lines(path: Path, what: str) -> Iterator[tuple[int, dict]]:
    with open(path, encoding="utf-8") as fh:
        for n, text in enumerate(fh, 1):
            if not text.strip():
                continue
            try:
                record = json.loads(text)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{what} {path} line {n}: not JSON ({exc.msg})") from exc
            if not isinstance(record, dict):
                # ValueError, not TypeError: a bad input file, shown as one line by the CLI
                raise ValueError(f"{what} {path} line {n}: expected a JSON object")  # noqa: TRY004
            yield n, record


def _spec(record: dict, where: str) -> FrameSpec:
    raw, hs = record.get("raw_file"), record.get("h_samples")
    if not isinstance(raw, str) or not raw:
        raise ValueError(f"{where}: `raw_file` must be a non-empty string")
    if not isinstance(hs, list) or not all(isinstance(h, (int, float)) for h in hs):
        raise ValueError(f"{where}: `h_samples` must be a list of numbers")
    return FrameSpec(raw, tuple(float(h) for h in hs))


def read_frame_specs(path: str | Path) -> list[FrameSpec]:
    """Read ``raw_file`` and ``h_samples`` of every label line; ``lanes`` is never looked at."""
    return [_spec(rec, f"labels {path} line {n}") for n, rec in _json_lines(Path(path), "labels")]


def _lanes(record: dict, n_rows: int, where: str) -> list[list[float]]:
    lanes = record.get("lanes")
    if not isinstance(lanes, list) or not all(isinstance(lane, list) for lane in lanes):
        raise ValueError(f"{where}: `lanes` must be a list of lists")
    for lane in lanes:
        if len(lane) != n_rows:
            raise ValueError(f"{where}: a lane has {len(lane)} values, h_samples has {n_rows}")
    return [[float(x) for x in lane] for lane in lanes]


def read_ground_truth(path: str | Path) -> list[tuple[FrameSpec, list[list[float]]]]:
    """Read every label line with its GT lanes (for scoring only)."""
    out = []
    for n, rec in _json_lines(Path(path), "labels"):
        where = f"labels {path} line {n}"
        spec = _spec(rec, where)
        out.append((spec, _lanes(rec, len(spec.h_samples), where)))
    return out


def read_predictions(path: str | Path, specs: Sequence[FrameSpec]) -> dict[str, dict]:
    """Read a prediction file; every labelled frame must be there, each once, well-formed."""
    rows = {spec.raw_file: len(spec.h_samples) for spec in specs}
    preds: dict[str, dict] = {}
    for n, rec in _json_lines(Path(path), "predictions"):
        where = f"predictions {path} line {n}"
        raw = rec.get("raw_file")
        if raw not in rows:
            continue        # a frame we have no label for: not scored
        if raw in preds:
            raise ValueError(f"{where}: {raw} predicted twice")
        run_time = rec.get("run_time")
        if run_time is not None and not isinstance(run_time, (int, float)):
            raise ValueError(f"{where}: `run_time` must be a number")
        preds[raw] = {"lanes": _lanes(rec, rows[raw], where), "run_time": run_time}
    missing = [raw for raw in rows if raw not in preds]
    if missing:
        raise ValueError(f"predictions {path}: {len(missing)} labelled frame(s) missing, "
                         f"e.g. {missing[0]}")
    return preds


def earlier_frames(image_path: Path) -> list[Path]:
    """Return the clip's frames before ``image_path`` (``1.jpg`` .. ``n-1.jpg``) that exist.

    TuSimple clips are folders of ``1.jpg`` .. ``20.jpg`` with the last one labelled; a
    non-numeric file name has no earlier frames.
    """
    try:
        n = int(image_path.stem)
    except ValueError:
        return []
    candidates = (image_path.with_name(f"{k}{image_path.suffix}") for k in range(1, n))
    return [p for p in candidates if p.is_file()]


def _warn(message: str) -> None:
    print(f"warning: {message}", file=sys.stderr)


def predict_frame(spec: FrameSpec, root: Path, *, make_pipeline: Callable[[], LanePipeline],
                  warn: Callable[[str], None] = _warn, neighbours: bool = True) -> dict:
    """Run a fresh pipeline over the clip up to a labelled frame; return its prediction line.

    An unreadable labelled image is warned about and gets two all -2 rows (so the file
    still has one line per labelled frame); unreadable earlier frames are warned about and
    skipped. A missing labelled image is the caller's problem (see ``check_frames_exist``).
    """
    path = root / spec.raw_file
    pipe = make_pipeline()      # fresh tracking state per clip
    for earlier in earlier_frames(path):
        frame = cv2.imread(str(earlier), cv2.IMREAD_COLOR)
        if frame is None:
            warn(f"cannot decode {earlier}; skipped")
            continue
        pipe.process(frame)
    frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if frame is None:
        warn(f"cannot decode {path}; written as no lane")
        return {"raw_file": spec.raw_file, "lanes": [[ABSENT] * len(spec.h_samples) for _ in range(2)],
                "run_time": 0.0}
    start = time.perf_counter()
    result = pipe.process(frame)
    extra = neighbour_lines(frame, pipe.geometry, result, config=pipe.config) if neighbours else ()
    run_time_ms = (time.perf_counter() - start) * 1000.0
    lanes = lanes_from_result(result, spec.h_samples, image_width=frame.shape[1], neighbours=extra)
    return {"raw_file": spec.raw_file, "lanes": lanes, "run_time": round(run_time_ms, 1)}


def check_frames_exist(specs: Sequence[FrameSpec], root: Path) -> None:
    """Raise ValueError when labelled images are missing (usually a wrong ``--root``)."""
    if not root.is_dir():
        raise ValueError(f"--root {root} is not a folder")
    missing = [s.raw_file for s in specs if not (root / s.raw_file).is_file()]
    if missing:
        raise ValueError(f"{len(missing)} of {len(specs)} labelled frames not found under "
                         f"{root}, e.g. {missing[0]}")


# --- commands -----------------------------------------------------------------------------


def _pipeline_factory(config_path: str | None) -> Callable[[], LanePipeline]:
    config = LaneConfig.from_file(config_path) if config_path else LaneConfig()
    return lambda: LanePipeline(config)


def _predict_all(labels: str, root: str, config: str | None) -> list[dict]:
    specs = read_frame_specs(labels)
    root_dir = Path(root)
    check_frames_exist(specs, root_dir)
    make = _pipeline_factory(config)
    return [predict_frame(spec, root_dir, make_pipeline=make) for spec in specs]


def _cmd_tusimple(args: argparse.Namespace) -> int:
    records = _predict_all(args.labels, args.root, args.config)
    out = Path(args.out)
    with open(out, "w", encoding="utf-8") as fh:
        fh.writelines(json.dumps(rec, separators=(",", ":")) + "\n" for rec in records)
    print(f"wrote {len(records)} prediction lines to {out}")
    return 0


def evaluate(truth: Sequence[tuple[FrameSpec, list[list[float]]]], preds: dict[str, dict],
             *, image_width: int = TUSIMPLE_WIDTH_PX, points: str = "official",
             time_limit: bool = True) -> dict:
    """Score every labelled frame; return ``{"all": ..., "ego": ..., "frames": [...]}``."""
    frames, all_scores, ego_scores = [], [], []
    for spec, gt in truth:
        pred = preds[spec.raw_file]
        kw = {"run_time_ms": pred["run_time"], "points": points, "time_limit": time_limit}
        full = score_frame(pred["lanes"], gt, spec.h_samples, **kw)
        ego = score_ego(pred["lanes"], gt, spec.h_samples, image_width=image_width, **kw)
        all_scores.append(full)
        ego_scores.append(ego)
        frames.append({"raw_file": spec.raw_file, "run_time": pred["run_time"],
                       "all": asdict(full), "ego": asdict(ego) if ego else None})
    return {"all": mean_scores(all_scores), "ego": mean_scores(ego_scores),
            "points": points, "time_limit": time_limit, "frames": frames}


def _fmt(v: float | None) -> str:
    return "     n/a" if v is None else f"{v:8.4f}"


def format_report(report: dict, *, verbose: bool = False) -> str:
    """Return the human-readable table of an ``evaluate`` report."""
    lines = []
    if verbose:
        lines.append(f"{'frame':40s} {'acc':>6s} {'fp':>5s} {'fn':>5s}   "
                     f"{'ego acc':>7s} {'fp':>5s} {'fn':>5s} {'ms':>7s}")
        for f in report["frames"]:
            a, e = f["all"], f["ego"]
            ego = (f"{e['accuracy']:7.3f} {e['fp']:5.2f} {e['fn']:5.2f}" if e
                   else f"{'-':>7s} {'-':>5s} {'-':>5s}")
            ms = "-" if f["run_time"] is None else f"{f['run_time']:.1f}"
            cap = f"  capped: {a['capped']}" if a["capped"] else ""
            lines.append(f"{f['raw_file']:40s} {a['accuracy']:6.3f} {a['fp']:5.2f} "
                         f"{a['fn']:5.2f}   {ego} {ms:>7s}{cap}")
        lines.append("")
    lines.append(f"TuSimple rule (points={report['points']}, 200 ms cap "
                 f"{'on' if report['time_limit'] else 'off'})")
    lines.append(f"{'':16s}{'Accuracy':>9s}{'FP':>9s}{'FN':>9s}   frames  gt/pred/matched lanes")
    for key, name in (("all", "all lanes"), ("ego", "ego boundaries")):
        s = report[key]
        capped = f"  ({s['capped']} capped)" if s["capped"] else ""
        lines.append(f"{name:16s}{_fmt(s['accuracy'])} {_fmt(s['fp'])} {_fmt(s['fn'])}   "
                     f"{s['frames']:6d}  {s['gt_lanes']}/{s['pred_lanes']}/{s['matched_lanes']}"
                     f"{capped}")
    return "\n".join(lines)


def _cmd_eval(args: argparse.Namespace) -> int:
    truth = read_ground_truth(args.labels)
    specs = [spec for spec, _ in truth]
    if args.pred:
        preds = read_predictions(args.pred, specs)
    else:
        records = _predict_all(args.labels, args.root, args.config)
        preds = {r["raw_file"]: {"lanes": r["lanes"], "run_time": r["run_time"]} for r in records}
    report = evaluate(truth, preds, image_width=args.image_width, points=args.points,
                      time_limit=not args.no_time_limit)
    if args.json:
        if not args.verbose:
            report = {k: v for k, v in report.items() if k != "frames"}
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report, verbose=args.verbose))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``tusimple`` and ``eval`` commands to ``python -m lane``."""
    p = subparsers.add_parser(
        "tusimple", help="write TuSimple prediction lines for labelled frames",
        description="Run the pipeline on every frame listed in LABELS (reading only raw_file "
                    "and h_samples) and write one prediction line per frame: ego-left row, "
                    "ego-right row (all -2 when not found), then any neighbouring lanes.")
    p.add_argument("labels", help="TuSimple label file (JSON lines)")
    p.add_argument("--root", required=True, help="folder the raw_file paths are relative to")
    p.add_argument("--out", required=True, help="prediction file to write (JSON lines)")
    p.add_argument("--config", help="pipeline config JSON (default: built-in defaults)")
    p.set_defaults(func=_cmd_tusimple)

    e = subparsers.add_parser(
        "eval", help="score predictions with the TuSimple rule (all lanes and ego boundaries)",
        description="Print TuSimple accuracy, FP and FN for all labelled lanes and for the two "
                    "ego boundaries. Without --pred the pipeline is run first.")
    e.add_argument("labels", help="TuSimple label file (JSON lines) with lanes")
    e.add_argument("--root", required=True, help="folder the raw_file paths are relative to")
    e.add_argument("--pred", help="prediction file from `tusimple` (default: run the pipeline)")
    e.add_argument("--config", help="pipeline config JSON when running the pipeline")
    e.add_argument("--points", choices=("official", "valid"), default="official",
                   help="rows a point ratio counts: all rows as the benchmark (default) or only "
                        "rows where the GT lane exists")
    e.add_argument("--no-time-limit", action="store_true",
                   help="do not score frames slower than 200 ms as 0")
    e.add_argument("--image-width", type=int, default=TUSIMPLE_WIDTH_PX,
                   help="frame width for the ego centre (default 1280, TuSimple)")
    e.add_argument("--verbose", action="store_true", help="also print one line per frame")
    e.add_argument("--json", action="store_true", help="print the figures as JSON")
    e.set_defaults(func=_cmd_eval)
