"""Vehicles reported on real footage: frames with a vehicle per lane, and PNGs to look at.

Usage: .venv/bin/python bench/vehicles_real.py OUT_DIR FILE [FILE ...] [--png 6]

FILE is a video (every frame through one pipeline, I420 as the video path has them) or a
still (the single-frame detector ``find_vehicles`` on the pipeline's geometry: a still has
no history to confirm a track with). Prints, per file, the frames with a reported vehicle
in each lane (and for stills the candidates with their cue and score), and writes up to
``--png`` annotated frames per video (spread over the frames with a vehicle) to OUT_DIR:
the box, the lane, the distance, the confidence.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lane.config import LaneConfig  # noqa: E402
from lane.io.yuv import I420Frame  # noqa: E402
from lane.pipeline import LanePipeline  # noqa: E402
from lane.vehicles import find_vehicles  # noqa: E402

COLOURS = {"ego": (0, 200, 255), "left": (255, 200, 0), "right": (255, 0, 200)}


def draw(img, items):
    """Boxes with 'lane distance confidence [cue]' on a copy of ``img``."""
    out = img.copy()
    for lane, dist, conf, box, cue in items:
        x0, y0, x1, y1 = (int(round(v)) for v in box)
        cv2.rectangle(out, (x0, y0), (x1, y1), COLOURS[lane], 2)
        cv2.putText(out, f"{lane} {dist:.1f}m {conf:.2f} {cue}", (x0, max(12, y0 - 6)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.5, COLOURS[lane], 1)
    return out


def video(path: Path, out: Path, n_png: int) -> None:
    cap = cv2.VideoCapture(str(path))
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    pipe = LanePipeline(LaneConfig(), fps=fps)
    counts = {"ego": 0, "left": 0, "right": 0}
    shots, k = [], 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        h, w = frame.shape[:2]
        frame = frame[: h - h % 2, : w - w % 2]
        res = pipe.process(I420Frame.from_bgr(frame))
        vs = ([res.vehicle_ahead] if res.vehicle_ahead else []) + list(res.vehicles_beside)
        for v in vs:
            counts[v.lane] += 1
        if vs:
            shots.append((k, frame, [(v.lane, v.distance_m, v.confidence, v.box, "") for v in vs]))
        k += 1
    print(f"{path.name}: {k} frames; with a vehicle: " + ", ".join(f"{a} {b}" for a, b in counts.items()))
    for i in np.linspace(0, len(shots) - 1, min(n_png, len(shots))).round().astype(int) if shots else []:
        idx, frame, items = shots[i]
        cv2.imwrite(str(out / f"{path.stem}_{idx:04d}.png"), draw(frame, items))


def still(path: Path, out: Path) -> None:
    frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
    h, w = frame.shape[:2]
    frame = frame[: h - h % 2, : w - w % 2]
    pipe = LanePipeline(LaneConfig())
    res = pipe.process(frame)
    fits = (res.left.bev_fit, res.right.bev_fit) if res.left and res.right else None
    found = find_vehicles(frame, pipe.geometry, fits=fits, cfg=pipe.config.vehicles)
    print(f"{path.parent.name}/{path.name}: " + ("; ".join(f"{c.lane} {c.distance_m:.1f} m {c.cue} {c.score:.2f}"
                                                          for c in found) or "none"))
    cv2.imwrite(str(out / f"{path.stem}.png"), draw(frame, [(c.lane, c.distance_m, c.score, c.box, c.cue) for c in found]))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("files", nargs="+")
    ap.add_argument("--png", type=int, default=6)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for f in args.files:
        p = Path(f)
        if p.suffix.lower() in (".mp4", ".avi", ".mov", ".mkv"):
            video(p, out, args.png)
        else:
            still(p, out)


if __name__ == "__main__":
    main()
