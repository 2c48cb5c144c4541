"""What a video file is, asked of ffmpeg (the I/O edge of the package; light to import).

Probing
    ``probe_video`` opens the file with ``ffmpeg -i`` (there is no ffprobe in
    imageio-ffmpeg) and parses the stream description; the extension is never trusted.
    The web process uses it to check uploads without loading the pipeline.

Frame rate
    Constant-rate input is passed through frame for frame (``-fps_mode passthrough``),
    so the output has exactly the input's frames. Variable-rate input (the container's
    average rate differs from its base rate ``tbr`` by more than 1 %) is resampled to the
    base rate with ffmpeg's ``fps`` filter: frames are duplicated across gaps and dropped
    where they come faster, so the timeline (and the audio sync) is kept and the output
    is constant-rate at ``VideoInfo.fps``. When the base rate is implausible (above
    1.5x the average or above ``MAX_VFR_RATE``, as phones write 120 tbr for 30 fps
    video) the average rate is used instead.

Rotation
    ffmpeg autorotates while decoding, so frames arrive upright; ``VideoInfo.width`` and
    ``height`` are those of the upright frames and ``rotation`` records the metadata.
    The output carries no rotation metadata (its pixels are already upright).
"""

from __future__ import annotations

import math
import os
import re
import subprocess
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

# Rates players and cameras use with a /1001 denominator; the ``-i`` banner rounds them.
_NTSC_RATES = (24000, 30000, 48000, 60000, 120000)
# Containers ffmpeg opens for still images: an upload of one is not a video.
_IMAGE_FORMATS = {"image2", "png_pipe", "jpeg_pipe", "bmp_pipe", "webp_pipe", "tiff_pipe", "gif"}
# The only demuxers ffmpeg may use on an input: self-contained media containers and raw
# camera streams. Playlists and manifests (dash, hls, concat), image sequences and the like
# open further files or URLs named inside the upload, so they are never allowed; neither is
# any protocol but ``file``. Names as ``ffmpeg -demuxers`` lists them (mov covers
# mp4/m4v/3gp/mj2, matroska covers webm, mpeg is MPEG-PS: .mpg/.vob/.mod camcorders).
VIDEO_DEMUXERS = ("mov", "matroska", "avi", "mpegts", "mpeg", "flv", "asf", "ogg", "dv", "nut",
                  "ivf", "h264", "hevc", "m4v", "mpegvideo", "obu", "yuv4mpegpipe")
# Still-image demuxers that read only their own input: the probe may identify them, so a
# photo is refused as "a still image", but nothing decodes from them.
_STILL_PIPES = ("png_pipe", "jpeg_pipe", "bmp_pipe", "webp_pipe", "tiff_pipe", "gif")
_NOT_ALLOWED = "Format not on whitelist"
# Variable-rate input is resampled to its base rate only up to this (frames/s).
MAX_VFR_RATE = 60.0


class VideoError(ValueError):
    """The input is not a decodable video (the message is meant for the user)."""


@dataclass(frozen=True)
class VideoInfo:
    """What ``probe_video`` learned about a file.

    Attributes
    ----------
    width, height : int
        Size of the decoded (autorotated, upright) frames, px.
    fps : float
        Constant rate at which frames are delivered and written, frames/s.
    frame_count : int or None
        Estimated number of frames delivered (duration x fps); None when the duration
        is unknown. ``count_frames`` gives the exact number when it matters.
    duration_s : float or None
        Container duration, s.
    codec : str
        Video codec name as ffmpeg reports it (``h264``, ``hevc``, ``vp9``, ...).
    has_audio : bool
        The file holds at least one audio stream.
    rotation : int
        Clockwise rotation from the display matrix, degrees in {0, 90, 180, 270};
        already applied to the frames.
    variable_fps : bool
        The average rate differs from the base rate: frames are resampled to ``fps``.
    container : str
        Demuxer name (``mov,mp4,m4a,3gp,3g2,mj2``, ``matroska,webm``, ...).
    audio_codec : str or None
    sar : str
        Sample (pixel) aspect ratio "num:den" of the upright frames; "1:1" for square
        pixels. Kept on the output so anamorphic video (PAL 720x576 shown 16:9) keeps its
        shape.
    """

    width: int
    height: int
    fps: float
    frame_count: int | None
    duration_s: float | None
    codec: str
    has_audio: bool
    rotation: int
    variable_fps: bool = False
    container: str = ""
    audio_codec: str | None = None
    sar: str = "1:1"

    def to_dict(self) -> dict:
        return {
            "width": self.width, "height": self.height, "fps": round(self.fps, 4),
            "frame_count": self.frame_count,
            "duration_s": None if self.duration_s is None else round(self.duration_s, 3),
            "codec": self.codec, "has_audio": self.has_audio, "rotation": self.rotation,
            "variable_fps": self.variable_fps, "container": self.container,
            "audio_codec": self.audio_codec, "sar": self.sar,
        }


def input_options(container: str | None = None, *, demuxers: tuple[str, ...] = VIDEO_DEMUXERS) -> list[str]:
    """Return the ffmpeg options that go before ``-i`` for an uploaded file.

    Only the ``file`` protocol and the ``VIDEO_DEMUXERS`` may be used; ``container`` (a
    ``VideoInfo.container`` from ``probe_video``) pins the demuxer with ``-f`` so decoding
    reads the file exactly as the probe did.
    """
    opts = ["-protocol_whitelist", "file", "-format_whitelist", ",".join(demuxers)]
    if container:
        opts += ["-f", container.split(",")[0]]
    return opts


def ffmpeg_exe() -> str:
    """Return the ffmpeg binary bundled with imageio-ffmpeg (or ``IMAGEIO_FFMPEG_EXE``)."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


_RE_INPUT = re.compile(r"^Input #0, (?P<fmt>[^,]+(?:,[^,\s]+)*), from", re.M)
_RE_DURATION = re.compile(r"Duration: (?P<h>\d+):(?P<m>\d+):(?P<s>\d+(?:\.\d+)?)")


_RE_VIDEO = re.compile(r"Stream #0:\d+[^:]*: Video: (?P<codec>\w+)(?P<rest>.*)$", re.M)
_RE_AUDIO = re.compile(r"Stream #0:\d+[^:]*: Audio: (?P<codec>\w+)", re.M)


_RE_SIZE = re.compile(r"(?<![\w.])([1-9]\d{0,4})x([1-9]\d{0,4})(?![\w.])")  # 1x1 up; never a 0x.. tag
_RE_RATE = re.compile(r"(\d+(?:\.\d+)?)(k?) (fps|tbr)")


_RE_SAR = re.compile(r"SAR (\d+):(\d+)")
_RE_ROT_MATRIX = re.compile(r"rotation of (-?\d+(?:\.\d+)?) degrees")


_RE_ROT_TAG = re.compile(r"^\s*rotate\s*:\s*(-?\d+)", re.M)


def _rate(value: str, kilo: str) -> float:
    return float(value) * (1000.0 if kilo else 1.0)


def _unreadable(stderr: str, name: str) -> VideoError:
    """The error for a file ffmpeg did not open: refused by the allow-list, or unreadable."""
    if _NOT_ALLOWED in stderr:
        return VideoError(f"{name} is not a video container this service reads (MP4/MOV, Matroska/WebM, "
                          "AVI, MPEG-TS/PS, FLV, ...); playlists, manifests and image sequences are refused")
    last = _last_error_line(stderr)
    return VideoError(f"{name} is not a readable video ({last})" if last else f"{name} is not a readable video")


def parse_ffmpeg_info(stderr: str, *, name: str = "input") -> VideoInfo:
    """Parse the banner ``ffmpeg -i FILE`` prints into a ``VideoInfo``.

    Parameters
    ----------
    stderr : str
        ffmpeg's standard error for ``ffmpeg -hide_banner -i FILE``.
    name : str
        File name used in error messages.

    Raises
    ------
    VideoError
        No input could be opened, it holds no video stream, it is a still image, or its
        size or frame rate is missing.
    """
    m_in = _RE_INPUT.search(stderr)
    if m_in is None:
        raise _unreadable(stderr, name)
    container = m_in.group("fmt")
    m_v = _RE_VIDEO.search(stderr)
    if m_v is None:
        raise VideoError(f"{name} holds no video stream")
    if container in _IMAGE_FORMATS:
        raise VideoError(f"{name} is a still image ({container}), not a video")
    codec, rest = m_v.group("codec"), m_v.group("rest")
    m_size = _RE_SIZE.search(rest)
    if m_size is None:
        raise VideoError(f"{name}: the video stream has no frame size")
    width, height = int(m_size.group(1)), int(m_size.group(2))
    rates = {kind: _rate(v, k) for v, k, kind in _RE_RATE.findall(rest)}
    base = rates.get("tbr") or rates.get("fps")
    avg = rates.get("fps") or base
    if not base or base <= 0 or base > 1000:
        raise VideoError(f"{name}: the video stream has no usable frame rate")
    variable = abs(avg - base) > 0.01 * base
    fps = _exact_rate(base)
    if variable and (base > 1.5 * avg or base > MAX_VFR_RATE):
        # phones often report a base rate (tbr) of 90 or 120 for 30 fps video: resampling
        # to it would multiply the frames; the average rate is the honest constant rate
        fps = _snap_rate(avg)

    m_d = _RE_DURATION.search(stderr)
    duration = None
    if m_d is not None:
        duration = int(m_d.group("h")) * 3600 + int(m_d.group("m")) * 60 + float(m_d.group("s"))
    frame_count = max(1, round(duration * fps)) if duration else None

    rotation = 0
    # the side data (display matrix) follows the video stream line it belongs to
    tail = stderr[m_v.end():]
    nxt = re.search(r"Stream #0:", tail)
    block = tail[: nxt.start()] if nxt else tail
    m_rot = _RE_ROT_MATRIX.search(block)
    if m_rot is not None:
        # the display matrix angle is counter-clockwise; report clockwise like `rotate`
        rotation = int(round(-float(m_rot.group(1)))) % 360
    else:
        m_tag = _RE_ROT_TAG.search(block)
        if m_tag is not None:
            rotation = int(m_tag.group(1)) % 360
    rotation = (int(round(rotation / 90.0)) * 90) % 360
    sar_num, sar_den = 1, 1
    m_sar = _RE_SAR.search(rest)
    if m_sar is not None and int(m_sar.group(1)) > 0 and int(m_sar.group(2)) > 0:
        sar_num, sar_den = int(m_sar.group(1)), int(m_sar.group(2))
    if rotation in (90, 270):
        width, height = height, width
        sar_num, sar_den = sar_den, sar_num  # pixels turn with the picture
    sar = Fraction(sar_num, sar_den)

    m_a = _RE_AUDIO.search(stderr)
    return VideoInfo(
        width=width, height=height, fps=fps, frame_count=frame_count, duration_s=duration,
        codec=codec, has_audio=m_a is not None, rotation=rotation, variable_fps=variable,
        container=container, audio_codec=m_a.group("codec") if m_a else None,
        sar=f"{sar.numerator}:{sar.denominator}",
    )


def _exact_rate(fps: float) -> float:
    """Undo the banner's rounding of NTSC rates (29.97 -> 30000/1001)."""
    for num in _NTSC_RATES:
        exact = num / 1001
        if abs(fps - exact) < 0.006:
            return exact
    return fps


_STANDARD_RATES = (24000 / 1001, 24.0, 25.0, 30000 / 1001, 30.0, 50.0, 60000 / 1001, 60.0)


def _snap_rate(fps: float, tol: float = 0.003) -> float:
    """Snap a measured average rate to a standard one within ``tol`` (relative)."""
    for std in _STANDARD_RATES:
        if abs(fps - std) <= tol * std:
            return std
    return round(fps, 3)


def fps_fraction(fps: float) -> str:
    """Return ``fps`` as the exact fraction string ffmpeg options expect."""
    for num in _NTSC_RATES:
        if abs(fps - num / 1001) < 1e-6:
            return f"{num}/1001"
    frac = Fraction(fps).limit_denominator(1000)
    return f"{frac.numerator}/{frac.denominator}"


_RE_CONTEXT = re.compile(r"^(\[[^\]]*@ 0x[0-9a-f]+\] ?)+")
# ffmpeg's terse reasons, with what they usually mean for an upload
_HINTS = {"moov atom not found": "no MP4/MOV index (moov atom): the file is truncated or not a video"}


def clean_ffmpeg_line(line: str) -> str:
    """Strip ffmpeg's ``[h264 @ 0x55...]`` context prefixes (noise for a user)."""
    return _RE_CONTEXT.sub("", line.strip())


def _last_error_line(stderr: str) -> str:
    """Return the most telling line of an ffmpeg failure (its first specific complaint)."""
    lines = [clean_ffmpeg_line(ln) for ln in stderr.strip().splitlines() if ln.strip()]
    lines = [ln for ln in lines if ln and "At least one output file" not in ln]
    for key, hint in _HINTS.items():
        if any(key in ln for ln in lines):
            return hint
    for ln in lines:
        # "Error opening input: Invalid data found when processing input" -> the reason
        if ln.startswith("Error opening input") and ": " in ln:
            return ln.rsplit(": ", 1)[1][:200]
    return lines[-1][:200] if lines else ""


def probe_video(path: str | os.PathLike, *, timeout_s: float = 30.0) -> VideoInfo:
    """Open ``path`` with ffmpeg and describe its video stream.

    Parameters
    ----------
    path : str or PathLike
        Any container/codec ffmpeg reads; the extension is ignored.
    timeout_s : float
        Give up (``VideoError``) when ffmpeg cannot open the file in this time.

    Raises
    ------
    VideoError
        Missing file, not a video, or no video stream.
    """
    p = Path(path)
    if not p.exists() or p.is_dir():
        raise VideoError(f"no such file: {p}")
    if p.is_file() and p.stat().st_size == 0:
        raise VideoError(f"{p.name} is empty")
    try:
        proc = subprocess.run(
            [ffmpeg_exe(), "-hide_banner", "-nostdin", *input_options(demuxers=VIDEO_DEMUXERS + _STILL_PIPES),
             "-i", str(p)],
            capture_output=True, timeout=timeout_s,
        )
    except subprocess.TimeoutExpired as exc:
        raise VideoError(f"{p.name}: opening the file took longer than {timeout_s:.0f} s") from exc
    return parse_ffmpeg_info(proc.stderr.decode("utf-8", "replace"), name=p.name)


_RE_FRAME = re.compile(r"frame=\s*(\d+)")


def count_frames(path: str | os.PathLike, *, decode: bool = False, timeout_s: float = 120.0) -> int:
    """Return the number of video frames in ``path``.

    Parameters
    ----------
    decode : bool
        False: count packets by demuxing only (fast, exact for intact files).
        True: decode every frame (slow; what a player would show).
    """
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", *input_options(), "-i", str(path), "-map", "0:v:0"]
    cmd += ["-f", "null", "-"] if decode else ["-c", "copy", "-f", "null", "-"]
    try:
        proc = subprocess.run(cmd, capture_output=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise VideoError(f"counting frames of {path} timed out") from exc
    found = _RE_FRAME.findall(proc.stderr.decode("utf-8", "replace"))
    if proc.returncode != 0 or not found:
        raise VideoError(f"cannot count frames of {path}: {_last_error_line(proc.stderr.decode('utf-8', 'replace'))}")
    return int(found[-1])


def estimate_total(info: VideoInfo, max_duration_s: float | None = None) -> int | None:
    """Frames ``FrameReader`` is expected to deliver (an estimate), or None."""
    total = info.frame_count
    if max_duration_s is not None:
        cap = math.ceil(max_duration_s * info.fps)
        total = cap if total is None else min(total, cap)
    return total

