"""Recursive forward kinematics and Jacobians of a :class:`MultibodyTree` (plain loops, engine-free).

Used by the harness itself (state transfer, reference solution, checks); it is deliberately not the
R-W solver's vectorised formulation, so the two check each other.
"""
from __future__ import annotations

import numpy as np

from harness.conventions import axis_angle_matrix, quat_to_matrix, skew
from harness.tree import BodyStates, MultibodyTree, TreeState


def body_poses(tree: MultibodyTree, base_R: np.ndarray, base_p: np.ndarray, q: np.ndarray):
    """World orientation (N,3,3) and frame origin (N,3) of every body."""
    N = tree.n_bodies
    R = np.empty((N, 3, 3))
    p = np.empty((N, 3))
    R[0] = base_R
    p[0] = base_p
    for j, joint in enumerate(tree.joints):
        P = joint.parent
        R[j + 1] = R[P] @ axis_angle_matrix(joint.axis, q[j])
        p[j + 1] = p[P] + R[P] @ joint.origin
    return R, p


def world_axes(tree: MultibodyTree, R: np.ndarray, p: np.ndarray):
    """World joint axes (n,3) and anchors (n,3) for given body poses."""
    axes = np.array([R[j.parent] @ j.axis for j in tree.joints]).reshape(-1, 3)
    anchors = np.array([p[j.child] for j in tree.joints]).reshape(-1, 3)
    return axes, anchors


def support(tree: MultibodyTree) -> np.ndarray:
    """Boolean (n_joints, n_bodies): joint j lies on the path from body i to the base."""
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
        w[C] = w[P] + (R[P] @ joint.axis) * state.qd[j]
        v_origin[C] = v_origin[P] + np.cross(w[P], p[C] - p[P])
    com = np.array([p[i] + R[i] @ b.com for i, b in enumerate(tree.bodies)])
    v = v_origin + np.cross(w, com - p)
    return BodyStates(R=R, origin=p, com=com, v=v, w=w)


def com_jacobians(tree: MultibodyTree, R: np.ndarray, p: np.ndarray):
    """Jacobians mapping [v_base, w_base, qd] to each body's CoM velocity and angular velocity.

    Returns Jv (N,3,nv), Jw (N,3,nv) and the world CoM positions (N,3).
    """
    N, nv = tree.n_bodies, tree.nv
    com = np.array([p[i] + R[i] @ b.com for i, b in enumerate(tree.bodies)])
    axes, anchors = world_axes(tree, R, p)
    mask = support(tree)
    Jv = np.zeros((N, 3, nv))
    Jw = np.zeros((N, 3, nv))
    Jv[:, :, 0:3] = np.eye(3)
    Jv[:, :, 3:6] = -skew(com - p[0])
    Jw[:, :, 3:6] = np.eye(3)
    for j in range(tree.n_joints):
        for i in np.nonzero(mask[j])[0]:
            Jw[i, :, 6 + j] = axes[j]
            Jv[i, :, 6 + j] = np.cross(axes[j], com[i] - anchors[j])
    return Jv, Jw, com


def world_inertias(tree: MultibodyTree, R: np.ndarray) -> np.ndarray:
    return np.array([R[i] @ b.inertia @ R[i].T for i, b in enumerate(tree.bodies)])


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
    m = np.array([b.mass for b in tree.bodies])
    A_lin = np.einsum("i,iak->ak", m, Jv)
    A_ang = np.einsum("iab,ibk->ak", skew(com), m[:, None, None] * Jv) + np.einsum("iab,ibk->ak", I, Jw)
    return np.vstack([A_lin, A_ang])
