"""Marking evidence under haze: relative contrast is counted from the frame's lifted black level."""

from __future__ import annotations

import numpy as np
import pytest

from lane.config import ThresholdConfig
from lane.markings.threshold import haze_black, thin_cues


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
