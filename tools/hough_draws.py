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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("labels")
    ap.add_argument("--root")
    ap.add_argument("--config")
    ap.add_argument("--finder", help="geometry.vp_segment_finder for this run")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--conditions", nargs="*", metavar="SPEC", help="default: the documented suite")
    ap.add_argument("--json", metavar="OUT", help="also write the per-variant rows as JSON")
    args = ap.parse_args(argv)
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
