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

Sliding hinges (prismatic joints, :mod:`adapters.rw.matrices`): a sliding hinge j has
``omega_rj = 0`` (it adds nothing to omega, sigma or beta) and moves the path vectors through it by
``p_j q_j``, so every body i outboard of it gets the relative velocity ``p_j qd_j`` and, differentiating
in the inboard body's rotating frame, the accelerations ``p_j qdd_j + 2 omega_L(j) x p_j qd_j``
(relative and Coriolis).  Its partial velocities are ``alpha_ij = path[j, i] p_j``, ``beta_ij = 0``,
its unit twist about H1 ``[0, p_j]`` (the torque of its row is the force along ``p_j``), and the
Coriolis terms join ``w`` (eq. 24).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adapters.rw import kernel
from adapters.rw.matrices import ConfigurationVectors, RWModel, configuration_vectors, rotate_blocks, world_path_vectors
from harness.model.conventions import skew


_LEVI = np.zeros((3, 3, 3))
_LEVI[0, 1, 2] = _LEVI[1, 2, 0] = _LEVI[2, 0, 1] = 1.0
_LEVI[0, 2, 1] = _LEVI[2, 1, 0] = _LEVI[1, 0, 2] = -1.0
_CROSS = np.ascontiguousarray(_LEVI.reshape(3, 9).T)  # (a b^T).ravel() @ _CROSS = a x b
_SKEW = np.ascontiguousarray(np.einsum("abc->bac", _LEVI).reshape(3, 9))  # v @ _SKEW = skew(v).ravel()
_I9 = np.eye(3).reshape(9)
_I3 = np.eye(3)


def cross3(a, b) -> np.ndarray:
    """Cross product of two 3-vectors (np.cross costs tens of microseconds on single vectors)."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def solve_spd3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve A x = b for a symmetric positive definite 3x3 A by its Cholesky factor (the kernel's
    scalar routines; np.linalg.solve costs ~20 us on a 3x3; Cholesky is backward stable for SPD
    matrices).  A matrix that is not positive definite raises ValueError (math domain error)."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = A.tolist()
    factor = kernel.cholesky3(a00, a01, a02, a11, a12, a22)
    if not (factor[0] > 0.0 and factor[3] > 0.0 and factor[5] > 0.0):  # the compiled factor gives NaN pivots
        raise ValueError("math domain error: the 3x3 matrix is not positive definite")
    return np.array(kernel.chol_solve3(*factor, *b.tolist()))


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
    coef = np.empty((2, len(q)))
    np.sin(q, out=coef[0])
    np.cos(q, out=coef[1])
    np.subtract(1.0, coef[1], out=coef[1])
    return (np.matmul(coef.T[:, None, :], model.rodrigues_basis)[:, 0, :] + _I9).reshape(-1, 3, 3)


def orientations(model: RWModel, R0: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Eq. (1): A^i = A^{L(i)} A^{L(i) i}, the products along every path composed by pointer jumping
    (``model.jump_rounds``: ceil(log2(depth)) batched 3x3 products instead of one per body)."""
    R = np.empty((model.n_bodies, 3, 3))
    R[0] = R0
    R[1:] = joint_rotations(model, q)
    for idx, anc in model.jump_rounds:
        R[idx] = R[anc] @ R[idx]
    return R


@dataclass
class RWKinematics:
    """Per-state quantities of the formulation (world frame)."""

    R: np.ndarray  # (N,3,3) direction cosine matrices A^i
    r0: np.ndarray  # (3,) hinge H1 position (base frame origin)
    r: np.ndarray  # (N,3) CoM positions
    a: np.ndarray  # (N,3) hinge positions (a[0] = r0)
    rho: np.ndarray  # (N,3) r - r0
    arm: np.ndarray  # (N,3) a - r0
    p: np.ndarray  # (N,3) hinge axes (p[0] = 0: H1 is the 6-DoF virtual hinge)
    screw: np.ndarray  # (N,6) [p_k, (a_k - r0) x p_k]: hinge k's unit twist about H1
    omega: np.ndarray  # (N,3) angular velocities
    omega_r: np.ndarray  # (N,3) relative angular velocities (omega_r[0] = w0)
    sigma: np.ndarray  # (N,3) velocity-product angular accelerations (eq. 10)
    w: np.ndarray  # (N,3) velocity-product CoM accelerations (eq. 24, without r0'')
    J: np.ndarray  # (N,3,3) inertia tensors about the CoMs
    eps: np.ndarray  # (N,3) omega x J omega
    v0: np.ndarray
    w0: np.ndarray
    qd: np.ndarray
    omega_skew: np.ndarray  # (N,3,3) [omega_i x]
    vectors: ConfigurationVectors  # hinge and path vectors of this configuration
    slide_velocity: np.ndarray | None  # (N,3) sum_j path[j, i] p_j qd_j over sliding hinges (None: none slides)


def _slides(model: RWModel, x: np.ndarray) -> np.ndarray:
    """Per-hinge vectors kept on the sliding hinges only (zero rows elsewhere)."""
    return x * model.prismatic[:, None]


def _turns(model: RWModel, x: np.ndarray) -> np.ndarray:
    """Per-hinge vectors kept on the turning hinges only (sliding rows zero)."""
    return x * ~model.prismatic[:, None] if model.has_prismatic else x


def kinematics(model: RWModel, r0, R0, v0, w0, q, qd) -> RWKinematics:
    r0 = np.asarray(r0, dtype=float)
    v0 = np.asarray(v0, dtype=float)
    w0 = np.asarray(w0, dtype=float)
    qd = np.asarray(qd, dtype=float)
    N = model.n_bodies
    path = model.path
    R = orientations(model, R0, np.asarray(q, dtype=float))
    vectors = configuration_vectors(model, q)
    # eq. (14): r_i - r_0 = sum_k path[k, i] A^k d'_ki
    rho = rotate_blocks(model, R, vectors.d_flat)
    r = r0 + rho
    # hinge points a_i = r_i + A^i c_ii and world hinge axes p_i = A^i p'_i (a revolute axis has the
    # same coordinates in its inboard and outboard bodies; p_0 = 0) in one batched product
    own = R @ model.own_vectors  # (N, 3, 2)
    arm = rho + own[:, :, 0]
    a = r0 + arm
    p = own[:, :, 1]
    screw = np.empty((N, 6))
    screw[:, :3] = _turns(model, p)  # a sliding hinge's unit twist is [0, p]
    screw[:, 3:] = cross(arm, p)
    p_qd = p * model.pad(qd)[:, None]
    # eq. (4): omega = -T^T omega_r
    omega_r = _turns(model, p_qd)
    omega_r[0] = w0
    omega = path.T @ omega_r
    # eq. (10): sigma = -T^T zeta, zeta_k = omega_L(k) x omega_rk (zeta_0 = 0: H1 hangs on inertial space)
    zeta = cross(omega[model.parent_idx], omega_r)
    zeta[0] = 0.0
    sigma = path.T @ zeta
    # eq. (24): w_i = sum_k [omega_k x (omega_k x d_ki) + sigma_k x d_ki] = sum_k W_k A^k d'_ki
    So = skew_rows(omega)
    w = rotate_blocks(model, (skew_rows(sigma) + So @ So) @ R, vectors.d_flat)
    slide_velocity = None
    if model.has_prismatic:
        screw[model.prismatic, 3:] = p[model.prismatic]
        slide = _slides(model, p_qd)
        slide_velocity = path.T @ slide
        w += path.T @ (2.0 * cross(omega[model.parent_idx], slide))  # Coriolis of the sliding hinges
    J = R @ model.inertia @ R.transpose(0, 2, 1)
    eps = cross(omega, (J @ omega[:, :, None])[:, :, 0])
    return RWKinematics(R, r0, r, a, rho, arm, p, screw, omega, omega_r, sigma, w, J, eps, v0, w0, qd, So, vectors,
                        slide_velocity)


def com_velocities(model: RWModel, kin: RWKinematics) -> np.ndarray:
    """Eq. (16): r'_i = r'_0 + sum_k path[k, i] omega_k x d_ki, plus the sliding hinges' relative
    velocities sum_j path[j, i] p_j qd_j."""
    v = kin.v0 + rotate_blocks(model, kin.omega_skew @ kin.R, kin.vectors.d_flat)
    return v if kin.slide_velocity is None else v + kin.slide_velocity


# --------------------------------------------------------------------------------------------------
# The full equations (28): Jacobians alpha, beta and Z, z (paper formulas; used by tests and as a
# reference for the efficient mixed-dynamics solver).


def jacobians(model: RWModel, kin: RWKinematics) -> tuple[np.ndarray, np.ndarray]:
    """alpha (N,3,nv) and beta (N,3,nv): r'_i = alpha_i nu, omega_i = beta_i nu."""
    N, nv = model.n_bodies, model.nv
    path = model.path
    d = world_path_vectors(model, kin.R, kin.vectors.d)  # (N,N,3)
    D = np.einsum("jk,kia->jia", path, d)  # D[j, i]: from hinge j to C_i (zero off the path)
    alpha = np.zeros((N, 3, nv))
    beta = np.zeros((N, 3, nv))
    # virtual hinge H1: translation (H^Omega-like block I for v0) and rotation (I for w0)
    alpha[:, :, 0:3] = path[0][:, None, None] * np.eye(3)
    alpha[:, :, 3:6] = -skew(D[0]) * path[0][:, None, None]
    beta[:, :, 3:6] = path[0][:, None, None] * np.eye(3)
    # module hinges: alpha_ij = p_j x D_ji, beta_ij = path[j, i] p_j (turning);
    # alpha_ij = path[j, i] p_j, beta_ij = 0 (sliding)
    alpha[:, :, 6:] = cross(kin.p[1:, None, :], D[1:]).transpose(1, 2, 0)
    beta[:, :, 6:] = (path[1:, :, None] * kin.p[1:, None, :]).transpose(1, 2, 0)
    if model.has_prismatic:
        slides = model.prismatic[1:]
        alpha[:, :, 6:][:, :, slides] = beta[:, :, 6:][:, :, slides]
        beta[:, :, 6:][:, :, slides] = 0.0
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
    (rho_i = r_i - r_0): the whole system's 6x6 inertia about hinge H1.  :func:`mixed_dynamics` solves
    with it by blocks without forming it; this explicit form is for checks."""
    m = model.mass
    rho = kin.rho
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
    path = model.path
    m = model.mass[:, None]
    rho = kin.rho  # from H1 to the CoMs
    # zero base acceleration: omega'_i = sum_k path[k,i] p_k qdd_k + sigma_i,
    # r''_i = sum_k path[k,i] p_k qdd_k x (r_i - a_k) + w_i;  path^T (screw qdd) = [U, -V] with
    # U_i = sum_k path[k,i] p_k qdd_k, V_i = sum_k path[k,i] p_k qdd_k x (a_k - r0)
    UV = path.T @ (kin.screw * model.pad(np.asarray(qdd, dtype=float))[:, None])
    U = UV[:, :3]
    dw = U + kin.sigma
    dv = cross(U, rho) + UV[:, 3:] + kin.w
    # residual wrench of every body about H1: [moment; force], n_i = J_i omega'_i + eps_i
    W = np.empty((model.n_bodies, 6))
    f = W[:, 3:]
    np.multiply(m, dv, out=f)
    if gravity is not None:
        f -= m * np.asarray(gravity, dtype=float)
    W[:, :3] = cross(rho, f) + (kin.J @ dw[:, :, None])[:, :, 0] + kin.eps
    # the 6 unactuated rows (virtual hinge H1): total force and moment about H1 vanish.
    # Z_bb = [[M I, -M [c x]], [M [c x], J_H1]] (c: system CoM from H1) is solved by blocks:
    # v0' = -F/M + c x w0',  (J_H1 + M [c x]^2) w0' = -N + c x F, J_H1 + M [c x]^2 = J about the CoM.
    Wb = W.sum(axis=0)
    Nb, Fb = Wb[:3], Wb[3:]
    Mtot = model.total_mass
    cm = model.mass @ rho / Mtot
    Pc = (m * rho).T @ rho - Mtot * np.outer(cm, cm)  # sum m (rho - c)(rho - c)^T
    Jc = kin.J.sum(axis=0) + (Pc[0, 0] + Pc[1, 1] + Pc[2, 2]) * _I3 - Pc  # inertia about the system CoM
    aw = solve_spd3(Jc, cross3(cm, Fb) - Nb)
    av = cross3(cm, aw) - Fb / Mtot
    acc_base = np.concatenate([av, aw])
    if not torques:
        return acc_base, None
    # add the base acceleration's share and project the residual wrenches on the module hinges:
    # tau_j = p_j . sum_i path[j,i] ((r_i - a_j) x f_i + n_i) = screw_j . sum_i path[j,i] W_i
    fb = m * (av - cross(rho, aw[None, :]))
    W[:, 3:] += fb
    W[:, :3] += cross(rho, fb) + kin.J @ aw
    tau = (kin.screw[1:] * (path[1:] @ W)).sum(axis=1)
    return acc_base, tau


# --------------------------------------------------------------------------------------------------
# Fast path for the integrator: the same equations in base-frame coordinates.
#
# With the joints prescribed, everything that depends on (q, q', q'') alone -- orientations relative to
# the base A^{0i}, path and hinge vectors, inertias, the joints' share of the angular velocities and of
# sigma, the q'' terms and the system inertia about its CoM -- is the same at every RK4 stage at one
# time, and the state enters only through the base rotation A^0 and angular velocity w0.  Expressed in
# base coordinates (a constant change of basis at each instant; all equations are vector identities)
# the base rows of eq. (28) are a polynomial of degree two in W = A^0^T w0 whose coefficients depend on
# the joint motion only: they are computed once per distinct stage time (:func:`configuration`; the
# compiled twin is :func:`adapters.rw.kernel.configuration`) and each stage evaluates the polynomial
# (:func:`base_acceleration`).  v0 never enters: the dynamics are translation invariant.


@dataclass
class RWConfiguration:
    """Eq. (28)'s base rows for one joint state (q, q', q''), collected in powers of the base angular
    velocity W (base coordinates): [F; N](W) = c + L W + [W x (W x E); W x (K W) - q_c |W|^2] - gravity
    terms.  Each RK4 stage then costs a few 3-vector operations (:func:`base_acceleration`)."""

    R: np.ndarray  # (N,3,3) A^{0i}, orientation relative to the base
    rho: np.ndarray  # (N,3) CoM positions from H1
    c: np.ndarray  # (6,) [F; N] at W = 0, no gravity
    L: np.ndarray  # (6,3) the part linear in W
    E: np.ndarray  # (3,) sum_k e_k: first mass moment about H1 (= M cm)
    K: np.ndarray  # (3,3) sum_k (J_k - Q_k)
    q_c: np.ndarray  # (3,) sum_k axial(Q_k)
    cm: np.ndarray  # (3,) system CoM from H1
    chol: tuple  # Cholesky factor of the system inertia about its CoM (6 floats)

    def packed(self) -> np.ndarray:
        """The flat layout of :mod:`adapters.rw.kernel` (``CFG_*``)."""
        return np.concatenate([self.c, self.L.ravel(), self.E, self.K.ravel(), self.q_c, self.cm, np.asarray(self.chol)])


def configuration(model: RWModel, q, qd, qdd) -> RWConfiguration:
    """The joint-only terms of the base rows of eq. (28) at one instant, in base coordinates.

    With omega_k = Om_k + W and sigma_k = sigma_q,k + W x Om_k (Om: the joints' share of omega_k),
    the base rows' residual wrench about H1 is F = sum_i m_i (dv_q,i + w_i - g) and
    N = sum_i rho_i x m_i (dv_q,i + w_i - g) + J_i (U_i + sigma_i) + omega_i x J_i omega_i, with
    w_i = sum_k path[k, i] (sigma_k x d_ki + omega_k x (omega_k x d_ki)) (eq. 24).  Summing over i first,
    per hinge k: e_k = sum_i path[k,i] m_i d_ki (= A^k e'_k, e'_k constant) and
    Q_k = sum_i path[k,i] m_i rho_i d_ki^T give sum_i m_i w_i = sum_k sigma_k x e_k + omega_k x (omega_k x e_k)
    and sum_i m_i rho_i x w_i = sum_k (tr Q_k - Q_k^T) sigma_k + (Q_k omega_k) x omega_k - q_k |omega_k|^2
    (q_k = sum_i path[k,i] m_i rho_i x d_ki, the axial vector of Q_k); every term is then at most
    quadratic in W and is collected into :class:`RWConfiguration`.

    Sliding hinges add, for every body i outboard of sliding hinge j, the CoM acceleration
    ``p_j qdd_j + 2 omega_L(j) x p_j qd_j``; with omega_L(j) = Om_L(j) + W its W-free part joins the
    q'' terms and ``2 W x T_i`` (``T_i = sum_j path[j, i] p_j qd_j``) gives the force rows
    ``-2 [(sum_i m_i T_i) x] W`` and the moment rows ``2 sum_i m_i ((rho_i . T_i) I - T_i rho_i^T) W``."""
    N = model.n_bodies
    path = model.path
    R = orientations(model, _I3, np.asarray(q, dtype=float))
    vectors = configuration_vectors(model, q)
    # hinge positions from H1 (arm) and world hinge axes: a_k = a_L(k) + A^L(k) o'_k summed along the
    # paths; CoMs rho_i = a_i + A^i com_i (eq. 14 without the N x N path-vector product)
    X = np.empty((N, 6))
    X[:, :3] = (R[model.parent_idx] @ vectors.joint_origin[:, :, None])[:, :, 0]
    X[0, :3] = 0.0
    own = R @ model.own_vectors  # columns: A^i c_ii (CoM -> inboard hinge), A^i p'_i
    p = own[:, :, 1]
    np.multiply(p, model.pad(np.asarray(qd, dtype=float))[:, None], out=X[:, 3:])
    p_qd = X[:, 3:].copy() if model.has_prismatic else None
    if model.has_prismatic:
        X[model.prismatic, 3:] = 0.0  # a sliding hinge adds no angular velocity
    AO = path.T @ X
    arm, Om = AO[:, :3], AO[:, 3:]  # Om_i = sum_k path[k,i] p_k qd_k
    rho = arm - own[:, :, 0]
    # zeta_k = Om_L(k) x p_k qd_k (eq. 10) and the q'' twists p_k qdd_k, [arm_k x p_k qdd_k]
    Y = np.empty((N, 9))
    Y[:, :3] = cross(Om[model.parent_idx], X[:, 3:])
    Y[0, :3] = 0.0
    pq = p * model.pad(np.asarray(qdd, dtype=float))[:, None]
    Y[:, 3:6] = pq
    Y[:, 6:] = cross(arm, pq)
    if model.has_prismatic:
        slides = model.prismatic
        Y[slides, 3:6] = 0.0
        Y[slides, 6:] = pq[slides] + 2.0 * cross(Om[model.parent_idx][slides], p_qd[slides])
    SU = path.T @ Y
    sq, U = SU[:, :3], SU[:, 3:6]
    dv_q = cross(U, rho) + SU[:, 6:]
    m = model.mass
    mcol = m[:, None]
    J = R @ model.inertia @ R.transpose(0, 2, 1)
    # per-hinge mass moments
    e = (R @ vectors.mass_moments[:, :, None])[:, :, 0]
    Qp = (rho.T @ vectors.mass_path_vectors).reshape(3, N, 3).transpose(1, 0, 2)  # sum_i m_i rho_i d'_ki^T
    Q = Qp @ R.transpose(0, 2, 1)
    qk = np.stack([Q[:, 1, 2] - Q[:, 2, 1], Q[:, 2, 0] - Q[:, 0, 2], Q[:, 0, 1] - Q[:, 1, 0]], axis=1)
    K = J - Q
    trQ = Q[:, 0, 0] + Q[:, 1, 1] + Q[:, 2, 2]
    Gb = J - Q.transpose(0, 2, 1)  # the sigma map of the moment rows: tr Q I - Q^T + J
    Gb[:, 0, 0] += trQ
    Gb[:, 1, 1] += trQ
    Gb[:, 2, 2] += trQ
    KOm = (K @ Om[:, :, None])[:, :, 0]
    Om2 = np.einsum("ia,ia->i", Om, Om)
    # W = 0: F_q + sum_k sigma_q,k x e_k + Om_k x (Om_k x e_k);
    #        N_q + sum_k Gb_k sigma_q,k + Om_k x K_k Om_k - q_k |Om_k|^2
    c = np.empty(6)
    Fw = cross(sq, e) + cross(Om, cross(Om, e))
    c[:3] = (mcol * dv_q).sum(axis=0) + Fw.sum(axis=0)
    Nw = cross(rho, mcol * dv_q) + (J @ U[:, :, None])[:, :, 0] + (Gb @ sq[:, :, None])[:, :, 0] + cross(Om, KOm) - qk * Om2[:, None]
    c[3:] = Nw.sum(axis=0)
    # linear in W (sum_k X_k Y_k as one product of stacked blocks):
    #   force rows: 2 [sum_k e_k x Om_k] x W;  moment rows: sum_k (-Gb_k [Om_k x] + [Om_k x] K_k - [K_k Om_k x] - 2 q_k Om_k^T)
    So = skew_rows(Om)
    Lm = -(Gb.transpose(1, 0, 2).reshape(3, 3 * N) @ So.reshape(3 * N, 3))
    Lm += So.transpose(1, 0, 2).reshape(3, 3 * N) @ K.reshape(3 * N, 3)
    Lm -= skew(KOm.sum(axis=0)) + 2.0 * qk.T @ Om
    L = np.empty((6, 3))
    L[:3] = 2.0 * skew(cross(e, Om).sum(axis=0))
    L[3:] = Lm
    if model.has_prismatic:  # the Coriolis terms 2 W x T_i of the sliding hinges
        T = path.T @ (p_qd * model.prismatic[:, None])
        mT = mcol * T
        L[:3] -= 2.0 * skew(mT.sum(axis=0))
        L[3:] += 2.0 * (np.einsum("ia,ia->", mT, rho) * _I3 - mT.T @ rho)
    Mtot = model.total_mass
    E = e.sum(axis=0)
    cm = m @ rho / Mtot
    Pc = (mcol * rho).T @ rho - Mtot * np.outer(cm, cm)
    Jc = J.sum(axis=0) + (Pc[0, 0] + Pc[1, 1] + Pc[2, 2]) * _I3 - Pc
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = Jc.tolist()
    return RWConfiguration(R, rho, c, L, E, K.sum(axis=0), qk.sum(axis=0), cm, kernel.cholesky3(a00, a01, a02, a11, a12, a22))


def base_acceleration(model: RWModel, cfg: RWConfiguration, R0: np.ndarray, w0, gravity=None) -> np.ndarray:
    """[v0', w0'] (world) of the mixed dynamics: the 6 unactuated rows of eq. (28) from a
    :class:`RWConfiguration` (same result as :func:`mixed_dynamics`); the polynomial in W is evaluated
    by :func:`adapters.rw.kernel.base_acceleration`, the one implementation of the stage."""
    g = np.zeros(3) if gravity is None else np.ascontiguousarray(gravity, dtype=float)
    out = np.empty(6)
    kernel.base_acceleration(cfg.packed(), np.ascontiguousarray(R0, dtype=float), np.ascontiguousarray(w0, dtype=float),
                             float(model.total_mass), g, bool(np.any(g != 0.0)), out)
    return out
