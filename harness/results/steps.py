"""Step-change (regression) detection over the history of nightly runs: a pure module, apart from
the storage (:mod:`harness.ops.history` reads the frames it works on).

:func:`find_steps`: every (scenario, engine, stage, metric) series, in run order, goes through a
step-change detector: each new value is compared with the median of the values since the last
detected step (up to ``window`` of them); it is a step when the change exceeds the metric's
tolerance (the tolerance file, kind ``tolerance``) or ``k`` times the usual noise of the series
(estimated from its successive differences) and a per-unit floor (kind ``noise``).  Deterministic
engines have zero noise, so any change above the floor is a step; a series is taken as deterministic
until it has shown noise.  A change of an engine's timeseries checksum is a step of kind
``checksum`` (``nondeterminism`` when no recorded input changed); a change of status is kind
``status``.  Each step lists what changed between the two runs around it: git revision, package and
engine versions, engine options, scenario hash, dt.

An accepted run (``msr-harness history accept RUN_ID``) is an intended change: the series restart
there (it is the new baseline), and a step found at that run has kind ``accepted`` and fails nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

# ---------------------------------------------------------------------------------------------- steps

#: change below which a metric counts as unchanged, by unit suffix (float noise of well-conditioned
#: engines is ~1e-13 of these)
ABS_FLOOR = {"_deg": 1e-9, "_deg_s": 1e-9, "_m": 1e-12, "_Nm": 1e-9, "_rel": 1e-12, "drift": 1e-12}
REL_FLOOR = 1e-9
#: timing metrics are noisy by nature (machine load, caches): a step needs 50 % and 0.05 s at least,
#: and 5 earlier values to judge the noise by
TIMING = {"wall_time_s": (0.5, 0.05)}
TIMING_MIN_HISTORY = 5


def change_floor(metric: str, centre: float) -> float:
    if metric in TIMING:
        rel, ab = TIMING[metric]
        return max(rel * abs(centre), ab)
    ab = 0.0
    for suffix, v in ABS_FLOOR.items():
        if metric.endswith(suffix) or (suffix == "drift" and "drift" in metric):
            ab = max(ab, v)
    return max(ab, REL_FLOOR * abs(centre))


def tolerance_for(tolerances, engine: str, metric: str):
    """The tolerance (value, reason) of an (engine, metric) from a :class:`harness.results.compare.Tolerances`,
    with the attitude error bounding the attitude columns and the torque error the peak torque."""
    if tolerances is None:
        return None
    t = tolerances.get(engine, metric)
    if t is None and metric in ("max_base_attitude_deg", "final_base_attitude_deg"):
        t = tolerances.get(engine, "attitude_error_deg")
    if t is None and (metric == "peak_abs_torque_Nm" or (metric.startswith("peak_abs_tau_") and metric.endswith("_Nm"))):
        t = tolerances.get(engine, "torque_error_Nm")
    return None if t is None else (t.tol, t.reason)


def load_default_tolerances():
    """scenarios/tolerances.toml when present and readable, else None."""
    try:
        from harness.results.compare import load_tolerances

        return load_tolerances()
    except Exception:
        return None


@dataclass
class Step:
    scenario: str
    engine: str
    stage: str
    metric: str
    kind: str  # tolerance | noise | checksum | nondeterminism | status | accepted
    run_id: str  # the run where the new level starts
    prev_run_id: str
    started_at: str
    before: object
    after: object
    delta: float = math.nan  # after - level
    threshold: float = math.nan
    level: float = math.nan  # the usual value before the step (median since the previous step)
    reason: str = ""
    changes: list = field(default_factory=list)

    def describe(self) -> str:
        if self.kind == "accepted":
            what = f"{self.metric} stage {self.stage}: accepted change ({self.reason})"
        elif self.kind in ("checksum", "nondeterminism"):
            what = "timeseries checksum changed" + (" with no recorded input changed" if self.kind == "nondeterminism" else "")
        elif self.kind == "status":
            what = f"status {self.before} -> {self.after}"
        else:
            what = (f"{self.metric} stage {self.stage}: {self.before:.9g} -> {self.after:.9g} "
                    f"(change {self.delta:+.3g} from the usual {self.level:.9g}, threshold {self.threshold:.3g}: {self.reason})")
        changed = "; ".join(self.changes) if self.changes else "no recorded input changed"
        return f"{self.scenario} / {self.engine}: {what} in run {self.run_id} [{changed}]"


def detect_steps(values, metric: str = "", tol: float | None = None, k: float = 5.0, window: int = 10,
                 resets=()):
    """Indices where a series steps: list of (index, previous index, centre, threshold, kind).

    ``resets``: indices of accepted runs: the series restarts there (a change there has kind
    'accepted').

    ``values`` are in run order; NaN values are skipped.  The centre is the median of the finite
    values since the last step (at most ``window``); the noise is the standard deviation estimated
    from the previous successive differences (1.4826 x median |x_j - x_j-1| / sqrt 2, over the last
    2 x ``window``; robust to the steps themselves).  A value is a step when its distance from the
    centre exceeds ``tol`` (kind 'tolerance') or max(k x noise, the metric's floor) (kind 'noise').
    A series counts as deterministic (zero noise) until it has shown a change: with one earlier value
    only, any change above the floor is a step.  Timing metrics (``TIMING``) need
    ``TIMING_MIN_HISTORY`` earlier values since the last step.
    """
    x = np.asarray(values, dtype=float)
    out = []
    seg: list[int] = []
    diffs: list[float] = []
    last = None
    min_history = TIMING_MIN_HISTORY if metric in TIMING else 1
    resets = set(resets)
    for i, xi in enumerate(x):
        if not math.isfinite(xi):
            continue
        if i in resets and seg:
            centre = float(np.median(x[seg[-window:]]))
            if abs(xi - centre) > change_floor(metric, centre):
                out.append((i, seg[-1], centre, math.nan, "accepted"))
            seg, diffs, last = [i], [], xi
            continue
        if len(seg) >= min_history:
            prev = x[seg[-window:]]
            centre = float(np.median(prev))
            noise = 1.4826 * float(np.median(diffs[-2 * window:])) / math.sqrt(2.0) if diffs else 0.0
            limit = max(k * noise, change_floor(metric, centre))
            d = abs(xi - centre)
            kind = None
            if tol is not None and d > tol:
                kind = "tolerance"
            elif d > limit:
                kind = "noise"
            if kind:
                out.append((i, seg[-1], centre, tol if kind == "tolerance" else limit, kind))
                seg = []
        if last is not None:
            diffs.append(abs(xi - last))
        last = xi
        seg.append(i)
    return out


def _diff_dict(a: dict, b: dict, label: str) -> list[str]:
    out = []
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            out.append(f"{label}{key} {a.get(key, '(none)')} -> {b.get(key, '(none)')}")
    return out


def what_changed(runs: pd.DataFrame, engines: pd.DataFrame, run_a: str, run_b: str, scenario: str, engine: str) -> list[str]:
    """Recorded inputs that differ between two runs, for one scenario and engine."""
    ra = runs[runs["run_id"] == run_a]
    rb = runs[runs["run_id"] == run_b]
    out = []
    if ra.empty or rb.empty:
        return out
    ra, rb = ra.iloc[0], rb.iloc[0]
    if ra["git_revision"] != rb["git_revision"]:
        out.append(f"revision {ra['git_revision'][:12]} -> {rb['git_revision'][:12]}")
    out += _diff_dict(ra["packages"], rb["packages"], "")
    ea = engines[(engines["run_id"] == run_a) & (engines["scenario"] == scenario) & (engines["engine"] == engine)]
    eb = engines[(engines["run_id"] == run_b) & (engines["scenario"] == scenario) & (engines["engine"] == engine)]
    if not ea.empty and not eb.empty:
        ea, eb = ea.iloc[0], eb.iloc[0]
        if ea["scenario_hash"] != eb["scenario_hash"]:
            out.append(f"scenario hash {ea['scenario_hash']} -> {eb['scenario_hash']}")
        if ea["dt"] != eb["dt"]:
            out.append(f"dt {ea['dt']:g} -> {eb['dt']:g}")
        pk = set(ra["packages"])
        out += [d for d in _diff_dict(ea["versions"], eb["versions"], f"{engine} ") if d.split()[1] not in pk]
        out += _diff_dict(ea["options"], eb["options"], f"{engine} option ")
    return out


def _accepted_runs(accepted, scenario: str, engine: str) -> set:
    if accepted is None or len(accepted) == 0:
        return set()
    sel = accepted[(accepted["scenario"].isin(["", scenario])) & (accepted["engine"].isin(["", engine]))]
    return set(sel["run_id"])


def find_steps(history=None, since: str | None = None, tolerances="default", k: float = 5.0,
               window: int = 10, frames: tuple | None = None, metrics=None) -> list[Step]:
    """Every step in the history (an object with ``frames(since)``, e.g. :class:`harness.ops.history.History`)
    or in ``frames`` = (runs, engine_runs, values[, accepted]) already read."""
    if tolerances == "default":
        tolerances = load_default_tolerances()
    frames = frames if frames is not None else history.frames(since)
    runs, engines, values = frames[:3]
    accepted = frames[3] if len(frames) > 3 else None
    steps: list[Step] = []
    if runs.empty:
        return steps
    order = {rid: i for i, rid in enumerate(runs["run_id"])}
    started = dict(zip(runs["run_id"], runs["started_at"]))
    # status and checksum, per scenario and engine
    for (scenario, engine), g in engines.groupby(["scenario", "engine"], sort=False):
        g = g.sort_values("run_id", key=lambda s: s.map(order))
        prev = None
        ok_runs = _accepted_runs(accepted, scenario, engine)
        for row in g.itertuples(index=False):
            if prev is not None:
                changes = what_changed(runs, engines, prev.run_id, row.run_id, scenario, engine)
                if row.run_id in ok_runs and (row.status != prev.status or row.checksum != prev.checksum):
                    steps.append(Step(scenario, engine, "all", "status" if row.status != prev.status else "checksum",
                                      "accepted", row.run_id, prev.run_id, started[row.run_id], prev.status, row.status,
                                      changes=changes, reason="accepted as the new baseline"))
                elif row.status != prev.status:
                    steps.append(Step(scenario, engine, "all", "status", "status", row.run_id, prev.run_id,
                                      started[row.run_id], prev.status, row.status, changes=changes,
                                      reason=row.message or ""))
                elif row.status == "ok" and row.checksum != prev.checksum:
                    kind = "checksum" if changes else "nondeterminism"
                    steps.append(Step(scenario, engine, "all", "checksum", kind, row.run_id, prev.run_id,
                                      started[row.run_id], prev.checksum[:12], row.checksum[:12], changes=changes,
                                      reason="same inputs, different results" if kind == "nondeterminism" else
                                      "results changed with the inputs listed"))
            prev = row
    # metric series (only values of runs where that stage completed)
    vals = values[values["status"] == "ok"]
    if metrics is not None:
        vals = vals[vals["metric"].isin(list(metrics))]
    for (scenario, engine, stage, metric), g in vals.groupby(["scenario", "engine", "stage", "metric"], sort=False):
        g = g.sort_values("run_id", key=lambda s: s.map(order))
        tol = tolerance_for(tolerances, engine, metric)
        ids = list(g["run_id"])
        x = g["value"].to_numpy(dtype=float)
        ok_runs = _accepted_runs(accepted, scenario, engine)
        resets = [n for n, rid in enumerate(ids) if rid in ok_runs]
        for i, j, centre, limit, kind in detect_steps(x, metric, None if tol is None else tol[0], k=k, window=window,
                                                      resets=resets):
            reason = ("accepted as the new baseline" if kind == "accepted" else
                      f"beyond its tolerance {tol[0]:g} ({tol[1]})" if kind == "tolerance"
                      else f"beyond {k:g} x the usual noise and the metric's floor")
            steps.append(Step(scenario, engine, stage, metric, kind, run_id=ids[i], prev_run_id=ids[j],
                              started_at=started[ids[i]], before=float(x[j]), after=float(x[i]),
                              delta=float(x[i] - centre), threshold=float(limit), level=float(centre), reason=reason,
                              changes=what_changed(runs, engines, ids[j], ids[i], scenario, engine)))
    steps.sort(key=lambda s: (order.get(s.run_id, 0), s.scenario, s.engine, s.stage, s.metric))
    return steps


#: metrics listed first when steps are summarised (the paper's claims, then agreement and conservation)
KEY_METRICS = ("max_base_attitude_deg", "final_base_rate_deg_s", "attitude_error_deg", "torque_error_rel",
               "max_angular_momentum_drift_rel", "max_linear_momentum_drift_rel", "peak_abs_torque_Nm", "wall_time_s")


@dataclass
class StepGroup:
    """The steps of one engine on one scenario in one run (they share the two runs and what changed)."""

    run_id: str
    prev_run_id: str
    started_at: str
    scenario: str
    engine: str
    steps: list
    changes: list

    @property
    def kinds(self) -> list[str]:
        return sorted({s.kind for s in self.steps})

    @property
    def failing(self) -> bool:
        return any(s.kind in ("tolerance", "status", "nondeterminism") or (s.kind == "noise" and s.metric not in TIMING)
                   for s in self.steps)

    @property
    def accepted(self) -> bool:
        return bool(self.steps) and all(s.kind == "accepted" for s in self.steps)

    def headline(self) -> list[str]:
        """Status, checksum and the whole-mission ('all') metric steps first; per-stage ones counted."""
        first = [s for s in self.steps if s.stage == "all"]
        rest = len(self.steps) - len(first)
        lines = []
        for s in first:
            if s.kind == "accepted":
                lines.append(f"{s.metric}: accepted change")
            elif s.kind == "status":
                lines.append(f"status {s.before} -> {s.after}" + (f": {s.reason}" if s.reason else ""))
            elif s.kind in ("checksum", "nondeterminism"):
                lines.append("timeseries checksum changed" + (" with no recorded input changed" if s.kind == "nondeterminism" else ""))
            else:
                lines.append(f"{s.metric}: {s.before:.9g} -> {s.after:.9g} ({s.delta:+.3g}; {s.kind}, threshold {s.threshold:.3g})")
        if rest:
            lines.append(f"and {rest} per-stage step(s)")
        return lines


def group_steps(steps) -> list[StepGroup]:
    groups: dict = {}
    for s in steps:
        key = (s.run_id, s.scenario, s.engine)
        g = groups.get(key)
        if g is None:
            g = groups[key] = StepGroup(s.run_id, s.prev_run_id, s.started_at, s.scenario, s.engine, [], [])
        g.steps.append(s)
        for c in s.changes:
            if c not in g.changes:
                g.changes.append(c)
    order = {"status": 0, "checksum": 1, "nondeterminism": 1}
    for g in groups.values():
        g.steps.sort(key=lambda s: (s.stage != "all", order.get(s.kind, 2),
                                    KEY_METRICS.index(s.metric) if s.metric in KEY_METRICS else len(KEY_METRICS),
                                    s.metric, s.stage))
    return list(groups.values())


