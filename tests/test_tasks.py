"""web.tasks: the queue a setting asks for, and job folders that cannot step outside the data dir."""

import pytest

from web.tasks import make_huey, remove_job_files


def settings(tmp_path, queue=""):
    return {"DATA_DIR": str(tmp_path), "QUEUE": queue, "QUEUE_NAME": "t"}


def test_an_empty_queue_setting_is_sqlite_in_the_data_dir(tmp_path):
    huey, backend = make_huey(settings(tmp_path))
    assert backend == "sqlite"
    assert (tmp_path / "queue.sqlite3").parent.is_dir()


@pytest.mark.parametrize("url", ["amqp://127.0.0.1", "sqlite:///x.db", "127.0.0.1:6379"])
def test_other_queue_urls_are_refused_by_name(tmp_path, url):
    with pytest.raises(ValueError, match="QUEUE must be empty"):
        make_huey(settings(tmp_path, url))


def test_removing_a_job_folder_removes_it_and_nothing_beside_it(tmp_path):
    job = tmp_path / "jobs" / "abc123"
    job.mkdir(parents=True)
    (job / "input").write_bytes(b"x")
    keep = tmp_path / "jobs" / "other"
    keep.mkdir()
    remove_job_files(settings(tmp_path), "abc123")
    assert not job.exists() and keep.is_dir()
    remove_job_files(settings(tmp_path), "abc123")            # again: nothing to do, no error


@pytest.mark.parametrize("job_id", ["../escape", "a/b", ".."])
def test_a_job_id_that_leaves_the_jobs_folder_is_refused(tmp_path, job_id):
    (tmp_path / "jobs").mkdir()
    (tmp_path / "escape").mkdir()
    with pytest.raises(ValueError, match="bad job id"):
        remove_job_files(settings(tmp_path), job_id)
    assert (tmp_path / "escape").is_dir()
