"""Compiled per-body recursions of a tree's kinematics and of its momentum map, on flat arrays (Numba).

The arrays are those of :class:`harness.model.compiled_recursions.TreeArrays` (n joints, N = n + 1
bodies, regular labelling: joint ``j`` has child ``j + 1`` and a parent index below it):

* ``parents`` (n,) int; ``axes`` (n, 3) unit axes in the parent frame; ``origins`` (n, 3) child frame
  origins at q = 0 in the parent frame; ``K``, ``K2`` (n, 3, 3) the axes' cross-product matrices and
  their squares (Rodrigues' formula); ``prismatic`` (n,) bool;
* ``masses`` (N,); ``coms`` (N, 3) centres of mass in the body frames; ``inertias`` (N, 3, 3) about
  the CoM in the body frames; ``support`` (n, N) bool, joint j on body i's path to the base.

The functions do the arithmetic of :mod:`harness.model.kinematics` (and of the momentum map's
vectorised sums) one body at a time, in the same order of operations up to the summation order of
small products: results agree to round-off.  The code is plain scalar loops over small work arrays
(no array expressions, slices or ``np.linalg``), which Numba compiles in a fraction of the time.
World frame, SI units, quaternions (w, x, y, z).
"""
from __future__ import annotations

import numpy as np

from harness.model.jit import njit

# --- small helpers (each compiled once; calls keep the kernels' typed code short) --------------


@njit(error_model="numpy")
def cross_into(a, b, out):
    """out = a x b (3-vectors); out may not alias a or b."""
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(error_model="numpy")
def rotate_into(R, x, out):
    """out = R x (3x3 times 3-vector); out may not alias x."""
    for a in range(3):
        out[a] = R[a, 0] * x[0] + R[a, 1] * x[1] + R[a, 2] * x[2]


@njit(error_model="numpy")
def matmul_into(A, B, out):
    """out = A B (3x3); out may not alias A or B."""
    for a in range(3):
        for b in range(3):
            out[a, b] = A[a, 0] * B[0, b] + A[a, 1] * B[1, b] + A[a, 2] * B[2, b]


@njit(error_model="numpy")
def world_inertia_into(R, I, out):
    """out = R I R^T (3x3)."""
    RI = np.empty((3, 3))
    matmul_into(R, I, RI)
    for a in range(3):
        for b in range(3):
            out[a, b] = RI[a, 0] * R[b, 0] + RI[a, 1] * R[b, 1] + RI[a, 2] * R[b, 2]


@njit(error_model="numpy")
def quat_matrix(quat):
    """Rotation matrix of a quaternion (w, x, y, z), normalised first
    (:func:`harness.model.conventions.quat_to_matrix`)."""
    s = np.sqrt(quat[0] * quat[0] + quat[1] * quat[1] + quat[2] * quat[2] + quat[3] * quat[3])
    w, x, y, z = quat[0] / s, quat[1] / s, quat[2] / s, quat[3] / s
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R


@njit(error_model="numpy")
def mass_frames(coms, inertias, R, p):
    """Per body: CoM offset ``rc = R com`` (N, 3), world CoM ``p + rc`` (N, 3) and world inertia about
    the CoM ``R I R^T`` (N, 3, 3)."""
    N = coms.shape[0]
    rc = np.empty((N, 3))
    com = np.empty((N, 3))
    Iw = np.empty((N, 3, 3))
    for i in range(N):
        rotate_into(R[i], coms[i], rc[i])
        world_inertia_into(R[i], inertias[i], Iw[i])
        for a in range(3):
            com[i, a] = p[i, a] + rc[i, a]
    return rc, com, Iw


# --- the recursions ----------------------------------------------------------------------------


@njit(error_model="numpy")
def poses(parents, axes, origins, K, K2, prismatic, base_R, base_p, q):
    """World orientation (N, 3, 3) and frame origin (N, 3) of every body: a revolute joint turns its
    child by Rodrigues' ``I + sin q K + (1 - cos q) K^2``; a prismatic one slides its child's origin
    to ``origin + axis q``."""
    n = parents.shape[0]
    R = np.empty((n + 1, 3, 3))
    p = np.empty((n + 1, 3))
    for a in range(3):
        p[0, a] = base_p[a]
        for b in range(3):
            R[0, a, b] = base_R[a, b]
    Rj = np.empty((3, 3))
    o = np.empty(3)
    Ro = np.empty(3)
    for j in range(n):
        P = parents[j]
        if prismatic[j]:
            for a in range(3):
                for b in range(3):
                    Rj[a, b] = 0.0
                Rj[a, a] = 1.0
                o[a] = origins[j, a] + axes[j, a] * q[j]
        else:
            s = np.sin(q[j])
            c1 = 1.0 - np.cos(q[j])
            for a in range(3):
                for b in range(3):
                    Rj[a, b] = s * K[j, a, b] + c1 * K2[j, a, b]
                Rj[a, a] = 1.0 + c1 * K2[j, a, a]  # K has a zero diagonal
                o[a] = origins[j, a]
        matmul_into(R[P], Rj, R[j + 1])
        rotate_into(R[P], o, Ro)
        for a in range(3):
            p[j + 1, a] = p[P, a] + Ro[a]
    return R, p


@njit(error_model="numpy")
def velocities(parents, axes, prismatic, coms, R, p, v0, w0, qd):
    """World CoM positions, CoM velocities and angular velocities (each (N, 3)) of every body, for
    base velocities ``v0`` (of the base frame origin) and ``w0`` and joint rates ``qd``."""
    n = parents.shape[0]
    N = n + 1
    w = np.empty((N, 3))
    vo = np.empty((N, 3))
    for a in range(3):
        w[0, a] = w0[a]
        vo[0, a] = v0[a]
    u = np.empty(3)
    r = np.empty(3)
    wr = np.empty(3)
    for j in range(n):
        P, C = parents[j], j + 1
        rotate_into(R[P], axes[j], u)
        for a in range(3):
            r[a] = p[C, a] - p[P, a]
        cross_into(w[P], r, wr)
        turn = 0.0 if prismatic[j] else qd[j]
        slide = qd[j] if prismatic[j] else 0.0
        for a in range(3):
            w[C, a] = w[P, a] + u[a] * turn
            vo[C, a] = (vo[P, a] + wr[a]) + u[a] * slide
    com = np.empty((N, 3))
    v = np.empty((N, 3))
    rc = np.empty(3)
    for i in range(N):
        rotate_into(R[i], coms[i], rc)
        for a in range(3):
            com[i, a] = p[i, a] + rc[a]
            r[a] = com[i, a] - p[i, a]
        cross_into(w[i], r, wr)
        for a in range(3):
            v[i, a] = vo[i, a] + wr[a]
    return com, v, w


@njit(error_model="numpy")
def momentum_map(parents, axes, origins, K, K2, prismatic, masses, coms, inertias, support, pos, quat, q, qd, h):
    """The momentum map solved for the base twist [v of the base frame origin; w] (world):
    ``A nu_base = rhs`` with ``A`` (6, 6) the locked system's momentum per base twist and ``rhs = h -
    A_joints qd``, ``h`` the total momentum ([linear; angular about the world origin]) and
    ``A_joints qd`` the momentum of the joint rates ``qd`` with the base at rest; returns A, rhs."""
    n = parents.shape[0]
    N = n + 1
    R, p = poses(parents, axes, origins, K, K2, prismatic, quat_matrix(quat), pos, q)
    _, com, Iw = mass_frames(coms, inertias, R, p)
    u = np.empty((n, 3))  # joint axis times rate: angular velocity (revolute) or velocity (prismatic)
    for j in range(n):
        rotate_into(R[parents[j]], axes[j], u[j])
        for a in range(3):
            u[j, a] *= qd[j]
    # momentum of the joint rates with the base at rest: each body's velocity sums its path's joints
    lever = np.empty(3)
    ux = np.empty(3)
    wq = np.empty(3)
    vq = np.empty(3)
    Iwq = np.empty(3)
    hq = np.zeros(6)
    for i in range(N):
        for a in range(3):
            wq[a] = 0.0
            vq[a] = 0.0
        for j in range(n):
            if support[j, i]:
                if prismatic[j]:
                    for a in range(3):
                        vq[a] += u[j, a]
                else:
                    for a in range(3):
                        lever[a] = com[i, a] - p[j + 1, a]
                    cross_into(u[j], lever, ux)
                    for a in range(3):
                        wq[a] += u[j, a]
                        vq[a] += ux[a]
        rotate_into(Iw[i], wq, Iwq)
        cross_into(com[i], vq, ux)
        for a in range(3):
            hq[a] += masses[i] * vq[a]
            hq[3 + a] += Iwq[a] + masses[i] * ux[a]
    # locked inertia of the whole system about the world origin, for [v_base, w_base]
    M = 0.0
    c = np.zeros(3)
    for i in range(N):
        M += masses[i]
        for a in range(3):
            c[a] += masses[i] * com[i, a]
    d = np.empty(3)
    for a in range(3):
        c[a] /= M
        d[a] = c[a] - pos[a]
    A = np.zeros((6, 6))
    for a in range(3):
        A[a, a] = M
    # top right: -M skew(c - pos); bottom left: M skew(c)
    A[0, 4], A[0, 5], A[1, 3], A[1, 5], A[2, 3], A[2, 4] = M * d[2], -M * d[1], -M * d[2], M * d[0], M * d[1], -M * d[0]
    A[3, 1], A[3, 2], A[4, 0], A[4, 2], A[5, 0], A[5, 1] = -M * c[2], M * c[1], M * c[2], -M * c[0], -M * c[1], M * c[0]
    # bottom right: sum_i Iw_i - m_i skew(com_i) skew(r_i), r_i = com_i - pos
    # (skew(x) skew(y) = y x^T - (x . y) I)
    S = np.zeros((3, 3))
    r = np.empty(3)
    for i in range(N):
        xr = 0.0
        for a in range(3):
            r[a] = com[i, a] - pos[a]
            xr += com[i, a] * r[a]
        for a in range(3):
            for b in range(3):
                A[3 + a, 3 + b] += Iw[i, a, b]
                S[a, b] += masses[i] * (r[a] * com[i, b])
            S[a, a] -= masses[i] * xr
    rhs = np.empty(6)
    for a in range(3):
        rhs[a] = h[a] - hq[a]
        rhs[3 + a] = h[3 + a] - hq[3 + a]
        for b in range(3):
            A[3 + a, 3 + b] -= S[a, b]
    return A, rhs
