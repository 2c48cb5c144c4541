"""Marking evidence that follows the exposure: haze (contrast counted from the lifted black level)
and over-exposure (the texture floor capped by the headroom left to saturation, and paint that
has vanished from the gray found in the darkest colour channel)."""

from __future__ import annotations

import dataclasses
import functools

import cv2
import numpy as np
import pytest

from lane.config import ThresholdConfig
from lane.io.yuv import I420Frame, colour_features, darkest_channel, darkest_drop, yellowness, yuv_darkest, yuv_features
from lane.markings.threshold import haze_black, lane_mask, marking_mask, thin_cues


def _dotted_strip(px_per_m: float, *, haze: float, seed: int = 0) -> tuple[np.ndarray, list[int]]:
    """A concrete strip (level 150, texture sd 3) with a column of 10 cm dots 30 levels
    brighter and a dark patch (a tyre shadow, level 20), hazed as the condition suite does."""
    rng = np.random.default_rng(seed)
    h, w = 60, round(4.0 * px_per_m)
    road = 150.0 + 3.0 * rng.standard_normal((h, w))
    x0 = w // 2
    dot = round(0.10 * px_per_m)
    rows = list(range(5, h - 6, 15))
    for y in rows:
        road[y:y + 5, x0:x0 + dot] += 30.0
    road[:, : round(0.3 * px_per_m)] = 20.0
    hazed = (1.0 - haze) * road + haze * 217.0
    return np.clip(np.round(hazed), 0, 255).astype(np.uint8), rows


@pytest.mark.parametrize("px_per_m", [60.0, 120.0])          # two scales: a far and a near band
def test_hazed_dots_are_found_from_the_lifted_black(px_per_m: float):
    cfg = ThresholdConfig()
    light, rows = _dotted_strip(px_per_m, haze=0.45)
    black = float(np.percentile(light, 0.5))
    bright = float(np.percentile(light, 99.5))
    lifted = haze_black(black, bright, cfg=cfg)
    assert lifted == pytest.approx(black)                    # black / bright ~0.5: haze, fully counted
    with_black, _ = thin_cues(light, cfg=cfg, px_per_m=px_per_m, bright_ref=bright, black_ref=lifted)
    without, _ = thin_cues(light, cfg=cfg, px_per_m=px_per_m, bright_ref=bright, black_ref=0.0)
    x0 = light.shape[1] // 2
    hit = [bool(with_black[y:y + 5, x0 - 2:x0 + round(0.1 * px_per_m) + 2].any()) for y in rows]
    assert all(hit), hit
    assert not without.any()                                  # the level-relative test alone loses them
    # never the texture: nothing lights away from the dots (a 0.2 m margin)
    off = with_black.copy()
    off[:, x0 - round(0.2 * px_per_m):x0 + round(0.3 * px_per_m)] = 0
    assert not off.any()


def test_clear_frames_keep_no_black_level():
    cfg = ThresholdConfig()
    clear, _ = _dotted_strip(100.0, haze=0.0)
    black, bright = float(np.percentile(clear, 0.5)), float(np.percentile(clear, 99.5))
    assert black / bright < cfg.haze_black_ratio[0]
    assert haze_black(black, bright, cfg=cfg) == 0.0
    # and the ramp is continuous: no frame sits on an edge (steps of 0.005 in black / bright
    # move the black level by at most 5 levels of 200, where a switch would jump by ~70)
    lo, hi = cfg.haze_black_ratio
    vals = [haze_black(r * 200.0, 200.0, cfg=cfg) for r in np.linspace(lo - 0.05, hi + 0.05, 41)]
    assert max(np.abs(np.diff(vals))) <= 5.0


def _half_clipped_road(m_per_px: float, *, asphalt_sd: float, concrete: float, seed: int = 0
                       ) -> tuple[np.ndarray, int, int]:
    """A grey bird's-eye view 8 m wide: rough asphalt (level 120, texture sd ``asphalt_sd``) on
    the left half, over-exposed concrete (``concrete``, sd 2) on the right, where a 15 cm line
    is clipped at 255."""
    rng = np.random.default_rng(seed)
    h, w = round(20.0 / m_per_px), round(8.0 / m_per_px)
    view = np.empty((h, w), np.float64)
    view[:, : w // 2] = 120.0 + asphalt_sd * rng.standard_normal((h, w // 2))
    view[:, w // 2:] = concrete + 2.0 * rng.standard_normal((h, w - w // 2))
    x0, width = round(0.75 * w), max(1, round(0.15 / m_per_px))
    view[:, x0:x0 + width] = 255.0
    return np.clip(np.round(view), 0, 255).astype(np.uint8), x0, width


def _clipped_view(m_per_px: float, seed: int = 0) -> tuple[np.ndarray, int, int]:
    """Asphalt with texture sd 6 beside concrete at 240: the clipped line 15 levels above it."""
    return _half_clipped_road(m_per_px, asphalt_sd=6.0, concrete=240.0, seed=seed)


@pytest.mark.parametrize("m_per_px", [0.05, 0.025])             # two view resolutions
def test_clipped_paint_on_bright_concrete_is_a_marking(m_per_px: float):
    cfg = ThresholdConfig()
    light, x0, width = _clipped_view(m_per_px)
    yel = np.zeros_like(light)
    mask = marking_mask(light, yel, cfg=cfg, m_per_px=m_per_px)
    rows = (mask[:, x0 - 1:x0 + width + 1] > 0).any(axis=1)
    assert rows.mean() >= 0.9, rows.mean()                      # the line, on (nearly) every row
    off = mask.copy()
    off[:, x0 - round(0.3 / m_per_px):x0 + width + round(0.3 / m_per_px)] = 0
    assert np.count_nonzero(off) <= 0.002 * off.size            # the textures: (almost) nothing


def test_the_cap_spares_the_texture_of_normal_roads():
    """On a road far from saturation the floor is the texture's, as before: a line 15 levels
    above rough asphalt (texture sd 6) is not told from its texture."""
    cfg = ThresholdConfig()
    light, x0, width = _clipped_view(0.05)
    light = light.copy()
    light[:, light.shape[1] // 2:] = light[:, : light.shape[1] - light.shape[1] // 2]   # asphalt everywhere
    light[:, x0:x0 + width] = np.clip(light[:, x0:x0 + width].astype(int) + 15, 0, 255).astype(np.uint8)
    mask = marking_mask(light, np.zeros_like(light), cfg=cfg, m_per_px=0.05)
    assert (mask[:, x0:x0 + width] > 0).any(axis=1).mean() < 0.3


def _over_exposed_view(m_per_px: float, seed: int = 0) -> tuple[np.ndarray, int, int, int]:
    """A BGR bird's-eye view 8 m wide, half of it over-exposed (a partial clip): rough neutral
    asphalt (120, sd 6 per channel) with a white line 40 levels above it on the left; on the
    right, concrete lit off-white and nearly clipped (B, G, R = 228, 254, 250, gray ~250,
    sd 2 per channel) with a neutral 15 cm line clipped at 255: about 5 gray levels above
    the road (below the 8-level floor), 27 in blue."""
    rng = np.random.default_rng(seed)
    h, w = round(20.0 / m_per_px), round(8.0 / m_per_px)
    view = np.empty((h, w, 3), np.float64)
    view[:, : w // 2] = 120.0 + 6.0 * rng.standard_normal((h, w // 2, 3))
    view[:, w // 2:] = np.array([228.0, 254.0, 250.0]) + 2.0 * rng.standard_normal((h, w - w // 2, 3))
    width = max(1, round(0.15 / m_per_px))
    x_dark, x_clip = round(0.25 * w), round(0.75 * w)
    view[:, x_dark:x_dark + width] += 40.0
    view[:, x_clip:x_clip + width] = 255.0
    return np.clip(np.round(view), 0, 255).astype(np.uint8), x_dark, x_clip, width


def _rows_found(mask: np.ndarray, x0: int, width: int) -> float:
    return float((mask[:, x0 - 1:x0 + width + 1] > 0).any(axis=1).mean())


@pytest.mark.parametrize("m_per_px", [0.05, 0.025])             # two view resolutions
def test_paint_clipped_in_the_gray_is_found_in_the_darkest_channel(m_per_px: float):
    cfg = ThresholdConfig()
    view, x_dark, x_clip, width = _over_exposed_view(m_per_px)
    gray_only = marking_mask(*colour_features(view), cfg=cfg, m_per_px=m_per_px)
    mask = lane_mask(view, cfg=cfg, m_per_px=m_per_px)           # with the darkest channel
    assert _rows_found(gray_only, x_clip, width) < 0.3           # the gray has lost it
    assert _rows_found(mask, x_clip, width) >= 0.9               # the blue channel has not
    assert _rows_found(mask, x_dark, width) >= 0.9               # the unclipped half as before
    off = mask.copy()
    for x0 in (x_dark, x_clip):
        off[:, x0 - round(0.3 / m_per_px):x0 + width + round(0.3 / m_per_px)] = 0
    assert np.count_nonzero(off) <= 0.002 * off.size            # colour noise is no paint


def test_neutral_clipped_road_gains_nothing_from_the_darkest_channel():
    """Grey (neutral) pixels have darkest == gray: over-exposed grey noise and a neutral road
    get exactly the gray's mask (no second chance for texture to pass)."""
    cfg = ThresholdConfig()
    rng = np.random.default_rng(5)
    grey = rng.integers(200, 256, (400, 160), dtype=np.uint8)
    view = np.repeat(grey[:, :, None], 3, axis=2)
    np.testing.assert_array_equal(darkest_channel(view), colour_features(view)[0])
    with_darkest = lane_mask(view, cfg=cfg, m_per_px=0.05)
    np.testing.assert_array_equal(with_darkest, marking_mask(*colour_features(view), cfg=cfg, m_per_px=0.05))


def test_the_darkest_channel_from_the_planes_matches_the_bgr_one():
    """The video path (I420 planes) sees the same darkest channel and the same clipped line."""
    view, _, x_clip, width = _over_exposed_view(0.05)
    frame = I420Frame.from_bgr(view)
    h, w = view.shape[:2]
    drop = cv2.resize(darkest_drop(frame.u, frame.v), (w, h), interpolation=cv2.INTER_NEAREST)
    from_planes = yuv_darkest(frame.y, drop)
    from_bgr = darkest_channel(frame.to_bgr())
    assert np.percentile(np.abs(from_planes.astype(int) - from_bgr), 99) <= 1.0   # rounding only
    yel = cv2.resize(yellowness(frame.u, frame.v), (w, h), interpolation=cv2.INTER_NEAREST)
    mask = marking_mask(*yuv_features(frame.y, yel), from_planes, cfg=ThresholdConfig(), m_per_px=0.05)
    assert _rows_found(mask, x_clip, width) >= 0.9


def _thin_clipped_dash_view(m_per_px: float, seed: int = 0) -> tuple[np.ndarray, int, int]:
    """A neutral BGR view: asphalt with texture sd 8 (the texture floor: high) beside concrete
    at 230, whose 15 cm dash clipped at 255 is only 2 px wide at this scale: ``colour_features``'
    3-px smoothing pulls it to ~247, under ``ridge_clip_level``, as on TuSimple 1521 at +1.5 stops."""
    grey, x0, width = _half_clipped_road(m_per_px, asphalt_sd=8.0, concrete=230.0, seed=seed)
    return np.repeat(grey[:, :, None], 3, axis=2), x0, width


def test_a_dash_clipped_before_the_smoothing_gets_the_capped_floor():
    """The clip test reads the gray before the smoothing: a thin dash at 255 is clipped paint
    even where the smoothed gray reads below ``ridge_clip_level`` (neutral, so the darkest
    channel adds nothing)."""
    cfg = ThresholdConfig()
    m_per_px = 0.075                                             # a 15 cm dash: 2 px
    view, x0, width = _thin_clipped_dash_view(m_per_px)
    light, yel = colour_features(view)
    assert light[:, x0:x0 + width].max() < cfg.ridge_clip_level  # smoothed: no longer "clipped"
    smoothed_only = marking_mask(light, yel, functools.partial(darkest_channel, view), cfg=cfg, m_per_px=m_per_px)
    mask = lane_mask(view, cfg=cfg, m_per_px=m_per_px)           # with the unsmoothed gray
    assert _rows_found(smoothed_only, x0, width) < 0.3           # the asphalt's floor holds it back
    assert _rows_found(mask, x0, width) >= 0.9
    off = mask.copy()
    off[:, x0 - round(0.3 / m_per_px):x0 + width + round(0.3 / m_per_px)] = 0
    assert np.count_nonzero(off) <= 0.002 * off.size            # the textures: (almost) nothing


@pytest.mark.parametrize("m_per_px", [0.05, 0.025])             # two view resolutions
def test_a_clipped_strip_lights_no_specks(m_per_px: float):
    """Over-exposed concrete clipped in a strip (level ~250, noise clipped at 255) leaves paint
    no room to stand out: its noise dips beside clipped pixels pass the capped margins in
    specks unless the road's level must leave room for the minimal contrast."""
    cfg = ThresholdConfig()
    light, _, _ = _half_clipped_road(m_per_px, asphalt_sd=6.0, concrete=250.0)
    rng = np.random.default_rng(1)
    half = light.shape[1] // 2
    # JPEG noise of the frame, stretched along the road by the warp: runs of ~0.3 m
    run = round(0.3 / m_per_px)
    cells = rng.standard_normal((light.shape[0] // run + 1, light.shape[1] - half))
    strip = 250.0 + 6.0 * np.repeat(cells, run, axis=0)[: light.shape[0]]
    light[:, half:] = np.clip(np.round(strip), 0, 255).astype(np.uint8)   # no line: the strip alone
    yel = np.zeros_like(light)
    on_strip = marking_mask(light, yel, cfg=cfg, m_per_px=m_per_px)[:, half + 8:]
    assert np.count_nonzero(on_strip) <= 0.002 * on_strip.size
    without = marking_mask(light, yel, cfg=dataclasses.replace(cfg, clip_room_contrasts=0.0), m_per_px=m_per_px)
    assert np.count_nonzero(without[:, half + 8:]) > 0.002 * on_strip.size   # the specks the rule keeps out
