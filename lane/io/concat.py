"""Join the pieces of a video annotated in segments: H.264 without re-encoding, telemetry.

``join_videos`` runs ffmpeg's concat demuxer with ``-c:v copy``: the segments were
encoded with identical settings (size, rate, preset, pixel format), so their streams
follow one another as they are; the source's audio is muxed once, here, over the whole
timeline. ``join_telemetry`` streams the segments' per-frame records (global indices
already) through one ``TelemetryRecorder``, so counters, direction time and departure
events are those of the whole video (an event across a seam stays one event).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .telemetry import TelemetryRecorder
from .video import EncoderError, ffmpeg_exe, input_options

# Longest a join may take, s: it only copies packets, so minutes mean something is wrong.
JOIN_TIMEOUT_S = 600.0


def join_videos(parts: Sequence[str | os.PathLike], dst: str | os.PathLike, *, audio_src=None,
                audio_copy: bool = False) -> Path:
    """Concatenate MP4 ``parts`` into ``dst`` (``+faststart``), the audio of ``audio_src`` muxed in.

    Written under a temporary name and renamed on success. Raises ``EncoderError``.
    """
    dst = Path(dst)
    tmp = dst.with_name(f".{dst.name}.join-{os.getpid()}.mp4")
    with tempfile.NamedTemporaryFile("w", suffix=".txt", dir=dst.parent, delete=False, encoding="utf-8") as listing:
        for part in parts:
            # the concat demuxer's quoting: a single quote closes, escaped, reopens
            listing.write("file '" + str(Path(part).resolve()).replace("'", "'\\''") + "'\n")
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-v", "error", "-y",
           "-f", "concat", "-safe", "0", "-i", listing.name]
    if audio_src is not None:
        cmd += [*input_options(), "-i", str(audio_src), "-map", "0:v:0", "-map", "1:a:0?"]  # the upload: allow-listed
        cmd += ["-c:a", "copy"] if audio_copy else ["-c:a", "aac", "-b:a", "128k"]
    else:
        cmd += ["-map", "0:v:0"]
    cmd += ["-c:v", "copy", "-movflags", "+faststart", "-f", "mp4", str(tmp)]
    try:
        proc = subprocess.run(cmd, capture_output=True, timeout=JOIN_TIMEOUT_S)
        if proc.returncode != 0:
            raise EncoderError("joining the segments failed: "
                               + proc.stderr.decode("utf-8", "replace").strip()[-500:])
        os.replace(tmp, dst)
    finally:
        Path(listing.name).unlink(missing_ok=True)
        tmp.unlink(missing_ok=True)
    return dst


@dataclass(frozen=True)
class _JoinedRun:
    """The whole video's run fields (``RunInfo.to_dict()`` shape), put together from its
    segments' summaries by the caller: the recorder only adds the counts."""

    fields: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return dict(self.fields)


def join_telemetry(parts: Sequence[str | os.PathLike], *, fps: float, json_path=None, csv_path=None,
                   extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Merge segment telemetry JSON files (in order) into one; return the whole video's summary.

    ``extra`` holds ``input``, ``output``, ``processing`` and ``warnings`` of the whole
    video (``RunInfo.to_dict()``'s keys); the counts come from the merged records.

    Raises ``ValueError`` when the parts do not follow one another frame for frame.
    """
    recorder = TelemetryRecorder(fps=fps, json_path=json_path, csv_path=csv_path)
    expected = None
    try:
        for part in parts:
            with open(part, encoding="utf-8") as f:
                frames = json.load(f)["frames"]  # one segment's records: bounded by its length
            for rec in frames:
                if expected is not None and rec["index"] != expected:
                    raise ValueError(f"{Path(part).name}: frame {rec['index']} where {expected} was due")
                recorder.add_record(rec)
                expected = rec["index"] + 1
        return recorder.finish(_JoinedRun(dict(extra or {}))).to_dict()
    except BaseException:
        recorder.abort()
        raise
