"""Video in and out: real files encoded by ffmpeg, annotated through ``python -m lane video``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from lane.annotate import Cancelled, annotate_video
from lane.io.video import EncoderError, FrameReader, VideoError, count_frames, fps_fraction, parse_ffmpeg_info, probe_video
from tests.media import make_clip, make_road_clip, probe_stream, truncate_file

ROOT = Path(__file__).resolve().parent.parent
RUN_TIMEOUT_S = 120  # a hang fails the test instead of blocking the suite


def run_lane(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lane", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S)


def decoded(path: Path) -> int:
    info = probe_video(path)
    n = 0
    with FrameReader(path, info) as reader:
        for _, frame in reader:
            assert frame.shape == (info.height, info.width, 3)
            reader.release(frame)
            n += 1
    return n


# --- probing ------------------------------------------------------------------------------


@pytest.mark.parametrize("name, codec", [
    ("a.mp4", "h264"), ("a.mov", "h264"), ("a.mkv", "h264"), ("a.avi", "mjpeg"),
    ("a.webm", "vp9"), ("a.hevc.mp4", "hevc"),
])
def test_probe_and_decode_every_container(tmp_path, name, codec):
    clip = make_clip(tmp_path / name, size=(320, 240), fps=25, frames=20, audio=True)
    info = probe_video(clip)
    assert (info.width, info.height, info.codec, info.has_audio) == (320, 240, codec, True)
    assert info.fps == pytest.approx(25.0)
    assert info.frame_count == pytest.approx(20, abs=1)
    assert decoded(clip) == 20


def test_probe_ignores_the_extension(tmp_path):
    clip = make_clip(tmp_path / "a.mkv", frames=5)
    disguised = clip.rename(tmp_path / "holiday.jpg")
    assert probe_video(disguised).codec == "h264"


def test_rotation_metadata_is_applied(tmp_path):
    clip = make_clip(tmp_path / "rot.mp4", size=(320, 240), frames=6, rotation=90)
    info = probe_video(clip)
    assert (info.width, info.height, info.rotation) == (240, 320, 270)
    assert decoded(clip) == 6  # frames arrive upright at 240x320 (shape checked)


BANNER = """Input #0, mov,mp4,m4a,3gp,3g2,mj2, from 'x.mp4':
  Duration: 00:01:00.06, start: 0.000000, bitrate: 4846 kb/s
  Stream #0:0[0x1](und): Video: h264 (High) (avc1 / 0x31637661), yuv420p(tv, bt709, progressive), 1920x1080 [SAR 1:1 DAR 16:9], 4779 kb/s, {rates} (default)
      Side data:
        displaymatrix: rotation of {rot} degrees
  Stream #0:1[0x2](eng): Audio: aac (LC) (mp4a / 0x6134706D), 48000 Hz, stereo, fltp, 128 kb/s (default)
"""


@pytest.mark.parametrize("rates, rot, fps, vfr, size, rotation", [
    ("25 fps, 25 tbr, 12800 tbn", "0.00", 25.0, False, (1920, 1080), 0),
    ("29.97 fps, 29.97 tbr, 30k tbn", "-90.00", 30000 / 1001, False, (1080, 1920), 90),
    ("59.94 fps, 59.94 tbr, 60k tbn", "180.00", 60000 / 1001, False, (1920, 1080), 180),
    ("27.43 fps, 30 tbr, 90k tbn", "90.00", 30.0, True, (1080, 1920), 270),
    ("29.5 fps, 120 tbr, 90k tbn", "0.00", 29.5, True, (1920, 1080), 0),   # phone: tbr is no rate
    ("29.96 fps, 120 tbr, 90k tbn", "0.00", 30000 / 1001, True, (1920, 1080), 0),
])
def test_parse_banner(rates, rot, fps, vfr, size, rotation):
    info = parse_ffmpeg_info(BANNER.format(rates=rates, rot=rot))
    assert (info.width, info.height) == size
    assert info.fps == pytest.approx(fps, rel=1e-9)
    assert info.variable_fps is vfr
    assert info.rotation == rotation
    assert info.duration_s == pytest.approx(60.06)
    assert info.frame_count == round(60.06 * fps)
    assert info.has_audio and info.audio_codec == "aac"


def test_parse_banner_sar_turns_with_rotation():
    banner = BANNER.format(rates="25 fps, 25 tbr", rot="-90.00").replace("SAR 1:1 DAR 16:9", "SAR 4:3 DAR 64:27")
    info = parse_ffmpeg_info(banner)
    assert (info.width, info.height, info.sar) == (1080, 1920, "3:4")


def test_fps_fraction_is_exact_for_ntsc():
    assert fps_fraction(30000 / 1001) == "30000/1001"
    assert fps_fraction(25.0) == "25/1"
    assert fps_fraction(12.5) == "25/2"


@pytest.mark.parametrize("content, message", [
    (None, "no such file: "),
    (b"", "is empty"),
    (b"hello, not a video\n" * 50, "is not a readable video"),
])
def test_probe_rejects_non_videos(tmp_path, content, message):
    path = tmp_path / "upload.mp4"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(VideoError, match=message):
        probe_video(path)


def test_probe_rejects_still_images(tmp_path):
    import cv2
    import numpy as np

    png = tmp_path / "still.mp4"  # the name lies; the content decides
    cv2.imwrite(str(tmp_path / "s.png"), np.zeros((48, 64, 3), np.uint8))
    (tmp_path / "s.png").rename(png)
    with pytest.raises(VideoError, match="still image"):
        probe_video(png)


def test_probe_rejects_audio_only(tmp_path):
    from lane.io.video import ffmpeg_exe

    wav = tmp_path / "a.m4a"
    subprocess.run([ffmpeg_exe(), "-v", "error", "-f", "lavfi", "-i", "sine=duration=0.3", str(wav)],
                   check=True, timeout=30)
    with pytest.raises(VideoError, match="holds no video stream"):
        probe_video(wav)


# --- end to end through the CLI -----------------------------------------------------------


@pytest.fixture(scope="module")
def road_clip(tmp_path_factory) -> Path:
    return make_road_clip(tmp_path_factory.mktemp("road") / "road.mp4", size=(320, 180), frames=30,
                          audio=True, curvature_per_m=1 / 400)


def test_video_output_is_browser_h264_with_audio(road_clip, tmp_path):
    out = tmp_path / "out.mp4"
    proc = run_lane("video", road_clip, out)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # quiet when not a terminal
    src, dst = probe_stream(road_clip), probe_stream(out)
    assert (dst["codec"], dst["pix_fmt"]) == ("h264", "yuv420p")
    assert (dst["width"], dst["height"], dst["fps"]) == (src["width"], src["height"], src["fps"])
    assert dst["frames"] == count_frames(road_clip, decode=True) == 30
    assert dst["audio"] == "aac"
    assert dst["faststart"] is True
    assert not list(tmp_path.glob(".*part*"))  # no temporary left behind


def test_odd_size_is_padded_to_even(tmp_path):
    clip = make_clip(tmp_path / "odd.mp4", size=(321, 239), frames=12)
    out = tmp_path / "out.mp4"
    proc = run_lane("video", clip, out)
    assert proc.returncode == 0, proc.stderr
    dst = probe_stream(out)
    # one black column/row is added at the right/bottom: every input pixel is kept
    assert (dst["width"], dst["height"], dst["pix_fmt"], dst["frames"]) == (322, 240, "yuv420p", 12)


def test_anamorphic_pixels_keep_their_aspect(tmp_path):
    clip = make_clip(tmp_path / "pal.mp4", size=(360, 288), frames=5, sar="64/45")
    assert probe_video(clip).sar == "64:45"
    out = tmp_path / "out.mp4"
    summary = annotate_video(clip, out)
    assert summary["output"]["sar"] == "64:45"
    assert probe_video(out).sar == "64:45"


def test_vfr_input_becomes_constant_rate(tmp_path):
    # 40 frames at 25 fps with frames 10..19 dropped: 30 frames over 1.6 s
    clip = make_clip(tmp_path / "vfr.mp4", size=(320, 240), fps=25, frames=40, vfr=True)
    assert count_frames(clip) == 30
    info = probe_video(clip)
    assert info.variable_fps and info.fps == 25
    out = tmp_path / "out.mp4"
    summary = annotate_video(clip, out)
    dst = probe_stream(out)
    # resampled to the base rate: the gap is filled by repeating the last frame
    assert dst["fps"] == 25 and dst["frames"] == summary["frames_total"]
    assert dst["frames"] == pytest.approx(40, abs=1)


def test_truncated_file_gives_the_frames_that_decode_and_a_warning(tmp_path):
    clip = make_clip(tmp_path / "full.mp4", frames=100, audio=True, faststart=True)
    cut = truncate_file(clip, tmp_path / "cut.mp4", 0.6)
    out = tmp_path / "out.mp4"
    proc = run_lane("video", cut, out)
    assert proc.returncode == 0, proc.stderr
    assert "warning: decoded" in proc.stderr and "truncated" in proc.stderr
    frames = probe_stream(out)["frames"]
    assert 10 < frames < 100


def test_truncated_file_without_index_is_a_clear_error(tmp_path):
    clip = make_clip(tmp_path / "full.mp4", frames=60, faststart=False)
    cut = truncate_file(clip, tmp_path / "cut.mp4", 0.6)
    out = tmp_path / "out.mp4"
    proc = run_lane("video", cut, out)
    assert proc.returncode == 1
    assert proc.stderr.strip() == "error: cut.mp4 is not a readable video (no MP4/MOV index (moov atom): " \
                                  "the file is truncated or not a video)"
    assert not out.exists()


def test_garbage_after_a_valid_header_never_succeeds_empty(tmp_path):
    clip = make_clip(tmp_path / "full.mkv", frames=30)
    data = clip.read_bytes()
    bad = tmp_path / "bad.mkv"
    bad.write_bytes(data[:600] + bytes(range(256)) * 40)
    out = tmp_path / "out.mp4"
    proc = run_lane("video", bad, out)
    if proc.returncode == 0:
        assert probe_stream(out)["frames"] > 0
    else:
        assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1
        assert not out.exists()


def test_cancel_leaves_no_output(road_clip, tmp_path):
    out = tmp_path / "out.mp4"
    with pytest.raises(Cancelled):
        annotate_video(road_clip, out, should_cancel=lambda: True, telemetry_csv=tmp_path / "t.csv")
    assert list(tmp_path.iterdir()) == []


def test_encoder_failure_leaves_no_output(road_clip, tmp_path):
    out = tmp_path / "out.mp4"
    with pytest.raises(EncoderError):
        annotate_video(road_clip, out, preset="no-such-preset")
    assert list(tmp_path.iterdir()) == []


def test_progress_reports_done_and_total(road_clip, tmp_path):
    calls = []
    annotate_video(road_clip, tmp_path / "out.mp4", progress=lambda d, t: calls.append((d, t)))
    assert calls[0] == (0, 30)
    assert calls[-1] == (30, 30)
    assert all(b[0] >= a[0] for a, b in zip(calls, calls[1:]))


def test_max_duration_cuts_video_and_audio(road_clip, tmp_path):
    out = tmp_path / "out.mp4"
    summary = annotate_video(road_clip, out, max_duration_s=0.4)
    assert summary["frames_total"] == probe_stream(out)["frames"] == 10
    assert any("only the first" in w for w in summary["warnings"])


def test_a_stalled_source_is_an_error_not_a_hang(tmp_path):
    import os

    from lane.io.video import VideoInfo

    fifo = tmp_path / "never.mp4"
    os.mkfifo(fifo)  # ffmpeg blocks opening it: nobody ever writes
    with pytest.raises(VideoError, match="took longer than 1 s"):
        probe_video(fifo, timeout_s=1)
    info = VideoInfo(width=64, height=48, fps=25.0, frame_count=None, duration_s=None, codec="h264",
                     has_audio=False, rotation=0)
    reader = FrameReader(fifo, info, stall_timeout_s=1)
    with pytest.raises(VideoError, match="the decoder produced no frame for 1 s"):
        for _ in reader:
            pass
    reader.close()


@pytest.mark.parametrize("name", ["a.webm", "a.avi"])
def test_audio_mp4_cannot_hold_is_reencoded_to_aac(tmp_path, name):
    clip = make_clip(tmp_path / name, frames=10, audio=True)  # opus / pcm_s16le
    out = tmp_path / "out.mp4"
    annotate_video(clip, out)
    dst = probe_stream(out)
    assert (dst["codec"], dst["audio"], dst["frames"]) == ("h264", "aac", 10)


def test_wait_exit_returns_the_status_and_times_out():
    import subprocess
    import sys
    import time

    from lane.io.video import wait_exit

    quick = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    assert wait_exit(quick, 30.0) == 3
    slow = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    start = time.monotonic()
    with pytest.raises(subprocess.TimeoutExpired):
        wait_exit(slow, 0.2)
    assert time.monotonic() - start < 5.0                  # it waited about 0.2 s, not 30
    slow.kill()
    assert wait_exit(slow, 30.0) != 0


def test_i420_frames_go_from_decoder_to_encoder_unconverted(tmp_path):
    """The video path's frames: the planes as decoded (their BGR conversion is exactly what
    the BGR reader gives) and written back as they are."""
    import numpy as np

    from lane.io.video import FrameWriter
    from lane.io.yuv import I420Frame

    clip = make_clip(tmp_path / "in.mp4", size=(320, 240), frames=10)
    info = probe_video(clip)
    with FrameReader(clip, info) as reader:
        bgr = []
        for _, frame in reader:
            bgr.append(frame.copy())
            reader.release(frame)
    out = tmp_path / "out.mp4"
    with FrameReader(clip, info, i420=True) as reader:
        writer = FrameWriter(out, width=320, height=240, fps=info.fps, on_written=reader.release)
        for i, frame in reader:
            assert isinstance(frame, I420Frame) and frame.size == (320, 240)
            assert np.array_equal(frame.to_bgr(), bgr[i])
            writer.write(frame)
        writer.close()
    with FrameReader(out, probe_video(out)) as reader:
        again = []
        for _, frame in reader:
            again.append(frame.astype(np.float64))
            reader.release(frame)
    assert len(again) == len(bgr) == 10
    # one more lossy encode of the same pictures: tolerance PSNR > 30 dB
    mse = np.mean([(a - b) ** 2 for a, b in zip(again, bgr)])
    assert 10 * np.log10(255 ** 2 / mse) > 30


@pytest.mark.parametrize("size", [(320, 240), (1280, 720)])
def test_a_buffer_handed_back_by_the_writer_may_change_at_once(tmp_path, size):
    """Pooled I420 frames reach the encoder without a copy: a buffer comes back through
    ``on_written`` only once ffmpeg has read it, so scribbling on it straight away never
    reaches the file (a lossless encode decodes to exactly the frames written). Small
    frames leave several in the pipe at once, large ones more than the pipe holds."""
    import queue

    import numpy as np

    from lane.io.video import FrameWriter
    from lane.io.yuv import I420Frame

    w, h = size
    rng = np.random.default_rng(0)
    frames = [rng.integers(16, 236, (h * 3 // 2, w), dtype=np.uint8) for _ in range(12)]
    free: queue.Queue = queue.Queue()
    for _ in range(2):
        free.put(np.empty((h * 3 // 2, w), np.uint8))

    def handed_back(frame):
        frame.data[...] = 0            # the pool reuses a buffer the moment it is back
        free.put(frame.data)

    out = tmp_path / "lossless.mp4"
    writer = FrameWriter(out, width=w, height=h, fps=25.0, preset="ultrafast", crf=0, on_written=handed_back)
    for frame in frames:
        buf = free.get(timeout=30)
        np.copyto(buf, frame)
        writer.write(I420Frame(buf))
    writer.close()
    assert free.qsize() == 2           # every buffer came back
    with FrameReader(out, probe_video(out), i420=True) as reader:
        got = []
        for _, frame in reader:
            got.append(frame.data.copy())
            reader.release(frame)
    assert len(got) == len(frames)
    assert all(np.array_equal(a, b) for a, b in zip(got, frames))


def test_odd_sizes_stay_bgr_when_i420_is_asked(tmp_path):
    clip = make_clip(tmp_path / "odd.mp4", size=(321, 239), frames=3)
    info = probe_video(clip)
    with FrameReader(clip, info, i420=True) as reader:
        for _, frame in reader:
            assert frame.shape == (239, 321, 3)
            reader.release(frame)


def test_annotating_converts_frames_to_bgr_only_to_estimate_geometry(road_clip, tmp_path, monkeypatch):
    """The speed of ``lane video`` rests on frames staying I420: only the frames that
    (re-)estimate the road geometry are converted (the warm-up; a 30-frame clip has no
    periodic re-estimate), never every frame."""
    from lane.config import GeometryConfig
    from lane.io.yuv import I420Frame

    converted = []
    to_bgr = I420Frame.to_bgr
    monkeypatch.setattr(I420Frame, "to_bgr", lambda self: converted.append(1) or to_bgr(self))
    summary = annotate_video(road_clip, tmp_path / "out.mp4")
    assert summary["frames_total"] == 30
    assert 1 <= len(converted) <= GeometryConfig().warmup_frames
