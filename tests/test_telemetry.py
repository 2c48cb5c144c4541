"""Telemetry: counters, departure events, and the JSON/CSV files matching the frames."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from lane.io.telemetry import CSV_FIELDS, SCHEMA_VERSION, RunInfo, TelemetryRecorder, split_telemetry_path
from lane.result import Departure, Direction, FrameResult, Line, LineType

FPS = 25.0


def result(i: int, *, status="measured", direction=Direction.STRAIGHT, departure=Departure.NONE) -> FrameResult:
    detected = status != "lost"
    line = Line((1e-4, -0.02, 100.0 + i), np.zeros((2, 2), np.float32), 300, LineType.DASHED, True)
    return FrameResult(frame_index=i, detected=detected, measured=status == "measured",
                       left=line if detected else None, right=line if detected else None,
                       radius_m=math.inf if detected else None, offset_m=0.1 if detected else None,
                       direction=direction, departure=departure, status=status,
                       confidence=0.8 if detected else 0.0)


def sequence() -> list[FrameResult]:
    """50 frames: 20 straight, 10 left with a left departure on 5..9 (one frame gap at 7),
    10 predicted, 10 lost with a right departure on the last 3."""
    out = []
    for i in range(50):
        status = "measured" if i < 30 else ("predicted" if i < 40 else "lost")
        direction = Direction.STRAIGHT if i < 20 else (Direction.LEFT if i < 30 else Direction.UNKNOWN)
        dep = Departure.NONE
        if 5 <= i <= 9 and i != 7:
            dep = Departure.LEFT
        if i >= 47:
            dep = Departure.RIGHT
        out.append(result(i, status=status, direction=direction, departure=dep))
    return out


def test_summary_counts_and_events():
    rec = TelemetryRecorder(fps=FPS)
    for i, r in enumerate(sequence()):
        rec.add(i, r)
    s = rec.summary()
    assert s["schema_version"] == SCHEMA_VERSION
    assert s["frames_total"] == 50
    assert s["frames_by_status"] == {"measured": 30, "partial": 0, "predicted": 10, "lost": 10}
    assert s["detection_rate"] == 0.8
    assert s["direction_time_s"]["straight"] == pytest.approx(20 / FPS)
    assert s["direction_time_s"]["left"] == pytest.approx(10 / FPS)
    assert s["direction_time_s"]["unknown"] == pytest.approx(20 / FPS)
    assert s["departure_events"] == [
        {"side": "left", "start_frame": 5, "end_frame": 6, "start_s": 0.2, "end_s": 0.24, "duration_s": 0.08},
        {"side": "left", "start_frame": 8, "end_frame": 9, "start_s": 0.32, "end_s": 0.36, "duration_s": 0.08},
        {"side": "right", "start_frame": 47, "end_frame": 49, "start_s": 1.88, "end_s": 1.96,
         "duration_s": 0.12},
    ]


def test_json_and_csv_match_the_frames(tmp_path):
    jp, cp = tmp_path / "t.json", tmp_path / "t.csv"
    rec = TelemetryRecorder(fps=FPS, json_path=jp, csv_path=cp)
    frames = sequence()
    for i, r in enumerate(frames):
        rec.add(i, r)
    summary = rec.finish(RunInfo(name="x.mp4")).to_dict()
    doc = json.loads(jp.read_text())
    assert doc["schema_version"] == SCHEMA_VERSION and doc["input"] == {"name": "x.mp4"}
    assert {k: v for k, v in doc.items() if k != "frames"} == summary
    assert len(doc["frames"]) == 50
    first = doc["frames"][0]
    assert first["index"] == 0 and first["time_s"] == 0.0
    assert set(first) == {"index", "time_s"} | set(frames[0].to_dict())
    assert doc["frames"][49]["time_s"] == pytest.approx(49 / FPS)
    assert doc["frames"][45]["left"] is None and doc["frames"][45]["status"] == "lost"

    with cp.open(newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_FIELDS
    assert len(rows) == 51
    row = dict(zip(CSV_FIELDS, rows[1]))
    assert (row["index"], row["status"], row["direction"], row["left_type"]) == ("0", "measured",
                                                                                 "straight", "dashed")
    assert float(row["left_c"]) == 100.0 and row["radius_m"] == "" and row["straight"] == "1"
    assert rows[46][CSV_FIELDS.index("left_a")] == ""  # lost frame: empty cells
    assert not list(tmp_path.glob(".*part*"))


def test_abort_removes_partial_files(tmp_path):
    rec = TelemetryRecorder(fps=FPS, json_path=tmp_path / "t.json", csv_path=tmp_path / "t.csv")
    rec.add(0, result(0))
    rec.abort()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name, expected", [
    ("a.json", ("a.json", None)), ("a.CSV", (None, "a.CSV")), (None, (None, None)),
])
def test_split_telemetry_path(tmp_path, name, expected):
    j, c = split_telemetry_path(name)
    assert (j and j.name, c and c.name) == expected


def test_split_telemetry_path_rejects_other_suffixes():
    with pytest.raises(ValueError, match="--telemetry must end in .json or .csv, got a.txt"):
        split_telemetry_path("a.txt")


def test_fps_must_be_positive():
    with pytest.raises(ValueError, match="`fps` must be positive"):
        TelemetryRecorder(fps=0)
