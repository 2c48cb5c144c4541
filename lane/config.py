"""Every threshold and size of the pipeline, each with a one-line reason.

Geometry is given as fractions of the frame width/height (never pixels); sizes in the
bird's-eye view are fractions of the bird's-eye width/height, which itself is derived from
the frame. Sections are frozen dataclasses grouped in ``LaneConfig``; ``LaneConfig.from_dict``
accepts a nested mapping (e.g. loaded from JSON) and rejects unknown keys by name.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class HudConfig:
    inset: bool = True                 # bird's-eye inset on by default (issue 3)
    lane_alpha: float = 0.3            # lane-area fill opacity: road stays visible under it
    inset_width_frac: float = 0.24     # widest inset as a share of frame width: leaves the road ahead free
    panel_keep: float = 0.35           # share of the picture kept under the panel: text contrast, scene still visible
    min_text_scale: float = 0.5        # text never shrinks below half of its 720p size: Hershey glyphs blur below
    numbers_hold_s: float = 0.25       # radius/offset on the panel refresh at most 4x a second: readable, not flicker


@dataclass(frozen=True)
class TrackingConfig:
    """Kalman tracking, gating, scale (lane/tracking/tracker.py); direction, departure, line type (lane/tracking/votes.py).

    Lengths in metres, angles in radians (slopes; small-angle), curvature in 1/m, times in s.
    """

    # --- gating against the prediction (brief: offset within 0.5 m, heading within 0.1 rad)
    gate_lateral_m: float = 0.5          # a line's x at the car may move this far from prediction
    gate_heading_rad: float = 0.1        # a line's direction may differ this much from prediction
    gate_curvature_per_m: float = 0.004  # loose: per-line curvature is noisy; rejects hooks (R < ~250 m off)
    gate_sigma: float = 3.0              # gates widen to this many predicted sigmas while bridging
    gate_lateral_max_m: float = 1.2      # ...but never beyond this: the next lane line is ~3.7 m away
    # --- pair plausibility (with each other, with or without a prediction)
    width_min_m: float = 2.5             # narrowest plausible lane (work zones, ramps)
    width_max_m: float = 5.0             # widest plausible lane (shoulders are wider and excluded)
    width_gate_m: float = 0.6            # measured width may differ this much from the tracked width
    parallel_max_rad: float = 0.2        # slope difference of a pair; allows an imperfect bird's-eye pitch
    parallel_gate_rad: float = 0.06      # slope difference vs the tracked spread once tracking
    curvature_agree_per_m: float = 0.004 # left and right curvature must agree this well, or within 3 sigma of fit noise
    camera_outside_m: float = 0.6        # a fresh pair must enclose the camera, give or take this
    # --- bridging and (re)acquisition
    max_predicted_frames: int = 12       # ~0.5 s at 25 fps bridged on prediction alone, then lost
    reacquire_frames: int = 4            # a refused self-consistent pair this long replaces the track if as lane-like
    reacquire_max_frames: int = 10       # ...and in any case after this long (the track is what is wrong)
    width_prior_sd_m: float = 0.35       # real lanes are 3.3-4.0 m: spread around the nominal width
    spread_prior_rad: float = 0.05       # a re-aimed view keeps the two lines within ~3 deg of parallel
    prior_drop_frames: int = 4           # a side unseen this long gets a fresh window search, not a band
    acquire_single_line: bool = True     # a lone line may start a track (stills), with nominal width
    nominal_width_m: float = 3.7         # US/EU highway lane; prior width for a single-line start
    # A lone line out of the start bounds on a view whose scale is the default camera height's
    # may start at the middle of the plausible heights that put it in bounds (tracking.model.
    # prior_scale_ratio). CULane 0.67 -> 0.87 with it; the inferred line follows the still's
    # segment VP, which moves ~10 px under JPEG 95 (tests/test_robustness, CULane 04800).
    single_prior_scale: bool = True
    single_min_coverage: float = 0.5     # a lone starting line must be line-like: cracks, chessboards ~0.3; blurred dots 0.5
    single_min_extent: float = 0.2       # ...and span this fraction of the view height (~6 m: blurred dots light the near 6-7 m)
    lane_change_offset_frac: float = 0.3 # lane-change re-labelling only when |offset| > this * width
    lane_change_margin_m: float = 0.1    # the car centre this far past a line puts it in the next lane (no toggling)
    # --- Kalman noise (1-sigma); state is offset, offset rate, heading, curvature, width, spread
    meas_lateral_m: float = 0.06         # a line's x at the car from one frame's fit
    meas_heading_rad: float = 0.012      # a line's slope at the car from one frame's fit
    meas_curvature_per_m: float = 0.0006 # per-line 2nd derivative; the bird's-eye view is short
    proc_lateral_accel_mps2: float = 0.6 # lateral acceleration of a car drifting or changing lanes
    proc_heading_rad_per_s: float = 0.05 # yaw relative to the lane (steering corrections)
    proc_curvature_per_m_per_s: float = 0.0006  # clothoid entries at highway speed
    proc_width_m_per_s: float = 0.05     # lanes widen or narrow slowly
    proc_spread_rad_per_s: float = 0.02  # bird's-eye line divergence changes with pitch (bumps)
    rate_decay_s: float = 2.0            # the offset rate relaxes to 0 with this time constant when unseen
    # --- metre scale (refined from the measured lane width)
    scale_lane_width_m: float = 3.7      # assumed true lane width that fixes the metre scale
    scale_gain: float = 0.03             # per-frame weight of a new width observation (slow average)
    scale_max_step: float = 0.003        # max relative scale change per frame: never a jump
    scale_max_correction: float = 1.6    # refined scale stays within [1/x, x] of the geometry's estimate
    # --- radius and direction (|curvature| thresholds, 1/m)
    straight_curvature_per_m: float = 1.0 / 3000.0  # below this radius_m is inf (straight)
    direction_slight_per_m: float = 1.0 / 2500.0    # R < 2.5 km: a slight curve a driver notices
    direction_strong_per_m: float = 1.0 / 700.0     # R < 700 m: near a 110 km/h highway's design minimum, steady steering
    direction_hysteresis: float = 0.2    # the class shown keeps its interval 20 % wider: no votes flip at a threshold
    direction_window: int = 10           # frames voted over (brief: ~10)
    direction_min_votes: int = 6         # a new class needs this many of the window to take over
    # --- departure
    car_width_m: float = 1.8             # typical passenger car; its edges reach the line first
    departure_margin_m: float = 0.0      # warn once an edge is within this of the line (0 = touching)
    departure_ttc_s: float = 1.0         # warn when the line will be crossed within this time
    departure_min_rate_mps: float = 0.1  # slower lateral drift is noise, not an approach
    departure_enter_frames: int = 2      # consecutive warning frames to raise a warning
    departure_exit_frames: int = 6       # consecutive clear frames to drop it
    # --- line type from coverage
    line_type_gain: float = 0.15         # weight of one frame's coverage in the running average
    line_type_min_frames: int = 5        # measured frames before a type is claimed
    solid_above: float = 0.75            # average coverage above this: solid
    dashed_below: float = 0.6            # below this: dashed (between: keep the previous type)
    # --- confidence
    confidence_partial: float = 0.6      # one line measured, the other inferred from the width
    confidence_predicted: float = 0.45   # first bridged frame; falls linearly to 0 at the limit

    def __post_init__(self) -> None:
        # Values that would silently break the tracker (divisions, empty ranges) fail here.
        for name in ("gate_lateral_m", "gate_heading_rad", "meas_lateral_m", "meas_heading_rad",
                     "meas_curvature_per_m", "rate_decay_s", "scale_lane_width_m", "nominal_width_m",
                     "width_prior_sd_m", "spread_prior_rad"):
            if not getattr(self, name) > 0:
                raise ValueError(f"`tracking.{name}` must be > 0, got {getattr(self, name)!r}")
        if not 0 < self.width_min_m < self.width_max_m:
            raise ValueError("`tracking.width_min_m` must be > 0 and below `tracking.width_max_m`")
        if not 0 <= self.direction_slight_per_m < self.direction_strong_per_m:
            raise ValueError("`tracking.direction_slight_per_m` must be >= 0 and below `direction_strong_per_m`")
        if not 0 <= self.dashed_below <= self.solid_above <= 1:
            raise ValueError("`tracking.dashed_below` <= `tracking.solid_above` must lie in 0..1")
        if self.scale_max_correction < 1 or self.scale_max_step < 0:
            raise ValueError("`tracking.scale_max_correction` must be >= 1 and `scale_max_step` >= 0")


@dataclass(frozen=True)
class ThresholdConfig:
    """Marking mask, computed on the small bird's-eye colour image (lane/markings/threshold.py).

    Widths are metres on the road (converted with the view's m_per_px); levels are 0-255.
    """

    marking_max_width_m: float = 0.30    # 10-15 cm paint, blurred/widened by the warp: wider is not paint
    ridge_min_contrast: float = 8.0      # lightness above BOTH sides, at least: two-sided JPEG ringing (+-4 levels)
    ridge_noise_factor: float = 4.0      # ...and this many times the road's texture (95th pct contrast; 12-20 in daylight)
    noise_quantile: float = 0.95         # the texture statistic: paint lights < 6 % of road px, so this is road
    ridge_rel_contrast: float = 0.12     # ...and this fraction of the local road level (bright concrete)
    night_rel_contrast: float = 0.06     # ...at night (no sun: no sunlit gaps between shadows): worn paint at 8-10 % of the lit road
    night_scene_ratio: tuple = (0.35, 0.55)  # night: frame median over the near road, both from black, below this (CULane night <= 0.28 in every condition, day >= 0.67), ramped
    ridge_headroom: float = 0.5          # ...capped at this share of 255 - level: saturated paint on bright road
    ridge_clip_level: int = 250          # ...and that cap only on pixels this bright (the paint itself clipped)
    clip_raw_contrast: bool = True       # ...and a clipped pixel's contrast read on the gray before the 3-px smoothing too: clipped paint keeps 1/3-1/2 of its contrast once smoothed (TuSimple 25440 at +1.75 stops: 16-20 against 27-41)
    clip_paint_min_m: float = 0.10       # ...of clipped runs at least this wide across the road (the narrowest paint; 2 px of the 5 cm view): single clipped specks (JPEG, a night cone's noise) keep the smoothed test (CULane 01950 at +1.5 stops: 0.97 -> 0.73 without)
    clip_room_contrasts: float = 1.5     # ...and no paint where the road level leaves less than this many ridge_min_contrast below 255: JPEG specks on clipped concrete (0: off)
    yellow_min_b: float = 14.0           # yellowness (R+G)/2-B above both sides: yellow paint on concrete
    yellow_abs_b: float = 30.0           # yellowness of clearly yellow paint (grey and white are ~0)
    use_joints: bool = True              # a side without paint may follow raised dots + concrete slab joints (Botts' dots roads)
    joint_min_contrast: float = 8.0      # a joint is this much darker than the slab on both sides...
    joint_noise_share: float = 1.0       # ...and than this share of the texture floor (0.7: more joints, less stable)
    joint_min_level: float = 110.0       # ...only on bright road (concrete), out of a 255 bright end; asphalt seams are darker
    bright_ref_quantile: float = 0.995   # the frame's "bright end" (paint, lit cars) that exposure is judged by
    black_ref_quantile: float = 0.005    # ...and its black level (tyres, shadows): relative contrast counts from it (haze)
    haze_black_ratio: tuple = (0.25, 0.35)  # ...when it is lifted to this share of the bright end (clear <= 0.21, haze >= 0.35), ramped
    paint_max_fill: float = 0.10         # paint lights <= 6 % of a road view (measured on all videos); noise 15 %+
    sparse_max_fill: float = 0.02        # dots+joints fallback only when they light < 2 % of the view (roads ~0.5 %, noise 10 %+)
    dot_max_length_m: float = 1.5        # raised dots are 10-15 cm long (stretched far away): longer bright runs are paint
    dot_size_m: float = 0.10             # raised dots are about 10 cm across: what blur spreads them from
    dot_weak_share: float = 0.5          # blurred frame: dots with this share of the needed contrast count in a row (1: off)...
    dot_weak_ramp: tuple = (0.95, 1.05)  # ...the share ramped in between these multiples of the sharp blur (cue_sharp_blur_frac), no frame on a step: TuSimple's dotted stills read 0.72-0.92x clean (14900 0.92x), 1755 at a defocus of 0.0025 1.07x and needs the whole weak test; from 0.7x (1755 at 0.002, 0.84x, found) clean dotted frames got weak dots: stability 68 -> 63 of 80
    dot_row_min: int = 4                 # ...of at least this many dots (texture specks do not line up)...
    dot_row_gap_m: float = 1.6           # ...each this close to the next, end to end (dots repeat ~1-1.5 m)...
    dot_row_lateral_m: float = 0.1       # ...and beside it by at most this (one dot's width)...
    dot_row_heading: float = 0.1         # ...plus this per metre of gap (a line's heading in a rough view)
    cue_denoise_sd: tuple = (3.0, 4.5)   # dots/joints strips averaged over 3 rows from this pixel-noise sd (clean <= 1.8, +1.5 stops 3, noise 10: 5-7), ramped
    frame_denoise_sd: tuple = (3.0, 4.5)  # whole frame smoothed from this pixel-noise sd (clean <= 1.2, +1.5 stops <= 2.4, noise 6: 3.6-4.8, noise 10: 5.4-7.3), ramped
    frame_denoise_every: int = 10        # ...its share re-measured every this many frames of a video (the noise follows the light)
    blur_idle_below: float = 0.8         # ...a video's frame blur (the paint test's, lines.detect.road_blur_px) measured under this share of the sharp reference (cue_sharp_blur_frac) changes nothing (the paint test follows only a blur above it)...
    blur_idle_every: int = 50            # ...so it is re-measured every this many frames instead of every frame_denoise_every (a 720p measure ~3 ms: ~0.3 ms a frame less; a focus that blurs sets in within 2 s at 25 fps)
    frame_denoise_px: float = 1.0        # ...by a Gaussian this wide (sigma, px: the noise is per px): noise / 3.5, a 3 px far line keeps its peak
    desmear: bool = True                 # a frame smeared by a streak (geometry.smear.frame_box_smear) has it inverted along its direction (io.desmear) before the lane stages
    desmear_max_frac: float = 0.04       # ...streaks up to this long (width frac) are looked for (the suite's 0.008-0.02)
    desmear_agree: tuple = (0.5, 2.0)    # ...the cepstrum's length (as a sigma, L / sqrt 12) must lie within these times the gradient measure's (motion 0.012: 0.8-1.6; defocus: 3+)
    desmear_min_prominence: float = 3.0  # ...and its cepstral peak must stand this many median deviations out (sharp synthetic roads 1.0-2.1, defocus <= 3.0 at lengths 3x+ off; streaks 2-20, most 3.3+)
    desmear_every: int = 25              # ...a video's streak re-measured every this many frames (a measurement ~10 ms at 720p: every 10 frames cost the lane stage 1 ms a frame, 320 -> 243 fps)
    desmear_idle_every: int = 50         # ...and every this many after a measurement that found none (the common case: no frame of the shared videos has one; ~0.15 ms a 720p frame less, a streak that sets in is found within 2 s at 25 fps)
    desmear_reg: float = 0.02            # ...the inverse regularised by this (gain at most 1 / (2 sqrt(reg)), 3.5x: 0.01 and 0.005 ring on the far field)
    deblock_excess: tuple = (0.5, 1.0)   # frame's 8x8 JPEG grid steps taken out from this step excess each way (levels, io.blocks.block_excess: none ~0, stills as saved 0.1-0.3, TuSimple 0601 ~1, re-encoded at 80 0.6-1, at 50-20 1.1-3.7), ramped...
    deblock_max_step: float = 4.0        # ...of the steps across a grid line up to this many times that excess (larger ones are real edges): the staircase of a quantised dark gradient, not the picture
    clip_frame_share: tuple = (0.04, 0.08)  # share of the road rows' gray at ridge_clip_level or above (over-exposure) from which the frame is seen in its darkest channel min(B, G, R), ramped (TuSimple clean <= 0.006, +1 stops <= 0.02, +1.5: 0-0.15, +2: 0.005-0.5; CULane night +2 <= 0.035, its clipped headlight cone: a small share of the darkest channel there moved a night pair, 0.82 -> 0.78)
    clip_frame_top_frac: float = 0.4     # ...the road rows: those below this share of the frame's height (the sky above clips by day)
    paint_follows_blur: bool = True      # a blurrier frame than cue_sharp_blur_frac: the paint test samples the road beyond the blur's spread (a wider, lower ridge)...
    paint_spread_sigmas: float = 1.0     # ...this many of the blur's sigmas (beyond the sharp one's) further out each side: the sharp distance leaves a 15 cm line 12 cm of road already
    paint_blur_power: float = 1.0        # blurrier than cue_sharp_blur_frac: the paint test's fixed margins scaled by (sharp / blur) ** this (a step's gradient: 1 / sigma; 0: off)...
    paint_blur_min_keep: float = 0.5     # ...never below this share (the texture floor, measured in the blurred frame, is kept)
    cue_sharp_blur_frac: float = 0.0029  # edge blur (sigma / width) of sharp footage: blurrier frames' dots/joints need less
    joint_max_width_m: float = 0.08      # joints are cuts a few cm wide: wider dark bands (tyre tracks) are not
    joint_min_length_m: float = 0.5      # joints are long straight cuts: shorter dark specks are texture
    joint_weak_share: float = 0.5        # blurred across the lines: joints with this share of every joint margin (1: off)...
    joint_weak_run_m: float = 1.0        # ...count where they run this far along the road (texture specks do not line up)...
    joint_weak_ramp: tuple = (1.0, 1.5)  # ...the share ramped in between these multiples of the sharp across blur (no frame on an edge)
    dark_floor_l: float = 40.0           # markings are never this dark: shadows and night noise out...
    dark_floor_rel: float = 0.4          # ...nor darker than this share of the road's median (dark frames)
    min_length_m: float = 0.15           # paint runs along the road: shorter vertical specks are noise (0: off)


@dataclass(frozen=True)
class GeometryConfig:
    """Automatic road geometry and the bird's-eye view (lane/geometry/road.py, lane/geometry/horizon.py).

    Image positions are fractions of frame width/height; lengths on the road in metres.
    """

    focal_frac: float = 0.9              # assumed focal length / width (~70 deg HFOV dash-cams; CarND ~0.9)
    default_vanishing_point_frac: tuple = (0.5, 0.52)  # fallback VP: dash-cams look level, VP near mid-height
    default_camera_height_m: float = 1.4  # scale when no lane width is measured: a car's windscreen height
    camera_height_range_m: tuple = (1.0, 2.4)  # car to van; lane widths implying other heights are wrong pairs
    override_vanishing_point_frac: tuple = ()  # (x, y) fractions: skip estimation (source="config")
    override_bottom_frac: float = 0.0    # > 0: lowest road row / height (hood edge), skips hood detection
    override_lane_width_frac: float = 0.0  # > 0: ego lane width at the bottom row / width: the scale (not measured)
    lane_width_m: float = 3.7            # US highway lane: the first metre scale (tracker refines it)
    bev_half_width_lanes: float = 1.25   # view reaches 1.25 lanes each side: ego lines even mid lane change
    bev_length_m: float = 30.0           # distance covered ahead of the nearest road row: enough for a curve
    bev_m_per_px: float = 0.05           # 5 cm px: a 15 cm marking is 3 px, view is ~180x600 (cheap)
    draw_ahead_m: float = 60.0           # fitted lines are drawn/reported this far ahead (extrapolated)
    vp_search_top_frac: float = 0.25     # line segments are looked for below this row fraction (sky out)
    vp_min_segment_frac: float = 0.025   # Hough segment length / width: shorter is texture
    vp_canny_low: float = 0.5            # Canny thresholds as multiples of the frame's median grey:
    vp_canny_high: float = 1.2           # ...dark and bright footage give similar edge density
    vp_canny_headroom: float = 3.0       # ...that grey capped at this many times the levels left above it (binds from 191: over-exposed roads, whose edges clip at 255; TuSimple clean medians ~125-130, +1 stop ~170-176)
    vp_max_gap_frac: float = 0.008       # Hough joins collinear edge pieces this close (width frac)
    vp_segment_finder: str = "hough_p"   # VP segments: "hough_p" (OpenCV's probabilistic Hough: visits the edges in a seeded random order, so a few changed pixels redraw the set) or "chains" (straight pieces of same-direction edge chains: a function of the edge set)
    vp_chain_tolerance_frac: float = 0.0025  # "chains": a piece is straight while no pixel lies further than this (width frac) off its axis
    vp_chain_join: bool = True           # "chains": straight pieces on one line with gaps up to vp_chain_join_gap_frac are joined before the length need (a noisy or broken edge is one segment, as HoughLinesP joins it)
    vp_chain_join_gap_frac: float = 0.03  # "chains" joining: the largest gap (width frac) along the line between two joined pieces (a dashed line's short gaps, a noisy edge's breaks; HoughLinesP's vp_max_gap_frac is 0.008)
    vp_chain_join_min_frac: float = 0.012  # "chains" joining: straight pieces this long (width frac, 7.7 px at 640; shorter ones are noise's) take part, the length need is asked of the joined segment
    vp_black_quantile: float = 0.005     # no VP on a hazed frame: Canny thresholds counted from the road region's black level (this quantile)...
    vp_haze_black_ratio: tuple = (0.25, 0.35)  # ...once haze lifts it to this share of the bright end (clear <= 0.21), ramped
    vp_haze_margin: float = 1.25         # ...and that VP kept only if thresholds this much higher find it too (no knife edge)
    vp_hood_margin: float = 1.25         # no VP, a hood: support counted above the hood must clear the need by this, and thresholds this much higher find the VP too
    vp_bright_quantile: float = 0.995    # the road region's bright end (paint, lamps)...
    vp_dim_bright_level: float = 128.0   # ...below this level the frame is under-exposed: Canny's floors scale down with it
    vp_retry_edge_scale: float = 0.66    # no VP found: retry once with Canny thresholds scaled by this
    vp_floor_follows_blur: bool = True   # a blurred frame's last VP retries scale Canny's fixed floors by each retry's share (sharp / blur, a far line's bar_gradient_keep): a dark night road's edges sit under the floors whatever the median's multiples (the retries found the same edges)
    vp_far_line_frac: float = 0.004      # a far lane line's width / frame width (15 cm ~30 m ahead): on a blurred frame thinner than the blur, its edges fall as 1 / sigma^2, so a last VP retry scales Canny by what such a line keeps
    vp_follows_smear: bool = True        # a frame that gives no VP and is smeared (geometry.smear) is voted again with Canny following the blur the smear leaves on ~45 degree lines' edges (geometry.smear.lane_edge_blur_px): shaken up and down, a frame's strongest edges (poles, smeared lights) stay sharp while the lines' edges blur
    vp_smear_sharp_frac: float = 0.0025  # ...a smear beyond the one sharp footage reads (sigma / width, quadrature; shared frames clean 0.0011-0.0018, defocus 0.003 up to 0.0031, a smear of 0.012 of the width 0.0037-0.0050)
    vp_sharp_blur_frac: float = 0.0027   # edge blur (sigma / width) of sharp footage: blurrier frames get lower Canny thresholds
    vp_min_angle_deg: float = 15.0       # flatter segments (horizon, car edges) are not road lines
    vp_max_angle_deg: float = 80.0       # near-vertical ones are poles and trees
    vp_tolerance_frac: float = 0.012     # a segment votes for a VP within this of its line (width frac)
    vp_min_support_frac: float = 0.12    # VP needs this much depth-weighted segment length (support units, below)
    vp_support_aspect: float = 16 / 9    # support unit = min(width, this * height): wide frames have short road lines
    # no usable VP: horizon rows tried (TuSimple ~0.33, CarND ~0.58)
    fallback_horizon_fracs: tuple = (0.3, 0.36, 0.42, 0.48, 0.54, 0.6)
    fallback_horizon_step: float = 0.03  # ...then the best row's neighbours this far up and down
    fallback_max_spread: float = 0.04    # ...one wins only if its two lines are this parallel (slope difference)
    pitch_prior_step: float = 0.015     # ...but a segment VP's own row is tried first: brackets this high (h frac), nearest first
    fallback_clear_spread: float = 0.08  # ...or this parallel, when every other row's lane is...
    fallback_clear_margin: float = 2.0   # ...this many times less parallel (the clearly best row)
    fallback_clear_agree_frac: float = 0.05  # ...and its lines meet within this of its horizon row (height frac)
    aim_min_pixel_share: float = 0.5     # ...and its weaker line must keep this share of the first pair's weaker line's pixels: half the evidence is another pick (152 re-aims, shared stills x 14 conditions: median 1.0, 0.57-3.5; 0.41 / 0.47 refused)
    aim_max_spread_gain: float = 0.05    # a fresh pair re-aimed at its own VP may come out this much less parallel (fit noise); more is other lines (0.072-0.17 measured)
    still_dither_phases: tuple = (1 / 3, 2 / 3)  # a fresh start's pair is measured again on grids shifted by these bev px
    dither_same_line_m: float = 0.3      # ...a phase's line further than this from the first is another line: not averaged
    lone_line_same_m: float = 0.1        # a one-line view's line must stay within this (bottom row) through the horizon search, or give way to a better seen one (kept: 0-0.03 m; lost: 0.2 m+)
    vp_min_side_frac: float = 0.02       # depth-weighted segment length each side of the VP must reach (support units)
    vp_min_inlier_frac: float = 0.15     # share of all segment length through the VP: noise has ~none
    vp_blend: float = 0.3                # weight of a new estimate against the previous one (stable video)
    vp_jump_frac: float = 0.04           # a new VP further than this (width frac) from the settled one is ignored
    line_vp_samples: int = 15            # measured frames whose lane-line VPs (median) re-aim the view
    line_vp_min_shift_frac: float = 0.004  # ...only when the median moved this much (width frac): no churn
    tangent_beyond_measured: bool = True  # a still's line goes on along its tangent past its farthest measured row: no extrapolated bend
    aim_min_shift_frac: float = 0.0      # a fresh start re-aims at its pair's VP when it moved this much (0: always; 0.004 was a knife edge)
    hood_search_frac: float = 0.15       # the hood edge is searched in this bottom fraction (CarND: 8 %)
    hood_min_edge: float = 40.0          # median |d gray/dy| along the hood edge row (CarND ~120; shadows less)
    hood_deep_frac: float = 0.35         # a deeper hood is looked for this far up (CULane's covers 31 % of the frame)
    hood_deep_min_edge: float = 0.25     # ...its edge at least this share of the road level above it: follows exposure (CULane night 0.36-0.7)
    hood_deep_rel: float = 4.0           # ...and this many times the band's median row edge: it stands out, road texture does not
    hood_dark_ratio: float = 0.7         # ...with the hood below darker than this share of the road just above it
    hood_unlit_ratio: float = 0.4        # or, not standing out (a glossy hood mirrors the lit road), most of it below this share (CULane night 0.08-0.28; daylight road >= 0.54)
    hood_sky_frac: float = 0.2           # ...and only at night: the road above it brighter than this top band of the frame
    hood_black_quantile: float = 0.005   # at night the dark-hood tests count from the black level, this quantile (haze lifts it)
    hood_night_sky_share: float = 0.6    # ...night: sky above black < this share of the road's (CULane 0.15-0.34, day ~1-2)
    reestimate_every: int = 50           # frames between geometry re-estimates (2 s at 25 fps)
    warmup_frames: int = 5               # first frames each re-estimate geometry (then blend settles)

    def __post_init__(self) -> None:
        vp = self.override_vanishing_point_frac
        if len(vp) not in (0, 2) or not all(0 < v < 1 for v in vp):
            raise ValueError("`geometry.override_vanishing_point_frac` must be [] or [x, y] fractions in (0, 1)")
        if not 0 <= self.override_bottom_frac <= 1:
            raise ValueError("`geometry.override_bottom_frac` must lie in 0..1 (0: detect the hood)")
        if not 0 <= self.override_lane_width_frac <= 2:
            raise ValueError("`geometry.override_lane_width_frac` must lie in 0..2 (0: measure the lane)")
        if not all(0 < p < 1 for p in self.still_dither_phases):
            raise ValueError("`geometry.still_dither_phases` must be fractions of a bird's-eye px in (0, 1)")
        if not 0 <= self.hood_black_quantile < 0.5:
            raise ValueError("`geometry.hood_black_quantile` must lie in 0..0.5 (0: the darkest pixel)")


@dataclass(frozen=True)
class SearchConfig:
    """Histogram + sliding windows and the band search (lane/lines/search.py); sizes in metres."""

    n_windows: int = 9                   # brief: about 9 windows
    margin_m: float = 0.55               # brief: 100 px at 1280 (lane ~700 px) = 0.14 lane = ~0.5 m
    band_margin_m: float = 0.4           # band around the previous fit: a frame moves the line little
    refine_band_m: float = 0.2           # second pass this close to the first fit: paint only, no clutter
    recentre_min_rows_frac: float = 0.25 # brief: re-centre on > ~50 px: here >= 25 % of window rows lit
    min_rows_frac: float = 0.08          # a line needs pixels on this fraction of rows (one 3 m dash ~ 10 %)
    min_span_frac: float = 0.2           # ...spread over this fraction of the view height (fits need extent)
    sparse_min_rows_frac: float = 0.04   # dots/joints fallback: a line of sparse dots lights fewer rows
    peak_min_px_frac: float = 0.03       # histogram peak must hold pixels in this fraction of lower-half rows
    histogram_smooth_m: float = 0.3      # histogram smoothing: one marking is one peak
    max_residual_m: float = 0.12         # robust fit: rows further than this from the first fit are dropped
    max_rms_m: float = 0.08              # paint centroids lie within a few cm of a smooth curve; noise does not
    min_inlier_frac: float = 0.6         # most lit rows must agree with the fit, else it is clutter
    max_curvature_px: float = 0.002      # |a| above this is a hook, not a road (R < ~12 m at 5 cm px)
    shared_curvature: bool = True        # both lines refitted with one bend: clutter on one side is outvoted
    straight_if_short_frac: float = 0.4  # lines shorter than this fraction of the view are fitted straight
    debug: bool = True                   # keep the bird's-eye mask + windows for the HUD inset (cheap)


@dataclass(frozen=True)
class VehicleConfig:
    """The vehicle ahead (lane/vehicles/): dark contact band, side edges, its tracker."""

    enabled: bool = True                 # off: no vehicle search (the feature's cost can be measured)
    search_every: int = 2                # a video's frames searched: every this many (1: all); the tracker predicts its tracks between (a car moves ~1 m in 0.04 s; the search is ~0.8 ms of a 720p frame)
    min_distance_m: float = 6.0          # nearer, a car's contact row is under the hood / frame edge
    max_distance_m: float = 80.0         # farther, a 1.8 m car is < 26 px at 720p: too few rows to place it
    default_lane_width_m: float = 3.7    # lanes straight ahead of the camera this wide when no lane is tracked
    samples_per_lane: int = 16           # lateral samples across each of the three lanes (~23 cm each)
    core_half_width_m: float = 0.45      # lane-centre strip searched for the band: clear of the lane lines
    band_height_m: float = 0.2           # dark band looked at above the contact row (tyres, shadow under the car)
    road_window_m: tuple = (0.8, 5.0)    # road in front of the band, m nearer than it: the band's reference level
    min_road_gray: float = 12.0          # road darker than this (unlit, at night): no darkness ratio is measurable there
    dark_ratio: float = 0.62             # band / road below this is a contact band (under-car shadow ~0.2-0.5)
    min_width_m: float = 1.3             # narrower dark runs are tar seams, oil spots, motorbikes (not handled)
    max_width_m: float = 2.9             # wider runs are shadows across the road (bridges, trees), not one car
    edge_height_m: float = 1.0           # side edges looked for up to this height above the contact row
    edge_contrast: float = 0.08          # a side edge steps by this fraction of the road level
    min_edge_frac: float = 0.4           # both sides need an edge on this share of the rows (vertical sides)
    max_candidates: int = 4              # contact rows tried per lane, nearest first: bounds the cost
    min_symmetry: float = 0.25           # face mirrored about its axis correlates this much (real cars 0.3-0.6, synthetic 0.7+)
    lights_enabled: bool = True          # night: a pair of lit red tail lights at one height (lane/vehicles/lights.py)
    light_min_cr: int = 28               # red: chroma Cr this far above neutral (128)...
    light_hue_ratio: float = 1.4         # ...and (Cr - 128) over |Cb - 128| above this (sodium orange is ~0.7)
    light_lit_ratio: float = 1.8         # lit: the lamp's peak gray over its surround's median (unlit day lamps ~1.2)
    light_min_gray: float = 70.0         # and at least this gray level
    light_spacing_m: tuple = (1.0, 1.9)  # lamp centres of a 1.4-2.0 m wide car
    light_nominal_spacing_m: float = 1.45   # distance from the spacing when no contact row is seen (+-25 %: low confidence)
    light_height_m: tuple = (0.35, 1.5)  # lamp height above the road
    light_lamp_width_m: tuple = (0.04, 0.7)  # a lamp's width with its glow (tiny specks far off are not a near car's)
    light_max_scene_gray: float = 40.0   # frame's median gray above this: daylight, no light cue (night 10-30, day 55+)
    light_max_blobs: int = 24            # red blobs paired at most (the biggest): bounds the cost
    confirm_hits: int = 3                # detections before a track is reported (one dark frame is not a car)
    max_coast_frames: int = 3            # a confirmed track bridges this many misses (0.12 s), as predicted
    gate_m: float = 2.5                  # a detection joins a track within this distance of its prediction...
    gate_frac: float = 0.15              # ...or this fraction of the distance (far rows are coarse)
    rate_window_s: float = 0.6           # distance rate: straight-line fit over this much history
    rate_min_points: int = 5             # fewer measured frames: no closing speed
    min_closing_mps: float = 0.3         # slower closing is distance noise: no time to collision
    fcw_ttc_s: float = 2.5               # issue 12: forward collision warning under 2.5 s and closing
    fcw_enter_frames: int = 2            # consecutive frames to raise the warning
    fcw_exit_frames: int = 5             # consecutive clear frames to drop it
    follow_headway_s: float = 1.0        # issue 12: following too closely under 1.0 s of headway...
    follow_min_s: float = 3.0            # ...for more than 3 s
    follow_gap_s: float = 0.5            # a headway gap (no speed / no car) this short does not end the run


@dataclass(frozen=True)
class MotionConfig:
    """The car's own speed from the road sliding through the bird's-eye view (lane/motion/)."""

    enabled: bool = True                 # off: no speed (the feature's cost can be measured)
    strip_half_width_m: float = 2.6      # strip across the ego lane and both its lines (dashes move, solid ones do not)
    strip_m_per_px: float = 0.1          # strip columns 10 cm apart: the motion is along the road, coarse columns halve the cost
    strip_length_m: float = 12.8         # nearest road only: sharp texture, no cars in it at a safe headway
    min_strip_m: float = 8.0             # less visible road before a vehicle (a dash period is 12 m): no speed
    min_response: float = 0.3            # normalised correlation peak below this: no clear shift (nothing to measure)
    max_lateral_m: float = 0.3           # sideways shift above this between frames: not road motion
    max_speed_mps: float = 70.0          # 250 km/h: faster shifts are aliasing of the dash period
    smooth_px: float = 1.5               # strip smoothed (sigma, px) before the texture test and the correlation: noise out
    min_texture: float = 1.6             # std of the smoothed strip (grey levels) below this: blank road, no speed
    window_taper: float = 0.4            # Tukey window along the strip: this fraction of its length tapered (half each end)
    smooth_frames: int = 9               # median of 9 (0.36 s at 25 fps): a dash crossing an off view (~5 frames) is outvoted


@dataclass(frozen=True)
class FarFieldConfig:
    """Lines beyond the bird's-eye view, straight then bending (lane/lines/farfield.py)."""

    enabled: bool = True                 # off: direction from the near field alone
    every: int = 1                       # a video's far field measured on every this many frames (1: all), the last one carried between: 2 saves ~0.3 ms of a 720p frame but moves the direction vote (challenge clip: a 9-frame "Right Curve" episode gone, 12 of 251 frames differ)
    max_distance_m: float = 90.0         # markings are followed up to here (15 cm paint is ~2 px at 720p)
    search_m: float = 0.9                # each row searched this far beside the followed line
    min_contrast: float = 12.0           # a marking is this many grey levels above the road beside it
    min_points: int = 10                 # rows with paint needed for a far fit
    bend_step_m: float = 10.0            # bend start searched on this grid of distances (the class needs k, not where it starts)
    max_rms_m: float = 0.35              # far points this close to the model, or the fit is clutter
    min_deviation_m: float = 0.5         # a bend must move the line this far off the near tangent (noise ~0.1 m)


@dataclass(frozen=True)
class LaneConfig:
    hud: HudConfig = field(default_factory=HudConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    threshold: ThresholdConfig = field(default_factory=ThresholdConfig)
    geometry: GeometryConfig = field(default_factory=GeometryConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    vehicles: VehicleConfig = field(default_factory=VehicleConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    far_field: FarFieldConfig = field(default_factory=FarFieldConfig)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> LaneConfig:
        """Build a config from a nested mapping; unknown keys raise ``ValueError``."""
        return _from_dict(cls, data or {}, "config")

    @classmethod
    def from_file(cls, path: str | Path) -> LaneConfig:
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read config file {path}: {exc}") from exc
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _from_dict(cls, data: Any, where: str):
    if not isinstance(data, dict):
        raise ValueError(f"`{where}` must be a JSON object, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ValueError(f"unknown key(s) in `{where}`: {', '.join(unknown)}")
    kwargs = {}
    for name, value in data.items():
        f = fields[name]
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            kwargs[name] = _from_dict(type(default), value, f"{where}.{name}")
        elif isinstance(default, tuple):
            if not isinstance(value, (list, tuple)) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
            ):
                raise ValueError(f"`{where}.{name}` must be a list of numbers")
            kwargs[name] = tuple(float(v) for v in value)
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"`{where}.{name}` must be true or false")
            kwargs[name] = value
        elif isinstance(default, (int, float)) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"`{where}.{name}` must be a number")
            kwargs[name] = type(default)(value) if isinstance(default, float) else value
        else:
            kwargs[name] = value
    return cls(**kwargs)
