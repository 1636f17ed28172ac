"""Per-engine process isolation: segfaults, hangs, exits and NaN inside an engine cost only that
engine's result; results from a child equal the in-process ones bit for bit."""
from __future__ import annotations

import pytest

from harness.ops.isolation import parse_engine_spec, run_isolated, run_scenario_isolated
from harness.sim.runner import run_engine
from harness.mission.scenario import load_scenario

from conftest import shortened_mission_text

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def short1(tmp_path_factory):
    """The paper mission with 1 s stages (0.25 s acceleration): the same events and angles."""
    p = tmp_path_factory.mktemp("iso") / "short1.toml"
    p.write_text(shortened_mission_text(1.0, 0.25))
    return p


def test_engine_specs():
    assert parse_engine_spec("pinocchio") == ("pinocchio", None)
    assert parse_engine_spec("crash=fake_engines:CrashEngine") == ("crash", "fake_engines:CrashEngine")
    assert parse_engine_spec("fake_engines:HangEngine") == ("hangengine", "fake_engines:HangEngine")
    for bad in ("", "x=nocolon", "=a:b", ":Cls"):
        with pytest.raises(ValueError):
            parse_engine_spec(bad)


def test_isolated_run_equals_in_process_run(short1):
    iso = run_isolated(short1, "pinocchio", timeout=120)
    local = run_engine(load_scenario(short1), "pinocchio")
    assert iso.status == local.status == "ok", iso.message
    assert len(iso.rows) == len(local.rows) == 309
    assert iso.versions == local.versions and "pinocchio" in iso.versions
    # the child computes exactly what the parent would: deterministic engine, same inputs
    for a, b in zip(iso.rows, local.rows):
        assert a.keys() == b.keys()
        assert all((a[k] == b[k]) or (a[k] != a[k] and b[k] != b[k]) for k in a), a["t"]


@pytest.mark.parametrize("how, signal_name", [("segv", "SIGSEGV"), ("kill", "SIGSEGV")])
def test_segfault_in_engine_is_a_crashed_row(short1, how, signal_name):
    run = run_isolated(short1, "crash=fake_engines:CrashEngine", timeout=120, engine_options={"how": how})
    assert run.status == "crashed"
    assert f"killed by {signal_name}" in run.message and "\n" not in run.message
    assert "stage 1/3" in run.message  # where it died, from the child's progress lines
    assert run.rows == []
    assert "pinocchio" in run.versions  # written by the child before the engine ran


def test_engine_calling_exit_is_a_crashed_row(short1):
    run = run_isolated(short1, "crash=fake_engines:CrashEngine", timeout=120, engine_options={"how": "exit"})
    assert run.status == "crashed"
    assert "exited with code 3 without a result" in run.message


def test_hanging_engine_times_out_and_is_killed(short1, tmp_path):
    import os
    import time

    pidfile = tmp_path / "hang.pid"
    t0 = time.perf_counter()
    run = run_isolated(short1, "hang=fake_engines:HangEngine", timeout=6, engine_options={"pidfile": str(pidfile)})
    assert time.perf_counter() - t0 < 20
    assert run.status == "timeout"
    assert "6 s wall-time limit" in run.message
    assert 6 <= run.wall_time_s < 20
    pid = int(pidfile.read_text())
    time.sleep(0.2)
    with pytest.raises(ProcessLookupError):  # killed, not left sleeping
        os.kill(pid, 0)


def test_nan_state_is_diverged_and_keeps_rows_before_it(short1):
    run = run_isolated(short1, "nan=fake_engines:NaNEngine", timeout=120, engine_options={"at": 0.3})
    assert run.status == "diverged"
    assert "non-finite body state at t = 0.3000 s" in run.message
    # samples at 0.00 .. 0.29 s, the 0.25 s breakpoint twice (left and right limits): 31 rows
    assert len(run.rows) == 31 and max(r["t"] for r in run.rows) < 0.3


def test_unknown_engine_and_bad_target_fail_cleanly(short1):
    run = run_isolated(short1, "nosuch=no_such_module:Engine", timeout=60)
    assert run.status == "failed"
    assert run.message == "engine nosuch is not available: No module named 'no_such_module'"
    run = run_isolated(short1, "nosuch=fake_engines:NoSuchEngine", timeout=60)
    assert run.status == "failed" and "has no attribute 'NoSuchEngine'" in run.message


def test_scenario_of_crash_keeps_the_other_engines(short1):
    scenario, runs, info = run_scenario_isolated(
        short1, ["crash=fake_engines:CrashEngine", "pinocchio"], timeouts={"default": 120})
    assert [r.engine for r in runs] == ["crash", "pinocchio"]
    assert runs[0].status == "crashed" and runs[1].status == "ok" and len(runs[1].rows) == 309
    assert info["engines"]["crash"]["status"] == "crashed"
    assert info["scenario"]["hash"] == scenario.raw_hash
