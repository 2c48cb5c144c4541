"""Every threshold and size of the pipeline, each with a one-line reason.

Geometry is given as fractions of the frame width/height (never pixels); sizes in the
bird's-eye view are fractions of the bird's-eye width/height, which itself is derived from
the frame. Sections are frozen dataclasses grouped in ``LaneConfig``; ``LaneConfig.from_dict``
accepts a nested mapping (e.g. loaded from JSON) and rejects unknown keys by name.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class HudConfig:
    inset: bool = True                 # bird's-eye inset on by default (issue 3)
    lane_alpha: float = 0.3            # lane-area fill opacity: road stays visible under it


@dataclass(frozen=True)
class LaneConfig:
    hud: HudConfig = field(default_factory=HudConfig)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> "LaneConfig":
        """Build a config from a nested mapping; unknown keys raise ``ValueError``."""
        return _from_dict(cls, data or {}, "config")

    @classmethod
    def from_file(cls, path: str | Path) -> "LaneConfig":
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read config file {path}: {exc}") from exc
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _from_dict(cls, data: Any, where: str):
    if not isinstance(data, dict):
        raise ValueError(f"`{where}` must be a JSON object, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"unknown key(s) in `{where}`: {', '.join(unknown)}")
    kwargs = {}
    for name, value in data.items():
        f = fields[name]
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            kwargs[name] = _from_dict(type(default), value, f"{where}.{name}")
        elif isinstance(default, tuple) and isinstance(value, list):
            kwargs[name] = tuple(value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"`{where}.{name}` must be true or false")
            kwargs[name] = value
        elif isinstance(default, (int, float)) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"`{where}.{name}` must be a number")
            kwargs[name] = type(default)(value) if isinstance(default, float) else value
        else:
            kwargs[name] = value
    return cls(**kwargs)
