"""The job store on both engines: SQLite (a file per test) and PostgreSQL (a database per
test run, dropped afterwards; skipped with a message when no server answers)."""

from __future__ import annotations

import json
import sqlite3
import threading
import time

import pytest

from tests.webhelpers import postgres_database
from web.db import SCHEMA_VERSION
from web.store import GAVE_UP, MAX_ATTEMPTS, JobStore

META = {"filename": "a.mp4"}


@pytest.fixture(scope="module")
def pg_url():
    with postgres_database() as url:
        yield url


@pytest.fixture(params=["sqlite", "postgresql"])
def where(request, tmp_path):
    if request.param == "sqlite":
        return str(tmp_path / "jobs.sqlite3")
    url = request.getfixturevalue("pg_url")
    import psycopg

    with psycopg.connect(url, autocommit=True) as conn:  # a clean slate in the run's database
        conn.execute("DROP TABLE IF EXISTS jobs, workers, segments, lane_schema")
    return url


@pytest.fixture
def store(where):
    s = JobStore(where)
    yield s
    s.close()


def make(store: JobStore, job_id: str = "j1", **kw) -> None:
    store.create(job_id, input_meta=META, options={}, frames_total=100, **kw)


def test_schema_is_created_with_its_version_and_reopening_keeps_the_rows(where):
    first = JobStore(where)
    assert first.schema_version() == SCHEMA_VERSION
    make(first)
    again = JobStore(where)  # a second process starting: migrations are not run twice
    assert again.schema_version() == SCHEMA_VERSION
    assert again.get("j1").input == META and again.get("j1").segments == 0
    first.close()
    again.close()


def test_a_version_1_sqlite_file_is_migrated_keeping_its_jobs(tmp_path):
    path = tmp_path / "old.sqlite3"
    with sqlite3.connect(path) as db:  # the schema as issue 4 wrote it
        db.executescript("""
            CREATE TABLE jobs (id TEXT PRIMARY KEY, status TEXT NOT NULL, created_at REAL NOT NULL,
              started_at REAL, finished_at REAL, heartbeat_at REAL, frames_done INTEGER NOT NULL DEFAULT 0,
              frames_total INTEGER, attempts INTEGER NOT NULL DEFAULT 0, lease TEXT, error TEXT,
              input_json TEXT NOT NULL, options_json TEXT NOT NULL, summary_json TEXT);
            CREATE TABLE workers (id TEXT PRIMARY KEY, pid INTEGER NOT NULL, host TEXT NOT NULL,
              processes INTEGER NOT NULL, started_at REAL NOT NULL, seen_at REAL NOT NULL);
            INSERT INTO jobs (id, status, created_at, input_json, options_json)
              VALUES ('old', 'done', 1.0, '{}', '{}');
            PRAGMA user_version=1;""")
    store = JobStore(path)
    assert store.schema_version() == SCHEMA_VERSION
    assert store.get("old").status == "done" and store.get("old").segments == 0
    assert store.segments("old") == []


def test_create_list_count_delete(store):
    for i in range(3):
        make(store, f"j{i}", now=1000.0 + i)
    jobs, total = store.recent(limit=2)
    assert total == 3 and [j.id for j in jobs] == ["j2", "j1"]
    assert store.count("queued") == 3 and store.count("running", "done") == 0
    assert store.delete("j1") and not store.delete("j1")
    assert store.get("j1") is None and store.all_ids() == {"j0", "j2"}


def test_a_job_is_claimed_by_exactly_one_of_many_concurrent_workers(store, where):
    make(store)
    winners, lock = [], threading.Lock()

    def claim(n: int) -> None:
        own = JobStore(where)  # each "worker" with its own connection
        try:
            if own.claim("j1", f"lease-{n}") is not None:
                with lock:
                    winners.append(n)
        finally:
            own.close()

    threads = [threading.Thread(target=claim, args=(n,)) for n in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(winners) == 1
    job = store.get("j1")
    assert job.status == "running" and job.attempts == 1
    assert store.holds("j1", f"lease-{winners[0]}") and not store.holds("j1", "someone-else")


def test_writes_under_a_lost_lease_change_nothing(store):
    make(store)
    store.claim("j1", "a")
    assert store.heartbeat("j1", "a", frames_done=10)
    assert not store.heartbeat("j1", "b", frames_done=99)
    assert not store.finish("j1", "b", summary={}, frames_done=100)
    assert store.get("j1").frames_done == 10
    assert store.release("j1", "a")
    back = store.get("j1")
    assert (back.status, back.attempts, back.frames_done) == ("queued", 0, 0)
    store.claim("j1", "c")
    assert store.finish("j1", "c", summary={"ok": 1}, frames_done=100)
    done = store.get("j1")
    assert done.status == "done" and done.summary == {"ok": 1} and done.progress == 1.0


def test_stale_runs_are_requeued_once_then_failed(store):
    make(store)
    old = store.now() - 3600
    store.claim("j1", "dead", now=old)
    assert store.reclaim_stale(lease_s=60) == (["j1"], [])
    assert store.get("j1").status == "queued"
    store.claim("j1", "dead-again", now=old)
    assert store.get("j1").attempts == MAX_ATTEMPTS
    assert store.reclaim_stale(lease_s=60) == ([], ["j1"])
    failed = store.get("j1")
    assert failed.status == "failed" and failed.error == GAVE_UP


def test_heartbeats_use_the_database_clock_not_the_workers(store, monkeypatch):
    make(store)
    store.claim("j1", "a")
    # this "worker" host's clock runs two hours fast (or slow): nothing it writes may depend on it
    for skew in (7200.0, -7200.0):
        monkeypatch.setattr(time, "time", lambda skew=skew: 1.9e9 + skew)
        assert store.heartbeat("j1", "a", frames_done=5)
        assert store.reclaim_stale(lease_s=60) == ([], [])
        assert abs(store.get("j1").heartbeat_at - store.now()) < 60
    monkeypatch.undo()
    assert abs(store.now() - time.time()) < 5  # the database clock is this host's here


def test_expired_and_worker_heartbeats(store):
    make(store, "old", now=store.now() - 10 * 3600)
    make(store, "new")
    store.claim("old", "l")
    store.finish("old", "l", summary={}, frames_done=1)
    assert store.expired(older_than_s=3600) == []  # finished just now
    assert store.expired(older_than_s=3600, now=store.now() + 7200) == ["old"]
    store.beat_worker("w1", pid=1, host="h", processes=2, started_at=time.time())
    assert [w["id"] for w in store.live_workers(within_s=6)] == ["w1"]
    store.remove_worker("w1")
    assert store.live_workers(within_s=6) == []


def _split(store: JobStore, n: int = 3) -> None:
    make(store)
    store.claim("j1", "planner")
    bounds = [(i * 10, (i + 1) * 10 if i < n - 1 else None) for i in range(n)]
    assert store.plan_segments("j1", "planner", bounds)


def test_segments_sum_progress_and_exactly_one_worker_merges(store):
    _split(store)
    job = store.get("j1")
    assert job.status == "running" and job.segments == 3 and not store.holds("j1", "planner")
    for i in range(3):
        assert store.claim_segment("j1", i, f"s{i}") is not None
    assert store.claim_segment("j1", 0, "again") is None
    store.beat_segment("j1", 0, "s0", frames_done=4)
    store.beat_segment("j1", 1, "s1", frames_done=6)
    assert store.get("j1").frames_done == 10
    assert not store.claim_merge("j1", "m0")  # not all done yet
    for i in range(3):
        assert store.finish_segment("j1", i, f"s{i}", summary={"i": i}, frames_done=10)
    assert store.get("j1").frames_done == 30
    assert store.claim_merge("j1", "m1") and not store.claim_merge("j1", "m2")
    assert store.finish("j1", "m1", summary={}, frames_done=30)


def test_a_failed_segment_is_retried_alone_then_fails_the_job(store):
    _split(store)
    for i in range(3):
        store.claim_segment("j1", i, f"s{i}")
    store.finish_segment("j1", 0, "s0", summary={}, frames_done=10)
    assert store.fail_segment("j1", 1, "s1", "boom") == "retry"
    assert [s.status for s in store.segments("j1")] == ["done", "queued", "running"]
    store.claim_segment("j1", 1, "s1b")
    assert store.fail_segment("j1", 1, "s1b", "boom again") == "failed"
    job = store.get("j1")
    assert job.status == "failed" and job.error == "boom again"
    assert not store.beat_segment("j1", 2, "s2", frames_done=3)  # the others stop


def test_deleting_a_split_job_stops_every_segment(store):
    _split(store)
    store.claim_segment("j1", 0, "s0")
    assert store.delete("j1")
    assert not store.beat_segment("j1", 0, "s0", frames_done=1)
    assert store.claim_segment("j1", 1, "s1") is None and store.segments("j1") == []


def test_stale_segments_are_requeued_and_a_rerun_queues_only_unfinished_ones(store):
    _split(store)
    for i in range(3):
        store.claim_segment("j1", i, f"s{i}")
    store.finish_segment("j1", 0, "s0", summary={}, frames_done=10)
    assert store.reclaim_stale_segments(lease_s=60) == ([], [])
    time.sleep(0.05)
    assert sorted(store.reclaim_stale_segments(lease_s=0.01)[0]) == [("j1", 1), ("j1", 2)]
    assert store.get("j1").status == "running"  # a split job is not reclaimed as a whole
    assert store.reclaim_stale(lease_s=0.01) == ([], [])
    store.db.execute("UPDATE jobs SET status = 'queued' WHERE id = 'j1'")
    store.claim("j1", "rerun")
    assert store.requeue_unfinished("j1", "rerun") == [1, 2]


def test_a_split_job_whose_segments_are_done_but_never_joined_is_run_again(store):
    _split(store, n=2)
    for i in range(2):
        store.claim_segment("j1", i, f"s{i}")
        store.finish_segment("j1", i, f"s{i}", summary={}, frames_done=10)
    assert store.reclaim_stale(lease_s=60) == ([], [])  # its heartbeat is fresh: the joiner may be coming
    time.sleep(0.05)
    assert store.reclaim_stale(lease_s=0.01) == (["j1"], [])
    assert store.get("j1").status == "queued" and store.queued_segments() == []


def test_every_status_a_job_passes_through_reads_back_as_its_job_status(store):
    from web.jobs import JobStatus

    make(store, "a")
    make(store, "b")
    seen = {store.get("a").status}
    store.claim("a", "L")
    seen.add(store.get("a").status)
    assert store.count(JobStatus.QUEUED) == 1 and store.count(*JobStatus) == 2
    assert store.ids_with_status(JobStatus.RUNNING) == ["a"]
    store.finish("a", "L", summary={}, frames_done=100)
    seen.add(store.get("a").status)
    store.fail("b", None, "boom")
    seen.add(store.get("b").status)
    assert seen == set(JobStatus)
    for job_id in ("a", "b"):
        status = store.get(job_id).status
        assert type(status) is JobStatus and str(status) == f"{status}" == status.value
        assert json.dumps({"s": status}) == json.dumps({"s": status.value})  # the API's JSON is the plain word
