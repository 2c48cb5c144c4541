"""Head-up display drawn onto annotated frames: lane fill, lines, panel, bird's-eye inset.

Pure drawing: ``draw_hud`` draws IN PLACE on the frame it is given and returns that same
array (the video path reuses pooled buffers, so no per-frame copy); pass a copy to keep
the original. The words on the panel come from ``render.text.hud_text``, a pure
function of the ``FrameResult`` (tested on its own).

Sizes are fractions of the frame (``_scale``), so the HUD reads the same from 640x360 to
1920x1080. Cost is kept to about 1 ms a 1280x720 frame: the lane fill is a masked tint of the
polygon's bounding box only, the panel is darkened only over its own rectangle and
the inset is drawn on a canvas the size of the inset.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from ..config import HudConfig
from ..io.frames import drawable
from ..io.yuv import yuv_colour
from ..result import Departure, Direction, FrameResult, FrameStatus, Line
from .blend import blend_planes
from .text import HudText, hud_text

FONT = cv2.FONT_HERSHEY_SIMPLEX
WHITE = (255, 255, 255)
GREY = (170, 170, 170)
GREEN = (80, 220, 80)
AMBER = (0, 190, 255)
RED = (40, 40, 240)

# Arrow bend per direction: 0 straight, +-0.5 slight, +-1 full (positive = right).
BEND = {
    Direction.STRAIGHT: 0.0, Direction.SLIGHT_LEFT: -0.5, Direction.LEFT: -1.0,
    Direction.SLIGHT_RIGHT: 0.5, Direction.RIGHT: 1.0, Direction.UNKNOWN: 0.0,
}
LEVEL_COLOURS = {"ok": GREEN, "alert": RED, "warn": AMBER, "info": GREY}


@dataclass(frozen=True)
class _Scale:
    s: float           # 1.0 at 720 rows
    font: float        # putText scale of body text
    thick: int         # body text / line thickness
    pad: int           # panel padding, px
    line_px: int       # row pitch of body text, px


@functools.lru_cache(maxsize=16)
def _scale(width: int, height: int, min_text_scale: float = 0.5) -> _Scale:
    """The HUD's sizes for a frame size (cached: a video asks the same every frame)."""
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


@functools.lru_cache(maxsize=64)
def _plane_colour(colour: tuple, channel: int | None):
    """A BGR colour as a plane draws it: the tuple itself, or its Y, U or V value."""
    return colour if channel is None else yuv_colour(colour)[channel]


def _fill_lane(frame, poly: np.ndarray, colour, alpha: float) -> None:
    """Tint the polygon towards ``colour``, touching only its bounding box.

    ``x + alpha * (colour - x)`` is approximated by ``x + alpha * (colour - ROAD_GREY)``:
    saturating adds instead of a float blend (~3x cheaper, looks the same).
    """
    grey = (ROAD_GREY,) * 3
    (lo_x, lo_y), (hi_x, hi_y) = poly.min(axis=0).tolist(), poly.max(axis=0).tolist()
    masks: dict[int, tuple] = {}     # a BGR frame's 0/255 mask
    for plane, shift, ch in frame.planes:
        h, w = plane.shape[:2]
        x0, y0 = max(lo_x >> shift, 0), max(lo_y >> shift, 0)
        x1, y1 = min((hi_x >> shift) + 1, w), min((hi_y >> shift) + 1, h)
        if x1 <= x0 or y1 <= y0:
            return
        roi = plane[y0:y1, x0:x1]
        # full-size points with `shift` fractional bits: OpenCV halves them for chroma
        pts = [poly - (np.array([x0, y0], np.int32) << shift)]
        c, g = _plane_colour(colour, ch), _plane_colour(grey, ch)
        # whole grey levels: round(x + d) of an integer x is x + round(d), and OpenCV adds
        # an integer scalar ~3.5x faster than a fractional one (which it adds in float)
        if ch is not None:
            # one plane, one step: the polygon filled with |step| (0 outside) and added or
            # subtracted unmasked, saturating as a masked scalar add does (~2x cheaper)
            d = round(alpha * (c - g))
            if d:
                step = np.zeros((y1 - y0, x1 - x0), np.uint8)
                cv2.fillPoly(step, pts, abs(d), shift=shift)
                (cv2.add if d > 0 else cv2.subtract)(roi, step, dst=roi)
            continue
        if shift not in masks:
            mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
            cv2.fillPoly(mask, pts, 255, shift=shift)
            masks[shift] = mask
        mask = masks[shift]
        delta = [round(alpha * (a - b)) for a, b in zip(c, g)]
        up, down = [max(0, d) for d in delta], [max(0, -d) for d in delta]
        if any(up):
            cv2.add(roi, (*up, 0), dst=roi, mask=mask)
        if any(down):
            cv2.subtract(roi, (*down, 0), dst=roi, mask=mask)


def _draw_line(frame, line: Line, colour, thick: int) -> None:
    pts = np.round(line.image_xy).astype(np.int32)
    if len(pts) < 2:
        return
    # anti-aliasing a 4+ px line costs 4x and hardly shows: only thin lines get it
    kind = cv2.LINE_AA if thick < 4 else cv2.LINE_8
    # a thick polyline costs per vertex (a filled quad and a round joint each): every other
    # one of a smooth line's ~50 points is drawn (the chords stay within a px of the curve)
    solid = np.vstack([pts[:-1:2], pts[-1:]]) if len(pts) > 16 else pts
    for plane, shift, ch in frame.planes:
        c, t = _plane_colour(colour, ch), max(1, round(thick / (1 << shift)))
        if line.measured:
            cv2.polylines(plane, [solid], False, c, t, kind, shift)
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
    arrow_ink, arrow_alpha, margin = _arrow_sprite(text.direction, arrow)
    _max_into(ink, arrow_ink, (sc.pad - margin, sc.pad - margin))
    _max_into(alpha, arrow_alpha, (sc.pad - margin, sc.pad - margin))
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


@functools.lru_cache(maxsize=16)
def _arrow_sprite(direction: Direction, size: int):
    """The panel's arrow drawn once per direction and size: (ink, coverage, margin), with
    ``margin`` px around its ``size`` box (the anti-aliased strokes cost ~0.1 ms a panel)."""
    margin = size // 4
    side = size + 2 * margin
    ink = np.zeros((side, side, 3), np.uint8)
    alpha = np.zeros((side, side), np.uint8)
    colour = GREY if direction is Direction.UNKNOWN else WHITE
    for canvas, value in ((ink, colour), (alpha, 255)):
        _draw_arrow(canvas, (margin, margin, size, size), BEND[direction], value)
    for arr in (ink, alpha):
        arr.setflags(write=False)
    return ink, alpha, margin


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
    terms = blend_planes(ink, np.ascontiguousarray(background[..., 0]), (x1 - x0, y1 - y0))
    boxes = ((px, py, pw, ph), (x0, y0, x1 - x0, y1 - y0), (x0, y0, x1 - x0, y1 - y0))
    for factor, add in terms:
        factor.setflags(write=False)
        add.setflags(write=False)
    return tuple((box, factor, add) for box, (factor, add) in zip(boxes, terms))


def _draw_panel(frame, text: HudText, sc: _Scale, keep: float = 0.35) -> None:
    """Draw the text panel at the top-left."""
    w, h = frame.size
    if frame.chroma_shift:
        layers = _panel_planes(text, sc, w, h, keep)
    else:
        sprite = _panel_sprite(text, sc, w, h, keep)
        layers = None if sprite is None else (sprite,)
    if layers is None:
        return      # no room for a panel
    for (plane, _shift, _ch), ((x, y, bw, bh), factor, ink) in zip(frame.planes, layers):
        roi = plane[y:y + bh, x:x + bw]
        # out = scene * keep * (1 - coverage) + ink: a translucent dark panel under the words
        cv2.multiply(roi, factor, dst=roi, scale=1.0 / 255.0)
        cv2.add(roi, ink, dst=roi)


@functools.lru_cache(maxsize=16)
def _inset_box(size: tuple[int, int], mask_shape: tuple[int, int], sc: _Scale, frac: float, even: bool):
    """The inset's (x0, y0, width, height) at the top-right, or None without room (cached:
    fixed by the frame and view sizes, and its scalar numpy maths costs ~0.05 ms a frame)."""
    w, h = size
    mh, mw = mask_shape
    # A schematic, not a measurement: a bird's-eye view is usually tall and narrow, so it
    # is stretched sideways (up to the box below) to keep lines and windows readable.
    ih = max(16, round(0.40 * h))
    iw = int(np.clip(round(ih * mw / mh), round(0.6 * frac * w), round(frac * w)))
    iw = min(max(16, iw), w - 2 * sc.pad)  # never wider than the frame leaves room for
    ih = min(ih, h - 2 * sc.pad)
    if even:   # whole chroma samples: even corner and size
        iw, ih = iw // 2 * 2, ih // 2 * 2
    if iw <= 0 or ih <= 0:
        return None
    return (w - iw - sc.pad) // 2 * 2, sc.pad // 2 * 2, iw, ih


_WINDOW = (0, 200, 255)   # search windows in the inset
_SUB = 4     # fractional bits of the inset's line coordinates (sub-px, anti-aliased)


def _inset_ink(result: FrameResult, mask_shape, iw: int, ih: int):
    """The inset's vector ink in its own px (``_SUB`` fractional bits): the window outlines,
    and (colour, points) of each fitted line."""
    mh, mw = mask_shape
    fx, fy = iw / mw, ih / mh
    one = 1 << _SUB
    windows = None
    if result.debug.windows:   # all search windows in one call (~20 a frame), one (n, 4, 2) array
        box = np.round(np.asarray(result.debug.windows, np.float64) * (fx, fy, fx, fy)).astype(np.int32)
        windows = box[:, [0, 1, 2, 1, 2, 3, 0, 3]].reshape(-1, 4, 2) * one
    ys = _inset_rows(mh)
    fits = []
    for ln, colour in ((result.left, (80, 80, 255)), (result.right, (255, 140, 60))):
        if ln is not None:
            a, b, c = ln.bev_fit
            pts = np.empty((len(ys), 2))
            pts[:, 0] = (a * ys + b) * ys + c
            pts[:, 0] *= fx * one
            pts[:, 1] = ys * (fy * one)
            fits.append((colour, np.rint(pts).astype(np.int32)))
    return windows, fits


@functools.lru_cache(maxsize=8)
def _inset_rows(mh: int) -> np.ndarray:
    """Bird's-eye rows a fitted line is drawn through in the inset (24, top to bottom)."""
    ys = np.linspace(0, mh - 1, 24)
    ys.setflags(write=False)
    return ys


@functools.lru_cache(maxsize=4)
def _mask_levels(ch: int | None) -> np.ndarray:
    """Plane values of the inset's gray levels 0..255 (a lookup table)."""
    if ch is None:
        return np.arange(256, dtype=np.uint8)
    levels = [yuv_colour((v, v, v))[ch] for v in range(256)]
    return np.clip(np.round(levels), 0, 255).astype(np.uint8)


def _draw_inset(frame, result: FrameResult, sc: _Scale, frac: float) -> None:
    """Draw the bird's-eye mask, search windows and fits at the top-right.

    Drawn straight onto the frame's planes, clipped to the inset (no canvas to convert).
    """
    dbg = result.debug
    mask = None if dbg is None else dbg.bev_mask
    if mask is None or mask.ndim != 2 or mask.size == 0:
        return
    box = _inset_box(frame.size, mask.shape, sc, frac, even=bool(frame.chroma_shift))
    if box is None:
        return
    x0, y0, iw, ih = box
    windows, fits = _inset_ink(result, mask.shape, iw, ih)
    # Shrinking rows by nearest neighbour would drop thin specks (dots): max-pool pairs of
    # rows first while the mask is over twice the inset's height (INTER_AREA costs ~10x).
    while mask.shape[0] >= 2 * ih:
        rows = mask.shape[0] // 2 * 2
        mask = cv2.max(mask[0:rows:2], mask[1:rows:2])
    small = cv2.resize(mask, (iw, ih), interpolation=cv2.INTER_NEAREST)   # mask pixels white on black
    for plane, shift, ch in frame.planes:
        roi = plane[y0 >> shift:(y0 + ih) >> shift, x0 >> shift:(x0 + iw) >> shift]
        if ch is None:
            roi[...] = small[..., None]
        elif shift:
            roi[...] = _mask_levels(ch)[0]      # gray has no chroma: the neutral value
        else:
            cv2.LUT(small, _mask_levels(ch), dst=roi)   # straight into the frame: no copy
        bits = _SUB + shift
        if windows is not None:
            # a 1-px outline covers half of each 2x2 chroma sample it crosses: half its chroma
            c = _plane_colour(_WINDOW, ch)
            c = (c + 128) / 2 if shift else c
            cv2.polylines(roi, windows, True, c, 1, cv2.LINE_8, bits)
        for colour, pts in fits:
            # anti-aliased where it shows (a thick anti-aliased stroke costs ~3x): not on chroma
            # (a thick anti-aliased stroke spreads ~1 px beyond its thickness: so wide in chroma)
            cv2.polylines(roi, [pts], False, _plane_colour(colour, ch), max(1, (sc.thick + 2) >> shift)
                          if shift else max(1, sc.thick), cv2.LINE_8 if shift else cv2.LINE_AA, bits)
        cv2.rectangle(roi, (0, 0), ((iw - 1) << _SUB, (ih - 1) << _SUB), _plane_colour(GREY, ch), 1, cv2.LINE_8, bits)


def _draw_vehicles(frame, result: FrameResult, sc: _Scale) -> None:
    """Box the vehicles ahead; label the ego-lane one with its distance."""
    cars = ([result.vehicle_ahead] if result.vehicle_ahead is not None else []) + list(result.vehicles_beside)
    for i, car in enumerate(cars):
        ego = i == 0 and result.vehicle_ahead is not None
        colour = RED if (ego and result.forward_collision_warning) else (AMBER if ego else GREY)
        x0, y0, x1, y1 = (int(round(v)) for v in car.box)
        thick = max(1, round((3 if ego else 1) * sc.s))
        for plane, shift, ch in frame.planes:
            cv2.rectangle(plane, (x0 >> shift, y0 >> shift), (x1 >> shift, y1 >> shift), _plane_colour(colour, ch),
                          max(1, thick >> shift))
        if ego:
            label = f"Vehicle ahead {car.distance_m:.0f} m"
            org = (max(0, x0), max(int(sc.line_px), y0 - sc.pad // 2))
            plane, _shift, ch = frame.planes[0]
            ink = WHITE if ch is None else 235   # white on the BGR frame, bright luma on I420
            cv2.putText(plane, label, org, FONT, sc.font * 0.9, ink, sc.thick, cv2.LINE_8)


def draw_hud(frame, result: FrameResult, *, cfg: HudConfig | None = None, text: HudText | None = None):
    """Draw the lane, lines, panel and inset onto ``frame`` in place.

    Parameters
    ----------
    frame : ndarray (H, W, 3) uint8 BGR, BgrFrame or I420Frame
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
    ndarray, BgrFrame or I420Frame
        ``frame`` itself.
    """
    drawn, frame = frame, drawable(frame)
    cfg = cfg or HudConfig()
    w, h = frame.size
    sc = _scale(w, h, cfg.min_text_scale)
    text = hud_text(result) if text is None else text
    poly = result.lane_polygon()
    if poly is not None and len(poly) >= 3 and result.detected:
        if result.departure is not Departure.NONE:
            colour = RED
        elif result.status is FrameStatus.MEASURED:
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
        for plane, shift, ch in frame.planes:
            pw, b = plane.shape[1], bar >> shift
            xs = slice(0, b) if result.departure is Departure.LEFT else slice(pw - b, pw)
            plane[:, xs] = _plane_colour(RED, ch)
    return drawn

