"""One JSON error shape for the API, ``{"error": {"code", "message"}}``; HTML for pages.

Handlers are registered on the app (not only the API blueprint) because 404 and 405
for unknown API URLs are raised while routing, before any blueprint is chosen; the
request path decides which shape a client gets.
"""

from __future__ import annotations

import logging
import sqlite3

from flask import Flask, current_app, jsonify, render_template, request
from werkzeug.exceptions import HTTPException

from .faults import DISK_FULL_MESSAGE, internal_error_message, is_disk_full

log = logging.getLogger("lane.web")

API_PREFIX = "/api"

# Error code for each status the API answers with, when a view gives no better one.
CODES = {
    400: "bad_request",
    401: "unauthorized",
    404: "not_found",
    405: "method_not_allowed",
    409: "not_ready",
    413: "too_large",
    415: "unsupported_media_type",
    416: "range_not_satisfiable",
    422: "unprocessable_video",
    429: "too_many_requests",
    500: "internal_error",
    501: "not_implemented",
    503: "unavailable",
    507: "insufficient_storage",
}

__all__ = ["CODES", "DISK_FULL_MESSAGE", "ApiError", "error_response", "human_size", "is_disk_full",
           "register_error_handlers"]


class ApiError(Exception):
    """An error answer: HTTP status, a stable machine code and a message for people."""

    def __init__(self, status: int, code: str, message: str, headers: dict[str, str] | None = None):
        super().__init__(message)
        self.status, self.code, self.message = status, code, message
        self.headers = headers or {}


def error_response(status: int, code: str, message: str, headers: dict[str, str] | None = None):
    response = jsonify({"error": {"code": code, "message": message}})
    response.status_code = status
    response.headers.update(headers or {})
    return response


def _is_api_request() -> bool:
    return request.path == API_PREFIX or request.path.startswith(API_PREFIX + "/")


def human_size(n: int) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} bytes"


def _message(exc: HTTPException) -> str:
    if exc.code == 413:
        return f"the upload is larger than the limit of {human_size(current_app.config['MAX_UPLOAD_BYTES'])}"
    if exc.code == 404:
        return "no such resource"
    if exc.code == 405:
        return f"method {request.method} is not allowed here"
    if exc.code == 500:
        return "internal error; the server log has the details"
    return exc.description or exc.name


def register_error_handlers(app: Flask) -> None:
    @app.errorhandler(ApiError)
    def handle_api_error(exc: ApiError):
        return error_response(exc.status, exc.code, exc.message, exc.headers)

    @app.errorhandler(OSError)
    @app.errorhandler(sqlite3.Error)
    def handle_storage_error(exc: Exception):
        # a full disk is an answer (507), whichever write hit it; anything else is a bug
        if not is_disk_full(exc):
            raise exc
        log.error("disk full on %s %s: %s", request.method, request.path, exc)
        if _is_api_request():
            return error_response(507, "insufficient_storage", DISK_FULL_MESSAGE)
        return render_template("error.html", status=507, title="Insufficient Storage",
                               message=DISK_FULL_MESSAGE), 507

    @app.errorhandler(HTTPException)
    def handle_http_error(exc: HTTPException):
        headers = {}
        original = getattr(exc, "original_exception", None)
        if original is not None and is_disk_full(original):
            return handle_storage_error(original)
        if original is not None:
            # an unhandled exception arrives here as a 500 wrapping it: the user gets a
            # reference, the log the traceback under it
            message = internal_error_message(original, f"{request.method} {request.path}")
            if _is_api_request():
                return error_response(500, "internal_error", message)
            return render_template("error.html", status=500, title="Internal Server Error", message=message), 500
        if exc.code == 405 and exc.valid_methods:
            headers["Allow"] = ", ".join(exc.valid_methods)
        if exc.code == 416 and getattr(exc, "length", None) is not None:
            headers["Content-Range"] = f"bytes */{exc.length}"
        if _is_api_request():
            return error_response(exc.code or 500, CODES.get(exc.code or 500, "error"), _message(exc), headers)
        return render_template("error.html", status=exc.code, title=exc.name,
                               message=_message(exc)), exc.code or 500, headers
