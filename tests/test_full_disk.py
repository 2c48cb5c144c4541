"""A full disk is an answer, not a 500: uploads get 507, reads keep working, a job that hits
ENOSPC ends ``failed`` with "disk full" and is never left ``running``.

For real, on a small tmpfs mounted for the test (needs root, as on the CI machine; skipped
with a message elsewhere) and unmounted afterwards.
"""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest

from tests.webhelpers import Api, make_app, running_worker
from web.store import JobStore

pytest_plugins = ("tests.webfixtures",)

DISK_MB = 24


@pytest.fixture
def small_disk(tmp_path):
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0:
        pytest.skip("the full-disk tests mount a tmpfs: run them as root (the CI machine does)")
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={DISK_MB}m", "tmpfs", str(mount)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def fill(disk: Path, leave_bytes: int = 0) -> Path:
    """Take all free space on ``disk`` but ``leave_bytes``; return the filler file."""
    filler = disk / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    try:
        for size in (1 << 20, 4096, 512, 1):
            while os.statvfs(disk).f_bavail * os.statvfs(disk).f_frsize > leave_bytes + size:
                try:
                    os.write(fd, b"\0" * size)
                except OSError:
                    break
    finally:
        os.close(fd)
    return filler


def assert_507(response) -> None:
    assert response.status_code == 507, response.get_data(as_text=True)
    body = response.get_json()["error"]
    assert body["code"] == "insufficient_storage" and "disk is full" in body["message"]


def test_upload_on_a_full_disk_is_507_and_reads_keep_answering(small_disk, clips):
    data = small_disk / "data"
    app = make_app(data)
    api = Api(app.test_client())
    first = api.upload(clips.small).get_json()
    fill(small_disk)
    assert_507(api.upload(clips.long))
    assert_507(api.upload(data=os.urandom(2 << 20), name="big.mp4"))
    assert list((data / "tmp").iterdir()) == []
    assert [p.name for p in (data / "jobs").iterdir()] == [first["id"]]
    listing = api.get("/api/jobs")
    assert listing.status_code == 200 and listing.get_json()["total"] == 1
    assert api.get(f"/api/jobs/{first['id']}").status_code == 200
    assert api.get("/api/health").status_code == 200


def test_upload_bigger_than_the_space_left_is_507_and_leaves_nothing(small_disk, clips):
    data = small_disk / "data"
    api = Api(make_app(data).test_client())
    fill(small_disk, leave_bytes=512 << 10)
    assert_507(api.upload(data=os.urandom(3 << 20), name="big.mp4"))
    assert list((data / "tmp").iterdir()) == [] and list((data / "jobs").iterdir()) == []
    assert api.get("/api/jobs").status_code == 200


@pytest.mark.slow
def test_job_that_hits_a_full_disk_fails_with_disk_full_and_the_worker_goes_on(small_disk, tmp_path, clips):
    data = small_disk / "data"
    api = Api(make_app(data).test_client())
    store = JobStore(data / "jobs.sqlite3")
    job = api.upload(clips.long).get_json()
    with running_worker(data, tmp_path / "worker.log"):
        api.wait_running(job["id"])
        filler = fill(small_disk)  # the disk fills up while the job writes its video
        final, _ = api.wait(job["id"])
        assert final["status"] == "failed", final
        assert final["error"].startswith("disk full"), final["error"]
        assert not [p.name for p in (data / "jobs" / job["id"]).iterdir() if p.name != "input"]
        assert store.count("running") == 0
        filler.unlink()
        again = api.upload(clips.small).get_json()
        done, _ = api.wait(again["id"])
        assert done["status"] == "done"
    log = (tmp_path / "worker.log").read_text()
    assert "disk full" in log
    time.sleep(0)  # nothing else: the fixture unmounts the disk
