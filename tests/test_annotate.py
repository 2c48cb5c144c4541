"""lane.annotate: the frame rate reaches the tracker, and the run summary has one owner."""

import json

import numpy as np
import pytest

from lane.annotate import annotate_video
from tests.media import encode_frames
from tests.synthetic import SyntheticRoad, draw_road

DRIFT_M = 0.02       # the car drifts right by this much a frame, towards the right line
N_FRAMES = 40
SETTLED = 12         # frames the filter gets to settle before values are compared


@pytest.fixture(scope="module")
def drifting_frames():
    spec = SyntheticRoad(width_px=640, height_px=360, supersample=1)
    return [draw_road(spec.with_(offset_m=DRIFT_M * i, travelled_m=1.0 * i, seed=i)) for i in range(N_FRAMES)]


def _frames(tmp_path, frames, fps):
    clip = encode_frames(tmp_path / f"in{fps}.mp4", frames, fps=fps)
    annotate_video(clip, tmp_path / f"out{fps}.mp4", telemetry_json=tmp_path / f"t{fps}.json", preset="ultrafast")
    return json.loads((tmp_path / f"t{fps}.json").read_text())["frames"]


@pytest.mark.slow
def test_the_same_frames_at_another_rate_give_the_same_offsets_and_scaled_times(tmp_path, drifting_frames):
    # The same pictures at 25, 30 and 50 fps: the car drifts as many metres per frame, so
    # the offsets agree and the time to crossing the line shrinks as 1 / fps (it was the
    # same at every rate while the tracker assumed 25 fps).
    runs = {fps: _frames(tmp_path, drifting_frames, fps) for fps in (25, 30, 50)}
    base = runs[25]
    assert all(f["status"] == "measured" for f in base[SETTLED:])
    for fps in (30, 50):
        frames = runs[fps]
        assert [f["status"] for f in frames] == [f["status"] for f in base]
        off = np.array([[f["offset_m"], g["offset_m"]] for f, g in zip(frames[SETTLED:], base[SETTLED:])])
        assert np.abs(off[:, 0] - off[:, 1]).max() < 0.03            # metres, after settling
        ttc = np.array([[f["time_to_crossing_s"], g["time_to_crossing_s"]]
                        for f, g in zip(frames[SETTLED:], base[SETTLED:])])
        ratio = np.median(ttc[:, 0] / ttc[:, 1])
        assert ratio == pytest.approx(25 / fps, rel=0.1)


def test_the_summary_is_the_head_of_the_telemetry_and_names_what_it_is_told(tmp_path, drifting_frames):
    clip = encode_frames(tmp_path / "input.mp4", drifting_frames[:10], fps=25)
    summary = annotate_video(clip, tmp_path / "o.mp4", telemetry_json=tmp_path / "t.json", preset="ultrafast",
                             display_name="road30.mp4")
    doc = json.loads((tmp_path / "t.json").read_text())
    assert {k: v for k, v in doc.items() if k != "frames"} == json.loads(json.dumps(summary))
    assert summary["input"]["name"] == "road30.mp4"          # the given name, not the stored one
    assert summary["processing"]["camera"] is None           # no camera: no label, whatever is passed
    assert summary["output"]["frames"] == summary["frames_total"] == 10


_GROWING_BLOCKS = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from lane.annotate import keep_freed_memory
    assert keep_freed_memory()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for i in range(1, 21):           # each block larger than any freed before it (a frame's temporaries)
    block = np.ones(i * 192 << 10, np.uint8)
    del block
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _growing_block_faults(mode: str) -> int:
    import subprocess
    import sys
    from pathlib import Path

    out = subprocess.run([sys.executable, "-c", _GROWING_BLOCKS, mode], check=True, capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[1])
    return int(out.stdout.strip())


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="glibc's mallopt")
def test_a_video_job_keeps_freed_blocks_for_the_next_ones():
    # 192 kB, 384 kB, ... 3.8 MB allocated and freed in turn (under the 4 MB from which numpy asks
    # for huge pages): glibc's default maps every block larger than the last freed one afresh
    # (~40 MB of pages faulted in); kept in the heap, each block reuses the last one's pages and
    # only the growth is new (~4 MB)
    plain, kept = _growing_block_faults("plain"), _growing_block_faults("keep")
    pages_mb = (1 << 20) // 4096
    assert plain > 30 * pages_mb
    assert kept < 10 * pages_mb
