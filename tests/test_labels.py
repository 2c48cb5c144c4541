"""CULane labels (.lines.txt beside images, list files, folders) and width-scaled scoring."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from lane.__main__ import main
from lane.evaluation.labels import culane_rows, read_frame_specs, read_ground_truth, resample_lane
from lane.evaluation.scoring import ego_indices, pixel_threshold_px, score_ego

W, H = 820, 295          # half of CULane's 1640x590


def write_frame(folder: Path, name: str, lanes: list[list[tuple[float, float]]]) -> Path:
    """An image of W x H and its .lines.txt (one lane a line, "x y" pairs)."""
    image = folder / name
    image.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(image), np.full((H, W, 3), 40, np.uint8))
    text = "\n".join(" ".join(f"{x:.3f} {y:.0f}" for x, y in lane) + " " for lane in lanes)
    image.with_suffix(".lines.txt").write_text(text + "\n", encoding="utf-8")
    return image


def lane(x_bottom: float, slope: float, y_top: float) -> list[tuple[float, float]]:
    """Points every 5 px from the bottom (y = H) up to y_top, as CULane writes them."""
    return [(x_bottom + slope * (H - y), float(y)) for y in range(H, int(y_top) - 1, -5)]


@pytest.fixture
def culane_dir(tmp_path: Path) -> Path:
    write_frame(tmp_path, "drive/00030.jpg", [lane(100, 0.9, 150), lane(400, 0.1, 140), lane(700, -0.8, 150)])
    write_frame(tmp_path, "drive/00060.jpg", [lane(380, 0.15, 140), lane(660, -0.7, 145)])
    return tmp_path


def test_rows_are_culanes_grid_at_any_height():
    assert culane_rows(590) == tuple(float(y) for y in range(270, 591, 10))
    rows = culane_rows(H)                      # the same fractions at half size
    assert rows[0] == pytest.approx(135, abs=1) and rows[-1] == H and len(rows) == 33


def test_resampled_lane_is_absent_outside_its_range_and_off_image():
    pts = np.array([[-20.0, 290.0], [100.0, 200.0], [300.0, 100.0]])
    xs = resample_lane(pts, [50.0, 100.0, 150.0, 200.0, 280.0, 295.0], image_width=W)
    assert xs[0] == -2 and xs[-1] == -2                 # above its top, below its bottom
    assert xs[1:4] == [300, 200, 100]
    assert xs[4] == -2                                  # x = -6.7 at y 280: off the image


def test_folder_and_list_file_read_the_same_frames(culane_dir: Path):
    from_folder = read_ground_truth(culane_dir)
    listed = culane_dir / "list.txt"
    listed.write_text("/drive/00060.jpg /seg/00060.png 1 1 0 0\n/drive/00030.jpg\n", encoding="utf-8")
    from_list = read_ground_truth(listed, culane_dir)
    assert sorted(s.raw_file for s, _ in from_folder) == ["drive/00030.jpg", "drive/00060.jpg"]
    assert {s.raw_file: lanes for s, lanes in from_list} == {s.raw_file: lanes for s, lanes in from_folder}
    spec, lanes = dict((s.raw_file, (s, g)) for s, g in from_folder)["drive/00030.jpg"]
    assert spec.image_width == W and spec.h_samples == culane_rows(H)
    assert len(lanes) == 3 and all(len(x) == len(spec.h_samples) for x in lanes)
    # the writer's view of the same frames: paths, rows and widths, no lanes
    assert [s.image_width for s in read_frame_specs(listed, culane_dir)] == [W, W]


def test_missing_label_or_image_is_a_clear_error(culane_dir: Path):
    (culane_dir / "drive/00060.lines.txt").unlink()
    listed = culane_dir / "list.txt"
    listed.write_text("drive/00060.jpg\n", encoding="utf-8")
    with pytest.raises(ValueError, match="label not found beside its image"):
        read_ground_truth(listed, culane_dir)
    listed.write_text("drive/99999.jpg\n", encoding="utf-8")
    with pytest.raises(ValueError, match="image not found"):
        read_ground_truth(listed, culane_dir)


def test_match_distance_and_ego_centre_follow_the_frame_width():
    assert pixel_threshold_px(1280) == 20.0 and pixel_threshold_px(1640) == pytest.approx(25.625)
    rows = [float(y) for y in range(270, 591, 10)]
    gt = [[700.0] * len(rows), [900.0] * len(rows)]
    off = [[723.0] * len(rows), [923.0] * len(rows)]      # 23 px: inside 25.6, outside 20
    assert score_ego(off, gt, rows, image_width=1640).accuracy == 1.0
    assert score_ego(off, gt, rows, image_width=1280).fn == 1.0
    # the ego pair is chosen at the centre of the given width: 820 at 1640, 640 at 1280
    assert ego_indices(gt, rows, image_width=1640) == (0, 1)
    assert ego_indices(gt, rows, image_width=1280) == (None, 0)


def test_eval_scores_culane_by_each_frames_width(culane_dir: Path, tmp_path: Path, capsys):
    truth = read_ground_truth(culane_dir)
    # predictions = the GT's own ego lanes moved by 0.9 * the scaled threshold: all matched
    shift = 0.9 * pixel_threshold_px(W)
    pred = tmp_path / "pred.jsonl"
    with open(pred, "w", encoding="utf-8") as fh:
        for spec, lanes in truth:
            left, right = ego_indices(lanes, spec.h_samples, image_width=W)
            rows = [[x + shift if x >= 0 else x for x in lanes[i]] for i in (left, right)]
            fh.write(json.dumps({"raw_file": spec.raw_file, "lanes": rows, "run_time": 1.0}) + "\n")
    assert main(["eval", str(culane_dir), "--pred", str(pred), "--json"]) == 0
    ego = json.loads(capsys.readouterr().out)["ego"]
    assert (ego["accuracy"], ego["fp"], ego["fn"], ego["frames"]) == (1.0, 0.0, 0.0, 2)


@pytest.mark.slow
def test_shared_culane_lines_txt_and_labels_json_agree(shared_data: Path):
    root = shared_data / "culane"
    from_txt = {s.raw_file: lanes for s, lanes in read_ground_truth(root)}
    from_json = {s.raw_file: lanes for s, lanes in read_ground_truth(root / "labels.json")}
    assert from_txt.keys() == from_json.keys() and len(from_txt) == 5
    for name, lanes in from_json.items():
        assert len(from_txt[name]) == len(lanes)
        for a, b in zip(from_txt[name], lanes):
            a, b = np.array(a), np.array(b)
            assert np.array_equal(a < 0, b < 0), name
            assert np.abs(a[a >= 0] - b[b >= 0]).max() <= 1, name     # rounding of the interpolation
