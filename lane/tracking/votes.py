"""Decisions over time for the tracker: direction vote, departure warning, line type.

Small stateful helpers owned by ``LaneTracker`` (lane/tracking/tracker.py); each turns one noisy
per-frame quantity into a stable answer with a vote or hysteresis. Thresholds come from
``TrackingConfig``; units and signs as in lane/result.py (curvature > 0 bends right,
offset > 0 = vehicle right of the lane centre).

Direction: the filtered curvature is classed per frame (thresholds in 1/m; the class shown
keeps a ``direction_hysteresis`` wider interval), then voted over ``direction_window``
frames; a new class needs ``direction_min_votes`` (the first answer comes at once). Lost
frames vote UNKNOWN. Departure: the margin between each car edge (``car_width_m``) and
its line, and the offset rate, give the time to line crossing; a warning needs
``departure_enter_frames`` consecutive raw warnings and clears after
``departure_exit_frames`` clear frames. Line type: a running average of each side's
coverage on measured frames, solid above ``solid_above``, dashed below ``dashed_below``.
"""

from __future__ import annotations

import math
from collections import Counter, deque

from ..config import TrackingConfig
from ..result import Departure, Direction, LineType


class DirectionVote:
    """Five-class road direction from the curvature, voted over recent frames.

    Each frame is classed by ``direction_slight_per_m`` / ``direction_strong_per_m``; the
    class shown keeps its interval ``direction_hysteresis`` wider, so a curvature hovering at
    a threshold does not feed alternating votes. The shown class changes only when another
    holds ``direction_min_votes`` of the last ``direction_window`` frames; the first answer
    comes at once (a still has only one frame). Frames without a lane vote UNKNOWN.
    """

    def __init__(self, cfg: TrackingConfig):
        self.cfg = cfg
        self.shown = Direction.UNKNOWN
        self._votes: deque[Direction] = deque(maxlen=max(1, cfg.direction_window))
        slight, strong = cfg.direction_slight_per_m, cfg.direction_strong_per_m
        # Signed intervals [lo, hi) of each class on the curvature axis, 1/m.
        self._bounds = {
            Direction.LEFT: (-math.inf, -strong),
            Direction.SLIGHT_LEFT: (-strong, -slight),
            Direction.STRAIGHT: (-slight, slight),
            Direction.SLIGHT_RIGHT: (slight, strong),
            Direction.RIGHT: (strong, math.inf),
        }

    def classify(self, curvature_per_m: float) -> Direction:
        """Return one frame's class, with the hysteresis of the class shown now."""
        current = self._bounds.get(self.shown)
        if current is not None:
            grow = 1.0 + self.cfg.direction_hysteresis
            lo, hi = current
            lo = lo * grow if lo < 0 else lo / grow
            hi = hi * grow if hi > 0 else hi / grow
            if lo <= curvature_per_m < hi:
                return self.shown
        for cls, (lo, hi) in self._bounds.items():
            if lo <= curvature_per_m < hi:
                return cls
        return Direction.UNKNOWN  # NaN

    def update(self, curvature_per_m: float | None) -> Direction:
        """Vote with this frame's curvature (None: no lane) and return the class shown."""
        raw = Direction.UNKNOWN if curvature_per_m is None else self.classify(curvature_per_m)
        self._votes.append(raw)
        best, n = Counter(self._votes).most_common(1)[0]
        need = 1 if self.shown is Direction.UNKNOWN else self.cfg.direction_min_votes
        if best != self.shown and n >= need:
            self.shown = best
        return self.shown


class DepartureMonitor:
    """Lane-departure warning from offset, its rate and the lane width, with hysteresis.

    A car edge (``car_width_m`` wide car, centred on the camera) within
    ``departure_margin_m`` of its line, or a time to line crossing below
    ``departure_ttc_s``, is a raw warning for that side; being over a line while moving
    away from it (finishing a lane change) is not. A warning is raised after
    ``departure_enter_frames`` consecutive raw warnings and dropped after
    ``departure_exit_frames`` consecutive other frames.
    """

    def __init__(self, cfg: TrackingConfig):
        self.cfg = cfg
        self.shown = Departure.NONE
        self._raw = Departure.NONE
        self._run = 0
        self._clear = 0

    def assess(self, offset_m: float, rate_mps: float, width_m: float) -> tuple[Departure, float]:
        """Return the raw warning and the time to line crossing, s (inf: not approaching)."""
        cfg = self.cfg
        half_car = 0.5 * cfg.car_width_m
        margin = (0.5 * width_m + offset_m - half_car, 0.5 * width_m - offset_m - half_car)  # left, right
        ttc = math.inf
        side = None
        if rate_mps < -cfg.departure_min_rate_mps:
            side, ttc = 0, max(margin[0], 0.0) / -rate_mps
        elif rate_mps > cfg.departure_min_rate_mps:
            side, ttc = 1, max(margin[1], 0.0) / rate_mps
        away = (rate_mps > cfg.departure_min_rate_mps, rate_mps < -cfg.departure_min_rate_mps)
        warn = [margin[i] <= cfg.departure_margin_m and not away[i] for i in range(2)]
        if side is not None and ttc < cfg.departure_ttc_s:
            warn[side] = True
        if warn[0] and warn[1]:  # a car wider than the lane: the nearer line wins
            warn[0 if margin[0] < margin[1] else 1] = False
        if any(margin[i] <= 0 and not away[i] for i in range(2)):
            ttc = 0.0  # already over a line and not leaving it
        raw = Departure.LEFT if warn[0] else Departure.RIGHT if warn[1] else Departure.NONE
        return raw, ttc

    def update(self, offset_m: float, rate_mps: float, width_m: float) -> tuple[Departure, float]:
        """Fold one frame in; return the warning shown and the time to line crossing, s."""
        cfg = self.cfg
        raw, ttc = self.assess(offset_m, rate_mps, width_m)
        self._run = self._run + 1 if raw == self._raw else 1
        self._raw = raw
        if self.shown is Departure.NONE:
            if raw is not Departure.NONE and self._run >= cfg.departure_enter_frames:
                self.shown = raw
        elif raw == self.shown:
            self._clear = 0
        else:
            self._clear += 1
            if raw is not Departure.NONE and self._run >= cfg.departure_enter_frames:
                self.shown, self._clear = raw, 0
            elif self._clear >= cfg.departure_exit_frames:
                self.shown, self._clear = Departure.NONE, 0
        return self.shown, ttc

    def clear(self) -> None:
        """No lane: no warning, and the next one starts from scratch."""
        self.shown = self._raw = Departure.NONE
        self._run = self._clear = 0


class LineTypeVote:
    """Solid or dashed for one side from a running average of its coverage.

    UNKNOWN until ``line_type_min_frames`` measured frames; then solid above
    ``solid_above``, dashed below ``dashed_below``, the previous type in between.
    """

    __slots__ = ("avg", "kind", "n")

    def __init__(self) -> None:
        self.avg = 0.0
        self.n = 0
        self.kind = LineType.UNKNOWN

    def add(self, coverage: float, cfg: TrackingConfig) -> None:
        """Fold in one measured frame's coverage (0..1)."""
        cov = min(max(float(coverage), 0.0), 1.0)
        self.avg = cov if self.n == 0 else self.avg + cfg.line_type_gain * (cov - self.avg)
        self.n += 1
        if self.n < cfg.line_type_min_frames:
            return
        if self.kind is LineType.UNKNOWN:
            mid = 0.5 * (cfg.solid_above + cfg.dashed_below)
            self.kind = LineType.SOLID if self.avg >= mid else LineType.DASHED
        elif self.kind is LineType.SOLID and self.avg < cfg.dashed_below:
            self.kind = LineType.DASHED
        elif self.kind is LineType.DASHED and self.avg > cfg.solid_above:
            self.kind = LineType.SOLID


def voting_curvature(near_per_m: float, ahead_per_m: float | None) -> float:
    """Return the curvature the direction class is voted with, 1/m.

    The road ahead (``ahead_per_m``, from the far field) votes when it bends more than the
    road at the car (a curve coming); leaving a curve is voted by the near field, which
    changes the class less often on real roads.
    """
    if ahead_per_m is not None and abs(ahead_per_m) > abs(near_per_m):
        return ahead_per_m
    return near_per_m
