"""Recursive Newton-Euler inverse dynamics of a free-floating tree (world frame, plain loops).

This is the harness's own implementation, independent of the R-W solver (which is under test) and of
every engine.  ``mixed_dynamics`` solves the base acceleration that makes the base's residual wrench
vanish (the base is free and unactuated) for prescribed joint accelerations, then returns the joint
torques that produce the motion.

A joint's generalized force is the moment of its subtree's wrench about the joint axis (revolute, N m)
or the subtree's force along the axis (prismatic, N).

These functions are numpy (single evaluations, checks); the reference engine evaluates the same
recursion compiled, :func:`harness.model.compiled_recursions.mixed_dynamics` (same results to
round-off).
"""
from __future__ import annotations

import numpy as np

from harness.model.conventions import cross, cross3
from harness.model.conventions import cross3 as _cross3

from harness.model.conventions import skew
from harness.model.kinematics import _has_prismatic, body_poses
from harness.model.tree import MultibodyTree, TreeState


def _newton_euler_recursive(tree, R, p, w0, v0, alpha0, a0, qd, qdd, g):
    """Residual base wrench (about the base origin) and joint torques for given base accelerations.

    v0, a0: velocity and acceleration of the base frame origin; w0, alpha0 its angular ones.
    """
    N = tree.n_bodies
    w = np.empty((N, 3))
    alpha = np.empty((N, 3))
    vo = np.empty((N, 3))
    ao = np.empty((N, 3))
    w[0], alpha[0], vo[0], ao[0] = w0, alpha0, v0, a0
    axes = np.empty((tree.n_joints, 3))
    for j, jt in enumerate(tree.joints):
        P, C = jt.parent, jt.child
        u = R[P] @ jt.axis
        axes[j] = u
        r = p[C] - p[P]
        if jt.is_prismatic:
            w[C] = w[P]
            alpha[C] = alpha[P]
            vo[C] = vo[P] + _cross3(w[P], r) + u * qd[j]
            ao[C] = (ao[P] + _cross3(alpha[P], r) + _cross3(w[P], _cross3(w[P], r))
                     + 2.0 * _cross3(w[P], u) * qd[j] + u * qdd[j])
            continue
        w[C] = w[P] + u * qd[j]
        alpha[C] = alpha[P] + u * qdd[j] + _cross3(w[P], u) * qd[j]
        vo[C] = vo[P] + _cross3(w[P], r)
        ao[C] = ao[P] + _cross3(alpha[P], r) + _cross3(w[P], _cross3(w[P], r))
    F = np.empty((N, 3))
    Nm = np.empty((N, 3))  # moment about the body frame origin
    for i, b in enumerate(tree.bodies):
        rc = R[i] @ b.com
        ac = ao[i] + _cross3(alpha[i], rc) + _cross3(w[i], _cross3(w[i], rc))
        I = R[i] @ b.inertia @ R[i].T
        f = b.mass * (ac - g)
        n = I @ alpha[i] + _cross3(w[i], I @ w[i])
        F[i] = f
        Nm[i] = n + _cross3(rc, f)
    tau = np.empty(tree.n_joints)
    for j in range(tree.n_joints - 1, -1, -1):
        jt = tree.joints[j]
        C, P = jt.child, jt.parent
        tau[j] = axes[j] @ (F[C] if jt.is_prismatic else Nm[C])
        F[P] += F[C]
        Nm[P] += Nm[C] + _cross3(p[C] - p[P], F[C])
    return F[0], Nm[0], tau


def _newton_euler(tree, R, p, w0, v0, alpha0, a0, qd, qdd, g):
    """The same Newton-Euler sums as :func:`_newton_euler_recursive`, vectorised over bodies.

    Every sum over a body's ancestors (forward pass) or a joint's subtree (backward pass) is one
    product with the support mask S[j, i] (joint j on body i's path to the base).
    """
    from harness.model.kinematics import _cached, support

    S = _cached(tree, "support_float", lambda: support(tree).astype(float))
    parents, axes_local, coms, inertias, masses = _cached(tree, "ne_constants", lambda: (
        np.array([j.parent for j in tree.joints], dtype=int),
        np.array([j.axis for j in tree.joints]).reshape(-1, 3),
        np.array([b.com for b in tree.bodies]),
        np.array([b.inertia for b in tree.bodies]),
        np.array([b.mass for b in tree.bodies]),
    ))
    u = np.einsum("jab,jb->ja", R[parents], axes_local)
    u_qd = u * qd[:, None]
    prismatic = _has_prismatic(tree)
    if prismatic:
        slide = _cached(tree, "prismatic_column", lambda: tree.prismatic[:, None])
        turn_qd = np.where(slide, 0.0, u_qd)  # a prismatic joint adds no angular velocity
    else:
        turn_qd = u_qd
    w = w0 + S.T @ turn_qd
    wp = w[parents]
    if prismatic:
        alpha = alpha0 + S.T @ np.where(slide, 0.0, u * qdd[:, None] + cross(wp, u_qd))
    else:
        alpha = alpha0 + S.T @ (u * qdd[:, None] + cross(wp, u_qd))
    r = p[1:] - p[parents]
    ap = alpha[parents]
    t = cross(ap, r) + cross(wp, cross(wp, r))
    if prismatic:  # Coriolis and sliding acceleration of the child origin
        t = t + np.where(slide, 2.0 * cross(wp, u_qd) + u * qdd[:, None], 0.0)
    ao = a0 + S.T @ t
    rc = np.einsum("iab,ib->ia", R, coms)
    ac = ao + cross(alpha, rc) + cross(w, cross(w, rc))
    Iw = np.einsum("iab,ibc,idc->iad", R, inertias, R)
    f = masses[:, None] * (ac - g)
    n = np.einsum("iab,ib->ia", Iw, alpha) + cross(w, np.einsum("iab,ib->ia", Iw, w))
    c = p + rc
    moment_origin = n + cross(c, f)  # about the world origin
    sub_f = S @ f
    sub_m = S @ moment_origin - cross(p[1:], sub_f)  # about each joint's anchor (child origin)
    tau = np.einsum("ja,ja->j", u, np.where(slide, sub_f, sub_m) if prismatic else sub_m)
    F0 = f.sum(0)
    N0 = moment_origin.sum(0) - cross3(p[0], F0)
    return F0, N0, tau


def base_locked_inertia(tree: MultibodyTree, R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """6x6 inertia of the whole (locked) system for base accelerations [a_origin; alpha] about p[0]."""
    m = np.array([b.mass for b in tree.bodies])
    c = p + np.einsum("iab,ib->ia", R, np.array([b.com for b in tree.bodies])) - p[0]
    Iw = np.einsum("iab,ibc,idc->iad", R, np.array([b.inertia for b in tree.bodies]), R)
    S = skew(c)
    M = np.zeros((6, 6))
    M[:3, :3] = m.sum() * np.eye(3)
    M[:3, 3:] = -np.einsum("i,iab->ab", m, S)
    M[3:, :3] = -M[:3, 3:]
    M[3:, 3:] = Iw.sum(0) - np.einsum("i,iab,ibc->ac", m, S, S)
    return M


def inverse_dynamics(tree: MultibodyTree, state: TreeState, base_acceleration: np.ndarray, qdd: np.ndarray):
    """Base wrench and joint forces that produce a given motion (the RNEA of a floating-base tree).

    ``base_acceleration`` = [acceleration of the base frame origin, angular acceleration] (world,
    classical: the time derivatives of ``state``'s base velocities).  Returns the 6-vector wrench
    [force; moment about the base frame origin] (world) that must act on the base, and the joint
    torques (N m) / forces (N).
    """
    R, p = body_poses(tree, state.base_rotation, state.base_position, state.q)
    acc = np.asarray(base_acceleration, dtype=float)
    F, Nm, tau = _newton_euler(tree, R, p, state.base_angular_velocity, state.base_linear_velocity, acc[3:6], acc[0:3],
                               np.asarray(state.qd, float), np.asarray(qdd, float), np.asarray(tree.gravity, dtype=float))
    return np.concatenate([F, Nm]), tau


def mixed_dynamics(tree: MultibodyTree, state: TreeState, qdd: np.ndarray):
    """Base accelerations (origin linear, angular; world) and joint torques for prescribed qdd."""
    R, p = body_poses(tree, state.base_rotation, state.base_position, state.q)
    g = np.asarray(tree.gravity, dtype=float)
    w0, v0 = state.base_angular_velocity, state.base_linear_velocity
    F, Nm, _ = _newton_euler(tree, R, p, w0, v0, np.zeros(3), np.zeros(3), state.qd, qdd, g)
    M = base_locked_inertia(tree, R, p)
    acc = -np.linalg.solve(M, np.concatenate([F, Nm]))
    a0, alpha0 = acc[:3], acc[3:]
    F1, N1, tau = _newton_euler(tree, R, p, w0, v0, alpha0, a0, state.qd, qdd, g)
    return a0, alpha0, tau, float(np.linalg.norm(np.concatenate([F1, N1])))


def joint_torques(tree: MultibodyTree, state: TreeState, qdd: np.ndarray) -> np.ndarray:
    return mixed_dynamics(tree, state, qdd)[2]
