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

import contextlib
import functools
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .config import LaneConfig
from .io.frames import as_frame
from .io.probe import VideoError, VideoInfo, estimate_total, probe_video
from .io.telemetry import OutputInfo, Processing, RunInfo, TelemetryRecorder
from .io.video import EncoderError, FrameReader, FrameWriter, even_size
from .render.hud import draw_hud
from .render.text import NumberHold, hud_text

# Progress and cancel callbacks run at most this often (s): cheap for a worker that
# writes progress to Redis, still smooth for a progress bar.
CALLBACK_INTERVAL_S = 0.2
# Decoded fewer than this share of the expected frames: say the file looks truncated.
TRUNCATED_SHARE = 0.97
# OpenCV threads while a video runs: the decoder, the pipeline and the encoder already keep
# the cores busy, and OpenCV's pool splitting the pipeline's small per-frame operations only
# adds wake-ups and spinning (~0.7 ms of CPU a 720p frame with the encoder running); the results are the same.
VIDEO_OPENCV_THREADS = 1
# glibc hands a freed block larger than its mmap threshold (128 kB at start, raised only as far as
# the largest block freed so far) back to the kernel, and the next such block is faulted in and
# zeroed afresh: a 720p frame's temporaries cost ~130 page faults (~0.2 ms of CPU under load). A
# video job keeps them in the heap (blocks up to 32 MB, glibc's largest threshold; the heap's free
# top trimmed only above 1 GB): ~45 faults a frame, the same output. The process keeps its peak
# heap (tens of MB at 720p) once a video ran (process-wide, like every mallopt).
VIDEO_MMAP_THRESHOLD_BYTES = 32 << 20
VIDEO_TRIM_THRESHOLD_BYTES = 1 << 30

__all__ = ["Cancelled", "VideoError", "EncoderError", "FrameSpan", "annotate_video", "annotate_clip", "annotate_image",
           "describe_camera"]


class Cancelled(Exception):
    """``should_cancel()`` turned true; no output file was left behind."""


@dataclass(frozen=True)
class FrameSpan:
    """The frames one run of ``annotate_video`` writes: the whole video, or one segment.

    A segment of a constant-rate video writes frames ``[start_frame, start_frame +
    frames)`` (``frames`` None: to the end) under the video's own indices and times, after
    ``lead_in`` frames before it that are decoded and tracked but not written, so the
    tracker has settled at the seam. ``audio`` False leaves the source's audio to the join.
    """

    start_frame: int = 0
    frames: int | None = None
    lead_in: int = 0
    audio: bool = True

    @property
    def first(self) -> int:
        """The first frame decoded (the lead-in's start)."""
        return max(self.start_frame - self.lead_in, 0)

    @property
    def skipped(self) -> int:
        """Decoded frames that are not written (the lead-in, cut at the video's start)."""
        return self.start_frame - self.first

    @property
    def decoded(self) -> int | None:
        return None if self.frames is None else self.skipped + self.frames

    def written(self, total: int | None) -> int | None:
        """Frames this run writes, given the whole video's (estimated) ``total``."""
        if self.frames is not None:
            return self.frames
        return total if total is None or not self.start_frame else max(total - self.start_frame, 0)


# The default span: every frame, with the audio.
WHOLE_VIDEO = FrameSpan()


def annotate_video(src, dst, *, config: LaneConfig | None = None, camera=None, preset: str = "veryfast",
                   inset: bool | None = None, telemetry_json=None, telemetry_csv=None,
                   progress: Callable[[int, int | None], None] | None = None,
                   should_cancel: Callable[[], bool] | None = None,
                   max_duration_s: float | None = None, span: FrameSpan = WHOLE_VIDEO,
                   display_name: str | None = None, camera_label: str | None = None) -> dict:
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
        ``CameraModel``); frames are undistorted first.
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
    display_name : str, optional
        The input's name in the summary (the user's file name); default ``src``'s name.
    camera_label : str, optional
        What the summary says about ``camera``; default ``describe_camera(camera)`` (the
        file's name only, never its server path).
    span : FrameSpan
        Only one segment of the video (a split job); default the whole video.

    Returns
    -------
    dict
        The summary (``RunSummary.to_dict()``: the head of ``telemetry_json``).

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
    hud_cfg = _hud_config(config, inset)
    undistort = _undistorter(camera, info.width, info.height)
    pipeline = LanePipeline(config, fps=info.fps)   # the tracker steps 1 / fps per frame
    total = span.written(estimate_total(info, max_duration_s))
    done, telemetry, decode_warnings = _transcode(
        src, dst, info, pipeline, preset=preset, max_duration_s=max_duration_s, telemetry_json=telemetry_json,
        telemetry_csv=telemetry_csv, hud_cfg=hud_cfg, total=total, undistort=undistort, progress=progress,
        should_cancel=should_cancel, span=span)
    warnings = _cut_warning(info, max_duration_s) + decode_warnings
    if info.frame_count and done < TRUNCATED_SHARE * (total or 0):
        warnings.append(f"decoded {done} of about {total} frames: the file looks truncated or damaged")
    if progress is not None:
        progress(done, done)
    processing = Processing(seconds=time.perf_counter() - t_start, frames=done, preset=preset, inset=hud_cfg.inset,
                            camera=None if camera is None else camera_label or describe_camera(camera),
                            version=__version__, config=config.to_dict())
    run = RunInfo(name=display_name or src.name, video=info, output=_output_info(info, done, span.audio and info.has_audio),
                  processing=processing, warnings=tuple(warnings))
    return telemetry.finish(run).to_dict()


def _cut_warning(info: VideoInfo, max_duration_s: float | None) -> list[str]:
    cut = max_duration_s is not None and info.duration_s and info.duration_s > max_duration_s + 1e-3
    return [f"only the first {max_duration_s:g} s of {info.duration_s:.1f} s were processed"] if cut else []


def _output_info(info: VideoInfo, frames: int, audio: bool) -> OutputInfo:
    """What ``FrameWriter`` made of ``info``'s video: even sides (odd ones padded)."""
    out_w, out_h = even_size(info.width, info.height)
    return OutputInfo(width=out_w, height=out_h, fps=info.fps, frames=frames,
                      padded=(out_w, out_h) != (info.width, info.height), sar=info.sar, has_audio=audio)


def _transcode(src: Path, dst: Path, info: VideoInfo, pipeline, *, preset: str, max_duration_s, telemetry_json,
               telemetry_csv, span: FrameSpan, **frame_kw) -> tuple[int, TelemetryRecorder, list[str]]:
    """Run the decoder, the frames and the encoder; return (frames, the recorder, decoder warnings)."""
    reader = FrameReader(src, info, max_duration_s=max_duration_s, i420=True, start_frame=span.first,
                         max_frames=span.decoded)
    writer = telemetry = None
    try:
        writer = FrameWriter(dst, width=info.width, height=info.height, fps=info.fps, preset=preset,
                             audio_src=src if span.audio and info.has_audio else None,
                             audio_copy=info.audio_codec == "aac", max_duration_s=max_duration_s,
                             on_written=reader.release, sar=info.sar)
        telemetry = TelemetryRecorder(fps=info.fps, json_path=telemetry_json, csv_path=telemetry_csv)
        keep_freed_memory()
        with _opencv_threads(VIDEO_OPENCV_THREADS):
            done = _annotate_frames(reader, pipeline, writer, telemetry, fps=info.fps, span=span, **frame_kw)
        warnings = list(reader.warnings)
        if done == 0:
            raise VideoError(f"no frame of {src.name} could be decoded")
        writer.close()
    except BaseException:
        for part in (reader.close, writer and writer.abort, telemetry and telemetry.abort):
            if part:
                part()   # nothing half-written is left behind
        raise
    reader.close()
    return done, telemetry, warnings


# mallopt's parameter numbers (glibc's malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


@functools.lru_cache(maxsize=1)
def keep_freed_memory() -> bool:
    """Let glibc keep freed frame-sized blocks for reuse (``VIDEO_MMAP_THRESHOLD_BYTES``,
    ``VIDEO_TRIM_THRESHOLD_BYTES``); once per process. False where the C library has no
    ``mallopt`` (not glibc) or refuses the values: nothing changes there."""
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    # the mmap threshold first: setting either fixes both (glibc stops adapting them)
    return (mallopt(_M_MMAP_THRESHOLD, VIDEO_MMAP_THRESHOLD_BYTES) == 1
            and mallopt(_M_TRIM_THRESHOLD, VIDEO_TRIM_THRESHOLD_BYTES) == 1)


@contextlib.contextmanager
def _opencv_threads(n: int):
    """Run the block with OpenCV's pool at ``n`` threads, then restore it (process-wide)."""
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


def _annotate_frames(reader, pipeline, writer, telemetry, *, hud_cfg, fps: float, total: int | None,
                     undistort, progress, should_cancel, span: FrameSpan) -> int:
    """Decode -> (undistort) -> pipeline -> HUD -> encode and record every frame; return the count."""
    hold = NumberHold(hud_cfg.numbers_hold_s, fps)
    next_call = 0.0
    done = 0
    for index, decoded in reader:
        now = time.perf_counter()
        if now >= next_call:
            next_call = now + CALLBACK_INTERVAL_S
            if should_cancel is not None and should_cancel():
                raise Cancelled("cancelled")
            if progress is not None:
                progress(done, total)
        frame = as_frame(decoded)   # the decoder's I420Frame as it is, a BGR array wrapped
        if undistort is not None:
            straight = undistort(frame.to_bgr())
            reader.release(frame.data)
            frame = frame.with_bgr(straight)
        result = pipeline.process(frame)
        text = hold(hud_text(result))
        if index < span.skipped:   # a segment's lead-in: tracked, never written
            reader.release(frame.data)
            continue
        draw_hud(frame, result, cfg=hud_cfg, text=text)
        telemetry.add(span.first + index, result)
        writer.write(frame)
        done += 1
    return done


def _hud_config(config: LaneConfig, inset: bool | None):
    """``config.hud`` with ``inset`` overriding its switch when given."""
    if inset is None or inset == config.hud.inset:
        return config.hud
    import dataclasses

    return dataclasses.replace(config.hud, inset=inset)


def annotate_clip(clip: Any, *, config: LaneConfig | None = None, inset: bool | None = None) -> Any:
    """Return ``clip`` with the lane, the HUD and the inset drawn on every frame (moviepy).

    For scripts that already edit with moviepy: the pipeline and the HUD on the clip's
    own RGB frames, with the clip's audio, duration and fps. The tracker follows the lane
    over time, so render the clip once, in order (``write_videofile``, ``iter_frames``);
    seeking back restarts the track. A convenience, not the product's path:
    ``annotate_video`` pipes the decoder's I420 frames through reused buffers with no
    colour conversion, several times cheaper a frame. moviepy is the caller's import.

    Parameters
    ----------
    clip : moviepy VideoClip
        Any clip with RGB frames and an ``fps`` (a ``VideoFileClip``, a subclip, ...).
    config : LaneConfig, optional
        Pipeline and HUD settings.
    inset : bool, optional
        Override ``config.hud.inset``.

    Returns
    -------
    moviepy VideoClip
        The annotated clip (``clip.image_transform``): same size, duration, fps and audio.
    """
    from .pipeline import LanePipeline

    config = config or LaneConfig()
    hud_cfg = _hud_config(config, inset)
    fps = float(getattr(clip, "fps", None) or 25.0)
    state: dict[str, Any] = {"pipeline": LanePipeline(config, fps=fps), "t": None, "out": None,
                             "hold": NumberHold(hud_cfg.numbers_hold_s, fps)}

    def annotate(get_frame, t: float) -> np.ndarray:
        if t == state["t"]:  # moviepy asks some frames twice (size, first frame): one step each
            return state["out"]
        if state["t"] is not None and t < state["t"]:   # seeking back: the track's past is gone
            state["pipeline"].reset()
        bgr = np.ascontiguousarray(get_frame(t)[..., 2::-1])      # RGB(A) -> BGR, a copy
        result = state["pipeline"].process(bgr)
        draw_hud(bgr, result, cfg=hud_cfg, text=state["hold"](hud_text(result)))
        state["t"], state["out"] = t, np.ascontiguousarray(bgr[..., ::-1])
        return state["out"]

    return clip.transform(annotate, apply_to=[])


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
    hud_cfg = _hud_config(config, inset)
    h, w = frame.shape[:2]
    undistort = _undistorter(camera, w, h)
    if undistort is not None:
        frame = undistort(frame)
    result = LanePipeline(config).process(frame)
    draw_hud(frame, result, cfg=hud_cfg)
    if not cv2.imwrite(str(dst), frame):
        raise ValueError(f"cannot write {dst} (use a .png or .jpg name in an existing folder)")
    return frame_record(0, 0.0, result)


def describe_camera(camera) -> str | None:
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
