"""What the adapters share about the steps they are given: which motions have a constant
acceleration on each piece, every step's length and piece computed at once, and the runs of equal
steps on one piece that an engine can take in one call of its own multi-step loop."""
from __future__ import annotations

import bisect

from adapters.base import EngineError
from harness.model.motion import JointMotion, Trapezoid

#: steps of the grid differ from each other (and from dt) by rounding only: this close is the same step
SAME_STEP_RTOL = 1e-9


def piecewise_constant(motion: JointMotion) -> bool:
    """True if the motion's acceleration is constant on each piece between breakpoints: JointMotion's
    own trapezoids (a subclass with its own ``evaluate`` is evaluated at every step instead)."""
    return type(motion).evaluate is JointMotion.evaluate and all(isinstance(p, Trapezoid) for p in motion.profiles.values())


def step_runs(engine: str, t0: float, ends, motion: JointMotion):
    """Yield ``(t0, t1, h, steps, piece_time)`` for the consecutive steps from ``t0`` through ``ends``
    of one length h (to SAME_STEP_RTOL) on one profile piece (from :func:`step_pieces`, which checks
    every step first: an EngineError names ``engine`` for a step that does not go forward)."""
    hs, times, pieces = step_pieces(engine, t0, ends, motion)
    t0 = float(t0)
    i, n = 0, len(hs)
    while i < n:
        h, piece = hs[i], pieces[i]
        j = i + 1
        while j < n and abs(hs[j] - h) <= SAME_STEP_RTOL * h and pieces[j] == piece:
            j += 1
        t1 = float(ends[j - 1])
        yield t0, t1, h, j - i, times[i]
        t0, i = t1, j


def step_pieces(engine: str, t0: float, ends, motion: JointMotion) -> tuple[list, list, list]:
    """Three lists over the steps from ``t0`` through ``ends``: each step's length ``t1 - t0``, its
    piece time (``motion.piece_time``) and its piece (the number of the motion's breakpoints at or
    before the piece time); an EngineError names ``engine`` for a step that does not go forward."""
    breakpoints = motion.breakpoints
    piece_time = motion.piece_time
    hs, times, pieces = [], [], []
    t0 = float(t0)
    for t1 in ends:
        t1 = float(t1)
        h = t1 - t0
        if not h > 0:
            raise EngineError(f"{engine}: step needs t1 > t0 (got {t0}, {t1})")
        pt = piece_time(t0, t1)
        hs.append(h)
        times.append(pt)
        pieces.append(bisect.bisect_right(breakpoints, pt))
        t0 = t1
    return hs, times, pieces
