"""Tolerance file, agreement matrix and ``msr-harness check`` (harness/results/compare.py, reports/cli.py).

One real run is shared by this file and tests/test_report.py (``msr_run`` caches it for the
session): the paper mission with 2 s stages on reference, pinocchio (RK4) and dart (first order).
A second tiny run has an engine that fails in stage 2 (Pinocchio made to raise), beside DART.
"""
from __future__ import annotations

import math
import sys
import textwrap

import pytest

from conftest import shortened_mission_text
from harness.cli import main as cli_main
from harness.results.compare import (DEFAULT_TOLERANCES, ToleranceError, agreement_matrix, check, dt_note, load_tolerances,
                             reference_comparison)
from harness.results.run_result import RunResult

ENGINES = "reference,pinocchio,dart"
CORE = ("reference", "rw", "pinocchio", "dart", "pybullet", "exudyn")
REQUIRED = ("attitude_error_deg", "torque_error_rel", "max_linear_momentum_drift_rel", "max_angular_momentum_drift_rel")

FLAKY_MODULE = '''
from adapters.base import EngineError
from adapters.pinocchio import PinocchioEngine

FAIL_AT = 1.5  # s: inside stage 2 of a mission with 1 s stages


class FlakyEngine(PinocchioEngine):
    """Pinocchio that fails in stage 2, like an engine whose solver gives up."""
    name = "flaky"

    def step(self, t0, t1, motion):
        if t0 >= FAIL_AT:
            raise EngineError(f"simulated solver failure at t = {t0:.3f} s")
        super().step(t0, t1, motion)


class BrokenEngine(PinocchioEngine):
    """An engine that cannot build any model: it fails before its first sample."""
    name = "broken"

    def load(self, tree, state, t=0.0):
        raise EngineError("broken: cannot build the model (library refused it)")
'''


@pytest.fixture(scope="session")
def shared_run(msr_run, short_mission):
    return msr_run(short_mission, engines=ENGINES)


_FLAKY: dict = {}  # one run per session, also when tests/test_report.py imports the fixture


@pytest.fixture(scope="session")
def flaky_run(tmp_path_factory):
    """A run of dart, an engine that fails at t = 1.5 s (stage 2) and one that cannot build its model
    (no rows at all), no reference."""
    from adapters.registry import ENGINES as ENGINE_REGISTRY
    from harness.api import run_scenario

    key = str(tmp_path_factory.getbasetemp())
    if key in _FLAKY:
        return _FLAKY[key]
    d = tmp_path_factory.mktemp("flaky")
    (d / "msr_test_flaky_engine.py").write_text(FLAKY_MODULE)
    mission = d / "mission_1s.toml"
    mission.write_text(shortened_mission_text(1.0, 0.25))
    with pytest.MonkeyPatch.context() as mp:
        mp.syspath_prepend(str(d))
        mp.setitem(ENGINE_REGISTRY, "flaky", "msr_test_flaky_engine:FlakyEngine")
        mp.setitem(ENGINE_REGISTRY, "broken", "msr_test_flaky_engine:BrokenEngine")
        result = run_scenario(mission, engines="dart,flaky,broken", out_dir=d / "run")
    sys.modules.pop("msr_test_flaky_engine", None)
    _FLAKY[key] = result
    return result


def stage_value(result, engine, stage, col):
    return float(result.stage_row(engine, stage)[col])


# ---------------------------------------------------------------------------------------------- file


def test_project_tolerance_file():
    tol = load_tolerances()
    assert tol.path == DEFAULT_TOLERANCES and tol.schema_version == 1 and tol.dt == 0.001
    for engine in CORE[1:]:
        for metric in REQUIRED:
            t = tol.get(engine, metric)
            assert t is not None, (engine, metric)
            assert t.reason and t.tol > 0
    for engine in ("rw", "pinocchio"):
        assert tol.get(engine, "attitude_error_deg").tol == 1e-6
        assert tol.get(engine, "torque_error_rel").tol == 1e-6
        assert not tol.get(engine, "attitude_error_deg").provisional
    for engine in ("dart", "pybullet"):
        assert not any(tol.get(engine, m).provisional for m in REQUIRED)
        assert "order 1" in tol.get(engine, "attitude_error_deg").reason  # set by a measured dt-convergence


GOOD = """
schema_version = 1
dt = 0.001
[engines.pinocchio.attitude_error_deg]
tol = 1e-6
reason = "RK4"
"""

BAD = [
    ("dt = 0.001\n[engines.rw.attitude_error_deg]\ntol = 1\nreason = 'x'\n", "schema_version: missing required field"),
    (GOOD.replace("schema_version = 1", "schema_version = 2"), "schema_version: unsupported version 2"),
    (GOOD.replace("schema_version = 1", "schema_version = '1'"), "schema_version: expected an integer"),
    (GOOD.replace("dt = 0.001", "dt = -1.0"), "dt: must be positive"),
    (GOOD.replace("tol = 1e-6", "tol = -1e-6"), "engines.pinocchio.attitude_error_deg.tol: must not be negative"),
    (GOOD.replace("tol = 1e-6", "tol = 'small'"), "engines.pinocchio.attitude_error_deg.tol: expected a finite number"),
    (GOOD.replace("tol = 1e-6", "tol = nan"), "engines.pinocchio.attitude_error_deg.tol: expected a finite number"),
    (GOOD.replace("tol = 1e-6\n", ""), "engines.pinocchio.attitude_error_deg.tol: missing required field"),
    (GOOD.replace('reason = "RK4"\n', ""), "engines.pinocchio.attitude_error_deg.reason: missing"),
    (GOOD.replace('reason = "RK4"', 'reason = "RK4"\nmargin = 2'), "engines.pinocchio.attitude_error_deg.margin: unknown field"),
    (GOOD.replace("attitude_error_deg]", "atitude_error_deg]"), "engines.pinocchio.atitude_error_deg: unknown metric"),
    (GOOD.replace("engines.pinocchio.", "engines.pinnochio."), "engines.pinnochio: unknown engine"),
    (GOOD + "\ncolour = 'red'\n", "colour: unknown field"),
    (GOOD.replace("tol = 1e-6", "tol = = 1"), "toml: "),
    (GOOD + '\n[engines.rw]\nattitude_error_deg = 1e-6\n', "engines.rw.attitude_error_deg: expected a table"),
]


@pytest.mark.parametrize("text,expected", BAD, ids=[b[1].split(":")[0] + f"-{i}" for i, b in enumerate(BAD)])
def test_bad_tolerance_file_one_line_naming_file_and_field(tmp_path, text, expected):
    p = tmp_path / "tol.toml"
    p.write_text(text)
    with pytest.raises(ToleranceError) as exc:
        load_tolerances(p)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: ") and expected in msg, msg


def test_missing_tolerance_file(tmp_path):
    with pytest.raises(ToleranceError, match=r"nope\.toml: file: not found"):
        load_tolerances(tmp_path / "nope.toml")


def test_check_cli_bad_tolerance_file_exit_2(shared_run, tmp_path, capsys):
    p = tmp_path / "tol.toml"
    p.write_text(GOOD.replace("tol = 1e-6", "tol = -1"))
    assert cli_main(["check", str(shared_run.out_dir), "--tolerances", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {p}: engines.pinocchio.attitude_error_deg.tol: must not be negative, got -1"]


# --------------------------------------------------------------------------------------------- check


def test_shared_run_within_project_tolerances(shared_run, capsys):
    assert list(shared_run.engines) == ["reference", "pinocchio", "dart"]
    assert check(shared_run, load_tolerances()) == []
    assert cli_main(["check", str(shared_run.out_dir)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].startswith("OK: 3 engines (reference, pinocchio, dart), 3 stages within the tolerances of")
    # the paper's 0.32 deg claim does not hold with the assumed module mass: reported, not a violation
    assert any(line.startswith("claims (paper") and "hold" in line for line in out)
    assert sum("max base attitude" in line and "does not hold" in line for line in out) == 3  # one per engine


def test_reference_comparison_values_are_the_summary_columns(shared_run):
    tol = load_tolerances()
    table = reference_comparison(shared_run, tol)
    # every engine x stage x listed metric, reference only for its drifts
    assert len(table) == 3 * (2 + 4 + 5)  # dart: also its final base rate
    for r in table.itertuples(index=False):
        assert r.value == stage_value(shared_run, r.engine, r.stage, r.metric)
        assert r.tol == tol.get(r.engine, r.metric).tol
        assert r.passed == (r.value <= r.tol)


def test_check_fails_when_tolerance_tightened_below_measured_error(shared_run, tmp_path, capsys):
    """Tolerances just below the measured errors: every stage of the tightened metrics is reported,
    with engine, stage, metric, measured value and tolerance; exit code 1."""
    pin_att = [stage_value(shared_run, "pinocchio", s, "attitude_error_deg") for s in "123"]
    dart_tau = [stage_value(shared_run, "dart", s, "torque_error_rel") for s in "123"]
    assert all(1e-13 < v < 1e-9 for v in pin_att), pin_att  # RK4 at 1 ms: ~1e-11 deg
    assert all(1e-5 < v < 0.05 for v in dart_tau), dart_tau  # first order at 1 ms
    tight_att = 0.5 * min(pin_att)
    tight_tau = 0.5 * min(dart_tau)
    text = DEFAULT_TOLERANCES.read_text()
    text = text.replace("[engines.pinocchio.attitude_error_deg]\ntol = 1e-6", f"[engines.pinocchio.attitude_error_deg]\ntol = {tight_att!r}")
    text = text.replace("[engines.dart.torque_error_rel]\ntol = 5e-3", f"[engines.dart.torque_error_rel]\ntol = {tight_tau!r}")
    p = tmp_path / "tight.toml"
    p.write_text(text)
    tol = load_tolerances(p)
    assert tol.get("pinocchio", "attitude_error_deg").tol == tight_att

    violations = check(shared_run, tol)
    assert {(v.engine, v.stage, v.metric) for v in violations} == (
        {("pinocchio", s, "attitude_error_deg") for s in "123"} | {("dart", s, "torque_error_rel") for s in "123"})

    assert cli_main(["check", str(shared_run.out_dir), "--tolerances", str(p)]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1] == f"FAIL: 6 violations of {p}"
    for s, v in zip("123", pin_att):
        assert f"pinocchio stage {s}: attitude_error_deg = {v:.6g} deg > tolerance {tight_att:g} deg" in lines
    for s, v in zip("123", dart_tau):
        assert f"dart stage {s}: torque_error_rel = {v:.6g} > tolerance {tight_tau:g}" in lines


def test_engine_without_tolerances_is_a_violation(shared_run, tmp_path):
    p = tmp_path / "only_pin.toml"
    p.write_text(GOOD)
    lines = [str(v) for v in check(shared_run, load_tolerances(p))]
    assert f"reference: no tolerances for this engine in {p}" in lines
    assert f"dart: no tolerances for this engine in {p}" in lines
    assert len(lines) == 2  # pinocchio's attitude error is within 1e-6


def test_failed_engine_is_a_violation(flaky_run, capsys):
    status = dict(zip(flaky_run.summary[flaky_run.summary["stage"] == "all"]["engine"],
                      flaky_run.summary[flaky_run.summary["stage"] == "all"]["status"]))
    assert status == {"dart": "ok", "flaky": "failed", "broken": "failed"}
    assert cli_main(["check", str(flaky_run.out_dir)]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert "flaky: status failed (expected ok): simulated solver failure at t = 1.500 s" in lines
    assert "broken: status failed (expected ok): broken: cannot build the model (library refused it)" in lines
    # without a reference in the run, dart's errors are not measured: violations, not silent passes
    assert "dart stage 1: attitude_error_deg = nan deg > tolerance 0.05 deg (no reference in this run)" in lines


def test_not_a_run_directory_exit_2(tmp_path, capsys):
    (tmp_path / "summary.csv").write_text("engine,stage,status\n")
    assert cli_main(["check", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {tmp_path / 'timeseries.csv'}: missing (not a run directory)"]
    assert cli_main(["check", str(tmp_path / "absent")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {tmp_path / 'absent'}: no such directory (not a run directory)"


def test_dt_note():
    tol = load_tolerances()
    coarse = RunResult(None, None, None, {"settings": {"dt": 0.002}})
    fine = RunResult(None, None, None, {"settings": {"dt": 0.0005}})
    assert "dt = 0.002 s, coarser than the dt = 0.001 s" in dt_note(coarse, tol)
    assert dt_note(fine, tol) is None


# -------------------------------------------------------------------------------------------- matrix


def test_agreement_matrix(shared_run):
    tol = load_tolerances()
    m = agreement_matrix(shared_run, tol)
    pairs = set(zip(m["engine_a"], m["engine_b"]))
    assert pairs == {("reference", "pinocchio"), ("reference", "dart"), ("pinocchio", "dart")}
    for r in m.itertuples(index=False):
        diffs = [abs(stage_value(shared_run, r.engine_a, s, r.metric) - stage_value(shared_run, r.engine_b, s, r.metric))
                 for s in "123"]
        assert r.max_diff == max(diffs)
    row = m[(m["metric"] == "max_base_attitude_deg") & (m["engine_a"] == "pinocchio") & (m["engine_b"] == "dart")].iloc[0]
    assert row["tol"] == pytest.approx(1e-6 + 0.05) and row["passed"]
    row = m[(m["metric"] == "max_base_attitude_deg") & (m["engine_a"] == "reference") & (m["engine_b"] == "pinocchio")].iloc[0]
    assert row["tol"] == 1e-6 and row["passed"] and row["max_diff"] < 1e-9
    # the first-order engine's final base rate has its measured tolerance; between the two fourth-order
    # engines, with no rate tolerance for them in the file, the rate is compared but not judged
    row = m[(m["metric"] == "final_base_rate_deg_s") & (m["engine_a"] == "reference") & (m["engine_b"] == "dart")].iloc[0]
    assert row["tol"] == 0.01 and row["passed"] and row["max_diff"] > 0
    row = m[(m["metric"] == "final_base_rate_deg_s") & (m["engine_a"] == "reference") & (m["engine_b"] == "pinocchio")].iloc[0]
    assert math.isnan(row["tol"]) and row["passed"] is None
    # peak torque: the reference's stage peak times the relative torque tolerance
    row = m[(m["metric"] == "peak_abs_torque_Nm") & (m["engine_a"] == "reference") & (m["engine_b"] == "dart")].iloc[0]
    assert row["tol"] == pytest.approx(5e-3 * stage_value(shared_run, "reference", row["stage"], "peak_abs_torque_Nm"))


def test_agreement_matrix_flags_tightened_pair(shared_run, tmp_path):
    p = tmp_path / "t.toml"
    p.write_text(textwrap.dedent("""
        schema_version = 1
        dt = 0.001
        [engines.dart.attitude_error_deg]
        tol = 1e-9
        reason = "deliberately too tight"
        [engines.pinocchio.attitude_error_deg]
        tol = 1e-6
        reason = "RK4"
    """))
    m = agreement_matrix(shared_run, load_tolerances(p), metrics=("max_base_attitude_deg",))
    got = {(r.engine_a, r.engine_b): r.passed for r in m.itertuples(index=False)}
    assert got == {("reference", "pinocchio"): True, ("reference", "dart"): False, ("pinocchio", "dart"): False}
    bad = m[m["engine_b"] == "dart"]
    assert (bad["ratio"] > 1).all() and all(math.isfinite(x) for x in bad["ratio"])


def test_default_tolerances_beside_the_scenario_else_shipped(tmp_path, monkeypatch):
    """A tolerances.toml beside the run's scenario file is used when there is one; otherwise the
    shipped file (package data), whatever the working directory."""
    import harness.results.compare as compare

    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "tolerances.toml").write_text(GOOD)
    result = RunResult(None, None, None, {"scenario": {"path": str(tmp_path / "mine" / "mission.toml")}})
    assert compare.load_tolerances(result=result).path == tmp_path / "mine" / "tolerances.toml"
    monkeypatch.chdir(tmp_path)
    other = RunResult(None, None, None, {"scenario": {"path": str(tmp_path / "elsewhere" / "mission.toml")}})
    assert compare.load_tolerances(result=other).path == DEFAULT_TOLERANCES
    assert compare.load_tolerances().path == DEFAULT_TOLERANCES and DEFAULT_TOLERANCES.is_file()
    monkeypatch.setattr(compare, "DEFAULT_TOLERANCES", tmp_path / "gone" / "tolerances.toml")
    with pytest.raises(ToleranceError, match="tolerances.toml: file: not found"):
        compare.load_tolerances()
