"""Which lanes move under changes no one sees, and which stage of the view moved with them.

    .venv/bin/python tools/stability.py LABELS [--more] [--config FILE]

Runs the labelled frames clean and under each change of ``tests/test_robustness.py``
(JPEG 95 and 80, noise sd 2, a 1 px shift; ``--more`` adds JPEG 90 / 70, noise sd 1 / 3
and 2 / 3 px shifts, a larger sample of the same class) and prints, per frame, change
and side, the largest difference of the ego lane (px, after the shift) and where along
the rows it is, with the final view's differences: vanishing point (x, y), hood row,
scale (lane width at the bottom row) and the view's source. A lane is "same" within
5 px on (nearly) the same rows, as in the test. The last line is the count and the sum
of the differences capped at 30 px (a smoother measure than the count).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from lane.config import LaneConfig
from lane.evaluate import default_root, predict_frame
from lane.evaluation.conditions import parse_condition
from lane.evaluation.labels import read_ground_truth
from lane.pipeline import LanePipeline

CHANGES = [("jpeg:quality=95", 0), ("jpeg:quality=80", 0), ("noise:sigma=2", 0), ("shift:dx=1", 1)]
MORE = [("jpeg:quality=90", 0), ("jpeg:quality=70", 0), ("noise:sigma=1", 0), ("noise:sigma=3", 0),
        ("shift:dx=2", 2), ("shift:dx=3", 3)]
SAME_PX = 5.0
CAP_PX = 30.0


def run(specs, root: Path, config: LaneConfig, cond: str | None) -> dict:
    """Ego lanes and the final view of every frame: ``{raw_file: (lanes, geometry)}``."""
    transform = None
    if cond is not None:
        c = parse_condition(cond)

        def transform(frame, path, index):
            return c.apply(frame, seed=0, key=Path(path).relative_to(root).as_posix(), index=index)
    out = {}
    for spec in specs:
        pipes = []

        def make():
            pipes.append(LanePipeline(config))
            return pipes[-1]
        rec = predict_frame(spec, root, make_pipeline=make, transform=transform)
        out[spec.raw_file] = (rec["lanes"][:2], pipes[-1].geometry)
    return out


def lane_difference(a, b, dx: float) -> tuple[float, str]:
    """(largest difference in px, where) of one lane; inf when present in one run only or
    on too few common rows (the test's rule)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    pa, pb = a >= 0, b >= 0
    if not pa.any() and not pb.any():
        return 0.0, "both absent"
    both = pa & pb
    if not pa.any() or not pb.any() or both.sum() < 0.8 * max(pa.sum(), pb.sum()):
        return np.inf, f"rows {int(pa.sum())} vs {int(pb.sum())}"
    d = np.abs(b - dx - a)
    rows = np.nonzero(both)[0]
    k = int(np.argmax(np.where(both, d, -1.0)))
    where = (k - rows[0]) / max(rows[-1] - rows[0], 1)   # 0 far end, 1 near end
    return float(d[k]), f"at {where:.2f} of far..near"


def view_difference(g0, g1, dx: float) -> str:
    """The final views' differences: VP, hood row, scale ratio, sources."""
    if g0 is None or g1 is None:
        return "no view"
    (x0, y0), (x1, y1) = g0.vanishing_point, g1.vanishing_point
    scale = g1.lane_width_px / g0.lane_width_px if g0.lane_width_px else float("nan")
    src = g0.source if g0.source == g1.source else f"{g0.source}->{g1.source}"
    return (f"VP {x1 - dx - x0:+6.1f},{y1 - y0:+6.1f}  hood {g1.bottom_y - g0.bottom_y:+5.1f}  "
            f"scale x{scale:.3f}  {src}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("labels")
    ap.add_argument("--root")
    ap.add_argument("--config")
    ap.add_argument("--more", action="store_true", help="add more changes of the same class")
    args = ap.parse_args(argv)
    root = Path(args.root) if args.root else default_root(args.labels)
    config = LaneConfig.from_file(args.config) if args.config else LaneConfig()
    specs = [s for s, _ in read_ground_truth(Path(args.labels), root)]
    changes = CHANGES + (MORE if args.more else [])
    base = run(specs, root, config, None)
    same = total = 0
    capped = 0.0
    for cond, dx in changes:
        got = run(specs, root, config, cond)
        for name, (lanes, geo) in base.items():
            for side in (0, 1):
                d, where = lane_difference(lanes[side], got[name][0][side], dx)
                total += 1
                same += d <= SAME_PX
                capped += min(d, CAP_PX)
                if d > SAME_PX:
                    print(f"{name:45s} {cond:16s} {'LR'[side]} {d:6.1f} px {where:22s} "
                          f"{view_difference(geo, got[name][1], dx)}")
    print(f"same {same}/{total}, differences capped at {CAP_PX:.0f} px summed {capped:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
