"""What a user reads when a job fails unexpectedly: a reference, never a numpy message;
the traceback is in the log under the same reference. ``run_job`` in-process on a real
job store and job folder, with the pipeline made to raise.
"""

from __future__ import annotations

import logging

import numpy as np

from tests.webhelpers import Api, make_app
from web.jobrun import run_job
from web.settings import load_settings
from web.store import JobStore
from web.transfer import job_files

pytest_plugins = ("tests.webfixtures",)


def test_unexpected_job_error_is_a_reference_with_the_traceback_in_the_log(tmp_path, clips, monkeypatch, caplog):
    data = tmp_path / "data"
    job = Api(make_app(data).test_client()).upload(clips.small).get_json()
    folder = data / "jobs" / job["id"]
    (folder / ".output.mp4.part-old").write_bytes(b"left by an earlier attempt")

    def broken(*args, **kwargs):
        assert not (folder / ".output.mp4.part-old").exists(), "the attempt did not start from a clean folder"
        np.zeros((4, 16)).__setitem__((slice(None), slice(0, 0)), np.ones((4, 16)))  # a real numpy error

    monkeypatch.setattr("lane.annotate.annotate_video", broken)
    store = JobStore(data / "jobs.sqlite3")
    settings = load_settings({"DATA_DIR": str(data)})
    with caplog.at_level(logging.ERROR, logger="lane.worker"):
        run_job(job["id"], settings=settings, store=store, files=job_files(settings), requeue=lambda _: None,
                enqueue_segment=lambda *_: None, on_gone=lambda _: None)
    failed = store.get(job["id"])
    assert failed.status == "failed"
    assert failed.error.startswith("internal error, reference ") and "broadcast" not in failed.error
    reference = failed.error.rsplit(" ", 1)[1]
    logged = [r for r in caplog.records if reference in r.getMessage()]
    assert logged and logged[0].exc_info and "broadcast" in str(logged[0].exc_info[1])
