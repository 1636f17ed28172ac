"""R-W kinematics and dynamics (paper, Sections 3.2-3.4), vectorised over the bodies with the path mask.

Generalised speeds ``nu = [v0, w0, qd]``: ``v0`` world velocity of hinge H1 (the base frame origin =
base CoM), ``w0`` world angular velocity of the base, ``qd`` joint rates.  Every quantity is in world
coordinates.  With ``path = -T`` (``path[k, i] = 1`` when hinge k is on body i's path):

* angular velocities, eq. (4): ``omega = path^T omega_r`` with ``omega_r0 = w0``, ``omega_rk = p_k qd_k``;
* angular accelerations, eq. (10): ``omega' = beta nu' + sigma``, ``sigma = path^T zeta``,
  ``zeta_k = omega_L(k) x omega_rk`` (``eta = 0``: a revolute axis is fixed in its inboard body);
* CoM positions, eq. (14): ``r_i = r_0 + sum_k path[k, i] d_ki``; velocities, eq. (16-19):
  ``r'_i = alpha_i nu`` with ``alpha_ij = p_j x D_ji``, ``D = path d`` (``D_ji`` = from hinge j to C_i);
* CoM accelerations, eq. (23-24): ``r''_i = alpha_i nu' + w_i``,
  ``w_i = sum_k [omega_k x (omega_k x d_ki) + sigma_k x d_ki]``;
* eq. (28): ``Z nu' = z + [0; tau]`` with ``Z = alpha^T m alpha + beta^T J beta``,
  ``z = alpha^T (F - m w) + beta^T (M - J sigma - eps)``, ``eps_i = omega_i x J_i omega_i``,
  ``F_i = m_i g`` (gravity), ``M_i = 0``.

The base block of eq. (28) (6 rows of the unactuated virtual hinge H1) and the module rows are used
for the mixed problem: joints prescribed (q, q', q''), base accelerations and joint torques unknown.
:func:`mixed_dynamics` solves it without forming ``Z``: it applies ``Z nu' - z`` as a sum of the bodies'
residual forces ``f_i = m_i (r''_i - g)`` and torques ``n_i = J_i omega'_i + eps_i`` projected on the
hinges (``(Z nu' - z)_j = p_j . sum_i path[j, i] ((r_i - a_j) x f_i + n_i)``), with the base block
``Z_bb`` (the system's 6x6 inertia about H1) formed in closed form.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adapters.rw.matrices import RWModel, rotate_blocks, world_path_vectors
from harness.conventions import skew


_LEVI = np.zeros((3, 3, 3))
_LEVI[0, 1, 2] = _LEVI[1, 2, 0] = _LEVI[2, 0, 1] = 1.0
_LEVI[0, 2, 1] = _LEVI[2, 1, 0] = _LEVI[1, 0, 2] = -1.0
_CROSS = np.ascontiguousarray(_LEVI.reshape(3, 9).T)  # (a b^T).ravel() @ _CROSS = a x b
_SKEW = np.ascontiguousarray(np.einsum("abc->bac", _LEVI).reshape(3, 9))  # v @ _SKEW = skew(v).ravel()
_I9 = np.eye(3).reshape(9)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of broadcastable (..., 3) arrays as one outer product and one matrix product
    (every output is the textbook a_i b_j - a_j b_i plus exact zeros; far fewer numpy calls)."""
    outer = a[..., :, None] * b[..., None, :]
    return outer.reshape(outer.shape[:-2] + (9,)) @ _CROSS


def skew_rows(v: np.ndarray) -> np.ndarray:
    """skew() of every row of an (N, 3) array -> (N, 3, 3)."""
    return (v @ _SKEW).reshape(-1, 3, 3)


def joint_rotations(model: RWModel, q: np.ndarray) -> np.ndarray:
    """A^{L(i) i} (n, 3, 3): Rodrigues' formula for every hinge at once (the paper's A_i^h)."""
    coef = np.stack([np.sin(q), 1.0 - np.cos(q)], axis=1)[:, None, :]
    return (np.matmul(coef, model.rodrigues_basis)[:, 0, :] + _I9).reshape(-1, 3, 3)


def orientations(model: RWModel, R0: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Eq. (1): A^i = A^{L(i)} A^{L(i) i}; one 3x3 product per body along the (regular) labelling."""
    A = list(joint_rotations(model, q))
    R = [np.asarray(R0, dtype=float)]
    par = model.parents
    for i in range(1, model.n_bodies):
        R.append(R[par[i]] @ A[i - 1])
    return np.array(R)


@dataclass
class RWKinematics:
    """Per-state quantities of the formulation (world frame)."""

    R: np.ndarray  # (N,3,3) direction cosine matrices A^i
    r0: np.ndarray  # (3,) hinge H1 position (base frame origin)
    r: np.ndarray  # (N,3) CoM positions
    a: np.ndarray  # (N,3) hinge positions (a[0] = r0)
    p: np.ndarray  # (N,3) hinge axes (p[0] = 0: H1 is the 6-DoF virtual hinge)
    omega: np.ndarray  # (N,3) angular velocities
    omega_r: np.ndarray  # (N,3) relative angular velocities (omega_r[0] = w0)
    sigma: np.ndarray  # (N,3) velocity-product angular accelerations (eq. 10)
    w: np.ndarray  # (N,3) velocity-product CoM accelerations (eq. 24, without r0'')
    J: np.ndarray  # (N,3,3) inertia tensors about the CoMs
    eps: np.ndarray  # (N,3) omega x J omega
    v0: np.ndarray
    w0: np.ndarray
    qd: np.ndarray


def kinematics(model: RWModel, r0, R0, v0, w0, q, qd) -> RWKinematics:
    r0 = np.asarray(r0, dtype=float)
    v0 = np.asarray(v0, dtype=float)
    w0 = np.asarray(w0, dtype=float)
    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    N = model.n_bodies
    path = model.path
    R = orientations(model, R0, q)
    # eq. (14) and the hinge points a_i = r_i + A^i c_ii
    r = r0 + rotate_blocks(model, R)
    a = r + np.matmul(R, model.c_own[:, :, None])[:, :, 0]
    # hinge axes in world coordinates, p_j = A^{L(j)} p'_j (p_0 = 0)
    p = np.matmul(R[model.parent_idx], model.axes[:, :, None])[:, :, 0]
    p[0] = 0.0
    # eq. (4): omega = -T^T omega_r
    omega_r = p * model.pad(qd)[:, None]
    omega_r[0] = w0
    omega = path.T @ omega_r
    # eq. (10): sigma = -T^T zeta, zeta_k = omega_L(k) x omega_rk (zeta_0 = 0: H1 hangs on inertial space)
    zeta = cross(omega[model.parent_idx], omega_r)
    zeta[0] = 0.0
    sigma = path.T @ zeta
    # eq. (24): w_i = sum_k [omega_k x (omega_k x d_ki) + sigma_k x d_ki] = sum_k W_k A^k d'_ki
    W = skew_rows(sigma) + omega[:, :, None] * omega[:, None, :] - (omega * omega).sum(axis=1)[:, None, None] * np.eye(3)
    w = rotate_blocks(model, W @ R)
    J = R @ model.inertia @ R.transpose(0, 2, 1)
    eps = cross(omega, np.matmul(J, omega[:, :, None])[:, :, 0])
    return RWKinematics(R, r0, r, a, p, omega, omega_r, sigma, w, J, eps, v0, w0, qd)


def com_velocities(model: RWModel, kin: RWKinematics) -> np.ndarray:
    """Eq. (16): r'_i = r'_0 + sum_k path[k, i] omega_k x d_ki."""
    return kin.v0 + rotate_blocks(model, skew_rows(kin.omega) @ kin.R)


# --------------------------------------------------------------------------------------------------
# The full equations (28): Jacobians alpha, beta and Z, z (paper formulas; used by tests and as a
# reference for the efficient mixed-dynamics solver).


def jacobians(model: RWModel, kin: RWKinematics) -> tuple[np.ndarray, np.ndarray]:
    """alpha (N,3,nv) and beta (N,3,nv): r'_i = alpha_i nu, omega_i = beta_i nu."""
    N, nv = model.n_bodies, model.nv
    path = model.path
    d = world_path_vectors(model, kin.R)  # (N,N,3)
    D = np.einsum("jk,kia->jia", path, d)  # D[j, i]: from hinge j to C_i (zero off the path)
    alpha = np.zeros((N, 3, nv))
    beta = np.zeros((N, 3, nv))
    # virtual hinge H1: translation (H^Omega-like block I for v0) and rotation (I for w0)
    alpha[:, :, 0:3] = path[0][:, None, None] * np.eye(3)
    alpha[:, :, 3:6] = -skew(D[0]) * path[0][:, None, None]
    beta[:, :, 3:6] = path[0][:, None, None] * np.eye(3)
    # module hinges: alpha_ij = p_j x D_ji, beta_ij = path[j, i] p_j
    alpha[:, :, 6:] = cross(kin.p[1:, None, :], D[1:]).transpose(1, 2, 0)
    beta[:, :, 6:] = (path[1:, :, None] * kin.p[1:, None, :]).transpose(1, 2, 0)
    return alpha, beta


def equations_of_motion(model: RWModel, kin: RWKinematics, gravity=None) -> tuple[np.ndarray, np.ndarray]:
    """Z (nv,nv) and z (nv,) of eq. (28): Z nu' = z + [0; tau]."""
    g = np.zeros(3) if gravity is None else np.asarray(gravity, dtype=float)
    alpha, beta = jacobians(model, kin)
    m = model.mass
    Z = np.einsum("iak,i,ial->kl", alpha, m, alpha) + np.einsum("iak,iab,ibl->kl", beta, kin.J, beta)
    F = m[:, None] * g[None, :]
    Mo = np.zeros_like(F)
    Jsigma = np.einsum("iab,ib->ia", kin.J, kin.sigma)
    z = np.einsum("iak,ia->k", alpha, F - m[:, None] * kin.w) + np.einsum("iak,ia->k", beta, Mo - Jsigma - kin.eps)
    return Z, z


def mixed_from_full(Z: np.ndarray, z: np.ndarray, qdd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Partitioned eq. (28): base accelerations from the 6 unactuated rows, torques from the others."""
    Zbb, Zbq = Z[:6, :6], Z[:6, 6:]
    Zqb, Zqq = Z[6:, :6], Z[6:, 6:]
    acc_base = np.linalg.solve(Zbb, z[:6] - Zbq @ qdd)
    tau = Zqb @ acc_base + Zqq @ qdd - z[6:]
    return acc_base, tau


def forward_from_full(Z: np.ndarray, z: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """nu' from eq. (28) for given joint torques (free base)."""
    return np.linalg.solve(Z, z + np.concatenate([np.zeros(6), tau]))


# --------------------------------------------------------------------------------------------------
# Efficient mixed dynamics (no full Z)


def base_inertia(model: RWModel, kin: RWKinematics) -> np.ndarray:
    """Z_bb = alpha_b^T m alpha_b + beta_b^T J beta_b with alpha_ib = [I, -[rho_i x]], beta_ib = [0, I]
    (rho_i = r_i - r_0): the whole system's 6x6 inertia about hinge H1."""
    m = model.mass
    rho = kin.r - kin.r0
    M = m.sum()
    Sm = skew(m @ rho)
    P = (m[:, None] * rho).T @ rho  # sum m rho rho^T
    Zbb = np.empty((6, 6))
    Zbb[:3, :3] = M * np.eye(3)
    Zbb[:3, 3:] = -Sm
    Zbb[3:, :3] = Sm
    Zbb[3:, 3:] = kin.J.sum(axis=0) + np.trace(P) * np.eye(3) - P  # sum J_i - m_i [rho_i x]^2
    return Zbb


def mixed_dynamics(model: RWModel, kin: RWKinematics, qdd, gravity=None, torques: bool = True):
    """Prescribed joint accelerations -> (base accelerations [v0', w0'] (6,), joint torques (n,) or None).

    Equivalent to :func:`mixed_from_full` on eq. (28), without forming Z: the residual of a row of
    eq. (28) for given accelerations nu' is ``sum_i alpha_ij . f_i + beta_ij . n_i`` with
    ``f_i = m_i r''_i - F_i`` and ``n_i = J_i omega'_i + eps_i - M_i``.
    """
    qdd = np.asarray(qdd, dtype=float)
    path = model.path
    m = model.mass[:, None]
    rho = kin.r - kin.r0  # from H1 to the CoMs
    arm = kin.a - kin.r0  # from H1 to the hinges
    u = kin.p * model.pad(qdd)[:, None]  # p_k qdd_k (u_0 = 0)
    # zero base acceleration: omega'_i = sum_k path[k,i] u_k + sigma_i,
    # r''_i = sum_k path[k,i] u_k x (r_i - a_k) + w_i
    U = path.T @ u
    V = path.T @ cross(u, arm)
    dw = U + kin.sigma
    dv = cross(U, rho) - V + kin.w
    f = m * dv
    if gravity is not None:
        f = f - m * np.asarray(gravity, dtype=float)
    n = np.matmul(kin.J, dw[:, :, None])[:, :, 0] + kin.eps
    mu = cross(rho, f) + n  # moments about H1
    # the 6 unactuated rows (virtual hinge H1): total force and moment about H1 vanish.
    # Z_bb = [[M I, -M [c x]], [M [c x], J_H1]] (c: system CoM from H1) is solved by blocks:
    # v0' = -F/M + c x w0',  (J_H1 + M [c x]^2) w0' = -N + c x F, J_H1 + M [c x]^2 = J about the CoM.
    Fb = f.sum(axis=0)
    Nb = mu.sum(axis=0)
    Mtot = model.total_mass
    cm = model.mass @ rho / Mtot
    P = (m * rho).T @ rho
    Jh = kin.J.sum(axis=0) + np.trace(P) * np.eye(3) - P
    Jc = Jh - Mtot * (np.dot(cm, cm) * np.eye(3) - np.outer(cm, cm))
    aw = np.linalg.solve(Jc, np.cross(cm, Fb) - Nb)
    av = np.cross(cm, aw) - Fb / Mtot
    acc_base = np.concatenate([av, aw])
    if not torques:
        return acc_base, None
    # add the base acceleration's share and project the residuals on the module hinges
    dv_b = av + cross(np.broadcast_to(aw, rho.shape), rho)
    f = f + m * dv_b
    mu = mu + cross(rho, m * dv_b) + kin.J @ aw
    Fj = path[1:] @ f  # sum over the bodies outboard of hinge j
    Mj = path[1:] @ mu
    tau = np.einsum("ja,ja->j", kin.p[1:], Mj - cross(arm[1:], Fj))
    return acc_base, tau
