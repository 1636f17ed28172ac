"""A run judged by its mission's claims (:class:`harness.mission.claims.Claims`, recorded in run.json).

:func:`evaluate_claims` gives one row per claim, engine and stage (claim, bound, engine, stage, value,
passed), used by the report, :mod:`harness.testing`, ``msr-harness check`` and sweeps.  ``stage`` is
the stage the value comes from: where a maximum occurs, or the stage whose end is checked; "all" for
an engine that did not complete.
"""
from __future__ import annotations

import pandas as pd

from harness.mission.claims import Claims

ATTITUDE = "max base attitude (deg)"
COMPLETED = "run completed"


def claims_of(result) -> Claims:
    """The claims recorded with a run (run.json ``claims``; the default claims if none were)."""
    return Claims.from_dict(result.info.get("claims"))


def _stage_rows(summary: pd.DataFrame, engine: str) -> pd.DataFrame:
    return summary[(summary["engine"] == engine) & (summary["stage"].astype(str) != "all")]


def evaluate_claims(result, claims: Claims | None = None) -> list[dict]:
    claims = claims or claims_of(result)
    out = []
    summary = result.summary
    for engine in result.engines:
        whole = summary[(summary["engine"] == engine) & (summary["stage"].astype(str) == "all")]
        if not whole.empty and whole["status"].iloc[0] != "ok":  # before the stage rows: it may have none
            out.append(dict(claim=COMPLETED, bound="ok", engine=engine, stage="all", value=whole["status"].iloc[0],
                            passed=False))
            continue
        rows = _stage_rows(summary, engine)
        if rows.empty:
            out.append(dict(claim=COMPLETED, bound="ok", engine=engine, stage="all", value="no stage rows", passed=False))
            continue
        if claims.max_base_attitude_deg is not None:
            col = rows["max_base_attitude_deg"].astype(float)
            att = float(col.max())
            stage = str(rows.loc[col.idxmax(), "stage"]) if col.notna().any() else "all"
            out.append(dict(claim=ATTITUDE, bound=f"<= {claims.max_base_attitude_deg:g}", engine=engine, stage=stage,
                            value=att, passed=att <= claims.max_base_attitude_deg))
        if claims.final_base_rate_deg_s is not None:
            for _, r in rows.iterrows():
                rate = float(r["final_base_rate_deg_s"])
                out.append(dict(claim=f"base rate at end of stage {r['stage']} (deg/s)",
                                bound=f"<= {claims.final_base_rate_deg_s:g}", engine=engine, stage=str(r["stage"]),
                                value=rate, passed=rate <= claims.final_base_rate_deg_s))
        if claims.momentum_drift_rel is not None:
            drifts = rows[["max_linear_momentum_drift_rel", "max_angular_momentum_drift_rel"]].astype(float).max(axis=1)
            drift = float(drifts.max())
            stage = str(rows.loc[drifts.idxmax(), "stage"]) if drifts.notna().any() else "all"
            out.append(dict(claim="momentum conserved (max relative drift)", bound=f"< {claims.momentum_drift_rel:g}",
                            engine=engine, stage=stage, value=drift, passed=drift < claims.momentum_drift_rel))
        for key, label, bound, unit in (("peak_joint_power_W", "peak joint power", claims.max_joint_power_W, "W"),
                                        ("peak_joint_rate_deg_s", "peak joint rate", claims.max_joint_rate_deg_s,
                                         "deg/s")):
            if bound is None:
                continue
            col = rows[key].astype(float) if key in rows.columns else None
            if col is None or not col.notna().any():
                out.append(dict(claim=f"{label} ({unit})", bound=f"<= {bound:g}", engine=engine, stage="all",
                                value="not recorded", passed=False))
                continue
            v = float(col.max())
            out.append(dict(claim=f"{label} ({unit})", bound=f"<= {bound:g}", engine=engine,
                            stage=str(rows.loc[col.idxmax(), "stage"]), value=v, passed=v <= bound))
        for bound in claims.columns:
            if bound.column not in rows.columns:
                out.append(dict(claim=f"{bound.column} (every stage)", bound=bound.text, engine=engine, stage="all",
                                value="no such column", passed=False))
                continue
            for _, r in rows.iterrows():
                v = float(r[bound.column])
                out.append(dict(claim=f"{bound.column} in stage {r['stage']}", bound=bound.text, engine=engine,
                                stage=str(r["stage"]), value=v, passed=bound.holds(v)))
    return out


def failed_claims_text(rows: list[dict]) -> str:
    """One clause per failed claim: engine, stage, claim, value and bound."""
    bad = [c for c in rows if not c["passed"]]
    return "; ".join(
        f"{c['engine']} stage {c['stage']}: {c['claim']} = {c['value']:.6g} (claimed {c['bound']})"
        if isinstance(c["value"], float) else f"{c['engine']}: {c['claim']} = {c['value']} (claimed {c['bound']})"
        for c in bad)
