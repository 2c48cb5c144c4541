"""Binary mask of lane-marking pixels.

Meant for the small metric bird's-eye colour image (``geometry.road.warp_to_bev``), where a
10-15 cm marking has the same width in px on every row, so one width test serves the
whole view and the cost scales with the small view, not the input frame.

The test is the "feature line section" rule of the brief, written as a separable filter:
a pixel is paint when it is brighter than the road a marking-width to its LEFT and to its
RIGHT (a rising edge before it and a falling edge after it, no further apart than a
marking is wide). Wide bright areas (sunlit concrete, sky, car bodies) fail because one of
the two sides is bright too; shadows fail because their bright gaps are not brighter
than the local road level by the relative margin. Yellow paint, which can be as light as
concrete, is found the same way on a yellowness channel, (R + G) / 2 - B. Where the road
is so bright that the gray has no headroom left (over-exposure, low sun), white paint is
also looked for in the darkest colour channel, min(B, G, R), which keeps it longest.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable

import cv2
import numpy as np

from ..config import ThresholdConfig
from ..geometry.horizon import lifted_black
from ..io.blocks import frame_block_excess
from ..io.frames import Frame, coarse_gray, gray_grid, smoothed
from ..io.yuv import colour_features, darkest_channel

_MAX_SPREAD_PX = 64   # the widest paint spread sampled (bird's-eye px): beyond the view's reach, no side left
_STAT_STEP = 2    # frame statistics (texture, road level) from every other row and column: the same figures, 1/4 of the cost


def _side_contrast(channel: np.ndarray, d_px: int) -> np.ndarray:
    """Return ``min(c - c[x - d], c - c[x + d])`` per pixel, saturated to uint8 (0 at borders).

    Saturating subtraction keeps it all in uint8 OpenCV calls: only positive contrast
    (brighter than both sides) matters.
    """
    if d_px <= 0 or channel.shape[1] <= 2 * d_px:
        return np.zeros_like(channel)
    out = np.empty_like(channel)
    out[:, :d_px] = 0          # only the border columns need zeroing: the rest is written below
    out[:, -d_px:] = 0
    mid, inner = channel[:, d_px:-d_px], out[:, d_px:-d_px]     # written in place: no temporary to copy in
    cv2.subtract(mid, channel[:, : -2 * d_px], dst=inner)
    cv2.min(inner, cv2.subtract(mid, channel[:, 2 * d_px:]), dst=inner)
    return out


def _side_contrast_rows(channel: np.ndarray, d_px: int, extra_px: np.ndarray | None = None) -> np.ndarray:
    """``_side_contrast`` with the sides sampled ``extra_px[row]`` px further out on each
    row (None or all 0: ``_side_contrast`` itself); rows that share a distance are done at once."""
    if extra_px is None or not extra_px.any():
        return _side_contrast(channel, d_px)
    out = np.empty_like(channel)
    edges = np.flatnonzero(np.diff(extra_px)) + 1
    for start, stop in zip(np.concatenate([[0], edges]), np.concatenate([edges, [len(extra_px)]])):
        out[start:stop] = _side_contrast(channel[start:stop], d_px + int(extra_px[start]))
    return out


def _ramp(value: float, lo: float, hi: float) -> float:
    """0 at or below ``lo``, 1 at or above ``hi``, linear between: how far a frame measure
    has switched a correction on (no frame on an edge)."""
    return min(1.0, max(0.0, (value - lo) / max(hi - lo, 1e-6)))


def paint_spread_px(foot_px: np.ndarray, blur_px: float, sharp_px: float, *, sigmas: float = 1.0) -> np.ndarray | None:
    """How much further out (bird's-eye px, per view row) the paint test samples the road
    beside a line on a frame with edge blur ``blur_px`` against sharp footage's ``sharp_px``
    (frame px, Gaussian sigmas); ``foot_px``: frame px per bird's-eye px on each row
    (``geometry.road.image_px_per_bev_px``). None on a frame as sharp as the reference.

    Blur spreads a line beyond its width by ``sigmas`` times the blur's sigma each side (that
    sigma less the sharp one's, in quadrature), and one frame px covers more road the
    farther it looks: sampled at the sharp width, both sides still sit on the spread line
    and its contrast is lost with them. Sampled beyond the spread, the test is matched to
    the wider, lower ridge a blurred line is (the margins are not lowered: the texture
    floor, measured with the same sides, follows).
    """
    extra = math.sqrt(max(0.0, blur_px * blur_px - sharp_px * sharp_px))
    if extra <= 0:
        return None
    spread = np.floor(sigmas * extra / np.maximum(foot_px, 1e-6))     # floor: no jump at the reference
    spread = np.minimum(spread, _MAX_SPREAD_PX).astype(np.int32)
    return spread if spread.any() else None


def _road_level(light: np.ndarray, d_px: int) -> np.ndarray:
    """Local road lightness: a wide box (about 6 marking widths) mostly sees road, so
    relative margins follow the lighting (bright concrete needs more contrast than asphalt)."""
    return cv2.blur(light, (max(3, 6 * d_px) | 1, max(3, 2 * d_px) | 1))


def percentile_u8(image: np.ndarray, q: float, mask: np.ndarray | None = None, *, step: int = 1) -> float:
    """Return the ``q`` quantile (0..1) of a uint8 image (over ``mask`` when given) from a
    256-bin histogram of every ``step``-th row and every other column when ``step`` > 1:
    a frame statistic, cheap enough for every frame."""
    return quantiles_u8(image, (q,), mask, step=step)[0]


def quantiles_u8(image: np.ndarray, qs: tuple[float, ...], mask: np.ndarray | None = None, *,
                 step: int = 1) -> tuple[float, ...]:
    """``percentile_u8`` of each quantile in ``qs``, all from one histogram."""
    if image.ndim != 2 or image.dtype != np.uint8 or image.size == 0:
        return tuple(_percentile_values(image, q, mask, step=step) for q in qs)
    if step > 1:
        image = image[::step, ::2]
        mask = None if mask is None else mask[::step, ::2]
    counts = _histogram(image) if mask is None else _masked_histogram(image, as_mask(mask))
    cumulative = np.cumsum(counts)
    if cumulative[-1] == 0:
        return (0.0,) * len(qs)
    return tuple(float(np.searchsorted(cumulative, q * cumulative[-1])) for q in qs)


def _masked_histogram(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``_histogram`` of the pixels of ``image`` where the uint8 ``mask`` is set (same shape).

    Masked-out pixels are counted as 0s, then taken off bin 0: OpenCV's histogram under a
    mask is ~10x slower than a full one, and a boolean-indexed copy slower still."""
    image, mask = np.ascontiguousarray(image), np.ascontiguousarray(mask)   # a strided grid copied once, not per operand
    counts = _histogram(cv2.bitwise_and(image, image, mask=mask))
    counts[0] -= mask.size - cv2.countNonZero(mask)
    return counts


def _histogram(image: np.ndarray) -> np.ndarray:
    """256-bin counts of a 2-D uint8 image (int64; OpenCV's, several times numpy's speed)."""
    return cv2.calcHist([image], [0], None, [256], [0, 256]).ravel().astype(np.int64)


def _percentile_values(image: np.ndarray, q: float, mask: np.ndarray | None, *, step: int) -> float:
    """``percentile_u8`` of any uint8 array (the general path: numpy's counts)."""
    if step > 1:
        image = image[::step, ::2]
        mask = None if mask is None else mask[::step, ::2]
    values = image.ravel() if mask is None else image[mask > 0]
    if values.size == 0:
        return 0.0
    counts = np.bincount(values, minlength=256)
    return float(np.searchsorted(np.cumsum(counts), q * values.size))


def noise_sigma(gray: np.ndarray) -> float:
    """Robust sd (levels) of the pixel noise of ``gray`` (sensor noise, film grain): the
    median absolute second difference down the columns, ``|2 c - up - down|``, which white
    noise of sd s makes 0.6745 sqrt(6) s, while edges, markings and the road's texture,
    several px across, light only a few pixels of it (the shared frames: 0-1.8 levels
    clean, under JPEG, blur, haze and +-1.5 stops; 5-7 under sensor noise sd 10)."""
    if gray.shape[0] < 3:
        return 0.0
    step = 2 * _STAT_STEP           # every 4th row triple and column: ~1/16 of the pixels, the same median
    return _second_difference_sd(gray[:-2:step, ::step], gray[1:-1:step, ::step], gray[2::step, ::step])


def _second_difference_sd(up: np.ndarray, mid: np.ndarray, down: np.ndarray) -> float:
    """``noise_sigma`` from three row grids, each one row below the last."""
    up, mid, down = (np.ascontiguousarray(a) for a in (up, mid, down))
    second = cv2.absdiff(cv2.add(mid, mid, dtype=cv2.CV_16S), cv2.add(up, down, dtype=cv2.CV_16S))
    return percentile_u8(cv2.convertScaleAbs(second), 0.5) / (0.6745 * math.sqrt(6.0))


def frame_noise_sigma(frame: Frame) -> float:
    """``noise_sigma`` of a frame's gray, from the three row grids it reads (``gray_grid``):
    the same figure without converting the whole frame."""
    step = 2 * _STAT_STEP
    if frame.size[1] < 3:
        return 0.0
    grids = [gray_grid(frame, step, r) for r in range(3)]
    n = min(len(g) for g in grids)
    n = min(n, len(range(1, frame.size[1] - 1, step)))
    return _second_difference_sd(*(g[:n] for g in grids))


def denoise_share(frame: Frame, *, cfg: ThresholdConfig) -> float:
    """How much of ``denoised_frame``'s smoothing a frame with this pixel noise gets: 0 below
    ``cfg.frame_denoise_sd``, 1 above, ramped between."""
    lo, hi = cfg.frame_denoise_sd
    return _ramp(frame_noise_sigma(frame), lo, hi)


def deblock_grid(frame: Frame, *, cfg: ThresholdConfig) -> tuple[tuple[tuple[int, float], tuple[int, float]],
                                                                tuple[float, float]]:
    """What ``io.blocks.deblocked`` takes out of a frame: its grid ((phase_x, share_x),
    (phase_y, share_y)), each share 0 below ``cfg.deblock_excess`` of that direction's step
    excess (``io.blocks.block_excess``), 1 above, ramped between; and the largest step excess
    each way that is the coder's (``cfg.deblock_max_step`` times the measured one).

    At night a lit road is a smooth dark gradient, and JPEG quantises each 8x8 block of it
    nearly flat: the gradient becomes a staircase of 1-4 level steps on the block grid,
    which the lane stages read as short segments and faint paint edges, and which a
    re-encode at another quality moves though nothing on the road does (CULane 04800 under
    JPEG 20: a lane width from block-edge segments, its missing line placed 30-60 px off;
    02250 under JPEG 50: the left line's far end grown by block-edge "paint")."""
    lo, hi = cfg.deblock_excess
    measured = frame_block_excess(frame)
    grid = tuple((phase, _ramp(excess, lo, hi)) for phase, excess in measured)
    return grid, tuple(cfg.deblock_max_step * excess for _, excess in measured)


def denoised_frame(frame: Frame, *, cfg: ThresholdConfig, share: float | None = None) -> Frame:
    """``frame`` smoothed (``io.frames.smoothed``, ``cfg.frame_denoise_px``) where its pixel
    noise (``noise_sigma`` of its gray) is high, blended in over ``cfg.frame_denoise_sd``
    (a clean frame is returned as it is: no frame on an edge).

    Low-light sensor noise is independent from pixel to pixel, while the bird's-eye view
    samples the frame a pixel at a time (one in ~13 near the car at 1640 px): each sample
    keeps the noise's full sd, so specks pass the paint test in lines and the far field
    stretches them into streaks; the segments the VP is voted from break up and tilt
    (CULane 04800 under noise 10: its one visible line's VP 25 px off, the other line
    placed from it 30 px off). A 1 px Gaussian cuts white noise by ~3.5 and keeps a line
    3 px wide. ``share``: a ``denoise_share`` measured before (on an earlier frame of the
    same video: its noise changes with the light, not from frame to frame)."""
    share = denoise_share(frame, cfg=cfg) if share is None else share
    return smoothed(frame, cfg.frame_denoise_px, share) if share > 0 else frame


def clip_share(frame: Frame, *, cfg: ThresholdConfig) -> float:
    """The share of ``frame``'s road rows (below ``cfg.clip_frame_top_frac`` of its height)
    whose gray is clipped (``cfg.ridge_clip_level`` or above), on a grid of every 4th row and
    column: a frame statistic, cheap enough for every frame."""
    step = 2 * _STAT_STEP
    # the road rows of the grid only (the rows of every step-th row from the first road one)
    top = int(cfg.clip_frame_top_frac * len(range(0, frame.size[1], step)))
    road = gray_grid(frame, step, top * step)
    if road.size == 0:
        return 0.0
    # numpy, not cv2.compare: OpenCV takes a grid of a few px (a tiny frame) for a scalar and refuses it
    return float(np.count_nonzero(road >= cfg.ridge_clip_level)) / road.size


def least_clipped_frame(frame: Frame, *, cfg: ThresholdConfig, share: float | None = None) -> Frame:
    """``frame`` seen in its darkest colour channel, min(B, G, R) in all three, where
    over-exposure has clipped its road (``clip_share`` over ``cfg.clip_frame_share``,
    blended in over that range: no frame on an edge); a frame that is not clipped is
    returned as it is.

    Over-exposure clips the gray of sunlit concrete to 250-255 in strips: the paint on it,
    the edges the VP is voted from and the dots all go with it, and what is left of them
    sits at the strips' edges, where the road level jumps (TuSimple 30360 at +1.5 stops:
    8 % of the road rows clipped, the left line taken 0.5 m out along a strip's edge; 1755:
    15 %, no VP from the segments). The channels clip at different levels: sunlit road is
    tinted, and its darkest channel (mostly blue) stays below the gray, with the marks on it
    (TuSimple at +1.5 stops: the road rows' median blue 191-202 against a green of 205-227) (white paint is neutral and clips last). Every stage then sees that
    one image: the VP vote, the paint and cue tests, the scale; the per-pixel minimum keeps
    the most room below saturation everywhere. Yellowness is lost with the colour (a yellow
    line is dark in the minimum, which the paint test does not take): a limit of frames this
    clipped, whose shared examples have white paint. ``share``: a ``clip_share`` measured
    before."""
    lo, hi = cfg.clip_frame_share
    share = clip_share(frame, cfg=cfg) if share is None else share
    weight = _ramp(share, lo, hi)
    if weight <= 0.0:
        return frame
    bgr = frame.to_bgr()
    darkest = cv2.min(cv2.min(bgr[..., 0], bgr[..., 1]), bgr[..., 2])
    seen = cv2.merge([darkest, darkest, darkest])
    if weight < 1.0:
        seen = cv2.addWeighted(seen, weight, bgr, 1.0 - weight, 0.0)
    return frame.with_bgr(seen)


def _denoise_along(light: np.ndarray, noise_sd: float, *, cfg: ThresholdConfig) -> np.ndarray:
    """``light`` averaged over 3 rows where the frame's pixel noise ``noise_sd`` is high,
    blended in over ``cfg.cue_denoise_sd`` (none below, all above: no frame on an edge).

    Dots and joints are a few px across but run over several rows, while white noise is
    independent from row to row: the average keeps a mark's contrast and cuts the noise
    by sqrt(3), which the texture floor (measured on the same image) then follows. A clean
    frame is left as it is: averaging rows shortens the far dots (1-2 rows)."""
    lo, hi = cfg.cue_denoise_sd
    share = _ramp(noise_sd, lo, hi)
    if share <= 0 or light.shape[0] < 3:
        return light
    along = cv2.blur(light, (1, 3))
    return along if share >= 1 else cv2.addWeighted(along, share, light, 1.0 - share, 0.0)


def night_share(coarse: np.ndarray, bottom_frac: float, *, cfg: ThresholdConfig) -> float:
    """How much a frame is a night view, 0 (daylight) to 1 (night), from its lightness on a
    coarse grid (``io.frames.coarse_gray``) and its lowest road row (``bottom_frac`` of the
    height).

    At night the lit road near the car (the band above the bottom row, middle columns: the
    headlights' cone or a street light) stands far above a scene that is mostly dark, while
    by day the road is no brighter than the frame's typical pixel: the frame's median over
    that road level, both counted from the frame's black level (haze and exposure then
    leave the ratio alone), below ``cfg.night_scene_ratio``, ramped (CULane night 0.1-0.28;
    TuSimple, CarND and other daylight stills 0.67-3.8, under trees or a bridge too, in every
    condition of the suite). A frame with no lit road is no night view (0)."""
    h, w = coarse.shape[:2]
    bottom = int(round(min(max(bottom_frac, 0.0), 1.0) * h))
    band = coarse[max(0, bottom - max(2, round(0.1 * h))):bottom, int(0.3 * w):int(0.7 * w)]
    if band.size == 0:
        return 0.0
    black, median = quantiles_u8(coarse, (cfg.black_ref_quantile, 0.5))
    road = percentile_u8(band, 0.5) - black
    if road < cfg.ridge_min_contrast:
        return 0.0
    lo, hi = cfg.night_scene_ratio
    ratio = (median - black) / road
    return min(1.0, max(0.0, (hi - ratio) / max(hi - lo, 1e-6)))


def night_config(cfg: ThresholdConfig, night: float) -> ThresholdConfig:
    """``cfg`` with its relative margin (``ridge_rel_contrast``: paint, dots, joints) moved
    towards ``cfg.night_rel_contrast`` by ``night`` (``night_share``, 0..1).

    The margin is there for daylight: sunlit gaps between shadows and sunlit concrete
    texture stand out by a share of the road's level. A road lit by lamps at night has
    neither, while its paint, worn or seen through low-light blur, may stand out by less
    (CULane 00810: the ego right line 13-15 levels on a lit road at 135-170). The texture
    floor, measured in the same view, is kept, so a rough or noisy road needs as much
    contrast as before."""
    share = min(1.0, max(0.0, night))
    if share <= 0.0:
        return cfg
    rel = cfg.ridge_rel_contrast + share * (cfg.night_rel_contrast - cfg.ridge_rel_contrast)
    return dataclasses.replace(cfg, ridge_rel_contrast=rel)


def blurred_paint_config(cfg: ThresholdConfig, blur_px: float, sharp_px: float) -> ThresholdConfig:
    """``cfg`` with the paint test's fixed margins (``ridge_min_contrast``, ``ridge_rel_contrast``)
    scaled by the contrast a line keeps on a frame of edge blur ``blur_px`` against sharp
    footage's ``sharp_px`` (Gaussian sigmas, frame px): ``sharp / blur`` to the power
    ``cfg.paint_blur_power`` (a step's gradient falls as 1 / sigma, a line thinner than the
    blur as 1 / sigma^2), never below ``cfg.paint_blur_min_keep``; ``cfg`` itself on a frame
    as sharp as the reference or with ``paint_blur_power`` 0.

    Defocus spreads a 10-15 px line into a wider, lower ridge (``paint_spread_px`` samples
    the road beyond it) whose peak falls below margins set for sharp paint: CULane night
    04800 at blur 0.004 of the width, its ego line 5-8 levels over the road against the 8 of
    ``ridge_min_contrast``. Those margins guard against a sharp frame's JPEG ringing and sunlit
    texture, both blurred as much as the paint; the texture floor (``_noise_floor``), measured
    in the same blurred frame, is kept, so a rough or noisy blurred road needs as much as before."""
    if cfg.paint_blur_power <= 0 or blur_px <= sharp_px or sharp_px <= 0:
        return cfg
    keep = max(cfg.paint_blur_min_keep, (sharp_px / blur_px) ** cfg.paint_blur_power)
    return dataclasses.replace(cfg, ridge_min_contrast=keep * cfg.ridge_min_contrast,
                               ridge_rel_contrast=keep * cfg.ridge_rel_contrast)


_NIGHT_STAT_GRID = 4   # the night test's frame statistics from every 4th row and column: the same levels, 1/16 of the cost


def night_view_config(cfg: ThresholdConfig, frame, bottom_frac: float) -> ThresholdConfig:
    """``cfg`` with the margins of ``frame``'s view (``night_config`` by ``night_share``), the
    one used by the line search and the marking width alike; ``bottom_frac``: the view's
    lowest road row as a share of the frame's height."""
    return night_config(cfg, night_share(coarse_gray(frame, _NIGHT_STAT_GRID), bottom_frac, cfg=cfg))


def _noise_floor(contrast: np.ndarray, valid: np.ndarray | None, *, cfg: ThresholdConfig) -> float:
    """The contrast the road's own texture and noise reach in this frame: a multiple of the
    95th percentile of the two-sided contrast on road pixels (paint lights < 6 % of them),
    never below the quantisation floor ``cfg.ridge_min_contrast``. It follows exposure (a
    dark frame's texture is dark too), noise and blur, where a fixed level cannot."""
    texture = percentile_u8(contrast, cfg.noise_quantile, None if valid is None else as_mask(valid), step=_STAT_STEP)
    return max(float(cfg.ridge_min_contrast), cfg.ridge_noise_factor * texture)


def _relative_need(level: np.ndarray, rel: float, *, cfg: ThresholdConfig, black: float = 0.0) -> np.ndarray:
    """``rel`` times the local road level above the frame's black level ``black`` (haze and
    veiling glare lift every level but shrink every contrast: the level that counts is the
    one above the lifted black), but never more than ``cfg.ridge_headroom`` of the levels
    left above it: on a bright (over-exposed) road paint saturates at 255, so its contrast
    cannot exceed ``255 - level``."""
    need = cv2.convertScaleAbs(cv2.subtract(level, black) if black >= 1 else level, alpha=rel)
    # the cap binds only above level 255 * headroom / (rel + headroom) (205 by default)
    if cv2.minMaxLoc(level)[1] <= _headroom_level(rel, cfg=cfg):
        return need
    return cv2.min(need, cv2.convertScaleAbs(cv2.bitwise_not(level), alpha=cfg.ridge_headroom))


def _headroom_level(rel: float, *, cfg: ThresholdConfig) -> float:
    """The road level above which ``rel`` of it is more than ``cfg.ridge_headroom`` of the
    levels left to 255: from there paint is held back by saturation, not by the road."""
    return 255.0 * cfg.ridge_headroom / (rel + cfg.ridge_headroom)


def _saturated_ridges(level: np.ndarray, darkest: np.ndarray | Callable[[], np.ndarray], d_px: int, *,
                      cfg: ThresholdConfig, valid: np.ndarray | None = None) -> np.ndarray | None:
    """Paint found in the darkest colour channel (``io.yuv.darkest_channel``) where the gray
    road ``level`` is too bright for the gray's own test (above ``_headroom_level``); None
    when no road is that bright (then ``darkest``, a function, is never called).

    Over-exposure and low sun clip the gray first: bright concrete reaches 245-250 with the
    paint at 253-255, a step below the JPEG floor. White paint is neutral and clips in all
    three channels, while road lit or tinted off-white keeps a darker channel below 255
    (TuSimple at +1.5 stops: blue 20-30 levels under the paint). The same two-sided test
    with the same floors runs on that channel, so grey (neutral) noise gains nothing.
    """
    bright = _headroom_level(cfg.ridge_rel_contrast, cfg=cfg)
    if cv2.minMaxLoc(level)[1] <= bright:
        return None
    dark = darkest() if callable(darkest) else darkest
    ridges = _bright_ridges(dark, _road_level(dark, d_px), d_px, cfg=cfg, valid=valid, saturating=True)
    return cv2.bitwise_and(ridges, cv2.compare(level, bright, cv2.CMP_GT))


def haze_black(black: float, bright: float, *, cfg: ThresholdConfig) -> float:
    """The black level relative contrast is counted from: the frame's dark end ``black``
    where it is lifted against its bright end ``bright`` as haze lifts it (haze: black /
    bright 0.35-0.6), 0 on clear frames (TuSimple 0.02-0.21, CULane 0, over-exposed ~0.28),
    ramped in between so that no frame sits on an edge."""
    return lifted_black(black, bright, cfg.haze_black_ratio)


def _saturating_floor(light: np.ndarray, level: np.ndarray, floor: float, *, cfg: ThresholdConfig,
                      raw: np.ndarray | Callable[[], np.ndarray] | None = None) -> np.ndarray | float:
    """The texture floor, capped like the relative need at ``cfg.ridge_headroom`` of the
    levels left above the road (never below ``cfg.ridge_min_contrast``): near saturation
    (over-exposed concrete, low sun) paint clips at 255 and cannot stand out by more than
    ``255 - level``, while the floor was measured on the frame's typical road.

    The cap holds only where the paint itself has clipped. ``raw`` (the view's gray before
    ``colour_features``' 3-px smoothing, or a function that makes it) tells that: a thin
    dash at 255 on a view a few px per marking reads ~236 once smoothed, below
    ``cfg.ridge_clip_level`` (TuSimple 1521 at +1.5 stops); without it the smoothed
    ``light`` is tested."""
    if not _cap_binds(level, floor, cfg=cfg):
        return floor                     # no road bright enough for the cap to bind
    cap = cv2.max(cv2.convertScaleAbs(cv2.bitwise_not(level), alpha=cfg.ridge_headroom), float(cfg.ridge_min_contrast))
    capped = cv2.min(cap, floor)
    # only where the pixel itself has clipped: elsewhere a bright noisy road keeps its floor
    seen = light if raw is None else (raw() if callable(raw) else raw)
    unclipped = cv2.compare(seen, float(cfg.ridge_clip_level), cv2.CMP_LT)
    # OpenCV's masked copy: a numpy boolean-mask assignment costs ~20x more on a view this size
    cv2.copyTo(np.full_like(capped, _stored_u8(floor)), unclipped, capped)
    return capped


def _cap_binds(level: np.ndarray, floor: float, *, cfg: ThresholdConfig) -> bool:
    """Whether any road ``level`` is bright enough for ``_saturating_floor``'s cap
    (``cfg.ridge_headroom`` of the levels left to 255) to fall below the texture ``floor``."""
    return cv2.minMaxLoc(level)[1] * cfg.ridge_headroom > 255.0 * cfg.ridge_headroom - floor


def _clipped_contrast(contrast: np.ndarray, raw: np.ndarray, d_px: int, *, cfg: ThresholdConfig,
                      spread_px: np.ndarray | None = None, run_px: int = 1) -> np.ndarray:
    """``contrast`` (the two-sided test on the smoothed gray) where the pixel has not
    clipped; where it has (``raw`` at ``cfg.ridge_clip_level`` or above), the larger of that
    and the same test on ``raw``, the gray before ``colour_features``' 3-px smoothing.

    Paint that clips reads 255 on a road that over-exposure has lifted to 200-240, and the
    smoothing then averages its 2-3 px with the road beside: it keeps a third to a half of
    the little contrast saturation left it, below the capped need (TuSimple 25440 at +1.75
    stops, its left line's near dash: raw 255 on a road of 209, 16-20 levels once smoothed
    against a need of 23; unsmoothed 27-41). A clipped pixel carries no sensor or JPEG noise
    to smooth: its unsmoothed contrast is the paint's. Only clipped runs at least ``run_px``
    wide along the row count (``cfg.clip_paint_min_m`` in view px, from ``marking_mask``):
    a clipped speck one px wide is JPEG ringing or a night cone's noise, not paint, and
    keeps the smoothed test."""
    clipped = cv2.compare(raw, float(cfg.ridge_clip_level), cv2.CMP_GE)
    if cv2.countNonZero(clipped) == 0:
        return contrast
    if run_px > 1:
        clipped = cv2.morphologyEx(clipped, cv2.MORPH_OPEN, np.ones((1, run_px), np.uint8))
    sharp = cv2.bitwise_and(_side_contrast_rows(raw, d_px, spread_px), clipped)
    return cv2.max(contrast, sharp)


def _stored_u8(value: float) -> np.uint8:
    """``value`` as numpy stores a float in a uint8 array (truncated, not rounded as OpenCV's
    scalars are), held at 255: a bright, very noisy view's texture floor can pass it (4 x a
    texture of 64), and numpy refuses to store 256 in a uint8."""
    return np.uint8(min(max(value, 0.0), 255.0))


def _bright_ridges(light: np.ndarray, level: np.ndarray, d_px: int, *, cfg: ThresholdConfig,
                   valid: np.ndarray | None = None, rel: float | None = None, black: float = 0.0,
                   saturating: bool = False, raw: np.ndarray | Callable[[], np.ndarray] | None = None,
                   spread_px: np.ndarray | None = None, clip_run_px: int = 1) -> np.ndarray:
    """Pixels brighter than the road ``d_px`` (plus ``spread_px[row]``, a blurred frame's
    spread: ``paint_spread_px``) to their left and right (paint, raised dots).

    The contrast needed is relative to the road measured in this frame: a share of the
    local level (capped by the headroom to saturation) and a multiple of the texture on
    road pixels (``valid``), whichever is higher; dark pixels (``cfg.dark_floor_l``, or
    ``cfg.dark_floor_rel`` of the road's median) are never paint. Both, like the relative
    need, count from the lifted black ``black``: haze lifts a dark car body or shadow above
    any fixed grey level (TuSimple 14900 under haze 0.3/0.9, black 73: specks on the lifted
    dark body of the car beside the lane joined a "paint" line along its edge).
    Where ``saturating`` and the paint has clipped, its contrast is also read on ``raw``
    (``_clipped_contrast``, runs of at least ``clip_run_px``).
    """
    contrast = _side_contrast_rows(light, d_px, spread_px)
    floor = _noise_floor(contrast, valid, cfg=cfg)
    rel = cfg.ridge_rel_contrast if rel is None else rel
    if saturating and (_cap_binds(level, floor, cfg=cfg) or cv2.minMaxLoc(level)[1] > _headroom_level(rel, cfg=cfg)):
        # a road bright enough for saturation to hold paint back (either cap binds)
        raw = raw() if callable(raw) else raw    # made once: the floor's cap and the clipped contrast both read it
        floor = _saturating_floor(light, level, floor, cfg=cfg, raw=raw)
        if cfg.clip_raw_contrast and raw is not None:
            contrast = _clipped_contrast(contrast, raw, d_px, cfg=cfg, spread_px=spread_px, run_px=clip_run_px)
    need = cv2.max(_relative_need(level, rel, cfg=cfg, black=black), floor)
    found = cv2.bitwise_and(cv2.compare(contrast, need, cv2.CMP_GT), _lit(light, black, valid, cfg=cfg))
    if saturating and cfg.clip_room_contrasts > 0:
        found = cv2.bitwise_and(found, _with_room(level, cfg=cfg))
    return found


def _with_room(level: np.ndarray, *, cfg: ThresholdConfig) -> np.ndarray:
    """Road (0/255 mask) whose local ``level`` leaves ``cfg.clip_room_contrasts`` times
    ``cfg.ridge_min_contrast`` below 255 (243 by default): room for paint to show.

    Over-exposed light concrete clips in strips whose whole surface sits at 245-255: paint on
    it is lost with the surface, and what the capped margins of a clipped pixel let through
    there are its JPEG dips, in specks all over the strip (TuSimple 30360 at +1.5 stops: they
    lit its washed-out near field and pulled the lane-width peaks; CULane 00810 at +1.5
    stops: the clipped cone of the headlights). Paint clipped on concrete a little darker
    (240: 15 levels of room) is still found."""
    return cv2.compare(level, 255.0 - cfg.clip_room_contrasts * cfg.ridge_min_contrast, cv2.CMP_LE)


def _lit(light: np.ndarray, black: float, valid: np.ndarray | None = None, *, cfg: ThresholdConfig) -> np.ndarray:
    """Pixels of ``light`` above the dark floor (0/255): ``cfg.dark_floor_l`` over the lifted black
    ``black``, at most ``cfg.dark_floor_rel`` of the road's (median, ``valid`` pixels) height over it."""
    road = percentile_u8(light, 0.5, None if valid is None else as_mask(valid), step=_STAT_STEP)
    dark = black + min(float(cfg.dark_floor_l) * (1.0 - black / 255.0), cfg.dark_floor_rel * max(road - black, 0.0))
    return cv2.compare(light, dark, cv2.CMP_GT)


def _joint_cuts(cut: np.ndarray, texture: float, level: np.ndarray, *, cfg: ThresholdConfig,
                bright_ref: float, keep: float = 1.0, black: float = 0.0) -> np.ndarray:
    """Thin lines darker than the road on both sides, on bright (concrete) road only: slab
    joints. ``cut`` is the two-sided contrast of the inverted strip, ``texture`` its noise
    floor (``_noise_floor``). "Bright" is relative to ``bright_ref`` (the frame's bright end:
    paint, sky), so that it does not depend on exposure."""
    floor = max(float(cfg.joint_min_contrast), cfg.joint_noise_share * texture)
    need = cv2.max(_relative_need(level, 0.5 * cfg.ridge_rel_contrast * keep, cfg=cfg, black=black), floor)
    return cv2.bitwise_and(
        cv2.compare(cut, need, cv2.CMP_GT),
        cv2.compare(level, float(cfg.joint_min_level) * _exposure(bright_ref), cv2.CMP_GT),
    )


def _exposure(bright_ref: float) -> float:
    """How bright the frame is against a normally exposed one (whose bright end is 255)."""
    return min(1.0, max(bright_ref, 1.0) / 255.0)


def _blur_loss(width_px: float, blur_px: float, sharp_px: float) -> float:
    """How much of a thin mark's contrast survives blur ``blur_px`` against a sharp frame's
    ``sharp_px`` (Gaussian sigmas): a bar ``width_px`` wide keeps erf(width / (2 sqrt(2) sigma))
    of its peak. 1 for a frame as sharp as the reference or sharper."""
    if blur_px <= sharp_px or width_px <= 0:
        return 1.0
    keep = math.erf(width_px / (2.0 * math.sqrt(2.0) * blur_px))
    return keep / max(math.erf(width_px / (2.0 * math.sqrt(2.0) * max(sharp_px, 1e-3))), 1e-6)


def _spread_px(blur_px: float, sharp_px: float) -> int:
    """How far (px) blur beyond the sharp reference spreads a mark: its sides are sampled that much further out."""
    return math.floor(2.0 * math.sqrt(max(0.0, blur_px ** 2 - sharp_px ** 2)))   # floor: no jump at the reference


def thin_cues(light: np.ndarray, *, cfg: ThresholdConfig, px_per_m: float,
              bright_ref: float = 255.0, black_ref: float = 0.0, blur_px: float = 0.0,
              sharp_px: float = 0.0, noise_sd: float = 0.0,
              spread_blur_px: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return (dots, joints) masks of a gray image strip seen at one scale.

    Raised dots and slab joints are a few cm wide: in the metric bird's-eye view they
    shrink below one pixel near the car, so they are found in the frame itself, one band
    of rows at a time (``px_per_m``: image px per metre across the road in that band).

    Parameters
    ----------
    light : ndarray (H, W) uint8, gray
    cfg : ThresholdConfig
    px_per_m : float
    bright_ref : float
        The frame's bright end (a high percentile of the road region's gray): joints are
        looked for on road at least ``joint_min_level / 255`` of it (concrete, not asphalt).
    black_ref : float
        The frame's black level (a low percentile of the same region): the relative
        contrast needed is a share of the level above it, so haze does not raise it.
    blur_px, sharp_px : float
        The frame's measured edge blur and a sharp frame's (Gaussian sigma, px). A blurred
        dot or joint is spread and flattened: its sides are sampled beyond the spread and
        the share of the road level it must stand out by falls with the contrast a mark its
        size keeps (the texture floor, measured in the same blurred frame, stays).
    spread_blur_px : float, optional
        The blur the sides are sampled beyond, when it is not ``blur_px``: a smear along the
        rows flattens a dot a few px across as much as defocus does, but the edges' blur
        (``horizon.edge_blur_px``) it leaves is what the road's texture is spread by; sampled
        as far out as the across-line blur says, that texture raises the floor over the dots.
    noise_sd : float
        The frame's pixel noise (``noise_sigma`` of its road region): a noisy strip is
        averaged along its rows first (``_denoise_along``).

    Returns
    -------
    dots, joints : ndarray (H, W) uint8, 0 or 255
    """
    return thin_cue_sets(light, cfgs=(cfg,), px_per_m=px_per_m, bright_ref=bright_ref, black_ref=black_ref,
                         blur_px=blur_px, sharp_px=sharp_px, noise_sd=noise_sd, spread_blur_px=spread_blur_px)[0]


CUE_MARGINS = ("ridge_rel_contrast", "joint_min_contrast", "joint_noise_share")
"""The fields in which the configs ``thin_cue_sets`` is given may differ from the first."""


def thin_cue_sets(light: np.ndarray, *, cfgs: tuple[ThresholdConfig, ...], px_per_m: float,
                  bright_ref: float = 255.0, black_ref: float = 0.0, blur_px: float = 0.0,
                  sharp_px: float = 0.0, noise_sd: float = 0.0,
                  spread_blur_px: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """``thin_cues`` of one strip for each of ``cfgs`` (the first, and others that differ from
    it in ``CUE_MARGINS`` only: the weaker tests of a blurred frame), the (dots, joints) of
    each in their order.

    What the margins are compared with (the strip smoothed and averaged along its rows, the
    road level, both two-sided contrasts, their texture floors) does not depend on the
    margins: it is made once for all of them, and each config only sets its thresholds (a
    blurred frame asked for three configs per band, each making it all again)."""
    cfg = cfgs[0]
    spread = _spread_px(blur_px if spread_blur_px is None else spread_blur_px, sharp_px)
    d = marking_half_width_px(1.0 / max(px_per_m, 1e-6), cfg=cfg) + spread
    light = cv2.blur(light, (3, 1)) if px_per_m * cfg.marking_max_width_m >= 6 else light
    light = _denoise_along(light, noise_sd, cfg=cfg)
    level = _road_level(light, d)
    # A joint is a cut, much narrower than paint: wider dark bands (tyre tracks, the
    # edges of shadows and patches) fail the narrower two-sided test.
    d_joint = max(2, math.ceil(0.5 * cfg.joint_max_width_m * px_per_m) + 1) + spread
    dot_keep = _blur_loss(cfg.dot_size_m * px_per_m, blur_px, sharp_px)
    joint_keep = _blur_loss(cfg.joint_max_width_m * px_per_m, blur_px, sharp_px)
    # bright dots (``_bright_ridges``, without a valid mask or a spread) and dark joints (``_joint_cuts``)
    bright = _side_contrast(light, d)
    bright_floor = _noise_floor(bright, None, cfg=cfg)
    lit = _lit(light, black_ref, cfg=cfg)
    cut = _side_contrast(cv2.bitwise_not(light), d_joint)
    cut_texture = _noise_floor(cut, None, cfg=cfg)
    out = []
    for c in cfgs:
        need = cv2.max(_relative_need(level, c.ridge_rel_contrast * dot_keep, cfg=c, black=black_ref), bright_floor)
        out.append((cv2.bitwise_and(cv2.compare(bright, need, cv2.CMP_GT), lit),
                    _joint_cuts(cut, cut_texture, level, cfg=c, bright_ref=bright_ref, keep=joint_keep, black=black_ref)))
    return out


def as_mask(valid: np.ndarray) -> np.ndarray:
    """A bool or 0/255 mask as uint8 0/255 (what OpenCV's masked ops take)."""
    return valid if valid.dtype == np.uint8 else valid.astype(np.uint8) * 255


def marking_half_width_px(m_per_px: float, *, cfg: ThresholdConfig) -> int:
    """Distance (px) from a marking's centre at which the road is sampled on each side."""
    return max(2, math.ceil(0.5 * cfg.marking_max_width_m / max(m_per_px, 1e-6)) + 1)


def lane_mask(
    image_bgr: np.ndarray,
    *,
    cfg: ThresholdConfig,
    m_per_px: float | None = None,
    valid: np.ndarray | None = None,
    black: float = 0.0,
) -> np.ndarray:
    """Return the lane-marking mask of a colour image.

    Parameters
    ----------
    image_bgr : ndarray (H, W, 3) uint8, BGR
        Best a metric bird's-eye view; a plain frame works with a width-based guess.
    cfg : ThresholdConfig
    m_per_px : float, optional
        Metres per px across the road (bird's-eye view). Default: a marking is taken to be
        about 1 % of the image width wide (a near-field guess for plain frames).
    valid : ndarray (H, W) bool or uint8 0/255, optional
        Pixels that see the road (e.g. ``geometry.road.mask_bev_valid``); others are never paint.
    black : float, optional
        The frame's lifted black level (``haze_black``, e.g. ``markings.cues.view_black``):
        the relative margin counts from it (see ``marking_mask``).

    Returns
    -------
    mask : ndarray (H, W) uint8, 0 or 255
    """
    light, yel = colour_features(image_bgr)
    return marking_mask(light, yel, functools.partial(darkest_channel, image_bgr),
                        functools.partial(cv2.cvtColor, image_bgr, cv2.COLOR_BGR2GRAY), cfg=cfg, m_per_px=m_per_px,
                        valid=valid, black=black)


def marking_mask(
    light: np.ndarray,
    yel: np.ndarray,
    darkest: np.ndarray | Callable[[], np.ndarray] | None = None,
    raw: np.ndarray | Callable[[], np.ndarray] | None = None,
    *,
    cfg: ThresholdConfig,
    m_per_px: float | None = None,
    valid: np.ndarray | None = None,
    black: float = 0.0,
    spread_px: np.ndarray | None = None,
) -> np.ndarray:
    """``lane_mask`` from the feature images (``io.yuv.colour_features`` /
    ``io.yuv.yuv_features``, or a frame's ``bev_features``). ``darkest``, the view's
    darkest colour channel or a function that makes it (``io.yuv.darkest_channel`` /
    ``yuv_darkest``), adds the paint that saturation hides in the gray
    (``_saturated_ridges``); without it only the gray and yellowness are tested. ``raw``,
    the view's gray before the 3-px smoothing (or its maker; only over-exposed views ask),
    tells which paint has clipped (``_saturating_floor``); without it the smoothed gray does.
    ``black``, the frame's lifted black level (``haze_black``; 0 on a clear frame): haze
    scales every contrast down and lifts every level, so the gray's relative margin counts
    from it, as the dots' and joints' do. ``spread_px`` (per view row, ``paint_spread_px``):
    on a blurred frame, how much further out the gray and yellowness tests sample the road."""
    h, w = light.shape[:2]
    if m_per_px is None:
        m_per_px = cfg.marking_max_width_m / max(0.01 * w, 1.0)
    d = marking_half_width_px(m_per_px, cfg=cfg)
    level = _road_level(light, d)
    white = _bright_ridges(light, level, d, cfg=cfg, valid=valid, black=black, saturating=True, raw=raw,
                           spread_px=spread_px, clip_run_px=max(1, round(cfg.clip_paint_min_m / max(m_per_px, 1e-6))))
    saturated = None if darkest is None else _saturated_ridges(level, darkest, d, cfg=cfg, valid=valid)
    if saturated is not None:
        white = cv2.bitwise_or(white, saturated)
    yellow = cv2.bitwise_and(
        cv2.compare(_side_contrast_rows(yel, d, spread_px), float(cfg.yellow_min_b), cv2.CMP_GT),
        cv2.compare(yel, float(cfg.yellow_abs_b), cv2.CMP_GT),
    )
    mask = cv2.bitwise_or(white, yellow)
    if valid is not None:
        mask = cv2.bitwise_and(mask, as_mask(valid))
    # Paint is elongated along the road (vertical in the bird's-eye view): an opening
    # with a short vertical bar drops specks but keeps every marking.
    run_px = round(cfg.min_length_m / max(m_per_px, 1e-6))
    if run_px > 1 and h > run_px:
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((run_px, 1), np.uint8))
    return mask


__all__ = ["as_mask", "blurred_paint_config", "clip_share", "deblock_grid", "denoise_share", "denoised_frame", "haze_black", "lane_mask", "least_clipped_frame", "marking_half_width_px", "marking_mask", "night_config", "night_share", "night_view_config",
           "frame_noise_sigma", "paint_spread_px", "noise_sigma", "percentile_u8", "quantiles_u8", "thin_cue_sets", "thin_cues", "CUE_MARGINS"]
