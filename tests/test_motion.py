"""Prescribed motions: trapezoid pieces and the choice of a piece on either side of an instant."""
import numpy as np
import pytest

from harness.model.motion import JointMotion, Trapezoid


@pytest.fixture
def motion():
    # two timings: breakpoints 0, 0.25, 0.75, 1 and 0, 0.5, 1.5, 2 (stage 0 .. 2 s)
    a = Trapezoid(0.0, 1.0, 0.25, 1.0)
    b = Trapezoid(0.0, 2.0, 0.5, -2.0)
    return JointMotion(("m1", "m2"), np.zeros(2), {"m1": a, "m2": b}, 0.0, 2.0)


def test_side_time_selects_the_pieces_meeting_at_a_breakpoint(motion):
    left, right = motion.side_time(0.25, "left"), motion.side_time(0.25, "right")
    assert left == pytest.approx(0.125) and right == pytest.approx(0.375)
    qdd_left = motion.evaluate(0.25, piece_time=left)[2]
    qdd_right = motion.evaluate(0.25, piece_time=right)[2]
    assert qdd_left[0] > 0 and qdd_right[0] == 0.0  # accelerating before, cruising after
    assert qdd_left[1] == qdd_right[1]  # m2's ramp continues through m1's breakpoint


def test_side_time_away_from_breakpoints_is_in_the_same_piece(motion):
    for t in (0.1, 0.6, 1.2, 1.9):
        pieces = {motion.piece(motion.side_time(t, s)) for s in ("left", "right")}
        assert pieces == {motion.piece(t)}


def test_side_time_at_the_stage_bounds_and_round_off(motion):
    assert motion.piece(motion.side_time(0.0, "right")) == motion.piece(0.01)
    assert motion.piece(motion.side_time(2.0, "left")) == motion.piece(1.99)
    # an instant a round-off away from a breakpoint counts as the breakpoint
    assert motion.side_time(0.25 + 1e-14, "left") == pytest.approx(0.125)
    assert motion.side_time(0.25 - 1e-14, "right") == pytest.approx(0.375)


def test_side_time_rejects_an_unknown_side(motion):
    with pytest.raises(ValueError, match="side"):
        motion.side_time(0.25, "middle")
