"""``msr-harness nightly`` / ``history``: isolated engines, atomic report directories, the history
database and regressions detected across nightly runs."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from harness.cli import main
from harness.ops.history import History
from harness.results.steps import find_steps, group_steps
from harness.ops.nightly import STAGING_PREFIX, clean_stale_staging, load_config, run_nightly

from conftest import shortened_mission_text
from test_history import postgres_schema_url

TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def short1(tmp_path_factory):
    p = tmp_path_factory.mktemp("nightly-scen") / "short1.toml"
    p.write_text(shortened_mission_text(1.0, 0.25))
    return p


def write_config(tmp_path, scenario, engines, history="out/history.sqlite", extra="", report=False):
    """A nightly config; the index.html pages (reports.html, ~2 s each) only where a test reads them.
    Output paths are relative to the working directory: given here under tmp_path."""
    cfg = tmp_path / "nightly.toml"
    if "://" not in history:
        history = str(tmp_path / history)
    cfg.write_text(f"[nightly]\nscenarios = [{str(scenario)!r}]\nengines = {json.dumps(engines)}\n"
                   f"output_root = {str(tmp_path / 'out')!r}\nhistory = {history!r}\ntimeout_s = 120\n"
                   f"report = {str(report).lower()}\n{extra}")
    return cfg


def quiet(*_a, **_k):
    pass


def test_killed_and_hung_engines_keep_the_other_engines(tmp_path, short1):
    pidfile = tmp_path / "victim.pid"
    # (segfaults, exit() and NaN inside an engine: tests/test_isolation.py)
    cfg = write_config(tmp_path, short1, ["pinocchio", "victim=fake_engines:HangEngine", "hang=fake_engines:HangEngine"],
        report=True,
        extra=f"[nightly.timeouts]\nhang = 4\n[nightly.engine_options.victim]\npidfile = {str(pidfile)!r}\n")

    def kill_victim():  # kill that engine's process from outside while it runs
        for _ in range(600):
            if pidfile.exists():
                os.kill(int(pidfile.read_text()), signal.SIGKILL)
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_victim, daemon=True)
    killer.start()
    res = run_nightly(load_config(cfg), log=quiet)
    killer.join(timeout=1)
    assert res.exit_code == 1
    out = tmp_path / "out"
    assert res.report_dir.parent == out and not list(out.glob(STAGING_PREFIX + "*"))
    d = res.report_dir / "paper_mission"
    for name in ("summary.csv", "timeseries.csv", "run.json", "index.html"):
        assert (d / name).is_file()
    assert "victim" in (d / "index.html").read_text()  # the page lists the crashed engine
    summary = pd.read_csv(d / "summary.csv", dtype={"stage": str})
    whole = summary[summary["stage"] == "all"].set_index("engine")
    assert dict(whole["status"]) == {"pinocchio": "ok", "victim": "crashed", "hang": "timeout"}
    assert whole.loc["victim", "message"].startswith("engine process killed by SIGKILL (stage 1/3")
    assert "4 s wall-time limit" in whole.loc["hang", "message"]
    ts = pd.read_csv(d / "timeseries.csv")
    assert ts["engine"].value_counts().to_dict() == {"pinocchio": 309}  # every row of the engine that finished
    # the completed engine's numbers are those of a normal run (stage rows complete, reference-free)
    pin = summary[(summary["engine"] == "pinocchio") & (summary["stage"] != "all")]
    assert list(pin["status"]) == ["ok"] * 3 and (pin["max_base_attitude_deg"] > 3.4).all()
    info = json.loads((d / "run.json").read_text())
    with History(tmp_path / "out" / "history.sqlite") as h:
        e = h.engine_runs().set_index("engine")
        assert dict(e["status"]) == dict(whole["status"])
        assert e.loc["pinocchio", "checksum"] == info["nightly"]["checksums"]["pinocchio"]
        assert e.loc["pinocchio", "n_rows"] == 309 and e.loc["victim", "n_rows"] == 0
        assert e.loc["victim", "versions"] == e.loc["pinocchio", "versions"]  # the version that crashed
        v = h.values()
        assert set(v[v["engine"] == "victim"]["status"]) == {"crashed"}
        assert (h.runs()["run_id"] == res.run_id).all()


def test_two_nightlies_detect_an_injected_regression(tmp_path, short1):
    """Second night: the 'scaled' engine (Pinocchio on a model with 0.8 x the base inertia) moved."""
    def night(scale):
        cfg = write_config(tmp_path, short1, ["pinocchio", "scaled=fake_engines:ScaledPlatformEngine"],
                           extra=f"[nightly.engine_options.scaled]\ninertia_scale = {scale}\n")
        return run_nightly(load_config(cfg), log=quiet)

    first = night(1.0)
    assert first.exit_code == 0 and first.steps == []
    second = night(0.8)
    assert second.exit_code == 1
    got = {(s.engine, s.stage, s.metric, s.kind) for s in second.steps}
    assert ("scaled", "all", "max_base_attitude_deg", "noise") in got
    assert ("scaled", "all", "checksum", "checksum") in got
    assert not [s for s in second.steps if s.engine == "pinocchio"]  # same inputs, same numbers, same checksum
    att = next(s for s in second.steps if s.metric == "max_base_attitude_deg" and s.stage == "all")
    assert att.prev_run_id == first.run_id and att.run_id == second.run_id
    assert att.after > att.before > 3.4  # a lighter base inertia turns the base further
    assert "scaled option inertia_scale 1.0 -> 0.8" in att.changes
    # deterministic outputs: Pinocchio's rows of the two nights are identical, byte for byte
    ts = [pd.read_csv(r.report_dir / "paper_mission" / "timeseries.csv") for r in (first, second)]
    a, b = (t[t["engine"] == "pinocchio"].reset_index(drop=True) for t in ts)
    assert a.to_csv(float_format="%.17g") == b.to_csv(float_format="%.17g")
    # the trend page marks it and says what changed
    page = (tmp_path / "out" / "history.html").read_text()
    assert "Regressions and changes" in page and "beyond the usual noise" in page
    assert "scaled option inertia_scale 1.0 -&gt; 0.8" in page
    # and the history command rebuilds it from the database alone
    db = str(tmp_path / "out" / "history.sqlite")
    out = tmp_path / "trend.html"
    assert main(["history", "--db", db, "--out", str(out), "--since", "2000-01-01"]) == 0
    assert "scaled option inertia_scale 1.0 -&gt; 0.8" in out.read_text()
    assert main(["history", "--db", db, "--out", str(out), "--since", "yesterday"]) == 2
    # the change was intended: accepted, the second night is the new baseline and the third passes
    assert main(["history", "accept", second.run_id, "--db", db, "--engine", "scaled", "--note", "new model"]) == 0
    third = night(0.8)
    assert third.exit_code == 0 and third.steps == []
    with History(db) as h:
        frames = h.frames()
    steps = find_steps(frames=frames)
    at_second = [s for s in steps if s.run_id == second.run_id]
    assert at_second and {s.kind for s in at_second} == {"accepted"}
    assert not any(g.failing for g in group_steps(steps))
    assert main(["history", "accept", "no-such-run", "--db", db]) == 2
    assert main(["history", "accept", "--db", db]) == 2


def test_output_paths_are_checked_before_any_work(tmp_path, short1, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    cfg = write_config(tmp_path, short1, ["pinocchio"])
    assert main(["nightly", "--config", str(cfg), "--out", str(blocker)]) == 2
    assert "exists and is not a directory" in capsys.readouterr().err
    assert main(["nightly", "--config", str(cfg), "--out", str(blocker / "sub")]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob("**/history.sqlite"))
    db = tmp_path / "h.sqlite"
    with History(db):
        pass
    assert main(["history", "--db", str(db), "--out", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.tmp"))


@pytest.fixture
def pg_url():
    with postgres_schema_url() as url:
        yield url


def test_nightly_history_on_postgresql(tmp_path, short1, pg_url, capsys):
    """The nightly with its history on PostgreSQL (runs when MSR_TEST_POSTGRES_URL is set)."""
    db_url = pg_url
    cfg = write_config(tmp_path, short1, ["pinocchio"])
    res = run_nightly(load_config(cfg), history_url=db_url, log=quiet)
    assert res.exit_code == 0
    summary = pd.read_csv(res.report_dir / "paper_mission" / "summary.csv", dtype={"stage": str})
    with History(db_url) as h:
        assert list(h.runs()["run_id"]) == [res.run_id]
        v = h.values().pivot_table(index=["engine", "stage"], columns="metric", values="value", dropna=False)
    for r in summary.itertuples(index=False):  # the database holds the summary's numbers exactly
        assert v.loc[(r.engine, r.stage), "max_base_attitude_deg"] == r.max_base_attitude_deg
        assert v.loc[(r.engine, r.stage), "peak_abs_torque_Nm"] == r.peak_abs_torque_Nm
    out = tmp_path / "trend.html"
    assert main(["history", "--db", db_url, "--out", str(out)]) == 0
    assert "1 run(s)" in capsys.readouterr().out and out.stat().st_size > 1_000_000  # plotly.js embedded


def test_killed_nightly_leaves_no_report_and_no_rows(tmp_path, short1):
    pidfile = tmp_path / "engine.pid"
    cfg = write_config(tmp_path, short1, ["pinocchio", "hang=fake_engines:HangEngine"],
                       extra=f"[nightly.engine_options.hang]\npidfile = {str(pidfile)!r}\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(TESTS)] + sys.path))
    proc = subprocess.Popen([sys.executable, "-m", "harness.cli", "nightly", "--config", str(cfg)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        for _ in range(1200):
            if pidfile.exists():
                break
            time.sleep(0.05)
        assert pidfile.exists(), "the hanging engine never started"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    out = tmp_path / "out"
    assert [p.name[:len(STAGING_PREFIX)] for p in out.iterdir() if p.is_dir()] == [STAGING_PREFIX]
    with History(out / "history.sqlite") as h:
        assert h.counts()["msr_runs"] == 0
    engine_pid = int(pidfile.read_text())
    for _ in range(100):  # the engine child dies with its parent
        try:
            os.kill(engine_pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        os.kill(engine_pid, signal.SIGKILL)
        pytest.fail("the engine process outlived the killed nightly")
    # the next nightly removes the stale staging directory first
    staging = next(out.glob(STAGING_PREFIX + "*"))
    assert clean_stale_staging(out) == [staging] and not staging.exists()


def test_cli_bad_config_is_one_line(tmp_path, short1, capsys):
    cfg = write_config(tmp_path, short1, ["pinocchio", "nosuch"])
    assert main(["nightly", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {cfg}: nightly.engines: unknown engine 'nosuch' (known: " + err.split("(known: ")[1]
    cfg.write_text("[nightly]\nscenarios = ['missing.toml']\n")
    assert main(["nightly", "--config", str(cfg)]) == 2
    assert "nightly.scenarios[0]" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_example_config_is_valid():
    cfg = load_config(TESTS.parent / "scenarios" / "nightly.toml")
    assert [p.name for p in cfg.scenarios] == ["paper_mission.toml"]
    assert "reference" in [s.label for s in cfg.engines] and cfg.timeouts["default"] > 0


def test_default_config_and_mission_are_shipped_package_data():
    """The default nightly config and the bench's mission are package data of the installed package
    (the ``scenarios`` package), found from any working directory."""
    import scenarios
    from harness.ops.nightly import default_config
    from harness.resources import PAPER_MISSION, shipped

    assert default_config() == Path(scenarios.__file__).parent / "nightly.toml" and default_config().is_file()
    assert shipped(PAPER_MISSION).is_file()


def test_output_paths_relative_to_the_working_directory(tmp_path, short1, monkeypatch):
    """Input paths of a config are relative to the config file, its outputs to the working directory
    (so the shipped example config never writes into the installed package)."""
    cfgdir = tmp_path / "configs"
    cfgdir.mkdir()
    (cfgdir / "mission.toml").write_text(short1.read_text())
    cfg = cfgdir / "n.toml"
    cfg.write_text("[nightly]\nscenarios = ['mission.toml']\noutput_root = 'runs'\nhistory = 'runs/h.sqlite'\n")
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    c = load_config(cfg)
    assert c.scenarios == [cfgdir / "mission.toml"]
    assert c.output_root == work / "runs" and c.history == str(work / "runs" / "h.sqlite")
