"""Segment rows of a split job: plan, claim, heartbeat, finish, retry alone, reclaim.

Mixed into ``web.store.JobStore`` (same database, same clock rules). A segment has the
job's life cycle in small: ``queued`` -> ``running`` (under its own lease) -> ``done``, or
back to ``queued`` once when it fails or its worker dies; a second failure fails the job.
Every segment write also checks that its job is still running, so deleting or failing the
job stops all of its segments at their next heartbeat.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from .jobs import JobStatus

# Like a job: the first run plus one retry, then the whole job fails.
MAX_SEGMENT_ATTEMPTS = 2
_JOB_RUNNING = "EXISTS (SELECT 1 FROM jobs WHERE jobs.id = segments.job_id AND jobs.status = 'running')"


@dataclass(frozen=True)
class Segment:
    """One segment of a split job: output frames ``[start_frame, end_frame)`` (None: to the end)."""

    job_id: str
    idx: int
    status: JobStatus
    start_frame: int
    end_frame: int | None
    frames_done: int
    attempts: int
    error: str | None
    summary: dict[str, Any] | None


def _segment(row) -> Segment:
    return Segment(job_id=row["job_id"], idx=row["idx"], status=JobStatus(row["status"]), start_frame=row["start_frame"],
                   end_frame=row["end_frame"], frames_done=row["frames_done"], attempts=row["attempts"],
                   error=row["error"], summary=json.loads(row["summary_json"]) if row["summary_json"] else None)


class SegmentStore:
    """The segment half of the job store (needs ``self.db``, a ``web.db`` database)."""

    db: Any

    def plan_segments(self, job_id: str, lease: str, bounds: Sequence[tuple[int, int | None]]) -> bool:
        """Split the job held under ``lease`` into queued segments and let go of the job's lease.

        The job stays ``running``; from now on its segments carry the leases.
        """
        with self.db.transaction():
            held = self.db.execute(
                "UPDATE jobs SET segments = ?, lease = NULL, frames_done = 0, heartbeat_at = {now}"
                " WHERE id = ? AND lease = ? AND status = 'running'", (len(bounds), job_id, lease)).rowcount
            if not held:
                return False
            self.db.execute("DELETE FROM segments WHERE job_id = ?", (job_id,))
            for idx, (start, end) in enumerate(bounds):
                self.db.execute("INSERT INTO segments (job_id, idx, status, start_frame, end_frame)"
                                " VALUES (?, ?, 'queued', ?, ?)", (job_id, idx, start, end))
        return True

    def segments(self, job_id: str) -> list[Segment]:
        rows = self.db.execute("SELECT * FROM segments WHERE job_id = ? ORDER BY idx", (job_id,)).fetchall()
        return [_segment(r) for r in rows]

    def queued_segments(self) -> list[tuple[str, int]]:
        rows = self.db.execute(f"SELECT job_id, idx FROM segments WHERE status = 'queued' AND {_JOB_RUNNING}").fetchall()
        return [(r["job_id"], r["idx"]) for r in rows]

    def claim_segment(self, job_id: str, idx: int, lease: str) -> Segment | None:
        changed = self.db.execute(
            "UPDATE segments SET status = 'running', lease = ?, started_at = {now}, heartbeat_at = {now},"
            " attempts = attempts + 1, frames_done = 0, error = NULL"
            f" WHERE job_id = ? AND idx = ? AND status = 'queued' AND {_JOB_RUNNING}",
            (lease, job_id, idx)).rowcount
        if not changed:
            return None
        row = self.db.execute("SELECT * FROM segments WHERE job_id = ? AND idx = ?", (job_id, idx)).fetchone()
        return _segment(row)

    def beat_segment(self, job_id: str, idx: int, lease: str, *, frames_done: int | None = None) -> bool:
        """Record that the segment's run is alive; False once it is not ours or the job stopped."""
        with self.db.transaction():
            alive = self.db.execute(
                "UPDATE segments SET heartbeat_at = {now}, frames_done = COALESCE(?, frames_done)"
                f" WHERE job_id = ? AND idx = ? AND lease = ? AND status = 'running' AND {_JOB_RUNNING}",
                (frames_done, job_id, idx, lease)).rowcount > 0
            if alive:
                self._sum_progress(job_id)
        return alive

    def _sum_progress(self, job_id: str) -> None:
        self.db.execute(
            "UPDATE jobs SET heartbeat_at = {now}, frames_done ="
            " (SELECT COALESCE(SUM(frames_done), 0) FROM segments WHERE job_id = ?)"
            " WHERE id = ? AND status = 'running'", (job_id, job_id))

    def finish_segment(self, job_id: str, idx: int, lease: str, *, summary: dict[str, Any],
                       frames_done: int) -> bool:
        with self.db.transaction():
            done = self.db.execute(
                "UPDATE segments SET status = 'done', finished_at = {now}, lease = NULL, frames_done = ?,"
                f" summary_json = ? WHERE job_id = ? AND idx = ? AND lease = ? AND status = 'running'"
                f" AND {_JOB_RUNNING}", (frames_done, json.dumps(summary), job_id, idx, lease)).rowcount > 0
            if done:
                self._sum_progress(job_id)
        return done

    def fail_segment(self, job_id: str, idx: int, lease: str | None, error: str) -> str:
        """Give up this run of a segment: ``"retry"`` (queued again, the caller enqueues it),
        ``"failed"`` (no attempts left: the job failed with ``error``) or ``"lost"``."""
        owner = "lease = ?" if lease is not None else "lease IS NOT NULL"
        with self.db.transaction():
            row = self.db.execute(
                f"SELECT attempts FROM segments WHERE job_id = ? AND idx = ? AND {owner} AND status = 'running'",
                (job_id, idx, *((lease,) if lease is not None else ()))).fetchone()
            if row is None:
                return "lost"
            if row["attempts"] < MAX_SEGMENT_ATTEMPTS:
                self.db.execute("UPDATE segments SET status = 'queued', lease = NULL, frames_done = 0, error = ?"
                                " WHERE job_id = ? AND idx = ?", (error, job_id, idx))
                self._sum_progress(job_id)
                return "retry"
            self.db.execute("UPDATE segments SET status = 'failed', lease = NULL, error = ?"
                            " WHERE job_id = ? AND idx = ?", (error, job_id, idx))
            self.db.execute("UPDATE jobs SET status = 'failed', finished_at = {now}, error = ?, lease = NULL"
                            " WHERE id = ? AND status = 'running'", (error, job_id))
            return "failed"

    def release_segment(self, job_id: str, idx: int, lease: str) -> bool:
        """Put an interrupted segment run back without counting it (worker shutdown)."""
        return self.db.execute(
            "UPDATE segments SET status = 'queued', lease = NULL, frames_done = 0,"
            " attempts = CASE WHEN attempts > 0 THEN attempts - 1 ELSE 0 END"
            " WHERE job_id = ? AND idx = ? AND lease = ? AND status = 'running'", (job_id, idx, lease)).rowcount > 0

    def claim_merge(self, job_id: str, lease: str) -> bool:
        """Take the job's lease to join its segments, once all are done (exactly one caller wins)."""
        return self.db.execute(
            "UPDATE jobs SET lease = ?, heartbeat_at = {now} WHERE id = ? AND status = 'running'"
            " AND lease IS NULL AND segments > 0"
            " AND segments = (SELECT COUNT(*) FROM segments WHERE job_id = ? AND status = 'done')",
            (lease, job_id, job_id)).rowcount > 0

    def requeue_unfinished(self, job_id: str, lease: str) -> list[int]:
        """For a re-run split job: queue its unfinished segments again and let go of the job."""
        with self.db.transaction():
            if not self.db.execute("UPDATE jobs SET lease = NULL, heartbeat_at = {now}"
                                   " WHERE id = ? AND lease = ? AND status = 'running'", (job_id, lease)).rowcount:
                return []
            rows = self.db.execute(
                "UPDATE segments SET status = 'queued', lease = NULL, frames_done = 0"
                " WHERE job_id = ? AND status != 'done' RETURNING idx", (job_id,)).fetchall()
        return sorted(r["idx"] for r in rows)

    def reclaim_stale_segments(self, *, lease_s: float) -> tuple[list[tuple[str, int]], list[str]]:
        """Segments whose worker stopped: re-queued once (returned to enqueue) or their job failed."""
        stale = f"status = 'running' AND COALESCE(heartbeat_at, started_at, 0) < {{now}} - ? AND {_JOB_RUNNING}"
        requeued = self.db.execute(
            f"UPDATE segments SET status = 'queued', lease = NULL, frames_done = 0"
            f" WHERE {stale} AND attempts < ? RETURNING job_id, idx", (lease_s, MAX_SEGMENT_ATTEMPTS)).fetchall()
        dead = self.db.execute(
            f"UPDATE segments SET status = 'failed', lease = NULL, error = 'its worker stopped (twice)'"
            f" WHERE {stale} AND attempts >= ? RETURNING job_id", (lease_s, MAX_SEGMENT_ATTEMPTS)).fetchall()
        failed = sorted({r["job_id"] for r in dead})
        for job_id in failed:
            self.db.execute("UPDATE jobs SET status = 'failed', finished_at = {now}, error = ?, lease = NULL"
                            " WHERE id = ? AND status = 'running'",
                            ("the worker processing a part of this video stopped (twice); giving up", job_id))
        return [(r["job_id"], r["idx"]) for r in requeued], failed
