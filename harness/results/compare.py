"""Cross-validation of a run against versioned tolerances: loading the tolerance file, the
engine-versus-reference table, the pairwise agreement matrix, and :func:`check`.

Tolerance file (``scenarios/tolerances.toml``)::

    schema_version = 1
    dt = 0.001                      # s: the engine time step the tolerances were set at
    [engines.rw.attitude_error_deg]
    tol = 1e-6                      # allowed value, per stage
    reason = "RK4 (order 4) ..."    # required: why this number
    provisional = false             # optional: true until measured dt-convergence sets it

Every metric is a column of ``summary.csv`` and is checked on every stage row:

* *error* columns (``attitude_error_deg``, ``final_attitude_error_deg``, ``torque_error_Nm``,
  ``torque_error_rel``) are already differences from the reference: ``value <= tol``;
* *drift* columns (``max_com_drift_m``, ``max_*_momentum_drift[_rel]``) are the engine's own
  conservation error (the reference's is ~1e-16): ``value <= tol``;
* any other numeric column (e.g. ``final_base_rate_deg_s``): ``|engine - reference| <= tol``.

Bad files end in one :class:`ToleranceError` line naming the file and the field (a
:class:`harness.mission.scenario.ScenarioError`, so the CLI prints it and exits 2).
"""
from __future__ import annotations

import itertools
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from harness.errors import ScenarioError, is_file
from harness.resources import TOLERANCES, shipped
from harness.results.summary import SUMMARY_COLUMNS

SCHEMA_VERSION = 1
REFERENCE = "reference"
DEFAULT_TOLERANCES = shipped(TOLERANCES)

ERROR_METRICS = ("attitude_error_deg", "final_attitude_error_deg", "torque_error_Nm", "torque_error_rel")
DRIFT_METRICS = ("max_com_drift_m", "max_linear_momentum_drift", "max_angular_momentum_drift",
                 "max_linear_momentum_drift_rel", "max_angular_momentum_drift_rel")
_NON_METRIC = {"engine", "stage", "status", "message", "dt", "steps", "wall_time_s"}
_PEAK_TAU = re.compile(r"^peak_abs_tau_.+_Nm$")
_PER_JOINT = re.compile(r"^peak_abs_(tau_.+_Nm|power_.+_W|rate_.+_deg_s)$")

#: metrics of the agreement matrix (summary columns compared between every pair of engines)
PAIR_METRICS = ("max_base_attitude_deg", "final_base_attitude_deg", "final_base_rate_deg_s", "peak_abs_torque_Nm",
                "max_linear_momentum_drift_rel", "max_angular_momentum_drift_rel")

UNITS = {"deg": "deg", "deg_s": "deg/s", "Nm": "N m", "rel": "", "m": "m"}


def metric_unit(metric: str) -> str:
    for suffix, unit in UNITS.items():
        if metric.endswith("_" + suffix):
            return unit
    return ""


def metric_kind(metric: str) -> str:
    """'error' (already vs reference), 'drift' (own conservation error) or 'difference' (|e - ref|)."""
    if metric in ERROR_METRICS:
        return "error"
    if metric in DRIFT_METRICS:
        return "drift"
    return "difference"


def is_metric(metric: str) -> bool:
    return (metric in SUMMARY_COLUMNS and metric not in _NON_METRIC) or bool(_PER_JOINT.match(metric))


class ToleranceError(ScenarioError):
    """A bad tolerance file: ``FILE: field: what is wrong``."""


@dataclass(frozen=True)
class Tolerance:
    engine: str
    metric: str
    tol: float
    reason: str
    provisional: bool = False


@dataclass
class Tolerances:
    path: Path
    schema_version: int
    dt: float
    description: str = ""
    engines: dict = field(default_factory=dict)  # engine -> {metric: Tolerance}

    def get(self, engine: str, metric: str) -> Tolerance | None:
        return self.engines.get(engine, {}).get(metric)

    def metrics(self, engine: str) -> list[str]:
        return list(self.engines.get(engine, {}))


def default_tolerances_path(result=None) -> Path:
    """The tolerance file to use when none is given: ``tolerances.toml`` beside the run's scenario
    file (run.json records its absolute path) when there is one, else the shipped
    ``scenarios/tolerances.toml`` (package data, found from any directory)."""
    scenario = (getattr(result, "info", None) or {}).get("scenario", {}).get("path") if result is not None else None
    if scenario:
        beside = Path(scenario).parent / TOLERANCES
        if is_file(beside):
            return beside
    return DEFAULT_TOLERANCES


def load_tolerances(path=None, result=None) -> Tolerances:
    """Read and validate a tolerance file (default: :func:`default_tolerances_path`)."""
    path = Path(path) if path is not None else default_tolerances_path(result)
    if not is_file(path):
        raise ToleranceError(path, "file", "not found" if not os.path.exists(path) else "not a file")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ToleranceError(path, "toml", str(exc).splitlines()[0]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ToleranceError(path, "file", str(exc).splitlines()[0]) from None

    def fail(name, message):
        raise ToleranceError(path, name, message)

    def number(table, key, name, positive=False):
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            fail(name, f"expected a finite number, got {v!r}")
        if positive and not v > 0:
            fail(name, f"must be positive, got {v!r}")
        if v < 0:
            fail(name, f"must not be negative, got {v!r}")
        return float(v)

    for key in data:
        if key not in ("schema_version", "dt", "description", "engines"):
            fail(key, "unknown field")
    for key in ("schema_version", "dt", "engines"):
        if key not in data:
            fail(key, "missing required field")
    version = data["schema_version"]
    if isinstance(version, bool) or not isinstance(version, int):
        fail("schema_version", f"expected an integer, got {version!r}")
    if version != SCHEMA_VERSION:
        fail("schema_version", f"unsupported version {version} (this harness reads version {SCHEMA_VERSION})")
    dt = number(data, "dt", "dt", positive=True)
    description = data.get("description", "")
    if not isinstance(description, str):
        fail("description", "expected a string")
    engines_t = data["engines"]
    if not isinstance(engines_t, dict) or not engines_t:
        fail("engines", "expected a non-empty table of engines")
    from adapters.registry import ENGINES

    engines = {}
    for engine, metrics in engines_t.items():
        ename = f"engines.{engine}"
        if engine not in ENGINES:
            fail(ename, f"unknown engine (known: {', '.join(ENGINES)})")
        if not isinstance(metrics, dict) or not metrics:
            fail(ename, "expected a non-empty table of metrics")
        engines[engine] = {}
        for metric, entry in metrics.items():
            mname = f"{ename}.{metric}"
            if not is_metric(metric):
                fail(mname, "unknown metric (a numeric column of summary.csv, e.g. attitude_error_deg, torque_error_rel)")
            if not isinstance(entry, dict):
                fail(mname, "expected a table with tol and reason")
            for key in entry:
                if key not in ("tol", "reason", "provisional"):
                    fail(f"{mname}.{key}", "unknown field")
            if "tol" not in entry:
                fail(f"{mname}.tol", "missing required field")
            tol = number(entry, "tol", f"{mname}.tol")
            reason = entry.get("reason")
            if not isinstance(reason, str) or not reason.strip():
                fail(f"{mname}.reason", "missing: every tolerance needs its reason")
            provisional = entry.get("provisional", False)
            if not isinstance(provisional, bool):
                fail(f"{mname}.provisional", f"expected true or false, got {provisional!r}")
            engines[engine][metric] = Tolerance(engine, metric, tol, reason.strip(), provisional)
    return Tolerances(path=path, schema_version=version, dt=dt, description=description, engines=engines)


# ----------------------------------------------------------------------------------------------


def _stage_rows(summary: pd.DataFrame, engine: str) -> pd.DataFrame:
    rows = summary[(summary["engine"] == engine) & (summary["stage"].astype(str) != "all")]
    return rows.set_index(rows["stage"].astype(str))


def engine_status(result, engine: str) -> tuple[str, str]:
    df = result.summary
    whole = df[(df["engine"] == engine) & (df["stage"].astype(str) == "all")]
    if whole.empty:
        return "missing", "no summary row"
    r = whole.iloc[0]
    msg = r.get("message", "")
    return str(r["status"]), ("" if not isinstance(msg, str) else msg)


def _value(rows: pd.DataFrame, stage: str, metric: str) -> float:
    if stage not in rows.index or metric not in rows.columns:
        return math.nan
    v = rows.loc[stage, metric]
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _no_joint_torques(metric: str, engine_rows: pd.DataFrame, ref_rows: pd.DataFrame, stage: str) -> bool:
    """Whether ``metric`` is a torque metric of a stage where neither the engine nor the reference has
    any joint torque (every module stowed: a torque error is not applicable, not unmeasured)."""
    if "torque" not in metric and not _PEAK_TAU.match(metric):
        return False
    return not ref_rows.empty and all(not math.isfinite(_value(rows, stage, "peak_abs_torque_Nm"))
                                      for rows in (engine_rows, ref_rows))


def reference_comparison(result, tolerances: Tolerances) -> pd.DataFrame:
    """One row per engine, stage and tolerance metric: measured value, tolerance, passed.

    Columns: engine, stage, metric, kind, value, tol, passed, reason, provisional, note.
    """
    summary = result.summary
    ref = _stage_rows(summary, REFERENCE)
    rows = []
    for engine in result.engines:
        status, _ = engine_status(result, engine)
        if status != "ok":
            continue
        er = _stage_rows(summary, engine)
        for metric in tolerances.metrics(engine):
            t = tolerances.get(engine, metric)
            kind = metric_kind(metric)
            for stage in er.index:
                note = ""
                if metric not in summary.columns:
                    value, note = math.nan, "column missing from summary.csv"
                elif kind == "difference":
                    value = abs(_value(er, stage, metric) - _value(ref, stage, metric))
                    if ref.empty:
                        note = "no reference in this run"
                else:
                    value = _value(er, stage, metric)
                    if kind == "error" and ref.empty:
                        note = "no reference in this run"
                passed = bool(math.isfinite(value) and value <= t.tol)
                if not math.isfinite(value) and not note and _no_joint_torques(metric, er, ref, stage):
                    passed, note = True, "no free joint in this stage: no torque to compare"
                if not math.isfinite(value) and not note:
                    note = "not measured (NaN)"
                rows.append(dict(engine=engine, stage=stage, metric=metric, kind=kind, value=value, tol=t.tol,
                                 passed=passed, reason=t.reason, provisional=t.provisional, note=note))
    cols = ["engine", "stage", "metric", "kind", "value", "tol", "passed", "reason", "provisional", "note"]
    return pd.DataFrame(rows, columns=cols)


def _bound(tolerances: Tolerances | None, engine: str, metric: str, ref_rows: pd.DataFrame, stage: str) -> float | None:
    """A bound on |engine value - reference value| of summary column ``metric`` at ``stage``.

    Derived from the engine's tolerances: an explicit entry for the metric; for the attitude columns
    the attitude error (|angle(R_e) - angle(R_ref)| <= angle(R_e R_ref^T)); for the peak torque the
    torque error (in N m, or relative times the reference's peak); for drifts the drift tolerance.
    """
    if tolerances is None:
        return None
    if engine == REFERENCE and metric_kind(metric) != "drift":
        return 0.0
    t = tolerances.get(engine, metric)
    if t is not None:
        return t.tol
    if metric in ("max_base_attitude_deg", "final_base_attitude_deg"):
        t = tolerances.get(engine, "attitude_error_deg")
        return t.tol if t is not None else None
    if metric == "peak_abs_torque_Nm" or _PEAK_TAU.match(metric):
        t = tolerances.get(engine, "torque_error_Nm")
        if t is not None:
            return t.tol
        t = tolerances.get(engine, "torque_error_rel")
        peak = _value(ref_rows, stage, "peak_abs_torque_Nm")
        if t is not None and math.isfinite(peak):
            return t.tol * peak
    return None


def agreement_matrix(result, tolerances: Tolerances | None = None, metrics=PAIR_METRICS) -> pd.DataFrame:
    """For each metric and each pair of engines that completed: the maximum |difference| over stages.

    The pair's tolerance at a stage is the sum of the two engines' bounds on their difference from
    the reference (triangle inequality), or for drifts (values in [0, tol]) the larger of the two
    drift tolerances.  ``ratio`` is the largest difference/tolerance over stages (``passed`` is
    ``ratio <= 1``); with no tolerance for one of the engines, ``tol`` and ``ratio`` are NaN and
    ``passed`` is None.  Columns: metric, engine_a, engine_b, max_diff, stage, tol, ratio, passed.
    """
    summary = result.summary
    ok = [e for e in result.engines if engine_status(result, e)[0] == "ok"]
    ref = _stage_rows(summary, REFERENCE)
    per_engine = {e: _stage_rows(summary, e) for e in ok}  # once per engine, not per metric and pair
    rows = []
    for metric in metrics:
        if metric not in summary.columns:
            continue
        drift = metric_kind(metric) == "drift"
        for a, b in itertools.combinations(ok, 2):
            ra, rb = per_engine[a], per_engine[b]
            best = None
            for stage in ra.index:
                va, vb = _value(ra, stage, metric), _value(rb, stage, metric)
                diff = abs(va - vb) if math.isfinite(va) and math.isfinite(vb) else math.nan
                ta, tb = _bound(tolerances, a, metric, ref, stage), _bound(tolerances, b, metric, ref, stage)
                tol = None if ta is None or tb is None else (max(ta, tb) if drift else ta + tb)
                if tol is None:
                    ratio = None
                elif not math.isfinite(diff):
                    ratio = math.inf
                else:
                    ratio = diff / tol if tol > 0 else (0.0 if diff == 0 else math.inf)
                key = (ratio if ratio is not None else -1.0, diff if math.isfinite(diff) else math.inf)
                if best is None or key > best[0]:
                    best = (key, dict(metric=metric, engine_a=a, engine_b=b, stage=stage, tol=tol, ratio=ratio))
            if best is None:
                continue
            row = best[1]
            diffs = [abs(_value(ra, s, metric) - _value(rb, s, metric)) for s in ra.index]
            row["max_diff"] = max(diffs) if diffs and all(math.isfinite(d) for d in diffs) else math.nan
            row["passed"] = None if row["ratio"] is None else bool(row["ratio"] <= 1.0)
            row["tol"] = math.nan if row["tol"] is None else row["tol"]
            row["ratio"] = math.nan if row["ratio"] is None else row["ratio"]
            rows.append(row)
    cols = ["metric", "engine_a", "engine_b", "max_diff", "stage", "tol", "ratio", "passed"]
    df = pd.DataFrame(rows, columns=cols)
    df["passed"] = df["passed"].astype(object)
    return df


# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Violation:
    engine: str
    stage: str
    metric: str
    value: object
    tol: object
    note: str = ""

    def __str__(self) -> str:
        if self.metric == "status":
            return f"{self.engine}: status {self.value} (expected ok){': ' + self.note if self.note else ''}"
        if self.metric == "tolerances":
            return f"{self.engine}: {self.note}"
        unit = metric_unit(self.metric)
        unit = f" {unit}" if unit else ""
        v = f"{self.value:.6g}" if isinstance(self.value, float) else str(self.value)
        line = f"{self.engine} stage {self.stage}: {self.metric} = {v}{unit} > tolerance {self.tol:g}{unit}"
        return line + (f" ({self.note})" if self.note else "")


def check(result, tolerances: Tolerances) -> list[Violation]:
    """Every breach of ``tolerances`` in ``result``: engines that did not finish, engines without
    tolerances, and each (engine, stage, metric) whose measured value exceeds its tolerance."""
    out = []
    for engine in result.engines:
        status, message = engine_status(result, engine)
        if status != "ok":
            out.append(Violation(engine, "all", "status", status, "ok", message))
        elif not tolerances.metrics(engine):
            out.append(Violation(engine, "all", "tolerances", math.nan, math.nan,
                                 f"no tolerances for this engine in {tolerances.path}"))
    table = reference_comparison(result, tolerances)
    for r in table[~table["passed"]].itertuples(index=False):
        out.append(Violation(r.engine, r.stage, r.metric, float(r.value), float(r.tol), r.note))
    return out


def dt_note(result, tolerances: Tolerances) -> str | None:
    """A warning when the run's time step is coarser than the one the tolerances were set at."""
    dt = result.info.get("settings", {}).get("dt")
    if isinstance(dt, (int, float)) and dt > tolerances.dt * (1 + 1e-9):
        return (f"note: this run used dt = {dt:g} s, coarser than the dt = {tolerances.dt:g} s the tolerances in "
                f"{tolerances.path} were set at; first-order engines' errors grow with dt")
    return None
