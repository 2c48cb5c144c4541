"""Make small real video files with ffmpeg for tests, and inspect what was written.

Every helper writes a real file with the bundled ffmpeg (no mocks). Clips are tiny (a few
dozen frames, a few hundred pixels) so a test that encodes one takes well under a second.

Use::

    from tests.media import make_clip, probe_stream, truncate_file
    clip = make_clip(tmp_path / "in.mp4", size=(320, 240), frames=30, audio=True)
    road = make_road_clip(tmp_path / "road.mp4", size=(320, 180), frames=24)
    info = probe_stream(out)      # {"codec": "h264", "pix_fmt": "yuv420p", "width": ..., ...}
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np

from lane.io.video import count_frames, ffmpeg_exe

# Codec per container for the format table tests (all encoders ship with imageio-ffmpeg).
CODECS = {
    ".mp4": ["-c:v", "libx264", "-pix_fmt", "yuv420p"],
    ".mov": ["-c:v", "libx264", "-pix_fmt", "yuv420p"],
    ".mkv": ["-c:v", "libx264", "-pix_fmt", "yuv420p"],
    ".avi": ["-c:v", "mjpeg", "-q:v", "5", "-pix_fmt", "yuvj420p"],
    ".webm": ["-c:v", "libvpx-vp9", "-deadline", "realtime", "-cpu-used", "8", "-b:v", "200k"],
    ".hevc.mp4": ["-c:v", "libx265", "-preset", "ultrafast", "-x265-params", "log-level=error",
                  "-pix_fmt", "yuv420p", "-tag:v", "hvc1"],
}
AUDIO = {".webm": ["-c:a", "libopus"], ".avi": ["-c:a", "pcm_s16le"]}
TIMEOUT_S = 60


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, timeout=TIMEOUT_S)
    if proc.returncode != 0:
        raise RuntimeError(f"ffmpeg failed: {' '.join(cmd)}\n{proc.stderr.decode(errors='replace')[-2000:]}")


def _codec_args(path: Path) -> list[str]:
    name = path.name.lower()
    for suffix in sorted(CODECS, key=len, reverse=True):
        if name.endswith(suffix):
            return CODECS[suffix]
    raise ValueError(f"no codec for {path.name}")


def make_clip(path, *, size: tuple[int, int] = (320, 240), fps: float = 25, frames: int = 30,
              audio: bool = False, vfr: bool = False, rotation: int = 0,
              faststart: bool = True, pix_fmt: str | None = None, sar: str | None = None) -> Path:
    """Encode a ``testsrc`` clip (``testsrc2`` cannot make odd sizes).

    Parameters
    ----------
    path : str or PathLike
        Output; its suffix picks container and codec (see ``CODECS``).
    size : (int, int)
        (width, height), px; odd sizes allowed for codecs that take them.
    fps, frames : float, int
        Nominal rate and number of frames.
    audio : bool
        Add a 440 Hz sine track.
    vfr : bool
        Drop frames 10..19 and keep the timestamps: a gap makes the average rate differ
        from the base rate (variable frame rate).
    rotation : int
        Display-matrix rotation (degrees counter-clockwise, as ffmpeg's
        ``-display_rotation``), stored as metadata only.
    faststart : bool
        MP4 only: put the index first (False: at the end, the ffmpeg default).
    pix_fmt : str, optional
        Override the codec's pixel format; odd sizes default to yuv444p (4:2:0 cannot
        hold them).
    sar : str, optional
        Pixel aspect ratio "num/den" (anamorphic video, e.g. "64/45" for PAL 16:9).
    """
    path = Path(path)
    w, h = size
    dur = frames / fps
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-y", "-f", "lavfi",
           "-i", f"testsrc=size={w}x{h}:rate={fps}:duration={dur}"]
    if audio:
        cmd += ["-f", "lavfi", "-i", f"sine=frequency=440:sample_rate=44100:duration={dur}"]
    filters = []
    if vfr:
        filters.append("select='not(between(n\\,10\\,19))'")
        cmd += ["-fps_mode", "vfr"]
    if sar:
        filters.append(f"setsar={sar}")
    if filters:
        cmd += ["-vf", ",".join(filters)]
    codec = list(_codec_args(path))
    if pix_fmt is None and (w % 2 or h % 2) and "-pix_fmt" in codec:
        pix_fmt = "yuv444p"
    if pix_fmt is not None:
        if "-pix_fmt" in codec:
            codec[codec.index("-pix_fmt") + 1] = pix_fmt
        else:
            codec += ["-pix_fmt", pix_fmt]
    cmd += codec
    if audio:
        suffix = path.suffix.lower()
        cmd += AUDIO.get(suffix, ["-c:a", "aac"])
    if faststart and path.suffix.lower() in (".mp4", ".mov"):
        cmd += ["-movflags", "+faststart"]
    if rotation:
        tmp = path.with_name("unrotated-" + path.name)
        _run(cmd + [str(tmp)])
        _run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-y", "-display_rotation", str(rotation),
              "-i", str(tmp), "-c", "copy", str(path)])
        tmp.unlink()
    else:
        _run(cmd + [str(path)])
    return path


def make_road_clip(path, *, size: tuple[int, int] = (320, 180), frames: int = 24, fps: float = 25,
                   audio: bool = False, **road) -> Path:
    """Encode frames of ``tests.synthetic`` road (lanes the pipeline can find) as H.264 MP4."""
    from tests.synthetic import SyntheticRoad, road_sequence

    path = Path(path)
    w, h = size
    spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, **road)
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-y", "-v", "error",
           "-f", "rawvideo", "-pix_fmt", "bgr24", "-s", f"{w}x{h}", "-framerate", str(fps), "-i", "pipe:0"]
    if audio:
        cmd += ["-f", "lavfi", "-i", f"sine=frequency=330:duration={frames / fps}", "-c:a", "aac"]
    cmd += ["-c:v", "libx264", "-preset", "ultrafast", "-pix_fmt", "yuv420p", "-movflags", "+faststart",
            str(path)]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        for frame in road_sequence(spec, frames, fps=fps):
            proc.stdin.write(np.ascontiguousarray(frame).tobytes())
        _, err = proc.communicate(timeout=TIMEOUT_S)  # closes stdin, reads and closes stderr
    finally:
        if proc.poll() is None:
            proc.kill()
    if proc.returncode != 0:
        raise RuntimeError(f"ffmpeg failed: {err.decode(errors='replace')[-2000:]}")
    return path


def encode_frames(path, frames, *, fps: float) -> Path:
    """Encode BGR frames (all one size) as an H.264 MP4 at ``fps``: the same pictures at any rate."""
    path = Path(path)
    frames = list(frames)
    h, w = frames[0].shape[:2]
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-y", "-v", "error",
           "-f", "rawvideo", "-pix_fmt", "bgr24", "-s", f"{w}x{h}", "-framerate", str(fps), "-i", "pipe:0",
           "-c:v", "libx264", "-preset", "ultrafast", "-pix_fmt", "yuv420p", "-movflags", "+faststart", str(path)]
    proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes() for f in frames),
                          capture_output=True, timeout=TIMEOUT_S, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"ffmpeg failed: {proc.stderr.decode(errors='replace')[-2000:]}")
    return path


def make_drive_clip(path, *, size: tuple[int, int] = (480, 270), frames: int = 150, fps: float = 25,
                    speed_mps=25.0, lead_distance_m=None, **road) -> Path:
    """Encode ``tests.synthetic.drive`` (a lead vehicle at known distances) as H.264 MP4."""
    from tests.synthetic import SyntheticRoad, drive

    spec = SyntheticRoad(width_px=size[0], height_px=size[1], supersample=1, **road)
    pictures = [f for f, _ in drive(spec, frames, speed_mps=speed_mps, fps=fps, lead_distance_m=lead_distance_m)]
    return encode_frames(path, pictures, fps=fps)


def truncate_file(src, dst, keep: float) -> Path:
    """Copy the first ``keep`` fraction (0..1) of the bytes of ``src`` to ``dst``."""
    data = Path(src).read_bytes()
    Path(dst).write_bytes(data[: int(len(data) * keep)])
    return Path(dst)


_RE_VIDEO = re.compile(r"Stream #0:\d+[^:]*: Video: (?P<codec>\w+)[^,]*, (?P<pix>\w+)")
_RE_SIZE = re.compile(r", (\d+)x(\d+)")
_RE_FPS = re.compile(r"(\d+(?:\.\d+)?) fps")


def probe_stream(path) -> dict:
    """Describe the first video and audio stream of ``path`` from ``ffmpeg -i``.

    Returns ``{"codec", "pix_fmt", "width", "height", "fps", "audio", "frames"}``
    (``audio`` is the audio codec or None; ``frames`` counts video packets).
    """
    proc = subprocess.run([ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(path)],
                          capture_output=True, timeout=TIMEOUT_S)
    err = proc.stderr.decode("utf-8", "replace")
    m = _RE_VIDEO.search(err)
    if m is None:
        raise AssertionError(f"no video stream in {path}:\n{err}")
    line = err[m.start():].splitlines()[0]
    size = _RE_SIZE.search(line)
    fps = _RE_FPS.search(line)
    audio = re.search(r"Stream #0:\d+[^:]*: Audio: (\w+)", err)
    return {
        "codec": m.group("codec"), "pix_fmt": m.group("pix"),
        "width": int(size.group(1)), "height": int(size.group(2)),
        "fps": float(fps.group(1)) if fps else None,
        "audio": audio.group(1) if audio else None,
        "frames": count_frames(path),
        "faststart": _moov_before_mdat(Path(path)),
    }


def _moov_before_mdat(path: Path) -> bool | None:
    """True when the MP4 index (moov) precedes the media data (mdat): ``+faststart``."""
    data = path.read_bytes()[: 1 << 20]
    moov, mdat = data.find(b"moov"), data.find(b"mdat")
    if moov < 0 and mdat < 0:
        return None
    return 0 <= moov < mdat or (moov >= 0 and mdat < 0)
