"""Survey the default pipeline over every video and image in the shared data.

Run from the repository root::

    .venv/bin/python bench/survey.py [--data ../shared/data] [--json] [--max-frames N] [--strict]

Per video (fresh pipeline each): frames decoded, both-lines-measured %, detected %, lane
width std over measured frames, median |change of offset| between consecutive frames that
both report an offset, median radius over detected frames, direction histogram, median
pipeline ms/frame. Per image folder (fresh pipeline per image): count, detected, measured,
exceptions; chessboard shots (folders named ``camera_cal``) must not be detected.

Targets (issue 2) are printed PASS/FAIL: measured >= 90 %, width std <= 0.25 m,
median |d offset| <= 0.05 m, zero exceptions, zero detected chessboards.

Nothing is swallowed: an exception in the pipeline is printed with its traceback, ends that
video (its tracking state is suspect) and makes the exit status 1. ``--strict`` also exits 1
when a target fails. Timing is a benchmark figure, never a pass/fail criterion.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # a script, not an installed package: make `lane` importable

from lane import LanePipeline
from lane.config import LaneConfig
from lane.io.video import FrameReader, VideoError, probe_video
from lane.result import FrameResult

MIN_MEASURED_FRAC = 0.90     # issue 2: both lines measured on >= 90 % of frames
MAX_WIDTH_STD_M = 0.25       # issue 2: lane-width standard deviation
MAX_MEDIAN_DOFFSET_M = 0.05  # issue 2: median frame-to-frame change of offset
IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp"}
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".webm"}
CHESSBOARD_FOLDER = "camera_cal"   # calibration shots: any detection is a false positive


@dataclass
class FrameRecord:
    """The few numbers the survey keeps per frame."""

    measured: bool
    detected: bool
    lane_width_m: float | None
    offset_m: float | None
    radius_m: float | None
    direction: str
    ms: float


def record(res: FrameResult, ms: float) -> FrameRecord:
    return FrameRecord(bool(res.measured), bool(res.detected), res.lane_width_m, res.offset_m,
                       res.radius_m, res.direction.value, ms)


# --- pure statistics ----------------------------------------------------------------------


def video_stats(frames: Sequence[FrameRecord]) -> dict:
    """Return the survey figures of one video's frame records (None where undefined)."""
    n = len(frames)
    widths = [f.lane_width_m for f in frames if f.measured and f.lane_width_m is not None]
    # consecutive pairs only: a gap (no offset) breaks the chain rather than spanning it
    doffsets = [abs(b.offset_m - a.offset_m) for a, b in itertools.pairwise(frames)
                if a.offset_m is not None and b.offset_m is not None]
    radii = [f.radius_m for f in frames if f.detected and f.radius_m is not None]
    return {
        "frames": n,
        "measured_frac": sum(f.measured for f in frames) / n if n else None,
        "detected_frac": sum(f.detected for f in frames) / n if n else None,
        "width_mean_m": float(np.mean(widths)) if widths else None,
        "width_std_m": float(np.std(widths)) if len(widths) > 1 else None,
        "median_doffset_m": float(np.median(doffsets)) if doffsets else None,
        # inf (straight) sorts last, so the median is inf only when most frames are straight
        "radius_median_m": float(np.median(radii)) if radii else None,
        "directions": dict(Counter(f.direction for f in frames).most_common()),
        "ms_median": float(np.median([f.ms for f in frames])) if frames else None,
    }


def video_targets(stats: dict, n_exceptions: int) -> dict[str, bool]:
    """Return PASS (True) / FAIL per issue-2 target; an undefined figure fails."""

    def at_most(v: float | None, limit: float) -> bool:
        return v is not None and v <= limit

    return {
        "measured>=90%": stats["measured_frac"] is not None
        and stats["measured_frac"] >= MIN_MEASURED_FRAC,
        "width_std<=0.25m": at_most(stats["width_std_m"], MAX_WIDTH_STD_M),
        "median_doffset<=0.05m": at_most(stats["median_doffset_m"], MAX_MEDIAN_DOFFSET_M),
        "no_exceptions": n_exceptions == 0,
    }


# --- running ------------------------------------------------------------------------------


@dataclass
class Failure:
    where: str
    message: str
    traceback: str = ""


@dataclass
class VideoReport:
    name: str
    size: tuple[int, int] = (0, 0)
    fps: float = 0.0
    frames: list[FrameRecord] = field(default_factory=list)
    failures: list[Failure] = field(default_factory=list)


def timed_process(pipe: LanePipeline, frame: np.ndarray) -> FrameRecord:
    start = time.perf_counter()
    res = pipe.process(frame)
    return record(res, (time.perf_counter() - start) * 1000.0)


def survey_video(path: Path, *, make_pipeline: Callable[..., LanePipeline],
                 max_frames: int | None = None) -> VideoReport:
    """Decode a video as ``lane video`` does (I420 frames from ffmpeg) and run a fresh
    pipeline over its frames."""
    rep = VideoReport(path.name)
    try:
        info = probe_video(path)
    except VideoError as exc:
        rep.failures.append(Failure(path.name, f"cannot read the video: {exc}"))
        return rep
    rep.size, rep.fps = (info.width, info.height), info.fps
    pipe = make_pipeline(fps=info.fps)
    with FrameReader(path, info, i420=True) as reader:
        for _, frame in reader:
            if max_frames is not None and len(rep.frames) >= max_frames:
                break
            try:
                rep.frames.append(timed_process(pipe, frame))
            except Exception as exc:  # noqa: BLE001 - reported with traceback, exit 1
                rep.failures.append(Failure(f"{path.name} frame {len(rep.frames)}",
                                            f"{type(exc).__name__}: {exc}", traceback.format_exc()))
                break
            reader.release(frame)
    return rep


@dataclass
class FolderReport:
    name: str
    count: int = 0
    detected: list[str] = field(default_factory=list)
    measured: int = 0
    failures: list[Failure] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)

    @property
    def chessboards(self) -> bool:
        return Path(self.name).name == CHESSBOARD_FOLDER


def survey_images(name: str, paths: Sequence[Path], *,
                  make_pipeline: Callable[[], LanePipeline]) -> FolderReport:
    """Run a fresh pipeline on each still image (no earlier frames to learn from)."""
    rep = FolderReport(name)
    for path in paths:
        rep.count += 1
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if frame is None:
            rep.failures.append(Failure(path.name, "cv2.imread could not decode the file"))
            continue
        try:
            rec = timed_process(make_pipeline(), frame)
        except Exception as exc:  # noqa: BLE001 - reported with traceback, exit 1
            rep.failures.append(Failure(path.name, f"{type(exc).__name__}: {exc}",
                                        traceback.format_exc()))
            continue
        rep.ms.append(rec.ms)
        rep.measured += rec.measured
        if rec.detected:
            rep.detected.append(path.name)
    return rep


def image_folders(images_dir: Path) -> dict[str, list[Path]]:
    """Group every image under ``images_dir`` by its folder (relative), sorted."""
    groups: dict[str, list[Path]] = {}
    for p in sorted(images_dir.rglob("*")):
        if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES:
            groups.setdefault(str(p.parent.relative_to(images_dir)), []).append(p)
    return dict(sorted(groups.items()))


# --- report -------------------------------------------------------------------------------


def _pct(v: float | None) -> str:
    return "   n/a" if v is None else f"{100 * v:5.1f}%"


def _m(v: float | None, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def _radius(v: float | None) -> str:
    if v is None:
        return "n/a"
    return "straight" if math.isinf(v) else f"{v:.0f}"


def build_report(videos: Sequence[VideoReport], folders: Sequence[FolderReport]) -> dict:
    out = {"videos": [], "image_folders": [], "failures": []}
    for v in videos:
        stats = video_stats(v.frames)
        out["videos"].append({"name": v.name, "size": list(v.size), "fps": v.fps, **stats,
                              "exceptions": len(v.failures),
                              "targets": video_targets(stats, len(v.failures))})
        out["failures"] += [f.__dict__ for f in v.failures]
    for f in folders:
        entry = {"name": f.name, "count": f.count, "detected": len(f.detected),
                 "measured": f.measured, "exceptions": len(f.failures),
                 "ms_median": float(np.median(f.ms)) if f.ms else None}
        if f.chessboards:
            entry["detected_files"] = f.detected
            entry["targets"] = {"chessboards_not_detected": not f.detected}
        entry.setdefault("targets", {})["no_exceptions"] = not f.failures
        out["image_folders"].append(entry)
        out["failures"] += [x.__dict__ for x in f.failures]
    targets = [ok for v in out["videos"] for ok in v["targets"].values()]
    targets += [ok for f in out["image_folders"] for ok in f["targets"].values()]
    out["all_targets_pass"] = all(targets)
    return out


def format_report(rep: dict) -> str:
    """Return the human-readable survey tables."""
    lines = ["VIDEOS (fresh pipeline per video)",
             (f"{'video':44s} {'size':>9s} {'frames':>6s} {'measured':>8s} {'detected':>8s} "
              f"{'width':>6s} {'w.std':>6s} {'|doff|':>6s} {'radius':>8s} {'ms':>6s} {'exc':>3s}")]
    for v in rep["videos"]:
        lines.append(
            f"{v['name'][:44]:44s} {v['size'][0]:>4d}x{v['size'][1]:<4d} {v['frames']:6d} "
            f"{_pct(v['measured_frac']):>8s} {_pct(v['detected_frac']):>8s} "
            f"{_m(v['width_mean_m'], 2):>6s} {_m(v['width_std_m']):>6s} "
            f"{_m(v['median_doffset_m']):>6s} {_radius(v['radius_median_m']):>8s} "
            f"{_m(v['ms_median'], 1):>6s} {v['exceptions']:3d}")
        hist = ", ".join(f"{k} {n}" for k, n in v["directions"].items())
        lines.append(f"    directions: {hist or '-'}")
        lines.append("    " + "  ".join(f"{k} {'PASS' if ok else 'FAIL'}"
                                        for k, ok in v["targets"].items()))
    lines += ["", "IMAGES (fresh pipeline per image)",
              f"{'folder':44s} {'count':>5s} {'detected':>8s} {'measured':>8s} {'exc':>3s} {'ms':>6s}"]
    for f in rep["image_folders"]:
        lines.append(f"{f['name'][:44]:44s} {f['count']:5d} {f['detected']:8d} {f['measured']:8d} "
                     f"{f['exceptions']:3d} {_m(f['ms_median'], 1):>6s}")
        if "detected_files" in f:
            fp = ", ".join(f["detected_files"]) or "none"
            lines.append(f"    chessboards detected (false positives): {f['detected']} ({fp})")
        lines.append("    " + "  ".join(f"{k} {'PASS' if ok else 'FAIL'}"
                                        for k, ok in f["targets"].items()))
    if rep["failures"]:
        lines += ["", f"FAILURES ({len(rep['failures'])})"]
        for x in rep["failures"]:
            lines.append(f"{x['where']}: {x['message']}")
            if x["traceback"]:
                lines.append(x["traceback"].rstrip())
    lines += ["", f"all targets: {'PASS' if rep['all_targets_pass'] else 'FAIL'}"]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data",
                        help="shared data folder holding videos/ and images/")
    parser.add_argument("--config", help="pipeline config JSON (default: built-in defaults)")
    parser.add_argument("--max-frames", type=int, help="stop each video after N frames")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--strict", action="store_true", help="exit 1 when a target fails")
    args = parser.parse_args(argv)

    videos_dir, images_dir = args.data / "videos", args.data / "images"
    if not videos_dir.is_dir() and not images_dir.is_dir():
        print(f"error: no videos/ or images/ under {args.data}", file=sys.stderr)
        return 1
    config = LaneConfig.from_file(args.config) if args.config else LaneConfig()

    def make(fps: float = 25.0) -> LanePipeline:   # stills: the rate does not matter
        return LanePipeline(config, fps=fps)

    videos = []
    for path in sorted(p for p in videos_dir.glob("*") if p.suffix.lower() in VIDEO_SUFFIXES):
        print(f"survey: {path.name} ...", file=sys.stderr, flush=True)
        videos.append(survey_video(path, make_pipeline=make, max_frames=args.max_frames))
    folders = [survey_images(name, paths, make_pipeline=make)
               for name, paths in image_folders(images_dir).items()] if images_dir.is_dir() else []

    rep = build_report(videos, folders)
    print(json.dumps(rep, indent=2) if args.json else format_report(rep))
    if rep["failures"]:
        return 1
    return 1 if args.strict and not rep["all_targets_pass"] else 0


if __name__ == "__main__":
    sys.exit(main())
