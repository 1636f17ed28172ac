"""Per-engine process isolation: segfaults, hangs, exits and NaN inside an engine cost only that
engine's result; results from a child equal the in-process ones bit for bit."""
from __future__ import annotations

import pandas as pd
import pytest

from adapters.registry import parse_spec
from harness.mission.plan import compile_mission
from harness.ops.isolation import run_plan_isolated
from harness.sim.runner import run_engine

from conftest import shortened_mission_text

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def short1(tmp_path_factory):
    """The paper mission with 1 s stages (0.25 s acceleration): the same events and angles."""
    p = tmp_path_factory.mktemp("iso") / "short1.toml"
    p.write_text(shortened_mission_text(1.0, 0.25))
    return compile_mission(p)


def run_isolated(plan, spec: str, timeout: float):
    return run_plan_isolated(plan, [parse_spec(spec)], timeouts={"default": timeout})[0]


def test_isolated_run_equals_in_process_run(short1):
    iso = run_isolated(short1, "pinocchio", timeout=120)
    local = run_engine(short1, "pinocchio")
    assert iso.status == local.status == "ok", iso.message
    assert iso.n_rows == local.n_rows == 309
    assert iso.versions == local.versions and "pinocchio" in iso.versions
    # the child computes exactly what the parent would: deterministic engine, same inputs
    a, b = iso.frame(), local.frame()
    assert list(a.columns) == list(b.columns)
    pd.testing.assert_frame_equal(a, b, check_exact=True)


@pytest.mark.parametrize("how, signal_name", [("segv", "SIGSEGV"), ("kill", "SIGSEGV")])
def test_segfault_in_engine_is_a_crashed_row(short1, how, signal_name):
    run = run_isolated(short1, f"crash=fake_engines:CrashEngine:how={how}", timeout=120)
    assert run.status == "crashed"
    assert f"killed by {signal_name}" in run.message and "\n" not in run.message
    assert "stage 1/3" in run.message  # where it died, from the child's progress lines
    assert run.n_rows == 0
    assert "pinocchio" in run.versions  # written by the child before the engine ran


def test_engine_calling_exit_is_a_crashed_row(short1):
    run = run_isolated(short1, "crash=fake_engines:CrashEngine:how=exit", timeout=120)
    assert run.status == "crashed"
    assert "exited with code 3 without a result" in run.message


def test_hanging_engine_times_out_and_is_killed(short1, tmp_path):
    import os
    import time

    pidfile = tmp_path / "hang.pid"
    t0 = time.perf_counter()
    run = run_isolated(short1, f"hang=fake_engines:HangEngine:pidfile={pidfile}", timeout=6)
    assert time.perf_counter() - t0 < 20
    assert run.status == "timeout"
    assert "6 s wall-time limit" in run.message
    assert 6 <= run.wall_time_s < 20
    pid = int(pidfile.read_text())
    time.sleep(0.2)
    with pytest.raises(ProcessLookupError):  # killed, not left sleeping
        os.kill(pid, 0)


def test_nan_state_is_diverged_and_keeps_rows_before_it(short1):
    run = run_isolated(short1, "nan=fake_engines:NaNEngine:at=0.3", timeout=120)
    assert run.status == "diverged"
    assert "non-finite body state at t = 0.3000 s" in run.message
    # samples at 0.00 .. 0.29 s, the 0.25 s breakpoint twice (left and right limits): 31 rows
    assert run.n_rows == 31 and max(run.columns["t"]) < 0.3


def test_unknown_engine_and_bad_target_fail_cleanly(short1):
    run = run_isolated(short1, "nosuch=no_such_module:Engine", timeout=60)
    assert run.status == "failed"
    assert run.message == "engine nosuch is not available: No module named 'no_such_module'"
    run = run_isolated(short1, "nosuch=fake_engines:NoSuchEngine", timeout=60)
    assert run.status == "failed" and "has no class NoSuchEngine" in run.message


def test_scenario_of_crash_keeps_the_other_engines(short1):
    from harness.results.assemble import assemble_result

    specs = [parse_spec("crash=fake_engines:CrashEngine"), parse_spec("pinocchio")]
    runs = run_plan_isolated(short1, specs, timeouts={"default": 120}, jobs=2)
    assert [r.engine for r in runs] == ["crash", "pinocchio"]
    assert runs[0].status == "crashed" and runs[1].status == "ok" and runs[1].n_rows == 309
    info = assemble_result(short1, runs, short1.dt).info
    assert info["engines"]["crash"]["status"] == "crashed"
    assert info["scenario"]["hash"] == short1.checksum


def test_slowest_engines_start_first_and_runs_come_back_in_the_order_given(short1):
    from adapters.registry import COST_HINTS

    specs = [parse_spec(s) for s in ("rw", "reference", "pinocchio")]
    expected = sorted(specs, key=lambda s: -COST_HINTS[s.name])
    assert [s.name for s in expected] != [s.name for s in specs]  # the hints reorder this list
    done = []
    runs = run_plan_isolated(short1, specs, timeouts={"default": 120}, jobs=1, on_engine_done=lambda r: done.append(r.engine))
    assert done == [s.label for s in expected]
    assert [r.engine for r in runs] == ["rw", "reference", "pinocchio"]
    assert all(r.status == "ok" for r in runs)
