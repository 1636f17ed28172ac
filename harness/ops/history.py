"""History database of nightly runs (SQLite file or PostgreSQL), and step-change (regression) detection.

One *run* is one nightly invocation (``run_id``, date, git revision, package versions, machine,
config); it holds one or more scenarios (name, scenario hash, dt) and, per scenario, one row per
engine (status, message, engine versions, engine options, timeseries checksum, wall time) and every
value of every summary row (engine, stage, metric, value; long format, so new summary columns need
no schema change).  :meth:`History.append_run` writes a whole run in one transaction: a nightly
killed while writing leaves either all of the run's rows or none.

URLs: ``postgresql://user:pass@host:port/db`` (driven by psycopg 3), ``sqlite:///path`` or a plain
file path (SQLite).  NaN values are stored as NULL and read back as NaN.

Regression detection (:func:`find_steps`): every (scenario, engine, stage, metric) series, in run
order, goes through a step-change detector: each new value is compared with the median of the
values since the last detected step (up to ``window`` of them); it is a step when the change exceeds
the metric's tolerance (``scenarios/tolerances.toml``, kind ``tolerance``) or ``k`` times the usual
noise of the series (estimated from its successive differences) and a per-unit floor (kind
``noise``).  Deterministic engines have zero noise, so any change above the floor is a step; a
series is taken as deterministic until it has shown noise.
A change of an engine's timeseries checksum is a step of kind ``checksum`` (``nondeterminism`` when
no recorded input changed); a change of status is kind ``status``.  Each step lists what changed
between the two runs around it: git revision, package and engine versions, engine options, scenario
hash, dt.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import sqlalchemy as sa

SCHEMA_VERSION = 1

metadata = sa.MetaData()

runs_table = sa.Table(
    "msr_runs", metadata,
    sa.Column("run_id", sa.String(64), primary_key=True),
    sa.Column("started_at", sa.String(40), nullable=False),  # ISO 8601 UTC (sorts as text)
    sa.Column("finished_at", sa.String(40)),
    sa.Column("run_date", sa.String(10), nullable=False, index=True),  # YYYY-MM-DD (UTC)
    sa.Column("git_revision", sa.String(80), nullable=False),
    sa.Column("packages", sa.Text, nullable=False),  # JSON {package: version}
    sa.Column("machine", sa.Text, nullable=False),  # JSON
    sa.Column("config", sa.Text, nullable=False),  # JSON (the nightly config as run)
    sa.Column("label", sa.String(200), nullable=False, default=""),
)

scenarios_table = sa.Table(
    "msr_scenario_runs", metadata,
    sa.Column("run_id", sa.String(64), sa.ForeignKey("msr_runs.run_id", ondelete="CASCADE"), primary_key=True),
    sa.Column("scenario", sa.String(200), primary_key=True),
    sa.Column("scenario_hash", sa.String(64), nullable=False),
    sa.Column("scenario_path", sa.Text, nullable=False),
    sa.Column("dt", sa.Double, nullable=False),
    sa.Column("report_dir", sa.Text, nullable=False, default=""),
)

engines_table = sa.Table(
    "msr_engine_runs", metadata,
    sa.Column("run_id", sa.String(64), primary_key=True),
    sa.Column("scenario", sa.String(200), primary_key=True),
    sa.Column("engine", sa.String(100), primary_key=True),
    sa.Column("status", sa.String(20), nullable=False),
    sa.Column("message", sa.Text, nullable=False),
    sa.Column("versions", sa.Text, nullable=False),  # JSON
    sa.Column("options", sa.Text, nullable=False),  # JSON engine options
    sa.Column("checksum", sa.String(64), nullable=False),  # sha256 of the engine's timeseries rows
    sa.Column("n_rows", sa.Integer, nullable=False),
    sa.Column("wall_time_s", sa.Double),
    sa.ForeignKeyConstraint(["run_id", "scenario"], ["msr_scenario_runs.run_id", "msr_scenario_runs.scenario"],
                            ondelete="CASCADE"),
)

values_table = sa.Table(
    "msr_summary_values", metadata,
    sa.Column("run_id", sa.String(64), primary_key=True),
    sa.Column("scenario", sa.String(200), primary_key=True),
    sa.Column("engine", sa.String(100), primary_key=True),
    sa.Column("stage", sa.String(10), primary_key=True),
    sa.Column("metric", sa.String(100), primary_key=True),
    sa.Column("value", sa.Double),  # NULL = NaN
    sa.ForeignKeyConstraint(["run_id", "scenario", "engine"],
                            ["msr_engine_runs.run_id", "msr_engine_runs.scenario", "msr_engine_runs.engine"],
                            ondelete="CASCADE"),
)

stages_table = sa.Table(
    "msr_summary_stages", metadata,
    sa.Column("run_id", sa.String(64), primary_key=True),
    sa.Column("scenario", sa.String(200), primary_key=True),
    sa.Column("engine", sa.String(100), primary_key=True),
    sa.Column("stage", sa.String(10), primary_key=True),
    sa.Column("status", sa.String(20), nullable=False),
    sa.Column("message", sa.Text, nullable=False),
    sa.ForeignKeyConstraint(["run_id", "scenario", "engine"],
                            ["msr_engine_runs.run_id", "msr_engine_runs.scenario", "msr_engine_runs.engine"],
                            ondelete="CASCADE"),
)

meta_table = sa.Table(
    "msr_meta", metadata,
    sa.Column("key", sa.String(50), primary_key=True),
    sa.Column("value", sa.Text, nullable=False),
)

#: summary columns that are not metrics (kept in msr_summary_stages or msr_engine_runs instead)
NON_METRIC = ("engine", "stage", "status", "message")


class HistoryError(RuntimeError):
    """A history database problem, as one line (bad URL, unreachable server, foreign schema)."""


def database_url(url_or_path) -> str:
    """A SQLAlchemy URL from ``postgresql://...``, ``sqlite:///...`` or a file path."""
    s = str(url_or_path)
    if s.startswith(("postgresql://", "postgres://")):
        return "postgresql+psycopg://" + s.split("://", 1)[1]
    if s.startswith(("postgresql+", "sqlite:")):
        return s
    if "://" in s:
        raise HistoryError(f"{s}: unsupported history URL (use a file path, sqlite:///FILE or postgresql://...)")
    return "sqlite:///" + str(Path(s).expanduser().resolve())


def redact(url: str) -> str:
    try:
        return sa.engine.make_url(database_url(url)).render_as_string(hide_password=True)
    except Exception:
        return str(url)


def new_run_id(now: _dt.datetime | None = None) -> str:
    now = now or _dt.datetime.now(_dt.timezone.utc)
    return now.strftime("%Y%m%dT%H%M%SZ") + "-" + uuid.uuid4().hex[:6]


def timeseries_checksum(rows) -> str:
    """sha256 of an engine's timeseries rows (list of dicts or DataFrame) as CSV with %.17g floats.

    Columns that are NaN in every row are dropped, so the checksum does not depend on which other
    engines ran in the same scenario (the timeseries frame is the union of their columns)."""
    df = rows if isinstance(rows, pd.DataFrame) else pd.DataFrame(list(rows))
    if df.empty:
        return hashlib.sha256(b"").hexdigest()
    df = df.dropna(axis=1, how="all").reset_index(drop=True)
    return hashlib.sha256(df.to_csv(index=False, float_format="%.17g").encode()).hexdigest()


def _num(v):
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(f) else f


def _json(obj) -> str:
    return json.dumps(obj, sort_keys=True, default=str)


@dataclass
class ScenarioRecord:
    """What one scenario of a run contributes to the history."""

    scenario: str
    scenario_hash: str
    scenario_path: str
    dt: float
    summary: pd.DataFrame  # summary.csv rows
    engines: list  # dicts: engine, status, message, versions, options, checksum, n_rows, wall_time_s
    report_dir: str = ""


class History:
    """A history database.  ``History(url)`` creates the tables when they are missing."""

    def __init__(self, url_or_path, create: bool = True):
        self.url = database_url(url_or_path)
        if self.url.startswith("sqlite:///"):
            Path(self.url[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
        kw = {"connect_args": {"timeout": 30}} if self.url.startswith("sqlite") else {"pool_pre_ping": True}
        try:
            self.engine = sa.create_engine(self.url, future=True, **kw)
            if self.url.startswith("sqlite"):
                sa.event.listen(self.engine, "connect", _sqlite_pragmas)
            if create:
                with self.engine.begin() as conn:
                    metadata.create_all(conn)
                    row = conn.execute(sa.select(meta_table.c.value).where(meta_table.c.key == "schema_version")).first()
                    if row is None:
                        conn.execute(sa.insert(meta_table), [{"key": "schema_version", "value": str(SCHEMA_VERSION)}])
                    elif int(row[0]) != SCHEMA_VERSION:
                        raise HistoryError(f"{redact(url_or_path)}: history schema version {row[0]}, this harness "
                                           f"writes version {SCHEMA_VERSION}")
        except sa.exc.SQLAlchemyError as exc:
            raise HistoryError(f"{redact(url_or_path)}: {_first_line(exc)}") from None
        except ModuleNotFoundError as exc:
            raise HistoryError(f"{redact(url_or_path)}: database driver missing: {exc}") from None

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------------------------------
    def append_run(self, run_id: str, started_at: str, git_revision: str, packages: dict, machine: dict,
                   config: dict, records: list[ScenarioRecord], finished_at: str | None = None, label: str = "") -> None:
        """Write one run with all its scenarios, engines and summary values in one transaction."""
        finished_at = finished_at or _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        run_row = dict(run_id=run_id, started_at=started_at, finished_at=finished_at, run_date=started_at[:10],
                       git_revision=git_revision, packages=_json(packages), machine=_json(machine),
                       config=_json(config), label=label)
        scen_rows, eng_rows, val_rows, stage_rows = [], [], [], []
        for rec in records:
            scen_rows.append(dict(run_id=run_id, scenario=rec.scenario, scenario_hash=rec.scenario_hash,
                                  scenario_path=str(rec.scenario_path), dt=float(rec.dt), report_dir=str(rec.report_dir)))
            for e in rec.engines:
                eng_rows.append(dict(run_id=run_id, scenario=rec.scenario, engine=e["engine"], status=e["status"],
                                     message=e.get("message", "") or "", versions=_json(e.get("versions", {})),
                                     options=_json(e.get("options") or {}), checksum=e.get("checksum", ""),
                                     n_rows=int(e.get("n_rows", 0)), wall_time_s=_num(e.get("wall_time_s"))))
            metrics = [c for c in rec.summary.columns if c not in NON_METRIC]
            for r in rec.summary.to_dict("records"):
                key = dict(run_id=run_id, scenario=rec.scenario, engine=r["engine"], stage=str(r["stage"]))
                msg = r.get("message", "")
                stage_rows.append(dict(key, status=str(r["status"]), message="" if not isinstance(msg, str) else msg))
                for m in metrics:
                    val_rows.append(dict(key, metric=m, value=_num(r[m])))
        try:
            with self.engine.begin() as conn:
                conn.execute(sa.insert(runs_table), [run_row])
                if scen_rows:
                    conn.execute(sa.insert(scenarios_table), scen_rows)
                if eng_rows:
                    conn.execute(sa.insert(engines_table), eng_rows)
                if stage_rows:
                    conn.execute(sa.insert(stages_table), stage_rows)
                _insert_values(conn, val_rows)
        except sa.exc.IntegrityError as exc:
            raise HistoryError(f"{redact(self.url)}: run {run_id} not written (nothing was): {_first_line(exc)}") from None
        except sa.exc.SQLAlchemyError as exc:
            raise HistoryError(f"{redact(self.url)}: run {run_id} not written (nothing was): {_first_line(exc)}") from None

    # ------------------------------------------------------------------------------------------
    def runs(self, since: str | None = None) -> pd.DataFrame:
        """One row per run, oldest first (packages, machine and config decoded from JSON)."""
        q = sa.select(runs_table).order_by(runs_table.c.started_at, runs_table.c.run_id)
        if since:
            q = q.where(runs_table.c.run_date >= str(since)[:10])
        with self.engine.connect() as conn:
            df = pd.DataFrame(conn.execute(q).mappings().all(), columns=[c.name for c in runs_table.columns])
        for c in ("packages", "machine", "config"):
            df[c] = df[c].map(json.loads)
        return df

    def engine_runs(self, since: str | None = None) -> pd.DataFrame:
        """One row per (run, scenario, engine), with the run's and the scenario's keys, oldest first."""
        r, s, e = runs_table, scenarios_table, engines_table
        q = (sa.select(e, r.c.started_at, r.c.run_date, r.c.git_revision, s.c.scenario_hash, s.c.dt, s.c.report_dir)
             .join(s, (s.c.run_id == e.c.run_id) & (s.c.scenario == e.c.scenario))
             .join(r, r.c.run_id == e.c.run_id)
             .order_by(r.c.started_at, r.c.run_id, e.c.scenario, e.c.engine))
        if since:
            q = q.where(r.c.run_date >= str(since)[:10])
        cols = [c.name for c in e.columns] + ["started_at", "run_date", "git_revision", "scenario_hash", "dt", "report_dir"]
        with self.engine.connect() as conn:
            df = pd.DataFrame(conn.execute(q).mappings().all(), columns=cols)
        for c in ("versions", "options"):
            df[c] = df[c].map(json.loads)
        return df

    def values(self, since: str | None = None) -> pd.DataFrame:
        """Every summary value: run_id, started_at, scenario, engine, stage, metric, value, status."""
        r, v, st = runs_table, values_table, stages_table
        q = (sa.select(v.c.run_id, r.c.started_at, v.c.scenario, v.c.engine, v.c.stage, v.c.metric, v.c.value,
                       st.c.status)
             .join(r, r.c.run_id == v.c.run_id)
             .join(st, (st.c.run_id == v.c.run_id) & (st.c.scenario == v.c.scenario) & (st.c.engine == v.c.engine)
                   & (st.c.stage == v.c.stage))
             .order_by(r.c.started_at, v.c.run_id, v.c.scenario, v.c.engine, v.c.stage, v.c.metric))
        if since:
            q = q.where(r.c.run_date >= str(since)[:10])
        cols = ["run_id", "started_at", "scenario", "engine", "stage", "metric", "value", "status"]
        with self.engine.connect() as conn:
            df = pd.DataFrame(conn.execute(q).all(), columns=cols)
        df["value"] = pd.to_numeric(df["value"], errors="coerce").astype(float)
        return df

    def counts(self) -> dict:
        out = {}
        with self.engine.connect() as conn:
            for t in (runs_table, scenarios_table, engines_table, stages_table, values_table):
                out[t.name] = conn.execute(sa.select(sa.func.count()).select_from(t)).scalar_one()
        return out


def _insert_values(conn, rows: list[dict]) -> None:
    """Summary values in batches (a separate function so a test can interrupt a run mid-write)."""
    for i in range(0, len(rows), 500):
        conn.execute(sa.insert(values_table), rows[i:i + 500])


def _sqlite_pragmas(dbapi_conn, _record):
    cur = dbapi_conn.cursor()
    cur.execute("PRAGMA foreign_keys=ON")
    cur.close()


def _first_line(exc) -> str:
    orig = getattr(exc, "orig", None)
    text = str(orig if orig is not None else exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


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
    if t is None and (metric == "peak_abs_torque_Nm" or (metric.startswith("peak_abs_tau_m") and metric.endswith("_Nm"))):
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
    kind: str  # tolerance | noise | checksum | nondeterminism | status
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
        if self.kind in ("checksum", "nondeterminism"):
            what = "timeseries checksum changed" + (" with no recorded input changed" if self.kind == "nondeterminism" else "")
        elif self.kind == "status":
            what = f"status {self.before} -> {self.after}"
        else:
            what = (f"{self.metric} stage {self.stage}: {self.before:.9g} -> {self.after:.9g} "
                    f"(change {self.delta:+.3g} from the usual {self.level:.9g}, threshold {self.threshold:.3g}: {self.reason})")
        changed = "; ".join(self.changes) if self.changes else "no recorded input changed"
        return f"{self.scenario} / {self.engine}: {what} in run {self.run_id} [{changed}]"


def detect_steps(values, metric: str = "", tol: float | None = None, k: float = 5.0, window: int = 10):
    """Indices where a series steps: list of (index, previous index, centre, threshold, kind).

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
    for i, xi in enumerate(x):
        if not math.isfinite(xi):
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


def find_steps(history: "History | None" = None, since: str | None = None, tolerances="default", k: float = 5.0,
               window: int = 10, frames: tuple | None = None, metrics=None) -> list[Step]:
    """Every step in the history (or in ``frames`` = (runs, engine_runs, values) already read)."""
    if tolerances == "default":
        tolerances = load_default_tolerances()
    runs, engines, values = frames if frames is not None else (history.runs(since), history.engine_runs(since),
                                                               history.values(since))
    steps: list[Step] = []
    if runs.empty:
        return steps
    order = {rid: i for i, rid in enumerate(runs["run_id"])}
    started = dict(zip(runs["run_id"], runs["started_at"]))
    # status and checksum, per scenario and engine
    for (scenario, engine), g in engines.groupby(["scenario", "engine"], sort=False):
        g = g.sort_values("run_id", key=lambda s: s.map(order))
        prev = None
        for row in g.itertuples(index=False):
            if prev is not None:
                changes = what_changed(runs, engines, prev.run_id, row.run_id, scenario, engine)
                if row.status != prev.status:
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
        for i, j, centre, limit, kind in detect_steps(x, metric, None if tol is None else tol[0], k=k, window=window):
            reason = (f"beyond its tolerance {tol[0]:g} ({tol[1]})" if kind == "tolerance"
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

    def headline(self) -> list[str]:
        """Status, checksum and the whole-mission ('all') metric steps first; per-stage ones counted."""
        first = [s for s in self.steps if s.stage == "all"]
        rest = len(self.steps) - len(first)
        lines = []
        for s in first:
            if s.kind == "status":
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


def history_url_from_env(default=None):
    return os.environ.get("MSR_HISTORY_URL", default)
