"""Lane benchmarks: write predictions for labelled frames and score them, also under
perturbed image conditions.

Two commands (registered with ``python -m lane``):

``tusimple LABELS [--root DIR] --out PRED.jsonl``
    Runs the pipeline on every labelled frame and writes one prediction line per frame
    (``raw_file``, ``lanes``, ``run_time``, ``image_width``). Only the frames' paths, rows
    and sizes are read from LABELS, never the lanes. When the frame's folder holds
    ``1.jpg`` .. ``n-1.jpg`` (``n.jpg`` labelled) they are fed first, in numeric order, to
    a fresh pipeline per clip. A labelled image that does not exist stops the command
    before any work (one-line error: usually a wrong ``--root``); one that exists but
    cannot be decoded is warned about on stderr and written as two all -2 rows.
``eval LABELS [--root DIR] [--pred PRED.jsonl | --conditions [SPEC ...]]``
    Scores predictions (or runs the pipeline first) with the benchmark's rule
    (``lane.evaluation.scoring``), for all labelled lanes and for the two ego boundaries. With
    ``--conditions`` the pipeline runs once per image condition (``lane.evaluation.conditions``; no
    SPEC: the documented default suite) and one line per condition is printed.

LABELS is TuSimple JSON lines, a CULane list file, or a folder of CULane images with their
``.lines.txt`` (``lane.evaluation.labels``); ``--root`` defaults to the label file's folder. Each
frame is scored at its own width (from ``--image-width``, the label source, the
prediction line, or the image on disk, in that order; 1280 when none is known).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from .config import LaneConfig
from .evaluation.conditions import DEFAULT_SUITE, KINDS, Condition, parse_condition
from .evaluation.labels import FrameSpec, Truth, default_root, json_lines, parse_lanes, read_frame_specs, read_ground_truth
from .evaluation.scoring import (
    ABSENT,
    TUSIMPLE_WIDTH_PX,
    FrameScore,
    ego_indices,
    lane_angle_rad,
    match_threshold_px,
    mean_scores,
    pixel_threshold_px,
    point_ratio,
    score_ego,
    score_frame,
)
from .lines.neighbours import neighbour_lines
from .pipeline import LanePipeline
from .result import FrameResult, Line

Transform = Callable[[np.ndarray, str, int], np.ndarray]   # (frame, path, index in clip) -> frame


# --- prediction rows from pipeline results ------------------------------------------------


def _below_road(line: Line, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Continue a line straight down past its lowest point (the road row above a hood).

    The lane goes on under the hood and the benchmarks label it to the frame's bottom
    (CULane through the hood); the ground line's image is straight, so its lowest stretch
    is extended. The annotated frames never draw it there.
    """
    pts = line.image_xy
    if pts is None or len(pts) < 4:
        return xs
    order = np.argsort(pts[:, 1])[::-1]
    low = pts[order[: max(4, len(pts) // 8)]].astype(np.float64)
    if np.ptp(low[:, 1]) <= 0:
        return xs
    k, c = np.polyfit(low[:, 1], low[:, 0], 1)
    under = ys > low[0, 1]
    out = xs.copy()
    out[under] = k * ys[under] + c
    return out


# Rows nearer the horizon than this share of the road's image height (horizon to the lowest
# road row) get no continuation: there the lines of a lane are a few px apart and labels stop.
_FAR_STOP_FRAC = 0.05


def horizon_row(image_from_bev: np.ndarray | None) -> float | None:
    """The image row of the bird's-eye view's vanishing point (its far end at infinity), or
    None without a view or when the far direction does not map in front of the camera."""
    if image_from_bev is None:
        return None
    far = np.asarray(image_from_bev, dtype=np.float64) @ np.array([0.0, -1.0, 0.0])   # bev y -> -inf
    if abs(far[2]) < 1e-12:
        return None
    return float(far[1] / far[2])


def _beyond_far_end(line: Line, ys: np.ndarray, xs: np.ndarray, horizon_y: float | None) -> np.ndarray:
    """Continue a line straight up past its farthest drawn point, towards the horizon.

    A line is drawn ``draw_ahead_m`` ahead; the benchmarks label the lanes up to a few px
    below the vanishing point. The far stretch's image is nearly straight, so its own
    direction is extended, stopping ``_FAR_STOP_FRAC`` of the road's image height below the
    horizon. Never drawn there either.
    """
    pts = line.image_xy
    if horizon_y is None or pts is None or len(pts) < 4:
        return xs
    order = np.argsort(pts[:, 1])
    top = pts[order[: max(4, len(pts) // 8)]].astype(np.float64)
    lowest = float(pts[:, 1].max())
    if np.ptp(top[:, 1]) <= 0 or not horizon_y < top[0, 1] < lowest:
        return xs
    k, c = np.polyfit(top[:, 1], top[:, 0], 1)
    stop = horizon_y + _FAR_STOP_FRAC * (lowest - horizon_y)
    beyond = (ys < top[0, 1]) & (ys > stop)
    out = xs.copy()
    out[beyond] = k * ys[beyond] + c
    return out


def line_to_row(line: Line | None, h_samples: Sequence[float], *, image_width: int,
                horizon_y: float | None = None) -> list[int]:
    """Return a line's x (rounded int px) at each h_sample; -2 where absent or off-image.

    Rows below the line's lowest point (a hood) get its straight continuation; with
    ``horizon_y`` (image row of the vanishing point) so do rows beyond its far end, up to
    just below the horizon.
    """
    if line is None:
        return [ABSENT] * len(h_samples)
    ys = np.asarray(h_samples, dtype=np.float64)
    xs = _beyond_far_end(line, ys, _below_road(line, ys, line.x_at_image_y(ys)), horizon_y)
    # x outside the frame is not a visible lane point; the labels use -2 there too
    ok = np.isfinite(xs) & (xs >= 0) & (xs <= image_width - 1)
    return [round(float(x)) if k else ABSENT for x, k in zip(xs, ok)]


def lanes_from_result(result: FrameResult, h_samples: Sequence[float],
                      *, image_width: int, neighbours: Sequence[Line] = ()) -> list[list[int]]:
    """Return the prediction rows: ego-left, ego-right, then any neighbouring lines.

    Rows 0 and 1 are always present (all -2 when that boundary is not reported) so that a
    reader can rely on their meaning; ``neighbours`` (``lane.lines.neighbours``) follow.
    """
    horizon_y = horizon_row(result.image_from_bev)
    rows = [line_to_row(result.left, h_samples, image_width=image_width, horizon_y=horizon_y),
            line_to_row(result.right, h_samples, image_width=image_width, horizon_y=horizon_y)]
    for extra in neighbours:
        row = line_to_row(extra, h_samples, image_width=image_width, horizon_y=horizon_y)
        if any(x != ABSENT for x in row):
            rows.append(row)
    return rows


# --- files --------------------------------------------------------------------------------


def read_predictions(path: str | Path, specs: Sequence[FrameSpec]) -> dict[str, dict]:
    """Read a prediction file; every labelled frame must be there, each once, well-formed."""
    rows = {spec.raw_file: len(spec.h_samples) for spec in specs}
    preds: dict[str, dict] = {}
    for n, rec in json_lines(Path(path), "predictions"):
        where = f"predictions {path} line {n}"
        raw = rec.get("raw_file")
        if raw not in rows:
            continue        # a frame we have no label for: not scored
        if raw in preds:
            raise ValueError(f"{where}: {raw} predicted twice")
        run_time = rec.get("run_time")
        if run_time is not None and not isinstance(run_time, (int, float)):
            raise ValueError(f"{where}: `run_time` must be a number")
        width = rec.get("image_width")
        if width is not None and (not isinstance(width, int) or width <= 0):
            raise ValueError(f"{where}: `image_width` must be a positive integer")
        preds[raw] = {"lanes": parse_lanes(rec, rows[raw], where), "run_time": run_time,
                      "image_width": width}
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


def _read(path: Path, transform: Transform | None, index: int) -> np.ndarray | None:
    frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return frame if frame is None or transform is None else transform(frame, str(path), index)


def predict_frame(spec: FrameSpec, root: Path, *, make_pipeline: Callable[[], LanePipeline],
                  warn: Callable[[str], None] = _warn, neighbours: bool = True,
                  transform: Transform | None = None) -> dict:
    """Run a fresh pipeline over the clip up to a labelled frame; return its prediction line.

    ``transform(frame, path, index)``, when given, perturbs every frame read (the earlier
    ones of the clip too; ``index`` is the frame's place in the clip). An unreadable
    labelled image is warned about and gets two all -2 rows (so the file still has one line
    per labelled frame); unreadable earlier frames are warned about and skipped. A missing
    labelled image is the caller's problem (see ``check_frames_exist``).
    """
    path = root / spec.raw_file
    pipe = make_pipeline()      # fresh tracking state per clip
    earlier_paths = earlier_frames(path)
    for k, earlier in enumerate(earlier_paths):
        frame = _read(earlier, transform, k)
        if frame is None:
            warn(f"cannot decode {earlier}; skipped")
            continue
        pipe.process(frame)
    frame = _read(path, transform, len(earlier_paths))
    if frame is None:
        warn(f"cannot decode {path}; written as no lane")
        return {"raw_file": spec.raw_file, "lanes": [[ABSENT] * len(spec.h_samples) for _ in range(2)],
                "run_time": 0.0}
    start = time.perf_counter()
    result = pipe.process(frame)
    extra = neighbour_lines(frame, pipe.geometry, result, config=pipe.config) if neighbours else ()
    run_time_ms = (time.perf_counter() - start) * 1000.0
    lanes = lanes_from_result(result, spec.h_samples, image_width=frame.shape[1], neighbours=extra)
    return {"raw_file": spec.raw_file, "lanes": lanes, "run_time": round(run_time_ms, 1),
            "image_width": int(frame.shape[1])}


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


def _root(labels: str, root: str | None) -> Path:
    return Path(root) if root else default_root(labels)


def _predict_all(specs: Sequence[FrameSpec], root: Path, config: str | None,
                 transform: Transform | None = None) -> list[dict]:
    check_frames_exist(specs, root)
    make = _pipeline_factory(config)
    return [predict_frame(spec, root, make_pipeline=make, transform=transform) for spec in specs]


def _cmd_tusimple(args: argparse.Namespace) -> int:
    root = _root(args.labels, args.root)
    records = _predict_all(read_frame_specs(args.labels, root), root, args.config)
    out = Path(args.out)
    with open(out, "w", encoding="utf-8") as fh:
        fh.writelines(json.dumps(rec, separators=(",", ":")) + "\n" for rec in records)
    print(f"wrote {len(records)} prediction lines to {out}")
    return 0


def frame_width(spec: FrameSpec, pred: dict, root: Path | None, *, override: int | None = None) -> int:
    """The width a frame is scored at: override, label source, prediction, image, else 1280."""
    for width in (override, spec.image_width, pred.get("image_width")):
        if width:
            return int(width)
    if root is not None and (root / spec.raw_file).is_file():
        img = cv2.imread(str(root / spec.raw_file), cv2.IMREAD_GRAYSCALE)
        if img is not None:
            return int(img.shape[1])
    return TUSIMPLE_WIDTH_PX


def evaluate(truth: Truth, preds: dict[str, dict], *, image_width: int | None = None,
             root: Path | None = None, points: str = "official", time_limit: bool = True) -> dict:
    """Score every labelled frame; return ``{"all": ..., "ego": ..., "frames": [...]}``.

    Each frame is scored at its width (``frame_width``; ``image_width`` overrides all).
    """
    frames, all_scores, ego_scores = [], [], []
    for spec, gt in truth:
        pred = preds[spec.raw_file]
        width = frame_width(spec, pred, root, override=image_width)
        kw = {"run_time_ms": pred["run_time"], "points": points, "time_limit": time_limit,
              "image_width": width}
        full = score_frame(pred["lanes"], gt, spec.h_samples, **kw)
        ego = score_ego(pred["lanes"], gt, spec.h_samples, **kw)
        all_scores.append(full)
        ego_scores.append(ego)
        frames.append({"raw_file": spec.raw_file, "run_time": pred["run_time"], "image_width": width,
                       "all": asdict(full), "ego": asdict(ego) if ego else None})
    return {"all": mean_scores(all_scores), "ego": mean_scores(ego_scores),
            "points": points, "time_limit": time_limit, "frames": frames}


def _fmt(v: float | None, width: int = 8) -> str:
    return f"{'n/a':>{width}s}" if v is None else f"{v:{width}.{4 if width >= 8 else 3}f}"


def format_report(report: dict, *, verbose: bool = False) -> str:
    """Return the human-readable table of an ``evaluate`` report."""
    lines = []
    if verbose:
        lines.extend(_frame_lines(report["frames"]))
        lines.append("")
    widths = sorted({f["image_width"] for f in report["frames"]})
    thresholds = ", ".join(f"{pixel_threshold_px(w):g} px at {w} wide" for w in widths)
    lines.append(f"TuSimple rule (points={report['points']}, 200 ms cap "
                 f"{'on' if report['time_limit'] else 'off'}, match distance {thresholds})")
    lines.append(f"{'':16s}{'Accuracy':>9s}{'FP':>9s}{'FN':>9s}   frames  gt/pred/matched lanes")
    for key, name in (("all", "all lanes"), ("ego", "ego boundaries")):
        s = report[key]
        capped = f"  ({s['capped']} capped)" if s["capped"] else ""
        lines.append(f"{name:16s}{_fmt(s['accuracy'])} {_fmt(s['fp'])} {_fmt(s['fn'])}   "
                     f"{s['frames']:6d}  {s['gt_lanes']}/{s['pred_lanes']}/{s['matched_lanes']}"
                     f"{capped}")
    return "\n".join(lines)


def _frame_lines(frames: Sequence[dict]) -> list[str]:
    """One line per scored frame (``evaluate``'s ``frames``) under a header."""
    lines = [f"{'frame':40s} {'acc':>6s} {'fp':>5s} {'fn':>5s}   "
             f"{'ego acc':>7s} {'fp':>5s} {'fn':>5s} {'ms':>7s}"]
    for f in frames:
        a, e = f["all"], f["ego"]
        ego = (f"{e['accuracy']:7.3f} {e['fp']:5.2f} {e['fn']:5.2f}" if e
               else f"{'-':>7s} {'-':>5s} {'-':>5s}")
        ms = "-" if f["run_time"] is None else f"{f['run_time']:.1f}"
        cap = f"  capped: {a['capped']}" if a["capped"] else ""
        lines.append(f"{f['raw_file']:40s} {a['accuracy']:6.3f} {a['fp']:5.2f} "
                     f"{a['fn']:5.2f}   {ego} {ms:>7s}{cap}")
    return lines


def evaluate_conditions(truth: Truth, root: Path, conditions: Sequence[Condition], *, config: str | None = None,
                        seed: int = 0, **score_kw) -> list[dict]:
    """Run the pipeline on every labelled frame under each condition and score it.

    Returns one ``{"name", "spec", "all", "ego", "frames"}`` per condition (``evaluate``'s
    means and per-frame scores).
    """
    specs = [spec for spec, _ in truth]
    out = []
    for cond in conditions:
        def transform(frame, path, index, cond=cond):
            return cond.apply(frame, seed=seed, key=Path(path).relative_to(root).as_posix(), index=index)

        records = _predict_all(specs, root, config, transform=transform)
        report = evaluate(truth, _by_file(records), root=root, **score_kw)
        out.append({"name": cond.name, "spec": cond.spec, "all": report["all"], "ego": report["ego"],
                    "frames": report["frames"]})
    return out


def format_conditions(rows: Sequence[dict], *, seed: int, verbose: bool = False) -> str:
    """Return the per-condition table (ego boundaries, then all lanes' accuracy); with
    ``verbose``, each condition's frames first, one line each (which frames a condition breaks)."""
    lines = []
    if verbose:
        for r in rows:
            title = r["name"] if r["name"] == r["spec"] else f"{r['name']} ({r['spec']})"
            lines.extend([title, *_frame_lines(r["frames"]), ""])
    lines += [f"TuSimple rule per image condition (seed {seed}); ego boundaries accuracy / FP / FN, all-lanes accuracy",
              f"{'condition':18s} {'perturbation':36s} {'ego acc':>8s} {'FP':>6s} {'FN':>6s} {'all acc':>8s}"]
    for r in rows:
        e, a = r["ego"], r["all"]
        lines.append(f"{r['name'][:18]:18s} {r['spec'][:36]:36s} {_fmt(e['accuracy'])} {_fmt(e['fp'], 6)} "
                     f"{_fmt(e['fn'], 6)} {_fmt(a['accuracy'])}")
    return "\n".join(lines)


def _by_file(records: Sequence[dict]) -> dict[str, dict]:
    return {r["raw_file"]: {"lanes": r["lanes"], "run_time": r["run_time"], "image_width": r.get("image_width")}
            for r in records}


def _cmd_eval(args: argparse.Namespace) -> int:
    root = _root(args.labels, args.root)
    truth = read_ground_truth(args.labels, root)
    specs = [spec for spec, _ in truth]
    score_kw = {"image_width": args.image_width, "points": args.points, "time_limit": not args.no_time_limit}
    if args.conditions is not None:
        if args.pred:
            raise ValueError("--conditions runs the pipeline: it cannot score a --pred file")
        conds = [parse_condition(s) for s in args.conditions] or list(DEFAULT_SUITE)
        rows = evaluate_conditions(truth, root, conds, config=args.config, seed=args.seed, **score_kw)
        if args.json:
            print(json.dumps(rows if args.verbose else [{k: v for k, v in r.items() if k != "frames"} for r in rows],
                             indent=2))
        else:
            print(format_conditions(rows, seed=args.seed, verbose=args.verbose))
        return 0
    preds = read_predictions(args.pred, specs) if args.pred else _by_file(_predict_all(specs, root, args.config))
    report = evaluate(truth, preds, root=root, **score_kw)
    if args.json:
        if not args.verbose:
            report = {k: v for k, v in report.items() if k != "frames"}
        print(json.dumps(report, indent=2))
    else:
        print(format_report(report, verbose=args.verbose))
    return 0


_LABELS_HELP = ("TuSimple label file (JSON lines), CULane list file (image paths), or a folder of "
                "CULane images with .lines.txt beside them")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``tusimple`` and ``eval`` commands to ``python -m lane``."""
    p = subparsers.add_parser(
        "tusimple", help="write TuSimple prediction lines for labelled frames",
        description="Run the pipeline on every labelled frame (reading only paths, rows and sizes, "
                    "never the lanes) and write one prediction line per frame: ego-left row, "
                    "ego-right row (all -2 when not found), then any neighbouring lanes.")
    p.add_argument("labels", help=_LABELS_HELP)
    p.add_argument("--root", help="folder the image paths are relative to (default: the labels' folder)")
    p.add_argument("--out", required=True, help="prediction file to write (JSON lines)")
    p.add_argument("--config", help="pipeline config JSON (default: built-in defaults)")
    p.set_defaults(func=_cmd_tusimple)

    e = subparsers.add_parser(
        "eval", help="score predictions with the TuSimple rule (all lanes and ego boundaries)",
        description="Print TuSimple accuracy, FP and FN for all labelled lanes and for the two "
                    "ego boundaries. Without --pred the pipeline is run first. With --conditions "
                    "it is run once per image condition.",
        epilog="Condition SPEC: [NAME=]KIND[:key=value,...]; kinds and defaults: "
               + "; ".join(f"{k}: " + ",".join(f"{p}={v:g}" for p, v in d.items())
                           for k, (_, d) in KINDS.items())
               + ". Sizes are fractions of the frame width. Default suite: "
               + ", ".join(c.name for c in DEFAULT_SUITE) + ".")
    e.add_argument("labels", help=_LABELS_HELP)
    e.add_argument("--root", help="folder the image paths are relative to (default: the labels' folder)")
    e.add_argument("--pred", help="prediction file from `tusimple` (default: run the pipeline)")
    e.add_argument("--config", help="pipeline config JSON when running the pipeline")
    e.add_argument("--conditions", nargs="*", metavar="SPEC",
                   help="score under image conditions (no SPEC: the default suite); see below")
    e.add_argument("--seed", type=int, default=0, help="seed of the conditions' noise (default 0)")
    e.add_argument("--points", choices=("official", "valid"), default="official",
                   help="rows a point ratio counts: all rows as the benchmark (default) or only "
                        "rows where the GT lane exists")
    e.add_argument("--no-time-limit", action="store_true",
                   help="do not score frames slower than 200 ms as 0")
    e.add_argument("--image-width", type=int, default=None,
                   help="score every frame as this wide (default: each frame's own width)")
    e.add_argument("--verbose", action="store_true",
                   help="also print one line per frame (per condition with --conditions)")
    e.add_argument("--json", action="store_true", help="print the figures as JSON")
    e.set_defaults(func=_cmd_eval)


__all__ = ["ABSENT", "FrameScore", "FrameSpec", "check_frames_exist", "earlier_frames", "ego_indices",
           "evaluate", "evaluate_conditions", "format_conditions", "format_report", "frame_width",
           "lane_angle_rad", "lanes_from_result", "line_to_row", "match_threshold_px", "point_ratio",
           "predict_frame", "read_frame_specs", "read_ground_truth", "read_predictions", "score_ego",
           "score_frame"]
