"""Issue 12's goals measured on rendered drives (a script that prints, not a test).

Usage: .venv/bin/python bench/measure_ahead.py [--size 1280x720]

Drives (25 fps, I420 frames as from the decoder):
1. lead closing 58 -> 10 m at 8 m/s while the car slows 26 -> 20 m/s (150 frames);
2. lead receding 9 -> 60 m (car 24 m/s, lead 34 m/s), 160 frames;
3. no vehicle, 27 m/s, 150 frames;
4. a speed ramp: 20 m/s, +8 m/s over 3 s, then 28 m/s (150 frames), no vehicle;
5. bends at 90 m ahead, R 400 m right and R 500 m left, 25 m/s; a straight at 30 m/s.
Prints distance error (% of the true distance, 8-60 m), found rate, frames without a
false vehicle, speed error per frame, and the direction's lead time before each bend.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lane.config import LaneConfig  # noqa: E402
from lane.io.yuv import I420Frame  # noqa: E402
from lane.pipeline import LanePipeline  # noqa: E402
from lane.result import Direction  # noqa: E402
from tests.synthetic import SyntheticRoad, drive  # noqa: E402


def run(spec, n, **kw):
    pipe = LanePipeline(LaneConfig(), fps=25.0)
    return [(pipe.process(I420Frame.from_bgr(f)), t) for f, t in drive(spec, n, fps=25.0, **kw)]


def lead_figures(name, runs):
    view = [(r, t) for r, t in runs[5:] if t["lead_distance_m"] is not None and 8 <= t["lead_distance_m"] <= 60]
    found = [(r, t) for r, t in view if r.vehicle_ahead is not None]
    err = np.array([abs(r.vehicle_ahead.distance_m - t["lead_distance_m"]) / t["lead_distance_m"] for r, t in found])
    print(f"{name}: found {len(found)}/{len(view)} = {len(found) / max(1, len(view)):.1%} of in-view frames; "
          f"distance error median {np.median(err):.1%}, p95 {np.percentile(err, 95):.1%}, max {err.max():.1%}")


def speed_figures(name, runs):
    rel = np.array([abs(r.speed_mps - t["speed_mps"]) / t["speed_mps"] for r, t in runs if r.speed_mps is not None])
    print(f"{name}: speed on {len(rel)}/{len(runs)} frames; error median {np.median(rel):.1%}, "
          f"p95 {np.percentile(rel, 95):.1%}, max {rel.max():.1%}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="1280x720")
    w, h = (int(v) for v in ap.parse_args().size.split("x"))
    base = SyntheticRoad(width_px=w, height_px=h, seed=3)
    closing = run(base, 150, speed_mps=lambda t: 26.0 - t, lead_distance_m=lambda t: 58.0 - 8.0 * t)
    lead_figures("closing lead", closing)
    speed_figures("closing lead", closing)
    receding = run(base.with_(seed=4), 160, speed_mps=24.0, lead_distance_m=lambda t: 9.0 + 10.0 * t)
    lead_figures("receding lead", receding)
    speed_figures("receding lead", receding)
    empty = run(base.with_(seed=5), 150, speed_mps=27.0)
    print(f"no vehicle: none reported on {sum(r.vehicle_ahead is None for r, _ in empty)}/{len(empty)} frames")
    speed_figures("no vehicle", empty)
    ramp = run(base.with_(seed=6), 150, speed_mps=lambda t: 20.0 + 8.0 * min(max(t - 1.0, 0.0) / 3.0, 1.0))
    speed_figures("ramp 20->28 m/s", ramp)
    lag = [r.speed_mps / t["speed_mps"] - 1.0 for r, t in ramp if r.speed_mps is not None and 1.5 <= t["time_s"] <= 4.0]
    print(f"ramp 20->28 m/s: median error while accelerating {np.median(lag):+.1%} (the median of 9 frames lags)")
    for k in (1 / 400, -1 / 500):
        bend = run(base.with_(seed=7, bend_at_m=90.0, curvature_per_m=k), 100, speed_mps=25.0)
        first = next((t for r, t in bend if r.direction not in (Direction.STRAIGHT, Direction.UNKNOWN)), None)
        lead = None if first is None else first["bend_distance_m"] / 25.0
        print(f"bend R {1 / k:+.0f} m at 90 m: class changes {lead and round(lead, 2)} s before the bend "
              f"(to {next(r.direction.value for r, t in bend if t is first) if first else None})")
    straight = run(base.with_(seed=9), 100, speed_mps=30.0)
    flips = sum(r.direction not in (Direction.STRAIGHT, Direction.UNKNOWN) for r, _ in straight)
    print(f"straight: {flips} frames off 'straight' of {len(straight)}")


if __name__ == "__main__":
    main()
