"""Hostile uploads: manifests, playlists and other files that make ffmpeg open another file.

The video they point at is a FIFO outside the data dir: opening a FIFO for reading
unblocks the test's writer, so "nothing opened it" is observed, not assumed. A control run
of plain ``ffmpeg -i`` (every demuxer allowed, as before the fix) shows the FIFO does get
opened by a DASH manifest, so the check can fail.
"""

from __future__ import annotations

import os
import subprocess
import threading
from pathlib import Path

import pytest

from lane.io.video import VideoError, VideoInfo, ffmpeg_exe, input_options, probe_video
from tests.webhelpers import Api, make_app

pytest_plugins = ("tests.webfixtures",)

OPEN_WAIT_S = 1.0


class Tripwire:
    """A FIFO that records whether anything opened it for reading."""

    def __init__(self, path: Path):
        self.path = path
        os.mkfifo(path)
        self.opened = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._wait, daemon=True)
        self._thread.start()

    def _wait(self) -> None:
        fd = os.open(self.path, os.O_WRONLY)  # blocks until a reader opens the FIFO
        if not self._done:
            self.opened.set()
        os.close(fd)

    def close(self) -> bool:
        """Release the writer (by opening the FIFO ourselves); return whether it was opened."""
        opened = self.opened.wait(OPEN_WAIT_S)
        self._done = True
        fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)
        self._thread.join(timeout=5)
        os.close(fd)
        return opened


def _dash(target: str) -> str:
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<MPD xmlns="urn:mpeg:dash:schema:mpd:2011" type="static" mediaPresentationDuration="PT2S"
     minBufferTime="PT1S" profiles="urn:mpeg:dash:profile:isoff-on-demand:2011">
 <Period><AdaptationSet mimeType="video/mp4">
  <Representation id="v" bandwidth="100000" width="160" height="120" codecs="avc1.64000d">
   <BaseURL>{target}</BaseURL>
  </Representation>
 </AdaptationSet></Period>
</MPD>
"""


def _hls(target: str) -> str:
    return f"#EXTM3U\n#EXT-X-VERSION:3\n#EXT-X-TARGETDURATION:10\n#EXTINF:10.0,\n{target}\n#EXT-X-ENDLIST\n"


def _ffconcat(target: str) -> str:
    return f"ffconcat version 1.0\nfile '{target}'\nfile 'file:{target}'\n"


def _sdp(target: str) -> str:  # RTP over UDP: opens a socket; the target is unused
    return "v=0\no=- 0 0 IN IP4 127.0.0.1\ns=x\nc=IN IP4 127.0.0.1\nt=0 0\nm=video 5004 RTP/AVP 96\n" \
           "a=rtpmap:96 H264/90000\n"


def _m3u_plain(target: str) -> str:
    return f"#EXTM3U\n#EXTINF:-1,cam\n{target}\n"


# (case, builder, how the target is written): absolute path, file: URL, relative path
HOSTILE = [
    ("dash absolute path", _dash, "abs"),
    ("dash file url", _dash, "url"),
    ("dash relative path", _dash, "rel"),
    ("hls absolute path", _hls, "abs"),
    ("hls file url", _hls, "url"),
    ("ffconcat", _ffconcat, "abs"),
    ("sdp", _sdp, "abs"),
    ("plain m3u", _m3u_plain, "abs"),
]


def _target(fifo: Path, upload: Path, how: str) -> str:
    if how == "url":
        return f"file://{fifo}"
    if how == "rel":
        return os.path.relpath(fifo, upload.parent)
    return str(fifo)


@pytest.mark.parametrize("case,build,how", HOSTILE, ids=[c[0] for c in HOSTILE])
def test_manifest_upload_is_415_and_opens_nothing(tmp_path, case, build, how):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    wire = Tripwire(outside / "secret.mp4")
    data = tmp_path / "data"
    api = Api(make_app(data).test_client())
    # the stored upload lives at data/jobs/<id>/input: a relative path is computed from there
    text = build(_target(wire.path, data / "jobs" / "x" / "input", how))
    for name in ("clip.mpd", "clip.m3u8", "clip.mp4"):
        response = api.upload(data=text.encode(), name=name)
        assert response.status_code == 415, (case, name, response.get_json())
        assert response.get_json()["error"]["code"] == "unsupported_media_type"
    assert not wire.close(), f"{case}: the file outside the data dir was opened"
    assert list((data / "jobs").iterdir()) == []
    assert api.get("/api/jobs").get_json()["total"] == 0


def test_control_plain_ffmpeg_does_open_the_dash_target(tmp_path):
    """Without the allow-list ffmpeg follows the manifest: the tripwire sees it."""
    wire = Tripwire(tmp_path / "secret.mp4")
    manifest = tmp_path / "input"
    manifest.write_text(_dash(str(wire.path)))
    proc = subprocess.Popen([ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(manifest)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert wire.opened.wait(20), "plain ffmpeg did not open the DASH target: the tripwire proves nothing"
    finally:
        wire.close()
        proc.kill()
        proc.wait(timeout=10)


def test_probe_names_the_refusal(tmp_path):
    manifest = tmp_path / "input"
    manifest.write_text(_dash("/dev/null"))
    with pytest.raises(VideoError, match="playlists, manifests"):
        probe_video(manifest)


def test_decoder_pins_the_probed_container_and_the_file_protocol(tmp_path, clips):
    """Even handed a manifest with a forged VideoInfo, the decoder opens only what -f names."""
    from lane.io.video import FrameReader

    wire = Tripwire(tmp_path / "secret.mp4")
    manifest = tmp_path / "input"
    manifest.write_text(_dash(str(wire.path)))
    forged = VideoInfo(width=160, height=120, fps=10.0, frame_count=10, duration_s=1.0, codec="h264",
                       has_audio=False, rotation=0, container="mov,mp4,m4a,3gp,3g2,mj2")
    for info in (forged, VideoInfo(**{**forged.__dict__, "container": "dash"})):
        frames = []
        try:
            with FrameReader(manifest, info) as reader:
                frames = list(reader)
        except VideoError:
            pass
        assert frames == [], info.container
    assert not wire.close(), "the decoder opened the file the manifest names"
    assert input_options("mov,mp4,m4a,3gp,3g2,mj2")[-2:] == ["-f", "mov"]
    assert "file" == input_options()[input_options().index("-protocol_whitelist") + 1]
