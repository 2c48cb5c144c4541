"""The queue (a huey instance, SQLite or Redis) and the job function its workers run.

The web process builds the same queue to enqueue and count; only worker processes run
``run_job``. Nothing here imports Flask or request state, and ``lane.annotate`` is
imported inside the job so the web process never loads the pipeline.
"""

from __future__ import annotations

import logging
import secrets
import shutil
import signal
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from huey import RedisHuey, SqliteHuey
from huey.api import Huey, TaskWrapper

from .settings import data_paths
from .store import JobStore

log = logging.getLogger("lane.worker")

# A running job writes progress and heartbeat every PROGRESS_INTERVAL_S (settings).
# Progress callbacks come faster; only the latest numbers are written, so the database
# sees a few small writes a second whatever the frame rate.
# Longest user-facing error message; the traceback goes to the log.
MAX_ERROR_CHARS = 300

# File names inside a job's folder (the folder is named by the job id, never by the client).
INPUT_NAME = "input"
VIDEO_NAME = "output.mp4"
TELEMETRY_JSON = "telemetry.json"
TELEMETRY_CSV = "telemetry.csv"
CAMERA_NAME = "camera.json"


@dataclass(frozen=True)
class JobQueue:
    """A huey instance with the one task it runs."""

    huey: Huey
    process_job: TaskWrapper
    backend: str  # "sqlite" or "redis"

    def enqueue(self, job_id: str) -> None:
        self.process_job(job_id)

    def depth(self) -> int:
        """Tasks waiting in the queue (not counting the ones being run)."""
        return self.huey.pending_count()

    def pending_job_ids(self) -> set[str]:
        return {t.args[0] for t in self.huey.pending() if t.args}


def make_huey(settings: Mapping[str, Any]) -> tuple[Huey, str]:
    """Return the huey instance the settings ask for, and its backend name."""
    url = settings["QUEUE"]
    name = settings["QUEUE_NAME"]
    if not url:
        path = data_paths(settings)["queue"]
        path.parent.mkdir(parents=True, exist_ok=True)
        # results=False: job results live in the job store, not in the queue
        return SqliteHuey(name, filename=str(path), results=False), "sqlite"
    if url.startswith(("redis://", "rediss://", "unix://")):
        return RedisHuey(name, url=url, results=False), "redis"
    raise ValueError(f"QUEUE must be empty (SQLite in the data dir) or a redis:// URL, not {url!r}")


def job_dir(settings: Mapping[str, Any], job_id: str) -> Path:
    return data_paths(settings)["jobs"] / job_id


def remove_job_files(settings: Mapping[str, Any], job_id: str) -> None:
    folder = job_dir(settings, job_id)
    # the id comes from our own store, but never let a path step out of the jobs folder
    if folder.parent != data_paths(settings)["jobs"] or job_id in (".", ".."):
        raise ValueError(f"bad job id {job_id!r}")
    shutil.rmtree(folder, ignore_errors=True)


def make_queue(settings: Mapping[str, Any]) -> JobQueue:
    """Build the queue and register the job task on it (same code for SQLite and Redis)."""
    huey, backend = make_huey(settings)
    store = JobStore(data_paths(settings)["db"])
    frozen = dict(settings)

    def process_job(job_id: str) -> None:
        run_job(job_id, settings=frozen, store=store, requeue=lambda jid: queue.enqueue(jid))

    task = huey.task(name="process_job")(process_job)
    huey.on_startup(name="die_with_consumer")(die_with_parent)
    queue = JobQueue(huey=huey, process_job=task, backend=backend)
    return queue


def die_with_parent() -> None:
    """Make this job process die when its consumer dies (Linux; elsewhere a no-op).

    Without it a job process outlives a killed consumer and goes on taking jobs,
    unsupervised. Dying instead leaves its job with a stale heartbeat, which the next
    worker retries.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL)
    except (OSError, AttributeError):
        pass  # not Linux: the stale-heartbeat path still recovers the job


class _Progress:
    """Latest progress reported by the pipeline, written out by the heartbeat thread."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.done: int | None = None
        self.total: int | None = None

    def update(self, done: int, total: int | None) -> None:
        with self.lock:
            self.done, self.total = done, total

    def latest(self) -> tuple[int | None, int | None]:
        with self.lock:
            return self.done, self.total


def _heartbeat(store: JobStore, job_id: str, lease: str, progress: _Progress,
               stop: threading.Event, lost: threading.Event, interval_s: float) -> None:
    """Write progress and liveness until stopped; flag ``lost`` when the job was taken away."""
    while not stop.wait(interval_s):
        done, total = progress.latest()
        try:
            if not store.heartbeat(job_id, lease, frames_done=done, frames_total=total):
                lost.set()  # deleted by the user, or reclaimed after a stall: stop working on it
                return
        except Exception:  # a locked or busy database must not kill the run; retry next beat
            log.exception("job %s: heartbeat write failed", job_id)


def _short(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text[:MAX_ERROR_CHARS]


def run_job(job_id: str, *, settings: Mapping[str, Any], store: JobStore, requeue) -> None:
    """Process one job: claim it, annotate the video, record the result.

    Never raises for a failing video: the job becomes ``failed`` with a short message
    and the traceback is logged, so the worker goes on with the next job. A shutdown
    (``KeyboardInterrupt`` from the consumer) puts the job back in the queue.
    """
    lease = secrets.token_hex(8)
    job = store.claim(job_id, lease)
    if job is None:
        log.info("job %s: not queued any more (deleted, or already taken); skipped", job_id)
        return
    folder = job_dir(settings, job_id)
    progress = _Progress()
    stop, lost = threading.Event(), threading.Event()
    beat = threading.Thread(target=_heartbeat, name=f"heartbeat-{job_id[:8]}", daemon=True,
                            args=(store, job_id, lease, progress, stop, lost, settings["PROGRESS_INTERVAL_S"]))
    beat.start()
    log.info("job %s: started (attempt %d)", job_id, job.attempts)
    try:
        from lane.annotate import Cancelled, annotate_video
        from lane.config import LaneConfig
        from lane.io.video import VideoError

        options = job.options
        camera = folder / CAMERA_NAME if options.get("camera") is not None else None
        try:
            config = LaneConfig.from_dict(options.get("config"))
        except ValueError as exc:  # checked at upload; the config schema may have changed since
            store.fail(job_id, lease, f"bad options: {_short(exc)}")
            return
        try:
            summary = annotate_video(
                folder / INPUT_NAME, folder / VIDEO_NAME,
                config=config,
                camera=camera,
                preset=options.get("preset") or settings["PRESET"],
                inset=options.get("inset"),
                telemetry_json=folder / TELEMETRY_JSON,
                telemetry_csv=folder / TELEMETRY_CSV,
                progress=progress.update,
                should_cancel=lost.is_set,
                max_duration_s=settings["MAX_DURATION_S"],
                display_name=job.input.get("filename"),   # theirs, not our stored name
                camera_label="uploaded calibration",      # not a server path
            )
        except Cancelled:
            log.info("job %s: stopped (deleted or taken over)", job_id)
            if store.get(job_id) is None:
                remove_job_files(settings, job_id)  # the DELETE may have raced our writes
            return
        except VideoError as exc:
            # the user's file: say what is wrong with it, no traceback needed
            log.warning("job %s: failed: %s", job_id, exc)
            store.fail(job_id, lease, _short(exc))
            return
        done, _ = progress.latest()
        if not store.finish(job_id, lease, summary=summary, frames_done=done):
            log.info("job %s: finished but no longer ours (deleted?)", job_id)
            if store.get(job_id) is None:
                remove_job_files(settings, job_id)
            return
        log.info("job %s: done (%s frames)", job_id, done)
    except KeyboardInterrupt:
        # the consumer is shutting down: hand the job back so the next start runs it
        log.warning("job %s: interrupted by shutdown; queued again", job_id)
        if store.release(job_id, lease):
            requeue(job_id)
        raise
    except Exception as exc:  # a bug, a broken encoder, a calibration that does not fit: this job
        # fails with a short reason, the traceback goes to the log, the worker lives on
        log.exception("job %s: failed", job_id)
        store.fail(job_id, lease, f"processing failed: {_short(exc)}")
    finally:
        stop.set()
        beat.join(timeout=5)


def reclaim_stale_jobs(store: JobStore, queue: JobQueue, settings: Mapping[str, Any]) -> None:
    """Re-queue (once) or fail runs whose worker stopped sending heartbeats."""
    requeued, failed = store.reclaim_stale(lease_s=settings["JOB_LEASE_S"])
    for job_id in requeued:
        log.warning("job %s: its worker stopped responding; queued again", job_id)
        queue.enqueue(job_id)
    for job_id in failed:
        log.error("job %s: its worker stopped responding twice; marked failed", job_id)


def enqueue_orphans(store: JobStore, queue: JobQueue) -> int:
    """Enqueue queued jobs that have no task in the queue (queue file lost, crash mid-upload)."""
    waiting = queue.pending_job_ids()
    jobs, _ = store.recent(limit=10_000)
    orphans = [j.id for j in jobs if j.status == "queued" and j.id not in waiting]
    for job_id in orphans:
        queue.enqueue(job_id)  # a duplicate is harmless: the second claim finds it not queued
    return len(orphans)


def remove_expired(store: JobStore, settings: Mapping[str, Any], now: float | None = None) -> int:
    """Delete finished jobs past the retention time, and stray files, from the data dir."""
    now = time.time() if now is None else now
    expired = store.expired(older_than_s=settings["RETENTION_HOURS"] * 3600, now=now)
    for job_id in expired:
        store.delete(job_id)
        remove_job_files(settings, job_id)
    paths = data_paths(settings)
    known = store.all_ids()
    grace = 3600  # an upload is written before its record: leave young folders alone
    for folder in paths["jobs"].iterdir() if paths["jobs"].is_dir() else ():
        if folder.name not in known and folder.stat().st_mtime < now - grace:
            shutil.rmtree(folder, ignore_errors=True)
    for stray in paths["tmp"].iterdir() if paths["tmp"].is_dir() else ():
        if stray.stat().st_mtime < now - 24 * 3600:
            stray.unlink(missing_ok=True)
    return len(expired)
