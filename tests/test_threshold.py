"""The marking mask keeps paint-wide bright runs and rejects wide bright areas."""

from __future__ import annotations

import numpy as np
import pytest

from lane.config import ThresholdConfig
from lane.markings.threshold import lane_mask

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


def test_thin_cues_find_joints_and_dots_but_not_tyre_tracks():
    from lane.markings.threshold import thin_cues

    px_per_m = 60.0                           # a near-field band of a 1280 px frame: 10 cm = 6 px
    concrete = road(h=40, w=600, grey=160)[..., 0]
    concrete[:, 100:102] = 130                # a slab joint, 3 cm, 30 levels darker
    concrete[:, 300:336] -= 30                # a tyre track: a 0.6 m dark band
    concrete[10:16, 450:456] = 230            # one raised dot
    dots, joints = thin_cues(np.clip(concrete, 0, 255).astype(np.uint8), cfg=CFG, px_per_m=px_per_m)
    assert (joints[:, 99:103] > 0).any(axis=1).mean() > 0.8
    assert not joints[:, 290:346].any()
    assert dots[10:16, 449:457].any()
    assert not dots[20:, 400:500].any()
    asphalt = road(h=40, w=600, grey=80)[..., 0]
    asphalt[:, 100:102] = 50                  # a tar seam on asphalt is not a lane cue
    _, none = thin_cues(np.clip(asphalt, 0, 255).astype(np.uint8), cfg=CFG, px_per_m=px_per_m)
    assert not none.any()


def test_dots_found_in_the_frame_land_on_their_lines_in_the_bird_eye_view():
    from lane.config import GeometryConfig
    from lane.geometry.road import build_geometry
    from lane.markings.cues import sparse_cues_bev
    from tests.synthetic import SyntheticRoad, draw_road

    spec = SyntheticRoad(left_style="dots", right_style="dots", left_colour="white", neighbour_lines=False,
                         road_bgr=(150, 155, 155), supersample=1)
    g = build_geometry((spec.width_px, spec.height_px), spec.vanishing_point(), cfg=GeometryConfig(),
                       bottom_y=spec.height_px - 1.0, lane_width_px=spec.bottom_lane_width_px())
    frame = draw_road(spec)
    got = sparse_cues_bev(frame, g, cfg=CFG)
    half = 0.5 * spec.lane_width_m / g.m_per_px
    near = slice(int(0.7 * g.bev_size[1]), None)   # the near road: 9 m, ~7 dots a side
    for x in (g.camera_x_px - half, g.camera_x_px + half):
        cols = slice(round(x) - 3, round(x) + 4)
        assert (got[near, cols] > 0).any(axis=1).sum() >= 6       # ~one dot per 1.2 m, each 2 rows
    noise = np.random.default_rng(5).integers(0, 256, frame.shape, dtype=np.uint8)
    # noise raises the frame's own contrast floor, so almost nothing passes (a road's dots and
    # joints light ~0.5 % of the view; noise < 0.1 %); what would light everything is dropped
    # by the fill rule
    assert np.count_nonzero(sparse_cues_bev(noise, g, cfg=CFG)) <= 1e-3 * g.bev_size[0] * g.bev_size[1]


def test_weak_dots_count_only_in_rows_along_the_road():
    # Blurred frames: dots below the usual contrast are kept only in rows along the road.
    # A row of 6 dots (10 cm, 1.2 m apart) in one bird's-eye column and 40 specks scattered at
    # random (seed 3) over the rest of the view: the row is kept whole, and specks that happen
    # to line up stay rare (at most 4 of 40 kept; 0-1 expected).
    from lane.markings.cues import _in_rows

    m_per_px = 0.05
    mask = np.zeros((600, 185), np.uint8)
    for k in range(6):
        y = 100 + round(k * 1.2 / m_per_px)
        mask[y:y + 2, 60] = 255
    rng = np.random.default_rng(3)
    specks = [(int(rng.integers(0, 598)), int(rng.integers(80, 185))) for _ in range(40)]
    for y, x in specks:
        mask[y:y + 2, x] = 255
    kept = _in_rows(mask, cfg=CFG, m_per_px=m_per_px)
    assert np.count_nonzero(kept[:, 60]) == 12                      # all six dots, 2 rows each
    assert sum(bool(kept[y, x]) for y, x in specks) <= 4
    # three dots are no row (dot_row_min 4): nothing is kept
    few = np.zeros_like(mask)
    few[100:102, 60] = few[124:126, 60] = few[148:150, 60] = 255
    assert not _in_rows(few, cfg=CFG, m_per_px=m_per_px).any()


# --- contrast relative to the road of the frame (issue 10) ------------------------------------


def _with_line(grey: float, contrast: float, noise: float = 3.0) -> np.ndarray:
    rng = np.random.default_rng(11)
    img = np.full((200, 180, 3), grey, np.float32) + rng.normal(0, noise, (200, 180, 1))
    img[:, 50:53] += contrast
    return np.clip(img, 0, 255).astype(np.uint8)


def _found(mask: np.ndarray) -> float:
    return float((mask[:, 49:54] > 0).any(axis=1).mean())


def test_worn_paint_is_found_when_the_whole_frame_is_darker():
    # the low-contrast line of test_low_contrast_worn_paint_still_passes under an exposure 0.45x:
    # +11 on a road at 45; a fixed 14-level floor loses it, the road's own texture (sd 1.4) does not
    dark = _with_line(45, 11, noise=1.4)
    assert _found(lane_mask(dark, cfg=CFG, m_per_px=M_PER_PX)) > 0.9
    assert (lane_mask(dark, cfg=CFG, m_per_px=M_PER_PX)[:, :40] > 0).mean() < 0.01


def test_noisier_road_needs_more_contrast():
    # the same +11 line on a road whose texture is 4x rougher is not told apart from it
    rough = _with_line(45, 11, noise=6.0)
    mask = lane_mask(rough, cfg=CFG, m_per_px=M_PER_PX)
    assert (mask[:, :40] > 0).mean() < 0.01          # texture alone never becomes paint
    assert _found(mask) < 0.5


def test_saturated_paint_on_an_over_exposed_road_passes():
    # road at 235, paint clipped at 255: +20 is below 12 % of the level (28) but half the headroom
    mask = lane_mask(_with_line(235, 30, noise=1.5), cfg=CFG, m_per_px=M_PER_PX)
    assert _found(mask) > 0.9
    assert (mask[:, :40] > 0).mean() < 0.01


def test_edge_blur_is_measured_and_noise_never_reads_as_blur():
    """The blur estimate recovers a known Gaussian blur (plus the 5x5 pre-blur Canny sees,
    sigma 1.1) within 15 %, and noise makes a frame read sharper, never blurrier."""
    import cv2

    from lane.geometry.horizon import edge_blur_px

    img = np.full((200, 400), 90, np.uint8)
    for x0 in range(0, 400, 40):
        img[:, x0:x0 + 20] = 200
    rng = np.random.default_rng(0)
    for sigma in (2.0, 3.0, 4.0):
        blurred = cv2.GaussianBlur(img, (0, 0), sigma)
        assert abs(edge_blur_px(blurred) - np.hypot(sigma, 1.1)) < 0.15 * np.hypot(sigma, 1.1)
        noisy = np.clip(blurred + rng.normal(0, 8, blurred.shape), 0, 255).astype(np.uint8)
        assert edge_blur_px(noisy) <= edge_blur_px(blurred) + 0.05


def test_blurred_dots_found_when_the_blur_is_known():
    """A row of 10 cm dots blurred by sigma 4 px keeps too little of its contrast for the
    sharp-frame test; told the blur, the dots are found again, and nothing beside them."""
    import cv2

    from lane.markings.threshold import thin_cues

    rng = np.random.default_rng(1)
    road = np.clip(150 + rng.normal(0, 2, (120, 300)), 0, 255).astype(np.uint8)
    for y in range(5, 120, 20):
        cv2.circle(road, (150, y), 4, 200, -1)
    road = cv2.GaussianBlur(road, (0, 0), 4.0)
    cfg = ThresholdConfig()
    sharp, _ = thin_cues(road, cfg=cfg, px_per_m=90.0)
    told, _ = thin_cues(road, cfg=cfg, px_per_m=90.0, blur_px=4.0, sharp_px=1.5)
    on = slice(140, 161)
    assert np.count_nonzero(told[:, on]) > 4 * max(np.count_nonzero(sharp[:, on]), 1)
    assert np.count_nonzero(told) == np.count_nonzero(told[:, on])


def test_pixel_noise_is_measured_and_marks_never_read_as_noise():
    """``noise_sigma`` recovers white noise's sd within 15 %; a clean frame full of edges,
    lines and dots reads below 1 level."""
    import cv2

    from lane.markings.threshold import noise_sigma

    clean = np.full((240, 400), 120, np.uint8)
    for x0 in range(0, 400, 50):
        cv2.line(clean, (x0, 0), (x0 + 60, 239), 200, 4)     # slanted lines, as in the frame
    for y in range(10, 240, 25):
        cv2.circle(clean, (30, y), 4, 230, -1)
    clean[120:, :] = cv2.subtract(clean[120:, :], 40)         # a wide shadow edge
    assert noise_sigma(clean) < 1.0
    rng = np.random.default_rng(2)
    for sd in (3.0, 6.0, 10.0):
        noisy = np.clip(clean + rng.normal(0, sd, clean.shape), 0, 255).astype(np.uint8)
        assert abs(noise_sigma(noisy) - sd) < 0.15 * sd


@pytest.mark.parametrize("w,h", [(400, 240), (800, 480)])
def test_a_noisy_frame_is_denoised_and_a_clean_one_left_as_it_is(w, h):
    """``denoised_frame`` returns a clean frame itself; a frame with sensor noise (sd 10)
    comes back of the same kind with its noise cut by well over half and its lines kept."""
    import cv2

    from lane.io.frames import BgrFrame
    from lane.io.yuv import I420Frame
    from lane.markings.threshold import denoised_frame, noise_sigma

    cfg = ThresholdConfig()
    clean = np.full((h, w, 3), 90, np.uint8)
    for x0 in range(0, w, w // 8):
        cv2.line(clean, (x0, 0), (x0 + w // 7, h - 1), (200, 200, 200), 4)
    frame = BgrFrame(clean)
    assert denoised_frame(frame, cfg=cfg) is frame
    rng = np.random.default_rng(5)
    noisy = np.clip(clean + rng.normal(0, 10, clean.shape), 0, 255).astype(np.uint8)
    for kind in (BgrFrame, I420Frame.from_bgr):
        before = kind(noisy)
        after = denoised_frame(before, cfg=cfg)
        assert type(after) is type(before) and after.size == before.size
        assert noise_sigma(after.gray(0)) < 0.5 * noise_sigma(before.gray(0))
        line = after.gray(0)[h // 2, :].astype(np.float32)
        assert line.max() - np.median(line) > 80      # the 4 px lines keep most of their 110 levels


def test_noisy_dots_found_when_the_noise_is_known():
    """Raised dots under sensor noise sd 10 are lost to the texture floor the noise raises;
    told the noise, the strip is averaged along its rows and the dots are found again,
    with nothing off their line."""
    import cv2

    from lane.markings.threshold import noise_sigma, thin_cues

    rng = np.random.default_rng(4)
    road = np.full((160, 300), 150, np.uint8)
    for y in range(6, 160, 16):
        cv2.circle(road, (150, y), 4, 185, -1)                # 10 cm dots at 90 px/m, +35
    noisy = np.clip(road + rng.normal(0, 10, road.shape), 0, 255).astype(np.uint8)
    plain, _ = thin_cues(noisy, cfg=CFG, px_per_m=90.0)
    told, _ = thin_cues(noisy, cfg=CFG, px_per_m=90.0, noise_sd=noise_sigma(noisy))
    on = slice(140, 161)
    assert np.count_nonzero(told[:, on]) > 2 * max(np.count_nonzero(plain[:, on]), 1)
    assert np.count_nonzero(told) - np.count_nonzero(told[:, on]) <= 0.05 * np.count_nonzero(told[:, on])
    clean, _ = thin_cues(road, cfg=CFG, px_per_m=90.0, noise_sd=noise_sigma(road))
    assert np.array_equal(clean, thin_cues(road, cfg=CFG, px_per_m=90.0)[0])   # a clean strip is left alone


# --- night: the relative margin follows the light (issue 10, CULane 00810) ---------------------


def _gray_mask(img: np.ndarray, night: float) -> np.ndarray:
    from lane.markings.threshold import marking_mask, night_config

    light = img[..., 0].copy()
    return marking_mask(light, np.zeros_like(light), cfg=night_config(CFG, night), m_per_px=M_PER_PX)


def test_at_night_worn_paint_below_the_daylight_margin_is_found_and_texture_is_not():
    # A lit road at 150 with worn paint +13 (8.7 %: under the daylight 12 % = 18 levels, over
    # the night 6 % = 9 and over 4x the texture of a road of sd 1.0, about 2 levels).
    worn = _with_line(150, 13, noise=1.0)
    assert _found(_gray_mask(worn, night=0.0)) < 0.1
    at_night = _gray_mask(worn, night=1.0)
    assert _found(at_night) > 0.9
    assert (at_night[:, :40] > 0).mean() < 0.01           # the road beside it stays road
    # the texture floor is kept: on a rough road (sd 6) the same line is not told apart
    rough = _gray_mask(_with_line(150, 13, noise=6.0), night=1.0)
    assert (rough[:, :40] > 0).mean() < 0.01
    assert _found(rough) < 0.5


def test_night_share_tells_a_lit_road_in_the_dark_from_daylight():
    from lane.io.frames import as_frame, coarse_gray
    from lane.markings.threshold import night_share
    from tests.nightscenes import night_road
    from tests.synthetic import SyntheticRoad, draw_road

    for w, h in ((640, 360), (1024, 368)):
        day = draw_road(SyntheticRoad(width_px=w, height_px=h, supersample=1))
        night = draw_road(night_road(width_px=w, height_px=h, supersample=1))
        # haze lifts every level towards the airlight: counted from the lifted black, still night
        hazed = (0.55 * night + 0.45 * 217).astype(np.uint8)
        for frame, want in ((day, 0.0), (night, 1.0), (hazed, 1.0), ((day * 0.35).astype(np.uint8), 0.0)):
            assert night_share(coarse_gray(as_frame(frame), 4), 1.0, cfg=CFG) == want


def test_an_over_exposed_frame_is_seen_in_its_least_clipped_channel():
    """``least_clipped_frame``: on a frame whose road has clipped in the gray (a warm-tinted
    road, red and green at 255, blue lower) the white paint, clipped in every channel, stands
    out again by the blue's room below 255; a frame that is not clipped comes back itself,
    BGR or I420 alike."""
    import cv2

    from lane.io.frames import BgrFrame
    from lane.io.yuv import I420Frame
    from lane.markings.threshold import clip_share, least_clipped_frame

    cfg = ThresholdConfig()
    h, w = 240, 400
    road = np.zeros((h, w, 3), np.uint8)
    road[:] = (215, 255, 255)                                   # B, G, R: gray ~250, clipped
    road[: int(0.4 * h)] = (240, 200, 150)                      # sky, not counted
    for x in (120, 280):
        cv2.line(road, (x, int(0.4 * h)), (x, h - 1), (255, 255, 255), 6)
    frame = BgrFrame(road)
    assert clip_share(frame, cfg=cfg) > 0.9
    gray = cv2.cvtColor(road, cv2.COLOR_BGR2GRAY)
    assert int(gray[h - 10, 120]) - int(gray[h - 10, 200]) <= 6             # no contrast left in the gray
    for kind in (BgrFrame, I420Frame.from_bgr):
        seen = least_clipped_frame(kind(road), cfg=cfg)
        assert seen.size == (w, h)
        row = seen.gray(0)[h - 10].astype(int)
        assert row[120] - row[200] > 30 and row[280] - row[200] > 30      # the paint stands out again
    calm = road.copy()
    calm[int(0.4 * h):] = (120, 130, 140)                       # the same frame, exposed right
    for kind in (BgrFrame, I420Frame.from_bgr):
        f = kind(calm)
        assert least_clipped_frame(f, cfg=cfg) is f


@pytest.mark.parametrize("foot_px", [1.0, 2.0])
def test_a_blurred_line_is_found_when_its_spread_is_sampled_past(foot_px):
    """A 15 cm line blurred by 3 view px (a far row of a defocused frame: the frame's blur
    ``3 * foot_px`` px over ``foot_px`` frame px per view px) is a wide, low ridge whose
    sides the sharp test samples on the ridge itself; told the blur's spread
    (``paint_spread_px``), the test samples the road beyond it and finds the line, and
    nothing beside it."""
    import cv2

    from lane.io.yuv import colour_features
    from lane.markings.threshold import marking_mask, paint_spread_px

    rng = np.random.default_rng(3)
    img = np.full((200, 180), 90, np.float32) + rng.normal(0, 3, (200, 180))
    img[:, 90:93] += 60
    img = cv2.GaussianBlur(img, (0, 0), sigmaX=3.0, sigmaY=0.5)
    bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    light, yel = colour_features(bgr)
    sharp_px = 1.5 * foot_px
    spread = paint_spread_px(np.full(200, foot_px), float(np.hypot(3.0 * foot_px, sharp_px)), sharp_px)
    assert paint_spread_px(np.full(200, foot_px), sharp_px, sharp_px) is None      # a sharp frame: as before
    plain = marking_mask(light, yel, cfg=CFG, m_per_px=M_PER_PX)
    told = marking_mask(light, yel, cfg=CFG, m_per_px=M_PER_PX, spread_px=spread)
    on = (slice(None), slice(85, 98))
    assert (plain[on] > 0).any(axis=1).mean() < 0.1                 # measured 0
    assert (told[on] > 0).any(axis=1).mean() > 0.9                  # measured 1
    assert (told[:, :75] > 0).mean() < 0.01 and (told[:, 110:] > 0).mean() < 0.01


def test_frame_statistics_from_one_histogram_match_numpy_and_the_clipped_floor_truncates():
    """Several quantiles of one grid from one histogram (``quantiles_u8``), a masked grid's
    and ``view_black``'s shared grid give numpy's figures; the capped texture floor sets
    unclipped pixels to the floor as a uint8 array stores it (truncated)."""
    import cv2

    from lane.markings import threshold as th

    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (120, 90), dtype=np.uint8)
    valid = rng.random((120, 90)) < 0.7
    for step in (1, 2, 4):
        grid, keep = image[::step, ::2] if step > 1 else image, valid[::step, ::2] if step > 1 else valid
        for q in (0.02, 0.5, 0.95):
            want = float(np.searchsorted(np.cumsum(np.bincount(grid[keep], minlength=256)), q * keep.sum()))
            assert th.percentile_u8(image, q, valid, step=step) == want
        assert th.quantiles_u8(image, (0.02, 0.5), step=step) == (th.percentile_u8(image, 0.02, step=step),
                                                                  th.percentile_u8(image, 0.5, step=step))
    cfg = ThresholdConfig()
    level = np.full((40, 30), 250, np.uint8)
    light = rng.integers(200, 256, (40, 30), dtype=np.uint8)
    floor = 12.7
    capped = th._saturating_floor(light, level, floor, cfg=cfg)
    unclipped = light < cfg.ridge_clip_level
    cap = cv2.max(cv2.convertScaleAbs(cv2.bitwise_not(level), alpha=cfg.ridge_headroom), float(cfg.ridge_min_contrast))
    assert np.all(capped[unclipped] == 12) and np.array_equal(capped[~unclipped], cv2.min(cap, floor)[~unclipped])


def test_a_texture_floor_above_255_is_no_crash():
    """A bright, very noisy view: the texture floor (4 x a texture of 64) passes 255 and the
    capped floor holds it at 255 where the paint has not clipped (numpy refuses to store 256
    in a uint8: this raised OverflowError)."""
    from lane.markings import threshold as th

    cfg = ThresholdConfig()
    rng = np.random.default_rng(4)
    level = np.full((40, 30), 250, np.uint8)
    light = rng.integers(100, 256, (40, 30), dtype=np.uint8)
    capped = th._saturating_floor(light, level, 256.0, cfg=cfg)
    assert np.all(capped[light < cfg.ridge_clip_level] == 255)


def test_frame_statistic_grids_are_the_gray_of_the_grid_pixels():
    """``coarse_gray`` / ``gray_grid`` of a BGR frame (a still) are the frame's gray at the grid's
    pixels, contiguous, for odd sizes and offsets too: the grid is converted from whole rows,
    so the columns it skips must not shift or blend the ones it keeps."""
    import cv2

    from lane.io.frames import BgrFrame, coarse_gray, gray_grid

    rng = np.random.default_rng(0)
    for h, w in ((37, 53), (590, 1640)):
        bgr = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        full = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        for step in (1, 2, 3, 4, 8):
            got = coarse_gray(BgrFrame(bgr), step)
            assert got.flags.c_contiguous and np.array_equal(got, full[::step, ::step])
            for row0 in (0, 1, step - 1):
                grid = gray_grid(BgrFrame(bgr), step, row0)
                assert grid.flags.c_contiguous and np.array_equal(grid, full[row0::step, ::step])


@pytest.mark.parametrize("foot_px", [1.0, 2.0])
def test_a_faint_blurred_night_line_passes_the_margins_lowered_with_the_blur_and_texture_stays_dark(foot_px):
    """A 15 cm line 20 levels over a lit night road (100), blurred by 3 view px: its ridge,
    sampled past the spread, stands ~8 levels out, no more than ``ridge_min_contrast``, so
    the sharp margins miss it; with them scaled by sharp / blur (``blurred_paint_config``)
    it is found, while a rough road blurred alike (texture sd up to 24, no line) stays dark:
    its texture floor, measured in the blurred view, is kept."""
    import cv2

    from lane.io.yuv import colour_features
    from lane.markings.threshold import blurred_paint_config, marking_mask, night_config, paint_spread_px

    sharp_px = 1.5 * foot_px
    blur_px = float(np.hypot(3.0 * foot_px, sharp_px))
    assert blurred_paint_config(CFG, sharp_px, sharp_px) is CFG            # a sharp frame: as before
    low = blurred_paint_config(CFG, 10.0 * sharp_px, sharp_px)
    assert low.ridge_min_contrast == pytest.approx(CFG.paint_blur_min_keep * CFG.ridge_min_contrast)
    spread = paint_spread_px(np.full(200, foot_px), blur_px, sharp_px)
    cfg = night_config(CFG, 1.0)

    def masks(line_levels: float, sd: float):
        rng = np.random.default_rng(3)
        img = np.full((200, 180), 100, np.float32) + rng.normal(0, sd, (200, 180))
        img[:, 90:93] += line_levels
        img = cv2.GaussianBlur(img, (0, 0), 3.0)
        light, yel = colour_features(cv2.cvtColor(np.clip(np.round(img), 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR))
        return (marking_mask(light, yel, cfg=c, m_per_px=M_PER_PX, spread_px=spread)
                for c in (cfg, blurred_paint_config(cfg, blur_px, sharp_px)))

    sharp_test, blurred_test = masks(20.0, 3.0)
    on = (slice(None), slice(85, 98))
    assert (sharp_test[on] > 0).any(axis=1).mean() < 0.1                   # measured 0
    assert (blurred_test[on] > 0).any(axis=1).mean() > 0.9                 # measured 1
    assert (blurred_test[:, :75] > 0).mean() < 0.01 and (blurred_test[:, 110:] > 0).mean() < 0.01
    for sd in (6.0, 12.0, 24.0):
        assert all((m > 0).mean() < 0.01 for m in masks(0.0, sd))          # measured 0


@pytest.mark.parametrize("share_of, ramp, share", [("weak_joint_share", "joint_weak_ramp", "joint_weak_share"),
                                                   ("weak_dot_share", "dot_weak_ramp", "dot_weak_share")])
def test_a_weak_cue_test_s_share_ramps_with_the_blur(share_of, ramp, share):
    # the weak joint test follows the blur across the lines, the weak dot test the larger blur
    import lane.markings.cues as cues

    fn, sharp = getattr(cues, share_of), 3.7
    lo, hi = getattr(CFG, ramp)
    weak = getattr(CFG, share)
    assert fn(0.9 * lo * sharp, sharp, cfg=CFG) == 1.0        # sharp: no weak test
    assert fn(lo * sharp, sharp, cfg=CFG) == 1.0
    mid = fn(0.5 * (lo + hi) * sharp, sharp, cfg=CFG)
    assert abs(mid - 0.5 * (1.0 + weak)) < 1e-9               # linear in between
    assert fn(hi * sharp, sharp, cfg=CFG) == weak
    assert fn(3.0 * sharp, sharp, cfg=CFG) == weak
    off = ThresholdConfig(**{share: 1.0})
    assert fn(3.0 * sharp, sharp, cfg=off) == 1.0


def test_the_weak_dot_test_never_asks_less_than_a_night_view_s_margin():
    import dataclasses

    from lane.markings.cues import weak_dot_rel_contrast

    sharp = 3.7
    blurred = 2.0 * sharp
    assert weak_dot_rel_contrast(0.5 * sharp, sharp, cfg=CFG) == CFG.ridge_rel_contrast      # sharp: none
    assert weak_dot_rel_contrast(blurred, sharp, cfg=CFG) == max(CFG.ridge_rel_contrast * CFG.dot_weak_share,
                                                                 CFG.night_rel_contrast)
    night = dataclasses.replace(CFG, ridge_rel_contrast=CFG.night_rel_contrast)            # a night view
    assert weak_dot_rel_contrast(blurred, sharp, cfg=night) == night.ridge_rel_contrast   # no weak test


@pytest.mark.parametrize("which", ["dot", "joint"])
def test_a_small_change_of_the_measured_blur_changes_the_weak_tests_by_little(which):
    # No knife edge at the sharp reference (issue 10, decisions with margins): over blurs from
    # half to three times the reference, a 2 % change of the measured blur moves either weak
    # test's share by at most 2 % of the blur over its ramp's span (a step moved it by half).
    from lane.markings.cues import weak_dot_share, weak_joint_share

    share = weak_dot_share if which == "dot" else weak_joint_share
    lo, hi = CFG.dot_weak_ramp if which == "dot" else CFG.joint_weak_ramp
    weak = CFG.dot_weak_share if which == "dot" else CFG.joint_weak_share
    sharp = 3.7
    bound = (1.0 - weak) * 0.02 * 3.0 / (hi - lo) + 1e-9
    for ratio in np.linspace(0.5, 3.0, 251):
        b = ratio * sharp
        assert abs(share(1.02 * b, sharp, cfg=CFG) - share(b, sharp, cfg=CFG)) <= bound


def _concrete_with_joints(w: int, h: int, contrast: float, *, joints: bool = True):
    """A concrete road (seed 0) whose ego lines are 3 cm slab joints ``contrast`` levels darker,
    defocused by 0.004 of the width, and its geometry."""
    import cv2

    from lane.config import GeometryConfig
    from lane.geometry.road import build_geometry
    from tests.synthetic import SyntheticRoad, draw_road

    spec = SyntheticRoad(width_px=w, height_px=h, left_style="none", right_style="none", road_bgr=(150, 155, 155),
                         supersample=1, noise_sigma=3.0)
    frame = draw_road(spec).astype(np.int16)
    if joints:
        rows = np.arange(int(spec.vanishing_point()[1] + 0.08 * h), h)
        lx, rx = spec.line_x_at_rows(rows.astype(np.float64))
        px_per_m = (rx - lx) / spec.lane_width_m
        for xs in (lx, rx):
            for y, x, k in zip(rows, xs, px_per_m):
                half = max(0.5, 0.015 * k)
                frame[y, max(0, round(x - half)):round(x + half) + 1] -= int(contrast)
    frame = cv2.GaussianBlur(np.clip(frame, 0, 255).astype(np.uint8), (0, 0), 0.004 * w)
    g = build_geometry((w, h), spec.vanishing_point(), cfg=GeometryConfig(), bottom_y=h - 1.0,
                       lane_width_px=spec.bottom_lane_width_px())
    return frame, g, spec


@pytest.mark.parametrize("w,h", [(960, 540), (1920, 1080)])
def test_blurred_joints_count_in_long_runs_and_plain_concrete_stays_dark(w, h):
    """Defocus (0.004 of the width) flattens 3 cm joints 60 levels deep below the joint test's
    margins: the weak joint test finds them again along both ego lines, and nothing else; on the
    same concrete without joints it finds nothing (texture specks make no 1 m runs)."""
    import dataclasses

    from lane.markings.cues import sparse_cues_bev

    frame, g, spec = _concrete_with_joints(w, h, 60)
    half = 0.5 * spec.lane_width_m / g.m_per_px
    near = [slice(round(x) - 6, round(x) + 7) for x in (g.camera_x_px - half, g.camera_x_px + half)]

    def on_lines(mask):
        return sum(int((mask[:, cols] > 0).any(axis=1).sum()) for cols in near)

    weak = sparse_cues_bev(frame, g, cfg=CFG)
    strong = sparse_cues_bev(frame, g, cfg=dataclasses.replace(CFG, joint_weak_share=1.0))
    assert on_lines(weak) >= 60 and on_lines(strong) <= on_lines(weak) // 3
    beside = weak.copy()
    for cols in near:
        beside[:, cols] = 0
    assert not beside.any()
    plain, g, _ = _concrete_with_joints(w, h, 60, joints=False)
    assert not sparse_cues_bev(plain, g, cfg=CFG).any()


def _cues_by_ridges(light, cfg, *, px_per_m, bright_ref, black_ref, blur_px, sharp_px, noise_sd):
    """``thin_cues`` as the paint test's ridge function (``_bright_ridges``) and the joint test
    (``_joint_cuts`` on the strip's own inverted contrast) make it, one config at a time."""
    import math

    import cv2

    from lane.markings import threshold as t

    spread = t._spread_px(blur_px, sharp_px)
    d = t.marking_half_width_px(1.0 / px_per_m, cfg=cfg) + spread
    light = cv2.blur(light, (3, 1)) if px_per_m * cfg.marking_max_width_m >= 6 else light
    light = t._denoise_along(light, noise_sd, cfg=cfg)
    level = t._road_level(light, d)
    d_joint = max(2, math.ceil(0.5 * cfg.joint_max_width_m * px_per_m) + 1) + spread
    dot_keep = t._blur_loss(cfg.dot_size_m * px_per_m, blur_px, sharp_px)
    joint_keep = t._blur_loss(cfg.joint_max_width_m * px_per_m, blur_px, sharp_px)
    cut = t._side_contrast(cv2.bitwise_not(light), d_joint)
    return (t._bright_ridges(light, level, d, cfg=cfg, rel=cfg.ridge_rel_contrast * dot_keep, black=black_ref),
            t._joint_cuts(cut, t._noise_floor(cut, None, cfg=cfg), level, cfg=cfg, bright_ref=bright_ref,
                          keep=joint_keep, black=black_ref))


def test_the_weak_cue_tests_of_one_strip_are_the_tests_run_alone():
    """``thin_cue_sets`` makes the strip's maps once for configs differing in the margins only;
    each config's dots and joints are what ``thin_cues`` gives with it alone, and what the
    paint test's two ridge functions make of the strip."""
    import dataclasses

    from lane.markings.threshold import thin_cue_sets, thin_cues

    rng = np.random.default_rng(5)
    found = 0
    for _ in range(40):
        h, w = int(rng.integers(4, 40)), int(rng.integers(30, 300))
        strip = np.clip(rng.normal(rng.uniform(60, 200), rng.uniform(3, 30), (h, w)), 0, 255).astype(np.uint8)
        strip[:, rng.integers(0, w, 4)] = 250                      # dots
        strip[:, rng.integers(0, w, 2)] = 20                       # joints
        share = float(rng.uniform(0.3, 1.0))
        cfgs = (CFG, dataclasses.replace(CFG, ridge_rel_contrast=CFG.ridge_rel_contrast * 0.5),
                dataclasses.replace(CFG, ridge_rel_contrast=CFG.ridge_rel_contrast * share,
                                    joint_min_contrast=CFG.joint_min_contrast * share,
                                    joint_noise_share=CFG.joint_noise_share * share))
        kw = {"px_per_m": float(rng.uniform(10, 150)), "bright_ref": 240.0, "black_ref": float(rng.uniform(0, 40)),
              "blur_px": float(rng.uniform(0, 4)), "sharp_px": 1.0, "noise_sd": float(rng.uniform(0, 6))}
        for c, (dots, joints) in zip(cfgs, thin_cue_sets(strip, cfgs=cfgs, **kw)):
            alone = thin_cues(strip, cfg=c, **kw)
            assert np.array_equal(dots, alone[0]) and np.array_equal(joints, alone[1])
            assert all(np.array_equal(a, b) for a, b in zip(alone, _cues_by_ridges(strip, c, **kw)))
            found += int(dots.any()) + int(joints.any())
    assert found > 20                                              # the masks compared are not all empty


def _clipped_line(width_px: int) -> np.ndarray:
    """An over-exposed road (210, textured) with a paint line ``width_px`` wide clipped at 255
    and a lighter strip (+20) along its right edge, as over-exposure leaves concrete beside
    paint (TuSimple 25440 at +1.75 stops)."""
    import cv2

    rng = np.random.default_rng(11)
    texture = cv2.GaussianBlur(rng.normal(0, 1, (200, 180)).astype(np.float32), (0, 0), 1.0)
    img = 210 + 4 * texture / texture.std()
    img[:, 50 + width_px:58] += 20
    img[:, 50:50 + width_px] = 255
    return np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, axis=2)


def test_clipped_paint_is_measured_before_the_smoothing():
    """Clipped paint 2 px wide: the 3-px smoothing leaves it too little contrast against the
    lighter strip beside it (found on about 1/3 of the rows without ``clip_raw_contrast``); read
    unsmoothed where it has clipped, it is found on nearly every row, and nothing else is."""
    import dataclasses

    img = _clipped_line(2)
    off = lane_mask(img, cfg=dataclasses.replace(CFG, clip_raw_contrast=False), m_per_px=M_PER_PX)
    on = lane_mask(img, cfg=CFG, m_per_px=M_PER_PX)
    assert _found(off) < 0.5
    assert _found(on) > 0.9
    assert (on[:, :40] > 0).mean() < 0.01 and (on[:, 60:] > 0).mean() < 0.01


def test_a_clipped_speck_one_px_wide_keeps_the_smoothed_test():
    """A clipped run narrower than ``clip_paint_min_m`` (1 px of the 5 cm view: JPEG ringing, a
    night cone's noise) is not read unsmoothed; with the width requirement off it would pass."""
    import dataclasses

    img = _clipped_line(1)
    assert _found(lane_mask(img, cfg=CFG, m_per_px=M_PER_PX)) < 0.05
    assert _found(lane_mask(img, cfg=dataclasses.replace(CFG, clip_paint_min_m=0.01), m_per_px=M_PER_PX)) > 0.5
