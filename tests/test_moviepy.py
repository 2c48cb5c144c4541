"""lane.annotate.annotate_clip: the moviepy adapter is the pipeline and the HUD on the clip's frames, audio kept."""

import numpy as np
import pytest

from lane import LanePipeline
from lane.annotate import annotate_clip
from lane.io.probe import probe_video
from lane.render.hud import draw_hud
from lane.render.text import NumberHold, hud_text
from tests.media import make_road_clip

moviepy = pytest.importorskip("moviepy")


# moviepy 2.1's readers set their ffmpeg process to None without closing its pipes: the
# ResourceWarnings are moviepy's, raised while it closes, not this adapter's.
@pytest.mark.filterwarnings("ignore::ResourceWarning", "ignore::pytest.PytestUnraisableExceptionWarning")
@pytest.mark.slow
def test_annotated_clip_draws_what_the_pipeline_finds_and_keeps_the_audio(tmp_path):
    src = make_road_clip(tmp_path / "road.mp4", size=(320, 180), frames=20, fps=25, audio=True)
    with moviepy.VideoFileClip(str(src)) as clip:
        annotated = annotate_clip(clip)
        got = list(annotated.iter_frames())
        # the same frames through the pipeline and the HUD by hand: the adapter adds nothing else
        pipe, hold = LanePipeline(fps=clip.fps), NumberHold(0.25, clip.fps)
        for frame, out in zip(clip.iter_frames(), got):
            bgr = np.ascontiguousarray(frame[..., ::-1])
            result = pipe.process(bgr)
            draw_hud(bgr, result, text=hold(hud_text(result)))
            assert np.array_equal(out, bgr[..., ::-1])
        assert len(got) == 20 and result.detected        # a lane was found and drawn
        assert not np.array_equal(got[-1], frame)         # and the HUD is on the frame
        dst = tmp_path / "annotated.mp4"
        annotate_clip(clip).write_videofile(str(dst), codec="libx264", audio_codec="aac", logger=None)
    info = probe_video(dst)
    assert info.has_audio and (info.width, info.height) == (320, 180)
