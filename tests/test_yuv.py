"""I420 frames: the planes, the colour maths against OpenCV's conversions, and the
pipeline and threshold giving the same answers on an I420 frame as on its BGR copy."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from lane import LanePipeline
from lane.config import ThresholdConfig
from lane.io.yuv import I420Frame, colour_features, gray_from_luma, yellowness, yuv_colour, yuv_features
from lane.markings.threshold import marking_mask
from tests.synthetic import SyntheticRoad, road_sequence


def blocky_colours(h=64, w=96, seed=0) -> np.ndarray:
    """Random BGR colours constant over 2x2 blocks: chroma subsampling loses nothing."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (h // 2, w // 2, 3)).astype(np.uint8)
    return np.ascontiguousarray(small.repeat(2, axis=0).repeat(2, axis=1))


def test_planes_are_views_of_one_buffer():
    frame = I420Frame(np.zeros((36 * 3 // 2, 64), np.uint8))
    assert frame.size == (64, 36)
    assert frame.y.shape == (36, 64) and frame.u.shape == frame.v.shape == (18, 32)
    frame.u[0, 0] = 7
    frame.v[-1, -1] = 9
    assert frame.data.reshape(-1)[36 * 64] == 7 and frame.data.reshape(-1)[-1] == 9


@pytest.mark.parametrize("bad", [np.zeros((54, 64), np.float32), np.zeros((54, 63), np.uint8),
                                 np.zeros((53, 64), np.uint8), np.zeros((31, 64), np.uint8),
                                 np.zeros((54, 64, 3), np.uint8), np.zeros((54, 128), np.uint8)[:, ::2], [[0]]])
def test_bad_layouts_are_refused(bad):
    with pytest.raises(ValueError, match="I420"):
        I420Frame(bad)


def test_gray_and_yellowness_follow_opencvs_conversion():
    bgr = blocky_colours()
    frame = I420Frame.from_bgr(bgr)
    back = frame.to_bgr().astype(np.float64)       # the colours the BGR path would see
    gray = cv2.cvtColor(back.astype(np.uint8), cv2.COLOR_BGR2GRAY).astype(int)
    # tolerance: rounding, and R, G or B clipped at 0 / 255 for saturated colours
    unclipped = ((back > 0) & (back < 255)).all(axis=2)
    assert np.abs(gray_from_luma(frame.y).astype(int) - gray)[unclipped].max() <= 2
    b, g, r = back[..., 0], back[..., 1], back[..., 2]
    want = np.clip((r + g) / 2 - b, 0, 255)
    got = yellowness(frame.u, frame.v).repeat(2, axis=0).repeat(2, axis=1).astype(np.float64)
    assert np.abs(got - want)[unclipped].max() <= 3


@pytest.mark.parametrize("colour", [(0, 0, 0), (255, 255, 255), (40, 40, 240), (0, 200, 0), (255, 120, 40),
                                    (110, 110, 110)])
def test_yuv_colour_matches_opencv(colour):
    patch = np.full((2, 2, 3), colour, np.uint8)
    yuv = cv2.cvtColor(patch, cv2.COLOR_BGR2YUV_I420).reshape(-1)
    assert np.allclose(yuv_colour(colour), (yuv[0], yuv[4], yuv[5]), atol=1.0)


def test_yellow_paint_on_concrete_is_found_from_the_planes():
    """The hard case for the colour path: yellow about as light as the concrete."""
    rng = np.random.default_rng(3)
    img = np.full((200, 180, 3), 170, np.float32) + rng.normal(0, 3, (200, 180, 1))
    img[:, 60:63] = (60, 185, 205)
    bgr = np.clip(img, 0, 255).astype(np.uint8)
    frame = I420Frame.from_bgr(bgr)
    yel = cv2.resize(yellowness(frame.u, frame.v), (180, 200), interpolation=cv2.INTER_LINEAR)
    cfg, m = ThresholdConfig(), 0.05
    from_planes = marking_mask(*yuv_features(frame.y, yel), cfg=cfg, m_per_px=m)
    from_bgr = marking_mask(*colour_features(bgr), cfg=cfg, m_per_px=m)
    for mask in (from_planes, from_bgr):
        assert (mask[:, 59:64] > 0).any(axis=1).mean() > 0.9
        assert (mask[:, :50] > 0).mean() < 0.01


@pytest.mark.parametrize("w,h", [(640, 360), (960, 540)])
@pytest.mark.parametrize("offset_m, curvature", [(-0.5, 0.0), (0.4, 1 / 500)])
def test_the_pipeline_measures_an_i420_frame_like_its_bgr_copy(w, h, offset_m, curvature):
    # Texture noise sd 2, under the pipeline's denoise ramp (3-4.5): the two paths' measuring is
    # compared, not their smoothing (a noisier frame is smoothed plane by plane on the I420 path
    # and in BGR on the other; at the default sd 4 the widths then differ by up to 5.6 cm).
    spec = SyntheticRoad(width_px=w, height_px=h, supersample=1, offset_m=offset_m, curvature_per_m=curvature,
                         noise_sigma=2.0)
    on_bgr, on_yuv = LanePipeline(), LanePipeline()
    with np.errstate(invalid="ignore"):   # synthetic.py: inf*0 above the horizon
        frames = list(road_sequence(spec, 8))
    for bgr in frames:
        yuv = I420Frame.from_bgr(bgr)
        a = on_bgr.process(yuv.to_bgr())    # the colours the BGR path saw before
        b = on_yuv.process(yuv)
        assert a.status == b.status
    assert b.status == "measured"
    # tolerances: 2 cm offset and 5 cm width (chroma at half size, rounding)
    assert abs(a.offset_m - b.offset_m) < 0.02 and abs(b.offset_m - offset_m) < 0.15
    assert abs(a.lane_width_m - b.lane_width_m) < 0.05
    assert a.direction == b.direction
