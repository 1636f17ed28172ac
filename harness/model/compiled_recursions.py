"""Compiled forms of the per-sample recursions of a :class:`MultibodyTree` (Numba), for callers that
evaluate them thousands of times per run (the reference engine, :mod:`adapters.reference`).

Each function has the signature and the result (to round-off) of its plain counterpart:

* :func:`body_poses`, :func:`body_states`: :func:`harness.model.kinematics.body_poses` /
  :func:`~harness.model.kinematics.body_states`;
* :func:`base_twist`: the base twist from the momentum map (the reference's base velocity);
* :func:`newton_euler`, :func:`mixed_dynamics`, :func:`joint_torques`: the recursive Newton-Euler
  of :mod:`harness.model.inverse_dynamics`.

The plain functions stay numpy: they serve single evaluations (state transfer at a topology event,
views, checks) in processes that need not import Numba.  The compiled kernels
(:mod:`harness.model.kinematics_kernels`, :mod:`harness.model.newton_euler_kernels`) work on the
tree's constants as flat arrays, :class:`TreeArrays`, built once per tree.  World frame, SI units,
quaternions (w, x, y, z), base velocity of the base frame origin.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from harness.model import kinematics_kernels as kk
from harness.model import newton_euler_kernels as nk
from harness.model.conventions import skew
from harness.model.kinematics import _cached, support
from harness.model.tree import BodyStates, MultibodyTree, TreeState


@dataclass(frozen=True, eq=False)
class TreeArrays:
    """A tree's constants as contiguous arrays (n joints, N = n + 1 bodies).

    ``parents`` (n,) int64; ``axes`` (n, 3) in the parent frame; ``origins`` (n, 3) child frame
    origins at q = 0; ``K``, ``K2`` (n, 3, 3) the axes' cross-product matrices and their squares;
    ``prismatic`` (n,) bool; ``masses`` (N,) kg; ``coms`` (N, 3) in the body frames; ``inertias``
    (N, 3, 3) kg m^2 about the CoM in the body frames; ``support`` (n, N) bool, joint j on body i's
    path to the base; ``gravity`` (3,) m/s^2."""

    parents: np.ndarray
    axes: np.ndarray
    origins: np.ndarray
    K: np.ndarray
    K2: np.ndarray
    prismatic: np.ndarray
    masses: np.ndarray
    coms: np.ndarray
    inertias: np.ndarray
    support: np.ndarray
    gravity: np.ndarray

    @property
    def joints(self) -> tuple:
        """The joint arrays in the kernels' argument order (parents .. prismatic)."""
        return self.parents, self.axes, self.origins, self.K, self.K2, self.prismatic

    @property
    def mass(self) -> tuple:
        """The body arrays in the kernels' argument order (masses, coms, inertias)."""
        return self.masses, self.coms, self.inertias


def tree_arrays(tree: MultibodyTree) -> TreeArrays:
    """The flat constants of ``tree`` (built once per tree and kept with it)."""

    def build():
        c = np.ascontiguousarray
        axes = c(np.array([j.axis for j in tree.joints], dtype=float).reshape(-1, 3))
        K = skew(axes)
        return TreeArrays(
            parents=c(np.array([j.parent for j in tree.joints], dtype=np.int64)),
            axes=axes,
            origins=c(np.array([j.origin for j in tree.joints], dtype=float).reshape(-1, 3)),
            K=c(K),
            K2=c(K @ K),
            prismatic=c(np.array([j.is_prismatic for j in tree.joints], dtype=np.bool_)),
            masses=c(np.array([b.mass for b in tree.bodies], dtype=float)),
            coms=c(np.array([b.com for b in tree.bodies], dtype=float).reshape(-1, 3)),
            inertias=c(np.array([b.inertia for b in tree.bodies], dtype=float).reshape(-1, 3, 3)),
            support=c(support(tree)),
            gravity=c(np.asarray(tree.gravity, dtype=float).reshape(3)),
        )

    return _cached(tree, "tree_arrays", build)


def _vec(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b: LAPACK's ``dgesv`` (what ``np.linalg.solve`` calls) through SciPy's direct
    wrapper, a fraction of ``np.linalg.solve``'s call cost for these 6x6 systems."""
    _, _, x, info = lapack.dgesv(A, b)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (dgesv info {info})")
    return x


def body_poses(tree: MultibodyTree, base_R: np.ndarray, base_p: np.ndarray, q: np.ndarray):
    """World orientation (N,3,3) and frame origin (N,3) of every body."""
    return kk.poses(*tree_arrays(tree).joints, _vec(base_R), _vec(base_p), _vec(q))


def body_states(tree: MultibodyTree, state: TreeState) -> BodyStates:
    """World poses and velocities of every body (CoM velocity ``v``, angular velocity ``w``)."""
    R, p, com, v, w = body_state_arrays(tree, _vec(state.base_position), _vec(state.base_quat),
                                        _vec(state.base_linear_velocity), _vec(state.base_angular_velocity),
                                        _vec(state.q), _vec(state.qd))
    return BodyStates(R=R, origin=p, com=com, v=v, w=w)


def body_state_arrays(tree: MultibodyTree, position, quat, v0, w0, q, qd) -> tuple:
    """:func:`body_states` from contiguous float64 arrays of the state: (R, origin, com, v, w)."""
    a = tree_arrays(tree)
    R, p = kk.poses(*a.joints, kk.quat_matrix(quat), position, q)
    com, v, w = kk.velocities(a.parents, a.axes, a.prismatic, a.coms, R, p, v0, w0, qd)
    return R, p, com, v, w


def base_twist(tree: MultibodyTree, position, quat, q, qd, momentum) -> np.ndarray:
    """Base twist [v of the base frame origin; w] (world) that gives the system the total momentum
    ``momentum`` = [linear; angular about the world origin] with the base at ``position`` / ``quat``
    and the joints at ``q`` moving at ``qd``: the momentum map A_base nu_base = h - A_joints qd."""
    a = tree_arrays(tree)
    A, rhs = kk.momentum_map(*a.joints, *a.mass, a.support, _vec(position), _vec(quat), _vec(q), _vec(qd),
                             _vec(momentum))
    return _solve(A, rhs)


def newton_euler(tree: MultibodyTree, R, p, w0, v0, alpha0, a0, qd, qdd, g):
    """Residual base wrench (about the base origin) and joint torques for given base accelerations
    (:func:`harness.model.inverse_dynamics._newton_euler_recursive`'s arguments and results)."""
    a = tree_arrays(tree)
    return nk.newton_euler(a.parents, a.axes, a.prismatic, *a.mass, _vec(R), _vec(p), _vec(w0), _vec(v0), _vec(alpha0),
                           _vec(a0), _vec(qd), _vec(qdd), _vec(g))


def _mixed(tree: MultibodyTree, state: TreeState, qdd: np.ndarray):
    """a0, alpha0, tau and the residual base wrench (force, moment) of :func:`mixed_dynamics`."""
    a = tree_arrays(tree)
    R, p = kk.poses(*a.joints, kk.quat_matrix(_vec(state.base_quat)), _vec(state.base_position), _vec(state.q))
    return mixed_at(tree, R, p, _vec(state.base_angular_velocity), _vec(state.base_linear_velocity), _vec(state.qd),
                    _vec(qdd))


def mixed_at(tree: MultibodyTree, R, p, w0, v0, qd, qdd):
    """:func:`_mixed` at given body poses ``R``, ``p`` (of :func:`body_state_arrays`), base velocities and
    joint rates (contiguous float64 arrays)."""
    a = tree_arrays(tree)
    zero = np.zeros(3)
    ne = (a.parents, a.axes, a.prismatic, *a.mass, R, p, w0, v0)
    F, Nm, _ = nk.newton_euler(*ne, zero, zero, qd, qdd, a.gravity)
    acc = -_solve(nk.locked_inertia(*a.mass, R, p), np.concatenate([F, Nm]))
    a0, alpha0 = acc[:3], acc[3:]
    F1, N1, tau = nk.newton_euler(*ne, alpha0, a0, qd, qdd, a.gravity)
    return a0, alpha0, tau, F1, N1


def mixed_dynamics(tree: MultibodyTree, state: TreeState, qdd: np.ndarray):
    """Base accelerations (origin linear, angular; world), joint torques for prescribed ``qdd``, and
    the norm of the base wrench left (:func:`harness.model.inverse_dynamics.mixed_dynamics`: one
    Newton-Euler pass with the base at rest, the base accelerations that cancel its wrench, a second
    pass with them)."""
    a0, alpha0, tau, F1, N1 = _mixed(tree, state, qdd)
    return a0, alpha0, tau, float(np.linalg.norm(np.concatenate([F1, N1])))


def joint_torques(tree: MultibodyTree, state: TreeState, qdd: np.ndarray) -> np.ndarray:
    """Joint torques (N m) / forces (N) that produce ``qdd`` with the base free."""
    return _mixed(tree, state, qdd)[2]
