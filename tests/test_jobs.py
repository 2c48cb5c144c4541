"""web.jobs: the job status words the database and the API use, and the job folder's names."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from web.db import MIGRATIONS
from web.jobs import ACTIVE, STATUSES, JobFolder, JobStatus
from web.openapi import openapi_document

WORDS = ["queued", "running", "done", "failed"]  # stored in rows and sent by the API: must never change


def test_the_status_words_are_unchanged_and_every_one_the_schema_allows():
    assert [str(s) for s in JobStatus] == WORDS == list(STATUSES)
    assert set(ACTIVE) == {"queued", "running"}
    checks = [re.findall(r"'(\w+)'", m) for _, steps in MIGRATIONS for step in steps
              for m in re.findall(r"status\s+TEXT NOT NULL CHECK \(status IN \(([^)]*)\)\)", step)]
    assert len(checks) == 2, "the jobs and the segments tables each check their status"
    for allowed in checks:
        assert [JobStatus(w) for w in allowed] == list(JobStatus)


def test_the_api_document_lists_the_same_words():
    schema = openapi_document()["components"]["schemas"]["Job"]["properties"]["status"]
    assert schema["enum"] == WORDS


@pytest.mark.parametrize("job_id", ["abc", "-a", "x..y", "a b", ".hidden", "A_b-9"])
def test_every_path_of_a_job_stays_in_its_folder(tmp_path, job_id):
    folder = JobFolder.of(tmp_path, job_id)
    assert folder.root.parent == tmp_path and folder.root.name == job_id
    for path in (folder.input, folder.camera, folder.video, folder.telemetry_json, folder.telemetry_csv):
        assert path.parent == folder.root
    assert {p.name for p in (folder.input, folder.video, folder.telemetry_json, folder.telemetry_csv)} == {
        "input", "output.mp4", "telemetry.json", "telemetry.csv"}  # names other code and old data dirs rely on


@pytest.mark.parametrize("job_id", ["", ".", "..", "/x", "a/b", "../x", "a/../..", "x\0y", "/"])
def test_an_id_that_is_not_one_name_is_refused(tmp_path, job_id):
    with pytest.raises(ValueError, match="bad job id"):
        JobFolder.of(tmp_path, job_id)


def test_a_new_attempt_keeps_only_the_users_files(tmp_path):
    folder = JobFolder.of(tmp_path, "j")
    folder.root.mkdir()
    for name in (*JobFolder.USER_FILES, *JobFolder.RESULTS, ".output.mp4.part-1", *JobFolder.segment_names(0)):
        (folder.root / name).write_bytes(b"x")
    (folder.root / "sub").mkdir()
    folder.clear_attempt()
    assert sorted(p.name for p in folder.root.iterdir()) == sorted(["camera.json", "input", "sub"])
    assert not set(JobFolder.USER_FILES) & set(JobFolder.RESULTS)


def test_a_workspace_folder_needs_no_id(tmp_path):
    assert JobFolder(Path(tmp_path)).video == tmp_path / "output.mp4"
