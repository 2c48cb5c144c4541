"""Classic computer-vision lane detection for dash-cam video (no Flask in here).

The public names are imported lazily, so that a process that only needs
``lane.io.probe.probe_video`` (the web server) does not load the pipeline.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "LaneConfig": "lane.config",
    "LanePipeline": "lane.pipeline",
    "FrameResult": "lane.result",
    "FrameStatus": "lane.result",
    "Line": "lane.result",
    "LineType": "lane.result",
    "Direction": "lane.result",
    "Departure": "lane.result",
}

__version__ = "0.2.0"   # recorded in every telemetry file (``processing.pipeline``)

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'lane' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
