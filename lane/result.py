"""Per-frame results of the lane pipeline.

Coordinate frames and units (the one place they are defined)
-------------------------------------------------------------
image
    Pixels of the input frame; x to the right, y down, origin at the top-left corner.
bev
    Pixels of the bird's-eye view produced by ``RoadGeometry.bev_from_image``; x to the
    right, y down (the bottom row is nearest the car). Lane lines are near-vertical here,
    so each line is fitted as ``x_px = a * y_px**2 + b * y_px + c``.
metres
    Lateral distances and radii on the road plane.

Signs
    ``offset_m`` > 0: the vehicle (camera centre) is RIGHT of the lane centre.
    ``curvature_per_m`` > 0: the road bends to the RIGHT ahead; < 0 to the left.
    ``radius_m`` is ``math.inf`` on a straight road (|curvature| below the configured
    floor) and ``None`` when no lane is reported; ``None`` is used the same way for
    every metric that needs a lane.

Beyond the lane (issue 12)
    ``VehicleAhead.distance_m``: road distance (m, along the road) from the camera to the
    row where the vehicle's tyres meet the road. ``closing_mps`` > 0: the gap shrinks
    (the rate of that distance, negated); ``ttc_s`` = distance / closing, only while
    closing. ``lane``: "ego", "left" or "right" of the ego lane. ``box``: [x0, y0, x1, y1]
    image px (y1 = the contact row).
    ``speed_mps`` >= 0: the car's own speed along the road, from the road sliding through
    the bird's-eye view; ``headway_s`` = ego-lane vehicle distance / speed.
    ``lookahead_curvature_per_m``: curvature of the road beyond the near field (same sign
    as ``curvature_per_m``), with ``lookahead_bend_m`` the distance where it starts.
    Each is ``None`` when it was not measured in this frame (never filled from a prior).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np


class Direction(str, enum.Enum):
    """Where the road goes ahead, voted over recent frames."""

    STRAIGHT = "straight"
    SLIGHT_LEFT = "slight_left"
    LEFT = "left"
    SLIGHT_RIGHT = "slight_right"
    RIGHT = "right"
    UNKNOWN = "unknown"


class Departure(str, enum.Enum):
    """Lane-departure state, with hysteresis applied by the tracker."""

    NONE = "none"
    LEFT = "left"
    RIGHT = "right"


class FrameStatus(str, enum.Enum):
    """What a frame's reported lane rests on."""

    MEASURED = "measured"     # both lines measured in this very frame
    PARTIAL = "partial"       # one line measured, the other from the tracked width
    PREDICTED = "predicted"   # bridged on the track's prediction
    LOST = "lost"             # no lane reported

    def __str__(self) -> str:     # prints and formats as the plain word it replaced
        return self.value


class LineType(str, enum.Enum):
    SOLID = "solid"
    DASHED = "dashed"
    UNKNOWN = "unknown"


@dataclass(frozen=True, eq=False)
class Line:
    """One lane boundary.

    Attributes
    ----------
    bev_fit : tuple of 3 float
        ``(a, b, c)`` of ``x_px = a*y**2 + b*y + c`` in bird's-eye pixels.
    image_xy : ndarray (N, 2) float32
        The fitted curve mapped back to image pixels, ordered from the bottom of the
        image upwards (y decreasing). Used for drawing and for TuSimple output.
    n_pixels : int
        Mask pixels that supported the fit (0 when the line was inferred).
    line_type : LineType
    measured : bool
        True when the line was fitted to pixels of this very frame; False when it was
        predicted by the tracker or inferred from the other line and the lane width.
    """

    bev_fit: tuple[float, float, float]
    image_xy: np.ndarray
    n_pixels: int = 0
    line_type: LineType = LineType.UNKNOWN
    measured: bool = True

    def x_at_image_y(self, ys: np.ndarray) -> np.ndarray:
        """Return x (image px) of the line at image rows ``ys``; NaN outside its extent."""
        ys = np.asarray(ys, dtype=np.float64)
        pts = self.image_xy
        if pts is None or len(pts) < 2:
            return np.full(ys.shape, np.nan)
        order = np.argsort(pts[:, 1])
        py, px = pts[order, 1].astype(np.float64), pts[order, 0].astype(np.float64)
        xs = np.interp(ys, py, px, left=np.nan, right=np.nan)
        return xs


@dataclass(frozen=True, eq=False)
class SearchDebug:
    """What the search saw, for the bird's-eye inset. Optional; never required."""

    bev_mask: np.ndarray | None = None          # (h, w) uint8, 0/255, bird's-eye mask
    windows: tuple[tuple[int, int, int, int], ...] = ()  # (x0, y0, x1, y1) bev px


@dataclass(frozen=True)
class VehicleAhead:
    """A vehicle ahead, as the vehicle tracker reports it (units and signs: module doc).

    ``measured`` is False on the few frames a confirmed track is bridged without a
    detection (its distance is then the track's prediction, its confidence halved).
    """

    distance_m: float
    lane: str                                 # "ego" | "left" | "right"
    closing_mps: float | None                 # > 0: getting closer; None: too little history
    ttc_s: float | None                       # None unless closing
    box: tuple[float, float, float, float]    # x0, y0, x1, y1 image px
    confidence: float                         # 0..1
    measured: bool = True

    def to_dict(self) -> dict:
        def num(v, nd=3):
            return None if v is None or not math.isfinite(v) else round(float(v), nd)

        return {
            "distance_m": num(self.distance_m, 2), "lane": self.lane, "closing_mps": num(self.closing_mps, 2),
            "ttc_s": num(self.ttc_s, 2), "box": [round(float(v), 1) for v in self.box],
            "confidence": round(float(self.confidence), 3), "measured": bool(self.measured),
        }


@dataclass(frozen=True, eq=False)
class FrameResult:
    """Everything the pipeline reports for one frame.

    A frame without a lane is a normal result: ``detected`` is False, ``left``/``right``
    are None and the metrics are None.
    """

    frame_index: int
    detected: bool = False          # a lane is reported (measured or predicted)
    measured: bool = False          # both lines measured in this very frame
    left: Line | None = None
    right: Line | None = None
    radius_m: float | None = None   # inf when straight
    curvature_per_m: float | None = None
    offset_m: float | None = None   # > 0: vehicle right of lane centre
    lane_width_m: float | None = None
    heading_rad: float | None = None  # > 0: lane heads to the right of the camera axis
    time_to_crossing_s: float | None = None
    direction: Direction = Direction.UNKNOWN
    departure: Departure = Departure.NONE
    confidence: float = 0.0         # 0..1
    status: FrameStatus = FrameStatus.LOST
    image_size: tuple[int, int] = (0, 0)  # (width, height) of the input frame
    image_from_bev: np.ndarray | None = field(default=None, repr=False)  # 3x3 homography
    debug: SearchDebug | None = field(default=None, repr=False)
    # --- beyond the lane (issue 12); None / empty / False when not measured
    vehicle_ahead: VehicleAhead | None = None          # nearest in the ego lane
    vehicles_beside: tuple[VehicleAhead, ...] = ()      # nearest in the left and right lanes
    forward_collision_warning: bool = False
    speed_mps: float | None = None
    speed_confidence: float = 0.0                       # 0..1
    headway_s: float | None = None
    following_too_closely: bool = False
    lookahead_curvature_per_m: float | None = None
    lookahead_bend_m: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "status", FrameStatus(self.status))   # a plain "measured" is accepted too

    @property
    def is_straight(self) -> bool:
        return self.radius_m is not None and math.isinf(self.radius_m)

    def lane_polygon(self) -> np.ndarray | None:
        """Return the lane area as an (N, 2) int32 polygon in image px, or None."""
        if self.left is None or self.right is None:
            return None
        left, right = self.left.image_xy, self.right.image_xy
        if self.vehicle_ahead is not None:
            # the fill stops at the car's contact row instead of being painted over it
            cut = float(self.vehicle_ahead.box[3])
            left, right = _below(left, cut), _below(right, cut)
            if len(left) < 2 or len(right) < 2:
                return None
        pts = np.vstack([left, right[::-1]])
        return np.round(pts).astype(np.int32)

    def to_dict(self) -> dict:
        """Return the JSON-ready per-frame record (no arrays beyond the fits)."""

        def num(v):
            if v is None or (isinstance(v, float) and not math.isfinite(v)):
                return None
            return round(float(v), 4)

        def line(ln: Line | None):
            if ln is None:
                return None
            return {
                "bev_fit": [float(c) for c in ln.bev_fit],
                "line_type": ln.line_type.value,
                "measured": bool(ln.measured),
                "n_pixels": int(ln.n_pixels),
            }

        return {
            "index": self.frame_index,
            "detected": self.detected,
            "measured": self.measured,
            "status": self.status.value,
            "confidence": round(float(self.confidence), 3),
            "radius_m": num(self.radius_m),
            "straight": self.is_straight,
            "curvature_per_m": num(self.curvature_per_m),
            "offset_m": num(self.offset_m),
            "lane_width_m": num(self.lane_width_m),
            "heading_rad": num(self.heading_rad),
            "time_to_crossing_s": num(self.time_to_crossing_s),
            "direction": self.direction.value,
            "departure": self.departure.value,
            "left": line(self.left),
            "right": line(self.right),
            "vehicle_ahead": None if self.vehicle_ahead is None else self.vehicle_ahead.to_dict(),
            "vehicles_beside": [v.to_dict() for v in self.vehicles_beside],
            "forward_collision_warning": bool(self.forward_collision_warning),
            "speed_mps": num(self.speed_mps),
            "speed_confidence": round(float(self.speed_confidence), 3),
            "headway_s": num(self.headway_s),
            "following_too_closely": bool(self.following_too_closely),
            "lookahead_curvature_per_m": num(self.lookahead_curvature_per_m),
            "lookahead_bend_m": num(self.lookahead_bend_m),
        }


def _below(xy: np.ndarray, y_cut: float) -> np.ndarray:
    """The part of a bottom-up image polyline at or below row ``y_cut``, ending on it."""
    keep = xy[:, 1] >= y_cut
    n = int(np.argmin(keep)) if not keep.all() else len(xy)
    if n == 0 or n == len(xy):
        return xy[:n]
    (x0, y0), (x1, y1) = xy[n - 1], xy[n]
    t = (y_cut - y0) / (y1 - y0) if y1 != y0 else 0.0
    return np.vstack([xy[:n], [[x0 + t * (x1 - x0), y_cut]]]).astype(xy.dtype)


# --- Stage outputs (single frame, no tracking) -------------------------------------------


@dataclass(frozen=True, eq=False)
class LineMeasurement:
    """One line as measured in one frame, in bird's-eye pixels.

    Attributes
    ----------
    bev_fit : tuple of 3 float
        ``(a, b, c)`` of ``x_px = a*y**2 + b*y + c``.
    n_pixels : int
        Mask pixels assigned to the line.
    y_range : tuple of 2 float
        ``(y_top, y_bottom)`` bird's-eye rows spanned by the pixels.
    coverage : float
        Fraction (0..1) of the searched rows (or windows) holding pixels of this line;
        high for a solid line, around 0.3-0.6 for a dashed one.
    residual_px : float
        RMS horizontal residual of the fit, bird's-eye px.
    """

    bev_fit: tuple[float, float, float]
    n_pixels: int
    y_range: tuple[float, float]
    coverage: float
    residual_px: float = 0.0


@dataclass(frozen=True, eq=False)
class LaneMeasurement:
    """What the search found in one bird's-eye mask; either side may be None."""

    left: LineMeasurement | None
    right: LineMeasurement | None
    debug: SearchDebug | None = None

    @property
    def found_both(self) -> bool:
        return self.left is not None and self.right is not None
