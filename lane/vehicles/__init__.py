"""The vehicle ahead: a single-frame detector (``detect``) and its small tracker (``track``)."""

from .detect import LANES, VehicleCandidate, find_vehicles
from .track import FollowingMonitor, VehicleTracker

__all__ = ["LANES", "FollowingMonitor", "VehicleCandidate", "VehicleTracker", "find_vehicles"]
