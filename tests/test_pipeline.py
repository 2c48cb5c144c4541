"""The whole pipeline on short synthetic drives with known geometry, at two resolutions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lane import Direction, FrameResult, LanePipeline
from tests.synthetic import SyntheticRoad, draw_road, road_sequence

SIZES = [(640, 360), (960, 540)]
N_FRAMES = 8


def drive(w, h, **kw) -> tuple[FrameResult, LanePipeline]:
    spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, **kw)
    pipe = LanePipeline()
    res = None
    with np.errstate(invalid="ignore"):   # synthetic.py: inf*0 above the horizon at odd sizes
        for frame in road_sequence(spec, N_FRAMES):
            res = pipe.process(frame)
    return res, pipe


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize("offset_m", [-0.6, 0.0, 0.6])
def test_offset_sign_and_size(w, h, offset_m):
    res, _ = drive(w, h, offset_m=offset_m)
    assert res.measured and res.detected
    assert res.offset_m == pytest.approx(offset_m, abs=0.15)       # metres
    assert res.lane_width_m == pytest.approx(3.7, abs=0.3)
    assert res.is_straight or abs(res.radius_m) > 1500
    assert res.direction is Direction.STRAIGHT


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize("curvature", [1 / 300, -1 / 300])
def test_curve_sign_and_rough_radius(w, h, curvature):
    res, _ = drive(w, h, curvature_per_m=curvature)
    assert res.measured
    assert math.copysign(1, res.curvature_per_m) == math.copysign(1, curvature)
    assert 150 < res.radius_m < 600                                 # drawn: 300 m
    assert res.direction is (Direction.RIGHT if curvature > 0 else Direction.LEFT)


@pytest.mark.parametrize("w,h", SIZES)
def test_result_carries_image_lines_and_debug(w, h):
    res, _pipe = drive(w, h, offset_m=0.3)
    assert res.image_from_bev is not None and res.image_from_bev.shape == (3, 3)
    assert res.debug is not None and res.debug.bev_mask is not None
    spec = SyntheticRoad(width_px=w, height_px=h, offset_m=0.3)
    rows = np.array([0.8 * h, 0.95 * h])
    want_l, want_r = spec.line_x_at_rows(rows)
    assert np.abs(res.left.x_at_image_y(rows) - want_l).max() < 0.02 * w
    assert np.abs(res.right.x_at_image_y(rows) - want_r).max() < 0.02 * w
    assert res.left.image_xy[0, 1] > res.left.image_xy[-1, 1]      # ordered bottom-up
    poly = res.lane_polygon()
    assert poly is not None and poly.dtype == np.int32


def test_reset_forgets_the_track():
    res, pipe = drive(*SIZES[0])
    pipe.reset()
    assert pipe.geometry is None
    res = pipe.process(np.zeros((360, 640, 3), np.uint8))
    assert res.frame_index == 0 and not res.detected


@pytest.mark.parametrize(
    "frame,problem",
    [
        (None, "NoneType"),
        (np.zeros((36, 64, 3), np.float32), "dtype float32"),
        (np.zeros(64, np.uint8), "1 dimensions"),
        (np.zeros((36, 64, 2), np.uint8), "2 channels"),
        (np.zeros((0, 64, 3), np.uint8), "non-empty"),
    ],
    ids=["None", "float32", "1-D", "2 channels", "empty"],
)
def test_malformed_frames_raise_value_error(frame, problem):
    with pytest.raises(ValueError, match="`frame`") as info:
        LanePipeline().process(frame)
    assert problem in str(info.value)


@pytest.mark.parametrize("w,h", SIZES)
def test_a_line_of_raised_dots_on_concrete_is_measured(w, h):
    # Geometry given in the config (fractions): this isolates the dots fallback.
    from lane import LaneConfig

    spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, left_style="dots", left_colour="white",
                         road_bgr=(150, 155, 155), offset_m=0.4)
    vx, vy = spec.vanishing_point()
    cfg = LaneConfig.from_dict({"geometry": {"override_vanishing_point_frac": [vx / w, vy / h],
                                             "override_lane_width_frac": spec.bottom_lane_width_px() / w}})
    pipe = LanePipeline(cfg)
    for frame in road_sequence(spec, N_FRAMES):
        res = pipe.process(frame)
    assert pipe.geometry.source == "config"
    assert res.measured and res.left.measured
    assert res.offset_m == pytest.approx(0.4, abs=0.15)


@pytest.mark.parametrize("w,h", SIZES)
def test_dots_beat_paint_pairs_that_cannot_be_one_lane(w, h):
    # Ego lane marked by dots only, and a bright painted stripe 2 m left of the left dots
    # (a kerb, a car's lit edge): paint alone makes a 5.7 m "lane" with the right dots,
    # so the dots on both sides must make the lane.
    from lane import LaneConfig

    spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, left_style="dots", right_style="dots",
                         left_colour="white", road_bgr=(150, 155, 155), offset_m=-0.3, neighbour_lines=False)
    stripe = spec.with_(lane_width_m=spec.lane_width_m + 4.0, left_style="solid", right_style="none")
    frame = np.maximum(draw_road(spec), draw_road(stripe))   # same road and noise: only the stripe adds
    vx, vy = spec.vanishing_point()
    cfg = LaneConfig.from_dict({"geometry": {"override_vanishing_point_frac": [vx / w, vy / h],
                                             "override_lane_width_frac": spec.bottom_lane_width_px() / w}})
    res = LanePipeline(cfg).process(frame)
    assert res.measured
    assert res.lane_width_m == pytest.approx(3.7, abs=0.3)
    assert res.offset_m == pytest.approx(-0.3, abs=0.15)


@pytest.mark.parametrize("w,h", SIZES)
@pytest.mark.parametrize(
    "scene",
    [{"left_style": "dots", "left_colour": "white", "road_bgr": (150, 155, 155)},  # few segments: no VP vote
     {"pitch_rad": 0.1}, {"pitch_rad": -0.08}],                             # horizon high / low
    ids=["dots on concrete", "pitched down", "pitched up"],
)
def test_a_single_still_finds_its_own_geometry(w, h, scene):
    spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, offset_m=0.4, **scene)
    pipe = LanePipeline()
    with np.errstate(invalid="ignore"):
        res = pipe.process(draw_road(spec))
    vx, vy = spec.vanishing_point()
    assert res.measured
    assert res.offset_m == pytest.approx(0.4, abs=0.15)
    assert pipe.geometry.vanishing_point == pytest.approx((vx, vy), abs=0.02 * w)


@pytest.mark.parametrize(
    "geometry, message",
    [({"override_vanishing_point_frac": [0.5]}, "override_vanishing_point_frac"),
     ({"override_vanishing_point_frac": [0.5, 1.5]}, "override_vanishing_point_frac"),
     ({"override_vanishing_point_frac": "middle"}, "list of numbers"),
     ({"override_bottom_frac": 1.2}, "override_bottom_frac"),
     ({"override_lane_width_frac": -0.1}, "override_lane_width_frac")],
)
def test_bad_geometry_overrides_are_refused(geometry, message):
    from lane import LaneConfig

    with pytest.raises(ValueError, match=message):
        LaneConfig.from_dict({"geometry": geometry})


def test_a_lane_width_override_sets_the_scale_while_the_vp_is_estimated():
    from lane import LaneConfig

    spec = SyntheticRoad(width_px=960, height_px=540, supersample=1, offset_m=0.4)
    # Tell it the lane is 20 % wider in the image than it is: the metric width follows.
    cfg = LaneConfig.from_dict({"geometry": {"override_lane_width_frac": 1.2 * spec.bottom_lane_width_px() / 960}})
    pipe = LanePipeline(cfg)
    with np.errstate(invalid="ignore"):
        res = pipe.process(draw_road(spec))
    assert pipe.geometry.source == "auto"
    assert pipe.geometry.lane_width_px == pytest.approx(1.2 * spec.bottom_lane_width_px(), rel=1e-6)
    assert res.measured
    assert res.lane_width_m == pytest.approx(3.7 / 1.2, rel=0.08)


def test_a_video_s_noise_is_measured_every_few_frames_and_its_smoothing_kept_between(monkeypatch):
    # The frame denoise's share follows the light, not the frame: measured on the first frame,
    # then every ``frame_denoise_every`` frames and on a new camera; the frames between are
    # smoothed by the share measured last.
    import lane.pipeline as pipeline_module
    from lane.config import ThresholdConfig

    every = ThresholdConfig().frame_denoise_every
    measured, shares = [], []
    share_of, denoise = pipeline_module.denoise_share, pipeline_module.denoised_frame
    monkeypatch.setattr(pipeline_module, "denoise_share", lambda f, cfg: measured.append(1) or share_of(f, cfg=cfg))
    monkeypatch.setattr(pipeline_module, "denoised_frame",
                        lambda f, cfg, share: shares.append(share) or denoise(f, cfg=cfg, share=share))
    spec = SyntheticRoad(width_px=640, height_px=360, supersample=1, noise_sigma=8.0)   # noisy: smoothed
    pipe = LanePipeline()
    with np.errstate(invalid="ignore"):
        frames = list(road_sequence(spec, 2 * every + 1))
    for frame in frames:
        pipe.process(frame)
    assert len(measured) == 3                      # frames 0, every, 2 * every
    assert len(shares) == len(frames) and min(shares) == 1.0
    pipe.process(np.ascontiguousarray(frames[0][:352, :624]))   # another camera: measured at once
    assert len(measured) == 4


def _small_road_video(n: int) -> tuple[LanePipeline, list[np.ndarray]]:
    """A fresh pipeline after processing ``n`` frames of a small (320x180) synthetic drive, and the frames."""
    pipe = LanePipeline()
    frames = list(road_sequence(SyntheticRoad(width_px=320, height_px=180, supersample=1), n))
    for frame in frames:
        pipe.process(frame)
    return pipe, frames


def test_a_video_s_streak_is_measured_every_desmear_every_frames_and_its_inverse_kept_between(monkeypatch):
    # The streak measure costs ~10 ms at 720p: on every frame of a video it would cost the lane
    # stage more than all its other work, so it is measured on the first frame, every
    # ``desmear_every`` frames and on a new camera, and the streak measured last is taken out
    # of the frames between.
    import lane.pipeline as pipeline_module
    from lane.config import ThresholdConfig

    every = ThresholdConfig().desmear_every
    assert every > ThresholdConfig().frame_denoise_every     # rarer than the cheap measures
    measured, applied = [], []
    desmear = pipeline_module.desmeared
    monkeypatch.setattr(LanePipeline, "_frame_streak",
                        lambda self, f: measured.append(1) or (4.0, 0.0))   # a 4 px streak along the rows
    monkeypatch.setattr(pipeline_module, "desmeared",
                        lambda f, length, angle, reg: applied.append(length) or desmear(f, length, angle, reg=reg))
    pipe, frames = _small_road_video(2 * every + 1)
    assert len(measured) == 3                      # frames 0, every, 2 * every
    assert applied == [4.0] * len(frames)          # the last streak taken out of every frame
    pipe.process(np.ascontiguousarray(frames[0][:176, :312]))   # another camera: measured at once
    assert len(measured) == 4


def test_a_video_without_a_streak_measures_it_at_the_idle_cadence_until_one_sets_in(monkeypatch):
    # most videos have no streak at all: after a measurement that found none the next one comes
    # ``desmear_idle_every`` frames later; once one is found, every ``desmear_every`` frames again
    from lane.config import ThresholdConfig

    every, idle = ThresholdConfig().desmear_every, ThresholdConfig().desmear_idle_every
    assert idle > every
    measured = []

    def streak(self, f):
        measured.append(self._index - 1)
        return (4.0, 0.0) if len(measured) >= 3 else (0.0, 0.0)   # none on the first two measures

    monkeypatch.setattr(LanePipeline, "_frame_streak", streak)
    _small_road_video(2 * idle + 2 * every + 1)
    assert measured == [0, idle, 2 * idle, 2 * idle + every, 2 * idle + 2 * every]


def _blur_measures(monkeypatch, blur_at, n: int) -> list[int]:
    """The frame indices ``road_blur_px`` is called on over ``n`` frames of ``_small_road_video``,
    with the k-th measure reading ``blur_at(k, sharp_px)``."""
    import lane.pipeline as pipeline_module

    frames_in, measured = [], []
    process = LanePipeline.process

    def counted(self, frame, **kw):
        frames_in.append(1)
        return process(self, frame, **kw)

    def blur(*_a, sharp_px, **_kw):
        measured.append(len(frames_in) - 1)
        return blur_at(len(measured) - 1, sharp_px)

    monkeypatch.setattr(LanePipeline, "process", counted)
    monkeypatch.setattr(pipeline_module, "road_blur_px", blur)
    _small_road_video(n)
    return measured


def test_a_video_s_blur_is_measured_at_the_denoise_cadence_not_the_streak_s(monkeypatch):
    # the paint test's frame blur follows the lens and the focus: re-measured every
    # ``frame_denoise_every`` frames, whatever the (rarer) streak cadence is, while it is near
    # or above the paint test's sharp reference (where the test follows it)
    from lane.config import ThresholdConfig

    every = ThresholdConfig().frame_denoise_every
    assert ThresholdConfig().desmear_every != every
    measured = _blur_measures(monkeypatch, lambda k, sharp: sharp, 2 * every + 1)
    assert measured == [0, every, 2 * every]


def test_a_blur_well_below_the_sharp_reference_is_measured_at_the_idle_cadence_until_it_rises(monkeypatch):
    # below the reference the blur changes nothing: measured ``blur_idle_every`` frames apart
    # while under ``blur_idle_below`` of it, every ``frame_denoise_every`` again once it is not
    from lane.config import ThresholdConfig

    tcfg = ThresholdConfig()
    every, idle = tcfg.frame_denoise_every, tcfg.blur_idle_every
    assert idle > every and idle % every == 0 and 0 < tcfg.blur_idle_below <= 1
    low = 0.9 * tcfg.blur_idle_below
    measured = _blur_measures(monkeypatch, lambda k, sharp: (low if k < 2 else 1.0) * sharp, 2 * idle + 2 * every + 1)
    assert measured == [0, idle, 2 * idle, 2 * idle + every, 2 * idle + 2 * every]


def test_a_view_is_measured_once_per_frame_without_a_prior(monkeypatch):
    """The searches of a still ask for some views twice; a prior-free measurement of the
    frame in process is handed out again, one with a prior (tracking) is not kept, and a new
    frame is measured afresh."""
    import lane.pipeline as lp
    from lane.geometry.road import build_geometry
    from lane.io.frames import BgrFrame

    calls = []
    real = lp.measure_lane

    def counted(frame, geometry, **kw):
        calls.append(geometry)
        return real(frame, geometry, **kw)

    monkeypatch.setattr(lp, "measure_lane", counted)
    for w, h in ((640, 360), (1280, 720)):
        spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, seed=3)
        pipe = LanePipeline()
        g = build_geometry((w, h), spec.vanishing_point(), cfg=pipe.config.geometry, bottom_y=h - 0.5)
        frame = BgrFrame(draw_road(spec))
        calls.clear()
        first = pipe._measure(frame, g)
        assert pipe._measure(frame, g, prior=(None, None)) is first and len(calls) == 1
        pipe._measure(frame, g, prior=(first.left.bev_fit, first.right.bev_fit))
        assert len(calls) == 2
        again = pipe._measure(BgrFrame(frame.data.copy()), g)
        assert again is not first and len(calls) == 3


@pytest.mark.parametrize("w,h", SIZES)
def test_a_still_s_lines_go_on_along_their_tangent_beyond_the_paint_measured(w, h):
    """On a curve whose paint fades 18 m ahead the fit's bend is measured up to there only;
    beyond it (to the view's far edge, 30 m, and on) the line is drawn along its tangent at
    its farthest measured row, not along the parabola extrapolated: the slope at the far edge
    was the fit's least certain number and moved far ends 10-20 px under a JPEG 95 re-save
    (TuSimple 8260, 1755). Within the paint the fit is drawn as it is."""
    from lane.geometry.road import bev_from_image_points, bev_y_at_distance

    road = SyntheticRoad(width_px=w, height_px=h, curvature_per_m=1 / 250, max_range_m=18.0, supersample=1,
                         left_style="solid")
    pipe = LanePipeline()
    r = pipe.process(draw_road(road))
    assert r.measured
    g = pipe.geometry
    beyond, within = bev_y_at_distance(24.0, g), bev_y_at_distance(12.0, g)
    for line in (r.left, r.right):
        bev = bev_from_image_points(np.asarray(line.image_xy, np.float64), g)
        far = bev[bev[:, 1] < beyond]
        straight = np.polyval(np.polyfit(far[:, 1], far[:, 0], 1), far[:, 1])
        assert np.abs(straight - far[:, 0]).max() < 0.05          # the parabola bent 3.2-3.3 px here
        near = bev[bev[:, 1] > within]
        a, b, c = line.bev_fit
        assert np.abs((a * near[:, 1] + b) * near[:, 1] + c - near[:, 0]).max() < 1e-3
