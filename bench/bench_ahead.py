"""Cost of issue 12's three features as ratios of the pipeline-only time (a script, not a test).

Usage: .venv/bin/python bench/bench_ahead.py CLIP [--frames 120] [--rounds 3]

Decodes the first frames into memory as I420 at 1280x720 (as the video path has them),
then times per frame, with all features off, each one alone, and all on (interleaved over
several rounds: the machine is shared, only ratios measured in one run mean something):

- ``process``: ``LanePipeline.process`` alone;
- ``+HUD``: process plus ``draw_hud`` as ``lane video`` draws it (panel words through a
  ``NumberHold``), on a scratch copy of the frame (the copy is not timed).

Then, with all three on, the median cost of each stage per frame (the stage functions are
wrapped with timers for that pass only): far field, vehicle search, vehicle tracker, speed,
HUD, and the rest of ``process`` (the lane itself). Prints median ms a frame and fps.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lane.config import LaneConfig  # noqa: E402
from lane.io.yuv import I420Frame  # noqa: E402
from lane.pipeline import LanePipeline  # noqa: E402
from lane.render.hud import draw_hud  # noqa: E402
from lane.render.text import NumberHold, hud_text  # noqa: E402


def variant(veh: bool, mot: bool, far: bool) -> LaneConfig:
    c = LaneConfig()
    return dataclasses.replace(c, vehicles=dataclasses.replace(c.vehicles, enabled=veh),
                               motion=dataclasses.replace(c.motion, enabled=mot),
                               far_field=dataclasses.replace(c.far_field, enabled=far))


def time_variant(cfg: LaneConfig, frames: list[np.ndarray], warm: int) -> tuple[float, float]:
    """Seconds a frame of (process, process + HUD) over ``frames[warm:]``."""
    pipe = LanePipeline(cfg)
    hold = NumberHold(cfg.hud.numbers_hold_s, 25.0)
    scratch = np.empty_like(frames[0])
    proc = hud = 0.0
    for i, data in enumerate(frames):
        np.copyto(scratch, data)
        image = I420Frame(scratch)
        t0 = time.perf_counter()
        res = pipe.process(image)
        t1 = time.perf_counter()
        draw_hud(image, res, cfg=cfg.hud, text=hold(hud_text(res)))
        t2 = time.perf_counter()
        if i >= warm:    # warm-up: geometry estimation is not the per-frame cost
            proc += t1 - t0
            hud += t2 - t1
    n = max(1, len(frames) - warm)
    return proc / n, (proc + hud) / n


class _Timers:
    """Wrap named callables (module attribute or class method) with per-call timers."""

    def __init__(self):
        self.calls: dict[str, list[float]] = {}
        self._undo: list[tuple[object, str, object]] = []

    def wrap(self, name: str, owner: object, attr: str) -> None:
        fn = getattr(owner, attr)
        out = self.calls.setdefault(name, [])

        def timed(*a, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*a, **kw)
            finally:
                out.append(time.perf_counter() - t0)

        self._undo.append((owner, attr, fn))
        setattr(owner, attr, timed)

    def restore(self) -> None:
        for owner, attr, fn in reversed(self._undo):
            setattr(owner, attr, fn)
        self._undo.clear()


def stage_table(frames: list[np.ndarray], warm: int) -> dict[str, float]:
    """Median ms a frame of each stage with all three features on."""
    import lane.tracking.ahead as ahead
    from lane.motion.speed import SpeedEstimator
    from lane.vehicles.track import VehicleTracker

    cfg = variant(True, True, True)
    timers = _Timers()
    timers.wrap("far field", ahead, "far_field")
    timers.wrap("vehicle search", ahead, "find_vehicles")
    timers.wrap("vehicle tracker", VehicleTracker, "update")
    timers.wrap("speed", SpeedEstimator, "update")
    pipe = LanePipeline(cfg)
    hold = NumberHold(cfg.hud.numbers_hold_s, 25.0)
    scratch = np.empty_like(frames[0])
    total, hud = [], []
    try:
        for i, data in enumerate(frames):
            np.copyto(scratch, data)
            image = I420Frame(scratch)
            if i == warm:
                for xs in timers.calls.values():
                    xs.clear()
            t0 = time.perf_counter()
            res = pipe.process(image)
            t1 = time.perf_counter()
            draw_hud(image, res, cfg=cfg.hud, text=hold(hud_text(res)))
            t2 = time.perf_counter()
            if i >= warm:
                total.append(t1 - t0)
                hud.append(t2 - t1)
    finally:
        timers.restore()
    n = len(total)
    # a stage not called on a frame costs 0 there: pad so the median is per frame
    per = {k: np.median(np.pad(np.asarray(v), (0, max(0, n - len(v))))) * 1e3 for k, v in timers.calls.items()}
    rows = dict(per)
    rows["lane (rest of process)"] = float(np.median(np.asarray(total) * 1e3)) - sum(per.values())
    rows["process"] = float(np.median(total) * 1e3)
    rows["HUD"] = float(np.median(hud) * 1e3)
    rows["process + HUD"] = float(np.median(np.asarray(total) + np.asarray(hud)) * 1e3)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("clip")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-stages", action="store_true", help="skip the per-stage table")
    args = ap.parse_args()
    cap = cv2.VideoCapture(args.clip)
    frames = []
    while len(frames) < args.frames:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(I420Frame.from_bgr(cv2.resize(f, (1280, 720))).data)
    warm = min(10, len(frames) // 2)
    variants = {"none": variant(False, False, False), "vehicles": variant(True, False, False),
                "speed": variant(False, True, False), "far field": variant(False, False, True),
                "all": variant(True, True, True)}
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in variants}
    for _ in range(args.rounds):
        for name, cfg in variants.items():
            times[name].append(time_variant(cfg, frames, warm))
    base = statistics.median(p for p, _ in times["none"])
    print(f"{len(frames) - warm} frames at 1280x720, median of {args.rounds} rounds")
    print(f"{'variant':10s} {'process':>22s}   {'process + HUD':>22s}")
    for name, ts in times.items():
        p = statistics.median(t for t, _ in ts) * 1e3
        ph = statistics.median(t for _, t in ts) * 1e3
        print(f"{name:10s} {p:6.2f} ms {1e3 / p:5.0f} fps x{p / base / 1e3:.2f}   "
              f"{ph:6.2f} ms {1e3 / ph:5.0f} fps")
    if not args.no_stages:
        print("\nper stage, all three on (median ms a frame):")
        for name, ms in stage_table(frames, warm).items():
            print(f"  {name:24s} {ms:6.2f}")


if __name__ == "__main__":
    main()
