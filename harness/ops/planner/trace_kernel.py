"""The compiled loop of :meth:`harness.ops.planner.model.StageModel.trace`: the R-W kernel's RK4
steps (:func:`adapters.rw.kernel.advance`) between the sample instants, and at each sample the base
attitude angle and the joint torques of the mixed dynamics (:func:`adapters.rw.kernel.mixed_dynamics`),
in one call (no Python between samples).  It releases the GIL, so that threads evaluate several
paths at once (the optimiser's finite-difference Jacobian)."""
from __future__ import annotations

import math

import numpy as np

from adapters import compiled_motion
from adapters.jit import njit
from adapters.rw import kernel


@njit(error_model="numpy", nogil=True, depends=(kernel, compiled_motion))
def trace(y, ends, where, q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr, breakpoints,
          parents, axes, origin, com, inertia, mass, moments, prismatic, subtree_mass, total_mass, gravity,
          torques, att, rate, accel, tau):
    """Advance ``y`` (packed base state, in place) through ``ends``; at step end ``where[s]`` record
    the base attitude angle ``att[s]`` (rad), the joint rates and accelerations and, with ``torques``,
    the joint torques.  Returns the number of samples recorded (fewer on a non-finite state)."""
    n = q0.shape[0]
    cache = np.empty(kernel.CFG_SIZE)
    key = np.empty(2)
    key[0] = np.nan
    key[1] = -1.0
    joints = np.empty((3, n))
    acc6 = np.empty(6)
    tt = np.empty(n)
    R0 = np.empty((3, 3))
    t_prev = 0.0
    done = 0
    for s in range(where.shape[0]):
        w = where[s]
        k = kernel.advance(y, t_prev, ends[done:w + 1], q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients,
                           coef_ptr, breakpoints, parents, axes, origin, com, inertia, mass, moments, prismatic,
                           subtree_mass, total_mass, gravity, False, cache, key, joints)
        if k < w + 1 - done:
            return s
        t_prev = ends[w]
        done = w + 1
        vn = math.sqrt(y[4] * y[4] + y[5] * y[5] + y[6] * y[6])
        att[s] = 2.0 * math.atan2(vn, abs(y[3]))
        for j in range(n):
            rate[s, j] = joints[1, j]
            accel[s, j] = joints[2, j]
        if torques:
            qw, qx, qy, qz = y[3], y[4], y[5], y[6]
            r = 1.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
            R0[0, 0] = 1 - 2 * r * (qy * qy + qz * qz)
            R0[0, 1] = 2 * r * (qx * qy - qw * qz)
            R0[0, 2] = 2 * r * (qx * qz + qw * qy)
            R0[1, 0] = 2 * r * (qx * qy + qw * qz)
            R0[1, 1] = 1 - 2 * r * (qx * qx + qz * qz)
            R0[1, 2] = 2 * r * (qy * qz - qw * qx)
            R0[2, 0] = 2 * r * (qx * qz - qw * qy)
            R0[2, 1] = 2 * r * (qy * qz + qw * qx)
            R0[2, 2] = 1 - 2 * r * (qx * qx + qy * qy)
            kernel.mixed_dynamics(parents, axes, origin, com, inertia, mass, prismatic, total_mass, R0, y[10:13],
                                  joints[0].copy(), joints[1].copy(), joints[2].copy(), gravity, False, acc6, tt)
            for j in range(n):
                tau[s, j] = tt[j]
    return where.shape[0]
