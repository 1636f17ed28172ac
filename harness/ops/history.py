"""History database of nightly runs (SQLite file or PostgreSQL).

One *run* is one nightly invocation (``run_id``, date, git revision, package versions, machine,
config); it holds one or more scenarios (name, scenario hash, dt) and, per scenario, one row per
engine (status, message, engine versions, engine options, timeseries checksum, wall time) and every
value of every summary row (engine, stage, metric, value; long format, so new summary columns need
no schema change).  :meth:`History.append_run` writes a whole run in one transaction: a nightly
killed while writing leaves either all of the run's rows or none.

URLs: ``postgresql://user:pass@host:port/db`` (driven by psycopg 3), ``sqlite:///path`` or a plain
file path (SQLite).  NaN values are stored as NULL and read back as NaN.

Regressions are found in what this store returns by the pure detector of
:mod:`harness.results.steps`.  An intended change is recorded with :meth:`History.accept`
(``msr-harness history accept RUN_ID``): the detector then takes that run as the new baseline.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import uuid
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import sqlalchemy as sa

SCHEMA_VERSION = 1  # msr_accepted was added without a version change: create_all adds it to older files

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

accepted_table = sa.Table(
    "msr_accepted", metadata,
    sa.Column("run_id", sa.String(64), sa.ForeignKey("msr_runs.run_id", ondelete="CASCADE"), primary_key=True),
    sa.Column("scenario", sa.String(200), primary_key=True),  # "" = every scenario of the run
    sa.Column("engine", sa.String(100), primary_key=True),  # "" = every engine
    sa.Column("accepted_at", sa.String(40), nullable=False),
    sa.Column("note", sa.Text, nullable=False, default=""),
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

    def accept(self, run_id: str, scenario: str = "", engine: str = "", note: str = "") -> None:
        """Record run ``run_id`` (one scenario / engine of it, or all) as an intended change: the new
        baseline against which later runs are compared."""
        with self.engine.begin() as conn:
            if conn.execute(sa.select(runs_table.c.run_id).where(runs_table.c.run_id == run_id)).first() is None:
                raise HistoryError(f"{redact(self.url)}: no run {run_id!r} in the history")
            key = dict(run_id=run_id, scenario=scenario, engine=engine)
            conn.execute(sa.delete(accepted_table).where(
                (accepted_table.c.run_id == run_id) & (accepted_table.c.scenario == scenario)
                & (accepted_table.c.engine == engine)))
            conn.execute(sa.insert(accepted_table), [dict(key, note=note, accepted_at=_dt.datetime.now(
                _dt.timezone.utc).isoformat(timespec="seconds"))])

    def accepted(self) -> pd.DataFrame:
        """The accepted runs: run_id, scenario ("" = all), engine ("" = all), accepted_at, note."""
        with self.engine.connect() as conn:
            rows = conn.execute(sa.select(accepted_table)).mappings().all()
        return pd.DataFrame(rows, columns=[c.name for c in accepted_table.columns])

    def frames(self, since: str | None = None) -> tuple:
        """(runs, engine_runs, values, accepted): what the step detector reads."""
        return self.runs(since), self.engine_runs(since), self.values(since), self.accepted()

    def counts(self) -> dict:
        out = {}
        with self.engine.connect() as conn:
            for t in (runs_table, scenarios_table, engines_table, stages_table, values_table, accepted_table):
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


def history_url_from_env(default=None):
    return os.environ.get("MSR_HISTORY_URL", default)
