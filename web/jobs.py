"""The two vocabularies of a job: its status, and the names of the files in its folder.

Flask-free: the store, the worker, the transfer sides (shared disk and HTTP) and the web
views all take them from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import ClassVar

__all__ = ["ACTIVE", "JobFolder", "JobStatus", "STATUSES"]


class JobStatus(str, Enum):
    """Where a job (or one of its segments) is; ``str()`` and JSON give the plain word.

    The database holds the word (its ``CHECK`` lists exactly these), so the API, the
    rows and the templates read the same as before the enum.
    """

    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"

    def __str__(self) -> str:
        return self.value


STATUSES = tuple(JobStatus)
ACTIVE = (JobStatus.QUEUED, JobStatus.RUNNING)


@dataclass(frozen=True)
class JobFolder:
    """The files of one job in ``root``: the web app's ``<jobs dir>/<id>/`` or a worker's workspace.

    The folder is named by the job id, never by the client; the file names are fixed here.
    ``JobFolder.of`` refuses an id that would step out of the jobs folder.
    """

    root: Path

    INPUT: ClassVar[str] = "input"             # the upload as received
    CAMERA: ClassVar[str] = "camera.json"      # the calibration given with it (optional)
    VIDEO: ClassVar[str] = "output.mp4"
    TELEMETRY_JSON: ClassVar[str] = "telemetry.json"
    TELEMETRY_CSV: ClassVar[str] = "telemetry.csv"
    USER_FILES: ClassVar[tuple[str, ...]] = (INPUT, CAMERA)   # kept by a retry, never written by a worker
    RESULTS: ClassVar[tuple[str, ...]] = (VIDEO, TELEMETRY_JSON, TELEMETRY_CSV)

    @classmethod
    def of(cls, jobs_dir: str | Path, job_id: str) -> JobFolder:
        """The folder of ``job_id`` under ``jobs_dir``; ``ValueError`` for an id that is not one name."""
        jobs_dir = Path(jobs_dir)
        root = jobs_dir / job_id
        if not job_id or job_id in (".", "..") or "\0" in job_id or root.parent != jobs_dir:
            raise ValueError(f"bad job id {job_id!r}")
        return cls(root)

    @property
    def input(self) -> Path:
        return self.root / self.INPUT

    @property
    def camera(self) -> Path:
        return self.root / self.CAMERA

    @property
    def video(self) -> Path:
        return self.root / self.VIDEO

    @property
    def telemetry_json(self) -> Path:
        return self.root / self.TELEMETRY_JSON

    @property
    def telemetry_csv(self) -> Path:
        return self.root / self.TELEMETRY_CSV

    @staticmethod
    def segment_names(idx: int) -> tuple[str, str]:
        """The intermediate files of segment ``idx``: its video and its telemetry."""
        return f"seg-{idx:03d}.mp4", f"seg-{idx:03d}.json"

    def clear_attempt(self) -> None:
        """Remove what an earlier attempt left (``.part`` files, partial results); keep the user's files."""
        for path in self.root.iterdir() if self.root.is_dir() else ():
            if path.name not in self.USER_FILES and path.is_file():
                path.unlink(missing_ok=True)
