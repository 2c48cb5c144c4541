"""Per-frame and per-video numbers of an annotated video, as JSON and CSV.

Memory stays flat with video length: CSV rows are streamed to the file as frames come,
JSON frame records are spooled to a temporary file (one compact line each) and the
final document is assembled at the end; only counters and the departure events are
kept in memory. Files are written under a temporary name and renamed when complete.

JSON schema (``schema_version`` 1)
-----------------------------------
::

    {
      "schema_version": 1,
      "input":  {"name", "width", "height", "fps", "frame_count", "duration_s", "codec",
                 "has_audio", "rotation", "variable_fps", "container", "audio_codec", "sar"},
      "output": {"width", "height", "fps", "frames", "codec": "h264", "pix_fmt": "yuv420p",
                 "padded": bool, "sar", "has_audio"},   # present for videos, absent for stills
      "processing": {"seconds", "fps", "preset", "inset",
                     "camera": file name | "inline" | null,
                     "pipeline": {"version", "config"}},   # lane.__version__, the full LaneConfig
      "frames_total": int,
      "frames_by_status": {"measured", "partial", "predicted", "lost"},   # frame counts
      "detection_rate": float,                    # frames with a lane / frames
      "direction_time_s": {"straight", "slight_left", "left", "slight_right", "right",
                           "unknown"},            # seconds spent in each class
      "departure_events": [{"side": "left"|"right", "start_frame", "end_frame",
                            "start_s", "end_s", "duration_s"}],   # end_* inclusive
      "collision_warning_events": [{"start_frame", "end_frame", "start_s", "end_s", "duration_s"}],
      "following_events": [same],     # following too closely: headway < 1.0 s for > 3 s
                                      # (the event starts once the 3 s have passed)
      "warnings": [str],                           # decoder complaints, truncation
      "frames": [                                  # one record per output frame
        {"index", "time_s", "detected", "measured", "status", "confidence", "radius_m",
         "straight", "curvature_per_m", "offset_m", "lane_width_m", "heading_rad",
         "time_to_crossing_s", "direction", "departure",
         "left": null | {"bev_fit": [a, b, c], "line_type", "measured", "n_pixels"},
         "right": same as left,
         "vehicle_ahead": null | {"distance_m", "lane", "closing_mps", "ttc_s", "box": [x0, y0, x1, y1],
                                  "confidence", "measured"},    # nearest in the ego lane
         "vehicles_beside": [same, ...],     # nearest in the left / right lane
         "forward_collision_warning", "speed_mps", "speed_confidence", "headway_s",
         "following_too_closely", "lookahead_curvature_per_m", "lookahead_bend_m"}
      ]
    }

Units and signs are those of ``lane.result``: metres, seconds, radians; ``offset_m`` > 0
means the vehicle is right of the lane centre; ``radius_m`` is null when there is no
lane and also when the road is straight (then ``straight`` is true).
``time_s`` = ``index / fps`` on the output's constant-rate timeline.

CSV: one header row and one row per frame with the same per-frame fields flattened
(``left_a, left_b, left_c, left_type, left_measured, left_n_pixels`` and the same for
``right``); empty cells for null. The per-video summary is JSON-only (the return value
of ``annotate_video``, ``RunSummary.to_dict()``).
"""

from __future__ import annotations

import csv
import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..result import Departure, Direction, FrameResult, FrameStatus
from .probe import VideoInfo

SCHEMA_VERSION = 1
STATUSES = tuple(s.value for s in FrameStatus)

CSV_FIELDS = (
    "index", "time_s", "detected", "measured", "status", "confidence", "radius_m", "straight",
    "curvature_per_m", "offset_m", "lane_width_m", "heading_rad", "time_to_crossing_s",
    "direction", "departure",
    "left_a", "left_b", "left_c", "left_type", "left_measured", "left_n_pixels",
    "right_a", "right_b", "right_c", "right_type", "right_measured", "right_n_pixels",
    "vehicle_distance_m", "vehicle_lane", "vehicle_closing_mps", "vehicle_ttc_s", "vehicle_confidence",
    "forward_collision_warning", "speed_mps", "speed_confidence", "headway_s", "following_too_closely",
    "lookahead_curvature_per_m",
)
_SCALAR_FIELDS = CSV_FIELDS[:15]  # the per-frame fields before the two lines' six each
_AHEAD_SCALARS = ("forward_collision_warning", "speed_mps", "speed_confidence", "headway_s",
                  "following_too_closely", "lookahead_curvature_per_m")


# One compact encoder for every frame line (json.dumps with options builds one per call).
_JSON_LINE = json.JSONEncoder(separators=(",", ":"))


def frame_record(index: int, time_s: float, result: FrameResult) -> dict[str, Any]:
    """Return the JSON per-frame record: ``FrameResult.to_dict()`` plus index and time."""
    rec = result.to_dict()
    # the pipeline's own counter may differ after a reset; the video's index wins
    del rec["index"]
    return {"index": index, "time_s": round(time_s, 4), **rec}


def csv_row(record: dict[str, Any]) -> list[Any]:
    """Flatten a per-frame record into the ``CSV_FIELDS`` order (None -> empty cell)."""
    row = ["" if v is None else (int(v) if isinstance(v, bool) else v) for v in map(record.get, _SCALAR_FIELDS)]
    for side in ("left", "right"):
        ln = record.get(side)
        if ln is None:
            row += [""] * 6
        else:
            a, b, c = ln["bev_fit"]
            row += [f"{a:.6g}", f"{b:.6g}", f"{c:.6g}", ln["line_type"], int(ln["measured"]),
                    ln["n_pixels"]]
    v = record.get("vehicle_ahead")
    row += [""] * 5 if v is None else [v["distance_m"], v["lane"], _cell(v["closing_mps"]), _cell(v["ttc_s"]),
                                       v["confidence"]]
    row += [_cell(record.get(k)) for k in _AHEAD_SCALARS]
    return row


def _cell(v):
    return "" if v is None else (int(v) if isinstance(v, bool) else v)
@dataclass(frozen=True)
class OutputInfo:
    """The annotated video as written (``output`` of the summary)."""

    width: int
    height: int
    fps: float
    frames: int
    padded: bool        # an odd input side was padded by one pixel
    sar: str
    has_audio: bool

    def to_dict(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "fps": round(self.fps, 4), "frames": self.frames,
                "codec": "h264", "pix_fmt": "yuv420p", "padded": self.padded, "sar": self.sar,
                "has_audio": self.has_audio}


@dataclass(frozen=True)
class Processing:
    """How a run was processed (``processing`` of the summary)."""

    seconds: float
    frames: int
    preset: str
    inset: bool
    camera: str | None          # a label ("cam.json", "inline", ...), never a server path
    version: str                # lane.__version__
    config: dict[str, Any]      # the full LaneConfig

    def to_dict(self) -> dict[str, Any]:
        return {"seconds": round(self.seconds, 3),
                "fps": round(self.frames / self.seconds, 2) if self.seconds else None,
                "preset": self.preset, "inset": self.inset, "camera": self.camera,
                "pipeline": {"version": self.version, "config": self.config}}


@dataclass(frozen=True)
class RunInfo:
    """What the recorder cannot know about a run; ``TelemetryRecorder.finish`` adds the counts.

    ``name`` is the input's display name (the user's own file name, not a stored one).
    """

    name: str
    video: VideoInfo | None = None
    output: OutputInfo | None = None
    processing: Processing | None = None
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"input": {"name": self.name, **(self.video.to_dict() if self.video else {})}}
        if self.output is not None:
            out["output"] = self.output.to_dict()
        if self.processing is not None:
            out["processing"] = self.processing.to_dict()
        out["warnings"] = list(self.warnings)
        return out


@dataclass(frozen=True)
class RunSummary:
    """The per-video summary: the run and the recorder's counts, one value with one owner.

    ``to_dict()`` is the JSON schema above without ``frames``: what ``telemetry.json``
    holds, what ``annotate_video`` returns and what the web app stores.
    """

    run: RunInfo
    counts: dict[str, Any] = field(default_factory=dict)   # ``TelemetryRecorder.summary()``

    def to_dict(self) -> dict[str, Any]:
        return {"schema_version": SCHEMA_VERSION, **self.run.to_dict(), **self.counts}


class TelemetryRecorder:
    """Collect per-frame results, stream them to CSV/JSON, and summarise the video.

    Parameters
    ----------
    fps : float
        Output frame rate; ``time_s = index / fps``.
    json_path, csv_path : str or PathLike, optional
        Where to write; either, both or neither (the summary is always available).
    """

    def __init__(self, *, fps: float, json_path=None, csv_path=None):
        if fps <= 0:
            raise ValueError("`fps` must be positive")
        self.fps = float(fps)
        self.json_path = Path(json_path) if json_path else None
        self.csv_path = Path(csv_path) if csv_path else None
        self.frames = 0
        self.by_status = dict.fromkeys(STATUSES, 0)
        self.by_direction = dict.fromkeys((d.value for d in Direction), 0)
        self.events: list[dict[str, Any]] = []
        self._open_event: dict[str, Any] | None = None
        self._fcw = FlagEvents(self.fps)        # forward collision warnings
        self._follow = FlagEvents(self.fps)     # following too closely
        self._csv_file = self._csv = None
        self._spool = None
        if self.csv_path is not None:
            self._csv_tmp = _tmp_beside(self.csv_path)
            self._csv_file = open(self._csv_tmp, "w", newline="", encoding="utf-8")
            self._csv = csv.writer(self._csv_file)
            self._csv.writerow(CSV_FIELDS)
        if self.json_path is not None:
            self._json_tmp = _tmp_beside(self.json_path)
            self._spool = tempfile.TemporaryFile("w+", encoding="utf-8")

    def add(self, index: int, result: FrameResult) -> None:
        """Record one frame (frames must come in order)."""
        t = index / self.fps
        self._count(index, t, FrameStatus(result.status).value, result.direction.value, result.departure,
                    result.forward_collision_warning, result.following_too_closely)
        if self._csv is None and self._spool is None:
            return
        self._write(frame_record(index, t, result))

    def add_record(self, rec: dict[str, Any]) -> None:
        """Record one frame given as its JSON record (joining the telemetry of segments)."""
        self._count(rec["index"], rec["time_s"], FrameStatus(rec["status"]).value, rec["direction"],
                    Departure(rec["departure"]), bool(rec.get("forward_collision_warning")),
                    bool(rec.get("following_too_closely")))
        self._write(rec)

    def _count(self, index: int, t: float, status: str, direction: str, departure: Departure,
               collision_warning: bool = False, following: bool = False) -> None:
        self.frames += 1
        self.by_status[status] += 1
        self.by_direction[direction] += 1
        self._track_departure(index, t, departure)
        self._fcw.add(index, collision_warning)
        self._follow.add(index, following)

    def _write(self, rec: dict[str, Any]) -> None:
        if self._csv is not None:
            self._csv.writerow(csv_row(rec))
        if self._spool is not None:
            self._spool.write(_JSON_LINE.encode(rec) + "\n")

    def _track_departure(self, index: int, t: float, dep: Departure) -> None:
        ev = self._open_event
        if ev is not None and ev["side"] != dep.value:
            self._close_event()
        if dep is not Departure.NONE and self._open_event is None:
            self._open_event = {"side": dep.value, "start_frame": index, "start_s": round(t, 3)}
        if self._open_event is not None:
            self._open_event["end_frame"] = index

    def _close_event(self) -> None:
        ev = self._open_event
        if ev is None:
            return
        ev["end_s"] = round(ev["end_frame"] / self.fps, 3)
        ev["duration_s"] = round((ev["end_frame"] - ev["start_frame"] + 1) / self.fps, 3)
        self.events.append(ev)
        self._open_event = None

    def summary(self) -> dict[str, Any]:
        """Return the per-video counters (frames, statuses, direction time, events)."""
        self._close_event()
        detected = self.frames - self.by_status[FrameStatus.LOST.value]
        return {
            "schema_version": SCHEMA_VERSION,
            "frames_total": self.frames,
            "frames_by_status": dict(self.by_status),
            "detection_rate": round(detected / self.frames, 4) if self.frames else 0.0,
            "direction_time_s": {k: round(v / self.fps, 3) for k, v in self.by_direction.items()},
            "departure_events": list(self.events),
            "collision_warning_events": self._fcw.close(),
            "following_events": self._follow.close(),
        }

    def finish(self, run: RunInfo) -> RunSummary:
        """Write the files and return the run's summary (``run`` plus the counts)."""
        result = RunSummary(run=run, counts=self.summary())
        summary = result.to_dict()
        if self._csv_file is not None:
            self._csv_file.close()
            os.replace(self._csv_tmp, self.csv_path)
            self._csv_file = self._csv = None
        if self._spool is not None:
            self._write_json(summary)
        return result

    def _write_json(self, summary: dict[str, Any]) -> None:
        head = json.dumps(summary, indent=1)
        assert head.endswith("}")
        self._spool.seek(0)
        with open(self._json_tmp, "w", encoding="utf-8") as out:
            # the summary object, then the frames array streamed from the spool
            out.write(head[:-1].rstrip() + ',\n "frames": [\n')
            first = True
            for line in self._spool:
                if not first:
                    out.write(",\n")
                out.write(line.rstrip("\n"))
                first = False
            out.write("\n ]\n}\n")
        self._spool.close()
        self._spool = None
        os.replace(self._json_tmp, self.json_path)

    def abort(self) -> None:
        """Close and delete partial files (idempotent)."""
        if self._csv_file is not None:
            self._csv_file.close()
            _unlink(self._csv_tmp)
            self._csv_file = self._csv = None
        if self._spool is not None:
            self._spool.close()
            self._spool = None
            _unlink(self._json_tmp)


class FlagEvents:
    """Runs of frames where a per-frame flag is on, as events like the departure events."""

    def __init__(self, fps: float):
        self.fps = fps
        self.events: list[dict[str, Any]] = []
        self._open: dict[str, Any] | None = None

    def add(self, index: int, on: bool) -> None:
        if on and self._open is None:
            self._open = {"start_frame": index, "start_s": round(index / self.fps, 3)}
        if on:
            self._open["end_frame"] = index
        elif self._open is not None:
            self._finish()

    def _finish(self) -> None:
        ev = self._open
        ev["end_s"] = round(ev["end_frame"] / self.fps, 3)
        ev["duration_s"] = round((ev["end_frame"] - ev["start_frame"] + 1) / self.fps, 3)
        self.events.append(ev)
        self._open = None

    def close(self) -> list[dict[str, Any]]:
        """Close an open run and return every event so far."""
        if self._open is not None:
            self._finish()
        return list(self.events)


def split_telemetry_path(path) -> tuple[Path | None, Path | None]:
    """Map a ``--telemetry`` path to ``(json_path, csv_path)`` by its suffix.

    Raises
    ------
    ValueError
        The suffix is neither ``.json`` nor ``.csv``.
    """
    if path is None:
        return None, None
    p = Path(path)
    if p.suffix.lower() == ".json":
        return p, None
    if p.suffix.lower() == ".csv":
        return None, p
    raise ValueError(f"--telemetry must end in .json or .csv, got {p.name}")


def _tmp_beside(path: Path) -> Path:
    return path.with_name(f".{path.name}.part-{os.getpid()}")


def _unlink(path: Path) -> None:
    try:
        path.unlink()
    except FileNotFoundError:
        pass
