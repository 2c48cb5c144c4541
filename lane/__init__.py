"""Classic computer-vision lane detection for dash-cam video (no Flask in here)."""

from .config import LaneConfig
from .pipeline import LanePipeline
from .result import Departure, Direction, FrameResult, Line, LineType

__all__ = ["LaneConfig", "LanePipeline", "FrameResult", "Line", "LineType", "Direction", "Departure"]
