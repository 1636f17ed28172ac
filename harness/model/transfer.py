"""Momentum-conserving state transfer at docking, undocking and capture.

A topology event is an instantaneous rigid attachment or release.  The parts (platform, module halves)
keep their poses; the new tree is built from them (its zero configuration is the current one), and
the new generalized velocity minimises the kinetic-energy-weighted mismatch of the parts' velocities:

    M_new nu_new = sum_p J_p^T diag(m_p I, I_p) V_p^old,

with J_p the new tree's Jacobian of part p.  Because the new tree's base is free, rigid motions of the
whole system lie in the span of the J_p, so this projection conserves total linear and angular
momentum exactly; kinetic energy can only drop (a capture is an inelastic impact).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.model.conventions import cross, cross3, skew
from harness.model.kinematics import body_poses, body_states, support, world_axes
from harness.model.topology import Assembly, build_tree, module_angle_from_poses, part_world_poses
from harness.model.tree import BodyStates, MultibodyTree, TreeState


@dataclass
class PartMotion:
    R: np.ndarray
    origin: np.ndarray  # part frame origin (module/platform centre)
    mass: float
    com: np.ndarray  # world CoM
    inertia: np.ndarray  # world inertia about the CoM
    v: np.ndarray  # CoM velocity
    w: np.ndarray  # angular velocity


def part_motions(tree: MultibodyTree, bs: BodyStates, library) -> dict[str, PartMotion]:
    poses = part_world_poses(tree, bs.R, bs.origin)
    out = {}
    for i, body in enumerate(tree.bodies):
        w, o = bs.w[i], bs.origin[i]
        v_origin = bs.v[i] - cross3(w, bs.com[i] - o)
        for part in body.parts:
            R, p = poses[part.name]
            props = library[part.name]
            c = p + R @ props.com
            out[part.name] = PartMotion(R, p, props.mass, c, R @ props.inertia @ R.T, v_origin + cross3(w, c - o), w.copy())
    return out


def _stacked(parts: dict[str, PartMotion]):
    """Masses (K,), CoMs, velocities, angular velocities (K,3) and inertias (K,3,3) of the parts."""
    pms = list(parts.values())
    return (np.array([pm.mass for pm in pms]), np.array([pm.com for pm in pms]), np.array([pm.v for pm in pms]),
            np.array([pm.w for pm in pms]), np.array([pm.inertia for pm in pms]))


def momentum_of_parts(parts: dict[str, PartMotion]) -> tuple[np.ndarray, np.ndarray]:
    """Total linear momentum and angular momentum about the world origin."""
    m, c, v, w, inertia = _stacked(parts)
    P = m @ v
    L = np.einsum("kab,kb->a", inertia, w) + m @ cross(c, v)
    return P, L


def kinetic_energy(parts: dict[str, PartMotion]) -> float:
    m, _, v, w, inertia = _stacked(parts)
    return float(0.5 * m @ np.einsum("ka,ka->k", v, v) + 0.5 * np.einsum("ka,kab,kb->", w, inertia, w))


def part_jacobians(tree: MultibodyTree, state: TreeState, parts: dict[str, PartMotion]):
    """Jacobians (3 x nv) of each part's CoM velocity and angular velocity in ``tree``."""
    R, p = body_poses(tree, state.base_rotation, state.base_position, state.q)
    axes, anchors = world_axes(tree, R, p)
    mask = support(tree)
    owner = {part.name: i for i, b in enumerate(tree.bodies) for part in b.parts}
    out = {}
    for name, pm in parts.items():
        i = owner[name]
        Jv = np.zeros((3, tree.nv))
        Jw = np.zeros((3, tree.nv))
        Jv[:, 0:3] = np.eye(3)
        Jv[:, 3:6] = -skew(pm.com - p[0])
        Jw[:, 3:6] = np.eye(3)
        for j in np.nonzero(mask[:, i])[0]:
            if tree.joints[j].is_prismatic:
                Jv[:, 6 + j] = axes[j]
            else:
                Jw[:, 6 + j] = axes[j]
                Jv[:, 6 + j] = cross3(axes[j], pm.com - anchors[j])
        out[name] = (Jv, Jw)
    return out


def project_velocity(tree: MultibodyTree, state: TreeState, parts: dict[str, PartMotion], J=None) -> np.ndarray:
    """Kinetic-energy-weighted least-squares generalized velocity of ``tree`` for the parts' motion
    (``J``: :func:`part_jacobians` of the same arguments, when already computed)."""
    J = J if J is not None else part_jacobians(tree, state, parts)
    M = np.zeros((tree.nv, tree.nv))
    rhs = np.zeros(tree.nv)
    for name, pm in parts.items():
        Jv, Jw = J[name]
        M += pm.mass * Jv.T @ Jv + Jw.T @ pm.inertia @ Jw
        rhs += pm.mass * Jv.T @ pm.v + Jw.T @ pm.inertia @ pm.w
    return np.linalg.solve(M, rhs)


def momentum_matrix_parts(tree: MultibodyTree, state: TreeState, parts: dict[str, PartMotion], J=None) -> np.ndarray:
    """Map nu -> [P; L about the world origin] for ``tree`` (parts give the mass distribution;
    ``J`` as in :func:`project_velocity`)."""
    J = J if J is not None else part_jacobians(tree, state, parts)
    A = np.zeros((6, tree.nv))
    for name, pm in parts.items():
        Jv, Jw = J[name]
        A[:3] += pm.mass * Jv
        A[3:] += pm.mass * skew(pm.com) @ Jv + pm.inertia @ Jw
    return A


def set_velocity(state: TreeState, nu: np.ndarray) -> None:
    state.base_linear_velocity = nu[0:3].copy()
    state.base_angular_velocity = nu[3:6].copy()
    state.qd = nu[6:].copy()


@dataclass
class TransferReport:
    linear_momentum_before: np.ndarray
    linear_momentum_after: np.ndarray
    angular_momentum_before: np.ndarray
    angular_momentum_after: np.ndarray
    kinetic_energy_before: float
    kinetic_energy_after: float
    joint_rate_residual: float  # |qd| the projection gave before the prescribed rates were imposed

    def as_dict(self) -> dict:
        return {
            "linear_momentum_before": self.linear_momentum_before.tolist(),
            "linear_momentum_after": self.linear_momentum_after.tolist(),
            "angular_momentum_before": self.angular_momentum_before.tolist(),
            "angular_momentum_after": self.angular_momentum_after.tolist(),
            "kinetic_energy_before": self.kinetic_energy_before,
            "kinetic_energy_after": self.kinetic_energy_after,
            "joint_rate_residual": self.joint_rate_residual,
        }


def transfer_state(
    old_tree: MultibodyTree,
    old_bodies: BodyStates,
    new_assembly: Assembly,
    library,
    gravity,
    expected_angles: dict[int, float],
    prescribed_qd: dict[str, float] | None = None,
    label: str = "",
) -> tuple[MultibodyTree, TreeState, TransferReport]:
    """New tree and state after a topology event, conserving momentum.

    ``expected_angles``: each module's joint angle (rad) as the harness expects it now (used only to
    unwrap the measured angle).  ``prescribed_qd``: joint rates the next stage prescribes at its start (default: every joint at
    rest).  After the energy-weighted projection, joint rates are set to these values and the base
    velocity is re-solved from the (conserved) momentum, so the prescribed-motion semantics hold.
    """
    parts = part_motions(old_tree, old_bodies, library)
    P0, L0 = momentum_of_parts(parts)
    E0 = kinetic_energy(parts)
    # module angles at this instant, measured from the halves' poses (unwrapped near the expected ones)
    angles = {
        m: module_angle_from_poses(parts[f"m{m}.active"].R, parts[f"m{m}.passive"].R, expected_angles.get(m, 0.0))
        for m in new_assembly.modules
    }
    poses = {name: (pm.R, pm.origin) for name, pm in parts.items()}
    tree, state = build_tree(new_assembly, poses, library, angles, gravity, label=label)
    J = part_jacobians(tree, state, parts)
    nu = project_velocity(tree, state, parts, J)
    residual = float(np.linalg.norm(nu[6:]))
    qd = np.zeros(tree.n_joints)
    if prescribed_qd:
        for i, name in enumerate(tree.joint_names):
            qd[i] = prescribed_qd.get(name, 0.0)
    A = momentum_matrix_parts(tree, state, parts, J)
    h = A @ nu
    nu_b = np.linalg.solve(A[:, :6], h - A[:, 6:] @ qd)
    set_velocity(state, np.concatenate([nu_b, qd]))
    after = part_motions(tree, body_states(tree, state), library)
    P1, L1 = momentum_of_parts(after)
    report = TransferReport(P0, P1, L0, L1, E0, kinetic_energy(after), residual)
    return tree, state, report


