"""PLACEHOLDER: the real pipeline replaces this (issue 2). Reports no lane on every frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import LaneConfig
from .result import FrameResult


class LanePipeline:
    def __init__(self, config: LaneConfig | None = None):
        self.config = config or LaneConfig()
        self._index = 0

    @classmethod
    def from_file(cls, path: str | Path) -> "LanePipeline":
        return cls(LaneConfig.from_file(path))

    def reset(self) -> None:
        self._index = 0

    def process(self, frame: np.ndarray) -> FrameResult:
        h, w = frame.shape[:2]
        res = FrameResult(frame_index=self._index, image_size=(w, h))
        self._index += 1
        return res
