"""The shared labelled frames under changes a viewer would not notice, and under image
conditions real cameras produce (issue 10). Floors are what the default config reaches
today; the issue's goals are higher (see the notes in each test)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lane.evaluate import _predict_all, evaluate, evaluate_conditions
from lane.evaluation.conditions import parse_condition
from lane.evaluation.labels import read_ground_truth

pytestmark = pytest.mark.slow

INVISIBLE = [("jpeg:quality=95", 0), ("jpeg:quality=80", 0), ("noise:sigma=2", 0), ("shift:dx=1", 1)]
SAME_PX = 5.0


def _ego_rows(labels: Path, root: Path, cond: str | None) -> dict[str, list[list[int]]]:
    specs = [s for s, _ in read_ground_truth(labels, root)]
    transform = None
    if cond is not None:
        c = parse_condition(cond)

        def transform(frame, path, index):
            return c.apply(frame, seed=0, key=Path(path).relative_to(root).as_posix(), index=index)
    return {r["raw_file"]: r["lanes"][:2] for r in _predict_all(specs, root, None, transform=transform)}


def _same(a: list[int], b: list[int], dx: float) -> bool:
    """Both absent, or both present on (nearly) the same rows within SAME_PX after the shift."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    pa, pb = a >= 0, b >= 0
    if not pa.any() and not pb.any():
        return True
    both = pa & pb
    if not pa.any() or not pb.any() or both.sum() < 0.8 * max(pa.sum(), pb.sum()):
        return False
    return float(np.abs(b[both] - dx - a[both]).max()) <= SAME_PX


@pytest.mark.parametrize("subset", ["tusimple", "culane"])
def test_imperceptible_changes_keep_the_lanes(shared_data: Path, subset: str):
    root = shared_data / subset
    labels = root / "labels.json" if subset == "tusimple" else root
    base = _ego_rows(labels, root, None)
    same = total = 0
    for cond, dx in INVISIBLE:
        got = _ego_rows(labels, root, cond)
        for name, rows in base.items():
            for side in (0, 1):
                total += 1
                same += _same(rows[side], got[name][side], dx)
    # Goal (issue 10 item 2): every lane the same within 5 px. Reached: TuSimple 69/80, CULane
    # 25/40 (was 61/80, 24/40; 66/80 before the horizon search started at the segment VP's row
    # and a re-aim had to keep a lane: 14900 shifted 1 px, 120 at JPEG 95). With the view fixed,
    # 74/80 and 33/40 stayed: the rest is the lines themselves (sparse Botts' dots, night) and
    # views chosen apart (segment VP found or not).
    # CULane was 33/40 while 04800 was lost under every change (lost counts as the same); found
    # with a prior-scale start (tracking.single_prior_scale) its segment VP moves ~11 px.
    # CULane 22/40 since the night margins and the VP above a deep hood (CULane clean 0.87 -> 0.90,
    # FP/FN 0.20 -> 0.10): that vote finds a VP on 01950 and 02250 clean but not under JPEG 80 or
    # noise 2, where the lines' horizon search places them instead (was 25/40).
    # 2026-12-22: TuSimple 68/80, CULane 24/40 after the JPEG deblocking and the darkest-channel
    # view (each moves a frame's segments: the VP's probabilistic Hough draws a different set of
    # segments when a few % of its edge pixels change, docs/robustness.md).
    # 2026-12-22 (st16): TuSimple 71/80 (CULane 24/40 with cu16's rescale confirmation, summed capped
    # differences 256 -> 233 and 388 -> 385) since a fresh start re-aims at its pair's VP at any shift (a 5 px minimum was a
    # knife edge: 8260) and a still's lines go on along their tangent beyond their farthest
    # measured row (the parabola's slope at the view's far edge moved 8260's and 1755's far ends).
    floor = {"tusimple": 0.88, "culane": 0.55}[subset]
    assert same / total >= floor, f"{same}/{total} lanes the same"


def test_conditions_that_hold_on_tusimple(shared_data: Path):
    root = shared_data / "tusimple"
    truth = read_ground_truth(root / "labels.json", root)
    conds = [parse_condition(s) for s in ("darker=exposure:stops=-1.5", "heavy JPEG=jpeg:quality=20",
                                          "JPEG 95=jpeg:quality=95", "haze=haze:amount=0.45,airlight=0.85",
                                          # strengths and kinds outside the default suite
                                          "fog=haze:amount=0.45,airlight=0.6",
                                          "cool cast=cast:r=0.85,g=1,b=1.2", "jpeg:quality=40",
                                          "lowres:scale=0.5", "blur:sigma=0.0015",
                                          # 0.887 before the weak joint test on frames blurred
                                          # across their lines (14900 0.37 -> 0.77): 0.928
                                          "blur=blur:sigma=0.0025",
                                          # 0.86 before a width its own view does not confirm was
                                          # refused as the scale (14900: 1706 px, then 2697)
                                          "colour cast=cast:r=1.15,g=1,b=0.75", "cast:r=1.25,g=1,b=0.65",
                                          # 0.84 before a fresh pair that is no lane let the lines
                                          # choose the horizon (14900: a 1.9 m pair kept its view)
                                          "low-res upscaled=lowres:scale=0.35",
                                          # 0.86 / 0.81 before noisy dot strips were averaged along
                                          # rows (8260) and a re-aim to a pair that is no lane was
                                          # refused (14900); now 0.91 / 0.96 (8260: a wrong horizon)
                                          "sensor noise=noise", "noise:sigma=6,shot=0.5")]
    rows = evaluate_conditions(truth, root, conds, seed=0, time_limit=False)
    for r in rows:
        # goal >= 0.90 on every condition; these reach it (0.95-0.96; haze 0.66 before the dots
        # and joints counted contrast from the black level haze lifts). Not yet: haze 0.3 0.89,
        # haze 0.6 0.86, noise sd 20 0.76, blur 0.004 0.71, motion
        # blur 0.86 (0.76 before the streak was taken out, tests/test_desmear.py), over-exposure +2 0.51:
        # see the closing note of issue 10
        assert r["ego"]["accuracy"] >= 0.90, r


def test_over_exposed_tusimple_frames(shared_data: Path):
    """+1.5 stops clips the sunlit concrete (up to 15 % of the road rows): 0.82 (FP/FN 0.30)
    before the lane stages saw such a frame's least-clipped channel (``least_clipped_frame``),
    0.90 (0.25) since (30360: the left line had gone out along a clipped strip's edge)."""
    root = shared_data / "tusimple"
    truth = read_ground_truth(root / "labels.json", root)
    rows = evaluate_conditions(truth, root, [parse_condition("over-exposed=exposure:stops=1.5")], seed=0,
                               time_limit=False)
    assert rows[0]["ego"]["accuracy"] >= 0.88, rows[0]


def test_culane_night_frames(shared_data: Path):
    root = shared_data / "culane"
    truth = read_ground_truth(root)
    preds = {r["raw_file"]: r for r in _predict_all([s for s, _ in truth], root, None)}
    ego = evaluate(truth, preds, root=root, time_limit=False)["ego"]
    # goal: accuracy >= 0.85, FP and FN <= 0.15; reached 0.90 / 0.10 / 0.10 on the 5 shared frames
    # (issue 10: the glossy hood of 04800 found, its lone line started on a prior scale; rows
    # beyond the drawn far end continued; 00810's faint right line found with the night margin
    # and the VP above its deep hood). 00810's left line is still wrong (no paint where labelled).
    assert ego["accuracy"] >= 0.85, ego
    assert ego["fp"] <= 0.15 and ego["fn"] <= 0.15, ego
