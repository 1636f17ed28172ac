"""Recursive forward kinematics and Jacobians of a :class:`MultibodyTree` (plain loops, engine-free).

Used by the harness itself (state transfer, reference solution, checks); it is deliberately not the
R-W solver's vectorised formulation, so the two check each other.  These functions are numpy, for
single evaluations in any process (they never import Numba); the reference engine's per-sample
evaluations use their compiled forms, :mod:`harness.model.compiled_recursions` (same results to
round-off).
"""
from __future__ import annotations

import numpy as np

from harness.model.conventions import cross3 as _cross3

from harness.model.conventions import skew
from harness.model.tree import BodyStates, MultibodyTree, TreeState


def _cached(tree: MultibodyTree, key: str, build):
    """Per-tree cache of derived constant data (the tree is immutable)."""
    cache = tree.__dict__.setdefault("_derived", {})
    if key not in cache:
        cache[key] = build()
    return cache[key]


def _joint_constants(tree: MultibodyTree):
    def build():
        axes = np.array([j.axis for j in tree.joints]).reshape(-1, 3)
        K = skew(axes)
        return K, K @ K, np.array([j.origin for j in tree.joints]).reshape(-1, 3), [j.parent for j in tree.joints]

    return _cached(tree, "joint_constants", build)


def _prismatic(tree: MultibodyTree) -> np.ndarray:
    """Boolean (n,) of the prismatic joints (cached)."""
    return _cached(tree, "prismatic", lambda: tree.prismatic)


def _has_prismatic(tree: MultibodyTree) -> bool:
    """Whether any joint is prismatic (cached: revolute-only trees take the plain revolute path)."""
    return _cached(tree, "has_prismatic", lambda: tree.has_prismatic)


def joint_rotations(tree: MultibodyTree, q: np.ndarray) -> np.ndarray:
    """Rotation of every child relative to its parent (n,3,3), Rodrigues vectorised (I for a
    prismatic joint)."""
    K, K2, _, _ = _joint_constants(tree)
    q = np.asarray(q, dtype=float)
    if _has_prismatic(tree):
        q = np.where(_prismatic(tree), 0.0, q)
    return np.eye(3) + np.sin(q)[:, None, None] * K + (1.0 - np.cos(q))[:, None, None] * K2


def joint_origins(tree: MultibodyTree, q: np.ndarray) -> np.ndarray:
    """Child frame origin of every joint in its parent frame (n,3): ``origin``, plus ``axis * q`` for
    a prismatic joint."""
    _, _, origins, _ = _joint_constants(tree)
    if not _has_prismatic(tree):
        return origins
    axes = _cached(tree, "axes_local", lambda: np.array([j.axis for j in tree.joints]).reshape(-1, 3))
    slide = np.where(_prismatic(tree), np.asarray(q, dtype=float), 0.0)
    return origins + axes * slide[:, None]


def body_poses(tree: MultibodyTree, base_R: np.ndarray, base_p: np.ndarray, q: np.ndarray):
    """World orientation (N,3,3) and frame origin (N,3) of every body."""
    N = tree.n_bodies
    R = np.empty((N, 3, 3))
    p = np.empty((N, 3))
    R[0] = base_R
    p[0] = base_p
    _, _, _, parents = _joint_constants(tree)
    origins = joint_origins(tree, q)
    Rj = joint_rotations(tree, q)
    for j, P in enumerate(parents):
        R[j + 1] = R[P] @ Rj[j]
        p[j + 1] = p[P] + R[P] @ origins[j]
    return R, p


def _body_coms(tree):
    return _cached(tree, "coms", lambda: np.array([b.com for b in tree.bodies]))


def world_axes(tree: MultibodyTree, R: np.ndarray, p: np.ndarray):
    """World joint axes (n,3) and anchors (n,3) for given body poses.

    The anchor is the child frame origin, a point on the joint axis (for a prismatic joint it moves
    along the axis with q).  The axis is the rotation axis of a revolute joint and the translation
    direction of a prismatic one: see :func:`joint_jacobian_columns` for what a joint rate does.
    """
    K = _cached(tree, "axes", lambda: (np.array([j.axis for j in tree.joints]).reshape(-1, 3),
                                        np.array([j.parent for j in tree.joints], dtype=int)))
    axes = np.einsum("jab,jb->ja", R[K[1]], K[0])
    anchors = p[1:].copy()
    return axes, anchors


def joint_jacobian_columns(tree: MultibodyTree, axes: np.ndarray, anchors: np.ndarray, points: np.ndarray):
    """Angular (n,3) and linear (M,n,3) velocity per unit joint rate, for world points (M,3).

    Revolute joint: angular ``axis``, linear ``axis x (point - anchor)``; prismatic joint: angular 0,
    linear ``axis``.  Whether the point moves with the joint at all (the support mask) is the
    caller's business.
    """
    lever = points[:, None, :] - anchors[None, :, :]  # (M,n,3)
    linear = np.cross(axes[None, :, :], lever)
    angular = axes
    if _has_prismatic(tree):
        pr = _prismatic(tree)
        linear = np.where(pr[None, :, None], axes[None, :, :], linear)
        angular = np.where(pr[:, None], 0.0, axes)
    return angular, linear


def support(tree: MultibodyTree) -> np.ndarray:
    """Boolean (n_joints, n_bodies): joint j lies on the path from body i to the base."""
    return _cached(tree, "support", lambda: _support(tree))


def _support(tree: MultibodyTree) -> np.ndarray:
    n, N = tree.n_joints, tree.n_bodies
    mask = np.zeros((n, N), dtype=bool)
    for i in range(1, N):
        b = i
        while b != 0:
            j = b - 1
            mask[j, i] = True
            b = tree.joints[j].parent
    return mask


def body_states(tree: MultibodyTree, state: TreeState) -> BodyStates:
    R, p = body_poses(tree, state.base_rotation, state.base_position, state.q)
    N = tree.n_bodies
    w = np.empty((N, 3))
    v_origin = np.empty((N, 3))
    w[0] = state.base_angular_velocity
    v_origin[0] = state.base_linear_velocity
    for j, joint in enumerate(tree.joints):
        P, C = joint.parent, joint.child
        if joint.is_prismatic:
            w[C] = w[P]
            v_origin[C] = v_origin[P] + _cross3(w[P], p[C] - p[P]) + (R[P] @ joint.axis) * state.qd[j]
        else:
            w[C] = w[P] + (R[P] @ joint.axis) * state.qd[j]
            v_origin[C] = v_origin[P] + _cross3(w[P], p[C] - p[P])
    com = np.array([p[i] + R[i] @ b.com for i, b in enumerate(tree.bodies)])
    v = v_origin + np.cross(w, com - p)
    return BodyStates(R=R, origin=p, com=com, v=v, w=w)


def com_jacobians(tree: MultibodyTree, R: np.ndarray, p: np.ndarray):
    """Jacobians mapping [v_base, w_base, qd] to each body's CoM velocity and angular velocity.

    Returns Jv (N,3,nv), Jw (N,3,nv) and the world CoM positions (N,3).
    """
    N, nv = tree.n_bodies, tree.nv
    com = p + np.einsum("iab,ib->ia", R, _body_coms(tree))
    axes, anchors = world_axes(tree, R, p)
    mask = support(tree)
    Jv = np.zeros((N, 3, nv))
    Jw = np.zeros((N, 3, nv))
    Jv[:, :, 0:3] = np.eye(3)
    Jv[:, :, 3:6] = -skew(com - p[0])
    Jw[:, :, 3:6] = np.eye(3)
    mT = mask.T[:, None, :]  # (N,1,n)
    angular, linear = joint_jacobian_columns(tree, axes, anchors, com)
    Jw[:, :, 6:] = angular.T[None, :, :] * mT
    Jv[:, :, 6:] = np.transpose(linear, (0, 2, 1)) * mT
    return Jv, Jw, com


def world_inertias(tree: MultibodyTree, R: np.ndarray) -> np.ndarray:
    I = _cached(tree, "inertias", lambda: np.array([b.inertia for b in tree.bodies]))
    return np.einsum("iab,ibc,idc->iad", R, I, R)


def mass_matrix(tree: MultibodyTree, state: TreeState) -> np.ndarray:
    """Mass matrix in the harness's generalized velocity [v_base world, w_base world, qd]."""
    R, p = body_poses(tree, state.base_rotation, state.base_position, state.q)
    Jv, Jw, _ = com_jacobians(tree, R, p)
    I = world_inertias(tree, R)
    m = np.array([b.mass for b in tree.bodies])
    return np.einsum("i,iak,ial->kl", m, Jv, Jv) + np.einsum("iak,iab,ibl->kl", Jw, I, Jw)


def momentum_matrix(tree: MultibodyTree, R: np.ndarray, p: np.ndarray):
    """Map from [v_base, w_base, qd] to [linear momentum; angular momentum about the world origin]."""
    Jv, Jw, com = com_jacobians(tree, R, p)
    I = world_inertias(tree, R)
    m = _cached(tree, "masses", lambda: np.array([b.mass for b in tree.bodies]))
    A_lin = np.einsum("i,iak->ak", m, Jv)
    A_ang = np.einsum("iab,ibk->ak", skew(com), m[:, None, None] * Jv) + np.einsum("iab,ibk->ak", I, Jw)
    return np.vstack([A_lin, A_ang])
