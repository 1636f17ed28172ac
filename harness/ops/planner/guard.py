"""The wall-time guard of ``msr-harness plan --max-wall-s``: a cap on the planning's wall time that
ends it with an error, never with a shorter plan.

The planner's work is set by counts (SLSQP iterations and model runs), so that the same scenario and
options give the same paths at any machine load.  A guard that stopped the search early and kept its
best point would make the result depend on the load; :class:`WallGuard` instead raises
:class:`PlanningCutShort`, and the command line writes no output and exits with code 1.
"""
from __future__ import annotations

import time


class PlanningCutShort(Exception):
    """The planning ran past its wall-time guard (one line: the guard, the time spent, where)."""


class WallGuard:
    """``limit_s`` seconds of wall time from its creation; :meth:`check` raises
    :class:`PlanningCutShort` once they have passed."""

    def __init__(self, limit_s: float):
        self.limit_s = float(limit_s)
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def check(self, where: str) -> None:
        spent = self.elapsed()
        if spent > self.limit_s:
            raise PlanningCutShort(f"--max-wall-s {self.limit_s:g}: the planning was stopped after {spent:.1f} s of "
                                   f"wall time, in {where}; the plan is incomplete and no output was written")


def check(guard: WallGuard | None, where: str) -> None:
    """``guard.check(where)``, for an optional guard."""
    if guard is not None:
        guard.check(where)
