"""Segments joined at the lane level, on real dash-cam video: no seams (issue 11, item 3).

The same cut as the web worker makes (``web.segments.plan_bounds``), run in-process:
each segment annotated with its lead-in, joined by stream copy, telemetry merged.
"""

from __future__ import annotations

import json

import pytest

from lane.annotate import FrameSpan, annotate_video
from lane.io.concat import join_telemetry, join_videos
from lane.io.video import count_frames, probe_video
from web.segments import joined_extra, plan_bounds

OFFSET_TOL_M, SHARE = 0.05, 0.95
SEGMENT_S, LEAD_S = 3.0, 2.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["carnd_p1_challenge_720x576.mp4", "carnd_p1_solidWhiteRight.mp4"])
def test_real_video_in_segments_matches_the_unsplit_run(shared_data, tmp_path, name):
    src = shared_data / "videos" / name
    info = probe_video(src)
    whole = annotate_video(src, tmp_path / "whole.mp4", telemetry_json=tmp_path / "whole.json", preset="ultrafast")
    bounds = plan_bounds(whole["frames_total"], info.fps, SEGMENT_S)
    assert len(bounds) >= 3
    parts, summaries = [], []
    for i, (start, end) in enumerate(bounds):
        span = FrameSpan(start_frame=start, lead_in=round(LEAD_S * info.fps),
                         frames=None if end is None else end - start, audio=False)
        summaries.append(annotate_video(src, tmp_path / f"seg{i}.mp4", telemetry_json=tmp_path / f"seg{i}.json",
                                        preset="ultrafast", span=span))
        parts.append(i)
    join_videos([tmp_path / f"seg{i}.mp4" for i in parts], tmp_path / "joined.mp4", audio_src=src,
                audio_copy=info.audio_codec == "aac")
    extra = joined_extra(summaries, has_audio=info.has_audio)
    summary = join_telemetry([tmp_path / f"seg{i}.json" for i in parts], fps=info.fps,
                             json_path=tmp_path / "joined.json", extra=extra)

    ref = json.loads((tmp_path / "whole.json").read_text())["frames"]
    got = json.loads((tmp_path / "joined.json").read_text())["frames"]
    n = len(ref)
    assert summary["frames_total"] == len(got) == n
    assert [f["index"] for f in got] == list(range(n))
    assert [f["time_s"] for f in got] == [f["time_s"] for f in ref]
    both = [(a["offset_m"], b["offset_m"]) for a, b in zip(got, ref)]
    close = sum(a is not None and b is not None and abs(a - b) <= OFFSET_TOL_M or (a is None and b is None)
                for a, b in both)
    assert close >= SHARE * n, f"offset within {OFFSET_TOL_M} m on {close}/{n} frames"
    same = sum(a["direction"] == b["direction"] for a, b in zip(got, ref))
    assert same >= SHARE * n, f"same direction class on {same}/{n} frames"
    assert count_frames(tmp_path / "joined.mp4", decode=True) == n
    joined = probe_video(tmp_path / "joined.mp4")
    assert joined.has_audio == info.has_audio and abs(joined.duration_s - whole["output"]["frames"] / info.fps) < 0.1
    print(f"{name}: {len(bounds)} segments, offset close {close}/{n}, direction same {same}/{n}")


def test_a_segment_of_an_odd_sized_video_keeps_the_global_indices(tmp_path):
    from tests.media import make_clip

    clip = make_clip(tmp_path / "odd.mp4", size=(161, 121), fps=10, frames=40)  # the BGR path
    summary = annotate_video(clip, tmp_path / "seg.mp4", telemetry_json=tmp_path / "seg.json",
                             span=FrameSpan(start_frame=20, lead_in=10, audio=False))
    frames = json.loads((tmp_path / "seg.json").read_text())["frames"]
    assert summary["frames_total"] == 20 and [f["index"] for f in frames] == list(range(20, 40))
    assert frames[0]["time_s"] == 2.0
    assert count_frames(tmp_path / "seg.mp4", decode=True) == 20
