"""Job records in SQLite or PostgreSQL: creation, the worker's lease and progress, clean-up.

Flask-free: the web process and every worker process (on any machine, with PostgreSQL)
open the same database (``web.db``). ``open_store(settings)`` picks it: ``DATABASE_URL``
(``postgresql://...``) or the SQLite file in the data dir when that is empty.

Lease
    A worker claims a queued job by writing a fresh random ``lease`` token; every later
    write of that run (progress, heartbeat, result) must present the token. A run whose
    heartbeat went stale is taken away from it (re-queued once, then failed), and the
    old run's late writes then match no row and change nothing. Heartbeats and the
    staleness test use the database's clock, never a worker's, so hosts whose clocks
    disagree still agree on who is alive.

Segments
    A long video is split (``web.segments``): the job record holds the segment count and
    one row a segment carries its own lease, heartbeat, progress and attempts
    (``web.segstore``). The job's ``frames_done`` is the sum of its segments'.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .db import SCHEMA_VERSION, open_database
from .jobs import ACTIVE, STATUSES, JobStatus
from .segstore import SegmentStore

# A job is run at most this many times: the first run plus one retry after a worker died.
MAX_ATTEMPTS = 2
GAVE_UP = "the worker processing this video stopped (twice); giving up"

__all__ = ["ACTIVE", "GAVE_UP", "Job", "JobStatus", "JobStore", "MAX_ATTEMPTS", "SCHEMA_VERSION", "STATUSES", "open_store"]


@dataclass(frozen=True)
class Job:
    """One job record as stored (times are UNIX seconds)."""

    id: str
    status: JobStatus
    created_at: float
    started_at: float | None
    finished_at: float | None
    heartbeat_at: float | None
    frames_done: int
    frames_total: int | None
    attempts: int
    error: str | None
    input: dict[str, Any]
    options: dict[str, Any]
    summary: dict[str, Any] | None
    segments: int = 0  # 0: one run; n: split into n segments

    @property
    def progress(self) -> float:
        """Fraction done, 0..1 (1 only once the job is done)."""
        if self.status is JobStatus.DONE:
            return 1.0
        if not self.frames_total:
            return 0.0
        # the total is an estimate for some containers: never report "complete" early
        return round(min(self.frames_done / self.frames_total, 0.99), 4)


def _job(row: Mapping[str, Any]) -> Job:
    return Job(
        id=row["id"], status=JobStatus(row["status"]), created_at=row["created_at"],
        started_at=row["started_at"], finished_at=row["finished_at"],
        heartbeat_at=row["heartbeat_at"], frames_done=row["frames_done"],
        frames_total=row["frames_total"], attempts=row["attempts"], error=row["error"],
        input=json.loads(row["input_json"]), options=json.loads(row["options_json"]),
        summary=json.loads(row["summary_json"]) if row["summary_json"] else None,
        segments=row["segments"],
    )


def _t(now: float | None) -> tuple[str, tuple[float, ...]]:
    """SQL for "now": the database clock, or a given time (tests move the clock)."""
    return ("{now}", ()) if now is None else ("?", (now,))


class JobStore(SegmentStore):
    """Job records in one database, created and migrated to ``SCHEMA_VERSION`` on open.

    Parameters
    ----------
    where : str or PathLike
        A ``postgresql://`` URL, or the path of an SQLite file.
    """

    def __init__(self, where: str | os.PathLike):
        self.db = open_database(where)
        self.engine = self.db.engine

    def schema_version(self) -> int:
        return self.db.schema_version()

    def close(self) -> None:
        """Let go of this thread's connection (threads that end call it)."""
        self.db.close()

    def now(self) -> float:
        """The database's clock, UNIX seconds."""
        return float(self.db.execute("SELECT {now} AS t").fetchone()["t"])

    # --- web side ---------------------------------------------------------------------

    def create(self, job_id: str, *, input_meta: dict[str, Any], options: dict[str, Any],
               frames_total: int | None, now: float | None = None) -> Job:
        t, tp = _t(now)
        self.db.execute(
            "INSERT INTO jobs (id, status, created_at, frames_total, input_json, options_json)"
            f" VALUES (?, 'queued', {t}, ?, ?, ?)",
            (job_id, *tp, frames_total, json.dumps(input_meta), json.dumps(options)))
        job = self.get(job_id)
        assert job is not None
        return job

    def get(self, job_id: str) -> Job | None:
        row = self.db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _job(row) if row else None

    def recent(self, *, limit: int, offset: int = 0) -> tuple[list[Job], int]:
        """Return one page of jobs, newest first, and the total number of jobs."""
        rows = self.db.execute("SELECT * FROM jobs ORDER BY created_at DESC, id LIMIT ? OFFSET ?",
                               (limit, offset)).fetchall()
        total = self.db.execute("SELECT COUNT(*) AS n FROM jobs").fetchone()["n"]
        return [_job(r) for r in rows], total

    def ids_with_status(self, status: JobStatus) -> list[str]:
        rows = self.db.execute("SELECT id FROM jobs WHERE status = ?", (str(JobStatus(status)),)).fetchall()
        return [r["id"] for r in rows]

    def count(self, *statuses: JobStatus) -> int:
        marks = ",".join("?" * len(statuses))
        return self.db.execute(f"SELECT COUNT(*) AS n FROM jobs WHERE status IN ({marks})",
                               [str(JobStatus(s)) for s in statuses]).fetchone()["n"]

    def delete(self, job_id: str) -> bool:
        """Remove the record (and its segments); a worker still running it sees it gone and stops."""
        with self.db.transaction():
            self.db.execute("DELETE FROM segments WHERE job_id = ?", (job_id,))
            return self.db.execute("DELETE FROM jobs WHERE id = ?", (job_id,)).rowcount > 0

    # --- worker side --------------------------------------------------------------------

    def claim(self, job_id: str, lease: str, now: float | None = None) -> Job | None:
        """Start a run of a queued job under ``lease``; None when it is not queued (any more)."""
        t, tp = _t(now)
        changed = self.db.execute(
            f"UPDATE jobs SET status = 'running', lease = ?, started_at = {t}, heartbeat_at = {t},"
            " attempts = attempts + 1, frames_done = 0, error = NULL"
            " WHERE id = ? AND status = 'queued'",
            (lease, *tp, *tp, job_id)).rowcount
        return self.get(job_id) if changed else None

    def holds(self, job_id: str, lease: str) -> bool:
        """Tell whether this run still owns the job (not deleted, not taken over)."""
        row = self.db.execute("SELECT 1 AS one FROM jobs WHERE id = ? AND lease = ? AND status = 'running'",
                              (job_id, lease)).fetchone()
        return row is not None

    def heartbeat(self, job_id: str, lease: str, *, frames_done: int | None = None,
                  frames_total: int | None = None) -> bool:
        """Record that the run is alive (and, when given, how far it got)."""
        return self.db.execute(
            "UPDATE jobs SET heartbeat_at = {now}, frames_done = COALESCE(?, frames_done),"
            " frames_total = COALESCE(?, frames_total)"
            " WHERE id = ? AND lease = ? AND status = 'running'",
            (frames_done, frames_total, job_id, lease)).rowcount > 0

    def finish(self, job_id: str, lease: str, *, summary: dict[str, Any],
               frames_done: int | None) -> bool:
        return self.db.execute(
            "UPDATE jobs SET status = 'done', finished_at = {now}, summary_json = ?, lease = NULL,"
            " frames_done = COALESCE(?, frames_done), frames_total = COALESCE(?, frames_total)"
            " WHERE id = ? AND lease = ? AND status = 'running'",
            (json.dumps(summary), frames_done, frames_done, job_id, lease)).rowcount > 0

    def fail(self, job_id: str, lease: str | None, error: str) -> bool:
        """Mark a run failed with a short user-facing reason (lease None: any active state)."""
        if lease is None:
            return self.db.execute(
                "UPDATE jobs SET status = 'failed', finished_at = {now}, error = ?, lease = NULL"
                " WHERE id = ? AND status IN ('queued', 'running')", (error, job_id)).rowcount > 0
        return self.db.execute(
            "UPDATE jobs SET status = 'failed', finished_at = {now}, error = ?, lease = NULL"
            " WHERE id = ? AND lease = ? AND status = 'running'", (error, job_id, lease)).rowcount > 0

    def release(self, job_id: str, lease: str) -> bool:
        """Put an interrupted run back in the queue without counting it as an attempt."""
        return self.db.execute(
            "UPDATE jobs SET status = 'queued', lease = NULL, started_at = NULL, heartbeat_at = NULL,"
            " frames_done = 0, attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END"
            " WHERE id = ? AND lease = ? AND status = 'running'", (job_id, lease)).rowcount > 0

    def reclaim_stale(self, *, lease_s: float, now: float | None = None) -> tuple[list[str], list[str]]:
        """Take runs with a stale heartbeat away from their dead workers.

        Returns ``(requeued, failed)`` job ids: a job with attempts left goes back to
        ``queued`` (the caller enqueues it again), one without is failed with a reason.
        Each is one atomic UPDATE, so two workers reclaiming at once never both win a job.
        A split job whose segments are out (no job lease) is looked after segment by segment.
        """
        t, tp = _t(now)
        stale = f"status = 'running' AND lease IS NOT NULL AND COALESCE(heartbeat_at, started_at, 0) < {t} - ?"
        requeued = self.db.execute(
            "UPDATE jobs SET status = 'queued', lease = NULL, started_at = NULL, heartbeat_at = NULL,"
            f" frames_done = 0 WHERE {stale} AND attempts < ? RETURNING id",
            (*tp, lease_s, MAX_ATTEMPTS)).fetchall()
        failed = self.db.execute(
            f"UPDATE jobs SET status = 'failed', finished_at = {t}, lease = NULL, error = ?"
            f" WHERE {stale} AND attempts >= ? RETURNING id",
            (*tp, GAVE_UP, *tp, lease_s, MAX_ATTEMPTS)).fetchall()
        # every segment done but nobody joined them (its worker died in between): run the job again
        unjoined = self.db.execute(
            "UPDATE jobs SET status = 'queued', heartbeat_at = NULL WHERE status = 'running' AND lease IS NULL"
            f" AND segments > 0 AND COALESCE(heartbeat_at, started_at, 0) < {t} - ?"
            " AND segments = (SELECT COUNT(*) FROM segments WHERE segments.job_id = jobs.id"
            " AND segments.status = 'done') RETURNING id", (*tp, lease_s)).fetchall()
        return [r["id"] for r in requeued + unjoined], [r["id"] for r in failed]

    def requeue_owned(self, owner: str, now: float | None = None) -> tuple[list[str], list[str]]:
        """Take back the runs whose lease starts with ``owner`` (a worker known to be dead).

        Same outcome as ``reclaim_stale`` (re-queued once, then failed), without waiting for
        the lease to go stale. Segment leases are left to ``reclaim_stale_segments``.
        """
        t, tp = _t(now)
        mine = "status = 'running' AND substr(lease, 1, ?) = ?"
        requeued = self.db.execute(
            "UPDATE jobs SET status = 'queued', lease = NULL, started_at = NULL, heartbeat_at = NULL,"
            f" frames_done = 0 WHERE {mine} AND attempts < ? RETURNING id",
            (len(owner), owner, MAX_ATTEMPTS)).fetchall()
        failed = self.db.execute(
            f"UPDATE jobs SET status = 'failed', finished_at = {t}, lease = NULL, error = ?"
            f" WHERE {mine} AND attempts >= ? RETURNING id",
            (*tp, GAVE_UP, len(owner), owner, MAX_ATTEMPTS)).fetchall()
        return [r["id"] for r in requeued], [r["id"] for r in failed]

    def expired(self, *, older_than_s: float, now: float | None = None) -> list[str]:
        """Return ids of finished jobs older than the retention time."""
        t, tp = _t(now)
        rows = self.db.execute(
            "SELECT id FROM jobs WHERE status IN ('done', 'failed')"
            f" AND COALESCE(finished_at, created_at) < {t} - ?", (*tp, older_than_s)).fetchall()
        return [r["id"] for r in rows]

    def all_ids(self) -> set[str]:
        return {r["id"] for r in self.db.execute("SELECT id FROM jobs").fetchall()}

    # --- worker liveness ----------------------------------------------------------------

    def beat_worker(self, worker_id: str, *, pid: int, host: str, processes: int,
                    started_at: float) -> None:
        self.db.execute(
            "INSERT INTO workers (id, pid, host, processes, started_at, seen_at)"
            " VALUES (?, ?, ?, ?, ?, {now}) ON CONFLICT (id) DO UPDATE SET seen_at = excluded.seen_at",
            (worker_id, pid, host, processes, started_at))

    def remove_worker(self, worker_id: str) -> None:
        self.db.execute("DELETE FROM workers WHERE id = ?", (worker_id,))

    def live_workers(self, *, within_s: float) -> list[dict[str, Any]]:
        """Return worker processes whose heartbeat is recent; old rows are pruned."""
        self.db.execute("DELETE FROM workers WHERE seen_at < {now} - ?", (24 * 3600,))
        rows = self.db.execute("SELECT * FROM workers WHERE seen_at >= {now} - ? ORDER BY started_at",
                               (within_s,)).fetchall()
        return [dict(r) for r in rows]


def open_store(settings: Mapping[str, Any]) -> JobStore:
    """The job store the settings name: ``DATABASE_URL``, else SQLite in the data dir."""
    from .settings import data_paths

    url = settings.get("DATABASE_URL") or ""
    return JobStore(url or data_paths(settings)["db"])
