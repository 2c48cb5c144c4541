"""``/internal``: the file transfer of workers that share no disk with the web app.

Only workers call it, with ``Authorization: Bearer <WORKER_TOKEN>``; without a configured
worker token the whole prefix answers 404, and the user API token never opens it. The
web app stays the only owner of job files (through ``web.storage``).

``GET    /internal/jobs/<id>/files/<name>``           the file, ``X-Lane-Sha256``, Range for resuming
``GET    /internal/jobs/<id>/uploads/<name>``         ``{"offset": bytes received so far}``
``PUT    /internal/jobs/<id>/uploads/<name>?offset=N`` append the body at N (0 starts afresh)
``POST   /internal/jobs/<id>/uploads/<name>/commit``  ``{"size", "sha256"}``: checked, then published
``DELETE /internal/jobs/<id>/files/<name>``           an intermediate file (a merged segment)
"""

from __future__ import annotations

import hmac
import logging
import threading
import time
from collections.abc import Iterator

from flask import Blueprint, current_app, request, send_file

from .errors import ApiError
from .jobs import JobFolder, JobStatus
from .services import JOB_ID, services
from .storage import BLOCK, NAME, ChecksumMismatch, LocalStorage, Storage
from .tasks import remove_expired

log = logging.getLogger("lane.web")

bp = Blueprint("internal", __name__, url_prefix="/internal")
# The user's files: a worker reads them, never replaces them.
READ_ONLY = set(JobFolder.USER_FILES)
SHA_HEADER = "X-Lane-Sha256"
# With remote workers the web app owns retention (they never see its disk): at most this
# often, a request starts a clean-up thread, s.
CLEANUP_EVERY_S = 600.0
_cleanup_lock = threading.Lock()


@bp.before_app_request
def retention() -> None:
    """Delete expired jobs and their files now and then, off the request's thread."""
    app = current_app._get_current_object()
    if not app.config.get("WORKER_TOKEN"):
        return  # one machine: the worker beside us does it, as before
    now = time.monotonic()
    with _cleanup_lock:
        if now < app.extensions.get("lane_next_cleanup", 0.0):
            return
        app.extensions["lane_next_cleanup"] = now + CLEANUP_EVERY_S
    threading.Thread(target=_clean, args=(app,), name="retention", daemon=True).start()


def _clean(app) -> None:
    svc = app.extensions["lane"]
    try:
        removed = remove_expired(svc.store, app.config)
        if removed:
            log.info("removed %d job(s) past the retention time", removed)
    except Exception:  # the next window tries again
        log.exception("retention clean-up failed")
    finally:
        svc.store.close()


def storage() -> Storage:
    ext = current_app.extensions
    if "lane_storage" not in ext:
        ext["lane_storage"] = LocalStorage(services().jobs_dir)
    return ext["lane_storage"]


@bp.before_request
def require_worker_token() -> None:
    token = current_app.config.get("WORKER_TOKEN")
    if not token:
        raise ApiError(404, "not_found", "no such resource")  # no remote workers configured
    header = request.headers.get("Authorization", "")
    given = header[7:].strip() if header.lower().startswith("bearer ") else ""
    if not hmac.compare_digest(given.encode(), token.encode()):
        raise ApiError(401, "unauthorized", "this endpoint needs the worker token",
                       {"WWW-Authenticate": 'Bearer realm="lane-workers"'})


def _job(job_id: str, name: str, *, writing: bool):
    if not JOB_ID.match(job_id) or not NAME.match(name):
        raise ApiError(404, "not_found", "no such file")
    job = services().store.get(job_id)
    if job is None:
        raise ApiError(404, "job_not_found", f"no job with id {job_id!r}")
    if writing and (name in READ_ONLY or job.status is not JobStatus.RUNNING):
        raise ApiError(409, "not_writable", f"job {job_id} is {job.status}; {name} cannot be written")
    return job


@bp.get("/jobs/<job_id>/files/<name>")
def get_file(job_id: str, name: str):
    _job(job_id, name, writing=False)
    path = storage().path(job_id, name)
    if path is None:
        raise ApiError(404, "file_not_found", f"job {job_id} has no {name}")
    response = send_file(path, mimetype="application/octet-stream", conditional=True, max_age=0)
    response.headers[SHA_HEADER] = storage().checksum(job_id, name)
    return response


@bp.delete("/jobs/<job_id>/files/<name>")
def delete_file(job_id: str, name: str):
    _job(job_id, name, writing=False)
    if name in READ_ONLY:
        raise ApiError(409, "not_writable", f"{name} is the user's file")
    storage().remove(job_id, name)
    return "", 204


@bp.get("/jobs/<job_id>/uploads/<name>")
def upload_offset(job_id: str, name: str):
    _job(job_id, name, writing=True)
    return {"offset": storage().partial_size(job_id, name)}


def _body() -> Iterator[bytes]:
    stream = request.stream
    while block := stream.read(BLOCK):
        yield block


@bp.put("/jobs/<job_id>/uploads/<name>")
def upload_part(job_id: str, name: str):
    _job(job_id, name, writing=True)
    offset = request.args.get("offset", type=int)
    if offset is None or offset < 0:
        raise ApiError(400, "bad_request", "`offset` (bytes already sent) is required")
    try:
        size = storage().append(job_id, name, offset, _body())
    except ValueError as exc:
        raise ApiError(409, "bad_offset", "resume from the offset received so far",
                       {"X-Lane-Offset": str(storage().partial_size(job_id, name))}) from exc
    return {"offset": size}


@bp.post("/jobs/<job_id>/uploads/<name>/commit")
def commit_upload(job_id: str, name: str):
    _job(job_id, name, writing=True)
    body = request.get_json(silent=True) or {}
    size, digest = body.get("size"), body.get("sha256")
    if not isinstance(size, int) or not isinstance(digest, str):
        raise ApiError(400, "bad_request", "send {\"size\": bytes, \"sha256\": hex digest}")
    try:
        storage().commit(job_id, name, size=size, sha256=digest)
    except ChecksumMismatch as exc:
        raise ApiError(422, "checksum_mismatch", str(exc)) from exc
    return "", 204
