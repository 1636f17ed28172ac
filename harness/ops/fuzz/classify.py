"""What counts as a finding of a fuzz case, and its one-line classification.

A case's engines are compared with the reference (:func:`harness.results.compare.check` against the
tolerance file); every problem becomes a :class:`Finding` of one kind, in this order of priority:

* ``harness``: a Python exception escaped the harness itself (compiling the plan, running the
  engines, assembling or comparing the result); the kind carries the exception's type and place;
* ``crashed``, ``timeout``, ``diverged``, ``failed``: an engine run's status (killed by a signal or
  exited without a result, over its wall-time limit, non-finite or runaway state, an error raised
  inside the run such as a docking whose faces do not meet);
* ``momentum_jump``: the linear or angular momentum changes across a docking event by more than
  the engine's momentum-drift tolerance, relative to the run's momentum scale (the drift columns'
  scale, so the two are measured alike); the angular momentum is taken about the system's centre
  of mass;
* ``torque``: a joint-torque tolerance breached (``torque_error_Nm``, ``torque_error_rel``);
* ``tolerance``: any other tolerance breached (attitude errors, momentum and CoM drifts, ...).

One finding per kind and engine and case; its line names the worst breach.  Breaches whose value is
NaN (the summary could not measure the metric, e.g. a relative torque error where the reference's
torques are all zero) make one finding per kind for all engines together (``unmeasured``).  The *signature*
(kind and engine, and the exception's place for ``harness``) is what a campaign shrinks once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from harness.results.compare import REFERENCE, check, metric_unit

KINDS = ("harness", "crashed", "timeout", "diverged", "failed", "momentum_jump", "torque", "tolerance")
STATUS_KINDS = ("crashed", "timeout", "diverged", "failed")
TORQUE_METRICS = ("torque_error_Nm", "torque_error_rel")
DESCRIPTIONS = {
    "harness": "a Python exception escaped the harness",
    "crashed": "engine process died (signal or exit without a result)",
    "timeout": "engine over its wall-time limit (hang)",
    "diverged": "non-finite or runaway engine state",
    "failed": "engine run failed with an error",
    "momentum_jump": "momentum jump across a docking event beyond tolerance",
    "torque": "joint torques beyond tolerance versus the reference",
    "tolerance": "beyond tolerance versus the reference",
}


@dataclass(frozen=True)
class Finding:
    kind: str  # one of KINDS
    engine: str  # the engine's label ('' for a harness exception)
    line: str  # one line: what is wrong, with the numbers
    origin: str = ""  # harness exceptions: "Type at file:line"
    ratio: float = math.nan  # worst value / tolerance (tolerance, torque, momentum_jump)
    unmeasured: bool = False  # tolerance, torque: the breached values are NaN (not measured)
    engines: tuple = ()  # the engines showing it (default: ``engine``)

    @property
    def who(self) -> str:
        """The engine, or what else the finding belongs to (for listings)."""
        return self.engine or ("harness" if self.kind == "harness" else "unmeasured")

    @property
    def involved(self) -> tuple:
        return self.engines or ((self.engine,) if self.engine else ())

    @property
    def signature(self) -> str:
        if self.kind == "harness":
            return f"harness:{self.origin}"
        if self.unmeasured:
            return f"{self.kind}:unmeasured"
        return f"{self.kind}:{self.engine}"

    @property
    def slug(self) -> str:
        """A file-name form of the signature."""
        import hashlib

        if self.kind == "harness":
            return f"harness-{hashlib.sha256(self.origin.encode()).hexdigest()[:10]}"
        if self.unmeasured:
            return f"{self.kind}-unmeasured"
        return f"{self.kind}-{''.join(c if c.isalnum() or c in '-_' else '_' for c in self.engine)}"


def priority(finding: Finding, engines: list[str]) -> tuple:
    order = {e: i for i, e in enumerate(engines)}
    return (KINDS.index(finding.kind), finding.unmeasured, order.get(finding.engine, len(order)), finding.engine)


def exception_origin(exc: BaseException) -> str:
    """``Type at file:line`` of the innermost frame an exception was raised in."""
    tb = exc.__traceback__
    where = ""
    while tb is not None:
        where = f"{tb.tb_frame.f_code.co_filename.rsplit('/', 1)[-1]}:{tb.tb_lineno}"
        tb = tb.tb_next
    return f"{type(exc).__name__} at {where}" if where else type(exc).__name__


def harness_finding(stage: str, exc: BaseException) -> Finding:
    msg = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
    return Finding("harness", "", f"harness exception while {stage}: {msg}", exception_origin(exc))


# ---------------------------------------------------------------------------------------------- momentum


def momentum_scales(run) -> tuple[float, float]:
    """The run's linear and angular momentum scales, as its relative drift columns use them."""
    out = []
    for name in ("linear", "angular"):
        d = np.asarray(run.columns.get(f"{name}_momentum_drift", ()), dtype=float)
        r = np.asarray(run.columns.get(f"{name}_momentum_drift_rel", ()), dtype=float)
        ok = np.isfinite(d) & np.isfinite(r) & (r > 0)
        out.append(float(np.median(d[ok] / r[ok])) if ok.any() else math.nan)
    return out[0], out[1]


def event_momentum_jumps(run) -> list[dict]:
    """Per event of a run: stage, relative linear and angular momentum jumps (see the module doc)."""
    lin_scale, ang_scale = momentum_scales(run)
    cols = run.columns
    stage_col = np.asarray(cols.get("stage", ()))
    out = []
    for ev in run.events:
        try:
            P0, P1 = np.asarray(ev["linear_momentum_before"], float), np.asarray(ev["linear_momentum_after"], float)
            L0, L1 = np.asarray(ev["angular_momentum_before"], float), np.asarray(ev["angular_momentum_after"], float)
        except KeyError:
            continue
        rows = np.nonzero(stage_col == ev["stage"])[0]
        if rows.size:
            c = np.array([cols[f"com_{a}_m"][rows[0]] for a in "xyz"], dtype=float)
        else:
            c = np.zeros(3)
        dP = P1 - P0
        dL = (L1 - L0) - np.cross(c, dP)
        lin_ref = lin_scale if math.isfinite(lin_scale) and lin_scale > 0 else max(np.linalg.norm(P0), np.linalg.norm(P1))
        ang_ref = ang_scale if math.isfinite(ang_scale) and ang_scale > 0 else max(np.linalg.norm(L0), np.linalg.norm(L1))

        def rel(jump, ref):
            jump = float(np.linalg.norm(jump))
            if not math.isfinite(jump):
                return math.inf
            return jump / ref if ref > 0 else (0.0 if jump == 0 else math.inf)

        out.append({"stage": ev["stage"], "events": ev.get("events", []), "linear": rel(dP, lin_ref),
                    "angular": rel(dL, ang_ref)})
    return out


# ---------------------------------------------------------------------------------------------- classify


@dataclass
class EngineNumbers:
    """An engine's numbers in one case (a row of fuzz.csv)."""

    engine: str
    status: str
    message: str = ""
    attitude_error_deg: float = math.nan
    torque_error_Nm: float = math.nan
    torque_error_rel: float = math.nan
    momentum_drift_rel: float = math.nan
    event_momentum_jump_rel: float = math.nan
    wall_time_s: float = math.nan
    findings: list = field(default_factory=list)  # kinds


def _num(row, col) -> float:
    try:
        v = float(row[col])
    except (KeyError, TypeError, ValueError):
        return math.nan
    return v


def engine_numbers(result, runs) -> dict[str, EngineNumbers]:
    summary = result.summary
    out = {}
    for run in runs:
        whole = summary[(summary["engine"] == run.engine) & (summary["stage"].astype(str) == "all")]
        row = whole.iloc[0] if len(whole) else {}
        jumps = event_momentum_jumps(run)
        jump = max((max(j["linear"], j["angular"]) for j in jumps), default=math.nan)
        out[run.engine] = EngineNumbers(
            run.engine, run.status, run.message, _num(row, "attitude_error_deg"), _num(row, "torque_error_Nm"),
            _num(row, "torque_error_rel"),
            max(_num(row, "max_linear_momentum_drift_rel"), _num(row, "max_angular_momentum_drift_rel")),
            jump, float(run.wall_time_s))
    return out


def _violation_line(v) -> str:
    unit = metric_unit(v.metric)
    unit = f" {unit}" if unit else ""
    value = f"{v.value:.4g}" if isinstance(v.value, float) and math.isfinite(v.value) else str(v.value)
    return f"stage {v.stage}: {v.metric} = {value}{unit} > tolerance {v.tol:g}{unit}" + (f" ({v.note})" if v.note else "")


def _ratio(value, tol) -> float:
    try:
        value, tol = float(value), float(tol)
    except (TypeError, ValueError):
        return math.inf
    if not math.isfinite(value):
        return math.inf
    return value / tol if tol > 0 else (0.0 if value == 0 else math.inf)


def classify(result, runs, tolerances, violations=None) -> list[Finding]:
    """The findings of one case's result (engines' runs ``runs``, the reference first), by priority.
    ``violations``: ``check(result, tolerances)`` when the caller has it already."""
    findings: list[Finding] = []
    engines = [r.engine for r in runs]
    ref_ok = any(r.engine == REFERENCE and r.status == "ok" for r in runs)
    for run in runs:
        if run.status in STATUS_KINDS:
            findings.append(Finding(run.status, run.engine, f"{run.engine}: {run.status}: {run.message}"[:400]))
    for run in runs:
        lin_t = tolerances.get(run.engine, "max_linear_momentum_drift_rel")
        ang_t = tolerances.get(run.engine, "max_angular_momentum_drift_rel")
        worst = None
        for j in event_momentum_jumps(run):
            for which, t in (("linear", lin_t), ("angular", ang_t)):
                if t is None:
                    continue
                r = _ratio(j[which], t.tol)
                if r > 1 and (worst is None or r > worst[0]):
                    worst = (r, j, which, t.tol)
        if worst is not None:
            r, j, which, tol = worst
            findings.append(Finding("momentum_jump", run.engine,
                                    f"{run.engine} stage {j['stage']} events ({'; '.join(j['events'])}): {which} momentum "
                                    f"jump {j[which]:.3g} of the momentum scale > tolerance {tol:g}", ratio=r))
    if ref_ok:
        grouped: dict[tuple, list] = {}
        for v in (check(result, tolerances) if violations is None else violations):
            if v.metric in ("status", "tolerances"):
                continue
            kind = "torque" if v.metric in TORQUE_METRICS else "tolerance"
            unmeasured = not (isinstance(v.value, float) and math.isfinite(v.value))
            grouped.setdefault((kind, v.engine, unmeasured), []).append(v)
        unmeasured_by_kind: dict[str, list] = {}
        for (kind, engine, unmeasured), vs in grouped.items():
            if unmeasured:
                unmeasured_by_kind.setdefault(kind, []).extend(vs)
                continue
            worst = max(vs, key=lambda v: _ratio(v.value, v.tol))
            more = f" (and {len(vs) - 1} more)" if len(vs) > 1 else ""
            findings.append(Finding(kind, engine, f"{engine} {_violation_line(worst)}{more}",
                                    ratio=_ratio(worst.value, worst.tol)))
        for kind, vs in unmeasured_by_kind.items():
            # a metric the summary could not measure is the case's, not one engine's: one finding
            names = list(dict.fromkeys(v.engine for v in vs))
            metrics = ", ".join(dict.fromkeys(f"{v.metric} (stage {v.stage})" for v in vs))
            findings.append(Finding(kind, "", f"not measured (NaN) for {', '.join(names)}: {metrics}"[:400],
                                    unmeasured=True, engines=tuple(names)))
    findings.sort(key=lambda f: priority(f, engines))
    return findings
