"""Compiled (Numba) form of the R-W integrator's hot path: :func:`adapters.rw.dynamics.configuration`,
:func:`adapters.rw.dynamics.base_acceleration` and one RK4 step, with the same collected terms.

The matrix form sums over paths with the path matrix (``path^T x``: hinge k contributes to every body
whose path contains it).  Here the same sums are accumulated along the regular labelling (a body's
inboard body has a smaller number), which is what T encodes: ``(path^T x)_i = (path^T x)_L(i) + x_i``.
Sums over the bodies outboard of a hinge (``e_k``, ``Q_k``) are accumulated the other way, from the
highest body number down.  Every quantity is the one of :mod:`adapters.rw.dynamics`; the tests check
both forms against each other to round-off.

A configuration is packed in a flat array (see ``CFG_*``); functions are compiled on first use and
cached on disk by Numba (``cache=True``).
"""
from __future__ import annotations

import math

import numpy as np

from adapters import compiled_motion
from adapters.jit import njit

# layout of a packed configuration
CFG_C = slice(0, 6)  # [F; N] at W = 0, no gravity
CFG_L = slice(6, 24)  # (6, 3) linear in W, row-major
CFG_E = slice(24, 27)  # first mass moment about H1 (M cm)
CFG_K = slice(27, 36)  # (3, 3) sum_k (J_k - Q_k)
CFG_QC = slice(36, 39)  # sum_k axial(Q_k)
CFG_CM = slice(39, 42)  # system CoM from H1
CFG_CHOL = slice(42, 48)  # Cholesky factor (l00, l10, l20, l11, l21, l22) of the inertia about the CoM
CFG_SIZE = 48


@njit(error_model="numpy")
def _mat3(A, B, out):
    for a in range(3):
        for b in range(3):
            out[a, b] = A[a, 0] * B[0, b] + A[a, 1] * B[1, b] + A[a, 2] * B[2, b]


@njit(error_model="numpy")
def _matvec3(A, x, out):
    for a in range(3):
        out[a] = A[a, 0] * x[0] + A[a, 1] * x[1] + A[a, 2] * x[2]


@njit(error_model="numpy")
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(error_model="numpy")
def _rodrigues(axis, s, c1, A):
    """A = I + s K + c1 K^2 with K = [axis x] (K^2 = axis axis^T - I): the rotation by q about the unit
    axis for s = sin q, c1 = 1 - cos q."""
    x, y, z = axis[0], axis[1], axis[2]
    A[0, 0] = 1.0 + c1 * (x * x - 1.0)
    A[0, 1] = -s * z + c1 * x * y
    A[0, 2] = s * y + c1 * x * z
    A[1, 0] = s * z + c1 * x * y
    A[1, 1] = 1.0 + c1 * (y * y - 1.0)
    A[1, 2] = -s * x + c1 * y * z
    A[2, 0] = -s * y + c1 * x * z
    A[2, 1] = s * x + c1 * y * z
    A[2, 2] = 1.0 + c1 * (z * z - 1.0)


@njit(error_model="numpy")
def cholesky3(a00, a01, a02, a11, a12, a22):
    """Cholesky factor (l00, l10, l20, l11, l21, l22) of a symmetric positive definite 3x3 matrix
    (a non-positive pivot gives NaN, which the engine reports as a non-finite state)."""
    l00 = math.sqrt(a00)
    l10 = a01 / l00
    l20 = a02 / l00
    l11 = math.sqrt(a11 - l10 * l10)
    l21 = (a12 - l20 * l10) / l11
    l22 = math.sqrt(a22 - l20 * l20 - l21 * l21)
    return l00, l10, l20, l11, l21, l22


@njit(error_model="numpy")
def chol_solve3(l00, l10, l20, l11, l21, l22, b0, b1, b2):
    """x with L L^T x = b for the factor of :func:`cholesky3`."""
    y0 = b0 / l00
    y1 = (b1 - l10 * y0) / l11
    y2 = (b2 - l20 * y0 - l21 * y1) / l22
    x2 = y2 / l22
    x1 = (y1 - l21 * x2) / l11
    x0 = (y0 - l10 * x1 - l20 * x2) / l00
    return x0, x1, x2


@njit(error_model="numpy")
def configuration(parents, axes, origin, com, inertia, mass, moments, prismatic, subtree_mass, total_mass, q, qd, qdd,
                  out):
    """Packed :class:`adapters.rw.dynamics.RWConfiguration` of (q, q', q'') into ``out`` (CFG_SIZE,).

    ``parents``: inboard body of each body (-1 for the base); ``axes``/``origin``: hinge axis and position
    in the inboard body's frame (row 0 unused); ``com``/``inertia``/``mass``: body data (body frame);
    ``moments``: e'_k = sum_i path[k, i] m_i d'_ki (body k's frame) at q = 0; ``prismatic``: which
    hinges slide; ``subtree_mass``: mass outboard of (and including) each body."""
    N = parents.shape[0]
    R = np.empty((N, 3, 3))
    arm = np.zeros((N, 3))  # hinge positions from H1
    delta = np.zeros((N, 3))  # hinge k from its inboard body's hinge, A^L(k) (o'_k + sliding p'_k q_k)
    Om = np.zeros((N, 3))  # joints' share of omega
    sq = np.zeros((N, 3))  # joints' share of sigma
    U = np.zeros((N, 3))  # q'' share of omega'
    V = np.zeros((N, 3))  # sum_k path[k,i] arm_k x p_k qdd_k (turning), p_k qdd_k + 2 Om_L(k) x p_k qd_k (sliding)
    Tv = np.zeros((N, 3))  # sum_k path[k,i] p_k qd_k over the sliding hinges
    mom = np.empty((N, 3))  # e'_k at q: sliding children j add subtree_mass_j p'_j q_j
    for i in range(N):
        for a in range(3):
            mom[i, a] = moments[i, a]
    A = np.empty((3, 3))
    o = np.empty(3)
    p = np.empty(3)
    u = np.empty(3)
    pq = np.empty(3)
    tmp = np.empty(3)
    slides = False
    for a in range(3):
        for b in range(3):
            R[0, a, b] = 1.0 if a == b else 0.0
    for i in range(1, N):
        par = parents[i]
        _matvec3(R[par], axes[i], p)
        for a in range(3):
            u[a] = p[a] * qd[i - 1]
            pq[a] = p[a] * qdd[i - 1]
        if prismatic[i]:
            slides = True
            for a in range(3):
                o[a] = origin[i, a] + axes[i, a] * q[i - 1]
                mom[par, a] += subtree_mass[i] * axes[i, a] * q[i - 1]
                for b in range(3):
                    R[i, a, b] = R[par, a, b]
            _matvec3(R[par], o, delta[i])
            _cross(Om[par], u, tmp)
            for a in range(3):
                arm[i, a] = arm[par, a] + delta[i, a]
                Om[i, a] = Om[par, a]
                sq[i, a] = sq[par, a]
                U[i, a] = U[par, a]
                V[i, a] = V[par, a] + pq[a] + 2.0 * tmp[a]
                Tv[i, a] = Tv[par, a] + u[a]
            continue
        _rodrigues(axes[i], math.sin(q[i - 1]), 1.0 - math.cos(q[i - 1]), A)
        _mat3(R[par], A, R[i])
        _matvec3(R[par], origin[i], delta[i])
        for a in range(3):
            arm[i, a] = arm[par, a] + delta[i, a]
        _cross(Om[par], u, tmp)
        for a in range(3):
            Om[i, a] = Om[par, a] + u[a]
            sq[i, a] = sq[par, a] + tmp[a]
            U[i, a] = U[par, a] + pq[a]
            Tv[i, a] = Tv[par, a]
        _cross(arm[i], pq, tmp)
        for a in range(3):
            V[i, a] = V[par, a] + tmp[a]
    rho = np.empty((N, 3))
    dcom = np.empty((N, 3))
    e = np.empty((N, 3))
    J = np.empty((N, 3, 3))
    RI = np.empty((3, 3))
    S = np.empty((N, 3))  # first mass moment of the bodies outboard of (and including) body i
    Q = np.empty((N, 3, 3))
    for i in range(N):
        _matvec3(R[i], com[i], dcom[i])
        _matvec3(R[i], mom[i], e[i])
        _mat3(R[i], inertia[i], RI)
        for a in range(3):
            rho[i, a] = arm[i, a] + dcom[i, a]
            S[i, a] = mass[i] * rho[i, a]
            for b in range(3):
                J[i, a, b] = RI[a, 0] * R[i, b, 0] + RI[a, 1] * R[i, b, 1] + RI[a, 2] * R[i, b, 2]
                Q[i, a, b] = S[i, a] * dcom[i, b]
    # Q_k = sum_i path[k,i] m_i rho_i d_ki^T = m_k rho_k dcom_k^T + sum_{j: L(j) = k} S_j delta_j^T
    for i in range(N - 1, 0, -1):
        par = parents[i]
        for a in range(3):
            for b in range(3):
                Q[par, a, b] += S[i, a] * delta[i, b]
            S[par, a] += S[i, a]
    for k in range(CFG_SIZE):
        out[k] = 0.0
    dv = np.empty(3)
    w1 = np.empty(3)
    w2 = np.empty(3)
    Gb = np.empty((3, 3))
    Kk = np.empty((3, 3))
    KO = np.empty(3)
    qk = np.empty(3)
    for i in range(N):
        m = mass[i]
        # dv_q = U x rho + V
        _cross(U[i], rho[i], dv)
        for a in range(3):
            dv[a] += V[i, a]
        # force rows: m dv_q + sigma_q x e + Om x (Om x e)
        _cross(sq[i], e[i], w1)
        _cross(Om[i], e[i], tmp)
        _cross(Om[i], tmp, w2)
        for a in range(3):
            out[a] += m * dv[a] + w1[a] + w2[a]
        # moment rows: rho x m dv_q + J U + Gb sigma_q + Om x K Om - q |Om|^2
        trQ = Q[i, 0, 0] + Q[i, 1, 1] + Q[i, 2, 2]
        for a in range(3):
            for b in range(3):
                Kk[a, b] = J[i, a, b] - Q[i, a, b]
                Gb[a, b] = J[i, a, b] - Q[i, b, a] + (trQ if a == b else 0.0)
        qk[0] = Q[i, 1, 2] - Q[i, 2, 1]
        qk[1] = Q[i, 2, 0] - Q[i, 0, 2]
        qk[2] = Q[i, 0, 1] - Q[i, 1, 0]
        _matvec3(Kk, Om[i], KO)
        om2 = Om[i, 0] * Om[i, 0] + Om[i, 1] * Om[i, 1] + Om[i, 2] * Om[i, 2]
        _cross(rho[i], dv, w1)
        _cross(Om[i], KO, w2)
        for a in range(3):
            out[3 + a] += (
                m * w1[a]
                + J[i, a, 0] * U[i, 0] + J[i, a, 1] * U[i, 1] + J[i, a, 2] * U[i, 2]
                + Gb[a, 0] * sq[i, 0] + Gb[a, 1] * sq[i, 1] + Gb[a, 2] * sq[i, 2]
                + w2[a] - qk[a] * om2
            )
        # linear in W, moment rows: -Gb [Om x] + [Om x] K - [K Om x] - 2 q Om^T
        # ([Om x] has the columns (0, o2, -o1), (-o2, 0, o0), (o1, -o0, 0))
        o0, o1, o2 = Om[i, 0], Om[i, 1], Om[i, 2]
        for a in range(3):
            g0, g1, g2 = Gb[a, 0], Gb[a, 1], Gb[a, 2]
            out[6 + 3 * (3 + a) + 0] -= g1 * o2 - g2 * o1
            out[6 + 3 * (3 + a) + 1] -= -g0 * o2 + g2 * o0
            out[6 + 3 * (3 + a) + 2] -= g0 * o1 - g1 * o0
        # [Om x] K: row a = (Om x K[:, b])_a
        for b in range(3):
            out[6 + 3 * 3 + b] += o1 * Kk[2, b] - o2 * Kk[1, b]
            out[6 + 3 * 4 + b] += o2 * Kk[0, b] - o0 * Kk[2, b]
            out[6 + 3 * 5 + b] += o0 * Kk[1, b] - o1 * Kk[0, b]
        # -[K Om x] - 2 q Om^T
        out[6 + 9 + 1] += KO[2]
        out[6 + 9 + 2] -= KO[1]
        out[6 + 12 + 0] -= KO[2]
        out[6 + 12 + 2] += KO[0]
        out[6 + 15 + 0] += KO[1]
        out[6 + 15 + 1] -= KO[0]
        for a in range(3):
            for b in range(3):
                out[6 + 3 * (3 + a) + b] -= 2.0 * qk[a] * Om[i, b]
        # linear in W, force rows: 2 [(sum_k e_k x Om_k) x]
        _cross(e[i], Om[i], w1)
        out[6 + 1] += -2.0 * w1[2]
        out[6 + 2] += 2.0 * w1[1]
        out[6 + 3] += 2.0 * w1[2]
        out[6 + 5] += -2.0 * w1[0]
        out[6 + 6] += -2.0 * w1[1]
        out[6 + 7] += 2.0 * w1[0]
        for a in range(3):
            out[24 + a] += e[i, a]
            out[36 + a] += qk[a]
            out[39 + a] += m * rho[i, a]
            for b in range(3):
                out[27 + 3 * a + b] += Kk[a, b]
        if slides:
            # linear in W from the sliding hinges' Coriolis terms 2 W x T_i: force rows -2 [(m T) x],
            # moment rows 2 ((m T . rho) I - m T rho^T)
            for a in range(3):
                w1[a] = m * Tv[i, a]
            out[6 + 1] += 2.0 * w1[2]
            out[6 + 2] -= 2.0 * w1[1]
            out[6 + 3] -= 2.0 * w1[2]
            out[6 + 5] += 2.0 * w1[0]
            out[6 + 6] += 2.0 * w1[1]
            out[6 + 7] -= 2.0 * w1[0]
            mtr = w1[0] * rho[i, 0] + w1[1] * rho[i, 1] + w1[2] * rho[i, 2]
            for a in range(3):
                for b in range(3):
                    out[6 + 3 * (3 + a) + b] += 2.0 * ((mtr if a == b else 0.0) - w1[a] * rho[i, b])
    # system inertia about its CoM: sum J_i + tr(Pc) I - Pc, Pc = sum m (rho - c)(rho - c)^T
    for a in range(3):
        out[39 + a] /= total_mass
    Jc = np.zeros((3, 3))
    for i in range(N):
        for a in range(3):
            tmp[a] = rho[i, a] - out[39 + a]
        for a in range(3):
            for b in range(3):
                Jc[a, b] += J[i, a, b] - mass[i] * tmp[a] * tmp[b]
        r2 = mass[i] * (tmp[0] * tmp[0] + tmp[1] * tmp[1] + tmp[2] * tmp[2])
        for a in range(3):
            Jc[a, a] += r2
    chol = cholesky3(Jc[0, 0], Jc[0, 1], Jc[0, 2], Jc[1, 1], Jc[1, 2], Jc[2, 2])
    for a in range(6):
        out[42 + a] = chol[a]


@njit(error_model="numpy")
def base_acceleration(cfg, R0, w0, total_mass, gravity, has_gravity, out):
    """[v0', w0'] (world, into ``out[:6]``) from a packed configuration: the base rows' polynomial in
    W = A^0^T w0 (base coordinates), then the block solve of Z_bb (as in
    :func:`adapters.rw.dynamics.mixed_dynamics`)."""
    r00, r01, r02 = R0[0, 0], R0[0, 1], R0[0, 2]
    r10, r11, r12 = R0[1, 0], R0[1, 1], R0[1, 2]
    r20, r21, r22 = R0[2, 0], R0[2, 1], R0[2, 2]
    wx, wy, wz = w0[0], w0[1], w0[2]
    W0 = r00 * wx + r10 * wy + r20 * wz
    W1 = r01 * wx + r11 * wy + r21 * wz
    W2 = r02 * wx + r12 * wy + r22 * wz
    F0 = cfg[0] + cfg[6] * W0 + cfg[7] * W1 + cfg[8] * W2
    F1 = cfg[1] + cfg[9] * W0 + cfg[10] * W1 + cfg[11] * W2
    F2 = cfg[2] + cfg[12] * W0 + cfg[13] * W1 + cfg[14] * W2
    N0 = cfg[3] + cfg[15] * W0 + cfg[16] * W1 + cfg[17] * W2
    N1 = cfg[4] + cfg[18] * W0 + cfg[19] * W1 + cfg[20] * W2
    N2 = cfg[5] + cfg[21] * W0 + cfg[22] * W1 + cfg[23] * W2
    E0, E1, E2 = cfg[24], cfg[25], cfg[26]
    # W x (W x E) = W (W.E) - E |W|^2
    ww = W0 * W0 + W1 * W1 + W2 * W2
    we = W0 * E0 + W1 * E1 + W2 * E2
    F0 += W0 * we - E0 * ww
    F1 += W1 * we - E1 * ww
    F2 += W2 * we - E2 * ww
    # W x K W - q_c |W|^2
    a0 = cfg[27] * W0 + cfg[28] * W1 + cfg[29] * W2
    a1 = cfg[30] * W0 + cfg[31] * W1 + cfg[32] * W2
    a2 = cfg[33] * W0 + cfg[34] * W1 + cfg[35] * W2
    N0 += W1 * a2 - W2 * a1 - cfg[36] * ww
    N1 += W2 * a0 - W0 * a2 - cfg[37] * ww
    N2 += W0 * a1 - W1 * a0 - cfg[38] * ww
    if has_gravity:
        # -M g and -(M cm) x g in base coordinates (E = sum_k e_k = M cm)
        gx, gy, gz = gravity[0], gravity[1], gravity[2]
        gb0 = r00 * gx + r10 * gy + r20 * gz
        gb1 = r01 * gx + r11 * gy + r21 * gz
        gb2 = r02 * gx + r12 * gy + r22 * gz
        F0 -= total_mass * gb0
        F1 -= total_mass * gb1
        F2 -= total_mass * gb2
        N0 -= E1 * gb2 - E2 * gb1
        N1 -= E2 * gb0 - E0 * gb2
        N2 -= E0 * gb1 - E1 * gb0
    # (J_H1 + M [c x]^2) w0' = c x F - N (the inertia about the CoM), v0' = c x w0' - F / M
    c0, c1, c2 = cfg[39], cfg[40], cfg[41]
    aw0, aw1, aw2 = chol_solve3(cfg[42], cfg[43], cfg[44], cfg[45], cfg[46], cfg[47],
                                c1 * F2 - c2 * F1 - N0, c2 * F0 - c0 * F2 - N1, c0 * F1 - c1 * F0 - N2)
    av0 = c1 * aw2 - c2 * aw1 - F0 / total_mass
    av1 = c2 * aw0 - c0 * aw2 - F1 / total_mass
    av2 = c0 * aw1 - c1 * aw0 - F2 / total_mass
    out[0] = r00 * av0 + r01 * av1 + r02 * av2
    out[1] = r10 * av0 + r11 * av1 + r12 * av2
    out[2] = r20 * av0 + r21 * av1 + r22 * av2
    out[3] = r00 * aw0 + r01 * aw1 + r02 * aw2
    out[4] = r10 * aw0 + r11 * aw1 + r12 * aw2
    out[5] = r20 * aw0 + r21 * aw1 + r22 * aw2


@njit(error_model="numpy")
def _quat_rotation(y, R0):
    """Rotation matrix of the packed state's quaternion y[3:7] (w, x, y, z; normalised here), as
    :func:`adapters.rw.integrator.quat_to_rotation`."""
    qw, qx, qy, qz = y[3], y[4], y[5], y[6]
    s = 1.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
    R0[0, 0] = 1 - 2 * s * (qy * qy + qz * qz)
    R0[0, 1] = 2 * s * (qx * qy - qw * qz)
    R0[0, 2] = 2 * s * (qx * qz + qw * qy)
    R0[1, 0] = 2 * s * (qx * qy + qw * qz)
    R0[1, 1] = 1 - 2 * s * (qx * qx + qz * qz)
    R0[1, 2] = 2 * s * (qy * qz - qw * qx)
    R0[2, 0] = 2 * s * (qx * qz - qw * qy)
    R0[2, 1] = 2 * s * (qy * qz + qw * qx)
    R0[2, 2] = 1 - 2 * s * (qx * qx + qy * qy)


@njit(error_model="numpy")
def _rates(y, cfg, total_mass, gravity, has_gravity, out):
    """dy/dt of the packed base state [r0, quat (w,x,y,z), v0, w0] (world) for one configuration."""
    qw, qx, qy, qz = y[3], y[4], y[5], y[6]
    R0 = np.empty((3, 3))
    _quat_rotation(y, R0)
    wx, wy, wz = y[10], y[11], y[12]
    base_acceleration(cfg, R0, y[10:13], total_mass, gravity, has_gravity, out[7:13])
    out[0] = y[7]
    out[1] = y[8]
    out[2] = y[9]
    out[3] = 0.5 * (-wx * qx - wy * qy - wz * qz)
    out[4] = 0.5 * (wx * qw + wy * qz - wz * qy)
    out[5] = 0.5 * (wy * qw + wz * qx - wx * qz)
    out[6] = 0.5 * (wz * qw + wx * qy - wy * qx)


@njit(error_model="numpy")
def rates(y, cfg, total_mass, gravity, has_gravity):
    out = np.empty(13)
    _rates(y, cfg, total_mass, gravity, has_gravity, out)
    return out


@njit(error_model="numpy")
def rk4_step(y, h, cfg0, cfgm, cfg1, total_mass, gravity, has_gravity):
    """Classical RK4 of the packed base state over one step (configurations at t0, the midpoint, t1);
    the quaternion is renormalised at the end."""
    k1 = np.empty(13)
    k2 = np.empty(13)
    k3 = np.empty(13)
    k4 = np.empty(13)
    ys = np.empty(13)
    _rates(y, cfg0, total_mass, gravity, has_gravity, k1)
    for a in range(13):
        ys[a] = y[a] + 0.5 * h * k1[a]
    _rates(ys, cfgm, total_mass, gravity, has_gravity, k2)
    for a in range(13):
        ys[a] = y[a] + 0.5 * h * k2[a]
    _rates(ys, cfgm, total_mass, gravity, has_gravity, k3)
    for a in range(13):
        ys[a] = y[a] + h * k3[a]
    _rates(ys, cfg1, total_mass, gravity, has_gravity, k4)
    out = np.empty(13)
    for a in range(13):
        out[a] = y[a] + (h / 6.0) * (k1[a] + 2.0 * k2[a] + 2.0 * k3[a] + k4[a])
    n = math.sqrt(out[3] * out[3] + out[4] * out[4] + out[5] * out[5] + out[6] * out[6])
    for a in range(3, 7):
        out[a] /= n
    return out


# --------------------------------------------------------------------------------------------------
# Whole advances between two samples, and the per-sample quantities (body states, torques)


@njit(error_model="numpy", depends=(compiled_motion,))
def advance(y, t0, ends, q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr, breakpoints,
            parents, axes, origin, com, inertia, mass, moments, prismatic, subtree_mass, total_mass, gravity,
            has_gravity, cache, key, joints):
    """RK4 steps [t0, ends[0]], [ends[0], ends[1]], ... of the packed base state ``y`` (updated in
    place), the motion (arrays of :class:`adapters.compiled_motion.MotionArrays`) evaluated at every
    stage time on the piece of the step's midpoint, exactly as :class:`adapters.rw.integrator.Stepper`
    does: a step's t0 configuration is the previous step's t1 one (``cache``, with ``key`` = [t,
    piece index among ``breakpoints``]; piece -1: none) unless a breakpoint separates their pieces.
    ``joints`` (3, n) receives q, q', q'' at the end of the last step done.  Returns the number of
    steps done: fewer than ``len(ends)`` when a step gives a non-finite state (``y`` and ``joints``
    then hold the last finite step's)."""
    n = q0.shape[0]
    c0 = np.empty(CFG_SIZE)
    cm = np.empty(CFG_SIZE)
    jt = np.empty((3, n))
    nb = breakpoints.shape[0]
    for s in range(ends.shape[0]):
        t1 = ends[s]
        h = t1 - t0
        pt = 0.5 * (t0 + t1)
        piece = compiled_motion.bisect_right(breakpoints, pt, 0, nb)
        if key[1] == piece and key[0] == t0:
            for a in range(CFG_SIZE):
                c0[a] = cache[a]
        else:
            compiled_motion.evaluate_into(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr,
                                          t0, pt, jt)
            configuration(parents, axes, origin, com, inertia, mass, moments, prismatic, subtree_mass, total_mass,
                          jt[0], jt[1], jt[2], c0)
        compiled_motion.evaluate_into(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr,
                                      t0 + 0.5 * h, pt, jt)
        configuration(parents, axes, origin, com, inertia, mass, moments, prismatic, subtree_mass, total_mass,
                      jt[0], jt[1], jt[2], cm)
        compiled_motion.evaluate_into(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr,
                                      t1, pt, jt)
        configuration(parents, axes, origin, com, inertia, mass, moments, prismatic, subtree_mass, total_mass,
                      jt[0], jt[1], jt[2], cache)
        key[0] = t1
        key[1] = piece
        y1 = rk4_step(y, h, c0, cm, cache, total_mass, gravity, has_gravity)
        for a in range(13):
            if not math.isfinite(y1[a]):
                return s
        for a in range(13):
            y[a] = y1[a]
        for a in range(3):
            for j in range(n):
                joints[a, j] = jt[a, j]
        t0 = t1
    return ends.shape[0]


@njit(error_model="numpy")
def forward_kinematics(parents, axes, origin, com, prismatic, R0, v0, w0, q, qd, R, arm, rho, p, omega, vel):
    """World-frame kinematics of the formulation by recursion along the labelling, into the (N, ...)
    arrays: orientations ``R`` (eq. 1), hinge points ``arm`` and CoMs ``rho`` from H1 (eq. 14),
    hinge axes ``p`` (p[0] = 0), angular velocities ``omega`` (eq. 4) and CoM velocities ``vel``
    (eq. 16 with the sliding hinges' relative velocities; v0: velocity of H1)."""
    N = parents.shape[0]
    A = np.empty((3, 3))
    o = np.empty(3)
    vh = np.empty((N, 3))  # hinge point velocities
    tmp = np.empty(3)
    for a in range(3):
        arm[0, a] = 0.0
        p[0, a] = 0.0
        omega[0, a] = w0[a]
        vh[0, a] = v0[a]
        for b in range(3):
            R[0, a, b] = R0[a, b]
    for i in range(1, N):
        par = parents[i]
        slide = prismatic[i]
        _matvec3(R[par], axes[i], p[i])
        if slide:  # a sliding hinge keeps the orientation (A^{L(i) i} = I)
            for a in range(3):
                for b in range(3):
                    R[i, a, b] = R[par, a, b]
        else:
            _rodrigues(axes[i], math.sin(q[i - 1]), 1.0 - math.cos(q[i - 1]), A)
            _mat3(R[par], A, R[i])
        for a in range(3):
            o[a] = origin[i, a] + (axes[i, a] * q[i - 1] if slide else 0.0)
        _matvec3(R[par], o, tmp)  # from hinge L(i) to hinge i
        for a in range(3):
            arm[i, a] = arm[par, a] + tmp[a]
        _cross(omega[par], tmp, o)
        for a in range(3):
            vh[i, a] = vh[par, a] + o[a] + (p[i, a] * qd[i - 1] if slide else 0.0)
            omega[i, a] = omega[par, a] + (0.0 if slide else p[i, a] * qd[i - 1])
    for i in range(N):
        _matvec3(R[i], com[i], tmp)
        _cross(omega[i], tmp, o)
        for a in range(3):
            rho[i, a] = arm[i, a] + tmp[a]
            vel[i, a] = vh[i, a] + o[a]


@njit(error_model="numpy")
def mixed_dynamics(parents, axes, origin, com, inertia, mass, prismatic, total_mass, R0, w0, q, qd, qdd, gravity,
                   has_gravity, acc, tau):
    """The mixed problem of eq. (28) at one state (base rotation R0 and angular velocity w0, world;
    joints prescribed): base accelerations [v0', w0'] into ``acc`` (6,) and joint torques into
    ``tau`` (n,), as :func:`adapters.rw.dynamics.mixed_dynamics` (residual wrenches of the bodies
    about H1 with zero base acceleration, the base block solved about the system CoM, the base
    acceleration's share added and the wrenches projected on each hinge's unit twist), with the
    path sums taken by recursion along the labelling."""
    N = parents.shape[0]
    R = np.empty((N, 3, 3))
    arm = np.empty((N, 3))
    rho = np.empty((N, 3))
    p = np.empty((N, 3))
    omega = np.empty((N, 3))
    vel = np.empty((N, 3))
    forward_kinematics(parents, axes, origin, com, prismatic, R0, np.zeros(3), w0, q, qd, R, arm, rho, p, omega, vel)
    # accelerations with v0' = w0' = 0: angular dw (U + sigma) and hinge points ah (eq. 23-24 with the
    # q'' terms and, for sliding hinges, the relative and Coriolis accelerations)
    dw = np.zeros((N, 3))
    ah = np.zeros((N, 3))
    W = np.empty((N, 6))  # residual wrench about H1 [moment; force], then summed over the subtrees
    t1 = np.empty(3)
    t2 = np.empty(3)
    t3 = np.empty(3)
    for i in range(1, N):
        par = parents[i]
        for a in range(3):
            t1[a] = arm[i, a] - arm[par, a]
        _cross(dw[par], t1, t2)
        _cross(omega[par], t1, t3)
        _cross(omega[par], t3, t1)
        for a in range(3):
            ah[i, a] = ah[par, a] + t2[a] + t1[a]
            t3[a] = p[i, a] * qd[i - 1]
        _cross(omega[par], t3, t2)
        if prismatic[i]:
            for a in range(3):
                dw[i, a] = dw[par, a]
                ah[i, a] += p[i, a] * qdd[i - 1] + 2.0 * t2[a]
        else:
            for a in range(3):
                dw[i, a] = dw[par, a] + p[i, a] * qdd[i - 1] + t2[a]
    J = np.empty((N, 3, 3))
    RI = np.empty((3, 3))
    Fb = np.zeros(3)
    Nb = np.zeros(3)
    cm = np.zeros(3)
    for i in range(N):
        m = mass[i]
        # CoM acceleration ah + dw x dc + omega x (omega x dc), dc = rho - arm
        for a in range(3):
            t1[a] = rho[i, a] - arm[i, a]
        _cross(dw[i], t1, t2)
        _cross(omega[i], t1, t3)
        _cross(omega[i], t3, t1)
        for a in range(3):
            W[i, 3 + a] = m * (ah[i, a] + t2[a] + t1[a] - (gravity[a] if has_gravity else 0.0))
        _mat3(R[i], inertia[i], RI)
        for a in range(3):
            for b in range(3):
                J[i, a, b] = RI[a, 0] * R[i, b, 0] + RI[a, 1] * R[i, b, 1] + RI[a, 2] * R[i, b, 2]
        # moment about H1: rho x f + J dw + omega x J omega
        _cross(rho[i], W[i, 3:], t1)
        _matvec3(J[i], dw[i], t2)
        _matvec3(J[i], omega[i], t3)
        for a in range(3):
            W[i, a] = t1[a] + t2[a]
        _cross(omega[i], t3, t1)
        for a in range(3):
            W[i, a] += t1[a]
            Nb[a] += W[i, a]
            Fb[a] += W[i, 3 + a]
            cm[a] += m * rho[i, a]
    # the base rows: (J about the system CoM) w0' = c x F - N, v0' = c x w0' - F / M
    for a in range(3):
        cm[a] /= total_mass
    Jc = np.zeros((3, 3))
    for i in range(N):
        for a in range(3):
            t1[a] = rho[i, a] - cm[a]
        r2 = mass[i] * (t1[0] * t1[0] + t1[1] * t1[1] + t1[2] * t1[2])
        for a in range(3):
            for b in range(3):
                Jc[a, b] += J[i, a, b] - mass[i] * t1[a] * t1[b]
            Jc[a, a] += r2
    l00, l10, l20, l11, l21, l22 = cholesky3(Jc[0, 0], Jc[0, 1], Jc[0, 2], Jc[1, 1], Jc[1, 2], Jc[2, 2])
    _cross(cm, Fb, t1)
    aw0, aw1, aw2 = chol_solve3(l00, l10, l20, l11, l21, l22, t1[0] - Nb[0], t1[1] - Nb[1], t1[2] - Nb[2])
    aw = np.empty(3)
    aw[0], aw[1], aw[2] = aw0, aw1, aw2
    _cross(cm, aw, t1)
    for a in range(3):
        acc[a] = t1[a] - Fb[a] / total_mass
        acc[3 + a] = aw[a]
    # the base acceleration's share: f_i += m_i (v0' + w0' x rho_i), n_i += rho_i x that + J_i w0'
    for i in range(N):
        _cross(aw, rho[i], t1)
        for a in range(3):
            t1[a] = mass[i] * (acc[a] + t1[a])
            W[i, 3 + a] += t1[a]
        _cross(rho[i], t1, t2)
        _matvec3(J[i], aw, t3)
        for a in range(3):
            W[i, a] += t2[a] + t3[a]
    # subtree sums (highest body number first) projected on each hinge's unit twist about H1:
    # [p, arm x p] for a turning hinge, [0, p] for a sliding one
    for i in range(N - 1, 0, -1):
        par = parents[i]
        _cross(arm[i], p[i], t1)
        if prismatic[i]:
            tau[i - 1] = p[i, 0] * W[i, 3] + p[i, 1] * W[i, 4] + p[i, 2] * W[i, 5]
        else:
            tau[i - 1] = (p[i, 0] * W[i, 0] + p[i, 1] * W[i, 1] + p[i, 2] * W[i, 2]
                          + t1[0] * W[i, 3] + t1[1] * W[i, 4] + t1[2] * W[i, 5])
        for a in range(6):
            W[par, a] += W[i, a]
