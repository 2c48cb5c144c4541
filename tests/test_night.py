"""Night frames: the hood on dark frames, synthetic scenes at two resolutions."""

from __future__ import annotations

import numpy as np
import pytest

from lane.config import GeometryConfig
from lane.geometry.horizon import estimate_geometry
from tests.synthetic import SyntheticRoad, draw_road

SIZES = [(640, 360), (1024, 368)]   # CarND-like and CULane-like (1640x590 scaled) aspect ratios
CFG = GeometryConfig()
HOOD_FRAC = 0.3                     # CULane's hood covers ~31 % of the frame
TOL_FRAC = 0.03                     # the hood row within 3 % of the height
CULANE_PITCH_RAD = 0.05            # VP above the centre (CULane: 0.44 of the height), the road well below it


def _soft_dark_band(frame: np.ndarray, *, top: int, floor: float, reflections: int = 0, seed: int = 0) -> np.ndarray:
    """Darken the frame from row ``top`` down to ``floor`` times its level, fading over the
    first third (a soft edge: a glossy hood near its edge mirrors the lit road above it),
    with ``reflections`` faint horizontal bands (lamps, the dashboard mirrored) in its upper
    half, so its own rows are about as edgy as its top edge, which does not stand out."""
    out = frame.astype(np.float32)
    h = frame.shape[0]
    rng = np.random.default_rng(seed)
    depth = (np.arange(top, h) - top) / max(1.0, h - top)
    gain = np.clip(1.0 - (1.0 - floor) * depth / 0.2, floor, 1.0)
    out[top:] *= gain[:, None, None]
    band = max(2, round(0.01 * h))
    for _ in range(reflections):
        r = int(rng.integers(top + (h - top) // 3, top + (h - top) // 2))
        out[r:r + band] += float(rng.uniform(12, 20))
    out[top:] += rng.normal(0.0, 2.0, out[top:].shape)
    return np.clip(out, 0, 255).astype(np.uint8)


def _night(frame: np.ndarray, spec: SyntheticRoad, *, sky_level: int = 12) -> np.ndarray:
    """The frame at night in the headlights: the road stays lit, everything above the
    horizon (sky, far field) is dark."""
    out = frame.copy()
    out[: round(spec.vanishing_point()[1]) + 2] = sky_level
    return out


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize("gain", [1.0, 0.3])   # as exposed, and ~1.7 stops darker: edges 0.3x as steep
def test_a_glossy_hood_mirroring_the_lit_road_is_found(w, h, gain):
    s = SyntheticRoad(width_px=w, height_px=h, supersample=1, road_bgr=(90, 95, 95), noise_sigma=2.0,
                      pitch_rad=CULANE_PITCH_RAD)
    top = round(h * (1.0 - HOOD_FRAC))
    frame = _soft_dark_band(_night(draw_road(s), s), top=top, floor=0.15, reflections=4)
    frame = (frame * gain).astype(np.uint8)
    g = estimate_geometry(frame, cfg=CFG)
    assert g.bottom_y == pytest.approx(top, abs=TOL_FRAC * h)


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize("night", [False, True])
@pytest.mark.parametrize("share", [0.55, 0.8])
def test_a_darker_stretch_of_road_to_the_bottom_is_not_a_hood(w, h, share, night):
    # darker asphalt (or dimmer headlight reach) from 70 % of the height down, fading in
    # softly: still road, lit to more than the unlit share of the road above it
    s = SyntheticRoad(width_px=w, height_px=h, supersample=1, road_bgr=(90, 95, 95), noise_sigma=2.0,
                      pitch_rad=CULANE_PITCH_RAD)
    top = round(h * (1.0 - HOOD_FRAC))
    frame = draw_road(s)
    frame = _soft_dark_band(_night(frame, s) if night else frame, top=top, floor=share, reflections=4)
    g = estimate_geometry(frame, cfg=CFG)
    assert g.bottom_y > 0.95 * h


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize("haze", [0.0, 0.45])
def test_no_line_is_drawn_on_a_glossy_hood(w, h, haze):
    from lane.pipeline import LanePipeline

    s = SyntheticRoad(width_px=w, height_px=h, supersample=1, road_bgr=(90, 95, 95), noise_sigma=2.0,
                      pitch_rad=CULANE_PITCH_RAD)
    top = round(h * (1.0 - HOOD_FRAC))
    frame = _soft_dark_band(_night(draw_road(s), s), top=top, floor=0.15, reflections=4)
    res = LanePipeline().process(_haze(frame, haze) if haze else frame)
    assert res.detected
    for line in (res.left, res.right):
        assert line.image_xy[:, 1].max() <= top + TOL_FRAC * h     # down to the hood edge, not over it


@pytest.mark.parametrize("w,h", SIZES)
def test_a_dark_hood_is_found_before_a_lit_edge_on_the_dashboard(w, h):
    s = SyntheticRoad(width_px=w, height_px=h, supersample=1, road_bgr=(90, 95, 95), noise_sigma=2.0,
                      pitch_rad=CULANE_PITCH_RAD)
    top = round(h * (1.0 - HOOD_FRAC))
    frame = draw_road(s).astype(np.float32)
    frame[top:] *= 0.2                                   # an unlit hood with a sharp top edge
    frame[round(h * 0.95):] += 35.0                      # a lit dashboard edge in the bottom band
    g = estimate_geometry(np.clip(frame, 0, 255).astype(np.uint8), cfg=CFG)
    assert g.bottom_y == pytest.approx(top, abs=TOL_FRAC * h)


@pytest.mark.parametrize("w,h", SIZES)
def test_in_daylight_a_shadow_reaching_a_dark_hood_is_not_taken_for_a_glossy_hood(w, h):
    # the same soft, unlit-looking band as the glossy hood, under a daylight sky: a tree's
    # shadow across the road down to the frame's bottom, not a hood mirroring a lit road
    s = SyntheticRoad(width_px=w, height_px=h, supersample=1, road_bgr=(90, 95, 95), noise_sigma=2.0,
                      pitch_rad=CULANE_PITCH_RAD)
    top = round(h * (1.0 - HOOD_FRAC))
    g = estimate_geometry(_soft_dark_band(draw_road(s), top=top, floor=0.15, reflections=4), cfg=CFG)
    assert g.bottom_y > 0.95 * h


def _haze(frame: np.ndarray, amount: float, airlight: float = 0.85) -> np.ndarray:
    """Fog / veiling glare as ``lane.evaluation.conditions`` makes it: a blend towards a bright grey."""
    return np.clip((1.0 - amount) * frame.astype(np.float32) + amount * 255.0 * airlight, 0, 255).round().astype(np.uint8)


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize("amount", [0.3, 0.6])   # haze lifts the dark hood to 0.75-0.9 of the road's level
@pytest.mark.parametrize("glossy", [False, True])
def test_under_haze_a_night_hood_is_still_found(w, h, amount, glossy):
    s = SyntheticRoad(width_px=w, height_px=h, supersample=1, road_bgr=(90, 95, 95), noise_sigma=2.0,
                      pitch_rad=CULANE_PITCH_RAD)
    top = round(h * (1.0 - HOOD_FRAC))
    night = _night(draw_road(s), s)
    if glossy:
        frame = _soft_dark_band(night, top=top, floor=0.15, reflections=4)
    else:                                                # an unlit hood with a sharp top edge
        frame = night.astype(np.float32)
        frame[top:] *= 0.2
    g = estimate_geometry(_haze(frame, amount), cfg=CFG)
    assert g.bottom_y == pytest.approx(top, abs=TOL_FRAC * h)


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize("night", [False, True])
def test_under_haze_a_darker_stretch_of_road_is_still_no_hood(w, h, night):
    s = SyntheticRoad(width_px=w, height_px=h, supersample=1, road_bgr=(90, 95, 95), noise_sigma=2.0,
                      pitch_rad=CULANE_PITCH_RAD)
    top = round(h * (1.0 - HOOD_FRAC))
    frame = draw_road(s)
    frame = _soft_dark_band(_night(frame, s) if night else frame, top=top, floor=0.55, reflections=4)
    g = estimate_geometry(_haze(frame, 0.45), cfg=CFG)
    assert g.bottom_y > 0.95 * h
