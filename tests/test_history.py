"""History database (SQLite and PostgreSQL) and the step-change detector.

PostgreSQL tests run when MSR_TEST_POSTGRES_URL is set (``.ci/run`` starts a server and sets it);
each test gets its own schema (``options=-csearch_path=...``), dropped afterwards.
"""
from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import textwrap
import uuid

import numpy as np
import pandas as pd
import pytest

from harness.ops import history as H
from harness.ops.history import History, HistoryError, ScenarioRecord
from harness.results import steps as S
from harness.results.steps import detect_steps, find_steps

POSTGRES_ENV = "MSR_TEST_POSTGRES_URL"


@contextlib.contextmanager
def postgres_schema_url():
    """A PostgreSQL URL on a fresh schema of MSR_TEST_POSTGRES_URL's database (dropped on exit);
    skips the test when the variable is not set."""
    base = os.environ.get(POSTGRES_ENV)
    if not base:
        pytest.skip(f"{POSTGRES_ENV} is not set (e.g. postgresql://msr:msr@127.0.0.1:5432/msr_test): "
                    "PostgreSQL history backend not tested")
    import psycopg

    schema = "t_" + uuid.uuid4().hex[:12]
    with psycopg.connect(base, autocommit=True) as c:
        c.execute(f"CREATE SCHEMA {schema}")
    sep = "&" if "?" in base else "?"
    try:
        yield f"{base}{sep}options=-csearch_path%3D{schema}"
    finally:
        with psycopg.connect(base, autocommit=True) as c:
            c.execute(f"DROP SCHEMA {schema} CASCADE")


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    if request.param == "sqlite":
        yield str(tmp_path / "history.sqlite")
        return
    with postgres_schema_url() as url:
        yield url


METRICS = ["max_base_attitude_deg", "final_base_rate_deg_s", "attitude_error_deg", "wall_time_s"]


def summary_frame(engines_values: dict, stages=("1", "2", "all")) -> pd.DataFrame:
    """Summary rows: engine -> {metric: value} (same value on every stage) or (status, message, {..})."""
    rows = []
    for engine, spec in engines_values.items():
        status, message, vals = spec if isinstance(spec, tuple) else ("ok", "", spec)
        for s in stages:
            rows.append({"engine": engine, "stage": s, "status": status, "message": message, "dt": 0.001,
                         **{m: vals.get(m, math.nan) for m in METRICS}})
    return pd.DataFrame(rows)


def record(engines_values, checksums=None, versions=None, scenario="paper_mission", scenario_hash="abc123",
           options=None):
    summary = summary_frame(engines_values)
    engines = []
    for e, spec in engines_values.items():
        status, message = (spec[0], spec[1]) if isinstance(spec, tuple) else ("ok", "")
        engines.append(dict(engine=e, status=status, message=message, versions=(versions or {}).get(e, {e: "1.0"}),
                            options=(options or {}).get(e, {}), checksum=(checksums or {}).get(e, "c" * 64),
                            n_rows=309, wall_time_s=1.5))
    return ScenarioRecord(scenario, scenario_hash, "/x/paper_mission.toml", 0.001, summary, engines)


def append(h, run_id, started, rec, packages=None, revision="r1"):
    h.append_run(run_id, started, revision, packages or {"pin": "4.1.0"}, {"python": "3.11"}, {"engines": ["x"]}, [rec])


TRICKY = {"max_base_attitude_deg": 0.1 + 0.2, "final_base_rate_deg_s": 4.266845e-15, "attitude_error_deg": math.nan,
          "wall_time_s": 1e-300}


def test_round_trip_is_exact(db_url):
    with History(db_url) as h:
        append(h, "r1", "2026-01-01T02:00:00+00:00", record({"reference": TRICKY, "pinocchio": dict(TRICKY, wall_time_s=math.inf)}))
        append(h, "r2", "2026-01-02T02:00:00+00:00",
               record({"reference": TRICKY, "crash": ("crashed", "engine process killed by SIGSEGV", {})}))
        runs = h.runs()
        assert list(runs["run_id"]) == ["r1", "r2"]
        assert runs["packages"].iloc[0] == {"pin": "4.1.0"} and runs["run_date"].iloc[1] == "2026-01-02"
        v = h.values()
        ref = v[(v.run_id == "r1") & (v.engine == "reference") & (v.stage == "all")].set_index("metric")["value"]
        assert ref["max_base_attitude_deg"] == 0.1 + 0.2  # bit-exact double round trip
        assert ref["final_base_rate_deg_s"] == 4.266845e-15 and ref["wall_time_s"] == 1e-300
        assert math.isnan(ref["attitude_error_deg"])
        pin = v[(v.run_id == "r1") & (v.engine == "pinocchio") & (v.metric == "wall_time_s")]["value"]
        assert (pin == math.inf).all()
        e = h.engine_runs()
        crash = e[e.engine == "crash"].iloc[0]
        assert crash.status == "crashed" and "SIGSEGV" in crash.message and crash.versions == {"crash": "1.0"}
        assert set(v[v.engine == "crash"]["status"]) == {"crashed"}
        assert len(h.runs(since="2026-01-02")) == 1 and len(h.values(since="2026-01-02")["run_id"].unique()) == 1
        # 3 engines-in-runs x 3 stages x 5 summary metrics (dt + the 4)
        assert h.counts()["msr_summary_values"] == 4 * 3 * 5


def test_failed_write_leaves_nothing(db_url, monkeypatch):
    import sqlalchemy as sa

    with History(db_url) as h:
        append(h, "r1", "2026-01-01T02:00:00+00:00", record({"reference": TRICKY}))
        before = h.counts()
        orig = H._insert_values

        def half_then_fail(conn, rows):
            orig(conn, rows[: len(rows) // 2])
            raise sa.exc.OperationalError("INSERT", {}, Exception("disk full"))

        monkeypatch.setattr(H, "_insert_values", half_then_fail)
        with pytest.raises(HistoryError, match="run r2 not written \\(nothing was\\).*disk full"):
            append(h, "r2", "2026-01-02T02:00:00+00:00", record({"reference": TRICKY, "pinocchio": TRICKY}))
        assert h.counts() == before
        assert list(h.runs()["run_id"]) == ["r1"]


def test_duplicate_run_id_is_refused_whole(db_url):
    with History(db_url) as h:
        append(h, "r1", "2026-01-01T02:00:00+00:00", record({"reference": TRICKY}))
        before = h.counts()
        with pytest.raises(HistoryError, match="run r1 not written"):
            append(h, "r1", "2026-01-02T02:00:00+00:00", record({"pinocchio": TRICKY}))
        assert h.counts() == before


def test_process_killed_mid_transaction_leaves_nothing(db_url, tmp_path):
    """A nightly SIGKILLed between two batches of its summary values: none of its rows survive."""
    with History(db_url) as h:
        append(h, "r1", "2026-01-01T02:00:00+00:00", record({"reference": TRICKY}))
        before = h.counts()
    marker = tmp_path / "half-written"
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {os.path.dirname(__file__)!r})
        from harness.ops import history as H
        from test_history import append, record, TRICKY
        orig = H._insert_values
        def half_then_die(conn, rows):
            orig(conn, rows[: len(rows) // 2])
            open({str(marker)!r}, "w").write(str(len(rows) // 2))
            os.kill(os.getpid(), signal.SIGKILL)
        H._insert_values = half_then_die
        h = H.History({db_url!r})
        append(h, "r2", "2026-01-02T02:00:00+00:00", record({{"reference": TRICKY, "pinocchio": TRICKY}}))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert int(marker.read_text()) > 0  # rows were inserted (uncommitted) before the kill
    with History(db_url) as h:
        assert h.counts() == before
        assert list(h.runs()["run_id"]) == ["r1"]


def test_url_forms():
    assert H.database_url("postgresql://u:p@h:5432/db") == "postgresql+psycopg://u:p@h:5432/db"
    assert H.database_url("/tmp/x.sqlite") == "sqlite:////tmp/x.sqlite"
    assert H.redact("postgresql://u:secret@h/db") == "postgresql+psycopg://u:***@h/db"
    with pytest.raises(HistoryError, match="unsupported history URL"):
        H.database_url("mysql://h/db")


def test_unreachable_server_is_one_line():
    with pytest.raises(HistoryError) as exc:
        History("postgresql://nobody:pw@127.0.0.1:1/none")
    assert "\n" not in str(exc.value) and "***" in str(exc.value) and "pw" not in str(exc.value)


def test_checksum_ignores_columns_of_other_engines():
    rows = [{"engine": "a", "t": 0.0, "x": 1.0}, {"engine": "a", "t": 0.01, "x": 2.0}]
    padded = pd.DataFrame(rows).assign(tau_m10=np.nan)
    assert H.timeseries_checksum(rows) == H.timeseries_checksum(padded)
    one_ulp = [dict(rows[0]), dict(rows[1], x=float(np.nextafter(2.0, 3.0)))]
    assert H.timeseries_checksum(rows) != H.timeseries_checksum(one_ulp)


# ---------------------------------------------------------------------------------------------- steps


def test_detector_finds_a_step_in_noise_and_not_the_noise():
    rng = np.random.default_rng(7)
    x = list(1.0 + 0.01 * rng.standard_normal(12)) + list(1.2 + 0.01 * rng.standard_normal(6))
    steps = detect_steps(x, "peak_abs_torque_Nm")
    # index 1: with one earlier value the series counts as deterministic, so its first wobble is a
    # step; from then on the noise estimate (0.01) hides the wobbles and the 0.2 step stands out
    assert [s[0] for s in steps] == [1, 12]
    i, j, centre, limit, kind = steps[1]
    assert j == 11 and abs(centre - 1.0) < 0.01 and kind == "noise" and 0.03 < limit < 0.1


def test_detector_deterministic_series_and_floor():
    x = [3.532131] * 4 + [3.532131 + 1e-12] + [3.532131 + 2e-6] * 3
    # 1e-12 deg is below the floor (1e-9 deg); 2e-6 deg on a zero-noise series is a step
    assert [(s[0], s[4]) for s in detect_steps(x, "max_base_attitude_deg")] == [(5, "noise")]
    assert detect_steps(x, "max_base_attitude_deg", tol=1e-6)[0][4] == "tolerance"
    assert detect_steps(x, "max_base_attitude_deg", tol=1e-5)[0][4] == "noise"


def test_detector_wall_time_needs_history_and_a_large_change():
    assert detect_steps([3.4, 0.85], "wall_time_s") == []  # one earlier value says nothing about timing noise
    assert detect_steps([10.0, 11.0, 9.5, 10.4, 10.2, 14.0], "wall_time_s") == []  # +40 %: within the 50 % floor
    assert [s[0] for s in detect_steps([10.0, 11.0, 9.5, 10.4, 10.2, 16.0], "wall_time_s")] == [5]


class _Tol:
    def __init__(self, tol):
        self.tol, self.reason = tol, "RK4 at 1 ms"


class _Tolerances:
    def get(self, engine, metric):
        return _Tol(1e-6) if (engine, metric) == ("pinocchio", "attitude_error_deg") else None


def test_find_steps_on_inserted_history(db_url):
    base = {"max_base_attitude_deg": 3.532131, "final_base_rate_deg_s": 0.0, "attitude_error_deg": 7e-12}
    with History(db_url) as h:
        days = [f"2026-01-{d:02d}T02:00:00+00:00" for d in range(1, 8)]
        for i, day in enumerate(days[:3]):
            append(h, f"r{i}", day, record({"reference": base, "pinocchio": base}))
        # run r3: a new Pinocchio release shifts its attitude error beyond tolerance
        bad = dict(base, attitude_error_deg=5e-6, max_base_attitude_deg=3.532131 + 5e-6)
        append(h, "r3", days[3], record({"reference": base, "pinocchio": bad}, checksums={"pinocchio": "d" * 64}),
               packages={"pin": "4.2.0"})
        # run r4: same inputs as r3, different timeseries: non-determinism
        append(h, "r4", days[4], record({"reference": base, "pinocchio": bad}, checksums={"pinocchio": "e" * 64}),
               packages={"pin": "4.2.0"})
        # run r5: pinocchio fails
        append(h, "r5", days[5], record({"reference": base, "pinocchio": ("failed", "EngineError: x", {})}),
               packages={"pin": "4.2.0"})
        steps = find_steps(h, tolerances=_Tolerances())
    got = {(s.run_id, s.engine, s.stage, s.metric, s.kind) for s in steps}
    assert ("r3", "pinocchio", "all", "attitude_error_deg", "tolerance") in got
    # the attitude columns are bounded by the attitude error's tolerance (as in harness.results.compare)
    assert ("r3", "pinocchio", "all", "max_base_attitude_deg", "tolerance") in got
    assert ("r3", "pinocchio", "all", "final_base_rate_deg_s", "tolerance") not in got
    assert ("r3", "pinocchio", "all", "checksum", "checksum") in got
    assert ("r4", "pinocchio", "all", "checksum", "nondeterminism") in got
    assert ("r5", "pinocchio", "all", "status", "status") in got
    assert not [s for s in steps if s.engine == "reference"]  # unchanged engine: nothing flagged
    assert not [s for s in steps if s.run_id in ("r1", "r2")]
    tol = next(s for s in steps if s.kind == "tolerance" and s.stage == "all")
    assert tol.prev_run_id == "r2" and tol.before == 7e-12 and tol.after == 5e-6 and tol.threshold == 1e-6
    assert tol.changes == ["pin 4.1.0 -> 4.2.0"]
    assert "beyond its tolerance 1e-06 (RK4 at 1 ms)" in tol.describe()
    nd = next(s for s in steps if s.kind == "nondeterminism")
    assert nd.changes == [] and "no recorded input changed" in nd.describe()
    # grouped per run and engine, the checksum first, then the claim metric, per-stage steps counted
    groups = {(g.run_id, g.engine): g for g in S.group_steps(steps)}
    assert set(groups) == {("r3", "pinocchio"), ("r4", "pinocchio"), ("r5", "pinocchio")}
    g3 = groups[("r3", "pinocchio")]
    assert g3.failing and g3.changes == ["pin 4.1.0 -> 4.2.0"] and g3.kinds == ["checksum", "tolerance"]
    lines = g3.headline()
    assert lines[0] == "timeseries checksum changed"
    assert lines[1].startswith("max_base_attitude_deg: 3.532131 -> 3.532136 (+5e-06; tolerance")
    assert lines[-1] == "and 4 per-stage step(s)"  # attitude and attitude error on stages 1 and 2
    assert groups[("r5", "pinocchio")].headline() == ["status ok -> failed: EngineError: x"]
