"""HTTP details: range answers (206 / 416 with ``Content-Range: bytes */N`` / 200 for a Range
that does not parse or asks for several ranges), and the error table in the OpenAPI document.
"""

from __future__ import annotations

import pytest

from tests.webhelpers import Api, make_app
from web.store import JobStore

pytest_plugins = ("tests.webfixtures",)

SIZE = 5000


@pytest.fixture
def done_job(tmp_path, clips):
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    job = api.upload(clips.small).get_json()
    store = JobStore(data / "jobs.sqlite3")
    store.claim(job["id"], "lease")
    (data / "jobs" / job["id"] / "output.mp4").write_bytes(bytes(range(256)) * (SIZE // 256) + b"x" * (SIZE % 256))
    store.finish(job["id"], "lease", summary={}, frames_done=10)
    return api, f"/api/jobs/{job['id']}/video"


@pytest.mark.parametrize("header", [f"bytes={SIZE}-", "bytes=999999999-", f"bytes={SIZE + 10}-{SIZE + 20}"])
def test_range_outside_the_file_is_416_with_content_range(done_job, header):
    api, url = done_job
    response = api.get(url, Range=header)
    assert response.status_code == 416
    assert response.headers["Content-Range"] == f"bytes */{SIZE}"
    assert response.get_json()["error"]["code"] == "range_not_satisfiable"


@pytest.mark.parametrize("header", ["bytes=0-10,20-30", "bytes=0-1,-5", "bytes=abc", "items=0-10", "bytes=10-5",
                                    "bytes==0-1", "bytes=-", ";;;", "bytes=0-10, 5-8"])
def test_malformed_or_multi_range_gets_the_whole_file(done_job, header):
    api, url = done_job
    response = api.get(url, Range=header)
    assert response.status_code == 200, (header, response.status_code)
    assert len(response.get_data()) == SIZE and "Content-Range" not in response.headers


@pytest.mark.parametrize("header,first,last", [("bytes=0-99", 0, 99), (f"bytes={SIZE - 10}-", SIZE - 10, SIZE - 1),
                                               ("bytes=-10", SIZE - 10, SIZE - 1), ("bytes=10-999999", 10, SIZE - 1)])
def test_one_satisfiable_range_is_206(done_job, header, first, last):
    api, url = done_job
    response = api.get(url, Range=header)
    assert response.status_code == 206
    assert response.headers["Content-Range"] == f"bytes {first}-{last}/{SIZE}"
    assert len(response.get_data()) == last - first + 1


def test_error_codes_are_in_the_openapi_document(client):
    doc = client.get("/api/openapi.json").get_json()
    text = str(doc)
    for code in ("range_not_satisfiable", "insufficient_storage", "too_small", "queue_unavailable", "busy"):
        assert code in text, code
    video = doc["paths"]["/api/jobs/{job_id}/video"]["get"]["responses"]
    assert "416" in video and "200" in video and "206" in video
    assert "507" in doc["paths"]["/api/jobs"]["post"]["responses"]
