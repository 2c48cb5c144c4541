"""Taking in an upload: options, storage under a generated id, content checks, enqueue.

Every upload is hostile. The file is stored as ``<data>/jobs/<random id>/input``; the
client's file name is only kept, cleaned, as metadata. What the file is gets decided by
opening it with ffmpeg (``lane.io.video.probe_video``), never by its name or content type.

Status codes (the API's error table)
    400 ``no_file`` / ``empty_file`` / ``bad_options``
    415 ``unsupported_media_type``: ffmpeg cannot open it as a video: random bytes, a
        still image, an audio-only file, an MP4 truncated before its index (``moov``)
    422 ``no_decodable_frames``: it opens as a video but not one frame decodes (e.g. an
        MP4 whose header survived and whose frame data did not); ``too_long``; ``too_small``
        (a side under ``MIN_SIDE_PX``)
    507 ``insufficient_storage``: the data dir's disk is full (nothing is kept)
    503 ``queue_full`` / ``queue_unavailable``
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import subprocess
import tempfile
import threading
import unicodedata
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from flask import Request, current_app
from werkzeug.datastructures import FileStorage
from werkzeug.utils import secure_filename

from .errors import DISK_FULL_MESSAGE, ApiError, is_disk_full
from .jobs import JobFolder, JobStatus
from .services import Services
from .store import Job
from .tasks import remove_job_files

log = logging.getLogger("lane.web")

OPTION_KEYS = ("inset", "preset", "camera", "config")
MAX_NAME_CHARS = 120
# Opening a file and decoding one frame takes well under a second; a file that needs
# longer is treated as undecodable rather than holding a request thread.
DECODE_CHECK_TIMEOUT_S = 20.0
# Smallest accepted frame side, px: below it there is no road to measure in a dash-cam
# picture (the pipeline itself runs on any size from 1x1; this keeps users from waiting
# for a result that cannot mean anything). 422 ``too_small`` names it.
MIN_SIDE_PX = 64
# ffmpeg probes and decode checks run at once, at most (2 cores: more only queue for CPU);
# an upload waits this long for its turn before it is answered 503 busy, s.
PROBE_CONCURRENCY = 2
PROBE_WAIT_S = 60.0


class UploadGate:
    """Bounds on uploads in progress (each holds a server thread) and on probes at once."""

    def __init__(self, settings: Mapping[str, Any]):
        self.slots = threading.BoundedSemaphore(min(settings["MAX_UPLOADS"], max(1, settings["THREADS"] // 2)))
        self.probes = threading.BoundedSemaphore(PROBE_CONCURRENCY)

    @contextmanager
    def upload(self) -> Iterator[None]:
        """Hold an upload slot; 503 ``busy`` at once (before the body is read) when none is free."""
        if not self.slots.acquire(blocking=False):
            raise ApiError(503, "busy", "too many uploads at once; try again in a few seconds", {"Retry-After": "5"})
        try:
            yield
        finally:
            self.slots.release()

    @contextmanager
    def probe(self) -> Iterator[None]:
        if not self.probes.acquire(timeout=PROBE_WAIT_S):
            raise ApiError(503, "busy", "too many uploads are being checked; try again in a minute",
                           {"Retry-After": "30"})
        try:
            yield
        finally:
            self.probes.release()


class UploadRequest(Request):
    """A request whose uploaded files are spooled inside the data folder.

    Werkzeug's default puts large uploads in the system temp folder; ours go to
    ``<data>/tmp`` so a 1 GiB upload never fills another disk, and can be hard-linked
    into the job's folder instead of copied.
    """

    def _get_file_stream(self, total_content_length, content_type, filename=None, content_length=None):
        tmp_dir = current_app.extensions["lane"].tmp_dir
        spool = tempfile.NamedTemporaryFile("wb+", dir=tmp_dir, prefix="upload-", suffix=".part")
        self.__dict__.setdefault("_spools", []).append(spool)
        return spool

    def close(self) -> None:
        """Also remove the spooled files of a body whose parsing failed (a full disk, a cut
        connection): Flask calls this at the end of every request."""
        super().close()
        for spool in self.__dict__.pop("_spools", []):
            try:
                spool.close()
            except OSError:
                pass  # already gone


def clean_filename(raw: str | None) -> dict[str, str]:
    """Return the client's name as metadata: readable (Unicode kept) and an ASCII fallback.

    Only the last path component survives (``../../x.mp4`` -> ``x.mp4``, ``C:\\a\\b.mp4``
    -> ``b.mp4``); control characters are dropped. The name is never used as a path.
    """
    name = (raw or "").replace("\\", "/").rsplit("/", 1)[-1]
    name = "".join(ch for ch in unicodedata.normalize("NFC", name)
                   if not unicodedata.category(ch).startswith("C"))
    name = " ".join(name.split()).lstrip(". ")[:MAX_NAME_CHARS] or "video"
    ascii_name = secure_filename(name)
    suffix = secure_filename(Path(name).suffix.lstrip("."))
    if not ascii_name or ascii_name == suffix:  # nothing readable was left of the stem
        ascii_name = "video" + (f".{suffix}" if suffix else "")
    return {"filename": name, "ascii_filename": ascii_name}


def parse_options(text: str | None) -> dict[str, Any]:
    """Validate the ``options`` form field (a JSON object) and return it normalised.

    Keys: ``inset`` (bool), ``preset`` (x264 preset), ``camera`` (calibration JSON from
    ``python -m lane calibrate``), ``config`` (a ``lane.config.LaneConfig`` mapping: region
    override and tuning). Anything else is a 400 naming the key.
    """
    if text is None or not text.strip():
        return {}
    try:
        options = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ApiError(400, "bad_options", f"`options` is not valid JSON: {exc.msg} at position {exc.pos}") from exc
    if not isinstance(options, dict):
        raise ApiError(400, "bad_options", "`options` must be a JSON object")
    unknown = sorted(set(options) - set(OPTION_KEYS))
    if unknown:
        raise ApiError(400, "bad_options",
                       f"unknown key(s) in `options`: {', '.join(unknown)} (known: {', '.join(OPTION_KEYS)})")
    out: dict[str, Any] = {}
    if options.get("inset") is not None:
        if not isinstance(options["inset"], bool):
            raise ApiError(400, "bad_options", "`options.inset` must be true or false")
        out["inset"] = options["inset"]
    if options.get("preset") is not None:
        from lane.io.video import X264_PRESETS

        if options["preset"] not in X264_PRESETS:
            raise ApiError(400, "bad_options", f"`options.preset` must be one of {', '.join(X264_PRESETS)}")
        out["preset"] = options["preset"]
    if options.get("config") is not None:
        from lane.config import LaneConfig  # validation only: the job builds its own

        try:
            out["config"] = LaneConfig.from_dict(options["config"]).to_dict()
        except ValueError as exc:
            raise ApiError(400, "bad_options", f"`options.config`: {exc}") from exc
    if options.get("camera") is not None:
        from lane.geometry.calibration import CameraModel

        if not isinstance(options["camera"], dict):
            raise ApiError(400, "bad_options", "`options.camera` must be a calibration JSON object")
        try:
            out["camera"] = CameraModel.from_dict(options["camera"], where="`options.camera`").to_dict()
        except ValueError as exc:
            raise ApiError(400, "bad_options", str(exc)) from exc
    return out


def _store_upload(upload: FileStorage, dst: Path) -> int:
    """Put the uploaded file at ``dst``; return its size in bytes."""
    stream = upload.stream
    name = getattr(stream, "name", None)
    if isinstance(name, str) and os.path.isfile(name):
        # the request spooled it into our tmp folder: a hard link avoids copying a 1 GiB file
        stream.flush()
        try:
            os.link(name, dst)
            return dst.stat().st_size
        except OSError:
            pass  # another file system or no hard links: copy instead
    upload.save(dst)
    return dst.stat().st_size


def _first_frame_decodes(path: Path, container: str) -> bool:
    from lane.io.probe import ffmpeg_exe, input_options

    # the container the probe found, pinned: the check reads the file as the job will
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", *input_options(container), "-i", str(path),
           "-map", "0:v:0", "-frames:v", "1", "-f", "framecrc", "-"]
    try:
        proc = subprocess.run(cmd, capture_output=True, timeout=DECODE_CHECK_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return False
    frames = [ln for ln in proc.stdout.decode("utf-8", "replace").splitlines() if ln and not ln.startswith("#")]
    return len(frames) >= 1


def _describe(path: Path, display_name: str, max_duration_s: float) -> dict[str, Any]:
    """Open the stored file; return its metadata or raise the matching ApiError."""
    from lane.io.probe import VideoError, probe_video

    try:
        info = probe_video(path)
    except VideoError as exc:
        message = str(exc)
        # lane.io.video names the file by its stored name; the user knows it by theirs
        if message.startswith(JobFolder.INPUT):
            message = display_name + message[len(JobFolder.INPUT):]
        raise ApiError(415, "unsupported_media_type", message) from exc
    if min(info.width, info.height) < MIN_SIDE_PX:
        raise ApiError(422, "too_small", f"{display_name} is {info.width}x{info.height} px; videos must be at "
                                         f"least {MIN_SIDE_PX} px on each side")
    if not _first_frame_decodes(path, info.container):
        raise ApiError(422, "no_decodable_frames",
                       f"{display_name} looks like a video ({info.codec}) but not one frame of it decodes")
    if info.duration_s is not None and info.duration_s > max_duration_s:
        raise ApiError(422, "too_long",
                       f"{display_name} lasts {info.duration_s:.0f} s; the limit is {max_duration_s:.0f} s")
    return info.to_dict()


def _check_camera_fits(options: Mapping[str, Any], meta: Mapping[str, Any]) -> None:
    if options.get("camera") is None:
        return
    from lane.geometry.calibration import CameraModel

    try:
        CameraModel.from_dict(options["camera"]).matrix_for(meta["width"], meta["height"])
    except ValueError as exc:
        raise ApiError(400, "bad_options", f"`options.camera` does not fit this video: {exc}") from exc


def accept_upload(upload: FileStorage | None, options_text: str | None, *,
                  settings: Mapping[str, Any], services: Services, gate: UploadGate) -> Job:
    """Check an upload, store it under a new job id and enqueue the job."""
    if upload is None:
        raise ApiError(400, "no_file", "no file: send the video as the multipart/form-data field `video`")
    options = parse_options(options_text)
    if services.store.count(JobStatus.QUEUED) >= settings["MAX_QUEUED"]:
        raise ApiError(503, "queue_full", "too many videos are waiting; try again in a minute",
                       {"Retry-After": "60"})
    names = clean_filename(upload.filename)
    job_id = secrets.token_urlsafe(16)
    job_folder = JobFolder.of(services.jobs_dir, job_id)
    job_folder.root.mkdir(parents=False, exist_ok=False)
    try:
        size = _store_upload(upload, job_folder.input)
        if size == 0:
            raise ApiError(400, "empty_file", f"{names['filename']} is empty (0 bytes)")
        if size > settings["MAX_UPLOAD_BYTES"]:
            # the request limit allows for the multipart envelope; the file itself may not
            raise ApiError(413, "too_large", f"{names['filename']} is {size} bytes; the limit is "
                                             f"{settings['MAX_UPLOAD_BYTES']} bytes")
        with gate.probe():
            meta = _describe(job_folder.input, names["filename"], settings["MAX_DURATION_S"])
        _check_camera_fits(options, meta)
        if "camera" in options:
            job_folder.camera.write_text(json.dumps(options["camera"]), encoding="utf-8")
        input_meta = {**names, "size": size, "content_type": upload.mimetype or None,
                      "duration": meta["duration_s"], "fps": meta["fps"], "width": meta["width"],
                      "height": meta["height"], "frame_count": meta["frame_count"], "codec": meta["codec"],
                      "has_audio": meta["has_audio"], "rotation": meta["rotation"],
                      "variable_fps": meta["variable_fps"], "audio_codec": meta["audio_codec"]}
        frames_total = meta["frame_count"]
        if frames_total is not None:
            frames_total = min(frames_total, int(settings["MAX_DURATION_S"] * meta["fps"]) + 1)
        job = services.store.create(job_id, input_meta=input_meta, options=options, frames_total=frames_total)
    except BaseException:
        remove_job_files(settings, job_id)
        raise
    try:
        services.queue.enqueue(job_id)
    except Exception as exc:  # Redis down or the queue file unwritable: the upload cannot be kept
        log.exception("could not enqueue job %s", job_id)
        remove_job_files(settings, job_id)  # first: frees the space a full disk needs for the delete
        services.store.delete(job_id)
        if is_disk_full(exc):
            raise ApiError(507, "insufficient_storage", DISK_FULL_MESSAGE) from exc
        raise ApiError(503, "queue_unavailable", "the job queue is not reachable; try again later",
                       {"Retry-After": "30"}) from exc
    return job
