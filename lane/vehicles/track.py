"""Vehicles over time: confirm detections, measure the closing speed, warn.

``VehicleTracker`` is the one stateful object of the vehicle stage: it turns the
per-frame ``VehicleCandidate``s (lane/vehicles/detect.py) into the reported
``VehicleAhead`` per lane. A track is reported after ``confirm_hits`` detections, bridges
``max_coast_frames`` misses (reported as not measured, its distance predicted), and its
closing speed is the slope of a straight line through its measured distances over the
last ``rate_window_s``. ``FollowingMonitor`` turns the headway into the "following too
closely" state. Units and signs as in lane/result.py.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..config import VehicleConfig
from ..result import VehicleAhead
from .detect import VehicleCandidate


@dataclass
class _Track:
    lane: str
    box: tuple[float, float, float, float]
    score: float
    history: deque = field(default_factory=deque)      # (time_s, distance_m) of measured frames
    hits: int = 0
    misses: int = 0

    @property
    def last(self) -> tuple[float, float]:
        return self.history[-1]


class VehicleTracker:
    """Confirm vehicles over frames and report the nearest in each lane.

    Parameters
    ----------
    cfg : VehicleConfig
    """

    def __init__(self, cfg: VehicleConfig):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        """Forget every track (new video)."""
        self._tracks: list[_Track] = []
        self._time = 0.0
        self._frames = 0
        self._fcw = False
        self._fcw_run = 0
        self._fcw_clear = 0

    def _rate(self, tr: _Track) -> tuple[float | None, float]:
        """(distance rate m/s or None, smoothed distance at now) from the track's history."""
        pts = [(t, d) for t, d in tr.history if self._time - t <= self.cfg.rate_window_s + 1e-9]
        if len(pts) < self.cfg.rate_min_points:
            return None, tr.last[1]
        t, d = np.asarray(pts).T
        slope, icpt = np.polyfit(t - self._time, d, 1)
        return float(slope), float(icpt)

    def _predict(self, tr: _Track) -> float:
        rate, d_now = self._rate(tr)
        if rate is None:
            return tr.last[1]
        return d_now

    def search_due(self) -> bool:
        """Whether the next frame is searched (every ``cfg.search_every``-th from the first):
        ``update`` with its detections then, ``hold`` otherwise."""
        return self._frames % max(1, self.cfg.search_every) == 0

    def hold(self, *, dt_s: float) -> tuple[VehicleAhead, ...]:
        """A frame that was not searched: time moves on, no track gains a hit or a miss, and
        the report is each track at now (its distance on the line through its history, its
        last box)."""
        self._time += max(float(dt_s), 1e-6)
        self._frames += 1
        return self._report()

    def update(self, candidates: tuple[VehicleCandidate, ...], *, dt_s: float) -> tuple[VehicleAhead, ...]:
        """Fold in one frame's detections; return the reported vehicles, nearest first."""
        cfg = self.cfg
        self._time += max(float(dt_s), 1e-6)
        self._frames += 1
        free = list(candidates)
        for tr in sorted(self._tracks, key=lambda t: -t.hits):
            pred = self._predict(tr)
            gate = max(cfg.gate_m, cfg.gate_frac * pred)
            near = [c for c in free if abs(c.distance_m - pred) < gate and c.lane == tr.lane]
            if not near:
                tr.misses += 1
                continue
            c = min(near, key=lambda c: abs(c.distance_m - pred))
            free.remove(c)
            tr.history.append((self._time, c.distance_m))
            while self._time - tr.history[0][0] > 2 * cfg.rate_window_s:
                tr.history.popleft()
            tr.hits, tr.misses, tr.box, tr.score = tr.hits + 1, 0, c.box, c.score
        for c in free:
            first = deque([(self._time, c.distance_m)])
            self._tracks.append(_Track(lane=c.lane, box=c.box, score=c.score, history=first, hits=1))
        keep = []
        for tr in self._tracks:
            limit = cfg.max_coast_frames if tr.hits >= cfg.confirm_hits else 0
            if tr.misses <= limit:
                keep.append(tr)
        self._tracks = keep
        return self._report()

    def _report(self) -> tuple[VehicleAhead, ...]:
        cfg = self.cfg
        best: dict[str, VehicleAhead] = {}
        for tr in self._tracks:
            if tr.hits < cfg.confirm_hits:
                continue
            rate, d_now = self._rate(tr)
            measured = tr.misses == 0
            distance = d_now if rate is not None else tr.last[1]
            if not measured and rate is not None:
                distance = d_now    # the line through the history, at now: a prediction
            closing = None if rate is None else -rate
            ttc = distance / closing if closing is not None and closing > cfg.min_closing_mps else None
            conf = tr.score * min(1.0, tr.hits / (2.0 * cfg.confirm_hits)) * (0.5 ** tr.misses)
            v = VehicleAhead(distance_m=float(distance), lane=tr.lane, closing_mps=closing, ttc_s=ttc,
                             box=tuple(float(x) for x in tr.box), confidence=float(min(max(conf, 0.0), 1.0)),
                             measured=measured)
            if tr.lane not in best or v.distance_m < best[tr.lane].distance_m:
                best[tr.lane] = v
        return tuple(sorted(best.values(), key=lambda v: v.distance_m))

    def collision_warning(self, ego: VehicleAhead | None) -> bool:
        """Fold one frame into the forward collision warning (ttc under ``fcw_ttc_s``, closing)."""
        cfg = self.cfg
        raw = ego is not None and ego.ttc_s is not None and ego.ttc_s < cfg.fcw_ttc_s
        if raw:
            self._fcw_run += 1
            self._fcw_clear = 0
        else:
            self._fcw_run = 0
            self._fcw_clear += 1
        if not self._fcw and self._fcw_run >= cfg.fcw_enter_frames:
            self._fcw = True
        elif self._fcw and self._fcw_clear >= cfg.fcw_exit_frames:
            self._fcw = False
        return self._fcw


class FollowingMonitor:
    """"Following too closely": headway under ``follow_headway_s`` for over ``follow_min_s``.

    Gaps in the headway (no speed, no car) up to ``follow_gap_s`` do not end a run; the
    state is on from the moment the run has lasted ``follow_min_s``.
    """

    def __init__(self, cfg: VehicleConfig):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self._time = 0.0
        self._start: float | None = None
        self._last_close: float | None = None

    def update(self, headway_s: float | None, *, dt_s: float) -> bool:
        """Fold in one frame's headway (None: not measured); return the state."""
        cfg = self.cfg
        self._time += max(float(dt_s), 1e-6)
        close = headway_s is not None and math.isfinite(headway_s) and headway_s < cfg.follow_headway_s
        if close:
            if self._start is None:
                self._start = self._time
            self._last_close = self._time
        elif self._last_close is not None and self._time - self._last_close > cfg.follow_gap_s:
            self._start = self._last_close = None
        if self._start is None or self._last_close is None:
            return False
        return self._last_close - self._start >= cfg.follow_min_s


__all__ = ["FollowingMonitor", "VehicleTracker"]
