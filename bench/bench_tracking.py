"""Benchmark LaneTracker.update (a figure, never a pass/fail test).

Run from the repository root::

    .venv/bin/python bench/bench_tracking.py

Prints the best-of-7 mean time per update for both lines measured, one line, and none
(bridging), on synthetic measurements; the pipeline budget is ~6.7 ms a frame (150 fps)
and the tracker's share is meant to stay well under 0.3 ms.
"""

from __future__ import annotations

import sys
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # a script, not an installed package: make `lane` importable

from lane.geometry.road import RoadGeometry
from lane.result import LaneMeasurement, LineMeasurement
from lane.tracking.model import line_to_px
from lane.tracking.tracker import LaneTracker


def main() -> None:
    geometry = RoadGeometry(
        image_size=(185, 600), bev_size=(185, 600), bev_from_image=np.eye(3), image_from_bev=np.eye(3),
        m_per_px=0.05, camera_x_px=92.5, vanishing_point=(92.5, 0.0), bottom_y=599.0,
    )
    kw = {"m_per_px": 0.05, "camera_x_px": 92.5, "y0_px": 599.0}
    left = LineMeasurement(line_to_px((-1.9, 0.01, 1e-3), **kw), 900, (0.0, 599.0), 0.95)
    right = LineMeasurement(line_to_px((1.8, 0.01, 1e-3), **kw), 500, (0.0, 599.0), 0.4)
    both = LaneMeasurement(left, right)
    cases = {"both lines": both, "one line": LaneMeasurement(left, None), "none (bridging)": LaneMeasurement(None, None)}
    for name, meas in cases.items():
        tracker = LaneTracker()
        for _ in range(10):
            tracker.update(both, geometry=geometry, dt_s=0.04)

        def step(tracker=tracker, meas=meas) -> None:
            tracker.update(meas, geometry=geometry, dt_s=0.04)
            if tracker.predicted_fits()[0] is None:  # keep bridging cases from ending in "lost"
                tracker.update(both, geometry=geometry, dt_s=0.04)

        n = 2000
        best = min(timeit.repeat(step, number=n, repeat=7)) / n
        print(f"{name:18s} {best * 1e3:.3f} ms per update")


if __name__ == "__main__":
    main()
