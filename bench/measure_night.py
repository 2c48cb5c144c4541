"""Issue 12's vehicle goals at night, on rendered drives (a script that prints, not a test).

Usage: .venv/bin/python bench/measure_night.py [--size 1280x720] [--frames 150]

Night scenes (tests/nightscenes.py): a dark road lit by our own headlights (full to 18 m,
~1/Z^2 beyond), street lights coming nearer, 25 fps, I420 frames as from the decoder.
1. lead with its tail lights on, closing 58 -> 10 m at 8 m/s, an oncoming car passing;
2. the same lead receding 9 -> 60 m;
3. no vehicle: street lights, oncoming headlights, reflections of our own headlights on a
   wet road, red lights that are not a car (single, at different heights, on a gantry);
4. a lit car in the left lane at 25 m: reported "left", never as the vehicle ahead;
5. deep night (scene 0.02, headlights reaching 8 m): the lead closing 58 -> 10 m, seen
   mostly by its tail lights alone (distance from the nominal lamp spacing).
Prints found rate on in-view frames (8-60 m), distance error, frames without a false
vehicle ahead.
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
from tests.nightscenes import night_lead, night_road, oncoming, red_decoys, street_lights, wet_reflections  # noqa: E402
from tests.synthetic import drive  # noqa: E402


def run(spec, n, **kw):
    pipe = LanePipeline(LaneConfig(), fps=25.0)
    return [(pipe.process(I420Frame.from_bgr(f)), t) for f, t in drive(spec, n, fps=25.0, **kw)]


def with_oncoming(lights, start_m=90.0, closing_mps=50.0):
    """Street lights plus an oncoming car that passes (its gap closes at both speeds)."""
    return lambda t, s: tuple(lights(t, s)) + (oncoming(start_m - closing_mps * (t % 2.0)) if start_m - closing_mps * (t % 2.0) > 5 else ())


def lead_figures(name, runs):
    view = [(r, t) for r, t in runs[5:] if t["lead_distance_m"] is not None and 8 <= t["lead_distance_m"] <= 60]
    found = [(r, t) for r, t in view if r.vehicle_ahead is not None]
    err = np.array([abs(r.vehicle_ahead.distance_m - t["lead_distance_m"]) / t["lead_distance_m"] for r, t in found])
    conf = np.array([r.vehicle_ahead.confidence for r, _ in found])
    s = f"{name}: found {len(found)}/{len(view)} = {len(found) / max(1, len(view)):.1%} of in-view frames"
    if len(err):
        s += (f"; distance error median {np.median(err):.1%}, p95 {np.percentile(err, 95):.1%}, max {err.max():.1%}; "
              f"confidence median {np.median(conf):.2f}")
        far = [e for (r, t), e in zip(found, err) if t["lead_distance_m"] > 30]
        if far:
            s += f"; beyond 30 m max {max(far):.1%}"
    print(s)


def cues(runs):
    """Which cue the single-frame detector used on the lead, per frame (from the tracker's box: not kept;
    counted here by re-running the detector would double the cost, so the confidence stands for it)."""
    conf = [r.vehicle_ahead.confidence for r, _ in runs if r.vehicle_ahead is not None]
    low = sum(c < 0.5 for c in conf)
    print(f"  confidence under 0.5 (distance from the nominal lamp spacing) on {low}/{len(conf)} reported frames")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--frames", type=int, default=150)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    n = args.frames
    base = night_road(width_px=w, height_px=h, seed=3)
    lights = with_oncoming(street_lights())
    lead = night_lead()
    closing = run(base, n, speed_mps=lambda t: 26.0 - t, lead_distance_m=lambda t: 58.0 - 8.0 * t, lead=lead,
                  lamps=lights)
    lead_figures("night closing lead", closing)
    receding = run(base.with_(seed=4), n, speed_mps=24.0, lead_distance_m=lambda t: 9.0 + 10.0 * t / (n / 150.0),
                   lead=lead, lamps=lights)
    lead_figures("night receding lead", receding)
    deep = run(base.with_(seed=7, scene_gain=0.02, headlight_reach_m=8.0), n, speed_mps=lambda t: 26.0 - t,
               lead_distance_m=lambda t: 58.0 - 8.0 * t, lead=lead, lamps=lights)
    lead_figures("deep night (headlights reach 8 m) closing lead", deep)
    cues(deep)
    decoys = red_decoys() + wet_reflections()
    empty = run(base.with_(seed=5, lamps=decoys), n, speed_mps=27.0, lamps=lights)
    print(f"night, no vehicle: none reported ahead on {sum(r.vehicle_ahead is None for r, _ in empty)}/{len(empty)} "
          f"frames, none beside on {sum(not r.vehicles_beside for r, _ in empty)}/{len(empty)}")
    side = run(base.with_(seed=6, vehicles=(night_lead(distance_m=25.0, lane=-1),)), 60, speed_mps=25.0, lamps=lights)
    print(f"night, lit car in the left lane at 25 m: ahead on {sum(r.vehicle_ahead is not None for r, _ in side)}/60, "
          f"left on {sum(any(v.lane == 'left' for v in r.vehicles_beside) for r, _ in side)}/60")


if __name__ == "__main__":
    main()
