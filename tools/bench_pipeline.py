"""Median per-frame cost of LanePipeline.process (and its parts) on a real clip.

    .venv/bin/python tools/bench_pipeline.py [VIDEO] [--frames N]

Frames are decoded first (decoding is not timed); prints median and 90th percentile ms.
A benchmark figure, never a test.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from lane.lines.detect import measure_lane
from lane.pipeline import LanePipeline

DEFAULT = Path(__file__).resolve().parent.parent.parent / "shared/data/videos/carnd_adv_project_video_shadow_segment.mp4"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("video", nargs="?", default=str(DEFAULT))
    ap.add_argument("--frames", type=int, default=160)
    args = ap.parse_args(argv)
    cap = cv2.VideoCapture(args.video)
    if not cap.isOpened():
        print(f"cannot open {args.video}", file=sys.stderr)
        return 1
    frames = []
    while len(frames) < args.frames:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    pipe = LanePipeline(fps=cap.get(cv2.CAP_PROP_FPS) or 25.0)
    total, meas = [], []
    for frame in frames:
        t0 = time.perf_counter()
        pipe.process(frame)
        total.append((time.perf_counter() - t0) * 1e3)
        prior = pipe._tracker.predicted_fits()
        t0 = time.perf_counter()
        measure_lane(frame, pipe.geometry, config=pipe.config, prior=prior, debug=True)
        meas.append((time.perf_counter() - t0) * 1e3)
    for name, xs in (("process()", total), ("measure_lane()", meas)):
        xs = np.asarray(xs[10:])   # skip the geometry warm-up frames
        size = f"{frames[0].shape[1]}x{frames[0].shape[0]}"
        print(f"{name:16s} median {np.median(xs):.2f} ms  p90 {np.percentile(xs, 90):.2f} ms  ({len(xs)} frames, {size})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
