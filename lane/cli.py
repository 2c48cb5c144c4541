"""``python -m lane video|image|calibrate``: the command-line face of annotation.

User mistakes (missing file, not a video, bad config or camera file) end as one
``error: ...`` line on stderr and exit status 1 (``lane.__main__`` turns ``ValueError``
and ``OSError`` into that); encoder failures are reported the same way.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .io.video import X264_PRESETS


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``video``, ``image`` and ``calibrate`` commands to ``python -m lane``."""
    v = subparsers.add_parser(
        "video", help="annotate a video (H.264 MP4 out, audio kept)",
        description="Detect the lane in every frame of IN and write OUT: an H.264/yuv420p MP4 of "
                    "the same size (odd sides padded by one pixel), frame rate and frame count, "
                    "with the lane, a HUD panel and a bird's-eye inset drawn on, audio kept.")
    v.add_argument("input", metavar="IN", help="input video (any container/codec ffmpeg reads)")
    v.add_argument("output", metavar="OUT", help="output .mp4")
    v.add_argument("--telemetry", action="append", metavar="FILE.json|FILE.csv",
                   help="write per-frame telemetry; the suffix picks the format (repeat for both)")
    _common(v)
    v.add_argument("--preset", default="veryfast", choices=X264_PRESETS, metavar="P",
                   help="libx264 preset: " + ", ".join(X264_PRESETS) + " (default veryfast)")
    v.add_argument("--max-seconds", type=float, metavar="S", help="process only the first S seconds")
    v.add_argument("--summary", action="store_true", help="print the per-video summary as JSON")
    v.set_defaults(func=_cmd_video)

    i = subparsers.add_parser(
        "image", help="annotate one still image",
        description="Detect the lane in image IN and write the annotated image OUT (.png/.jpg).")
    i.add_argument("input", metavar="IN", help="input image")
    i.add_argument("output", metavar="OUT", help="output image (.png or .jpg)")
    _common(i)
    i.add_argument("--json", action="store_true", help="print the frame's record as JSON")
    i.set_defaults(func=_cmd_image)

    c = subparsers.add_parser(
        "calibrate", help="calibrate the camera from chessboard photos",
        description="Find a chessboard of ROWS x COLS inner corners in every image of "
                    "CHESSBOARD_DIR, solve the camera matrix and lens distortion, and save them "
                    "as JSON for --camera.")
    c.add_argument("folder", metavar="CHESSBOARD_DIR", help="folder of chessboard photos")
    c.add_argument("--rows", type=int, default=6, help="inner corners per column (default 6)")
    c.add_argument("--cols", type=int, default=9, help="inner corners per row (default 9)")
    c.add_argument("--out", required=True, help="calibration JSON to write")
    c.set_defaults(func=_cmd_calibrate)


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="pipeline/HUD config JSON (default: built-in)")
    p.add_argument("--camera", metavar="FILE", help="calibration JSON from `calibrate`: undistort first")
    p.add_argument("--no-inset", action="store_true", help="do not draw the bird's-eye inset")


def _load_config(path: str | None):
    from .config import LaneConfig

    if path is None:
        return LaneConfig()
    if not Path(path).is_file():
        raise ValueError(f"no such config file: {path}")
    return LaneConfig.from_file(path)


def _check_camera(path: str | None) -> None:
    if path is not None:
        from .geometry.calibration import CameraModel

        CameraModel.load(path)  # fail before decoding starts


def _telemetry_paths(values: list[str] | None) -> tuple[Path | None, Path | None]:
    from .io.telemetry import split_telemetry_path

    json_path = csv_path = None
    for value in values or ():
        j, c = split_telemetry_path(value)
        json_path, csv_path = j or json_path, c or csv_path
    return json_path, csv_path


class _Bar:
    """tqdm progress bar on a terminal; nothing when stderr is not a tty."""

    def __init__(self, enabled: bool):
        self._bar = None
        self._enabled = enabled
        self._done = 0

    def __call__(self, done: int, total: int | None) -> None:
        if not self._enabled:
            return
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit="frame", file=sys.stderr)
        if total is not None and self._bar.total != total:
            self._bar.total = total
        self._bar.update(done - self._done)
        self._done = done

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _terminate_as_interrupt() -> None:
    """Make SIGTERM unwind like Ctrl-C, so the ffmpeg processes are stopped and the
    temporary output is deleted (the default SIGTERM exit skips all cleanup)."""
    import signal

    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def _cmd_video(args: argparse.Namespace) -> int:
    from .annotate import annotate_video
    from .io.video import EncoderError

    config = _load_config(args.config)
    _check_camera(args.camera)
    json_path, csv_path = _telemetry_paths(args.telemetry)
    if Path(args.output).resolve() == Path(args.input).resolve():
        raise ValueError("OUT must differ from IN")
    if not Path(args.output).resolve().parent.is_dir():
        raise ValueError(f"no such folder for OUT: {Path(args.output).parent}")
    _terminate_as_interrupt()
    bar = _Bar(sys.stderr.isatty())
    try:
        summary = annotate_video(
            args.input, args.output, config=config, camera=args.camera, preset=args.preset,
            inset=False if args.no_inset else None, telemetry_json=json_path,
            telemetry_csv=csv_path, progress=bar, max_duration_s=args.max_seconds)
    except EncoderError as exc:
        raise ValueError(str(exc)) from exc
    finally:
        bar.close()
    for w in summary.get("warnings", ()):
        print(f"warning: {w}", file=sys.stderr)
    if args.summary:
        print(json.dumps(summary, indent=1))
    else:
        st = summary["frames_by_status"]
        print(f"{args.output}: {summary['frames_total']} frames in {summary['processing']['seconds']:.1f} s "
              f"({summary['processing']['fps']:.1f} fps); measured {st['measured']}, partial {st['partial']}, "
              f"predicted {st['predicted']}, lost {st['lost']}; "
              f"{len(summary['departure_events'])} departure event(s)")
    return 0


def _cmd_image(args: argparse.Namespace) -> int:
    from .annotate import annotate_image

    config = _load_config(args.config)
    _check_camera(args.camera)
    if not Path(args.input).is_file():
        raise ValueError(f"no such file: {args.input}")
    record = annotate_image(args.input, args.output, config=config, camera=args.camera,
                            inset=False if args.no_inset else None)
    if args.json:
        print(json.dumps(record, indent=1))
    else:
        print(f"{args.output}: {record['status']}, direction {record['direction']}, "
              f"offset {record['offset_m']} m, radius {record['radius_m']} m")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .geometry.calibration import calibrate_dir

    model = calibrate_dir(args.folder, rows=args.rows, cols=args.cols)
    model.save(args.out)
    print(f"{args.out}: chessboard found in {model.boards_found} of {model.boards_total} images, "
          f"RMS reprojection error {model.rms_px:.3f} px, image size {model.image_size[0]}x{model.image_size[1]}")
    return 0
