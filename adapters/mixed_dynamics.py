"""Mixed dynamics of a free base with prescribed joint accelerations, from an engine's own mass matrix
and bias forces: the joint torques that make the engine's forward dynamics return exactly the
prescribed joint accelerations (and the free-floating response on the base).

With the generalized velocity ordered [base (6), joints (n)], ``M`` the mass matrix and ``h`` the
bias forces (Coriolis, centrifugal, gravity, minus passive forces) so that ``M a + h = [0; tau]``:

    a_base = -M_bb^-1 (M_bj qdd + h_b),     tau = M_jb a_base + M_jj qdd + h_j.

The adapters that feed these torques at every integrator stage (MuJoCo's control callback, Exudyn's
force user function, Drake's controller system) call :func:`mixed_torques` there: one compiled call
(Numba, cached on disk) instead of a dozen small numpy operations, which dominate the cost of a
stage on trees of a few tens of bodies.  ``M_bb`` (the locked system's inertia) is symmetric
positive definite: it is solved by a Cholesky factorisation.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


#: float64 work space of :func:`mixed_torques_into` beyond the nv of ``h``: b (6), L (36), y (6), a (6)
WORK_EXTRA = 54


@njit(cache=True)
def mixed_torques(M, bias, passive, qdd, order, out, out_index) -> int:
    """Write the joint torques ``tau`` of the mixed dynamics into ``out[out_index]`` (float64 arrays).

    ``M`` (nv, nv) and ``bias``, ``passive`` (nv,) in the engine's own velocity order; ``order`` (nv,)
    the engine's index of each coordinate in the order [base (6), tree joints (n)]; ``h = bias -
    passive``; ``qdd`` (n,) in tree order.  Returns 0, or ``k`` > 0 if the base block's leading
    minor of order k is not positive (then ``out`` is left as it was)."""
    return mixed_torques_into(M, bias, passive, qdd, order, out, out_index, np.empty(order.shape[0] + WORK_EXTRA))


@njit(cache=True)
def mixed_torques_into(M, bias, passive, qdd, order, out, out_index, work) -> int:
    """:func:`mixed_torques` with its work space given (``work``: float64, nv + :data:`WORK_EXTRA`),
    so it allocates nothing: callable from a C callback without Numba's runtime."""
    nv = order.shape[0]
    n = nv - 6
    h = work[:nv]
    for i in range(nv):
        h[i] = bias[order[i]] - passive[order[i]]
    b = work[nv:nv + 6]
    for i in range(6):
        s = h[i]
        oi = order[i]
        for j in range(n):
            s += M[oi, order[6 + j]] * qdd[j]
        b[i] = s
    L = work[nv + 6:nv + 42].reshape((6, 6))  # only its lower triangle is written and read
    for i in range(6):
        oi = order[i]
        for j in range(i + 1):
            s = M[oi, order[j]]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return i + 1  # the leading minor of that order is not positive: not SPD
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    y = work[nv + 42:nv + 48]
    for i in range(6):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    a = work[nv + 48:nv + 54]
    for i in range(5, -1, -1):
        s = y[i]
        for k in range(i + 1, 6):
            s -= L[k, i] * a[k]
        a[i] = s / L[i, i]
    for r in range(n):
        orow = order[6 + r]
        s = h[6 + r]
        for c in range(6):
            s -= M[orow, order[c]] * a[c]
        for c in range(n):
            s += M[orow, order[6 + c]] * qdd[c]
        out[out_index[r]] = s
    return 0
