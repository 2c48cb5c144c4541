"""The queue (a huey instance, SQLite or Redis) and the job function its workers run.

The web process builds the same queue to enqueue and count; only worker processes run
the tasks: ``process_job`` (``web.jobrun.run_job``) and ``process_segment`` (one segment
of a split video, ``web.segments.run_segment``). Nothing here imports Flask or request state, and ``lane.annotate`` is
imported inside the job so the web process never loads the pipeline.
"""

from __future__ import annotations

import logging
import shutil
import signal
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from huey import RedisHuey, SqliteHuey
from huey.api import Huey, TaskWrapper
from redis import ConnectionPool

from .jobrun import run_job
from .jobs import JobFolder, JobStatus
from .settings import data_paths
from .store import JobStore, open_store
from .transfer import job_files

log = logging.getLogger("lane.worker")
# Redis client limits, s: connecting, and any one reply.
REDIS_CONNECT_TIMEOUT_S, REDIS_SOCKET_TIMEOUT_S = 2.0, 5.0

__all__ = ["JobQueue", "enqueue_orphans", "make_queue", "reclaim_stale_jobs", "remove_expired", "remove_job_files"]

@dataclass(frozen=True)
class JobQueue:
    """A huey instance with the one task it runs."""

    huey: Huey
    process_job: TaskWrapper
    process_segment: TaskWrapper
    backend: str  # "sqlite" or "redis"

    def enqueue(self, job_id: str) -> None:
        self.process_job(job_id)

    def enqueue_segment(self, job_id: str, idx: int) -> None:
        self.process_segment(job_id, idx)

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
        # bounded waits: a hung or unreachable Redis is an error within seconds, never a hung
        # request (the socket timeout must outlast huey's 1 s blocking read)
        pool = ConnectionPool.from_url(url, socket_connect_timeout=REDIS_CONNECT_TIMEOUT_S,
                                       socket_timeout=REDIS_SOCKET_TIMEOUT_S)
        return RedisHuey(name, connection_pool=pool, results=False), "redis"
    raise ValueError(f"QUEUE must be empty (SQLite in the data dir) or a redis:// URL, not {url!r}")


def remove_job_files(settings: Mapping[str, Any], job_id: str) -> None:
    # the id comes from our own store, but never let a path step out of the jobs folder
    shutil.rmtree(JobFolder.of(data_paths(settings)["jobs"], job_id).root, ignore_errors=True)


def make_queue(settings: Mapping[str, Any]) -> JobQueue:
    """Build the queue and register the job tasks on it (same code for SQLite and Redis)."""
    huey, backend = make_huey(settings)
    store = open_store(settings)
    frozen = dict(settings)
    files = job_files(frozen) if not frozen.get("SERVER_URL") or frozen.get("WORKER_TOKEN") else None

    def on_gone(job_id: str) -> None:
        if files is not None and not files.remote:
            remove_job_files(frozen, job_id)

    def process_job(job_id: str) -> None:
        run_job(job_id, settings=frozen, store=store, files=_need(files), requeue=lambda jid: queue.enqueue(jid),
                enqueue_segment=lambda jid, idx: queue.enqueue_segment(jid, idx), on_gone=on_gone)

    def process_segment(job_id: str, idx: int) -> None:
        from .segments import run_segment

        run_segment(job_id, idx, settings=frozen, store=store, files=_need(files),
                    enqueue_segment=lambda jid, i: queue.enqueue_segment(jid, i), on_gone=on_gone)

    task = huey.task(name="process_job")(process_job)
    segment_task = huey.task(name="process_segment")(process_segment)
    huey.on_startup(name="die_with_consumer")(die_with_parent)
    queue = JobQueue(huey=huey, process_job=task, process_segment=segment_task, backend=backend)
    return queue


def _need(files):
    if files is None:
        raise ValueError("SERVER_URL is set but WORKER_TOKEN is not: the web app needs it from workers")
    return files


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


def reclaim_stale_jobs(store: JobStore, queue: JobQueue, settings: Mapping[str, Any]) -> None:
    """Re-queue (once) or fail runs (and segments) whose worker stopped sending heartbeats."""
    requeued, failed = store.reclaim_stale(lease_s=settings["JOB_LEASE_S"])
    for job_id in requeued:
        log.warning("job %s: its worker stopped responding; queued again", job_id)
        queue.enqueue(job_id)
    for job_id in failed:
        log.error("job %s: its worker stopped responding twice; marked failed", job_id)
    segments, failed = store.reclaim_stale_segments(lease_s=settings["JOB_LEASE_S"])
    for job_id, idx in segments:
        log.warning("job %s: the worker of segment %d stopped responding; queued again", job_id, idx)
        queue.enqueue_segment(job_id, idx)
    for job_id in failed:
        log.error("job %s: a segment's worker stopped responding twice; marked failed", job_id)


def enqueue_orphans(store: JobStore, queue: JobQueue) -> int:
    """Enqueue queued jobs and segments that have no task in the queue (queue lost, crash mid-upload)."""
    pending = [tuple(t.args) for t in queue.huey.pending() if t.args]
    waiting = {args[0] for args in pending if len(args) == 1}
    orphans = [i for i in store.ids_with_status(JobStatus.QUEUED) if i not in waiting]
    for job_id in orphans:
        queue.enqueue(job_id)  # a duplicate is harmless: the second claim finds it not queued
    segments = [s for s in store.queued_segments() if s not in {a for a in pending if len(a) == 2}]
    for job_id, idx in segments:
        queue.enqueue_segment(job_id, idx)
    return len(orphans) + len(segments)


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
