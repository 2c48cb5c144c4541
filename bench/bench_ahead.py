"""Cost of issue 12's three features as ratios of the pipeline-only time (a script, not a test).

Usage: .venv/bin/python bench/bench_ahead.py CLIP [--frames 120]

Decodes the first frames into memory as I420 (as the video path has them), then times
``LanePipeline.process`` per frame with all features off, each one alone, and all on,
interleaved over several rounds (the machine is shared: only ratios measured in one run mean
something). Prints median ms a frame and fps per variant.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lane.config import LaneConfig  # noqa: E402
from lane.io.yuv import I420Frame  # noqa: E402
from lane.pipeline import LanePipeline  # noqa: E402


def variant(veh: bool, mot: bool, far: bool) -> LaneConfig:
    c = LaneConfig()
    return dataclasses.replace(c, vehicles=dataclasses.replace(c.vehicles, enabled=veh),
                               motion=dataclasses.replace(c.motion, enabled=mot),
                               far_field=dataclasses.replace(c.far_field, enabled=far))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("clip")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    cap = cv2.VideoCapture(args.clip)
    frames = []
    while len(frames) < args.frames:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(I420Frame.from_bgr(cv2.resize(f, (1280, 720))))
    variants = {"none": variant(False, False, False), "vehicles": variant(True, False, False),
                "speed": variant(False, True, False), "far field": variant(False, False, True),
                "all": variant(True, True, True)}
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(args.rounds):
        for name, cfg in variants.items():
            pipe = LanePipeline(cfg)
            for f in frames[:10]:
                pipe.process(f)    # warm-up: geometry estimation is not the per-frame cost
            t0 = time.perf_counter()
            for f in frames[10:]:
                pipe.process(f)
            times[name].append((time.perf_counter() - t0) / max(1, len(frames) - 10))
    base = statistics.median(times["none"])
    for name, ts in times.items():
        ms = statistics.median(ts) * 1e3
        print(f"{name:10s} {ms:6.2f} ms/frame  {1e3 / ms:6.0f} fps  x{statistics.median(ts) / base:.2f} of lane-only")


if __name__ == "__main__":
    main()
