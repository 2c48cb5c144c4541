"""Many short jobs at once on two real workers, Redis queue, PostgreSQL store (issue 11, item 5).

The smaller sibling of ``bench/load.py`` (200 jobs): same properties, fewer jobs. Latency
is printed, not asserted (timings on a shared CI machine are noise); the bench checks it.
"""

from __future__ import annotations

from tests.loadgen import drive_load, overlapping_runs
from tests.webhelpers import remote_worker, web_app

# fixtures: clips, services (a Redis queue name and a PostgreSQL database of the test's own)
pytest_plugins = ("tests.webfixtures",)

JOBS = 24


def test_many_jobs_at_once_all_finish_each_run_once_and_no_5xx(tmp_path, clips, services):
    logs = [tmp_path / "w1.log", tmp_path / "w2.log"]
    with web_app(tmp_path / "web", tmp_path / "web.log", MAX_QUEUED=1000, **services) as url, \
            remote_worker(tmp_path / "w1", logs[0], url, **services), \
            remote_worker(tmp_path / "w2", logs[1], url, **services):
        result = drive_load(url, clips.small, jobs=JOBS, timeout_s=600)
    print(f"{JOBS} jobs in {result.seconds:.1f} s; polls {len(result.poll_ms)}, p50 {result.p(0.5):.1f} ms, "
          f"p99 {result.p(0.99):.1f} ms; statuses {result.statuses}")
    assert len(result.jobs) == JOBS, result.statuses
    assert [j["status"] for j in result.jobs] == ["done"] * JOBS, [j for j in result.jobs if j["status"] != "done"]
    assert all(j["attempts"] == 1 for j in result.jobs), "a job was run more than once"
    assert result.server_errors() == 0, result.statuses
    text = "".join(p.read_text() for p in logs)
    assert overlapping_runs(text) == []
    # both workers took jobs (the queue is shared, not drained by one)
    assert all(p.read_text().count(": done (") > 0 for p in logs)
