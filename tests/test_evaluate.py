"""TuSimple writer and scorer: hand-made labels with known answers, the writer end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np
import pytest

import lane.pipeline
from lane.__main__ import main
from lane.evaluate import (
    FrameSpec,
    earlier_frames,
    ego_indices,
    lane_angle_rad,
    lanes_from_result,
    match_threshold_px,
    point_ratio,
    predict_frame,
    read_frame_specs,
    score_ego,
    score_frame,
)
from lane.result import FrameResult, Line
from tests.synthetic import SyntheticRoad, draw_road

PLACEHOLDER = (lane.pipeline.__doc__ or "").startswith("PLACEHOLDER")

H_SAMPLES = [float(y) for y in range(240, 720, 10)]     # 48 rows, as TuSimple
N = len(H_SAMPLES)
YS = np.array(H_SAMPLES)


def straight(x_bottom: float, slope: float = 0.0, rows: slice = slice(None)) -> list[float]:
    """A GT/pred lane ``x = x_bottom + slope * (y - 710)``; -2 outside ``rows``."""
    xs = np.full(N, -2.0)
    xs[rows] = x_bottom + slope * (YS[rows] - 710.0)
    return xs.tolist()


def shifted(lane_xs: list[float], dx: float) -> list[float]:
    return [x + dx if x >= 0 else x for x in lane_xs]


# Two ego lanes and one far neighbour on each side, leaning towards a vanishing point
# above the image centre; all valid (x >= 0) on every row, for clean ratios.
LEFT, RIGHT = straight(400, -0.3), straight(900, 0.3)
FAR_LEFT, FAR_RIGHT = straight(60, -0.9), straight(1240, 0.9)


# --- the benchmark rule ---------------------------------------------------------------


def test_perfect_prediction_scores_one():
    gt = [LEFT, RIGHT, FAR_LEFT]
    s = score_frame(gt, gt, H_SAMPLES)
    assert (s.accuracy, s.fp, s.fn) == (1.0, 0.0, 0.0)


def test_one_lane_shifted_30px_is_a_false_positive_and_a_false_negative():
    # slope 0.3 px/row -> threshold 20/cos(atan 0.3) = 20.88 px < 30 px: no row matches
    s = score_frame([LEFT, shifted(RIGHT, 30)], [LEFT, RIGHT], H_SAMPLES)
    assert s.accuracy == pytest.approx(0.5)
    assert (s.fp, s.fn, s.n_matched) == (0.5, 0.5, 1)


def test_threshold_grows_with_lane_angle():
    diagonal = straight(700, 1.0)                       # 45 degrees from vertical
    assert lane_angle_rad(diagonal, H_SAMPLES) == pytest.approx(math.pi / 4, abs=1e-9)
    assert match_threshold_px(diagonal, H_SAMPLES) == pytest.approx(20 * math.sqrt(2))
    # 25 px off: inside 28.3 px for the diagonal lane, outside 20 px for a vertical one
    assert score_frame([shifted(diagonal, 25)], [diagonal], H_SAMPLES).fn == 0.0
    vertical = straight(700)
    assert score_frame([shifted(vertical, 25)], [vertical], H_SAMPLES).fn == 1.0
    assert score_frame([shifted(vertical, 19)], [vertical], H_SAMPLES).fn == 0.0


def test_official_points_count_rows_where_gt_is_absent():
    gt = straight(600, rows=slice(10, None))            # labelled on the lowest 38 of 48 rows
    pred = straight(600)                                # also drawn above the label's top
    assert point_ratio(pred, gt, 20.0) == pytest.approx(38 / 48)
    assert point_ratio(pred, gt, 20.0, points="valid") == 1.0
    assert point_ratio(gt, gt, 20.0) == 1.0             # both-absent rows match
    # 38/48 = 0.79 < 0.85: not matched under the benchmark's rule, matched on valid points
    assert score_frame([pred], [gt], H_SAMPLES).fn == 1.0
    assert score_frame([pred], [gt], H_SAMPLES, points="valid").fn == 0.0


def test_missing_lanes():
    half = score_frame([LEFT], [LEFT, RIGHT], H_SAMPLES)
    assert (half.accuracy, half.fp, half.fn) == (0.5, 0.0, 0.5)
    none = score_frame([], [LEFT, RIGHT], H_SAMPLES)
    assert (none.accuracy, none.fp, none.fn) == (0.0, 0.0, 1.0)


def test_all_absent_rows_are_not_lanes():
    # the writer emits an all -2 row for a boundary it did not find: not a false positive
    s = score_frame([LEFT, [-2.0] * N], [LEFT, [-2.0] * N], H_SAMPLES)
    assert (s.accuracy, s.fp, s.fn, s.n_gt, s.n_pred) == (1.0, 0.0, 0.0, 1, 1)


def test_more_than_four_gt_lanes_forgive_the_worst():
    gts = [straight(x) for x in (100, 350, 600, 850, 1100)]
    s = score_frame(gts[:4], gts, H_SAMPLES)
    assert (s.accuracy, s.fp, s.fn) == (1.0, 0.0, 0.0)


def test_cap_rules():
    slow = score_frame([LEFT], [LEFT], H_SAMPLES, run_time_ms=250.0)
    assert (slow.accuracy, slow.fp, slow.fn, slow.capped) == (0.0, 0.0, 1.0, "run_time")
    assert score_frame([LEFT], [LEFT], H_SAMPLES, run_time_ms=250.0, time_limit=False).accuracy == 1.0
    many = score_frame([straight(x) for x in (100, 300, 500, 700)], [LEFT], H_SAMPLES)
    assert many.capped == "too_many_lanes" and many.fn == 1.0


def test_ego_selection_picks_nearest_left_and_right_of_centre():
    gts = [FAR_RIGHT, LEFT, FAR_LEFT, RIGHT]            # label order does not matter
    assert ego_indices(gts, H_SAMPLES, image_width=1280) == (1, 3)
    # centre moves with the frame width: at 1000 px wide the centre is 500 -> 400 left, 900 right
    assert ego_indices(gts, H_SAMPLES, image_width=1000) == (1, 3)
    # at 2000 px wide the centre is 1000: 900 is now the nearest left, 1240 the nearest right
    assert ego_indices(gts, H_SAMPLES, image_width=2000) == (3, 0)
    assert ego_indices([LEFT], H_SAMPLES) == (0, None)
    assert ego_indices([], H_SAMPLES) == (None, None)


def test_ego_selection_extrapolates_lanes_that_end_high():
    # labelled only on the top 7 rows, at x 630..570: closest to the centre if taken as is,
    # but its line reaches x = 160 at the bottom row, beyond the real ego-left lane (271)
    high = straight(160, -1.0, rows=slice(0, 7))
    ego_left = straight(271, -0.7)
    assert ego_indices([high, ego_left, RIGHT], H_SAMPLES) == (1, 2)


def test_ego_score_is_side_by_side():
    gts = [FAR_LEFT, LEFT, RIGHT, FAR_RIGHT]
    good = score_ego([LEFT, RIGHT, FAR_LEFT], gts, H_SAMPLES)
    assert (good.accuracy, good.fp, good.fn) == (1.0, 0.0, 0.0)
    swapped = score_ego([RIGHT, LEFT], gts, H_SAMPLES)   # ego-left row holds the right line
    assert (swapped.accuracy, swapped.fp, swapped.fn) == (0.0, 1.0, 1.0)
    assert score_frame([RIGHT, LEFT], gts, H_SAMPLES).n_matched == 2   # all-lanes rule is order-free
    one = score_ego([LEFT, [-2.0] * N], gts, H_SAMPLES)
    assert (one.accuracy, one.fp, one.fn) == (0.5, 0.0, 0.5)
    wrong_side = score_ego([LEFT, RIGHT], [LEFT], H_SAMPLES)  # right row with no GT right lane
    assert (wrong_side.accuracy, wrong_side.fp, wrong_side.fn) == (1.0, 0.5, 0.0)
    assert score_ego([LEFT, RIGHT], [], H_SAMPLES) is None


# --- the eval command on hand-made files --------------------------------------------------


def write_lines(path: Path, records: list[dict]) -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    return path


@pytest.fixture
def labelled(tmp_path: Path) -> tuple[Path, Path]:
    """A 2-frame label file (2 ego lanes + a far left lane each) and a prediction file.

    Frame a: perfect. Frame b: the right lane 30 px off, the far lane not predicted.
    Known answer: all lanes acc (1 + 1/3)/2, FP (0 + 1/2)/2, FN (0 + 2/3)/2;
    ego acc (1 + 1/2)/2, FP (0 + 1/2)/2, FN (0 + 1/2)/2.
    """
    gt = [LEFT, RIGHT, FAR_LEFT]
    labels = write_lines(tmp_path / "labels.json", [
        {"raw_file": "clips/a/20.jpg", "lanes": gt, "h_samples": H_SAMPLES},
        {"raw_file": "clips/b/20.jpg", "lanes": gt, "h_samples": H_SAMPLES},
    ])
    pred = write_lines(tmp_path / "pred.jsonl", [
        {"raw_file": "clips/b/20.jpg", "lanes": [LEFT, shifted(RIGHT, 30)], "run_time": 12},
        {"raw_file": "clips/a/20.jpg", "lanes": gt, "run_time": 12},
    ])
    return labels, pred


def run_cli(args: list[str], capsys) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_eval_command_known_answer(labelled, tmp_path, capsys):
    labels, pred = labelled
    code, out, _ = run_cli(["eval", labels, "--root", tmp_path, "--pred", pred, "--json"], capsys)
    assert code == 0
    report = json.loads(out)
    assert report["all"]["accuracy"] == pytest.approx((1 + 1 / 3) / 2)
    assert report["all"]["fp"] == pytest.approx(0.25)
    assert report["all"]["fn"] == pytest.approx((2 / 3) / 2)
    assert report["ego"]["accuracy"] == pytest.approx(0.75)
    assert report["ego"]["fp"] == pytest.approx(0.25)
    assert report["ego"]["fn"] == pytest.approx(0.25)
    assert report["all"]["frames"] == report["ego"]["frames"] == 2


def test_eval_command_table_and_verbose(labelled, tmp_path, capsys):
    labels, pred = labelled
    code, out, _ = run_cli(["eval", labels, "--root", tmp_path, "--pred", pred, "--verbose"], capsys)
    assert code == 0
    assert "clips/b/20.jpg" in out
    assert "all lanes" in out and "ego boundaries" in out
    assert "  0.7500 " in out                           # ego accuracy in the table


B_OK = {"raw_file": "clips/b/20.jpg", "lanes": [], "run_time": 1}


@pytest.mark.parametrize(("records", "message"), [
    ([{"raw_file": "clips/a/20.jpg", "lanes": [[1, 2]], "run_time": 1}, B_OK], "a lane has 2 values"),
    ([B_OK], "1 labelled frame(s) missing, e.g. clips/a/20.jpg"),
    ([{"raw_file": "clips/a/20.jpg", "lanes": "x", "run_time": 1}, B_OK], "`lanes` must be a list"),
    ([B_OK, B_OK], "clips/b/20.jpg predicted twice"),
    ([{"raw_file": "clips/a/20.jpg", "lanes": [], "run_time": "fast"}, B_OK], "`run_time` must be"),
])
def test_eval_rejects_bad_prediction_files(labelled, tmp_path, capsys, records, message):
    labels, _ = labelled
    pred = write_lines(tmp_path / "bad.jsonl", records)
    code, _, err = run_cli(["eval", labels, "--root", tmp_path, "--pred", pred], capsys)
    assert code == 1
    assert message in err and err.count("\n") == 1


# --- the tusimple writer --------------------------------------------------------------


class RecordingPipeline:
    """Stands in for LanePipeline: records what it was fed, reports fixed lines."""

    made: ClassVar[list[RecordingPipeline]] = []

    def __init__(self, left: Line | None, right: Line | None):
        self.left, self.right, self.fed = left, right, []
        self.geometry, self.config = None, None     # no view: no neighbouring lines looked for
        RecordingPipeline.made.append(self)

    def reset(self) -> None:
        self.fed.clear()

    def process(self, frame: np.ndarray) -> FrameResult:
        self.fed.append(round(float(frame.mean()) / 10))   # frames are k*10 grey
        return FrameResult(frame_index=len(self.fed) - 1, left=self.left, right=self.right)


def vertical_line(x: float, y_top: float, y_bottom: float) -> Line:
    pts = np.array([[x, y_bottom], [x, y_top]], dtype=np.float32)
    return Line(bev_fit=(0.0, 0.0, x), image_xy=pts)


def test_earlier_frames_are_numeric_order(tmp_path: Path):
    for k in (1, 2, 3, 10, 11, 12):
        (tmp_path / f"{k}.jpg").write_bytes(b"")
    assert [p.name for p in earlier_frames(tmp_path / "12.jpg")] == \
        ["1.jpg", "2.jpg", "3.jpg", "10.jpg", "11.jpg"]
    assert earlier_frames(tmp_path / "1.jpg") == []
    assert earlier_frames(tmp_path / "frame.jpg") == []


def test_writer_feeds_the_clip_in_order_with_a_fresh_pipeline(tmp_path: Path):
    clip = tmp_path / "clips" / "c"
    clip.mkdir(parents=True)
    for k in (1, 2, 3, 10, 11):      # 11 is labelled; 4..9 absent on purpose
        cv2.imwrite(str(clip / f"{k}.png"), np.full((48, 64, 3), k * 10, np.uint8))
    RecordingPipeline.made.clear()
    left, right = vertical_line(10.0, 20.0, 40.0), None
    rows = [10.0, 20.0, 30.0, 40.0, 47.0]
    spec = FrameSpec("clips/c/11.png", tuple(rows))
    rec = predict_frame(spec, tmp_path, make_pipeline=lambda: RecordingPipeline(left, right))
    assert [p.fed for p in RecordingPipeline.made] == [[1, 2, 3, 10, 11]]
    assert rec["raw_file"] == "clips/c/11.png"
    assert rec["lanes"] == [[-2, 10, 10, 10, -2], [-2] * 5]    # ego-left first, right absent
    assert rec["run_time"] >= 0
    predict_frame(spec, tmp_path, make_pipeline=lambda: RecordingPipeline(left, right))
    assert len(RecordingPipeline.made) == 2                     # one pipeline per clip


def test_rows_are_ego_left_then_right_and_off_image_is_absent():
    rows = [100.0, 200.0, 300.0]
    res = FrameResult(frame_index=0, left=vertical_line(-5.0, 0, 400),
                      right=vertical_line(300.4, 0, 400))
    assert lanes_from_result(res, rows, image_width=320) == [[-2, -2, -2], [300, 300, 300]]
    swapped = FrameResult(frame_index=0, right=vertical_line(50.0, 0, 400))
    assert lanes_from_result(swapped, rows, image_width=320) == [[-2, -2, -2], [50, 50, 50]]


def test_unreadable_image_gives_a_warning_and_no_lane(tmp_path: Path):
    (tmp_path / "20.jpg").write_bytes(b"not a jpeg")
    warnings: list[str] = []
    rec = predict_frame(FrameSpec("20.jpg", (1.0, 2.0)), tmp_path,
                        make_pipeline=lane.pipeline.LanePipeline, warn=warnings.append)
    assert rec["lanes"] == [[-2, -2], [-2, -2]]
    assert len(warnings) == 1 and "cannot decode" in warnings[0]


def test_missing_image_is_a_one_line_error(labelled, tmp_path, capsys):
    labels, _ = labelled
    code, _, err = run_cli(["tusimple", labels, "--root", tmp_path, "--out", tmp_path / "p.jsonl"],
                           capsys)
    assert code == 1
    assert "2 of 2 labelled frames not found" in err and err.count("\n") == 1


def synthetic_clip_labels(tmp_path: Path) -> list[dict]:
    """Write two small synthetic clips (a 3-frame one and a still) and their label lines."""
    base = SyntheticRoad(width_px=320, height_px=180, supersample=1)
    for k, travelled in ((1, 0.0), (2, 1.0), (3, 2.0)):
        path = tmp_path / "clips" / "moving" / f"{k}.jpg"
        path.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(path), draw_road(base.with_(travelled_m=travelled)))
    still = tmp_path / "clips" / "still" / "20.jpg"
    still.parent.mkdir(parents=True)
    cv2.imwrite(str(still), draw_road(base.with_(offset_m=0.4, curvature_per_m=1 / 400)))
    rows_a = list(range(100, 180, 8))
    rows_b = list(range(90, 180, 5))
    # no usable `lanes` at all: the writer must not need (or even parse) them
    return [{"raw_file": "clips/moving/3.jpg", "h_samples": rows_a},
            {"raw_file": "clips/still/20.jpg", "h_samples": rows_b, "lanes": "no peeking"}]


def test_tusimple_command_end_to_end(tmp_path: Path, capsys):
    labels = write_lines(tmp_path / "labels.json", synthetic_clip_labels(tmp_path))
    out = tmp_path / "pred.jsonl"
    code, stdout, _ = run_cli(["tusimple", labels, "--root", tmp_path, "--out", out], capsys)
    assert code == 0 and "wrote 2 prediction lines" in stdout
    lines = [json.loads(t) for t in out.read_text().splitlines()]
    specs = read_frame_specs(labels)
    assert [r["raw_file"] for r in lines] == [s.raw_file for s in specs]
    for rec, spec in zip(lines, specs):
        assert set(rec) == {"raw_file", "lanes", "run_time", "image_width"}
        assert rec["image_width"] == 320
        assert isinstance(rec["run_time"], (int, float)) and rec["run_time"] >= 0
        assert len(rec["lanes"]) >= 2                   # ego-left and ego-right always there
        for row in rec["lanes"]:
            assert len(row) == len(spec.h_samples)
            assert all(isinstance(x, int) and (x == -2 or 0 <= x < 320) for x in row)
        left, right = (np.array(r, float) for r in rec["lanes"][:2])
        both = (left >= 0) & (right >= 0)
        assert np.all(left[both] < right[both])         # row 0 is the left boundary


def test_tusimple_output_does_not_depend_on_label_answers(tmp_path: Path, capsys):
    records = synthetic_clip_labels(tmp_path)
    answered = [dict(r, lanes=[[5] * len(r["h_samples"])]) for r in records]
    outs = []
    for name, recs in (("blind", records), ("answered", answered)):
        labels = write_lines(tmp_path / f"{name}.json", recs)
        out = tmp_path / f"{name}.jsonl"
        assert run_cli(["tusimple", labels, "--root", tmp_path, "--out", out], capsys)[0] == 0
        outs.append([json.loads(t)["lanes"] for t in out.read_text().splitlines()])
    assert outs[0] == outs[1]


# --- the real command on the shared TuSimple frames ----------------------------------------


@pytest.mark.slow
def test_tusimple_on_shared_data_is_well_formed(shared_data: Path, tmp_path: Path, capsys):
    root = shared_data / "tusimple"
    out = tmp_path / "pred.jsonl"
    code, _, _ = run_cli(["tusimple", root / "labels.json", "--root", root, "--out", out], capsys)
    assert code == 0
    specs = read_frame_specs(root / "labels.json")
    lines = [json.loads(t) for t in out.read_text().splitlines()]
    assert [r["raw_file"] for r in lines] == [s.raw_file for s in specs]
    for rec, spec in zip(lines, specs):
        assert len(rec["lanes"]) >= 2
        assert all(len(row) == len(spec.h_samples) for row in rec["lanes"])


@pytest.mark.slow
@pytest.mark.xfail(PLACEHOLDER, strict=False,
                   reason="lane/pipeline.py is still the PLACEHOLDER that reports no lane")
def test_ego_accuracy_target_on_shared_data(shared_data: Path, capsys):
    root = shared_data / "tusimple"
    # --no-time-limit: the benchmark's 200 ms cap would make the score depend on how busy
    # this machine is (first frames of a fresh pipeline are slow); timing is a benchmark
    args = ["eval", root / "labels.json", "--root", root, "--json", "--no-time-limit"]
    code, out, _ = run_cli(args, capsys)
    assert code == 0
    ego = json.loads(out)["ego"]
    # what the default config reaches on the 10 shared frames (issue 10; the goal is FP/FN <= 0.05:
    # the one miss, 0601/1494453509599288720, is labelled on the slab joint ~0.25 m beside the paint)
    assert ego["accuracy"] >= 0.95, ego
    assert ego["fp"] <= 0.10, ego
    assert ego["fn"] <= 0.10, ego
