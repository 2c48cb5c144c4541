"""The JSON API under /api: thin views over the job store, the queue and the job folders."""

from __future__ import annotations

import hmac
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from urllib.parse import quote

from flask import Blueprint, current_app, jsonify, request, send_from_directory, url_for
from werkzeug.http import parse_range_header

from .errors import ApiError
from .jobs import JobFolder, JobStatus
from .openapi import openapi_document
from .services import get_job_or_404, services
from .settings import WORKER_ALIVE_S
from .store import Job
from .tasks import remove_job_files
from .uploads import accept_upload

bp = Blueprint("api", __name__, url_prefix="/api")

TOKEN_COOKIE = "lane_token"
# Readable without the token: a load balancer's probe and the API description hold no job data.
OPEN_ENDPOINTS = {"api.health", "api.openapi"}
PER_PAGE_DEFAULT, PER_PAGE_MAX = 20, 100


def _iso(ts: float | None) -> str | None:
    if ts is None:
        return None
    return datetime.fromtimestamp(ts, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def job_links(job: Job) -> dict[str, str]:
    links = {"self": url_for("api.get_job", job_id=job.id), "page": url_for("pages.job", job_id=job.id)}
    if job.status is JobStatus.DONE:
        links.update(
            video=url_for("api.job_video", job_id=job.id),
            download=url_for("api.job_video", job_id=job.id, download=1),
            telemetry=url_for("api.job_telemetry", job_id=job.id),
            telemetry_csv=url_for("api.job_telemetry", job_id=job.id, format="csv"),
        )
    return links


def job_json(job: Job) -> dict[str, Any]:
    meta = job.input
    return {
        "id": job.id,
        "status": job.status,
        "progress": job.progress,
        "frames_done": job.frames_done,
        "frames_total": job.frames_total,
        "error": job.error,
        "created_at": _iso(job.created_at),
        "started_at": _iso(job.started_at),
        "finished_at": _iso(job.finished_at),
        "attempts": job.attempts,
        "input": {k: meta.get(k) for k in ("filename", "size", "duration", "fps", "width", "height")},
        # the calibration itself is bulky and of no use to the client: say only that it is set
        "options": {k: (True if k == "camera" else v) for k, v in job.options.items()},
        "summary": job.summary,
        "links": job_links(job),
    }


def _check_range(size: int) -> None:
    """Answer 416 for a range outside the file; drop a malformed or multi-range header.

    One satisfiable range gets 206 (werkzeug); a ``Range`` that does not parse, or asks for
    several ranges (a multipart answer werkzeug cannot make), is ignored: the whole file,
    200, as RFC 9110 allows.
    """
    header = request.environ.get("HTTP_RANGE")
    if not header:
        return
    parsed = parse_range_header(header)
    if parsed is None or parsed.units != "bytes" or len(parsed.ranges) != 1:
        request.environ.pop("HTTP_RANGE", None)
        return
    if size > 0 and parsed.range_for_length(size) is None:
        raise ApiError(416, "range_not_satisfiable", f"the range {header!r} is outside the file's {size} bytes",
                       {"Content-Range": f"bytes */{size}"})


def _send_result(job: Job, folder: Path, name: str, mimetype: str, suffix: str):
    """Send one result file; with ?download=1 as an attachment named after the upload."""
    _check_range((folder / name).stat().st_size)
    response = send_from_directory(folder, name, mimetype=mimetype, conditional=True, max_age=0)
    if request.args.get("download") not in (None, "", "0"):
        # both names: Flask's own ASCII fallback turns a non-ASCII name into "-lanes.mp4"
        readable = f"{Path(job.input.get('filename') or 'video').stem or 'video'}{suffix}"
        plain = f"{Path(job.input.get('ascii_filename') or 'video').stem or 'video'}{suffix}"
        response.headers["Content-Disposition"] = (
            f'attachment; filename="{plain}"; filename*=UTF-8\'\'{quote(readable, safe="")}')
    return response


def _job_file(job: Job, name: str) -> Path:
    if job.status is not JobStatus.DONE:
        raise ApiError(409, "not_ready", f"job {job.id} is {job.status}; results exist once it is done")
    folder = JobFolder.of(services().jobs_dir, job.id).root
    if not (folder / name).is_file():
        raise ApiError(404, "result_missing", f"the result file of job {job.id} is gone")
    return folder


@bp.before_request
def require_token() -> None:
    """Refuse API calls without the configured token (when one is configured)."""
    token = current_app.config.get("API_TOKEN")
    if not token or request.endpoint in OPEN_ENDPOINTS:
        return
    header = request.headers.get("Authorization", "")
    given = header[7:].strip() if header.lower().startswith("bearer ") else request.headers.get("X-API-Token")
    given = given or request.cookies.get(TOKEN_COOKIE) or ""
    if not hmac.compare_digest(given.encode(), token.encode()):
        raise ApiError(401, "unauthorized", "this server needs an API token: send `Authorization: Bearer <token>`",
                       {"WWW-Authenticate": 'Bearer realm="lane"'})


@bp.post("/jobs")
def create_job():
    """Accept a video upload and queue a job for it."""
    gate = current_app.extensions["lane.uploads"]
    with gate.upload():  # taken before the body is read: over the limit costs nothing
        job = accept_upload(request.files.get("video"), request.form.get("options"),
                            settings=current_app.config, services=services(), gate=gate)
    body = job_json(job)
    return body, 202, {"Location": body["links"]["self"]}


@bp.get("/jobs")
def list_jobs():
    """List jobs, newest first, one page at a time."""
    page = request.args.get("page", 1, type=int)
    per_page = request.args.get("per_page", PER_PAGE_DEFAULT, type=int)
    if page is None or page < 1 or per_page is None or not 1 <= per_page <= PER_PAGE_MAX:
        raise ApiError(400, "bad_request", f"`page` must be >= 1 and `per_page` 1..{PER_PAGE_MAX}")
    jobs, total = services().store.recent(limit=per_page, offset=(page - 1) * per_page)
    links = {"self": url_for(".list_jobs", page=page, per_page=per_page)}
    if page * per_page < total:
        links["next"] = url_for(".list_jobs", page=page + 1, per_page=per_page)
    if page > 1:
        links["prev"] = url_for(".list_jobs", page=page - 1, per_page=per_page)
    return {"jobs": [job_json(j) for j in jobs], "page": page, "per_page": per_page,
            "total": total, "links": links}


@bp.get("/jobs/<job_id>")
def get_job(job_id: str):
    """Return one job: status, progress, input metadata, summary and links."""
    return job_json(get_job_or_404(job_id))


@bp.delete("/jobs/<job_id>")
def delete_job(job_id: str):
    """Delete a job and its files; a queued or running job is cancelled."""
    job = get_job_or_404(job_id)
    # the record goes first: a worker running it sees it gone within a heartbeat and stops
    services().store.delete(job.id)
    remove_job_files(current_app.config, job.id)
    return "", 204


@bp.get("/jobs/<job_id>/video")
def job_video(job_id: str):
    """Stream the annotated H.264 MP4 (range requests; ?download=1 for an attachment)."""
    job = get_job_or_404(job_id)
    folder = _job_file(job, JobFolder.VIDEO)
    return _send_result(job, folder, JobFolder.VIDEO, "video/mp4", "-lanes.mp4")


@bp.get("/jobs/<job_id>/telemetry")
def job_telemetry(job_id: str):
    """Return the per-frame telemetry as JSON, or CSV with ?format=csv."""
    job = get_job_or_404(job_id)
    fmt = request.args.get("format", "json")
    if fmt not in ("json", "csv"):
        raise ApiError(400, "bad_request", "`format` must be json or csv")
    name, mimetype = (JobFolder.TELEMETRY_JSON, "application/json") if fmt == "json" else (JobFolder.TELEMETRY_CSV, "text/csv")
    folder = _job_file(job, name)
    return _send_result(job, folder, name, mimetype, f"-telemetry.{fmt}")


@bp.get("/health")
def health():
    """Report queue depth and whether a worker is alive."""
    svc = services()
    try:
        depth = svc.queue.depth()
    except Exception as exc:  # Redis unreachable: the service cannot take jobs
        raise ApiError(503, "queue_unavailable", f"the job queue is not reachable: {exc}") from exc
    workers = svc.store.live_workers(within_s=WORKER_ALIVE_S)
    return {
        "status": "ok" if workers else "degraded",
        "time": _iso(time.time()),
        "queue": {"backend": svc.queue.backend, "name": current_app.config["QUEUE_NAME"], "depth": depth,
                  "queued_jobs": svc.store.count(JobStatus.QUEUED), "running_jobs": svc.store.count(JobStatus.RUNNING)},
        "workers": {"alive": bool(workers), "count": len(workers),
                    "processes": sum(w["processes"] for w in workers),
                    "last_seen": _iso(max((w["seen_at"] for w in workers), default=None))},
        "limits": {"max_upload_bytes": current_app.config["MAX_UPLOAD_BYTES"],
                   "max_duration_s": current_app.config["MAX_DURATION_S"],
                   "max_queued": current_app.config["MAX_QUEUED"]},
    }


@bp.get("/openapi.json")
def openapi():
    """Return the OpenAPI 3 description of this API."""
    return jsonify(openapi_document())
