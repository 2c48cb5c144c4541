"""The OpenAPI 3 description of /api (a test checks it against the app's real routes)."""

from __future__ import annotations

from typing import Any

from .errors import CODES
from .jobs import JobStatus


def _error(description: str) -> dict[str, Any]:
    return {"description": description,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}


def _job_response(description: str) -> dict[str, Any]:
    return {"description": description,
            "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Job"}}}}


_JOB_ID = {"name": "job_id", "in": "path", "required": True, "description": "job id (server-generated)",
           "schema": {"type": "string", "pattern": "^[A-Za-z0-9_-]{22}$"}}
_DOWNLOAD = {"name": "download", "in": "query", "required": False,
             "description": "1: send as an attachment (Content-Disposition)",
             "schema": {"type": "integer", "enum": [0, 1]}}
_UNAUTHORIZED = _error("an API token is configured and was not sent")
_NOT_FOUND = _error("no job with this id")
_NOT_READY = _error("the job is not done yet (code not_ready)")
_RANGE_NOT_SATISFIABLE = {**_error("range_not_satisfiable: the one range asked for starts past the end"),
                          "headers": {"Content-Range": {"description": "bytes */<size of the file>",
                                                        "schema": {"type": "string"}}}}

_NUM = {"type": ["number", "null"]}
_INT = {"type": ["integer", "null"]}
_TIME = {"type": ["string", "null"], "format": "date-time"}

SCHEMAS: dict[str, Any] = {
    "Error": {
        "type": "object", "required": ["error"],
        "properties": {"error": {"type": "object", "required": ["code", "message"], "properties": {
            "code": {"type": "string", "examples": sorted(set(CODES.values()) | {
                "no_file", "empty_file", "bad_options", "job_not_found", "no_decodable_frames", "too_long",
                "queue_full", "queue_unavailable", "result_missing"})},
            "message": {"type": "string"}}}},
    },
    "Job": {
        "type": "object",
        "required": ["id", "status", "progress", "frames_done", "frames_total", "error", "created_at",
                     "started_at", "finished_at", "input", "summary", "links"],
        "properties": {
            "id": {"type": "string"},
            "status": {"type": "string", "enum": [str(s) for s in JobStatus]},
            "progress": {"type": "number", "minimum": 0, "maximum": 1},
            "frames_done": {"type": "integer"},
            "frames_total": _INT,
            "error": {"type": ["string", "null"]},
            "created_at": _TIME, "started_at": _TIME, "finished_at": _TIME,
            "attempts": {"type": "integer", "description": "runs started (a dead worker's job is retried once)"},
            "input": {"type": "object", "properties": {
                "filename": {"type": "string", "description": "the client's file name, sanitised (metadata only)"},
                "size": {"type": "integer"}, "duration": _NUM, "fps": _NUM, "width": _INT, "height": _INT}},
            "options": {"type": "object"},
            "summary": {"type": ["object", "null"],
                        "description": "per-video summary (lane.io.telemetry schema without frames) once done"},
            "links": {"type": "object", "additionalProperties": {"type": "string"}},
        },
    },
    "JobPage": {
        "type": "object",
        "properties": {"jobs": {"type": "array", "items": {"$ref": "#/components/schemas/Job"}},
                       "page": {"type": "integer"}, "per_page": {"type": "integer"},
                       "total": {"type": "integer"}, "links": {"type": "object"}},
    },
    "Options": {
        "type": "object", "additionalProperties": False,
        "properties": {
            "inset": {"type": "boolean", "description": "draw the bird's-eye inset (default on)"},
            "preset": {"type": "string", "description": "x264 preset",
                       "enum": ["ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow",
                                "slower", "veryslow"]},
            "camera": {"type": "object", "description": "calibration JSON from `python -m lane calibrate`"},
            "config": {"type": "object", "description": "lane.config.LaneConfig mapping (region override, tuning)"},
        },
    },
}

PATHS: dict[str, Any] = {
    "/api/jobs": {
        "post": {
            "summary": "Upload a video and queue a job",
            "operationId": "createJob",
            "requestBody": {"required": True, "content": {"multipart/form-data": {"schema": {
                "type": "object", "required": ["video"],
                "properties": {"video": {"type": "string", "format": "binary"},
                               "options": {"type": "string", "description": "JSON text of an Options object"}}}}}},
            "responses": {
                "202": {**_job_response("queued"), "headers": {"Location": {"schema": {"type": "string"}}}},
                "400": _error("no_file, empty_file or bad_options"),
                "401": _UNAUTHORIZED,
                "413": _error("larger than the upload limit"),
                "415": _error("unsupported_media_type: not a self-contained video container (image, audio only, "
                              "random bytes, truncated index, or a playlist/manifest such as DASH, HLS, ffconcat)"),
                "422": _error("no_decodable_frames, too_long or too_small (a side under 64 px)"),
                "503": _error("queue_full, queue_unavailable or busy (too many uploads at once; Retry-After)"),
                "507": _error("insufficient_storage: the server's disk is full; nothing was kept"),
            },
        },
        "get": {
            "summary": "List jobs, newest first",
            "operationId": "listJobs",
            "parameters": [
                {"name": "page", "in": "query", "schema": {"type": "integer", "minimum": 1, "default": 1}},
                {"name": "per_page", "in": "query",
                 "schema": {"type": "integer", "minimum": 1, "maximum": 100, "default": 20}}],
            "responses": {"200": {"description": "one page", "content": {
                                      "application/json": {"schema": {"$ref": "#/components/schemas/JobPage"}}}},
                          "400": _error("bad paging parameters"), "401": _UNAUTHORIZED},
        },
    },
    "/api/jobs/{job_id}": {
        "parameters": [_JOB_ID],
        "get": {"summary": "Get a job", "operationId": "getJob",
                "responses": {"200": _job_response("the job"), "401": _UNAUTHORIZED, "404": _NOT_FOUND}},
        "delete": {"summary": "Delete a job and its files (cancels it when queued or running)",
                   "operationId": "deleteJob",
                   "responses": {"204": {"description": "deleted"}, "401": _UNAUTHORIZED, "404": _NOT_FOUND}},
    },
    "/api/jobs/{job_id}/video": {
        "parameters": [_JOB_ID],
        "get": {"summary": "The annotated video (H.264 MP4, range requests)", "operationId": "getVideo",
                "parameters": [_DOWNLOAD,
                               {"name": "Range", "in": "header", "required": False, "schema": {"type": "string"}}],
                "responses": {"200": {"description": "the whole file (also when Range does not parse or names "
                                                     "several ranges)", "content": {"video/mp4": {}}},
                              "206": {"description": "the requested byte range", "content": {"video/mp4": {}}},
                              "401": _UNAUTHORIZED, "404": _NOT_FOUND, "409": _NOT_READY,
                              "416": _RANGE_NOT_SATISFIABLE}},
    },
    "/api/jobs/{job_id}/telemetry": {
        "parameters": [_JOB_ID],
        "get": {"summary": "Per-frame telemetry (lane.io.telemetry schema)", "operationId": "getTelemetry",
                "parameters": [{"name": "format", "in": "query",
                                "schema": {"type": "string", "enum": ["json", "csv"], "default": "json"}},
                               _DOWNLOAD],
                "responses": {"200": {"description": "telemetry",
                                      "content": {"application/json": {}, "text/csv": {}}},
                              "206": {"description": "the requested byte range"},
                              "400": _error("unknown format"), "401": _UNAUTHORIZED, "404": _NOT_FOUND,
                              "409": _NOT_READY, "416": _RANGE_NOT_SATISFIABLE}},
    },
    "/api/health": {
        "get": {"summary": "Queue depth and worker liveness (no token needed)", "operationId": "health",
                "responses": {"200": {"description": "status ok (a worker is alive) or degraded (none is)",
                                      "content": {"application/json": {}}},
                              "503": _error("the queue is unreachable")}},
    },
    "/api/openapi.json": {
        "get": {"summary": "This document (no token needed)", "operationId": "openapi",
                "responses": {"200": {"description": "OpenAPI 3.1 document", "content": {"application/json": {}}}}},
    },
}


def openapi_document() -> dict[str, Any]:
    return {
        "openapi": "3.1.0",
        "info": {"title": "Lane annotation API", "version": "1.0.0",
                 "description": "Upload dash-cam videos, follow their processing, download the annotated "
                                "video and its telemetry. Errors: {\"error\": {\"code\", \"message\"}}."},
        "paths": PATHS,
        "components": {
            "schemas": SCHEMAS,
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer",
                                           "description": "only when the server sets LANE_API_TOKEN"}},
        },
        "security": [{}, {"bearer": []}],
    }
