"""Compiled recursive Newton-Euler passes of a free-floating tree, on its flat arrays (Numba).

The arrays are those of :mod:`harness.model.kinematics_kernels` (``parents``, ``axes``, ``prismatic``,
``masses``, ``coms``, ``inertias``; body poses ``R`` (N, 3, 3), ``p`` (N, 3)).  The arithmetic is
:func:`harness.model.inverse_dynamics._newton_euler_recursive`'s, joint by joint and body by body:
an outward pass of velocities and accelerations, the bodies' inertial wrenches, an inward pass that
sums each subtree's wrench; and the locked system's inertia for the free base's accelerations.
World frame, SI units.
"""
from __future__ import annotations

import numpy as np

from harness.model import kinematics_kernels
from harness.model.jit import njit
from harness.model.kinematics_kernels import cross_into, mass_frames, rotate_into


@njit(error_model="numpy", depends=(kinematics_kernels,))
def newton_euler(parents, axes, prismatic, masses, coms, inertias, R, p, w0, v0, alpha0, a0, qd, qdd, g):
    """Residual base wrench (force F0, moment N0 about the base frame origin) and joint forces
    ``tau`` (n,) for base accelerations ``a0`` (of the base frame origin) and ``alpha0``: a joint's
    force is its subtree's moment about the axis (revolute) or force along it (prismatic)."""
    n = parents.shape[0]
    N = n + 1
    w = np.empty((N, 3))
    alpha = np.empty((N, 3))
    vo = np.empty((N, 3))
    ao = np.empty((N, 3))
    for a in range(3):
        w[0, a], alpha[0, a], vo[0, a], ao[0, a] = w0[a], alpha0[a], v0[a], a0[a]
    U = np.empty((n, 3))
    r = np.empty(3)
    wr = np.empty(3)
    t2 = np.empty(3)
    t3 = np.empty(3)
    wu = np.empty(3)
    for j in range(n):
        P, C = parents[j], j + 1
        u = U[j]
        rotate_into(R[P], axes[j], u)
        for a in range(3):
            r[a] = p[C, a] - p[P, a]
        cross_into(w[P], r, wr)
        cross_into(alpha[P], r, t2)
        cross_into(w[P], wr, t3)  # w x (w x r)
        cross_into(w[P], u, wu)
        if prismatic[j]:
            for a in range(3):
                w[C, a] = w[P, a]
                alpha[C, a] = alpha[P, a]
                vo[C, a] = (vo[P, a] + wr[a]) + u[a] * qd[j]
                ao[C, a] = (((ao[P, a] + t2[a]) + t3[a]) + 2.0 * wu[a] * qd[j]) + u[a] * qdd[j]
        else:
            for a in range(3):
                w[C, a] = w[P, a] + u[a] * qd[j]
                alpha[C, a] = (alpha[P, a] + u[a] * qdd[j]) + wu[a] * qd[j]
                vo[C, a] = vo[P, a] + wr[a]
                ao[C, a] = (ao[P, a] + t2[a]) + t3[a]
    rc, _, Iw = mass_frames(coms, inertias, R, p)
    F = np.empty((N, 3))
    Nm = np.empty((N, 3))  # moment about the body frame origin
    Ia = np.empty(3)
    Iwv = np.empty(3)
    for i in range(N):
        cross_into(alpha[i], rc[i], t2)
        cross_into(w[i], rc[i], wr)
        cross_into(w[i], wr, t3)
        for a in range(3):
            F[i, a] = masses[i] * (((ao[i, a] + t2[a]) + t3[a]) - g[a])
        rotate_into(Iw[i], alpha[i], Ia)
        rotate_into(Iw[i], w[i], Iwv)
        cross_into(w[i], Iwv, t2)
        cross_into(rc[i], F[i], t3)
        for a in range(3):
            Nm[i, a] = (Ia[a] + t2[a]) + t3[a]
    tau = np.empty(n)
    for j in range(n - 1, -1, -1):
        C, P = j + 1, parents[j]
        X = F[C] if prismatic[j] else Nm[C]
        tau[j] = U[j, 0] * X[0] + U[j, 1] * X[1] + U[j, 2] * X[2]
        for a in range(3):
            r[a] = p[C, a] - p[P, a]
        cross_into(r, F[C], t2)
        for a in range(3):
            F[P, a] += F[C, a]
            Nm[P, a] += Nm[C, a] + t2[a]
    F0 = np.empty(3)
    N0 = np.empty(3)
    for a in range(3):
        F0[a], N0[a] = F[0, a], Nm[0, a]
    return F0, N0, tau


@njit(error_model="numpy", depends=(kinematics_kernels,))
def locked_inertia(masses, coms, inertias, R, p):
    """6x6 inertia of the whole (locked) system for base accelerations [a_origin; alpha] about p[0]
    (:func:`harness.model.inverse_dynamics.base_locked_inertia`)."""
    N = masses.shape[0]
    _, com, Iw = mass_frames(coms, inertias, R, p)
    M = np.zeros((6, 6))
    mtot = 0.0
    mc = np.zeros(3)  # sum_i m_i c_i, c_i the CoM relative to the base frame origin
    SS = np.zeros((3, 3))  # sum_i m_i skew(c_i)^2,  skew(c)^2 = c c^T - (c . c) I
    c = np.empty(3)
    for i in range(N):
        mtot += masses[i]
        cc = 0.0
        for a in range(3):
            c[a] = com[i, a] - p[0, a]
            cc += c[a] * c[a]
            mc[a] += masses[i] * c[a]
        for a in range(3):
            for b in range(3):
                M[3 + a, 3 + b] += Iw[i, a, b]
                SS[a, b] += masses[i] * (c[a] * c[b])
            SS[a, a] -= masses[i] * cc
    # top right: -sum_i m_i skew(c_i) = -skew(mc); bottom left: its negative
    M[0, 4], M[0, 5], M[1, 3], M[1, 5], M[2, 3], M[2, 4] = mc[2], -mc[1], -mc[2], mc[0], mc[1], -mc[0]
    for a in range(3):
        M[a, a] = mtot
        for b in range(3):
            M[3 + a, 3 + b] -= SS[a, b]
            M[3 + a, b] = -M[a, 3 + b]
    return M
