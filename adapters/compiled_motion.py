"""A prescribed :class:`~harness.model.motion.JointMotion` as flat arrays, evaluated in compiled code.

Engines that step in compiled loops (the R-W kernel) or batch the joint values of many integrator
stages in one call (the Pinocchio adapter) evaluate the motion here instead of calling
``JointMotion.evaluate`` once per stage time.  The arrays hold the same terms ``JointMotion`` builds
from its public profiles, in the same order, and :func:`evaluate_into` does the same arithmetic:

* trapezoids sharing one timing ``(start, duration, accel_time)`` are one unit trapezoid
  (``delta = 1``) scaled by the joints' deltas (:class:`~harness.model.motion.Trapezoid`'s formulas,
  operation for operation);
* piecewise polynomials sharing their knots (:class:`~harness.model.profiles.QuinticSegments`,
  :class:`~harness.model.profiles.CubicSplineProfile`) are one coefficient block per piece for q, q',
  q'' of all joints, the piece chosen by :func:`~harness.model.profiles.select_piece`'s rule.

So the values equal ``JointMotion.evaluate`` to round-off (the trapezoid terms bit for bit; a
polynomial's power sum may round differently from numpy's matrix product).  A motion with another
profile kind, or a ``JointMotion`` subclass that changes ``evaluate`` or ``piece_time``, has no array
form (:func:`motion_arrays` returns None) and the engine evaluates it in Python.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adapters.jit import njit
from harness.model.motion import JointMotion, Trapezoid, polynomial_table
from harness.model.profiles import SIDE_TOL, PiecewisePolynomial


@dataclass(frozen=True, eq=False)
class MotionArrays:
    """Flat arrays of one motion (``n`` joints, ``U`` trapezoid timings, ``G`` knot groups).

    ``trapezoids`` (U, 3): start, duration, accel_time; ``deltas`` (U, n); ``knots`` all groups'
    knots concatenated, group g's at ``knots[knot_ptr[g]:knot_ptr[g + 1]]``; ``orders`` (G,);
    ``coefficients`` all groups' (pieces + 2, order, 3, n) blocks raveled, group g's from
    ``coef_ptr[g]`` (piece 0: before the first knot, last: held after the last knot);
    ``breakpoints``: the motion's breakpoints (for the piece keys of configuration caches)."""

    n: int
    q0: np.ndarray
    trapezoids: np.ndarray
    deltas: np.ndarray
    knots: np.ndarray
    knot_ptr: np.ndarray
    orders: np.ndarray
    coefficients: np.ndarray
    coef_ptr: np.ndarray
    breakpoints: np.ndarray

    @property
    def args(self) -> tuple:
        """The arrays in the argument order of :func:`evaluate_into`."""
        return (self.q0, self.trapezoids, self.deltas, self.knots, self.knot_ptr, self.orders, self.coefficients,
                self.coef_ptr)

    def evaluate(self, t: float, piece_time: float) -> np.ndarray:
        """(3, n): q, q', q'' at ``t`` on the piece containing ``piece_time``."""
        out = np.empty((3, self.n))
        evaluate_into(*self.args, float(t), float(piece_time), out)
        return out

    def evaluate_steps(self, t0: float, ends: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(S, 3, 3, n): q, q', q'' at the start, midpoint and end of each step (:func:`evaluate_steps`)."""
        ends = np.ascontiguousarray(ends, dtype=float)
        if out is None:
            out = np.empty((ends.size, 3, 3, self.n))
        evaluate_steps(*self.args, float(t0), ends, out)
        return out


def motion_arrays(motion: JointMotion) -> MotionArrays | None:
    """The array form of ``motion``, or None when it has a profile kind (or a ``JointMotion``
    subclass behaviour) that :func:`evaluate_into` does not reproduce."""
    cls = type(motion)
    if not isinstance(motion, JointMotion) or cls.evaluate is not JointMotion.evaluate \
            or cls.piece_time is not JointMotion.piece_time:
        return None
    names = tuple(motion.joint_names)
    n = len(names)
    index = {name: i for i, name in enumerate(names)}
    trapezoids: dict = {}
    polynomials: dict = {}
    for name, p in motion.profiles.items():  # the grouping and order of JointMotion.__post_init__
        i = index[name]
        if isinstance(p, Trapezoid):
            trapezoids.setdefault((p.start, p.duration, p.accel_time), np.zeros(n))[i] = p.delta
        elif isinstance(p, PiecewisePolynomial):
            polynomials.setdefault(p.knots, []).append((i, p))
        else:
            return None
    knots, knot_ptr, orders, blocks, coef_ptr = [], [0], [], [], [0]
    for group_knots, members in polynomials.items():
        C = polynomial_table(group_knots, members, n)
        order = C.shape[1]
        knots.extend(group_knots)
        knot_ptr.append(len(knots))
        orders.append(order)
        blocks.append(C.ravel())
        coef_ptr.append(coef_ptr[-1] + C.size)
    U = len(trapezoids)
    return MotionArrays(
        n=n,
        q0=np.ascontiguousarray(motion.q0, dtype=float).reshape(n),
        trapezoids=np.array(list(trapezoids), dtype=float).reshape(U, 3),
        deltas=np.array(list(trapezoids.values()), dtype=float).reshape(U, n),
        knots=np.array(knots, dtype=float),
        knot_ptr=np.array(knot_ptr, dtype=np.int64),
        orders=np.array(orders, dtype=np.int64),
        coefficients=np.concatenate(blocks) if blocks else np.zeros(0),
        coef_ptr=np.array(coef_ptr, dtype=np.int64),
        breakpoints=np.array(motion.breakpoints, dtype=float),
    )


@njit(error_model="numpy")
def bisect_right(a, x, lo, hi):
    """Index after the last entry of ``a[lo:hi]`` that is <= x (Python's ``bisect.bisect_right``)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(error_model="numpy")
def evaluate_into(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr, t, pt, out):
    """q, q', q'' (rows of ``out``, (3, n)) at ``t`` on the pieces selected by ``pt``."""
    n = q0.shape[0]
    for j in range(n):
        out[0, j] = q0[j]
        out[1, j] = 0.0
        out[2, j] = 0.0
    for u in range(trapezoids.shape[0]):
        s, T, ta = trapezoids[u, 0], trapezoids[u, 1], trapezoids[u, 2]
        # Trapezoid.piece: how many of the breakpoints (s, s + ta, s + T - ta, s + T) are <= pt
        k = (s <= pt) + (s + ta <= pt) + (s + T - ta <= pt) + (s + T <= pt)
        vm = 1.0 / (T - ta)
        a = vm / ta
        if k == 0:
            v0, v1, v2 = 0.0, 0.0, 0.0
        elif k >= 4:
            v0, v1, v2 = 1.0, 0.0, 0.0
        elif k == 1:
            x = t - s
            v0, v1, v2 = 0.5 * a * x * x, a * x, a
        elif k == 2:
            x = t - s - ta
            v0, v1, v2 = 0.5 * a * ta * ta + vm * x, vm, 0.0
        else:
            x = s + T - t
            v0, v1, v2 = 1.0 - 0.5 * a * x * x, a * x, -a
        for j in range(n):
            d = deltas[u, j]
            out[0, j] = out[0, j] + d * v0
            out[1, j] = out[1, j] + d * v1
            out[2, j] = out[2, j] + d * v2
    for g in range(orders.shape[0]):
        lo, hi = knot_ptr[g], knot_ptr[g + 1]
        # select_piece: the piece of pt if t lies in its closed interval (within SIDE_TOL), else t's
        k = bisect_right(knots, t, lo, hi) - lo
        kp = bisect_right(knots, pt, lo, hi) - lo
        if pt != t and kp != k:
            left = knots[lo + kp - 1] if kp > 0 else -math.inf
            right = knots[lo + kp] if kp < hi - lo else math.inf
            if left - SIDE_TOL <= t <= right + SIDE_TOL:
                k = kp
        x = t - (knots[lo] if k == 0 else knots[lo + k - 1])
        order = orders[g]
        base = coef_ptr[g] + k * order * 3 * n
        for c in range(3):
            for j in range(n):
                acc = 0.0  # the group's own power sum, then added (as JointMotion adds its block)
                power = 1.0
                for r in range(order):
                    acc += power * coefficients[base + (r * 3 + c) * n + j]
                    power *= x
                out[c, j] = out[c, j] + acc


@njit(error_model="numpy")
def evaluate_steps(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr, t0, ends, out):
    """The joint values of the RK4 stages of the steps [t0, ends[0]], [ends[0], ends[1]], ...:
    ``out[s, 0 | 1 | 2]`` (3, n) at the step's start, midpoint ``t0 + h / 2`` and end, each on the
    piece of the step's midpoint ``(t0 + t1) / 2`` (``JointMotion.piece_time``)."""
    for s in range(ends.shape[0]):
        t1 = ends[s]
        pt = 0.5 * (t0 + t1)
        evaluate_into(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr, t0, pt, out[s, 0])
        evaluate_into(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr, t0 + 0.5 * (t1 - t0), pt,
                      out[s, 1])
        evaluate_into(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr, t1, pt, out[s, 2])
        t0 = t1
