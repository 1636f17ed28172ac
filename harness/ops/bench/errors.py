"""A run's errors versus the reference run of the same case, from the runs' timeseries columns.

Rows are matched on (stage, t, side): both runs sample the same plan at the same output rate, so
their rows coincide.  The base attitude error is the rotation angle between the base quaternions
(``base_qw..qz``); torque errors are relative to the reference's peak joint torque (``tau_*``;
locked joints, NaN in the columns, are left out).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.model.metrics import orientation_difference_deg

AGREE_ATTITUDE_REL = 0.05  # of the reference's base attitude excursion
AGREE_ATTITUDE_ABS_DEG = 1e-6  # floor, for cases whose base barely turns
AGREE_TORQUE_REL = 0.05  # of the reference's peak joint torque

ERROR_KEYS = ("attitude_error_deg", "max_attitude_error_deg", "torque_error_rel", "peak_torque_error_rel")
QUAT_COLUMNS = ("base_qw", "base_qx", "base_qy", "base_qz")


@dataclass(frozen=True)
class ReferenceScales:
    attitude_deg: float  # the reference base's attitude excursion over the case (deg)
    torque: float  # the reference's peak |tau| (N m, or N for a prismatic joint)


def _tau_columns(columns: dict) -> list[str]:
    return [c for c in columns if c.startswith("tau_")]


def _peak(a: np.ndarray) -> float:
    a = np.abs(a[np.isfinite(a)])
    return float(a.max()) if a.size else float("nan")


def reference_scales(ref) -> ReferenceScales:
    """Scales of a reference :class:`~harness.sim.runner.EngineRun` (NaN without rows)."""
    cols = ref.columns
    if not ref.n_rows:
        return ReferenceScales(float("nan"), float("nan"))
    att = np.asarray(cols["base_attitude_deg"], dtype=float)
    taus = _tau_columns(cols)
    tau = np.column_stack([cols[c] for c in taus]).astype(float) if taus else np.zeros((0, 0))
    return ReferenceScales(float(np.nanmax(att)), _peak(tau))


def run_errors(run, ref) -> dict:
    """Errors of a completed run versus a completed reference run on their common rows (NaN else)."""
    out = dict.fromkeys(ERROR_KEYS, float("nan"))
    if ref is None or run.status != "ok" or not run.completed or ref.status != "ok" or not ref.completed:
        return out
    index = {k: i for i, k in enumerate(_keys(ref.columns))}
    pairs = [(i, index[k]) for i, k in enumerate(_keys(run.columns)) if k in index]
    if not pairs:
        return out
    ia, ib = (np.array(v) for v in zip(*pairs))
    qa = np.column_stack([run.columns[c] for c in QUAT_COLUMNS])[ia]
    qb = np.column_stack([ref.columns[c] for c in QUAT_COLUMNS])[ib]
    att = orientation_difference_deg(qa, qb)
    out["attitude_error_deg"] = float(att[-1])
    out["max_attitude_error_deg"] = float(att.max())
    taus = [c for c in _tau_columns(ref.columns) if c in run.columns]
    scale = reference_scales(ref).torque
    if taus and np.isfinite(scale) and scale > 0:
        ta = np.column_stack([run.columns[c] for c in taus]).astype(float)[ia]
        tb = np.column_stack([ref.columns[c] for c in taus]).astype(float)[ib]
        out["torque_error_rel"] = _peak(ta - tb) / scale
        out["peak_torque_error_rel"] = abs(_peak(ta) - _peak(tb)) / scale
    return out


def _keys(columns: dict) -> list[tuple]:
    return list(zip(np.asarray(columns["stage"]).tolist(), np.round(np.asarray(columns["t"], dtype=float), 9).tolist(),
                    list(columns["side"])))


def agreement(err: dict, attitude_scale_deg: float) -> str:
    """'' if the run agrees with the reference within the sane bounds, else the reason.

    ``attitude_scale_deg``: the reference's base attitude excursion over the same run."""
    bound = max(AGREE_ATTITUDE_REL * attitude_scale_deg, AGREE_ATTITUDE_ABS_DEG)
    reasons = []
    if np.isfinite(err["max_attitude_error_deg"]) and err["max_attitude_error_deg"] > bound:
        reasons.append(f"base attitude off the reference by {err['max_attitude_error_deg']:.3g} deg "
                       f"(> {bound:.3g} deg = {AGREE_ATTITUDE_REL:g} of its {attitude_scale_deg:.3g} deg excursion)")
    if np.isfinite(err["torque_error_rel"]) and err["torque_error_rel"] > AGREE_TORQUE_REL:
        reasons.append(f"joint torques off by {err['torque_error_rel']:.3g} of the peak (> {AGREE_TORQUE_REL:g})")
    return "; ".join(reasons)
