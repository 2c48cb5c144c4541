"""Annotate a whole video: decode, run the pipeline, draw the HUD, encode H.264.

Three things run at once so both cores stay busy: the ffmpeg decoder (plus the reader
thread that fills pooled frame buffers), the pipeline and HUD in the calling thread, and
the ffmpeg encoder (plus the writer thread that pipes finished frames to it). Frames are
never copied between the three: a decoded buffer is processed, drawn on in place, written,
and handed back to the decoder's pool. The bounded pool keeps memory flat with video length.
Frames stay in the codecs' I420 layout throughout (``lane.io.yuv``): the pipeline reads its
bird's-eye view from the planes and the HUD draws plane by plane, so no frame is converted
to BGR and back (odd-sized videos, which I420 cannot hold, are the exception).

This module is the job function the web worker calls; it knows nothing about HTTP.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import __version__
from .config import LaneConfig
from .io.telemetry import TelemetryRecorder
from .io.video import EncoderError, FrameReader, FrameWriter, VideoError, estimate_total, even_size, probe_video
from .io.yuv import I420Frame, as_bgr
from .render.hud import NumberHold, draw_hud, hud_text

# Progress and cancel callbacks run at most this often (s): cheap for a worker that
# writes progress to Redis, still smooth for a progress bar.
CALLBACK_INTERVAL_S = 0.2
# Decoded fewer than this share of the expected frames: say the file looks truncated.
TRUNCATED_SHARE = 0.97

__all__ = ["Cancelled", "VideoError", "EncoderError", "annotate_video", "annotate_image", "camera_label"]


class Cancelled(Exception):
    """``should_cancel()`` turned true; no output file was left behind."""


def annotate_video(src, dst, *, config: LaneConfig | None = None, camera=None, preset: str = "veryfast",
                   inset: bool | None = None, telemetry_json=None, telemetry_csv=None,
                   progress: Callable[[int, int | None], None] | None = None,
                   should_cancel: Callable[[], bool] | None = None,
                   max_duration_s: float | None = None) -> dict:
    """Write an annotated H.264 copy of ``src`` to ``dst`` and return the video's summary.

    Parameters
    ----------
    src : str or PathLike
        Any video ffmpeg reads (checked by opening it).
    dst : str or PathLike
        Output MP4 (H.264 yuv420p, ``+faststart``, audio kept). Written under a
        temporary name and renamed only on success.
    config : LaneConfig, optional
        Pipeline and HUD settings.
    camera : str, PathLike, dict or CameraModel, optional
        Calibration JSON from ``python -m lane calibrate`` (or its mapping, or a loaded
        ``CameraModel``); frames are undistorted first. The summary records only the
        file's name (``camera_label``), never its server path.
    preset : str
        libx264 preset.
    inset : bool, optional
        Override ``config.hud.inset``.
    telemetry_json, telemetry_csv : str or PathLike, optional
        Telemetry files (schema in ``lane.io.telemetry``).
    progress : callable(done, total), optional
        Called about every ``CALLBACK_INTERVAL_S`` and once at the end; ``total`` is an
        estimate from the container (None when unknown), the last call has the real count.
    should_cancel : callable() -> bool, optional
        Polled about every ``CALLBACK_INTERVAL_S``; True stops the job (``Cancelled``).
    max_duration_s : float, optional
        Process only the first seconds of the video (a warning says so).

    Returns
    -------
    dict
        The per-video summary (``lane.io.telemetry`` schema without ``frames``).

    Raises
    ------
    VideoError
        ``src`` is not a decodable video or no frame decoded.
    Cancelled
        ``should_cancel()`` returned True.
    EncoderError
        ffmpeg could not write the output.
    """
    from .pipeline import LanePipeline  # late: keeps `--help` and probing light

    t_start = time.perf_counter()
    src, dst = Path(src), Path(dst)
    info = probe_video(src)
    config = config or LaneConfig()
    hud_cfg = config.hud
    if inset is not None and inset != hud_cfg.inset:
        import dataclasses

        hud_cfg = dataclasses.replace(hud_cfg, inset=inset)
    undistort = _undistorter(camera, info.width, info.height)
    pipeline = LanePipeline(config)
    total = estimate_total(info, max_duration_s)
    warnings: list[str] = []
    if max_duration_s is not None and info.duration_s and info.duration_s > max_duration_s + 1e-3:
        warnings.append(f"only the first {max_duration_s:g} s of {info.duration_s:.1f} s were processed")

    reader = FrameReader(src, info, max_duration_s=max_duration_s, i420=True)
    writer = telemetry = None
    try:
        writer = FrameWriter(dst, width=info.width, height=info.height, fps=info.fps, preset=preset,
                             audio_src=src if info.has_audio else None,
                             audio_copy=info.audio_codec == "aac", max_duration_s=max_duration_s,
                             on_written=reader.release, sar=info.sar)
        telemetry = TelemetryRecorder(fps=info.fps, json_path=telemetry_json, csv_path=telemetry_csv)
        hold = NumberHold(hud_cfg.numbers_hold_s, info.fps)
        next_call = 0.0
        done = 0
        for index, frame in reader:
            now = time.perf_counter()
            if now >= next_call:
                next_call = now + CALLBACK_INTERVAL_S
                if should_cancel is not None and should_cancel():
                    raise Cancelled("cancelled")
                if progress is not None:
                    progress(done, total)
            if undistort is not None:
                straight = undistort(as_bgr(frame))
                reader.release(frame)
                frame = I420Frame.from_bgr(straight) if isinstance(frame, I420Frame) else straight
            result = pipeline.process(frame)
            draw_hud(frame, result, cfg=hud_cfg, text=hold(hud_text(result)))
            telemetry.add(index, result)
            writer.write(frame)
            done += 1
        warnings += reader.warnings
        if done == 0:
            raise VideoError(f"no frame of {src.name} could be decoded")
        writer.close()
    except BaseException:
        reader.close()
        if writer is not None:
            writer.abort()
        if telemetry is not None:
            telemetry.abort()
        raise
    reader.close()
    if info.frame_count and done < TRUNCATED_SHARE * (total or 0):
        warnings.append(f"decoded {done} of about {total} frames: the file looks truncated or damaged")
    if progress is not None:
        progress(done, done)
    seconds = time.perf_counter() - t_start
    out_w, out_h = even_size(info.width, info.height)
    extra = {
        "input": {"name": src.name, **info.to_dict()},
        "output": {"width": out_w, "height": out_h, "fps": round(info.fps, 4), "frames": done,
                   "codec": "h264", "pix_fmt": "yuv420p",
                   "padded": (out_w, out_h) != (info.width, info.height), "sar": info.sar,
                   "has_audio": info.has_audio},
        "processing": {"seconds": round(seconds, 3), "fps": round(done / seconds, 2) if seconds else None,
                       "preset": preset, "inset": hud_cfg.inset, "camera": camera_label(camera),
                       "pipeline": {"version": __version__, "config": config.to_dict()}},
        "warnings": warnings,
    }
    return telemetry.finish(extra)


def annotate_image(src, dst, *, config: LaneConfig | None = None, camera=None,
                   inset: bool | None = None) -> dict:
    """Annotate one still image; return its per-frame record (``lane.io.telemetry`` fields).

    Raises
    ------
    ValueError
        ``src`` cannot be read as an image or ``dst`` cannot be written.
    """
    import cv2

    from .io.telemetry import frame_record
    from .pipeline import LanePipeline

    frame = cv2.imread(str(src), cv2.IMREAD_COLOR)
    if frame is None:
        raise ValueError(f"cannot read {src} as an image")
    config = config or LaneConfig()
    hud_cfg = config.hud
    if inset is not None:
        import dataclasses

        hud_cfg = dataclasses.replace(hud_cfg, inset=inset)
    h, w = frame.shape[:2]
    undistort = _undistorter(camera, w, h)
    if undistort is not None:
        frame = undistort(frame)
    result = LanePipeline(config).process(frame)
    draw_hud(frame, result, cfg=hud_cfg)
    if not cv2.imwrite(str(dst), frame):
        raise ValueError(f"cannot write {dst} (use a .png or .jpg name in an existing folder)")
    return frame_record(0, 0.0, result)


def camera_label(camera) -> str | None:
    """What the summary says about ``camera``: the file name only, "inline" for a mapping
    or model object, None without one. A full path would leak the server's layout into
    results users download."""
    if camera is None:
        return None
    if isinstance(camera, (str, os.PathLike)):
        return Path(camera).name
    return "inline"


def _undistorter(camera, width: int, height: int) -> Callable[[np.ndarray], np.ndarray] | None:
    if camera is None:
        return None
    from .geometry.calibration import CameraModel

    if isinstance(camera, CameraModel):
        model = camera
    elif isinstance(camera, dict):
        model = CameraModel.from_dict(camera)
    else:
        model = CameraModel.load(camera)
    return model.undistorter(width, height)
