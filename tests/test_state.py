"""lane.geometry.state.RoadView: when the geometry is estimated, forgotten and re-aimed."""

import functools

import numpy as np

from lane.config import LaneConfig
from lane.io.frames import BgrFrame
from lane.lines.detect import measure_lane
from lane.result import FrameStatus
from tests.synthetic import SyntheticRoad, draw_road

CFG = LaneConfig()


def view():
    from lane.geometry.state import RoadView

    return RoadView(CFG, measure=functools.partial(measure_lane, config=CFG))


def frame(w=640, h=360, i=0):
    return BgrFrame(draw_road(SyntheticRoad(width_px=w, height_px=h, supersample=1, travelled_m=float(i), seed=i)))


def test_estimates_during_the_warm_up_then_keeps_the_geometry():
    v = view()
    warm = CFG.geometry.warmup_frames
    estimated = []
    for i in range(warm + 5):
        v.update(frame(i=i), index=i, tracking=True)
        estimated.append(v.just_estimated)
    assert estimated[:warm] == [True] * warm and not any(estimated[warm:])
    assert v.geometry.source == "auto"


def test_a_new_frame_size_is_a_new_camera():
    v = view()
    assert not v.camera_changed((640, 360))            # nothing to forget yet
    v.update(frame(), index=0, tracking=False)
    assert not v.camera_changed((640, 360))
    assert v.camera_changed((960, 540)) and v.geometry is None
    g = v.update(frame(960, 540), index=1, tracking=False)
    assert g.image_size == (960, 540)


def test_only_measured_frames_re_aim_the_view():
    v = view()
    g = v.update(frame(), index=0, tracking=False)
    lane = type("Lane", (), {})()                       # what follow reads of a TrackedLane
    lane.left_fit, lane.right_fit = (0.0, 0.0, 0.4 * g.bev_size[0]), (0.0, 0.02, 0.6 * g.bev_size[0])
    lane.status = FrameStatus.PREDICTED
    for _ in range(3 * CFG.geometry.line_vp_samples):
        v.follow(lane, g)
    assert v.geometry is g                               # predicted lines never move the view
    lane.status = FrameStatus.MEASURED
    for _ in range(CFG.geometry.line_vp_samples):
        v.follow(lane, v.geometry)
    moved = v.geometry
    assert moved is not g and not np.allclose(moved.vanishing_point, g.vanishing_point)
