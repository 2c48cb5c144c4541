"""An adapter for people who edit with moviepy: annotate a clip, keep its audio.

``annotate_clip(clip)`` returns a new clip whose frames are the pipeline's HUD drawn on
the clip's own frames (moviepy hands RGB arrays; the pipeline takes BGR), with the clip's
audio, duration and frame rate. It is a convenience for an editing script, not the
product's path: ``lane.annotate.annotate_video`` pipes ffmpeg's own I420 frames through
reused buffers without a colour conversion, and is several times cheaper a frame.

The pipeline tracks the lane over time, so the returned clip must be rendered once, in
order (``write_videofile``, ``iter_frames``); seeking back in it restarts the tracker.
moviepy is imported by the caller, never here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..config import LaneConfig


def annotate_clip(clip: Any, *, config: LaneConfig | None = None, inset: bool | None = None) -> Any:
    """Return ``clip`` with the lane, the HUD and the inset drawn on every frame.

    Parameters
    ----------
    clip : moviepy VideoClip
        Any clip with RGB frames and an ``fps`` (a ``VideoFileClip``, a subclip, ...).
    config : LaneConfig, optional
        Pipeline and HUD settings.
    inset : bool, optional
        Override ``config.hud.inset``.

    Returns
    -------
    moviepy VideoClip
        The annotated clip (``clip.image_transform``): same size, duration, fps and audio.
    """
    import dataclasses

    from ..pipeline import LanePipeline
    from ..render.hud import draw_hud
    from ..render.text import NumberHold, hud_text

    config = config or LaneConfig()
    hud_cfg = config.hud if inset is None else dataclasses.replace(config.hud, inset=inset)
    fps = float(getattr(clip, "fps", None) or 25.0)
    state: dict[str, Any] = {"pipeline": LanePipeline(config, fps=fps), "t": None, "out": None,
                             "hold": NumberHold(hud_cfg.numbers_hold_s, fps)}

    def annotate(get_frame, t: float) -> np.ndarray:
        if t == state["t"]:  # moviepy asks some frames twice (size, first frame): one step each
            return state["out"]
        if state["t"] is not None and t < state["t"]:   # seeking back: the track's past is gone
            state["pipeline"].reset()
        bgr = np.ascontiguousarray(get_frame(t)[..., 2::-1])      # RGB(A) -> BGR, a copy
        result = state["pipeline"].process(bgr)
        draw_hud(bgr, result, cfg=hud_cfg, text=state["hold"](hud_text(result)))
        state["t"], state["out"] = t, np.ascontiguousarray(bgr[..., ::-1])
        return state["out"]

    return clip.transform(annotate, apply_to=[])


__all__ = ["annotate_clip"]
