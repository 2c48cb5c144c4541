"""Head-up display drawn onto annotated frames: lane fill, lines, panel, bird's-eye inset.

Pure drawing: ``draw_hud`` draws IN PLACE on the frame it is given and returns that same
array (the video path reuses pooled buffers, so no per-frame copy); pass a copy to keep
the original. The words on the panel come from ``hud_text``, a pure function of the
``FrameResult`` (tested on its own).

Sizes are fractions of the frame (``_scale``), so the HUD reads the same from 640x360 to
1920x1080. Cost is kept to about 1 ms a 1280x720 frame: the lane fill is a masked tint of the
polygon's bounding box only, the panel is darkened only over its own rectangle and
the inset is drawn on a canvas the size of the inset.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..config import HudConfig
from ..io.yuv import I420Frame, blend_terms, frame_size, yuv_colour
from ..result import Departure, Direction, FrameResult, Line, LineType

FONT = cv2.FONT_HERSHEY_SIMPLEX
WHITE = (255, 255, 255)
GREY = (170, 170, 170)
GREEN = (80, 220, 80)
AMBER = (0, 190, 255)
RED = (40, 40, 240)

TITLES = {
    Direction.STRAIGHT: "Keep Straight Ahead",
    Direction.SLIGHT_LEFT: "Slight Left Curve Ahead",
    Direction.LEFT: "Left Curve Ahead",
    Direction.SLIGHT_RIGHT: "Slight Right Curve Ahead",
    Direction.RIGHT: "Right Curve Ahead",
    Direction.UNKNOWN: "Direction Unknown",
}
# Arrow bend per direction: 0 straight, +-0.5 slight, +-1 full (positive = right).
BEND = {
    Direction.STRAIGHT: 0.0, Direction.SLIGHT_LEFT: -0.5, Direction.LEFT: -1.0,
    Direction.SLIGHT_RIGHT: 0.5, Direction.RIGHT: 1.0, Direction.UNKNOWN: 0.0,
}
LEVEL_COLOURS = {"ok": GREEN, "alert": RED, "warn": AMBER, "info": GREY}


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
    ahead: str = ""        # "Speed 90 km/h  Headway 1.4 s" (held like the numbers)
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
    elif status == "measured" and result.detected:
        text, level = "Good Lane Keeping", "ok"
    elif status in ("partial", "predicted") and result.detected:
        text, level = "Lane Keeping: not confirmed", "warn"
    else:
        text, level = "Lane Lost", "info"

    if not result.detected:
        note = ""  # the status line already says the lane is lost
    elif status == "partial":
        note = "One line measured, one inferred"
    elif status == "predicted":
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


# --- drawing ------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Scale:
    s: float           # 1.0 at 720 rows
    font: float        # putText scale of body text
    thick: int         # body text / line thickness
    pad: int           # panel padding, px
    line_px: int       # row pitch of body text, px


def _scale(width: int, height: int, min_text_scale: float = 0.5) -> _Scale:
    # the smaller of the two ratios so a portrait or 4:3 frame keeps the panel inside
    s = min(width / 1280.0, height / 720.0)
    # below ~0.5 Hershey glyphs stop being legible: keep a floor (the panel grows relatively)
    s_text = max(s, min_text_scale)
    font = 0.62 * s_text
    return _Scale(s=s, font=font, thick=max(1, round(1.6 * s_text)), pad=max(4, round(12 * s_text)),
                  line_px=max(12, round(30 * s_text)))


# Grey level of typical asphalt: the lane tint is exact alpha blending for a pixel of this
# level and close to it for the rest of the road (the fill only covers road).
ROAD_GREY = 110.0


def _planes(frame) -> tuple[tuple[np.ndarray, int, int | None], ...]:
    """What to draw on: (plane, shift, channel) per plane. A BGR frame is one 3-channel
    plane (channel None: colours are BGR); an I420 frame is Y at full size and U, V at
    half size (shift 1: full-size coordinates are halved), colours converted per plane."""
    if isinstance(frame, I420Frame):
        return (frame.y, 0, 0), (frame.u, 1, 1), (frame.v, 1, 2)
    return ((frame, 0, None),)


@functools.lru_cache(maxsize=64)
def _plane_colour(colour: tuple, channel: int | None):
    """A BGR colour as a plane draws it: the tuple itself, or its Y, U or V value."""
    return colour if channel is None else yuv_colour(colour)[channel]


def _fill_lane(frame, poly: np.ndarray, colour, alpha: float) -> None:
    """Tint the polygon towards ``colour``, touching only its bounding box.

    ``x + alpha * (colour - x)`` is approximated by ``x + alpha * (colour - ROAD_GREY)``:
    saturating masked adds instead of a float blend (~3x cheaper, looks the same).
    """
    grey = (ROAD_GREY,) * 3
    masks: dict[int, tuple] = {}     # U and V share theirs
    for plane, shift, ch in _planes(frame):
        if shift not in masks:
            h, w = plane.shape[:2]
            x0, y0 = np.maximum(poly.min(axis=0) >> shift, 0)
            x1, y1 = np.minimum((poly.max(axis=0) >> shift) + 1, (w, h))
            if x1 <= x0 or y1 <= y0:
                return
            mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
            # full-size points with `shift` fractional bits: OpenCV halves them for chroma
            cv2.fillPoly(mask, [poly - (np.array([x0, y0], np.int32) << shift)], 255, shift=shift)
            masks[shift] = (slice(y0, y1), slice(x0, x1), mask)
        rows, cols, mask = masks[shift]
        roi = plane[rows, cols]
        c, g = _plane_colour(colour, ch), _plane_colour(grey, ch)
        delta = [alpha * (a - b) for a, b in zip(c, g)] if ch is None else [alpha * (c - g)]
        up, down = [max(0.0, d) for d in delta], [max(0.0, -d) for d in delta]
        if any(up):
            cv2.add(roi, (*up, 0.0), dst=roi, mask=mask)
        if any(down):
            cv2.subtract(roi, (*down, 0.0), dst=roi, mask=mask)


def _draw_line(frame, line: Line, colour, thick: int) -> None:
    pts = np.round(line.image_xy).astype(np.int32)
    if len(pts) < 2:
        return
    # anti-aliasing a 4+ px line costs 4x and hardly shows: only thin lines get it
    kind = cv2.LINE_AA if thick < 4 else cv2.LINE_8
    for plane, shift, ch in _planes(frame):
        c, t = _plane_colour(colour, ch), max(1, round(thick / (1 << shift)))
        if line.measured:
            cv2.polylines(plane, [pts], False, c, t, kind, shift)
            continue
        # a predicted line is drawn dashed so it is never mistaken for a measured one
        for i in range(0, len(pts) - 1, 2):
            cv2.line(plane, tuple(map(int, pts[i])), tuple(map(int, pts[i + 1])), c, t, kind, shift)


def _draw_arrow(frame: np.ndarray, box: tuple[int, int, int, int], bend: float, colour) -> None:
    """Draw an arrow bending by ``bend`` (-1 full left .. +1 full right) inside ``box``."""
    x0, y0, bw, bh = box
    t = np.linspace(0.0, 1.0, 16)
    cx = x0 + bw / 2.0
    reach = 0.32 * bw * bend
    xs = cx + reach * t ** 2
    ys = y0 + bh * (0.92 - 0.62 * t)
    shaft = np.stack([xs, ys], axis=1)
    thick = max(2, round(0.11 * bw))
    cv2.polylines(frame, [np.round(shaft).astype(np.int32)], False, colour, thick, cv2.LINE_AA)
    # head along the shaft's end tangent
    d = np.array([2 * reach, -0.62 * bh])
    d /= np.linalg.norm(d)
    n = np.array([-d[1], d[0]])
    tip = shaft[-1] + d * 0.26 * bh
    base = shaft[-1] - d * 0.02 * bh
    head = np.array([tip, base + n * 0.2 * bw, base - n * 0.2 * bw])
    cv2.fillPoly(frame, [np.round(head).astype(np.int32)], colour, cv2.LINE_AA)


@functools.lru_cache(maxsize=512)
def _text_sprite(text: str, font: float, thick: int, colour: tuple[int, int, int]):
    """Render ``text`` once, anti-aliased; return (inverse alpha, premultiplied colour, top).

    Anti-aliased ``putText`` costs ~0.4 ms a line at 720p; panel lines repeat from frame
    to frame, so each distinct string is rendered once and then only blended (two
    saturating OpenCV ops on a patch the size of the text).
    """
    (tw, th), base = cv2.getTextSize(text, FONT, font, thick)
    alpha = np.zeros((th + base + thick + 2, tw + thick + 2), np.uint8)
    # OpenCV's anti-aliased strokes thicker than 1 px take a slow path (~8x): draw 1 px
    # and grow the strokes by a dilation instead, which looks the same
    pen = thick // 2
    cv2.putText(alpha, text, (1 + pen, th + 1), FONT, font, 255, 1, cv2.LINE_AA)
    if thick > 1:
        alpha = cv2.dilate(alpha, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (thick, thick)))
    alpha3 = cv2.merge([alpha, alpha, alpha])
    inv = 255 - alpha3
    premul = (alpha3.astype(np.uint16) * np.asarray(colour, np.uint16) // 255).astype(np.uint8)
    for arr in (inv, premul):
        arr.setflags(write=False)
    return inv, premul, th + 1


def _put_text(frame: np.ndarray, text: str, org: tuple[int, int], font: float, colour, thick: int) -> None:
    """Blend cached text into ``frame`` with its baseline-left corner at ``org`` (clipped)."""
    inv, premul, top = _text_sprite(text, font, thick, tuple(int(c) for c in colour))
    h, w = frame.shape[:2]
    x0, y0 = org[0] - 1, org[1] - top
    x1, y1 = min(w, x0 + inv.shape[1]), min(h, y0 + inv.shape[0])
    if x0 < 0 or y0 < 0 or x1 <= x0 or y1 <= y0:
        return
    roi = frame[y0:y1, x0:x1]
    ph, pw = y1 - y0, x1 - x0
    cv2.multiply(roi, inv[:ph, :pw], dst=roi, scale=1.0 / 255.0)
    cv2.add(roi, premul[:ph, :pw], dst=roi)


def _panel_layout(text: HudText, sc: _Scale, w: int, h: int):
    """Rows (string, font, thickness, colour), their sizes and pitches, and the panel box."""
    title_font = sc.font * 1.3
    # bolder title and status only where glyphs are big enough not to clog
    title_thick = max(1, round(2.6 * sc.font / 0.62))
    status_thick = max(1, round(2.2 * sc.font / 0.62))
    rows = [(text.title, title_font, title_thick, WHITE)]
    rows += [(b, sc.font, sc.thick, WHITE) for b in (text.radius, text.offset, text.lines)]
    if text.ahead:
        rows.append((text.ahead, sc.font, sc.thick, WHITE))
    rows.append((text.status, sc.font * 1.1, status_thick, LEVEL_COLOURS[text.level]))
    if text.note:
        rows.append((text.note, sc.font * 0.9, sc.thick, AMBER))
    if text.alert:
        rows.append((text.alert, sc.font * 1.1, status_thick, RED if text.alert.isupper() else AMBER))
    sizes = [cv2.getTextSize(r[0], FONT, r[1], r[2])[0] for r in rows]
    arrow = round(2.6 * sc.line_px)
    pitch = [round(sz[1] * 1.75) for sz in sizes]
    pw = min(w - 2 * sc.pad, 3 * sc.pad + arrow + max(sz[0] for sz in sizes))
    ph = min(h - 2 * sc.pad, 2 * sc.pad + sum(pitch))
    return rows, sizes, pitch, arrow, (sc.pad, sc.pad, pw, ph)


@functools.lru_cache(maxsize=64)
def _panel_sprite(text: HudText, sc: _Scale, w: int, h: int, keep: float):
    """Render the panel's ink (arrow, words, alert border) once per distinct panel.

    Returns (box, background factor, premultiplied colour) with box = (x, y, w, h), or None
    when the frame has no room for a panel. The background factor is 255 * ``keep`` *
    (1 - coverage), so drawing a cached panel is two OpenCV ops on its rectangle (a dark
    translucent background and the ink), whatever it says.
    """
    rows, sizes, pitch, arrow, box = _panel_layout(text, sc, w, h)
    px, py, pw, ph = box
    if pw <= 0 or ph <= 0:
        return None                              # no room for a panel (a frame of a few px)
    ink = np.zeros((ph, pw, 3), np.uint8)        # premultiplied colour
    alpha = np.zeros((ph, pw), np.uint8)         # coverage
    if text.level == "alert":
        for canvas, value in ((ink, RED), (alpha, 255)):
            cv2.rectangle(canvas, (0, 0), (pw - 1, ph - 1), value, max(2, sc.thick + 1))
    arrow_colour = GREY if text.direction is Direction.UNKNOWN else WHITE
    for canvas, value in ((ink, arrow_colour), (alpha, 255)):
        _draw_arrow(canvas, (sc.pad, sc.pad, arrow, arrow), BEND[text.direction], value)
    x = 2 * sc.pad + arrow
    y = sc.pad
    for (s, f, t, c), sz, p in zip(rows, sizes, pitch):
        y += p
        org = (x, y - (p - sz[1]) // 2)
        _put_text(ink, s, org, f, c, t)      # premultiplied glyphs over what is drawn so far
        inv, _premul, top = _text_sprite(s, f, t, tuple(int(v) for v in c))
        _max_into(alpha, 255 - inv[..., 0], (org[0] - 1, org[1] - top))
    background = cv2.merge([cv2.convertScaleAbs(255 - alpha, alpha=keep)] * 3)
    for arr in (background, ink):
        arr.setflags(write=False)
    return box, background, ink


def _max_into(dst: np.ndarray, src: np.ndarray, org: tuple[int, int]) -> None:
    """dst = max(dst, src) with src's top-left at ``org`` (clipped)."""
    x0, y0 = org
    h, w = dst.shape[:2]
    sx0, sy0 = max(0, -x0), max(0, -y0)
    x0, y0 = max(0, x0), max(0, y0)
    x1, y1 = min(w, x0 + src.shape[1] - sx0), min(h, y0 + src.shape[0] - sy0)
    if x1 <= x0 or y1 <= y0:
        return
    roi = dst[y0:y1, x0:x1]
    np.maximum(roi, src[sy0:sy0 + (y1 - y0), sx0:sx0 + (x1 - x0)], out=roi)


@functools.lru_cache(maxsize=64)
def _panel_planes(text: HudText, sc: _Scale, w: int, h: int, keep: float):
    """The cached panel for an I420 frame: ((x, y, w, h), factor, ink) for Y, U and V
    (None without room for a panel).

    In BGR out = scene * k + ink, with k = background / 255; on a plane P with offset o:
    out_P = P * k + (1 - k) * o + linear_P(ink), the same two ops per plane. U and V use
    k and ink averaged over 2x2 px.
    """
    sprite = _panel_sprite(text, sc, w, h, keep)
    if sprite is None:
        return None
    (px, py, pw, ph), background, ink = sprite
    x0, y0, x1, y1 = px // 2, py // 2, (px + pw + 1) // 2, (py + ph + 1) // 2
    terms = blend_terms(ink, np.ascontiguousarray(background[..., 0]), (x1 - x0, y1 - y0))
    boxes = ((px, py, pw, ph), (x0, y0, x1 - x0, y1 - y0), (x0, y0, x1 - x0, y1 - y0))
    for factor, add in terms:
        factor.setflags(write=False)
        add.setflags(write=False)
    return tuple((box, factor, add) for box, (factor, add) in zip(boxes, terms))


def _draw_panel(frame, text: HudText, sc: _Scale, keep: float = 0.35) -> None:
    """Draw the text panel at the top-left."""
    w, h = frame_size(frame)
    if isinstance(frame, I420Frame):
        layers = _panel_planes(text, sc, w, h, keep)
    else:
        sprite = _panel_sprite(text, sc, w, h, keep)
        layers = None if sprite is None else (sprite,)
    if layers is None:
        return      # no room for a panel
    for (plane, _shift, _ch), ((x, y, bw, bh), factor, ink) in zip(_planes(frame), layers):
        roi = plane[y:y + bh, x:x + bw]
        # out = scene * keep * (1 - coverage) + ink: a translucent dark panel under the words
        cv2.multiply(roi, factor, dst=roi, scale=1.0 / 255.0)
        cv2.add(roi, ink, dst=roi)


def _paste(frame, x0: int, y0: int, patch_bgr: np.ndarray) -> None:
    """Copy a BGR patch into the frame at (x0, y0) (even corner and size for I420)."""
    ph, pw = patch_bgr.shape[:2]
    if not isinstance(frame, I420Frame):
        frame[y0:y0 + ph, x0:x0 + pw] = patch_bgr
        return
    patch = I420Frame.from_bgr(patch_bgr)
    for (plane, shift, _ch), part in zip(_planes(frame), (patch.y, patch.u, patch.v)):
        x, y = x0 >> shift, y0 >> shift
        plane[y:y + part.shape[0], x:x + part.shape[1]] = part


def _draw_inset(frame, result: FrameResult, sc: _Scale, frac: float) -> None:
    """Draw the bird's-eye mask, search windows and fits at the top-right."""
    dbg = result.debug
    mask = None if dbg is None else dbg.bev_mask
    if mask is None or mask.ndim != 2 or mask.size == 0:
        return
    w, h = frame_size(frame)
    mh, mw = mask.shape
    # A schematic, not a measurement: a bird's-eye view is usually tall and narrow, so it
    # is stretched sideways (up to the box below) to keep lines and windows readable.
    ih = max(16, round(0.40 * h))
    iw = int(np.clip(round(ih * mw / mh), round(0.6 * frac * w), round(frac * w)))
    iw = max(16, min(iw, w - 2 * sc.pad))
    ih = min(ih, h - 2 * sc.pad)
    if iw <= 0 or ih <= 0:
        return
    if isinstance(frame, I420Frame):   # whole chroma samples: even corner and size
        iw, ih = iw // 2 * 2, ih // 2 * 2
        if iw <= 0 or ih <= 0:
            return
    x0, y0 = (w - iw - sc.pad) // 2 * 2, sc.pad // 2 * 2
    # Shrinking rows by nearest neighbour would drop thin specks (dots): max-pool pairs of
    # rows first while the mask is over twice the inset's height (INTER_AREA costs ~10x).
    while mask.shape[0] >= 2 * ih:
        rows = mask.shape[0] // 2 * 2
        mask = cv2.max(mask[0:rows:2], mask[1:rows:2])
    small = cv2.resize(mask, (iw, ih), interpolation=cv2.INTER_NEAREST)
    canvas = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)  # mask pixels white on black
    fx, fy = iw / mw, ih / mh
    if dbg.windows:   # all search windows in one call (~20 a frame)
        box = np.round(np.asarray(dbg.windows, np.float64) * (fx, fy, fx, fy)).astype(np.int32)
        corners = box[:, [0, 1, 2, 1, 2, 3, 0, 3]].reshape(-1, 4, 2)
        cv2.polylines(canvas, list(corners), True, (0, 200, 255), 1)
    ys = np.linspace(0, mh - 1, 24)
    for ln, colour in ((result.left, (80, 80, 255)), (result.right, (255, 140, 60))):
        if ln is None:
            continue
        a, b, c = ln.bev_fit
        xs = a * ys ** 2 + b * ys + c
        pts = np.stack([xs * fx, ys * fy], axis=1)
        cv2.polylines(canvas, [np.round(pts).astype(np.int32)], False, colour, max(1, sc.thick), cv2.LINE_AA)
    cv2.rectangle(canvas, (0, 0), (iw - 1, ih - 1), GREY, 1)
    _paste(frame, x0, y0, canvas)


def _draw_vehicles(frame, result: FrameResult, sc: _Scale) -> None:
    """Box the vehicles ahead; label the ego-lane one with its distance."""
    cars = ([result.vehicle_ahead] if result.vehicle_ahead is not None else []) + list(result.vehicles_beside)
    for i, car in enumerate(cars):
        ego = i == 0 and result.vehicle_ahead is not None
        colour = RED if (ego and result.forward_collision_warning) else (AMBER if ego else GREY)
        x0, y0, x1, y1 = (int(round(v)) for v in car.box)
        thick = max(1, round((3 if ego else 1) * sc.s))
        for plane, shift, ch in _planes(frame):
            cv2.rectangle(plane, (x0 >> shift, y0 >> shift), (x1 >> shift, y1 >> shift), _plane_colour(colour, ch),
                          max(1, thick >> shift))
        if ego:
            label = f"Vehicle ahead {car.distance_m:.0f} m"
            org = (max(0, x0), max(int(sc.line_px), y0 - sc.pad // 2))
            plane, _shift, ch = _planes(frame)[0]
            ink = WHITE if ch is None else 235   # white on the BGR frame, bright luma on I420
            cv2.putText(plane, label, org, FONT, sc.font * 0.9, ink, sc.thick, cv2.LINE_8)


def draw_hud(frame, result: FrameResult, *, cfg: HudConfig | None = None, text: HudText | None = None):
    """Draw the lane, lines, panel and inset onto ``frame`` in place.

    Parameters
    ----------
    frame : ndarray (H, W, 3) uint8 BGR, or I420Frame
        Drawn on in place (an I420 frame plane by plane: a video frame is never
        converted whole).
    result : FrameResult
        The pipeline's result for this frame.
    cfg : HudConfig, optional
        Colours, opacity and the inset switch; defaults when None.
    text : HudText, optional
        The panel's words; default ``hud_text(result)`` (a video passes them through a
        ``NumberHold``).

    Returns
    -------
    ndarray or I420Frame
        ``frame`` itself.
    """
    if not isinstance(frame, I420Frame) and not (
            isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8):
        raise ValueError("`frame` must be an (H, W, 3) uint8 BGR array or an I420Frame")
    cfg = cfg or HudConfig()
    w, h = frame_size(frame)
    sc = _scale(w, h, cfg.min_text_scale)
    text = hud_text(result) if text is None else text
    poly = result.lane_polygon()
    if poly is not None and len(poly) >= 3 and result.detected:
        if result.departure is not Departure.NONE:
            colour = RED
        elif result.status == "measured":
            colour = (0, 200, 0)
        else:
            colour = AMBER
        _fill_lane(frame, poly, colour, cfg.lane_alpha)
    thick = max(2, round(5 * sc.s))
    for ln, colour in ((result.left, (60, 60, 255)), (result.right, (255, 120, 40))):
        if ln is not None and result.detected:
            _draw_line(frame, ln, colour, thick)
    _draw_vehicles(frame, result, sc)
    if cfg.inset:
        _draw_inset(frame, result, sc, cfg.inset_width_frac)
    _draw_panel(frame, text, sc, cfg.panel_keep)
    if result.departure is not Departure.NONE:
        # a red bar on the side the car drifts to, visible without reading the panel
        bar = max(4, round(14 * sc.s)) // 2 * 2
        for plane, shift, ch in _planes(frame):
            pw, b = plane.shape[1], bar >> shift
            xs = slice(0, b) if result.departure is Departure.LEFT else slice(pw - b, pw)
            plane[:, xs] = _plane_colour(RED, ch)
    return frame

