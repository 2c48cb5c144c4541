"""Beyond the lane over time: the vehicle ahead, the car's own speed, the road far ahead.

``AheadTracker`` owns the three small states of issue 12 (the vehicle tracker, the speed
estimator and the following-too-closely monitor) and calls their pure stages; the
pipeline calls it once a frame (``far_curvature`` before the lane tracker votes the
direction, ``update`` after the lane is known). Units and signs: lane/result.py.
"""

from __future__ import annotations

import dataclasses

from ..config import LaneConfig
from ..geometry.road import RoadGeometry
from ..lines.farfield import FarField, far_field
from ..motion.speed import SpeedEstimator
from ..result import FrameResult, LineType
from ..vehicles.detect import find_vehicles
from ..vehicles.track import FollowingMonitor, VehicleTracker

_MIN_SPEED_FOR_HEADWAY_MPS = 1.0   # below walking pace a headway (distance / speed) means nothing


class AheadTracker:
    """Vehicle ahead, ego speed, headway and far-field state of one video."""

    def __init__(self, config: LaneConfig):
        self.config = config
        self._vehicles = VehicleTracker(config.vehicles)
        self._speed = SpeedEstimator(config.motion)
        self._following = FollowingMonitor(config.vehicles)
        self.reset()

    def reset(self) -> None:
        """Forget everything (new video)."""
        self._vehicles.reset()
        self._speed.reset()
        self._following.reset()
        self._ego_distance_m: float | None = None
        self._far: FarField | None = None   # the last far field measured, carried to the frames between
        self._far_frames = 0

    def far_curvature(self, frame, geometry: RoadGeometry, fits) -> FarField | None:
        """The far field from this frame's far rows along the predicted lines (or None), measured
        on every ``far_field.every``-th frame with lines and carried between."""
        cfg = self.config.far_field
        if not cfg.enabled or fits is None or all(f is None for f in fits):
            self._far, self._far_frames = None, 0    # nothing to carry: the next frame with lines measures
            return None
        if self._far_frames % max(1, cfg.every) == 0:
            self._far = far_field(frame, geometry, fits, cfg=cfg, stop_m=self._ego_distance_m)
        self._far_frames += 1
        return self._far
        # (curvature is per metre of the geometry's scale: the class thresholds are coarse
        # enough that the tracker's few-per-cent scale refinement does not matter there)

    def update(self, frame, geometry: RoadGeometry, result: FrameResult, *, dt_s: float,
               far: FarField | None = None, scale: float = 1.0) -> FrameResult:
        """Return ``result`` with the vehicle, speed, headway and far-field fields filled.

        ``scale``: the lane tracker's refined metres per bird's-eye px over the geometry's
        (the measured lane width corrects the camera height, so every road distance and
        the speed scale with it).
        """
        cfg = self.config
        vehicles = ()
        if cfg.vehicles.enabled and not self._vehicles.search_due():
            vehicles = self._vehicles.hold(dt_s=dt_s)    # not searched this frame: the tracks predicted
        elif cfg.vehicles.enabled:
            fits = (result.left.bev_fit, result.right.bev_fit) if result.left and result.right else None
            # beyond a solid line is a shoulder or a barrier more often than a lane
            lanes = tuple(name for name, line in (("left", result.left), ("ego", None), ("right", result.right))
                          if line is None or line.line_type is not LineType.SOLID)
            found = find_vehicles(frame, geometry, fits=fits, lanes=lanes, cfg=cfg.vehicles)
            found = tuple(dataclasses.replace(c, distance_m=c.distance_m * scale) for c in found)
            vehicles = self._vehicles.update(found, dt_s=dt_s)
        ego = next((v for v in vehicles if v.lane == "ego"), None)
        self._ego_distance_m = None if ego is None else ego.distance_m
        fcw = self._vehicles.collision_warning(ego) if cfg.vehicles.enabled else False
        speed, speed_conf = None, 0.0
        if cfg.motion.enabled:
            clear = None if self._ego_distance_m is None else self._ego_distance_m / scale
            speed, speed_conf = self._speed.update(frame, geometry, dt_s=dt_s, clear_m=clear)
            speed = None if speed is None else speed * scale
        headway = None
        if ego is not None and speed is not None and speed > _MIN_SPEED_FOR_HEADWAY_MPS:
            headway = ego.distance_m / speed
        following = self._following.update(headway, dt_s=dt_s)
        return dataclasses.replace(
            result,
            vehicle_ahead=ego,
            vehicles_beside=tuple(v for v in vehicles if v.lane != "ego"),
            forward_collision_warning=fcw,
            speed_mps=speed,
            speed_confidence=speed_conf,
            headway_s=headway,
            following_too_closely=following,
            lookahead_curvature_per_m=None if far is None else far.curvature_per_m,
            lookahead_bend_m=None if far is None else far.bend_m,
        )


__all__ = ["AheadTracker"]
