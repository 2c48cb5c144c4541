"""Per-app services (job store, queue) kept in ``app.extensions``, and the job lookup.

Nothing is held at module level: two apps (or two processes) each get their own.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from flask import Flask, abort, current_app

from .errors import ApiError, _is_api_request
from .lifetime import hold_sqlite_open
from .settings import ensure_data_dir
from .store import Job, JobStore, open_store
from .tasks import JobQueue, make_queue

EXTENSION = "lane"
# secrets.token_urlsafe(16): 22 characters of [A-Za-z0-9_-]; anything else cannot be a job
JOB_ID = re.compile(r"^[A-Za-z0-9_-]{22}$")


@dataclass(frozen=True)
class Services:
    store: JobStore
    queue: JobQueue
    data_dir: Path
    jobs_dir: Path
    tmp_dir: Path


def init_services(app: Flask) -> Services:
    paths = ensure_data_dir(app.config)
    services = Services(store=open_store(app.config), queue=make_queue(app.config),
                        data_dir=paths["root"], jobs_dir=paths["jobs"], tmp_dir=paths["tmp"])
    app.extensions[EXTENSION] = services
    # the job and queue databases' WAL files stay while the app lives (a full disk keeps reading)
    app.extensions[EXTENSION + ".held"] = [hold_sqlite_open(paths[k]) for k in ("db", "queue")]
    return services


def services() -> Services:
    return current_app.extensions[EXTENSION]


def get_job_or_404(job_id: str) -> Job:
    """Return the job with this id, or answer 404 (JSON for the API, HTML for pages)."""
    job = services().store.get(job_id) if JOB_ID.match(job_id) else None
    if job is None:
        if _is_api_request():
            raise ApiError(404, "job_not_found", f"no job with id {job_id!r}")
        abort(404)
    return job
