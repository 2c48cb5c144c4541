"""One run of a job in a worker process: claim, fetch, annotate, publish, record.

The same code runs next to the web app (``SharedDisk``: work in the job's folder) and on
another machine (``HttpFiles``: a scratch folder, files over HTTP); ``web.transfer``
hides the difference. A video longer than ``SEGMENT_S`` is handed to ``web.segments``
instead: this run then only plans the segments, and the last segment to finish joins them.
"""

from __future__ import annotations

import logging
import os
import secrets
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .faults import JOB_DISK_FULL_MESSAGE, internal_error_message, is_disk_full, record_failure
from .jobs import JobFolder
from .lifetime import lease_owner
from .settings import data_paths
from .store import Job, JobStore
from .transfer import JobFiles, TransferError

log = logging.getLogger("lane.worker")

# Longest user-facing error message; the traceback goes to the log.
MAX_ERROR_CHARS = 300



class Beat:
    """Progress reported by the pipeline, written with a heartbeat by a thread of its own.

    ``write(done, total) -> bool`` is the store call; False means the run is not ours any
    more (deleted, failed elsewhere, taken over) and sets ``lost``. Callbacks come faster
    than the interval; only the latest numbers are written, a few small writes a second.
    """

    def __init__(self, store: JobStore, write: Callable[[int | None, int | None], bool], interval_s: float,
                 name: str):
        self.store, self.write, self.interval_s = store, write, interval_s
        self.lock = threading.Lock()
        self.done: int | None = None
        self.total: int | None = None
        self.stop, self.lost = threading.Event(), threading.Event()
        self.thread = threading.Thread(target=self._run, name=f"heartbeat-{name}", daemon=True)

    def update(self, done: int, total: int | None) -> None:
        with self.lock:
            self.done, self.total = done, total

    def latest(self) -> tuple[int | None, int | None]:
        with self.lock:
            return self.done, self.total

    def _run(self) -> None:
        try:
            while not self.stop.wait(self.interval_s):
                try:
                    if not self.write(*self.latest()):
                        self.lost.set()  # deleted by the user, or reclaimed after a stall: stop
                        return
                except Exception:  # a locked or busy database must not kill the run; retry next beat
                    log.exception("heartbeat write failed (%s)", self.thread.name)
        finally:
            self.store.close()  # this thread's connection (PostgreSQL)

    def __enter__(self) -> Beat:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop.set()
        self.thread.join(timeout=5)


def short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text[:MAX_ERROR_CHARS]


def check_camera(camera: Path | None, input_meta: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` (a message for the user) when the calibration cannot fit the video."""
    if camera is None or not input_meta.get("width") or not input_meta.get("height"):
        return
    from lane.geometry.calibration import CameraModel

    CameraModel.load(camera).matrix_for(int(input_meta["width"]), int(input_meta["height"]))


def failure_message(exc: Exception, job_id: str, settings: Mapping[str, Any]) -> str:
    """What the user reads for an unexpected failure: "disk full", or a reference to the log."""
    if is_disk_full(exc):
        log.error("job %s: failed, disk full: %s", job_id, exc)
        JobFolder.of(data_paths(settings)["jobs"], job_id).clear_attempt()  # frees space for the failure record
        return JOB_DISK_FULL_MESSAGE
    # the traceback goes to the log under the reference, never a numpy message to the user
    return internal_error_message(exc, f"job {job_id}", log)


def annotate_options(job: Job, settings: Mapping[str, Any], files: JobFiles, work: Path) -> dict[str, Any]:
    """The keyword arguments of ``annotate_video`` for this job (the camera fetched first).

    Raises ``ValueError`` when the stored config no longer validates.
    """
    from lane.config import LaneConfig

    options = job.options
    camera = files.fetch(job.id, JobFolder.CAMERA, work) if options.get("camera") is not None else None
    return {"config": LaneConfig.from_dict(options.get("config")), "camera": camera,
            "preset": options.get("preset") or settings["PRESET"], "inset": options.get("inset"),
            "display_name": job.input.get("filename"),   # theirs, not our stored name
            "camera_label": "uploaded calibration"}      # not a server path


def run_job(job_id: str, *, settings: Mapping[str, Any], store: JobStore, files: JobFiles,
            requeue: Callable[[str], None], enqueue_segment: Callable[[str, int], None],
            on_gone: Callable[[str], None]) -> None:
    """Process one job: claim it, annotate the video (or split it), record the result.

    Never raises for a failing video: the job becomes ``failed`` with a short message
    and the traceback is logged, so the worker goes on with the next job. A shutdown
    (``KeyboardInterrupt`` from the consumer) puts the job back in the queue.
    ``on_gone(job_id)`` removes what a run wrote for a job deleted meanwhile.
    """
    from . import segments

    # the lease names this consumer and job process, so either dying hands the job back at once
    lease = f"{lease_owner()}{os.getpid()}:{secrets.token_hex(8)}"
    job = store.claim(job_id, lease)
    if job is None:
        log.info("job %s: not queued any more (deleted, or already taken); skipped", job_id)
        return
    if job.segments or segments.should_split(job, settings):
        segments.advance(job, lease, settings=settings, store=store, files=files,
                         enqueue_segment=enqueue_segment, on_gone=on_gone)
        return
    write = lambda done, total: store.heartbeat(job_id, lease, frames_done=done, frames_total=total)  # noqa: E731
    log.info("job %s: started (attempt %d)", job_id, job.attempts)
    try:
        with Beat(store, write, settings["PROGRESS_INTERVAL_S"], job_id[:8]) as beat:
            _annotate_whole(job, lease, settings=settings, store=store, files=files, beat=beat, on_gone=on_gone)
    except KeyboardInterrupt:
        # the consumer is shutting down: hand the job back so the next start runs it
        log.warning("job %s: interrupted by shutdown; queued again", job_id)
        if store.release(job_id, lease):
            requeue(job_id)
        raise
    except TransferError as exc:
        log.error("job %s: failed: %s", job_id, exc)
        store.fail(job_id, lease, f"could not move the files between the web app and the worker: {short(exc)}")
    except Exception as exc:  # a bug, a broken encoder, a full disk: this job fails, the worker lives on
        record_failure(store, job_id, lease, failure_message(exc, job_id, settings),
                       data_dir=data_paths(settings)["root"])


def _annotate_whole(job: Job, lease: str, *, settings, store: JobStore, files: JobFiles, beat: Beat,
                    on_gone) -> None:
    from lane.annotate import Cancelled, annotate_video
    from lane.io.video import VideoError

    with files.workspace(job.id) as work:
        folder = JobFolder(work)
        folder.clear_attempt()  # a retry starts clean: no .part files of a killed attempt
        try:  # checked at upload; the schema may have changed since, or the file been replaced
            kwargs = annotate_options(job, settings, files, work)
            check_camera(kwargs["camera"], job.input)
        except ValueError as exc:
            record_failure(store, job.id, lease, f"bad options: {short(exc)}")
            return
        src = files.fetch(job.id, JobFolder.INPUT, work)
        if src is None:
            raise VideoError("the uploaded video is gone")
        try:
            summary = annotate_video(src, folder.video, telemetry_json=folder.telemetry_json,
                                     telemetry_csv=folder.telemetry_csv, progress=beat.update,
                                     should_cancel=beat.lost.is_set, max_duration_s=settings["MAX_DURATION_S"],
                                     **kwargs)
        except KeyboardInterrupt:
            folder.clear_attempt()  # a shutdown leaves no partial output (the job is queued again)
            raise
        except Cancelled:
            log.info("job %s: stopped (deleted or taken over)", job.id)
            if store.get(job.id) is None:
                on_gone(job.id)  # the DELETE may have raced our writes
            return
        except VideoError as exc:
            # the user's file: say what is wrong with it, no traceback needed
            log.warning("job %s: failed: %s", job.id, exc)
            record_failure(store, job.id, lease, short(exc))
            return
        for name in JobFolder.RESULTS:
            files.publish(job.id, name, work)
    done, _ = beat.latest()
    if not store.finish(job.id, lease, summary=summary, frames_done=done):
        log.info("job %s: finished but no longer ours (deleted?)", job.id)
        if store.get(job.id) is None:
            on_gone(job.id)
        return
    log.info("job %s: done (%s frames)", job.id, done)
