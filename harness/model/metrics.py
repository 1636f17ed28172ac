"""Engine-independent metrics, computed once for every engine from recorded body states (world frame).

The run loop records each engine's body states at the output samples; the metrics of a stage are
computed here in one pass over those arrays (``S`` samples x ``N`` bodies), never per sample in Python.

Column names: SI units; degrees only in columns ending ``_deg`` (rates: ``_deg_s``).
"""
from __future__ import annotations

import numpy as np

from harness.model.conventions import cross
from harness.model.tree import BodyStates, MultibodyTree

#: per-sample metric columns of timeseries.csv, in order (after engine, stage, t, side)
SAMPLE_COLUMNS = (
    "base_attitude_deg", "base_roll_deg", "base_pitch_deg", "base_yaw_deg",
    "base_rate_deg_s", "base_wx_deg_s", "base_wy_deg_s", "base_wz_deg_s",
    "base_qw", "base_qx", "base_qy", "base_qz",
    "base_x_m", "base_y_m", "base_z_m", "base_vx_m_s", "base_vy_m_s", "base_vz_m_s",
    "com_x_m", "com_y_m", "com_z_m", "com_vx_m_s", "com_vy_m_s", "com_vz_m_s",
    "linear_momentum_x", "linear_momentum_y", "linear_momentum_z",
    "angular_momentum_x", "angular_momentum_y", "angular_momentum_z",
    "kinetic_energy_J",
    "com_drift_m", "linear_momentum_drift", "angular_momentum_drift",
    "linear_momentum_drift_rel", "angular_momentum_drift_rel",
)
DRIFT_COLUMNS = SAMPLE_COLUMNS[-5:]
XYZ = "xyz"


def body_quantities(tree: MultibodyTree, bs: BodyStates):
    m = np.array([b.mass for b in tree.bodies])
    Iw = np.einsum("iab,ibc,idc->iad", bs.R, np.array([b.inertia for b in tree.bodies]), bs.R)
    return m, Iw


def system_quantities(tree: MultibodyTree, bs: BodyStates) -> dict:
    """Total mass, CoM, CoM velocity, momenta (angular about the system CoM) and the momentum scales
    at one instant."""
    cols = _system(tree, bs.R[None], bs.com[None], bs.v[None], bs.w[None])
    return {k: v[0] for k, v in cols.items()}


def _squares(x: np.ndarray) -> np.ndarray:
    """|x|^2 over the last axis (of length 3), from its components (cheaper than a reduction)."""
    return x[..., 0] * x[..., 0] + x[..., 1] * x[..., 1] + x[..., 2] * x[..., 2]


def _system(tree: MultibodyTree, R, com, v, w) -> dict:
    """Vectorised over samples: R (S,N,3,3), com/v/w (S,N,3); written as sums of products of (S, N, 3)
    components (no batched 3x3 products, which cost more per body than the arithmetic)."""
    m = np.array([b.mass for b in tree.bodies])
    inertia = np.array([b.inertia for b in tree.bodies])
    M = m.sum()
    c = (m @ com) / M
    P = m @ v
    vc = P / M
    r = com - c[:, None, :]
    # J w = R I R^T w, one column of R at a time
    wb = R[..., 0, :] * w[..., 0:1] + R[..., 1, :] * w[..., 1:2] + R[..., 2, :] * w[..., 2:3]
    Iwb = inertia[:, :, 0] * wb[..., 0:1] + inertia[:, :, 1] * wb[..., 1:2] + inertia[:, :, 2] * wb[..., 2:3]
    Jw = R[..., :, 0] * Iwb[..., 0:1] + R[..., :, 1] * Iwb[..., 1:2] + R[..., :, 2] * Iwb[..., 2:3]
    rxv = cross(r, v)
    L = Jw.sum(1) + m @ rxv
    v2 = _squares(v)
    lin_scale = np.sqrt(v2) @ m
    ang_scale = np.sqrt(_squares(Jw)).sum(1) + np.sqrt(_squares(rxv)) @ m
    # floor: the linear momentum's at the system's radius of gyration about its CoM.  Bodies that only
    # translate carry no angular momentum about the CoM, and a relative drift would divide rounding
    # noise by rounding noise.
    rho = np.sqrt((0.5 * np.trace(inertia, axis1=1, axis2=2).sum() + _squares(r) @ m) / M)
    ang_scale = np.maximum(ang_scale, rho * lin_scale)
    ke = 0.5 * (v2 @ m) + 0.5 * (w[..., 0] * Jw[..., 0] + w[..., 1] * Jw[..., 1] + w[..., 2] * Jw[..., 2]).sum(-1)
    return dict(mass=np.full(len(R), M), com=c, com_velocity=vc, P=P, L=L, lin_scale=lin_scale, ang_scale=ang_scale,
                kinetic_energy=ke)


def rotation_angles(R: np.ndarray) -> np.ndarray:
    """Angles (rad) of rotation matrices (...,3,3), accurate for small angles."""
    vee = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    s = 0.5 * np.linalg.norm(vee, axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def roll_pitch_yaw_many(R: np.ndarray) -> np.ndarray:
    """Z-Y-X Tait-Bryan angles (...,3) (rad) of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def matrices_to_quats(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (...,4), (w, x, y, z) with w >= 0, of rotation matrices (...,3,3) (Shepperd's
    method, the branch chosen per matrix as :func:`harness.model.conventions.matrix_to_quat` does;
    each branch is computed on its own matrices only)."""
    R = np.asarray(R, dtype=float)
    shape = R.shape[:-2]
    F = R.reshape(-1, 9)
    r00, r11, r22 = F[:, 0], F[:, 4], F[:, 8]
    tr = r00 + r11 + r22
    first = tr > 0
    second = ~first & (r00 > r11) & (r00 > r22)
    third = ~first & ~second & (r11 > r22)
    fourth = ~(first | second | third)
    q = np.empty((F.shape[0], 4))
    for branch, chosen in enumerate((first, second, third, fourth)):
        if not chosen.any():
            continue
        f = F if chosen.all() else F[chosen]
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = f.T
        d21, d02, d10 = a21 - a12, a02 - a20, a10 - a01
        with np.errstate(divide="ignore", invalid="ignore"):
            if branch == 0:
                s = 2.0 * np.sqrt(np.maximum(a00 + a11 + a22 + 1.0, 0.0))
                parts = (0.25 * s, d21 / s, d02 / s, d10 / s)
            elif branch == 1:
                s = 2.0 * np.sqrt(np.maximum(1.0 + a00 - a11 - a22, 0.0))
                parts = (d21 / s, 0.25 * s, (a01 + a10) / s, (a02 + a20) / s)
            elif branch == 2:
                s = 2.0 * np.sqrt(np.maximum(1.0 + a11 - a00 - a22, 0.0))
                parts = (d02 / s, (a01 + a10) / s, 0.25 * s, (a12 + a21) / s)
            else:
                s = 2.0 * np.sqrt(np.maximum(1.0 + a22 - a00 - a11, 0.0))
                parts = (d10 / s, (a02 + a20) / s, (a12 + a21) / s, 0.25 * s)
        block = np.stack(parts, axis=-1)
        if f is F:
            q = block
        else:
            q[chosen] = block
    with np.errstate(divide="ignore", invalid="ignore"):
        q /= np.sqrt((q * q).sum(-1))[:, None]
    q[q[:, 0] < 0] *= -1.0
    return q.reshape(shape + (4,))


def stage_metrics(tree: MultibodyTree, R, com, v, w, R0: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample metrics of one stage (every column of :data:`SAMPLE_COLUMNS` but the drifts) from the
    bodies' recorded world states: R (S,N,3,3), com, v, w (S,N,3).  ``R0``: the base orientation at
    the run's first sample (attitude is measured from it).  Also returns the momentum scales
    ``_lin_scale``/``_ang_scale`` per sample (for the relative drifts)."""
    Rb = R[:, 0]
    Rrel = Rb @ np.asarray(R0).T
    rpy = np.degrees(roll_pitch_yaw_many(Rrel))
    qt = matrices_to_quats(Rb)
    s = _system(tree, R, com, v, w)
    wb = w[:, 0]
    out = {
        "base_attitude_deg": np.degrees(rotation_angles(Rrel)),
        "base_roll_deg": rpy[:, 0], "base_pitch_deg": rpy[:, 1], "base_yaw_deg": rpy[:, 2],
        "base_rate_deg_s": np.degrees(np.linalg.norm(wb, axis=1)),
    }
    for k, a in enumerate(XYZ):
        out[f"base_w{a}_deg_s"] = np.degrees(wb[:, k])
    for k, a in enumerate("wxyz"):
        out[f"base_q{a}"] = qt[:, k]
    for k, a in enumerate(XYZ):
        out[f"base_{a}_m"] = com[:, 0, k]  # the base body's centre of mass (paper Fig. 26)
    for k, a in enumerate(XYZ):
        out[f"base_v{a}_m_s"] = v[:, 0, k]
    for k, a in enumerate(XYZ):
        out[f"com_{a}_m"] = s["com"][:, k]
    for k, a in enumerate(XYZ):
        out[f"com_v{a}_m_s"] = s["com_velocity"][:, k]
    for k, a in enumerate(XYZ):
        out[f"linear_momentum_{a}"] = s["P"][:, k]
    for k, a in enumerate(XYZ):
        out[f"angular_momentum_{a}"] = s["L"][:, k]
    out["kinetic_energy_J"] = s["kinetic_energy"]
    out["_lin_scale"] = s["lin_scale"]
    out["_ang_scale"] = s["ang_scale"]
    return out


def add_drift_columns(cols: dict[str, np.ndarray]) -> None:
    """Drift from the run's first sample of the CoM and the momenta, in place; relative drifts use the
    run's peak momentum scales (removed from ``cols`` afterwards)."""
    lin = cols.pop("_lin_scale")
    ang = cols.pop("_ang_scale")
    n = len(cols["com_x_m"])
    if n == 0:
        for c in DRIFT_COLUMNS:
            cols[c] = np.zeros(0)
        return

    def drift(prefix, suffix=""):
        x = np.stack([cols[f"{prefix}{a}{suffix}"] for a in XYZ], axis=1)
        return np.linalg.norm(x - x[0], axis=1)

    cols["com_drift_m"] = drift("com_", "_m")
    cols["linear_momentum_drift"] = drift("linear_momentum_")
    cols["angular_momentum_drift"] = drift("angular_momentum_")
    lin_scale, ang_scale = float(np.max(lin)), float(np.max(ang))
    cols["linear_momentum_drift_rel"] = cols["linear_momentum_drift"] / lin_scale if lin_scale > 0 else np.zeros(n)
    cols["angular_momentum_drift_rel"] = cols["angular_momentum_drift"] / ang_scale if ang_scale > 0 else np.zeros(n)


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
