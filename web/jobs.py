"""The job's vocabulary: its status words and the layout of its folder (no Flask, no huey).

``JobStatus`` names the states a job goes through (``queued`` -> ``running`` -> ``done``
or ``failed``); the values are the words stored and served. ``JobFolder`` is the one place
that knows where a job's files are: ``<data dir>/jobs/<job id>/`` holding the upload, the
annotated video, the two telemetry files and the calibration, each under a fixed name (a
folder is named by the job id, never by the client).
"""

from __future__ import annotations

import enum
import shutil
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from .settings import data_paths


class JobStatus(str, enum.Enum):
    """Where a job is; ``queued`` and ``running`` are active."""

    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class JobFolder:
    """The files of one job.

    Raises
    ------
    ValueError
        From ``of``: a job id that would step out of the jobs folder.
    """

    root: Path
    INPUT: ClassVar[str] = "input"
    VIDEO: ClassVar[str] = "output.mp4"
    TELEMETRY_JSON: ClassVar[str] = "telemetry.json"
    TELEMETRY_CSV: ClassVar[str] = "telemetry.csv"
    CAMERA: ClassVar[str] = "camera.json"

    @classmethod
    def of(cls, settings: Mapping[str, Any], job_id: str) -> JobFolder:
        jobs = data_paths(settings)["jobs"]
        root = jobs / job_id
        # the id comes from our own store, but never let a path step out of the jobs folder
        if root.parent != jobs:
            raise ValueError(f"bad job id {job_id!r}")
        return cls(root)

    @property
    def input(self) -> Path:
        """The upload as stored (its client name is metadata only)."""
        return self.root / self.INPUT

    @property
    def video(self) -> Path:
        return self.root / self.VIDEO

    @property
    def telemetry_json(self) -> Path:
        return self.root / self.TELEMETRY_JSON

    @property
    def telemetry_csv(self) -> Path:
        return self.root / self.TELEMETRY_CSV

    @property
    def camera(self) -> Path:
        return self.root / self.CAMERA

    def remove(self) -> None:
        """Delete the folder and everything in it (idempotent)."""
        shutil.rmtree(self.root, ignore_errors=True)


__all__ = ["JobFolder", "JobStatus"]
