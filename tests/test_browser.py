"""A real browser on the real app: ``python app.py`` in a subprocess, headless Chromium.

Uploads a clip through the page's file input, waits for the result and checks that the
<video> element loaded a playable duration. Screenshots go to the test's tmp folder; with
``LANE_UPDATE_SCREENSHOT=1`` the result page is also copied to docs/screenshot.png (the
README shows it), so an ordinary test run never dirties the work tree.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.webhelpers import ROOT, free_port, stop_process, wait_for_app, worker_env

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]
DOCS_SCREENSHOT = ROOT / "docs" / "screenshot.png"
# Longest wait for the page to show the result (upload + processing + video metadata), ms.
RESULT_TIMEOUT_MS = 90_000

pytestmark = [pytest.mark.browser, pytest.mark.slow]

# fixtures: app, client, api, clips
pytest_plugins = ("tests.webfixtures",)


@pytest.fixture
def start_server(tmp_path):
    """Start ``python app.py`` (with extra LANE_* settings) and return its base URL."""
    started: list[tuple[subprocess.Popen, object]] = []

    def start(**settings) -> str:
        port = free_port()
        log = open(tmp_path / f"app-{port}.log", "wb")
        proc = subprocess.Popen([sys.executable, "app.py", "--port", str(port), "--data-dir", str(tmp_path / "data")],
                                cwd=ROOT, env=worker_env(**settings), stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        started.append((proc, log))
        wait_for_app(port, proc)
        return f"http://127.0.0.1:{port}"

    yield start
    for proc, log in started:
        stop_process(proc)
        log.close()


@pytest.fixture
def server(start_server) -> str:
    return start_server()


@pytest.fixture
def page():
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} not found: install Debian's chromium (apt-get install chromium) for the browser test")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            context = browser.new_context(viewport={"width": 1100, "height": 900}, device_scale_factor=1)
            yield context.new_page()
        finally:
            browser.close()


def test_upload_in_the_browser_plays_the_result(server, page, clips, tmp_path):
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)

    page.goto(server + "/")
    assert page.locator("#drop-zone").get_attribute("tabindex") == "0"  # keyboard reachable
    assert page.locator("#upload-button").is_disabled()
    page.set_input_files("#video-input", str(clips.curve))
    assert "curve.mp4" in page.locator("#chosen-file").inner_text()
    page.click("#upload-button")

    page.wait_for_selector("#result-panel:not([hidden])", timeout=RESULT_TIMEOUT_MS)
    page.wait_for_function("document.getElementById('result-video').readyState >= 1", timeout=RESULT_TIMEOUT_MS)
    duration = page.eval_on_selector("#result-video", "v => v.duration")
    assert duration == pytest.approx(clips.road_frames / 25, abs=0.1)
    assert "/jobs/" in page.url  # the address bar points at the job: reload shows it again

    # downloads, summary and chart are filled in
    assert page.get_attribute("#dl-video", "href").endswith("/video?download=1")
    assert page.get_attribute("#dl-csv", "href").endswith("format=csv&download=1")
    assert "Frames" in page.inner_text("#summary")
    assert page.locator("#direction-table tbody tr").count() == 6
    page.wait_for_function("document.getElementById('chart-caption').textContent.length > 0")
    assert "Offset from the lane centre" in page.inner_text("#chart-caption")

    # show a frame (not a black box or a spinner) in the screenshot
    page.eval_on_selector("#result-video", """v => new Promise(done => {
        v.preload = "auto";
        v.addEventListener("seeked", () => done(), { once: true });
        v.currentTime = 3.0;
    })""")
    # fully buffered and idle: Chromium's controls stop showing their loading spinner
    page.wait_for_function("(v => v.readyState >= 3 && v.networkState === 1)(document.getElementById('result-video'))",
                           timeout=RESULT_TIMEOUT_MS)
    # headless Chromium keeps drawing the controls' loading spinner over a paused video;
    # the screenshot is of the page, so show the frame without the native controls
    page.eval_on_selector("#result-video", "v => v.removeAttribute('controls')")
    shot = tmp_path / "result.png"
    page.screenshot(path=str(shot), full_page=True)
    if os.environ.get("LANE_UPDATE_SCREENSHOT") == "1":
        DOCS_SCREENSHOT.parent.mkdir(exist_ok=True)
        shutil.copyfile(shot, DOCS_SCREENSHOT)
    page.eval_on_selector("#result-video", "v => v.setAttribute('controls', '')")

    # the jobs list shows it as done
    page.goto(server + "/jobs")
    page.wait_for_selector("#jobs-table tbody tr")
    assert "Done" in page.inner_text("#jobs-table tbody")
    assert errors == []


def test_page_explains_a_refused_upload(server, page, clips):
    page.goto(server + "/")
    page.set_input_files("#video-input", str(clips.jpeg))
    page.click("#upload-button")
    page.wait_for_selector("#error-box:not([hidden])", timeout=RESULT_TIMEOUT_MS)
    message = page.inner_text("#error-box")
    assert "not a video we can read" in message and "still image" in message
    assert page.is_visible("#upload-panel")


def test_page_asks_for_the_token_and_then_uses_it(start_server, page, clips):
    server = start_server(API_TOKEN="s3cret")
    page.goto(server + "/")
    page.set_input_files("#video-input", str(clips.small))
    page.click("#upload-button")
    page.wait_for_selector("#token-panel:not([hidden])", timeout=RESULT_TIMEOUT_MS)
    assert page.inner_text("#error-box") == "This server needs an API token."
    page.fill("#token-input", "s3cret")
    page.click("#token-form button")   # saves the cookie and retries the upload
    page.wait_for_selector("#result-panel:not([hidden])", timeout=RESULT_TIMEOUT_MS)
    # the <video> element fetches with the cookie too
    page.wait_for_function("document.getElementById('result-video').readyState >= 1", timeout=RESULT_TIMEOUT_MS)
    assert page.eval_on_selector("#result-video", "v => v.duration") == pytest.approx(1.0, abs=0.1)


def _lead(t: float) -> float:
    """15 m ahead for 4 s at 25 m/s (0.6 s headway), then closing at 6 m/s (ttc under 2.5 s)."""
    return 15.0 if t < 4.0 else max(7.0, 15.0 - 6.0 * (t - 4.0))


def test_events_are_listed_and_seek_the_player(server, page, tmp_path):
    from tests.media import make_drive_clip

    clip = make_drive_clip(tmp_path / "lead.mp4", size=(480, 270), frames=150, speed_mps=25.0, lead_distance_m=_lead)
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.goto(server + "/")
    page.set_input_files("#video-input", str(clip))
    page.click("#upload-button")
    page.wait_for_selector("#result-panel:not([hidden])", timeout=RESULT_TIMEOUT_MS)
    page.wait_for_function("document.getElementById('result-video').readyState >= 1", timeout=RESULT_TIMEOUT_MS)
    events = page.locator("#events button.event")
    texts = [events.nth(i).inner_text() for i in range(events.count())]
    assert any(t.startswith("Following too closely") for t in texts), texts
    assert any(t.startswith("Forward collision warning") for t in texts), texts
    starts = [float(events.nth(i).get_attribute("data-start")) for i in range(events.count())]
    assert starts == sorted(starts)
    # following starts once 3 s under 1 s of headway have passed; the warning once closing
    assert 3.0 <= starts[0] <= 4.0 and 4.0 <= starts[-1] <= 5.0
    for i, start in enumerate(starts):
        events.nth(i).click()
        page.wait_for_function(f"Math.abs(document.getElementById('result-video').currentTime - {start}) < 0.05")
    page.wait_for_function("document.getElementById('chart-caption').textContent.includes('vehicle ahead')")
    caption = page.inner_text("#chart-caption")
    assert "A vehicle ahead was seen" in caption and "Speed measured" in caption
    page.screenshot(path=str(tmp_path / "events.png"), full_page=True)
    assert not errors
