"""The car's own speed from the road sliding through the bird's-eye view."""

from .speed import SpeedEstimator, prepare_strip, refine_shift, road_motion, road_strip_bev, strip_spectrum

__all__ = ["SpeedEstimator", "prepare_strip", "refine_shift", "road_motion", "road_strip_bev", "strip_spectrum"]
