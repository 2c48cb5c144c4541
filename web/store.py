"""Job records in SQLite: schema, creation, the worker's lease and progress, clean-up.

Flask-free: the web process and every worker process open the same file. Each call opens
its own short connection, so nothing is shared across threads or across ``fork()``.

Lease
    A worker claims a queued job by writing a fresh random ``lease`` token; every later
    write of that run (progress, heartbeat, result) must present the token. A run whose
    heartbeat went stale is taken away from it (re-queued once, then failed), and the
    old run's late writes then match no row and change nothing.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

STATUSES = ("queued", "running", "done", "failed")
ACTIVE = ("queued", "running")
# A job is run at most this many times: the first run plus one retry after a worker died.
MAX_ATTEMPTS = 2

SCHEMA_VERSION = 1
_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id            TEXT PRIMARY KEY,
    status        TEXT NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
    created_at    REAL NOT NULL,
    started_at    REAL,
    finished_at   REAL,
    heartbeat_at  REAL,
    frames_done   INTEGER NOT NULL DEFAULT 0,
    frames_total  INTEGER,
    attempts      INTEGER NOT NULL DEFAULT 0,
    lease         TEXT,
    error         TEXT,
    input_json    TEXT NOT NULL,
    options_json  TEXT NOT NULL,
    summary_json  TEXT
);
CREATE INDEX IF NOT EXISTS jobs_by_created ON jobs (created_at DESC);
CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs (status, heartbeat_at);
CREATE TABLE IF NOT EXISTS workers (
    id          TEXT PRIMARY KEY,
    pid         INTEGER NOT NULL,
    host        TEXT NOT NULL,
    processes   INTEGER NOT NULL,
    started_at  REAL NOT NULL,
    seen_at     REAL NOT NULL
);
"""


@dataclass(frozen=True)
class Job:
    """One job record as stored (times are UNIX seconds)."""

    id: str
    status: str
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

    @property
    def progress(self) -> float:
        """Fraction done, 0..1 (1 only once the job is done)."""
        if self.status == "done":
            return 1.0
        if not self.frames_total:
            return 0.0
        # the total is an estimate for some containers: never report "complete" early
        return round(min(self.frames_done / self.frames_total, 0.99), 4)


def _job(row: sqlite3.Row) -> Job:
    return Job(
        id=row["id"], status=row["status"], created_at=row["created_at"],
        started_at=row["started_at"], finished_at=row["finished_at"],
        heartbeat_at=row["heartbeat_at"], frames_done=row["frames_done"],
        frames_total=row["frames_total"], attempts=row["attempts"], error=row["error"],
        input=json.loads(row["input_json"]), options=json.loads(row["options_json"]),
        summary=json.loads(row["summary_json"]) if row["summary_json"] else None,
    )


class JobStore:
    """Job records in one SQLite file (created with its schema on first use)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            # WAL: the web process reads while a worker writes progress, without blocking
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(_SCHEMA)
            db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        # autocommit mode: each statement is its own transaction unless BEGIN is issued
        db = sqlite3.connect(self.path, timeout=15, isolation_level=None)
        db.row_factory = sqlite3.Row
        try:
            yield db
        finally:
            db.close()

    # --- web side ---------------------------------------------------------------------

    def create(self, job_id: str, *, input_meta: dict[str, Any], options: dict[str, Any],
               frames_total: int | None, now: float | None = None) -> Job:
        with self._connect() as db:
            db.execute(
                "INSERT INTO jobs (id, status, created_at, frames_total, input_json, options_json)"
                " VALUES (?, 'queued', ?, ?, ?, ?)",
                (job_id, time.time() if now is None else now, frames_total,
                 json.dumps(input_meta), json.dumps(options)),
            )
        job = self.get(job_id)
        assert job is not None
        return job

    def get(self, job_id: str) -> Job | None:
        with self._connect() as db:
            row = db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _job(row) if row else None

    def recent(self, *, limit: int, offset: int = 0) -> tuple[list[Job], int]:
        """Return one page of jobs, newest first, and the total number of jobs."""
        with self._connect() as db:
            rows = db.execute("SELECT * FROM jobs ORDER BY created_at DESC, id LIMIT ? OFFSET ?",
                              (limit, offset)).fetchall()
            total = db.execute("SELECT COUNT(*) FROM jobs").fetchone()[0]
        return [_job(r) for r in rows], total

    def count(self, *statuses: str) -> int:
        marks = ",".join("?" * len(statuses))
        with self._connect() as db:
            return db.execute(f"SELECT COUNT(*) FROM jobs WHERE status IN ({marks})", statuses).fetchone()[0]

    def delete(self, job_id: str) -> bool:
        """Remove the record; a worker still running it sees it gone and stops."""
        with self._connect() as db:
            return db.execute("DELETE FROM jobs WHERE id = ?", (job_id,)).rowcount > 0

    # --- worker side --------------------------------------------------------------------

    def claim(self, job_id: str, lease: str, now: float | None = None) -> Job | None:
        """Start a run of a queued job under ``lease``; None when it is not queued (any more)."""
        now = time.time() if now is None else now
        with self._connect() as db:
            changed = db.execute(
                "UPDATE jobs SET status = 'running', lease = ?, started_at = ?, heartbeat_at = ?,"
                " attempts = attempts + 1, frames_done = 0, error = NULL"
                " WHERE id = ? AND status = 'queued'",
                (lease, now, now, job_id),
            ).rowcount
        return self.get(job_id) if changed else None

    def holds(self, job_id: str, lease: str) -> bool:
        """Tell whether this run still owns the job (not deleted, not taken over)."""
        with self._connect() as db:
            row = db.execute("SELECT 1 FROM jobs WHERE id = ? AND lease = ? AND status = 'running'",
                             (job_id, lease)).fetchone()
        return row is not None

    def heartbeat(self, job_id: str, lease: str, *, frames_done: int | None = None,
                  frames_total: int | None = None) -> bool:
        """Record that the run is alive (and, when given, how far it got)."""
        with self._connect() as db:
            changed = db.execute(
                "UPDATE jobs SET heartbeat_at = ?, frames_done = COALESCE(?, frames_done),"
                " frames_total = COALESCE(?, frames_total)"
                " WHERE id = ? AND lease = ? AND status = 'running'",
                (time.time(), frames_done, frames_total, job_id, lease),
            ).rowcount
        return changed > 0

    def finish(self, job_id: str, lease: str, *, summary: dict[str, Any],
               frames_done: int | None) -> bool:
        with self._connect() as db:
            changed = db.execute(
                "UPDATE jobs SET status = 'done', finished_at = ?, summary_json = ?, lease = NULL,"
                " frames_done = COALESCE(?, frames_done),"
                " frames_total = COALESCE(?, frames_total)"
                " WHERE id = ? AND lease = ? AND status = 'running'",
                (time.time(), json.dumps(summary), frames_done, frames_done, job_id, lease),
            ).rowcount
        return changed > 0

    def fail(self, job_id: str, lease: str | None, error: str) -> bool:
        """Mark a run failed with a short user-facing reason (lease None: any active state)."""
        with self._connect() as db:
            if lease is None:
                cur = db.execute(
                    "UPDATE jobs SET status = 'failed', finished_at = ?, error = ?, lease = NULL"
                    " WHERE id = ? AND status IN ('queued', 'running')",
                    (time.time(), error, job_id))
            else:
                cur = db.execute(
                    "UPDATE jobs SET status = 'failed', finished_at = ?, error = ?, lease = NULL"
                    " WHERE id = ? AND lease = ? AND status = 'running'",
                    (time.time(), error, job_id, lease))
        return cur.rowcount > 0

    def release(self, job_id: str, lease: str) -> bool:
        """Put an interrupted run back in the queue without counting it as an attempt."""
        with self._connect() as db:
            changed = db.execute(
                "UPDATE jobs SET status = 'queued', lease = NULL, started_at = NULL, heartbeat_at = NULL,"
                " frames_done = 0, attempts = MAX(attempts - 1, 0)"
                " WHERE id = ? AND lease = ? AND status = 'running'",
                (job_id, lease),
            ).rowcount
        return changed > 0

    def reclaim_stale(self, *, lease_s: float, now: float | None = None) -> tuple[list[str], list[str]]:
        """Take runs with a stale heartbeat away from their dead workers.

        Returns ``(requeued, failed)`` job ids: a job with attempts left goes back to
        ``queued`` (the caller enqueues it again), one without is failed with a reason.
        """
        now = time.time() if now is None else now
        return self._take_back("COALESCE(heartbeat_at, started_at, 0) < ?", (now - lease_s,), now)

    def requeue_owned(self, owner: str, now: float | None = None) -> tuple[list[str], list[str]]:
        """Take back the runs whose lease starts with ``owner`` (a worker known to be dead).

        Same outcome as ``reclaim_stale``, without waiting for the lease to go stale.
        """
        return self._take_back("substr(lease, 1, ?) = ?", (len(owner), owner), time.time() if now is None else now)

    def _take_back(self, where: str, params: tuple, now: float) -> tuple[list[str], list[str]]:
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")
            try:
                rows = db.execute(f"SELECT id, attempts FROM jobs WHERE status = 'running' AND {where}",
                                  params).fetchall()
                requeued = [r["id"] for r in rows if r["attempts"] < MAX_ATTEMPTS]
                failed = [r["id"] for r in rows if r["attempts"] >= MAX_ATTEMPTS]
                for job_id in requeued:
                    db.execute("UPDATE jobs SET status = 'queued', lease = NULL, started_at = NULL,"
                               " heartbeat_at = NULL, frames_done = 0 WHERE id = ?", (job_id,))
                for job_id in failed:
                    db.execute(
                        "UPDATE jobs SET status = 'failed', finished_at = ?, lease = NULL, error = ?"
                        " WHERE id = ?",
                        (now, "the worker processing this video stopped (twice); giving up", job_id))
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise
        return requeued, failed

    def expired(self, *, older_than_s: float, now: float | None = None) -> list[str]:
        """Return ids of finished jobs older than the retention time."""
        cutoff = (time.time() if now is None else now) - older_than_s
        with self._connect() as db:
            rows = db.execute(
                "SELECT id FROM jobs WHERE status IN ('done', 'failed')"
                " AND COALESCE(finished_at, created_at) < ?", (cutoff,)).fetchall()
        return [r["id"] for r in rows]

    def all_ids(self) -> set[str]:
        with self._connect() as db:
            return {r["id"] for r in db.execute("SELECT id FROM jobs")}

    # --- worker liveness ----------------------------------------------------------------

    def beat_worker(self, worker_id: str, *, pid: int, host: str, processes: int,
                    started_at: float) -> None:
        with self._connect() as db:
            db.execute(
                "INSERT INTO workers (id, pid, host, processes, started_at, seen_at)"
                " VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT (id) DO UPDATE SET seen_at = excluded.seen_at",
                (worker_id, pid, host, processes, started_at, time.time()))

    def remove_worker(self, worker_id: str) -> None:
        with self._connect() as db:
            db.execute("DELETE FROM workers WHERE id = ?", (worker_id,))

    def live_workers(self, *, within_s: float) -> list[dict[str, Any]]:
        """Return worker processes whose heartbeat is recent; old rows are pruned."""
        cutoff = time.time() - within_s
        with self._connect() as db:
            db.execute("DELETE FROM workers WHERE seen_at < ?", (time.time() - 24 * 3600,))
            rows = db.execute("SELECT * FROM workers WHERE seen_at >= ? ORDER BY started_at",
                              (cutoff,)).fetchall()
        return [dict(r) for r in rows]
