"""How much of the suite is the segment finder's draw: the evaluation with the VP's segments
found on the edge image flipped / transposed / rotated, mapped back.

    .venv/bin/python tools/hough_draws.py LABELS [--variants identity,lr,ud,t,r180] [--finder NAME]
                                          [--config FILE] [--conditions SPEC ...] [--json OUT]

Runs ``lane eval LABELS --conditions --no-time-limit`` in-process (``lane.evaluate.
evaluate_conditions``) once per variant with ``lane.geometry.horizon.line_segments`` (the edge
image -> segments step of the VP vote) wrapped: the finder sees the edge image flipped
left-right (``lr``), up-down (``ud``), transposed (``t``) or rotated 180 degrees (``r180``), and
its segments are mapped back to the original coordinates (the gray image it is handed for
gradient directions is transformed alike). The edges are the same pixels:
only the order a finder visits them in changes (OpenCV's probabilistic Hough draws its
visiting order from a fixed-seed RNG over the raster-ordered point list). ``identity``
calls the finder on the same array and must reproduce the plain evaluation exactly.

Prints per condition row the ego accuracy per variant, their mean and spread (max - min),
then the sums. ``--finder`` sets ``geometry.vp_segment_finder`` (over ``--config``).

    .venv/bin/python tools/hough_draws.py --frames VIDEO_OR_IMAGE ... [--step N] [--finder NAME]

instead measures the VP alone (``_estimate_auto``, no earlier frames) on every N-th frame of
unlabelled videos (or on stills), per variant: how many frames give one, its median / 90th
percentile distance from the video's median VP (a fixed camera: the spread is the error
plus the road's own curves), the jitter between neighbouring samples, and how far it moves,
or how often it appears / vanishes, under a JPEG 95 re-save and sensor noise sd 2 (changes
no one sees). Distances in thousandths of the frame width.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from lane.evaluate import default_root, evaluate_conditions
from lane.evaluation.conditions import DEFAULT_SUITE, parse_condition
from lane.evaluation.labels import read_ground_truth
from lane.geometry import horizon

VARIANTS = ("identity", "lr", "ud", "t", "r180")


def transformed(edges: np.ndarray, variant: str) -> np.ndarray:
    """The edge image as the finder sees it under ``variant`` (a contiguous copy)."""
    if variant == "identity":
        return edges
    if variant == "lr":
        return cv2.flip(edges, 1)
    if variant == "ud":
        return cv2.flip(edges, 0)
    if variant == "r180":
        return cv2.flip(edges, -1)
    if variant == "t":
        return np.ascontiguousarray(edges.T)
    raise ValueError(f"unknown variant {variant!r}")


def mapped_back(seg: np.ndarray, shape: tuple[int, int], variant: str) -> np.ndarray:
    """Segments (N, 4) [x0, y0, x1, y1] found on ``transformed(edges, variant)`` in the
    coordinates of the original ``shape`` (h, w) edge image."""
    h, w = shape
    out = np.array(seg, dtype=np.float64).reshape(-1, 4)
    x, y = out[:, [0, 2]].copy(), out[:, [1, 3]].copy()
    if variant in ("lr", "r180"):
        x = (w - 1) - x
    if variant in ("ud", "r180"):
        y = (h - 1) - y
    if variant == "t":
        x, y = y, x
    out[:, [0, 2]], out[:, [1, 3]] = x, y
    return out


def wrapped_finder(finder, variant: str):
    """``finder`` (``horizon.line_segments``) run on the ``variant`` view of its edges."""
    def run(edges, *args, **kwargs):
        if variant == "identity":
            return finder(edges, *args, **kwargs)
        if kwargs.get("gray") is not None:   # the image the edges were found on (gradient directions)
            kwargs["gray"] = transformed(kwargs["gray"], variant)
        return mapped_back(finder(transformed(edges, variant), *args, **kwargs), edges.shape, variant)
    return run


def run_variant(truth, root: Path, conds, config: str | None, variant: str) -> list[float]:
    """Ego accuracy per condition with the finder under ``variant``."""
    original = horizon.line_segments
    horizon.line_segments = wrapped_finder(original, variant)
    try:
        rows = evaluate_conditions(truth, root, conds, config=config, seed=0, time_limit=False)
    finally:
        horizon.line_segments = original
    return [float(r["ego"]["accuracy"]) for r in rows]


def config_with_finder(config: str | None, finder: str | None) -> str | None:
    """A config file path with ``geometry.vp_segment_finder`` set (a temporary file), or ``config``."""
    if finder is None:
        return config
    data = json.loads(Path(config).read_text(encoding="utf-8")) if config else {}
    data.setdefault("geometry", {})["vp_segment_finder"] = finder
    fh = tempfile.NamedTemporaryFile("w", suffix=".json", delete=False, encoding="utf-8")
    json.dump(data, fh)
    fh.close()
    return fh.name


def frame_sets(paths: list[str], step: int):
    """(name, frames) per video (every ``step``-th frame) or one set of all the stills given."""
    stills = []
    for p in paths:
        cap = cv2.VideoCapture(p)
        frames, k = [], 0
        while cap.isOpened():
            ok, frame = cap.read()
            if not ok:
                break
            if k % step == 0:
                frames.append(frame)
            k += 1
        cap.release()
        if len(frames) > 1:
            yield Path(p).name, frames
        elif frames or cv2.imread(p) is not None:
            stills.append(frames[0] if frames else cv2.imread(p))
    if stills:
        yield "stills", stills


def vp_frames(sets, cfg, variant: str) -> dict:
    """Summary of the VP (work-independent: thousandths of the width) per frame under ``variant``."""
    from lane.geometry.horizon import _estimate_auto

    changes = [parse_condition("jpeg:quality=95"), parse_condition("noise:sigma=2")]
    original = horizon.line_segments
    horizon.line_segments = wrapped_finder(original, variant)
    found = total = flips = pairs = 0
    dev, jitter, moved = [], [], []
    try:
        for name, frames in sets:
            vps = []
            for i, frame in enumerate(frames):
                row = []
                for im in [frame] + [c.apply(frame, seed=0, key=f"{name}/{i}") for c in changes]:
                    r = _estimate_auto(im, cfg=cfg)
                    row.append(None if r is None or r[0] is None else np.asarray(r[0]) * 1000.0 / frame.shape[1])
                vps.append(row)
            seen = [r[0] for r in vps if r[0] is not None]
            found, total = found + len(seen), total + len(vps)
            if seen:
                med = np.median(seen, axis=0)
                dev += [float(np.hypot(*(v - med))) for v in seen]
            jitter += [float(np.hypot(*(a[0] - b[0]))) for a, b in zip(vps, vps[1:])
                       if a[0] is not None and b[0] is not None]
            for r in vps:
                for alt in r[1:]:
                    pairs += 1
                    if (r[0] is None) != (alt is None):
                        flips += 1
                    elif alt is not None:
                        moved.append(float(np.hypot(*(r[0] - alt))))
    finally:
        horizon.line_segments = original

    def pct(a, q):
        return float(np.percentile(a, q)) if a else float("nan")
    return {"found": f"{found}/{total}", "dev": (pct(dev, 50), pct(dev, 90)), "jitter": (pct(jitter, 50), pct(jitter, 90)),
            "moved": (pct(moved, 50), pct(moved, 90)), "appear/vanish": f"{flips}/{pairs}"}


def main_frames(args) -> int:
    import dataclasses

    from lane.config import LaneConfig

    config = LaneConfig.from_file(args.config) if args.config else LaneConfig()
    cfg = config.geometry if args.finder is None else dataclasses.replace(config.geometry, vp_segment_finder=args.finder)
    sets = list(frame_sets(args.frames, args.step))
    print(f"{'variant':9s} {'found':>9s} {'dev med/p90':>13s} {'jitter med/p90':>15s} {'moved med/p90':>14s} {'appear/vanish':>14s}")
    for v in [v for v in args.variants.split(",") if v]:
        s = vp_frames(sets, cfg, v)
        print(f"{v:9s} {s['found']:>9s} {s['dev'][0]:6.1f} {s['dev'][1]:6.1f} {s['jitter'][0]:7.1f} {s['jitter'][1]:7.1f} "
              f"{s['moved'][0]:6.1f} {s['moved'][1]:7.1f} {s['appear/vanish']:>14s}", flush=True)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("labels", nargs="?")
    ap.add_argument("--frames", nargs="+", metavar="VIDEO", help="measure the VP alone on these videos / stills")
    ap.add_argument("--step", type=int, default=4, help="--frames: every N-th video frame (default 4)")
    ap.add_argument("--root")
    ap.add_argument("--config")
    ap.add_argument("--finder", help="geometry.vp_segment_finder for this run")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--conditions", nargs="*", metavar="SPEC", help="default: the documented suite")
    ap.add_argument("--json", metavar="OUT", help="also write the per-variant rows as JSON")
    args = ap.parse_args(argv)
    if args.frames:
        return main_frames(args)
    if not args.labels:
        ap.error("LABELS or --frames is needed")
    root = Path(args.root) if args.root else default_root(args.labels)
    truth = read_ground_truth(args.labels, root)
    conds = [parse_condition(s) for s in args.conditions] if args.conditions else list(DEFAULT_SUITE)
    config = config_with_finder(args.config, args.finder)
    variants = [v for v in args.variants.split(",") if v]
    acc = {}
    for v in variants:
        acc[v] = run_variant(truth, root, conds, config, v)
        print(f"# {v}: sum {sum(acc[v]):.4f}", file=sys.stderr, flush=True)
    table = np.array([acc[v] for v in variants])          # (variants, conditions)
    print(f"{'condition':18s} " + " ".join(f"{v:>8s}" for v in variants) + f" {'mean':>8s} {'spread':>7s}")
    for j, c in enumerate(conds):
        col = table[:, j]
        print(f"{c.name[:18]:18s} " + " ".join(f"{x:8.4f}" for x in col) + f" {col.mean():8.4f} {np.ptp(col):7.4f}")
    sums = table.sum(axis=1)
    print(f"{'sum':18s} " + " ".join(f"{x:8.4f}" for x in sums) + f" {sums.mean():8.4f} {np.ptp(sums):7.4f}")
    if args.json:
        Path(args.json).write_text(json.dumps({"conditions": [c.spec for c in conds], "names": [c.name for c in conds],
                                               "acc": acc}, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
