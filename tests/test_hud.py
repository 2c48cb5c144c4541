"""HUD: the words chosen per direction/departure/status, and drawing at several sizes."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from lane.config import HudConfig
from lane.io.yuv import _RGB_TO_YUV, YUV_OFFSET
from lane.render.hud import draw_hud
from lane.render.text import hud_text, lines_text, offset_text, radius_text
from lane.result import Departure, Direction, FrameResult, Line, LineType, SearchDebug
from tests.synthetic import SyntheticRoad, draw_road


def lane_result(width: int, height: int, *, status: str = "measured", direction=Direction.STRAIGHT,
                departure=Departure.NONE, radius_m: float | None = math.inf, offset_m: float | None = 0.1,
                with_debug: bool = True) -> tuple[np.ndarray, FrameResult]:
    """A synthetic frame and a hand-built result whose lines lie on its markings."""
    # rendered at the even size above and cropped: odd sizes reach the HUD unchanged
    spec = SyntheticRoad(width_px=width + width % 2, height_px=height + height % 2, supersample=1)
    frame = np.ascontiguousarray(draw_road(spec)[:height, :width])
    rows = np.linspace(height - 1, spec.vanishing_point()[1] + 0.1 * height, 20)
    lx, rx = spec.line_x_at_rows(rows)
    detected = status != "lost"
    left = Line((0.0, 0.0, 100.0), np.stack([lx, rows], 1).astype(np.float32), 400, LineType.DASHED, True)
    right = Line((0.0, 0.0, 300.0), np.stack([rx, rows], 1).astype(np.float32), 900, LineType.SOLID,
                 status == "measured")
    debug = None
    if with_debug:
        mask = np.zeros((300, 400), np.uint8)
        mask[:, 96:104] = 255
        mask[:, 296:304] = 255
        debug = SearchDebug(bev_mask=mask, windows=((70, 0, 130, 33), (270, 0, 330, 33)))
    res = FrameResult(
        frame_index=0, detected=detected, measured=status == "measured",
        left=left if detected else None, right=right if detected else None,
        radius_m=radius_m if detected else None, offset_m=offset_m if detected else None,
        lane_width_m=3.7 if detected else None, direction=direction if detected else Direction.UNKNOWN,
        departure=departure, confidence=0.9 if detected else 0.0, status=status,
        image_size=(width, height), debug=debug)
    return frame, res


@pytest.mark.parametrize("direction, title", [
    (Direction.STRAIGHT, "Keep Straight Ahead"),
    (Direction.SLIGHT_LEFT, "Slight Left Curve Ahead"),
    (Direction.LEFT, "Left Curve Ahead"),
    (Direction.SLIGHT_RIGHT, "Slight Right Curve Ahead"),
    (Direction.RIGHT, "Right Curve Ahead"),
    (Direction.UNKNOWN, "Direction Unknown"),
])
def test_title_per_direction(direction, title):
    _, res = lane_result(320, 180, direction=direction)
    assert hud_text(res).title == title


@pytest.mark.parametrize("status, departure, text, level, note", [
    ("measured", Departure.NONE, "Good Lane Keeping", "ok", ""),
    ("measured", Departure.LEFT, "Lane Departure Left", "alert", ""),
    ("measured", Departure.RIGHT, "Lane Departure Right", "alert", ""),
    ("partial", Departure.NONE, "Lane Keeping: not confirmed", "warn", "One line measured, one inferred"),
    ("predicted", Departure.NONE, "Lane Keeping: not confirmed", "warn", "Lane predicted (no markings seen)"),
    ("predicted", Departure.RIGHT, "Lane Departure Right", "alert", "Lane predicted (no markings seen)"),
    ("lost", Departure.NONE, "Lane Lost", "info", ""),
])
def test_status_good_only_when_measured_without_departure(status, departure, text, level, note):
    _, res = lane_result(320, 180, status=status, departure=departure)
    t = hud_text(res)
    assert (t.status, t.level, t.note) == (text, level, note)


def test_lost_frame_shows_no_numbers_and_unknown_direction():
    _, res = lane_result(320, 180, status="lost")
    t = hud_text(res)
    assert (t.radius, t.offset, t.lines, t.title) == ("Radius: --", "Offset: --", "Lines: none | none",
                                                      "Direction Unknown")


@pytest.mark.parametrize("radius, text", [
    (math.inf, "Radius: straight"), (None, "Radius: --"), (842.4, "Radius: 840 m"),
    (1234.0, "Radius: 1,200 m"), (-500.0, "Radius: 500 m"), (95.0, "Radius: 100 m"),
])
def test_radius_text(radius, text):
    assert radius_text(radius) == text


@pytest.mark.parametrize("offset, text", [
    (0.32, "Offset: 0.32 m right of centre"),   # > 0: vehicle right of centre (lane/result.py)
    (-0.32, "Offset: 0.32 m left of centre"),
    (0.001, "Offset: centred in lane"),
    (None, "Offset: --"),
])
def test_offset_text_has_the_side(offset, text):
    assert offset_text(offset) == text


def test_lines_text_marks_predicted_lines():
    _, res = lane_result(320, 180, status="partial")
    assert lines_text(res.left, res.right) == "Lines: dashed | solid (pred.)"


@pytest.mark.parametrize("size", [(640, 360), (1280, 720), (1920, 1080), (720, 576), (641, 359), (360, 640)])
@pytest.mark.parametrize("status", ["measured", "predicted", "lost"])
def test_draw_hud_changes_pixels_in_place(size, status):
    frame, res = lane_result(*size, status=status, departure=Departure.LEFT if status == "predicted"
                             else Departure.NONE)
    before = frame.copy()
    out = draw_hud(frame, res, cfg=HudConfig())
    assert out is frame and out.shape == before.shape and out.dtype == np.uint8
    w, h = size
    changed = np.any(out != before, axis=2)
    # the panel sits in the top-left quarter
    assert changed[: h // 4, : w // 4].mean() > 0.3
    if status != "lost":
        # the lane fill covers the road just above the bottom centre
        assert changed[int(h * 0.9), w // 2]


def test_inset_can_be_turned_off():
    frame, res = lane_result(1280, 720)
    with_inset = draw_hud(frame.copy(), res, cfg=HudConfig(inset=True))
    without = draw_hud(frame.copy(), res, cfg=HudConfig(inset=False))
    corner = (slice(0, 150), slice(1280 - 250, 1280 - 20))
    assert np.any(with_inset[corner] != frame[corner])
    assert np.array_equal(without[corner], frame[corner])


def test_departure_marks_the_side_it_drifts_to():
    frame, res = lane_result(640, 360, departure=Departure.RIGHT)
    out = draw_hud(frame.copy(), res, cfg=HudConfig(inset=False))
    assert np.all(out[200, -2] == (40, 40, 240))
    assert not np.all(out[200, 1] == (40, 40, 240))


@pytest.mark.parametrize("bad", [np.zeros((10, 10), np.uint8), np.zeros((10, 10, 3), np.float32),
                                 np.zeros((10, 10, 4), np.uint8)])
def test_draw_hud_rejects_non_bgr(bad):
    _, res = lane_result(320, 180)
    with pytest.raises(ValueError, match="`frame` must be an"):
        draw_hud(bad, res)


def test_tiny_frames_are_drawn_on_and_clipped():
    from lane.io.yuv import I420Frame, yuv_colour
    from lane.render.hud import RED

    frame, res = lane_result(64, 36)
    yuv = I420Frame.from_bgr(frame)
    before, y_before = frame.copy(), yuv.y.copy()
    assert draw_hud(frame, res) is frame and np.any(frame != before)      # drawn on, in place
    assert draw_hud(yuv, res) is yuv and np.any(yuv.y != y_before)
    _, alarm = lane_result(64, 36, departure=Departure.LEFT)
    tiny = I420Frame(np.zeros((3, 2), np.uint8))                # a 2x2 frame: everything clipped
    draw_hud(tiny, alarm)
    # but the departure bar (4 px at least) covers it whole, in the red's own Y, U, V
    assert [int(p[0, 0]) for p in (tiny.y, tiny.u, tiny.v)] == [int(c) for c in yuv_colour(RED)]
    assert np.all(tiny.y == tiny.y[0, 0])


def test_numbers_are_held_but_warnings_show_at_once():
    from lane.render.text import NumberHold

    hold = NumberHold(0.25, 24.0)                       # 6 frames
    base = hud_text(lane_result(64, 36)[1])
    shown = [hold(dataclasses.replace(base, offset=f"Offset: 0.{i:02d} m left of centre")) for i in range(8)]
    assert [s.offset[8:12] for s in shown] == ["0.00"] * 6 + ["0.06", "0.06"]
    alert = dataclasses.replace(base, offset="Offset: 0.50 m left of centre", status="Lane Departure Left", level="alert")
    assert hold(alert) == alert                           # a new status is never held back


@pytest.mark.parametrize("level", ["ok", "alert"])
def test_a_cached_panel_draws_like_a_fresh_one(level):
    from lane.render.hud import _panel_sprite

    frame, res = lane_result(1280, 720, departure=Departure.LEFT if level == "alert" else Departure.NONE)
    _panel_sprite.cache_clear()
    first = draw_hud(frame.copy(), res, cfg=HudConfig(inset=False))
    again = draw_hud(frame.copy(), res, cfg=HudConfig(inset=False))      # from the cache
    assert _panel_sprite.cache_info().hits == 1
    assert np.array_equal(first, again)
    # the words are there: the panel's top-left holds bright glyph pixels over a darkened scene
    panel = first[10:150, 10:420]
    assert (panel.max(axis=2) > 200).sum() > 500
    assert panel.mean() < frame[10:150, 10:420].mean()


@pytest.mark.parametrize("size", [(640, 360), (1280, 720), (720, 576), (360, 640)])
@pytest.mark.parametrize("departure", [Departure.NONE, Departure.RIGHT])
def test_an_i420_frame_is_drawn_like_a_bgr_one(size, departure):
    """A video frame is drawn plane by plane (no conversion): the result must look the
    same as drawing the BGR frame, up to chroma at half size along the edges."""
    from lane.io.yuv import I420Frame

    frame, res = lane_result(*size, departure=departure)
    want = I420Frame.from_bgr(draw_hud(frame.copy(), res)).to_bgr().astype(int)   # same rounding trip
    yuv = I420Frame.from_bgr(frame)
    assert draw_hud(yuv, res) is yuv
    got = yuv.to_bgr().astype(int)
    diff = np.abs(got - want)
    changed = np.any(want != I420Frame.from_bgr(frame).to_bgr(), axis=2)
    assert changed.mean() > 0.05                       # the HUD drew a fair share of the frame
    # Tolerances: edges of lines and glyphs differ where 2x2 chroma blends across them
    # (and the I420 inset is a px narrower when its width is odd), so a few px are far
    # off; the rest within a few levels (measured: mean <= 1.2, 95th percentile <= 2).
    assert diff.mean() < 1.6
    assert np.percentile(diff, 95) <= 3
    if departure is Departure.RIGHT:
        assert np.all(np.abs(got[size[1] // 2, -2] - (40, 40, 240)) <= 8)


def _float_blend_terms(ink_bgr: np.ndarray, keep: np.ndarray,
                half_size: tuple[int, int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The float reference of the panel's I420 terms: per-plane terms of a translucent
    overlay ``out = scene * keep / 255 + ink`` (BGR,
    ``ink`` premultiplied): on a plane P with offset o the same blend is ``out_P = P *
    keep / 255 + (1 - keep / 255) * o + linear_P(ink)``, two ops per plane.

    Returns [(keep, add) for Y at full size, then U and V at ``half_size`` (w, h)], uint8
    (chroma halved by bilinear sampling: the mean of each 2x2 block).
    """
    # (an affine 3x4 transform of 3 channels is SIMD in OpenCV; 4 channels are 7x slower)
    bgr_to_yuv = np.ascontiguousarray(_RGB_TO_YUV[:, ::-1], dtype=np.float32)
    affine = np.hstack([bgr_to_yuv, np.array(YUV_OFFSET, np.float32)[:, None]])
    lin = cv2.transform(ink_bgr.astype(np.float32), affine)        # o + linear(ink)
    k = keep.astype(np.float32)
    half_lin = cv2.resize(lin, half_size, interpolation=cv2.INTER_LINEAR)
    half_k = cv2.resize(k, half_size, interpolation=cv2.INTER_LINEAR)
    out = []
    for ch, (src, kk) in enumerate(((lin, k), (half_lin, half_k), (half_lin, half_k))):
        add = cv2.scaleAdd(kk, -YUV_OFFSET[ch] / 255.0, cv2.extractChannel(src, ch))
        out.append((cv2.convertScaleAbs(kk), np.clip(add + 0.5, 0, 255).astype(np.uint8)))
    return out


def test_panel_blend_terms_match_the_float_conversion():
    """The panel's I420 terms (uint8 transforms, chroma at half size) are within a grey level
    of converting the whole panel in float (_float_blend_terms)."""
    from lane.render.blend import blend_planes

    rng = np.random.default_rng(3)
    alpha = rng.integers(0, 256, (61, 97), dtype=np.uint8)
    ink = (alpha[..., None].astype(np.uint16) * rng.integers(0, 256, 3) // 255).astype(np.uint8)   # premultiplied
    keep = (0.35 * (255 - alpha)).astype(np.uint8)
    for (k_ref, add_ref), (k, add) in zip(_float_blend_terms(ink, keep, (49, 31)), blend_planes(ink, keep, (49, 31))):
        assert k.shape == k_ref.shape and add.shape == add_ref.shape
        assert np.abs(k.astype(int) - k_ref).max() <= 1 and np.abs(add.astype(int) - add_ref).max() <= 1
