"""lane.tracking.votes: the direction vote, the departure warning and the line type are stable."""

import math

from lane.config import TrackingConfig
from lane.result import Departure, Direction, LineType
from lane.tracking.votes import DepartureMonitor, DirectionVote, LineTypeVote

CFG = TrackingConfig()


def test_direction_needs_votes_to_change_and_shows_the_first_answer_at_once():
    vote = DirectionVote(CFG)
    assert vote.update(0.0) is Direction.STRAIGHT                    # the first answer comes at once
    strong_left = -2.0 * CFG.direction_strong_per_m
    shown = [vote.update(strong_left) for _ in range(CFG.direction_window)]
    assert shown[0] is Direction.STRAIGHT                             # one frame does not flip it
    assert shown[-1] is Direction.LEFT
    assert shown.index(Direction.LEFT) + 1 >= CFG.direction_min_votes - 1


def test_direction_classes_follow_the_sign_convention():
    vote = DirectionVote(CFG)
    mid = 0.5 * (CFG.direction_slight_per_m + CFG.direction_strong_per_m)
    assert vote.classify(+mid) is Direction.SLIGHT_RIGHT and vote.classify(-mid) is Direction.SLIGHT_LEFT
    assert vote.classify(+2 * CFG.direction_strong_per_m) is Direction.RIGHT


def test_departure_is_raised_after_enter_frames_and_cleared_after_exit_frames():
    mon = DepartureMonitor(CFG)
    near_right = 0.5 * 3.7 - 0.5 * CFG.car_width_m - 0.5 * CFG.departure_margin_m   # inside the margin
    shown = [mon.update(near_right, 0.0, 3.7)[0] for _ in range(CFG.departure_enter_frames)]
    assert shown[:-1] == [Departure.NONE] * (CFG.departure_enter_frames - 1) and shown[-1] is Departure.RIGHT
    cleared = [mon.update(0.0, 0.0, 3.7)[0] for _ in range(CFG.departure_exit_frames)]
    assert cleared[-2] is Departure.RIGHT and cleared[-1] is Departure.NONE


def test_time_to_crossing_is_margin_over_rate():
    mon = DepartureMonitor(CFG)
    margin = 0.5 * 3.7 - 0.5 * CFG.car_width_m                        # centred car, right edge to the line
    _, ttc = mon.assess(0.0, 0.5, 3.7)
    assert ttc == margin / 0.5
    _, still = mon.assess(0.0, 0.0, 3.7)
    assert math.isinf(still)


def test_line_type_waits_for_evidence_then_keeps_its_call_in_between():
    vote = LineTypeVote()
    for _ in range(CFG.line_type_min_frames - 1):
        vote.add(1.0, CFG)
    assert vote.kind is LineType.UNKNOWN
    vote.add(1.0, CFG)
    assert vote.kind is LineType.SOLID
    mid = 0.5 * (CFG.solid_above + CFG.dashed_below)
    for _ in range(100):
        vote.add(mid, CFG)                                            # between the two thresholds
    assert vote.kind is LineType.SOLID
    for _ in range(100):
        vote.add(0.2, CFG)
    assert vote.kind is LineType.DASHED
