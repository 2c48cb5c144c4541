"""HTML pages: shells rendered by the server; the data comes from /api through static/app.js.

The pages hold no job data themselves, so the API token (when one is set) guards
everything in one place and the pages need no login of their own.
"""

from __future__ import annotations

from flask import Blueprint, current_app, render_template

from .services import get_job_or_404

bp = Blueprint("pages", __name__)


def _limits() -> dict[str, float]:
    return {"max_upload_bytes": current_app.config["MAX_UPLOAD_BYTES"],
            "max_duration_s": current_app.config["MAX_DURATION_S"]}


@bp.get("/")
def index():
    """Show the upload page."""
    return render_template("index.html", job_id=None, **_limits())


@bp.get("/jobs")
def jobs():
    """Show the list of jobs."""
    return render_template("jobs.html")


@bp.get("/jobs/<job_id>")
def job(job_id: str):
    """Show one job: progress, then the result, its summary and its chart."""
    return render_template("index.html", job_id=get_job_or_404(job_id).id, **_limits())
