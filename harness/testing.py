"""Assertion helpers for users' tests (and the project's own): engines agree, the mission's claims hold.

Each raises ``AssertionError`` whose message names the engine(s), the stage, both values and the
tolerance.
"""
from __future__ import annotations

import itertools
import math

import pandas as pd

from harness.mission.claims import PAPER_FINAL_RATE_DEG_S, PAPER_MAX_ATTITUDE_DEG  # noqa: F401 (public names)
from harness.results.claims import evaluate_claims, failed_claims_text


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


def mission_claims(result) -> list[dict]:
    """The mission's claims (its scenario's ``[claims]``; the paper mission states the paper's)
    evaluated per engine: dicts (claim, bound, engine, stage, value, passed).  ``stage`` is the stage
    the value comes from (where the maximum occurs, or the stage whose end is checked; "all" for an
    engine that did not complete)."""
    return evaluate_claims(result)


paper_claims = mission_claims


def assert_claims(result, engines=None) -> None:
    """Every claim of the mission holds for ``engines`` (default: all); the message names engine,
    stage, the measured value and the claimed bound."""
    claims = [c for c in mission_claims(result) if engines is None or c["engine"] in engines]
    if any(not c["passed"] for c in claims):
        raise AssertionError("claims fail: " + failed_claims_text(claims))


assert_paper_claims = assert_claims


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
