"""The car's own speed from the road sliding through the bird's-eye view."""

from .speed import SpeedEstimator, road_motion, road_strip_bev

__all__ = ["SpeedEstimator", "road_motion", "road_strip_bev"]
