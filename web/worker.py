"""The worker process: a huey consumer running jobs, plus periodic maintenance.

``python -m web.worker [--data-dir DIR] [--workers N] [--queue URL] [--database-url URL]
[--server-url URL]`` runs one on its own; ``python app.py`` starts one next to the web
server. On another machine it needs the Redis queue, the PostgreSQL job store, the web
app's URL and ``LANE_WORKER_TOKEN``; its data dir is then only scratch (files go over
HTTP, ``web.transfer``), see docs/deployment.md. SIGTERM stops it at once: running jobs are
interrupted and put back in the queue, so the next start processes them. SIGINT (Ctrl-C)
lets running jobs finish first; a second Ctrl-C stops at once.

Maintenance (in the consumer's main process, not in the job processes):
writes this worker's heartbeat (read by ``/api/health``), re-queues or fails jobs whose
worker died, and deletes jobs past the retention time.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import secrets
import shutil
import socket
import sys
import time
from collections.abc import Mapping
from typing import Any

from huey.consumer import Consumer, Scheduler

from .faults import ensure_reserve
from .lifetime import EXIT_LOCKED, DataDirBusy, DataDirLock, lease_owner
from .settings import WORKER_BEAT_S, ensure_data_dir, load_settings
from .store import JobStore, open_store
from .tasks import JobQueue, die_with_parent, enqueue_orphans, make_queue, reclaim_stale_jobs, remove_expired

log = logging.getLogger("lane.worker")

# Longest pause between two looks at an empty SQLite queue, s (Redis blocks instead).
POLL_MAX_S = 1.0
# Expired jobs are looked for this often, s (retention is counted in hours).
CLEANUP_EVERY_S = 600.0
# Queued jobs without a task in the queue (a Redis restarted empty) are looked for this often, s.
ORPHANS_EVERY_S = 15.0
# How long a stopping consumer waits for its interrupted job processes to hand their jobs back and
# remove their partial files, s (huey waits 1 s; they die with the consumer). Below the app's
# WORKER_STOP_TIMEOUT_S, so app.py never has to kill the worker meanwhile.
JOB_STOP_WAIT_S = 12.0


class Maintenance:
    """Periodic upkeep, run by the consumer's main loop between its own checks.

    It runs in the main thread on purpose: huey forks job processes from that thread,
    and a fork while another thread is inside an SQLite transaction would leave the
    child believing the database is locked forever.
    """

    def __init__(self, store: JobStore, queue: JobQueue, settings: Mapping[str, Any], processes: int):
        self.store, self.queue, self.settings = store, queue, settings
        self.processes = processes
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(3)}"
        self.started_at = time.time()
        self.next_beat = 0.0
        self.next_cleanup = 0.0
        self.next_orphans = time.monotonic() + ORPHANS_EVERY_S  # run_worker did it at start

    def tick(self) -> None:
        now = time.monotonic()
        if now < self.next_beat:
            return
        self.next_beat = now + WORKER_BEAT_S
        # one failing step (database busy, Redis briefly away) must not stop the consumer
        try:
            self.store.beat_worker(self.worker_id, pid=os.getpid(), host=socket.gethostname(),
                                   processes=self.processes, started_at=self.started_at)
            reclaim_stale_jobs(self.store, self.queue, self.settings)
            if not self.settings.get("DATABASE_URL"):  # the job store is SQLite on this disk
                ensure_reserve(self.settings["DATA_DIR"])  # room to record failures when it is full
            if now >= self.next_orphans:
                self.next_orphans = now + ORPHANS_EVERY_S
                orphans = enqueue_orphans(self.store, self.queue)
                if orphans:
                    log.warning("queued %d job(s) that had lost their task (queue restarted?)", orphans)
            # a worker without the web app's disk leaves retention to the web app (web.internal)
            if now >= self.next_cleanup and not self.settings.get("SERVER_URL"):
                self.next_cleanup = now + CLEANUP_EVERY_S
                removed = remove_expired(self.store, self.settings)
                if removed:
                    log.info("removed %d job(s) past the retention time", removed)
        except Exception:
            log.exception("maintenance step failed; trying again shortly")
        finally:
            # no queue connection may be open when huey forks a replacement job process
            self.queue.huey.storage.close()

    def hand_back(self, job_pid: int) -> None:
        """Requeue the running jobs of this consumer's dead job process ``job_pid``."""
        try:
            requeued, failed = self.store.requeue_owned(f"{lease_owner(os.getpid())}{job_pid}:")
            for job_id in requeued:
                log.warning("job %s: its job process %d died; queued again", job_id, job_pid)
                self.queue.enqueue(job_id)
            for job_id in failed:
                log.error("job %s: its job process died twice; marked failed", job_id)
        except Exception:  # the lease recovers it later
            log.exception("could not hand back the jobs of job process %d", job_pid)
        finally:
            self.queue.huey.storage.close()

    def stop(self) -> None:
        try:
            self.store.remove_worker(self.worker_id)
        except Exception:  # shutting down anyway; the row ages out of /api/health by itself
            log.exception("could not remove the worker heartbeat")


class _Scheduler(Scheduler):
    """huey's scheduler process, made to die with the consumer like the job processes."""

    def initialize(self) -> None:
        super().initialize()
        die_with_parent()


class MaintainedConsumer(Consumer):
    """A huey consumer whose main loop also runs ``Maintenance.tick``."""

    scheduler_class = _Scheduler
    maintenance: Maintenance

    def loop(self, health_check_ts=None):
        health_check_ts = super().loop(health_check_ts)
        self.maintenance.tick()
        return health_check_ts

    def _interrupt_workers(self):
        """Interrupt the job processes, then wait until they have cleaned up (see JOB_STOP_WAIT_S).

        Aborting a run kills its encoder and joins its threads, which can take more than the
        second huey allows; the consumer exiting sooner would SIGKILL them mid-way
        (``die_with_parent``) and leave ``.part`` files and a job marked running.
        """
        super()._interrupt_workers()
        deadline = time.monotonic() + JOB_STOP_WAIT_S
        for _, proc in self.worker_threads:
            proc.join(max(deadline - time.monotonic(), 0))

    def check_worker_health(self):
        """Replace dead job processes (huey), then hand their jobs back at once.

        A job process killed mid-job (a crash in native code, the OOM killer) would otherwise
        leave its job ``running`` until the lease went stale.
        """
        stopping = self._signum is not None or self.stop_flag.is_set()  # a shutdown hands jobs back itself
        dead = [] if stopping else [t.pid for _, t in self.worker_threads
                                    if not self.environment.is_alive(t) and t.pid]
        healthy = super().check_worker_health()
        for pid in dead:
            self.maintenance.hand_back(pid)
        return healthy


def _data_dir_lock(settings: Mapping[str, Any], root: Any, lock_fd: int | None) -> DataDirLock | None:
    """The data dir's consumer lock (embedded queue only): handed over by app.py, or taken here."""
    if settings["QUEUE"]:
        return None  # Redis: many workers on many machines are the point
    if lock_fd is not None:
        lock = DataDirLock.inherited(lock_fd, root)
        os.set_inheritable(lock_fd, False)  # job processes' ffmpeg children must not hold it
        return lock
    return DataDirLock.acquire(root, shared=True)  # beside other standalone workers, never an app's


def run_worker(settings: Mapping[str, Any], lock_fd: int | None = None) -> int:
    """Run the consumer until a signal stops it; return the exit status."""
    paths = ensure_data_dir(settings)
    try:
        data_lock = _data_dir_lock(settings, paths["root"], lock_fd)
    except DataDirBusy as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return EXIT_LOCKED
    if settings.get("SERVER_URL"):
        # the data dir is only scratch: what a killed run left there goes now
        shutil.rmtree(paths["root"] / "scratch", ignore_errors=True)
    queue = make_queue(settings)
    store = open_store(settings)
    processes = settings["WORKERS"]
    if not settings.get("DATABASE_URL"):
        ensure_reserve(paths["root"])
    orphans = enqueue_orphans(store, queue)
    if orphans:
        log.info("queued %d job(s) that had no task in the queue", orphans)
    # process workers: a crash inside native code (OpenCV, numpy) takes down one job's
    # process, which huey replaces, not the consumer; the job is then re-queued by lease.
    # max_delay: an idle worker polls the SQLite queue at least once a second (huey's default
    # backs off to 10 s, which a person waiting for their upload to start would notice)
    consumer = MaintainedConsumer(queue.huey, workers=processes, worker_type="process", periodic=False,
                                  check_worker_health=True, health_check_interval=2, max_delay=POLL_MAX_S)
    consumer.maintenance = Maintenance(store, queue, settings, processes)
    log.info("worker: %d process(es), %s queue %r, data in %s", processes, queue.backend,
             settings["QUEUE_NAME"], paths["root"])
    try:
        consumer.run()
    finally:
        consumer.maintenance.stop()
        if data_lock is not None:
            data_lock.release()
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m web.worker", description=__doc__.split("\n\n")[0])
    parser.add_argument("--data-dir", help="data folder (LANE_DATA_DIR, default ./instance)")
    parser.add_argument("--workers", type=int, help="job processes (LANE_WORKERS, default 1)")
    parser.add_argument("--queue", help="redis:// URL, or empty for SQLite in the data dir (LANE_QUEUE)")
    parser.add_argument("--database-url", help="postgresql:// URL, or empty for SQLite in the data dir "
                                               "(LANE_DATABASE_URL)")
    parser.add_argument("--server-url", help="the web app's URL: no shared disk, files over HTTP with "
                                             "LANE_WORKER_TOKEN; the data dir is then scratch (LANE_SERVER_URL)")
    parser.add_argument("--settings-json", help=argparse.SUPPRESS)  # how app.py hands over its settings
    parser.add_argument("--lock-fd", type=int, help=argparse.SUPPRESS)  # app.py's data-dir lock, inherited
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(process)d %(name)s %(levelname)s %(message)s")
    try:
        if args.settings_json:
            settings = json.loads(args.settings_json)
        else:
            settings = load_settings({"DATA_DIR": args.data_dir, "WORKERS": args.workers, "QUEUE": args.queue,
                                      "DATABASE_URL": args.database_url, "SERVER_URL": args.server_url})
        if settings.get("SERVER_URL") and not settings.get("WORKER_TOKEN"):
            raise ValueError("SERVER_URL is set but WORKER_TOKEN is not: the web app needs it from workers")
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return run_worker(settings, lock_fd=args.lock_fd)


if __name__ == "__main__":
    sys.exit(main())
