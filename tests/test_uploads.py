"""Hostile uploads and API errors: each case has its exact status and error code.

No worker runs here: accepted jobs simply stay queued. Decisions (see web/uploads.py):
an MP4 cut before its index is not openable -> 415; one whose header survived but no
frame decodes -> 422; an audio-only file is not a video -> 415.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.webhelpers import ROOT, Api, make_app
from web.store import JobStore

JOB_ID = re.compile(r"^[A-Za-z0-9_-]{22}$")

# fixtures: app, client, api, clips
pytest_plugins = ("tests.webfixtures",)


def assert_error(response, status: int, code: str, message_part: str = "") -> dict:
    assert response.status_code == status, response.get_data(as_text=True)
    assert response.mimetype == "application/json"
    body = response.get_json()
    assert set(body) == {"error"} and set(body["error"]) == {"code", "message"}
    assert body["error"]["code"] == code
    assert message_part.lower() in body["error"]["message"].lower()
    return body


def nothing_stored(app) -> bool:
    jobs_dir = Path(app.config["DATA_DIR"]) / "jobs"
    store = JobStore(Path(app.config["DATA_DIR"]) / "jobs.sqlite3")
    return not any(jobs_dir.iterdir()) and store.count("queued", "running", "done", "failed") == 0


# (case, how to upload, status, code, words of the message)
BAD_UPLOADS = [
    ("no field", dict(), 400, "no_file", "field `video`"),
    ("wrong field name", dict(clip="small", field_name="file"), 400, "no_file", "field `video`"),
    ("empty file", dict(data=b"", name="empty.mp4"), 400, "empty_file", "empty.mp4 is empty"),
    ("jpeg named .mp4", dict(clip="jpeg", name="holiday.mp4"), 415, "unsupported_media_type",
     "holiday.mp4 is a still image"),
    ("random bytes", dict(clip="random_bytes", name="clip.mp4"), 415, "unsupported_media_type",
     "clip.mp4 is not a readable video"),
    ("truncated mp4, index lost", dict(clip="truncated_index", name="cut.mp4"), 415,
     "unsupported_media_type", "cut.mp4 is not a readable video"),
    ("truncated mp4, header only", dict(clip="header_only", name="cut.mp4"), 422,
     "no_decodable_frames", "not one frame of it decodes"),
    ("audio only", dict(clip="audio_only", name="song.mp4"), 415, "unsupported_media_type",
     "song.mp4 holds no video stream"),
    ("options not JSON", dict(clip="small", options="{inset: yes"), 400, "bad_options", "not valid JSON"),
    ("options not an object", dict(clip="small", options="[1, 2]"), 400, "bad_options", "JSON object"),
    ("unknown option", dict(clip="small", options='{"speed": 2}'), 400, "bad_options",
     "unknown key(s) in `options`: speed"),
    ("inset not a bool", dict(clip="small", options='{"inset": "no"}'), 400, "bad_options", "`options.inset`"),
    ("unknown preset", dict(clip="small", options='{"preset": "warp"}'), 400, "bad_options", "`options.preset`"),
    ("unknown config key", dict(clip="small", options='{"config": {"hud": {"glow": 1}}}'), 400,
     "bad_options", "unknown key(s) in `config.hud`: glow"),
    ("camera not a calibration", dict(clip="small", options='{"camera": {"fx": 1}}'), 400, "bad_options",
     "not a camera calibration"),
]


@pytest.mark.parametrize("case, how, status, code, words", BAD_UPLOADS, ids=[c[0] for c in BAD_UPLOADS])
def test_bad_upload_is_refused_and_leaves_nothing(app, api, clips, case, how, status, code, words):
    how = dict(how)
    clip = how.pop("clip", None)
    response = api.upload(getattr(clips, clip) if clip else None, **how)
    assert_error(response, status, code, words)
    assert nothing_stored(app)


def test_oversized_upload_is_413(tmp_path, clips):
    app = make_app(tmp_path / "data", MAX_UPLOAD_BYTES=4096)
    api = Api(app.test_client())
    assert clips.road.stat().st_size > 4096
    assert_error(api.upload(clips.road), 413, "too_large", "limit")
    assert nothing_stored(app)


def test_file_just_over_the_cap_inside_the_multipart_slack_is_413(tmp_path, clips):
    size = clips.small.stat().st_size
    app = make_app(tmp_path / "data", MAX_UPLOAD_BYTES=size - 1)
    assert_error(Api(app.test_client()).upload(clips.small), 413, "too_large", f"{size} bytes")
    assert nothing_stored(app)


def test_too_long_video_is_422(tmp_path, clips):
    app = make_app(tmp_path / "data", MAX_DURATION_S=0.5)  # the small clip lasts 1 s
    assert_error(Api(app.test_client()).upload(clips.small, name="long.mp4"), 422, "too_long",
                 "long.mp4 lasts 1 s; the limit is 0 s")
    assert nothing_stored(app)


def test_path_in_filename_is_only_metadata(app, api, clips):
    response = api.upload(clips.small, name="../../x.mp4")
    assert response.status_code == 202
    job = response.get_json()
    assert JOB_ID.match(job["id"])
    assert job["input"]["filename"] == "x.mp4"
    data = Path(app.config["DATA_DIR"])
    # stored under the generated id, nothing written next to (or above) the data folder
    assert sorted(p.name for p in (data / "jobs" / job["id"]).iterdir()) == ["input"]
    assert not (data.parent / "x.mp4").exists() and not (data / "x.mp4").exists()
    assert (data / "jobs" / job["id"] / "input").read_bytes() == clips.small.read_bytes()


def test_non_ascii_filename_is_kept_readable(app, api, clips):
    response = api.upload(clips.small, name="Fahrt über den Paß 東京.mp4")
    assert response.status_code == 202
    job = response.get_json()
    assert job["input"]["filename"] == "Fahrt über den Paß 東京.mp4"
    stored = JobStore(Path(app.config["DATA_DIR"]) / "jobs.sqlite3").get(job["id"])
    assert stored.input["ascii_filename"] == "Fahrt_uber_den_Pa_.mp4"


def test_accepted_upload_answers_202_with_location_and_metadata(api, clips):
    response = api.upload(clips.small, options=json.dumps({"inset": False, "preset": "ultrafast"}))
    assert response.status_code == 202
    job = response.get_json()
    assert response.headers["Location"] == f"/api/jobs/{job['id']}" == job["links"]["self"]
    assert job["status"] == "queued" and job["progress"] == 0.0 and job["frames_done"] == 0
    assert job["input"] == {"filename": "small.mp4", "size": clips.small.stat().st_size, "duration": 1.0,
                            "fps": 10.0, "width": 160, "height": 120}
    assert job["frames_total"] == 10
    assert job["options"] == {"inset": False, "preset": "ultrafast"}
    assert job["links"]["page"] == f"/jobs/{job['id']}"


def test_queue_full_is_503(tmp_path, clips):
    api = Api(make_app(tmp_path / "data", MAX_QUEUED=1).test_client())
    assert api.upload(clips.small).status_code == 202
    response = api.upload(clips.small)
    assert_error(response, 503, "queue_full", "try again")
    assert response.headers["Retry-After"] == "60"


@pytest.mark.parametrize("method, path", [
    ("get", "/api/jobs/{id}"), ("delete", "/api/jobs/{id}"),
    ("get", "/api/jobs/{id}/video"), ("get", "/api/jobs/{id}/telemetry"),
])
@pytest.mark.parametrize("job_id, code", [
    ("AAAAAAAAAAAAAAAAAAAAAA", "job_not_found"),   # well-formed, unknown
    ("x", "job_not_found"),                        # malformed: never looked up
    ("..%2F..%2Fetc", "not_found"),                # a path: matches no route at all
])
def test_unknown_job_is_404(client, method, path, job_id, code):
    response = getattr(client, method)(path.format(id=job_id))
    assert_error(response, 404, code)


def test_unknown_api_url_and_method_answer_json(client):
    assert_error(client.get("/api/nothing-here"), 404, "not_found")
    response = client.put("/api/jobs")
    assert_error(response, 405, "method_not_allowed", "PUT")
    assert "POST" in response.headers["Allow"]


def test_pages_answer_html_errors(client):
    response = client.get("/jobs/AAAAAAAAAAAAAAAAAAAAAA")
    assert response.status_code == 404 and response.mimetype == "text/html"


def test_results_of_a_queued_job_are_409(api, clips):
    job = api.upload(clips.small).get_json()
    assert_error(api.get(f"/api/jobs/{job['id']}/video"), 409, "not_ready", "queued")
    assert_error(api.get(f"/api/jobs/{job['id']}/telemetry?format=csv"), 409, "not_ready")


def test_bad_paging_is_400(client):
    assert_error(client.get("/api/jobs?page=0"), 400, "bad_request", "page")
    assert_error(client.get("/api/jobs?per_page=1000"), 400, "bad_request", "per_page")


def test_token_is_required_when_configured(tmp_path, clips):
    app = make_app(tmp_path / "data", API_TOKEN="s3cret")
    client = app.test_client()
    response = Api(client).upload(clips.small)
    assert_error(response, 401, "unauthorized", "token")
    assert response.headers["WWW-Authenticate"].startswith("Bearer")
    assert_error(client.get("/api/jobs", headers={"Authorization": "Bearer wrong"}), 401, "unauthorized")
    assert nothing_stored(app)
    assert Api(client, {"Authorization": "Bearer s3cret"}).upload(clips.small).status_code == 202
    assert client.get("/api/jobs", headers={"X-API-Token": "s3cret"}).status_code == 200
    client.set_cookie("lane_token", "s3cret", path="/api")
    assert client.get("/api/jobs").status_code == 200
    # liveness and the API description stay open
    client.delete_cookie("lane_token", path="/api")
    assert client.get("/api/health").status_code == 200
    assert client.get("/api/openapi.json").status_code == 200


def test_delete_of_a_queued_job_removes_record_and_files(app, api, clips):
    job = api.upload(clips.small).get_json()
    folder = Path(app.config["DATA_DIR"]) / "jobs" / job["id"]
    assert folder.is_dir()
    assert api.client.delete(f"/api/jobs/{job['id']}").status_code == 204
    assert not folder.exists()
    assert_error(api.get(f"/api/jobs/{job['id']}"), 404, "job_not_found")


def test_unexpected_error_is_json_500_with_the_traceback_in_the_log(tmp_path, caplog):
    app = make_app(tmp_path / "data", TESTING=False)  # TESTING would re-raise instead of answering

    def boom():
        raise RuntimeError("kaboom")

    app.add_url_rule("/api/boom", "boom", boom)
    response = app.test_client().get("/api/boom")
    assert_error(response, 500, "internal_error", "internal error, reference ")
    assert "kaboom" not in response.get_data(as_text=True)
    reference = response.get_json()["error"]["message"].rsplit(" ", 1)[1]
    assert any(r.exc_info and "kaboom" in str(r.exc_info[1]) and reference in r.getMessage()
               for r in caplog.records)


def test_settings_come_from_defaults_instance_config_environment_then_overrides(tmp_path, monkeypatch):
    from web.settings import load_settings

    data = tmp_path / "data"
    data.mkdir()
    (data / "config.json").write_text(json.dumps({"max_upload_bytes": "2M", "workers": 3, "port": 6000}))
    monkeypatch.setenv("LANE_DATA_DIR", str(data))
    monkeypatch.setenv("LANE_WORKERS", "4")
    monkeypatch.setenv("LANE_MAX_DURATION_S", "120")
    settings = load_settings({"PORT": 7000})
    assert settings["DATA_DIR"] == str(data.resolve())
    assert settings["MAX_UPLOAD_BYTES"] == 2 * 1024 * 1024      # instance config
    assert settings["WORKERS"] == 4                             # environment beats instance config
    assert settings["MAX_DURATION_S"] == 120.0                  # environment
    assert settings["PORT"] == 7000                             # overrides (flags) beat everything
    assert settings["RETENTION_HOURS"] == 168.0                 # default
    app = make_app(data)
    assert app.config["MAX_UPLOAD_BYTES"] == 2 * 1024 * 1024 and app.config["WORKERS"] == 4


@pytest.mark.parametrize("source, message", [
    ({"LANE_WORKERS": "many"}, "setting WORKERS from the environment"),
    ({"LANE_MAX_UPLOAD_BYTES": "12 parsecs"}, "is not a size"),
    ({"LANE_PORT": "70000"}, "must be 0..65535"),
])
def test_bad_setting_is_named(tmp_path, source, message):
    from web.settings import load_settings

    with pytest.raises(ValueError, match=re.escape(message)):
        load_settings({"DATA_DIR": str(tmp_path)}, environ=source)


def test_unreachable_queue_is_503_and_keeps_nothing(tmp_path, clips):
    # port 1 on loopback: nothing listens there, the connection is refused at once
    app = make_app(tmp_path / "data", QUEUE="redis://127.0.0.1:1/0")
    api = Api(app.test_client())
    response = api.upload(clips.small)
    assert_error(response, 503, "queue_unavailable", "not reachable")
    assert response.headers["Retry-After"] == "30"
    assert nothing_stored(app)
    assert_error(api.get("/api/health"), 503, "queue_unavailable", "not reachable")


def test_web_process_never_loads_the_job_code(tmp_path, clips):
    # a fresh interpreter: what the web process has imported after taking an upload
    script = f"""
import json, sys
from app import create_app
from tests.webhelpers import Api
app = create_app({{"DATA_DIR": {str(tmp_path / "data")!r}}})
assert Api(app.test_client()).upload(__import__("pathlib").Path({str(clips.small)!r})).status_code == 202
print(json.dumps(sorted(m for m in sys.modules if m.startswith(("lane", "web", "flask", "huey")))))
"""
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    loaded = set(json.loads(out.stdout.strip().splitlines()[-1]))
    assert "lane.io.video" in loaded                                        # probing
    stages = {"lane.geometry.road", "lane.markings.threshold", "lane.lines.detect", "lane.tracking.tracker"}
    # the worker's module (its consumer loop) stays out; huey.consumer itself cannot, since
    # huey's own api module imports it and the web process enqueues through huey
    assert "web.worker" not in loaded
    # the job runs in a worker
    assert not loaded & {"lane.annotate", "lane.pipeline", "lane.render.hud", "lane.io.telemetry", *stages}


def test_worker_code_never_loads_flask():
    # the job function and the worker know nothing of requests
    script = "import sys, web.worker, web.tasks; print('flask' in sys.modules, 'werkzeug' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.stdout.split() == ["False", "False"], out.stderr
