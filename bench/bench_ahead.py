"""Cost of issue 12's three features as ratios of the pipeline-only time (a script, not a test).

Usage: .venv/bin/python bench/bench_ahead.py CLIP [--frames 120] [--rounds 3]

Decodes the first frames into memory as I420 at 1280x720 (as the video path has them),
then times per frame, with all features off, each one alone, and all on (interleaved over
several rounds; each frame's minimum over the rounds, averaged over the frames: the
pipeline is deterministic, so the minimum drops what other processes on a shared machine
took):

- ``process``: ``LanePipeline.process`` alone;
- ``+HUD``: process plus ``draw_hud`` as ``lane video`` draws it (panel words through a
  ``NumberHold``), on a scratch copy of the frame (the copy is not timed).

Then, with all three on, the cost of each stage per frame (the stage functions are wrapped
with timers for those passes only): far field, vehicle search, vehicle tracker, speed, HUD,
and the rest of ``process`` (the lane itself). Prints ms a frame and fps.
"""

from __future__ import annotations

import argparse
import dataclasses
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


_clock = time.perf_counter     # --cpu: time.process_time (CPU seconds of this process, all its threads)


def variant(veh: bool, mot: bool, far: bool) -> LaneConfig:
    c = LaneConfig()
    return dataclasses.replace(c, vehicles=dataclasses.replace(c.vehicles, enabled=veh),
                               motion=dataclasses.replace(c.motion, enabled=mot),
                               far_field=dataclasses.replace(c.far_field, enabled=far))


def time_variant(cfg: LaneConfig, frames: list[np.ndarray], warm: int) -> tuple[np.ndarray, np.ndarray]:
    """Seconds of (process, process + HUD) for each of ``frames[warm:]``."""
    pipe = LanePipeline(cfg)
    hold = NumberHold(cfg.hud.numbers_hold_s, 25.0)
    scratch = np.empty_like(frames[0])
    proc, both = [], []
    for i, data in enumerate(frames):
        np.copyto(scratch, data)
        image = I420Frame(scratch)
        t0 = _clock()
        res = pipe.process(image)
        t1 = _clock()
        draw_hud(image, res, cfg=cfg.hud, text=hold(hud_text(res)))
        t2 = _clock()
        if i >= warm:    # warm-up: geometry estimation is not the per-frame cost
            proc.append(t1 - t0)
            both.append(t2 - t0)
    return np.asarray(proc), np.asarray(both)


class _Timers:
    """Wrap named callables (module attribute or class method) with timers: seconds per
    (stage, frame) of the frame ``self.frame`` is set to."""

    def __init__(self):
        self.frame = 0
        self.cost: dict[str, dict[int, float]] = {}
        self._undo: list[tuple[object, str, object]] = []

    def wrap(self, name: str, owner: object, attr: str) -> None:
        fn = getattr(owner, attr)
        out = self.cost.setdefault(name, {})

        def timed(*a, **kw):
            t0 = _clock()
            try:
                return fn(*a, **kw)
            finally:
                out[self.frame] = out.get(self.frame, 0.0) + _clock() - t0

        self._undo.append((owner, attr, fn))
        setattr(owner, attr, timed)

    def restore(self) -> None:
        for owner, attr, fn in reversed(self._undo):
            setattr(owner, attr, fn)
        self._undo.clear()


def _stage_round(frames: list[np.ndarray], warm: int) -> dict[str, np.ndarray]:
    """Seconds per frame of each stage (all three features on), frames ``warm:``."""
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
            timers.frame = i
            t0 = _clock()
            res = pipe.process(image)
            t1 = _clock()
            draw_hud(image, res, cfg=cfg.hud, text=hold(hud_text(res)))
            t2 = _clock()
            total.append(t1 - t0)
            hud.append(t2 - t1)
    finally:
        timers.restore()
    idx = range(warm, len(frames))
    rows = {k: np.array([v.get(i, 0.0) for i in idx]) for k, v in timers.cost.items()}
    rows["process"] = np.asarray(total[warm:])
    rows["lane (rest of process)"] = rows["process"] - sum(rows[k] for k in timers.cost)
    rows["HUD"] = np.asarray(hud[warm:])
    rows["process + HUD"] = rows["process"] + rows["HUD"]
    return rows


def stage_table(frames: list[np.ndarray], warm: int, rounds: int) -> dict[str, float]:
    """ms a frame of each stage with all three features on (per-frame minimum over rounds,
    mean over frames)."""
    runs = [_stage_round(frames, warm) for _ in range(rounds)]
    return {k: float(np.min(np.stack([r[k] for r in runs]), axis=0).mean() * 1e3) for k in runs[0]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("clip")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--no-stages", action="store_true", help="skip the per-stage table")
    ap.add_argument("--cpu", action="store_true",
                    help="CPU time of this process instead of wall time: steadier when other work shares the machine")
    args = ap.parse_args()
    global _clock
    if args.cpu:
        _clock = time.process_time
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
    times: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {k: [] for k in variants}
    for _ in range(args.rounds):
        for name, cfg in variants.items():
            times[name].append(time_variant(cfg, frames, warm))
    # The pipeline is deterministic: every round does the same work on each frame, so the
    # per-frame minimum over rounds drops what other processes took from it (a shared
    # machine); its mean over the frames counts the rare costly frames (a new HUD panel).
    def per_frame(ts, j):
        return np.min(np.stack([t[j] for t in ts]), axis=0).mean() * 1e3

    base = per_frame(times["none"], 0)
    print(f"{len(frames) - warm} frames at 1280x720; per-frame minimum over {args.rounds} rounds, mean over frames")
    print(f"{'variant':10s} {'process':>22s}   {'process + HUD':>22s}")
    for name, ts in times.items():
        p, ph = per_frame(ts, 0), per_frame(ts, 1)
        print(f"{name:10s} {p:6.2f} ms {1e3 / p:5.0f} fps x{p / base:.2f}   {ph:6.2f} ms {1e3 / ph:5.0f} fps")
    if not args.no_stages:
        print("\nper stage, all three on (ms a frame, per-frame minimum over the rounds, mean over frames):")
        for name, ms in stage_table(frames, warm, args.rounds).items():
            print(f"  {name:24s} {ms:6.2f}")


if __name__ == "__main__":
    main()
