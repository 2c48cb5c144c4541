"""The marking mask keeps paint-wide bright runs and rejects wide bright areas."""

from __future__ import annotations

import numpy as np

from lane.config import ThresholdConfig
from lane.threshold import lane_mask

CFG = ThresholdConfig()
M_PER_PX = 0.05


def road(h=200, w=180, grey=90):
    rng = np.random.default_rng(3)
    img = np.full((h, w, 3), grey, np.float32) + rng.normal(0, 3, (h, w, 1))
    return img


def test_white_and_yellow_markings_pass_wide_bright_areas_do_not():
    img = road()
    img[:, 40:43] = 220                       # 15 cm white line
    img[:, 140:143] = (40, 190, 230)          # 15 cm yellow line (BGR)
    img[:, 80:120] = 200                      # 2 m wide bright patch (concrete, a car)
    mask = lane_mask(np.clip(img, 0, 255).astype(np.uint8), cfg=CFG, m_per_px=M_PER_PX)
    assert mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
    cols = (mask > 0).mean(axis=0)
    assert cols[40:43].max() > 0.9 and cols[140:143].max() > 0.9
    assert cols[84:116].max() < 0.05          # the inside of the wide patch is never paint
    assert cols[:30].max() < 0.05             # plain road is not paint


def test_yellow_on_bright_concrete():
    img = road(grey=170)
    img[:, 60:63] = (60, 185, 205)            # yellow with little lightness contrast
    mask = lane_mask(np.clip(img, 0, 255).astype(np.uint8), cfg=CFG, m_per_px=M_PER_PX)
    assert (mask[:, 59:64] > 0).any(axis=1).mean() > 0.9


def test_shadow_edges_are_not_paint():
    img = road(grey=120)
    img[:, :90] *= 0.4                        # a hard shadow edge down the middle
    mask = lane_mask(np.clip(img, 0, 255).astype(np.uint8), cfg=CFG, m_per_px=M_PER_PX)
    assert (mask > 0).mean() < 0.01


def test_low_contrast_worn_paint_still_passes():
    img = road(grey=100)
    img[:, 50:53] = 125                       # worn paint, +25 grey levels
    mask = lane_mask(np.clip(img, 0, 255).astype(np.uint8), cfg=CFG, m_per_px=M_PER_PX)
    assert (mask[:, 49:54] > 0).any(axis=1).mean() > 0.8


def test_joint_mask_finds_thin_dark_lines_on_concrete_only():
    from lane.threshold import joint_mask

    concrete = road(grey=160)
    concrete[:, 70:72] = 135                  # a slab joint, 10 cm, 25 levels darker
    asphalt = road(grey=80)
    asphalt[:, 70:72] = 55                    # a tar seam on asphalt is not a lane cue
    got = joint_mask(np.clip(concrete, 0, 255).astype(np.uint8), cfg=CFG, m_per_px=M_PER_PX)
    assert (got[:, 68:74] > 0).any(axis=1).mean() > 0.8
    assert (got[:, :60] > 0).mean() < 0.01
    none = joint_mask(np.clip(asphalt, 0, 255).astype(np.uint8), cfg=CFG, m_per_px=M_PER_PX)
    assert (none > 0).mean() < 0.01


def test_sparse_cues_are_dropped_when_they_light_everything():
    from lane.threshold import sparse_cue_mask

    noise = np.random.default_rng(5).integers(0, 256, (200, 180, 3), dtype=np.uint8)
    assert not sparse_cue_mask(noise, cfg=CFG, m_per_px=M_PER_PX).any()
    img = road(grey=150)
    for y in range(0, 200, 24):               # 10 cm dots every 1.2 m
        img[y:y + 2, 60:62] = 230
    got = sparse_cue_mask(np.clip(img, 0, 255).astype(np.uint8), cfg=CFG, m_per_px=M_PER_PX)
    assert (got[:, 58:64] > 0).any(axis=1).sum() >= 8 * 2 - 2
