"""Prescribed joint motion: profiles that know their breakpoints, and the motion of a whole tree.

A profile gives one joint's displacement from its value at the stage start, with exact first and
second derivatives: a :class:`Trapezoid` (below), or the piecewise polynomials of
:mod:`harness.model.profiles` (:class:`QuinticSegments`, :class:`CubicSplineProfile`).

A trapezoid moves a joint by ``delta`` (rad) in ``duration`` seconds, accelerating uniformly for
``accel_time`` seconds at the start and decelerating for ``accel_time`` at the end (the paper's 0.5 s
uniform acceleration and deceleration).  The acceleration jumps at the breakpoints; every evaluation
can choose the piece explicitly (``piece_time``), so an integrator stage that lands on a breakpoint
uses the acceleration of the step it belongs to (the left-side limit at the end of a step).
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from harness.model.profiles import (  # noqa: F401  (re-exported: one import for every profile kind)
    SIDE_TOL,
    CubicSplineProfile,
    PiecewisePolynomial,
    Profile,
    QuinticSegments,
    derivative_coefficients,
    select_piece,
)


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
    def end(self) -> float:
        return self.start + self.duration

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


def polynomial_table(knots: tuple, members: list, n: int) -> np.ndarray:
    """The coefficient table of piecewise polynomials sharing ``knots``: ``members`` is a list of
    (joint index, PiecewisePolynomial); the result C has shape (pieces + 2, order, 3, n), C[k, :, d, i]
    the power coefficients of joint i's d-th derivative on piece k (about the piece start).  Piece 0
    (before the first knot) is zero, the last (after the last knot) holds the final displacement."""
    order = max(p.coefficients.shape[1] for _, p in members)
    m = len(knots) - 1
    C = np.zeros((m + 2, order, 3, n))
    for i, p in members:
        c = np.zeros((m, order))
        c[:, : p.coefficients.shape[1]] = p.coefficients
        d1, d2 = derivative_coefficients(c.T)
        C[1 : m + 1, :, 0, i] = c
        C[1 : m + 1, :, 1, i] = d1.T
        C[1 : m + 1, :, 2, i] = d2.T
        C[m + 1, 0, 0, i] = p.final_displacement  # held after the last knot
    return C


class _PolynomialGroup:
    """Piecewise polynomials of several joints that share their knots, evaluated together: one
    power vector times one (order, 3 n) coefficient matrix per piece gives q, q', q'' of all joints."""

    def __init__(self, knots: tuple, members: list, n: int):
        C = polynomial_table(knots, members, n)
        m, order = len(knots) - 1, C.shape[1]
        self.knots = list(knots)
        self.origins = [knots[0]] + list(knots[:-1]) + [knots[-1]]
        self.order = order
        self.coefficients = C.reshape(m + 2, order, 3 * n)
        self.n = n

    def evaluate(self, t: float, piece_time: float | None) -> np.ndarray:
        k = select_piece(self.knots, t, piece_time)
        u = t - self.origins[k]
        powers = [1.0]
        for _ in range(self.order - 1):
            powers.append(powers[-1] * u)
        return (np.array(powers) @ self.coefficients[k]).reshape(3, self.n)


@dataclass(frozen=True)
class JointMotion:
    """Prescribed motion of every joint of a tree during one stage (joints not listed stay at q0).

    ``profiles`` maps joint names to profiles (:class:`Trapezoid`, :class:`QuinticSegments`,
    :class:`CubicSplineProfile`, or any :class:`Profile`), which may be mixed.  Evaluation is
    vectorised: trapezoids sharing one timing are evaluated once as a unit profile scaled by their
    deltas, piecewise polynomials sharing their knots as one coefficient matrix per piece, so the cost
    per evaluation hardly grows with the number of joints; other profiles are evaluated one by one."""

    joint_names: tuple[str, ...]
    q0: np.ndarray  # value at the stage start (tree coordinates)
    profiles: dict  # joint name -> profile
    start: float = 0.0  # stage start (s)
    end: float = float("inf")  # stage end (s)

    @property
    def breakpoints(self) -> tuple[float, ...]:
        """Every profile's breakpoints, sorted (computed once: the profiles are fixed at construction)."""
        return self._breakpoints

    @property
    def knots(self) -> tuple[float, ...]:
        """Every instant where a profile's polynomial changes: the breakpoints and the interior knots
        of cubic splines (where only q''' jumps).  A fixed-step run loop that puts these on its grid
        keeps a 4th-order integrator at 4th order (see :class:`CubicSplineProfile`)."""
        pts = set(self.breakpoints)
        for p in self.profiles.values():
            pts.update(getattr(p, "knots", ()))
        return tuple(sorted(pts))

    def __post_init__(self):
        n = len(self.joint_names)
        index = {name: i for i, name in enumerate(self.joint_names)}
        trapezoids: dict = {}
        polynomials: dict = {}
        others = []
        for name, p in self.profiles.items():
            if name not in index:
                raise ValueError(f"profile for unknown joint {name!r}")
            i = index[name]
            if isinstance(p, Trapezoid):
                key = (p.start, p.duration, p.accel_time)
                trapezoids.setdefault(key, np.zeros(n))[i] = p.delta
            elif isinstance(p, PiecewisePolynomial):
                polynomials.setdefault(p.knots, []).append((i, p))
            elif isinstance(p, Profile):
                others.append((i, p))
            else:
                raise TypeError(f"profile of joint {name!r} is not a profile: {type(p).__name__}")
        units = [(Trapezoid(s, T, ta, 1.0), np.stack([d, d, d])) for (s, T, ta), d in trapezoids.items()]
        object.__setattr__(self, "_units", units)
        object.__setattr__(self, "_groups", [_PolynomialGroup(k, ms, n) for k, ms in polynomials.items()])
        object.__setattr__(self, "_others", others)
        object.__setattr__(self, "_breakpoints", tuple(sorted({b for p in self.profiles.values() for b in p.breakpoints})))
        ends = [b for b in (self.start, self.end) if np.isfinite(b)]
        object.__setattr__(self, "_bounds", tuple(sorted(set(self.breakpoints) | set(ends))))
        object.__setattr__(self, "_piece_breakpoints", [list(p.breakpoints) for p in self.profiles.values()])
        base = np.zeros((3, n))
        base[0] = np.asarray(self.q0, dtype=float)
        object.__setattr__(self, "_base", base)
        object.__setattr__(self, "_q0", base[0].copy())

    def evaluate(self, t: float, piece_time: float | None = None):
        """Arrays (q, qd, qdd) in tree joint order."""
        out = self._base
        for unit, deltas in self._units:
            s, sd, sdd = unit.evaluate(t, piece_time)
            out = out + deltas * np.array(((s,), (sd,), (sdd,)))
        for group in self._groups:
            out = out + group.evaluate(t, piece_time)
        if self._others:
            out = out.copy()
            for i, p in self._others:
                out[:, i] += p.evaluate(t, piece_time)
        if out is self._base:
            out = out.copy()
        return out[0], out[1], out[2]

    def piece(self, t: float) -> tuple:
        """Identifier of the smooth piece containing t: for each profile, the number of its
        breakpoints at or before t (a trapezoid's own piece index; a cubic spline's interior knots
        are not breakpoints, so its smooth piece spans all its polynomial intervals)."""
        return tuple(bisect.bisect_right(b, t) for b in self._piece_breakpoints)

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
