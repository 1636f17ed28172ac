"""Prescribed joint motion: trapezoidal velocity profiles that know their breakpoints.

A profile moves a joint by ``delta`` (rad) in ``duration`` seconds, accelerating uniformly for
``accel_time`` seconds at the start and decelerating for ``accel_time`` at the end (the paper's 0.5 s
uniform acceleration and deceleration).  The acceleration jumps at the breakpoints; every evaluation
can choose the piece explicitly (``piece_time``), so an integrator stage that lands on a breakpoint
uses the acceleration of the step it belongs to (the left-side limit at the end of a step).
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

#: instants closer than this (s) to a breakpoint count as the breakpoint when a side is chosen
SIDE_TOL = 1e-9


@dataclass(frozen=True)
class Trapezoid:
    start: float  # s
    duration: float  # s
    accel_time: float  # s
    delta: float  # rad

    def __post_init__(self):
        if not self.duration > 0:
            raise ValueError("duration must be positive")
        if not 0 < self.accel_time <= self.duration / 2:
            raise ValueError("acceleration time must be positive and at most half the duration")

    @property
    def v_max(self) -> float:
        return self.delta / (self.duration - self.accel_time)

    @property
    def accel(self) -> float:
        return self.v_max / self.accel_time

    @property
    def breakpoints(self) -> tuple[float, ...]:
        s, T, ta = self.start, self.duration, self.accel_time
        return (s, s + ta, s + T - ta, s + T)

    def piece(self, t: float) -> int:
        """0 before start, 1 accelerate, 2 cruise, 3 decelerate, 4 after the end."""
        return bisect.bisect_right(self.breakpoints, t)

    def evaluate(self, t: float, piece_time: float | None = None) -> tuple[float, float, float]:
        """(q, qd, qdd) at time t, using the polynomial piece that contains ``piece_time`` (default t)."""
        k = self.piece(t if piece_time is None else piece_time)
        s, T, ta = self.start, self.duration, self.accel_time
        a, vm = self.accel, self.v_max
        if k == 0:
            return 0.0, 0.0, 0.0
        if k >= 4:
            return self.delta, 0.0, 0.0
        if k == 1:
            u = t - s
            return 0.5 * a * u * u, a * u, a
        if k == 2:
            u = t - s - ta
            return 0.5 * a * ta * ta + vm * u, vm, 0.0
        u = s + T - t
        return self.delta - 0.5 * a * u * u, a * u, -a


@dataclass(frozen=True)
class JointMotion:
    """Prescribed motion of every joint of a tree during one stage (joints not listed stay at q0)."""

    joint_names: tuple[str, ...]
    q0: np.ndarray  # value at the stage start (tree coordinates)
    profiles: dict  # joint name -> Trapezoid
    start: float = 0.0  # stage start (s)
    end: float = float("inf")  # stage end (s)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        pts = sorted({b for p in self.profiles.values() for b in p.breakpoints})
        return tuple(pts)

    def __post_init__(self):
        # Profiles sharing one timing are evaluated once as a unit profile and scaled by their deltas
        # (vectorised: the cost per evaluation does not grow with the number of joints).
        groups: dict = {}
        index = {name: i for i, name in enumerate(self.joint_names)}
        for name, p in self.profiles.items():
            if name not in index:
                raise ValueError(f"profile for unknown joint {name!r}")
            key = (p.start, p.duration, p.accel_time)
            groups.setdefault(key, np.zeros(len(self.joint_names)))[index[name]] = p.delta
        units = [(Trapezoid(s, T, ta, 1.0), d) for (s, T, ta), d in groups.items()]
        object.__setattr__(self, "_units", units)
        ends = [b for b in (self.start, self.end) if np.isfinite(b)]
        object.__setattr__(self, "_bounds", tuple(sorted(set(self.breakpoints) | set(ends))))
        object.__setattr__(self, "_q0", np.asarray(self.q0, dtype=float))

    def evaluate(self, t: float, piece_time: float | None = None):
        """Arrays (q, qd, qdd) in tree joint order."""
        q = self._q0.copy()
        n = len(q)
        qd = np.zeros(n)
        qdd = np.zeros(n)
        for unit, deltas in self._units:
            s, sd, sdd = unit.evaluate(t, piece_time)
            q += s * deltas
            qd += sd * deltas
            qdd += sdd * deltas
        return q, qd, qdd

    def piece(self, t: float) -> tuple:
        """Identifier of the smooth piece containing t (one index per profile)."""
        return tuple(p.piece(t) for p in self.profiles.values())

    def segment_end(self, t: float) -> float:
        """First breakpoint after t (or the stage end): the end of the smooth piece containing t."""
        later = [b for b in self.breakpoints if b > t]
        return min(later + [self.end])

    def piece_time(self, t0: float, t1: float) -> float:
        """Time that selects the profile pieces for a step [t0, t1]: its midpoint."""
        return 0.5 * (t0 + t1)

    def side_time(self, t: float, side: str) -> float:
        """Time that selects the smooth piece just before (``side="left"``) or just after
        (``"right"``) the instant ``t``: the midpoint between ``t`` and the nearest breakpoint (or
        stage bound) on that side.  Away from breakpoints both sides give the piece containing t; at
        a breakpoint they give the two pieces that meet there.  The one place where a side is turned
        into a piece: engines receive the resulting time."""
        bounds = self._bounds
        if side == "left":
            i = bisect.bisect_left(bounds, t - SIDE_TOL) - 1
            return 0.5 * (bounds[i] + t) if i >= 0 else t - 1.0
        if side == "right":
            i = bisect.bisect_right(bounds, t + SIDE_TOL)
            return 0.5 * (t + bounds[i]) if i < len(bounds) else t + 1.0
        raise ValueError(f"side must be 'left' or 'right', not {side!r}")
