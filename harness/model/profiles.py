"""Piecewise-polynomial joint profiles: quintic Hermite segments and interpolating cubic splines.

Every profile gives a joint's *displacement* (rad, or m for a prismatic joint) from its value at the
profile's first knot, with exact first and second time derivatives, and answers the small protocol
:class:`Profile` that :class:`harness.model.motion.JointMotion` evaluates: ``start``, ``end``,
``breakpoints``, ``piece(t)`` and ``evaluate(t, piece_time)``.  Times are absolute (s).

Pieces are numbered like :class:`harness.model.motion.Trapezoid`'s: 0 before the first knot, ``i``
for the polynomial on ``[knots[i-1], knots[i]]``, ``len(knots)`` from the last knot on.  Outside the
knots a profile holds its end displacement with zero velocity and acceleration.

Choice of the polynomial (:func:`select_piece`): ``evaluate(t, piece_time)`` uses the polynomial of
the piece containing ``piece_time`` when ``t`` lies in that piece's closed interval (within
:data:`SIDE_TOL`), otherwise the piece containing ``t``.  An integrator stage on a knot therefore uses
the polynomial of its own step, and a ``piece_time`` that lies several pieces away (a
``JointMotion.side_time`` computed from a spline's two end breakpoints, or a step wider than a
spline interval) never extrapolates a polynomial outside its interval.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

#: instants closer than this (s) to a breakpoint or knot count as that breakpoint or knot
SIDE_TOL = 1e-9

#: boundary conditions of :class:`CubicSplineProfile` -> scipy ``bc_type``
SPLINE_BOUNDARIES = {"clamped": "clamped", "natural": "natural", "not-a-knot": "not-a-knot"}


@runtime_checkable
class Profile(Protocol):
    """What :class:`harness.model.motion.JointMotion` needs from a joint profile."""

    @property
    def start(self) -> float: ...  # s

    @property
    def end(self) -> float: ...  # s

    @property
    def breakpoints(self) -> tuple[float, ...]: ...  # s: where q, q' or q'' may jump (always start and end)

    def piece(self, t: float) -> int: ...  # index of the polynomial piece containing t

    def evaluate(self, t: float, piece_time: float | None = None) -> tuple[float, float, float]: ...


def select_piece(knots, t: float, piece_time: float | None) -> int:
    """Piece whose polynomial is evaluated at ``t``: the piece containing ``piece_time`` if ``t``
    lies in its closed interval (within :data:`SIDE_TOL`), else the piece containing ``t``.
    ``knots`` is a sorted sequence of absolute times (a list: bisect on it is fast)."""
    k = bisect.bisect_right(knots, t)
    if piece_time is None or piece_time == t:
        return k
    kp = bisect.bisect_right(knots, piece_time)
    if kp == k:
        return k
    lo = knots[kp - 1] if kp > 0 else -math.inf
    hi = knots[kp] if kp < len(knots) else math.inf
    return kp if lo - SIDE_TOL <= t <= hi + SIDE_TOL else k


def derivative_coefficients(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients (ascending powers along axis 0) of the first and second derivative of a
    polynomial, padded to the same number of rows."""
    j = np.arange(c.shape[0], dtype=float).reshape((-1,) + (1,) * (c.ndim - 1))
    d1 = np.zeros_like(c)
    d1[:-1] = (j * c)[1:]
    d2 = np.zeros_like(c)
    d2[:-1] = (j * d1)[1:]
    return d1, d2


@dataclass(frozen=True, eq=False)
class PiecewisePolynomial:
    """Displacement given by one polynomial per knot interval, in the local power basis
    ``u = t - knots[i]``: ``coefficients[i, j]`` multiplies ``u**j`` (ascending powers)."""

    knots: tuple[float, ...]  # s, absolute, strictly increasing
    coefficients: np.ndarray  # (intervals, order), displacement from the value at knots[0]
    value_at_start: float = 0.0  # the joint's coordinate at knots[0] (rad or m)

    def __post_init__(self):
        knots = tuple(float(k) for k in self.knots)
        c = np.array(self.coefficients, dtype=float)
        if len(knots) < 2 or not all(np.isfinite(knots)) or np.any(np.diff(knots) <= 0):
            raise ValueError("knots must be at least two finite, strictly increasing times")
        if c.ndim != 2 or c.shape[0] != len(knots) - 1 or not np.all(np.isfinite(c)):
            raise ValueError(f"coefficients must be a finite ({len(knots) - 1}, order) array")
        object.__setattr__(self, "knots", knots)
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "_knots_list", list(knots))
        d1, d2 = derivative_coefficients(c.T)
        object.__setattr__(self, "_rows", [tuple(r) for r in np.stack([c.T, d1, d2], axis=1).T.tolist()])
        h = knots[-1] - knots[-2]
        object.__setattr__(self, "_final", float(np.polyval(c[-1][::-1], h)))

    @property
    def start(self) -> float:
        return self.knots[0]

    @property
    def end(self) -> float:
        return self.knots[-1]

    @property
    def final_displacement(self) -> float:
        """Displacement at the last knot, held from there on."""
        return self._final

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return self.knots

    def piece(self, t: float) -> int:
        """0 before the first knot, i on [knots[i-1], knots[i]), len(knots) from the last knot on."""
        return bisect.bisect_right(self._knots_list, t)

    def evaluate(self, t: float, piece_time: float | None = None) -> tuple[float, float, float]:
        """(displacement, velocity, acceleration) at t on the polynomial chosen by :func:`select_piece`."""
        k = select_piece(self._knots_list, t, piece_time)
        if k == 0:
            return 0.0, 0.0, 0.0
        if k >= len(self.knots):
            return self._final, 0.0, 0.0
        u = t - self.knots[k - 1]
        out = []
        for coeffs in self._rows[k - 1]:
            acc = 0.0
            for c in reversed(coeffs):
                acc = acc * u + c
            out.append(acc)
        return out[0], out[1], out[2]


def _from_ppoly(p) -> np.ndarray:
    """scipy PPoly coefficients (descending powers, shape (order, intervals)) -> ascending rows."""
    return np.ascontiguousarray(p.c[::-1].T)


class QuinticSegments(PiecewisePolynomial):
    """Quintic Hermite segments between knots ``t_0 < ... < t_n`` (absolute s) with the position,
    velocity and acceleration given at every knot: q, q' and q'' are continuous (C2) by construction
    and take the given values at the knots.  The knots are the breakpoints (the polynomial changes
    there and the third derivative jumps), so a run loop puts every knot on its time grid.

    ``positions`` are the joint's coordinate at the knots (rad or m, absolute or relative: the
    profile is the displacement from ``positions[0]``); velocities and accelerations default to 0."""

    def __init__(self, knots, positions, velocities=None, accelerations=None):
        t = np.asarray(knots, dtype=float)
        p = np.asarray(positions, dtype=float)
        v = np.zeros_like(p) if velocities is None else np.asarray(velocities, dtype=float)
        a = np.zeros_like(p) if accelerations is None else np.asarray(accelerations, dtype=float)
        if t.ndim != 1 or not (p.shape == v.shape == a.shape == t.shape):
            raise ValueError("knots, positions, velocities and accelerations must have the same length")
        if len(t) < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("knots must be at least two finite, strictly increasing times")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))):
            raise ValueError("positions, velocities and accelerations must be finite")
        from scipy.interpolate import BPoly, PPoly  # imported when used: scipy.interpolate costs 0.6 s to import

        pp = PPoly.from_bernstein_basis(BPoly.from_derivatives(t, np.stack([p - p[0], v, a], axis=1)))
        c = _from_ppoly(pp)
        c[:, 0] = p[:-1] - p[0]  # the value at each left knot, exact
        super().__init__(tuple(t), c, float(p[0]))
        object.__setattr__(self, "_final", float(p[-1] - p[0]))
        object.__setattr__(self, "velocities", tuple(v))
        object.__setattr__(self, "accelerations", tuple(a))
        object.__setattr__(self, "positions", tuple(p))


class CubicSplineProfile(PiecewisePolynomial):
    """Interpolating cubic spline through samples ``(t_i, y_i)`` (absolute s; rad or m), C2, with
    exact first and second derivatives (scipy.interpolate.CubicSpline).  The profile is the
    displacement from ``values[0]``.

    ``boundary``: ``"clamped"`` (default: zero velocity at both ends, for rest-to-rest motions),
    ``"natural"`` (zero acceleration at both ends) or ``"not-a-knot"``.

    Breakpoints are only the first and last sample times: q, q' and q'' are continuous at the
    interior knots (only the third derivative jumps there), so they are not discontinuities a run loop
    must step onto, and a 100 Hz table does not flood the time grid.  ``piece(t)`` still numbers the
    polynomial intervals, and ``evaluate`` picks the interval as :func:`select_piece` says.

    Order of accuracy: across an interior knot q, q' and q'' are continuous and q''' jumps (by J).
    A fixed step of size h of a 4th-order method (RK4) that contains a knot therefore loses order:
    if the right-hand side uses q and q' only (the momentum map: base velocity from joint rates), its
    second time derivative jumps and the step's local error is O(J h^3); if it uses q'' (the base
    acceleration integrated to the base twist, as in the R-W and Pinocchio engines), its first time
    derivative jumps and the local error of the twist is O(J h^2), against O(h^5) for a step
    without a knot (measured in tests/test_motion.py: local orders 3.0, 2.0 and 5.0).  Knots a fixed
    spacing d > h apart give a global error bounded by O(h^3 sum J), respectively O(h^2 sum J): third
    or second order in h, not fourth (measured: 2.0 for the acceleration form; in the velocity form
    the signed local errors partly cancel and the observed error lies irregularly below the bound).
    For samples of a smooth motion J = O(d), so sum J = O(duration max|q''''|) does not grow as the
    samples get denser.  When every knot is a step end point (a 100 Hz table and a step dividing
    0.01 s, from the stage start) no step contains a knot and RK4 keeps its fourth order (measured:
    4.0); :attr:`harness.model.motion.JointMotion.knots` lists the knots for a run loop that wants to
    put them on its grid.  An adaptive integrator (DOP853 in the reference engine) controls the local
    error at each knot by itself.
    """

    def __init__(self, times, values, boundary: str = "clamped"):
        t = np.asarray(times, dtype=float)
        y = np.asarray(values, dtype=float)
        if boundary not in SPLINE_BOUNDARIES:
            raise ValueError(f"boundary must be one of {', '.join(SPLINE_BOUNDARIES)}, not {boundary!r}")
        if t.ndim != 1 or y.shape != t.shape:
            raise ValueError("times and values must be 1-D and of the same length")
        if len(t) < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise ValueError("times must be at least two finite, strictly increasing values")
        if not np.all(np.isfinite(y)):
            raise ValueError("values must be finite")
        from scipy.interpolate import CubicSpline

        spline = CubicSpline(t, y - y[0], bc_type=SPLINE_BOUNDARIES[boundary])
        c = _from_ppoly(spline)
        c[:, 0] = y[:-1] - y[0]  # interpolation: the sample at each left knot, exact
        super().__init__(tuple(t), c, float(y[0]))
        object.__setattr__(self, "_final", float(y[-1] - y[0]))
        object.__setattr__(self, "boundary", boundary)
        object.__setattr__(self, "spline", spline)  # scipy's object (displacement), for comparisons

    @property
    def breakpoints(self) -> tuple[float, ...]:
        return (self.knots[0], self.knots[-1])
