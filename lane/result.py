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

    def __post_init__(self):
        object.__setattr__(self, "status", FrameStatus(self.status))   # a plain "measured" is accepted too

    @property
    def is_straight(self) -> bool:
        return self.radius_m is not None and math.isinf(self.radius_m)

    def lane_polygon(self) -> np.ndarray | None:
        """Return the lane area as an (N, 2) int32 polygon in image px, or None."""
        if self.left is None or self.right is None:
            return None
        pts = np.vstack([self.left.image_xy, self.right.image_xy[::-1]])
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
        }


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
