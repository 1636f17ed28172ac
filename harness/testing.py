"""Assertion helpers for users' tests (and the project's own): engines agree, paper claims hold.

Each raises ``AssertionError`` whose message names the engine(s), the stage, both values and the
tolerance.
"""
from __future__ import annotations

import itertools
import math

import pandas as pd

PAPER_MAX_ATTITUDE_DEG = 0.32
PAPER_FINAL_RATE_DEG_S = 0.05


def _stage_rows(result, engine: str) -> pd.DataFrame:
    df = result.summary
    rows = df[(df["engine"] == engine) & (df["stage"].astype(str) != "all")]
    if rows.empty:
        raise AssertionError(f"engine {engine!r} has no stage rows in this run (engines: {', '.join(result.engines)})")
    return rows


def assert_engines_agree(result, metric: str, engines=None, tol: float = 0.0) -> None:
    """Every pair of ``engines`` agrees on summary column ``metric`` stage by stage within ``tol``."""
    if metric not in result.summary.columns:
        raise AssertionError(f"unknown summary metric {metric!r}")
    engines = list(engines or result.engines)
    failures = []
    for a, b in itertools.combinations(engines, 2):
        ra, rb = _stage_rows(result, a), _stage_rows(result, b)
        for s in ra["stage"]:
            if s not in set(rb["stage"]):
                failures.append(f"stage {s}: {b} has no row")
                continue
            va = float(ra[ra["stage"] == s][metric].iloc[0])
            vb = float(rb[rb["stage"] == s][metric].iloc[0])
            if not (math.isfinite(va) and math.isfinite(vb)) or abs(va - vb) > tol:
                failures.append(f"{metric} stage {s}: {a} = {va:.9g}, {b} = {vb:.9g}, |diff| = {abs(va - vb):.3g} > tol {tol:g}")
    if failures:
        raise AssertionError("engines disagree: " + "; ".join(failures))


def paper_claims(result) -> list[dict]:
    """The paper's claims evaluated per engine: list of dicts (claim, paper, engine, stage, value, passed).

    ``stage`` is the stage the value comes from (where the maximum occurs, or the stage whose end is
    checked; "all" for an engine that did not complete).
    """
    out = []
    for engine in result.engines:
        whole = result.summary[(result.summary["engine"] == engine) & (result.summary["stage"].astype(str) == "all")]
        if not whole.empty and whole["status"].iloc[0] != "ok":  # before the stage rows: it may have none
            out.append(dict(claim="run completed", paper="ok", engine=engine, stage="all", value=whole["status"].iloc[0],
                            passed=False))
            continue
        rows = _stage_rows(result, engine)
        att_col = rows["max_base_attitude_deg"].astype(float)
        att = float(att_col.max())
        att_stage = str(rows.loc[att_col.idxmax(), "stage"]) if att_col.notna().any() else "all"
        out.append(dict(claim="max base attitude (deg)", paper=f"<= {PAPER_MAX_ATTITUDE_DEG}", engine=engine,
                        stage=att_stage, value=att, passed=att <= PAPER_MAX_ATTITUDE_DEG))
        for _, r in rows.iterrows():
            rate = float(r["final_base_rate_deg_s"])
            out.append(dict(claim=f"base rate at end of stage {r['stage']} (deg/s)", paper=f"<= {PAPER_FINAL_RATE_DEG_S}",
                            engine=engine, stage=str(r["stage"]), value=rate, passed=rate <= PAPER_FINAL_RATE_DEG_S))
        drifts = rows[["max_linear_momentum_drift_rel", "max_angular_momentum_drift_rel"]].astype(float).max(axis=1)
        drift = float(drifts.max())
        drift_stage = str(rows.loc[drifts.idxmax(), "stage"]) if drifts.notna().any() else "all"
        out.append(dict(claim="momentum conserved (max relative drift)", paper="conserved (< 1e-6)", engine=engine,
                        stage=drift_stage, value=drift, passed=drift < 1e-6))
    return out


def assert_paper_claims(result, engines=None) -> None:
    """Every paper claim holds for ``engines`` (default: all); the message names engine, stage, the
    measured value and the paper's bound."""
    claims = [c for c in paper_claims(result) if engines is None or c["engine"] in engines]
    bad = [c for c in claims if not c["passed"]]
    if bad:
        raise AssertionError("paper claims fail: " + "; ".join(
            f"{c['engine']} stage {c['stage']}: {c['claim']} = {c['value']:.6g} (paper {c['paper']})"
            if isinstance(c["value"], float) else f"{c['engine']}: {c['claim']} = {c['value']} (paper {c['paper']})"
            for c in bad))


def assert_within_tolerances(result, tolerances=None) -> None:
    """Every engine of ``result`` completed and is within ``tolerances`` of the reference.

    ``tolerances``: a :class:`harness.results.compare.Tolerances`, a path, or None for the project's
    ``scenarios/tolerances.toml``.  The message has one clause per violation (engine, stage, metric,
    measured value, tolerance), as ``msr-harness check`` prints them.
    """
    from harness.results.compare import Tolerances, check, load_tolerances

    tol = tolerances if isinstance(tolerances, Tolerances) else load_tolerances(tolerances)
    violations = check(result, tol)
    if violations:
        raise AssertionError(f"{len(violations)} tolerance violation(s) of {tol.path}: " + "; ".join(map(str, violations)))
