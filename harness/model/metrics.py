"""Engine-independent metrics, computed once for every engine from body states (world frame).

Column names: SI units; degrees only in columns ending ``_deg`` (rates: ``_deg_s``).
"""
from __future__ import annotations

import numpy as np

from harness.model.conventions import cross, matrix_to_quat, roll_pitch_yaw, rotation_angle
from harness.model.tree import BodyStates, MultibodyTree


def body_quantities(tree: MultibodyTree, bs: BodyStates):
    m = np.array([b.mass for b in tree.bodies])
    Iw = np.einsum("iab,ibc,idc->iad", bs.R, np.array([b.inertia for b in tree.bodies]), bs.R)
    return m, Iw


def system_quantities(tree: MultibodyTree, bs: BodyStates) -> dict:
    """Total mass, CoM, CoM velocity, momenta (angular about the system CoM) and the momentum scales."""
    m, Iw = body_quantities(tree, bs)
    M = m.sum()
    c = (m[:, None] * bs.com).sum(0) / M
    vc = (m[:, None] * bs.v).sum(0) / M
    P = (m[:, None] * bs.v).sum(0)
    r = bs.com - c
    Jw = np.einsum("iab,ib->ia", Iw, bs.w)
    rxv = cross(r, bs.v)
    L = (Jw + m[:, None] * rxv).sum(0)
    lin_scale = float(np.sum(m * np.linalg.norm(bs.v, axis=1)))
    ang_scale = float(np.sum(np.linalg.norm(Jw, axis=1) + m * np.linalg.norm(rxv, axis=1)))
    ke = float(0.5 * np.sum(m * np.einsum("ia,ia->i", bs.v, bs.v)) + 0.5 * np.sum(np.einsum("ia,ia->i", bs.w, Jw)))
    return dict(mass=M, com=c, com_velocity=vc, P=P, L=L, lin_scale=lin_scale, ang_scale=ang_scale, kinetic_energy=ke)


def sample_row(tree: MultibodyTree, bs: BodyStates, R0: np.ndarray) -> dict:
    """Per-instant metrics except the drift columns (which need the run's initial values)."""
    Rrel = bs.R[0] @ R0.T
    rpy = np.degrees(roll_pitch_yaw(Rrel))
    qt = matrix_to_quat(bs.R[0])
    s = system_quantities(tree, bs)
    w = bs.w[0]
    row = {
        "base_attitude_deg": float(np.degrees(rotation_angle(Rrel))),
        "base_roll_deg": rpy[0],
        "base_pitch_deg": rpy[1],
        "base_yaw_deg": rpy[2],
        "base_rate_deg_s": float(np.degrees(np.linalg.norm(w))),
        "base_wx_deg_s": float(np.degrees(w[0])),
        "base_wy_deg_s": float(np.degrees(w[1])),
        "base_wz_deg_s": float(np.degrees(w[2])),
        "base_qw": qt[0],
        "base_qx": qt[1],
        "base_qy": qt[2],
        "base_qz": qt[3],
    }
    for k, axis in enumerate("xyz"):
        row[f"base_{axis}_m"] = float(bs.com[0][k])  # the base body's centre of mass (paper Fig. 26)
    for k, axis in enumerate("xyz"):
        row[f"base_v{axis}_m_s"] = float(bs.v[0][k])
    for k, axis in enumerate("xyz"):
        row[f"com_{axis}_m"] = s["com"][k]
    for k, axis in enumerate("xyz"):
        row[f"com_v{axis}_m_s"] = s["com_velocity"][k]
    for k, axis in enumerate("xyz"):
        row[f"linear_momentum_{axis}"] = s["P"][k]
    for k, axis in enumerate("xyz"):
        row[f"angular_momentum_{axis}"] = s["L"][k]
    row["kinetic_energy_J"] = s["kinetic_energy"]
    row["_lin_scale"] = s["lin_scale"]
    row["_ang_scale"] = s["ang_scale"]
    return row


def add_drifts(rows: list[dict]) -> None:
    """Drift from t = 0 of CoM and momenta; relative drifts use the run's peak momentum scales."""
    if not rows:
        return
    first = rows[0]
    c0 = np.array([first[f"com_{a}_m"] for a in "xyz"])
    P0 = np.array([first[f"linear_momentum_{a}"] for a in "xyz"])
    L0 = np.array([first[f"angular_momentum_{a}"] for a in "xyz"])
    for r in rows:
        r["com_drift_m"] = float(np.linalg.norm(np.array([r[f"com_{a}_m"] for a in "xyz"]) - c0))
        r["linear_momentum_drift"] = float(np.linalg.norm(np.array([r[f"linear_momentum_{a}"] for a in "xyz"]) - P0))
        r["angular_momentum_drift"] = float(np.linalg.norm(np.array([r[f"angular_momentum_{a}"] for a in "xyz"]) - L0))


def momentum_scales(rows: list[dict]) -> tuple[float, float]:
    lin = max((r["_lin_scale"] for r in rows), default=0.0)
    ang = max((r["_ang_scale"] for r in rows), default=0.0)
    return lin, ang


def orientation_difference_deg(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Angle (deg) between orientations given as (..., 4) quaternion arrays (w, x, y, z).

    Uses 2 atan2(|vec(conj(qa) qb)|, |scalar|), accurate for tiny differences (unlike arccos).
    """
    qa = np.asarray(qa, dtype=float)
    qb = np.asarray(qb, dtype=float)
    w1, v1 = qa[..., 0], qa[..., 1:]
    w2, v2 = qb[..., 0], qb[..., 1:]
    w = w1 * w2 + np.sum(v1 * v2, axis=-1)
    v = w1[..., None] * v2 - w2[..., None] * v1 - np.cross(v1, v2)
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(v, axis=-1), np.abs(w)))
