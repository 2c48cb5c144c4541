"""The words of the HUD panel: what it says for one frame, and how long a number is held.

Pure text, no drawing: ``hud_text(result)`` is a function of the ``FrameResult``;
``NumberHold`` is the one piece of state (it keeps a number readable in a video).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..result import Departure, Direction, FrameResult, FrameStatus, Line, LineType

TITLES = {
    Direction.STRAIGHT: "Keep Straight Ahead",
    Direction.SLIGHT_LEFT: "Slight Left Curve Ahead",
    Direction.LEFT: "Left Curve Ahead",
    Direction.SLIGHT_RIGHT: "Slight Right Curve Ahead",
    Direction.RIGHT: "Right Curve Ahead",
    Direction.UNKNOWN: "Direction Unknown",
}


@dataclass(frozen=True)
class HudText:
    """The words and state the panel shows for one frame.

    Attributes
    ----------
    title : str
        Curve indicator ("Keep Straight Ahead", "Slight Left Curve Ahead", ...).
    radius, offset, lines : str
        Metric lines of the panel.
    status : str
        Lane-keeping line ("Good Lane Keeping", "Lane Departure Left", ...).
    level : str
        Colour of the status: "ok" (green), "alert" (red), "warn" (amber), "info" (grey).
    note : str
        Extra line for predicted/partial/lost frames ("" when measured).
    direction : Direction
        What the arrow shows; UNKNOWN draws a grey straight arrow.
    """

    title: str
    radius: str
    offset: str
    lines: str
    status: str
    level: str
    note: str
    direction: Direction
    ahead: str = ""        # "Speed: 90 km/h  Headway: 1.4 s" (held like the numbers)
    alert: str = ""        # "FORWARD COLLISION WARNING" / "Following too closely" (never held)


def radius_text(radius_m: float | None) -> str:
    """Format a radius: ``"Radius: 850 m"``, ``"Radius: straight"`` or ``"Radius: --"``."""
    if radius_m is None or (isinstance(radius_m, float) and math.isnan(radius_m)):
        return "Radius: --"
    if math.isinf(radius_m):
        return "Radius: straight"
    r = abs(radius_m)
    # more digits than the estimate carries would flicker: 10 m steps below 1 km, 100 m above
    return f"Radius: {round(r, -1):,.0f} m" if r < 1000 else f"Radius: {round(r, -2):,.0f} m"


def offset_text(offset_m: float | None) -> str:
    """Format the offset with its side (``offset_m`` > 0: vehicle right of centre)."""
    if offset_m is None or math.isnan(offset_m):
        return "Offset: --"
    if abs(offset_m) < 0.005:
        return "Offset: centred in lane"
    side = "right" if offset_m > 0 else "left"
    return f"Offset: {abs(offset_m):.2f} m {side} of centre"


def lines_text(left: Line | None, right: Line | None) -> str:
    """Format the two line types: ``"Lines: dashed | solid"`` (left | right)."""

    def one(ln: Line | None) -> str:
        if ln is None:
            return "none"
        name = ln.line_type.value if ln.line_type is not LineType.UNKNOWN else "?"
        return name if ln.measured else f"{name} (pred.)"

    return f"Lines: {one(left)} | {one(right)}"


def ahead_text(speed_mps: float | None, headway_s: float | None) -> str:
    """Format speed and headway: ``"Speed: 90 km/h  Headway: 1.4 s"`` (dashes when unmeasured)."""
    speed = "--" if speed_mps is None else f"{speed_mps * 3.6:.0f} km/h"
    head = "" if headway_s is None else f"  Headway: {headway_s:.1f} s"
    return f"Speed: {speed}{head}"


def hud_text(result: FrameResult) -> HudText:
    """Choose every word of the panel for one frame (pure)."""
    status = result.status
    if result.departure is Departure.LEFT:
        text, level = "Lane Departure Left", "alert"
    elif result.departure is Departure.RIGHT:
        text, level = "Lane Departure Right", "alert"
    elif status is FrameStatus.MEASURED and result.detected:
        text, level = "Good Lane Keeping", "ok"
    elif status in (FrameStatus.PARTIAL, FrameStatus.PREDICTED) and result.detected:
        text, level = "Lane Keeping: not confirmed", "warn"
    else:
        text, level = "Lane Lost", "info"

    if not result.detected:
        note = ""  # the status line already says the lane is lost
    elif status is FrameStatus.PARTIAL:
        note = "One line measured, one inferred"
    elif status is FrameStatus.PREDICTED:
        note = "Lane predicted (no markings seen)"
    else:
        note = ""
    detected = result.detected
    direction = result.direction if detected else Direction.UNKNOWN
    if result.forward_collision_warning:
        alert = "FORWARD COLLISION WARNING"
    elif result.following_too_closely:
        alert = "Following too closely"
    else:
        alert = ""
    return HudText(
        ahead=ahead_text(result.speed_mps, result.headway_s), alert=alert,
        title=TITLES[direction],
        # numbers without a lane would be stale: show dashes
        radius=radius_text(result.radius_m if detected else None),
        offset=offset_text(result.offset_m if detected else None),
        lines=lines_text(result.left, result.right),
        status=text, level=level, note=note, direction=direction,
    )


class NumberHold:
    """Hold the panel's numbers (radius, offset) for ``hold_s`` so they can be read.

    A value redrawn 25 times a second in its last digit is unreadable; the title, the
    line types, the lane-keeping status and the notes are never held: a change there
    (a departure warning, a lost lane) shows at once. The only state of the HUD.
    """

    def __init__(self, hold_s: float, fps: float):
        self.frames = max(1, round(max(hold_s, 0.0) * (fps if fps > 0 else 25.0)))
        self._shown: HudText | None = None
        self._age = 0

    def __call__(self, text: HudText) -> HudText:
        shown = self._shown
        if (shown is not None and self._age + 1 < self.frames
                and (text.title, text.lines, text.status, text.level, text.note, text.direction, text.alert)
                == (shown.title, shown.lines, shown.status, shown.level, shown.note, shown.direction, shown.alert)):
            self._age += 1
            return shown
        self._shown, self._age = text, 0
        return text


__all__ = ["TITLES", "HudText", "NumberHold", "hud_text", "lines_text", "offset_text", "radius_text"]
