"""Per-engine, per-stage summary of a run (the rows of summary.csv), computed from the time series."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from harness.model.metrics import orientation_difference_deg

SUMMARY_COLUMNS = [
    "engine", "stage", "status", "message", "dt", "steps", "wall_time_s",
    "max_base_attitude_deg", "final_base_attitude_deg", "final_base_rate_deg_s", "max_base_rate_deg_s",
    "max_com_drift_m", "max_linear_momentum_drift", "max_angular_momentum_drift",
    "max_linear_momentum_drift_rel", "max_angular_momentum_drift_rel", "peak_abs_torque_Nm",
    "peak_joint_power_W", "peak_joint_rate_deg_s",
    "attitude_error_deg", "final_attitude_error_deg", "rate_error_deg_s", "torque_error_Nm", "torque_error_rel",
]


def tau_columns(df: pd.DataFrame) -> list[str]:
    """The joint torque (force) columns ``tau_<joint>``, in the frame's (the plan's joint) order."""
    return [c for c in df.columns if c.startswith("tau_")]


def _peak(values: np.ndarray) -> float:
    """The largest finite |value|; NaN when there is none (no joint, or every joint locked)."""
    finite = np.abs(values[np.isfinite(values)])
    return float(finite.max()) if finite.size else math.nan


#: torques below this (N m) are rounding, not a scale to divide by: far below any motor's resolution
TORQUE_FLOOR_NM = 1e-9
#: a stage's torques below this fraction of the mission's peak are rounding of the mission's scale
TORQUE_FLOOR_REL = 1e-6


def _relative(err: float, peak: float, scale: float) -> float:
    """``err`` relative to the reference's peak |torque| ``peak`` in the stage, or to
    TORQUE_FLOOR_REL times the mission's reference peak ``scale``, or to TORQUE_FLOOR_NM, whichever
    is largest: a stage without joint motion (its torques zero, or rounding noise) has no scale of its
    own."""
    if not math.isfinite(err):
        return math.nan
    floor = max(peak if math.isfinite(peak) else 0.0, TORQUE_FLOOR_REL * scale if math.isfinite(scale) else 0.0,
                TORQUE_FLOOR_NM)
    return err / floor


def _errors_vs_reference(ts: pd.DataFrame, ref: pd.DataFrame | None, scale: float = math.nan):
    if ref is None or ref.empty or ts.empty:
        return np.nan, np.nan, np.nan, np.nan, np.nan
    key = ["stage", "t", "side"]
    a = ts.assign(t=ts["t"].round(9))
    b = ref.assign(t=ref["t"].round(9))
    merged = a.merge(b, on=key, suffixes=("", "_ref"))
    if merged.empty:
        return np.nan, np.nan, np.nan, np.nan, np.nan
    qa = merged[["base_qw", "base_qx", "base_qy", "base_qz"]].to_numpy()
    qb = merged[["base_qw_ref", "base_qx_ref", "base_qy_ref", "base_qz_ref"]].to_numpy()
    att = orientation_difference_deg(qa, qb)
    last = merged["t"].idxmax()
    taus = tau_columns(ts)
    d = np.abs(merged[taus].to_numpy() - merged[[c + "_ref" for c in taus]].to_numpy())
    ref_peak = _peak(merged[[c + "_ref" for c in taus]].to_numpy())
    tau_err = float(np.nanmax(d)) if d.size and np.any(np.isfinite(d)) else np.nan
    w = [f"base_w{a}_deg_s" for a in "xyz"]
    rate_err = float(np.max(np.linalg.norm(merged[w].to_numpy() - merged[[c + "_ref" for c in w]].to_numpy(), axis=1)))
    return (float(att.max()), float(att[merged.index.get_loc(last)]), tau_err,
            _relative(tau_err, float(ref_peak), scale), rate_err)


def _stats(ts: pd.DataFrame) -> dict:
    taus = tau_columns(ts)
    out = {
        "max_base_attitude_deg": ts["base_attitude_deg"].max(),
        "final_base_attitude_deg": ts["base_attitude_deg"].iloc[-1],
        "final_base_rate_deg_s": ts["base_rate_deg_s"].iloc[-1],
        "max_base_rate_deg_s": ts["base_rate_deg_s"].max(),
        "max_com_drift_m": ts["com_drift_m"].max(),
        "max_linear_momentum_drift": ts["linear_momentum_drift"].max(),
        "max_angular_momentum_drift": ts["angular_momentum_drift"].max(),
        "max_linear_momentum_drift_rel": ts["linear_momentum_drift_rel"].max(),
        "max_angular_momentum_drift_rel": ts["angular_momentum_drift_rel"].max(),
        "peak_abs_torque_Nm": _peak(ts[taus].to_numpy()),
    }
    powers, rates = [], []
    for c in taus:
        v = ts[c].abs()
        out[f"peak_abs_{c}_Nm"] = v.max() if v.notna().any() else np.nan
        joint = c[4:]
        rate_col = next((r for r in (f"qd_{joint}_deg_s", f"qd_{joint}_m_s") if r in ts.columns), None)
        if rate_col is None:
            continue
        qd = ts[rate_col].to_numpy(dtype=float)
        si = np.radians(qd) if rate_col.endswith("_deg_s") else qd  # rad/s or m/s
        p = np.abs(ts[c].to_numpy(dtype=float) * si)  # mechanical power at the joint, W
        out[f"peak_abs_power_{joint}_W"] = np.nanmax(p) if np.any(np.isfinite(p)) else np.nan
        powers.append(out[f"peak_abs_power_{joint}_W"])
        if rate_col.endswith("_deg_s"):
            out[f"peak_abs_rate_{joint}_deg_s"] = float(np.max(np.abs(qd))) if len(qd) else np.nan
            rates.append(out[f"peak_abs_rate_{joint}_deg_s"])
    out["peak_joint_power_W"] = np.nanmax(powers) if np.any(np.isfinite(powers)) else np.nan
    out["peak_joint_rate_deg_s"] = np.nanmax(rates) if np.any(np.isfinite(rates)) else np.nan
    return out


def summarize(timeseries: pd.DataFrame, runs: list) -> pd.DataFrame:
    """One row per engine and stage plus one per engine for the whole mission (stage 'all')."""
    ref = timeseries[timeseries["engine"] == "reference"] if not timeseries.empty else None
    ref_taus = tau_columns(ref) if ref is not None else []
    scale = _peak(ref[ref_taus].to_numpy()) if ref is not None else math.nan
    rows = []
    for run in runs:
        ts_e = timeseries[timeseries["engine"] == run.engine] if not timeseries.empty else timeseries
        stages = sorted(ts_e["stage"].unique()) if len(ts_e) else []
        for s in stages:
            part = ts_e[ts_e["stage"] == s]
            ref_s = ref[ref["stage"] == s] if ref is not None and len(ref) else None
            ok = s - 1 < len(run.stage_steps)
            row = {
                "engine": run.engine,
                "stage": str(s),
                "status": "ok" if ok else run.status,
                "message": "" if ok else run.message,
                "dt": run.dt,
                "steps": run.stage_steps[s - 1] if ok else np.nan,
                "wall_time_s": run.stage_wall_s[s - 1] if ok else np.nan,
            }
            row.update(_stats(part))
            e = _errors_vs_reference(part, ref_s, scale)
            row.update(attitude_error_deg=e[0], final_attitude_error_deg=e[1], torque_error_Nm=e[2], torque_error_rel=e[3],
                       rate_error_deg_s=e[4])
            rows.append(row)
        row = {
            "engine": run.engine,
            "stage": "all",
            "status": run.status,
            "message": run.message,
            "dt": run.dt,
            "steps": run.steps,
            "wall_time_s": run.wall_time_s,
        }
        if len(ts_e):
            row.update(_stats(ts_e))
            e = _errors_vs_reference(ts_e, ref, scale)
            row.update(attitude_error_deg=e[0], final_attitude_error_deg=e[1], torque_error_Nm=e[2], torque_error_rel=e[3],
                       rate_error_deg_s=e[4])
        rows.append(row)
    df = pd.DataFrame(rows)
    cols = SUMMARY_COLUMNS + sorted([c for c in df.columns if c not in SUMMARY_COLUMNS], key=lambda c: (len(c), c))
    for c in cols:
        if c not in df.columns:
            df[c] = np.nan
    return df[cols]
