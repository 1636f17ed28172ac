"""The pytest plugin as a user sees it: an external test file, run in a separate pytest process,
gets ``msr_run`` and ``msr_tolerances`` from the installed package's ``pytest11`` entry point (no
imports, no conftest) and uses the assertion helpers of :mod:`harness.testing`.

The inner run is the paper mission with 1 s stages on reference and dart (about 5 s of engines).
"""
from __future__ import annotations

import textwrap
from importlib import metadata

from conftest import shortened_mission_text

pytest_plugins = ["pytester"]

INNER = '''
import re

import pytest

from harness.testing import assert_engines_agree, assert_paper_claims, assert_within_tolerances, paper_claims

SCENARIO = {scenario!r}


def test_fixture_runs_and_caches(msr_run):
    result = msr_run(SCENARIO)  # engines from --msr-engines
    assert result.engines == ["reference", "dart"]
    assert (result.out_dir / "summary.csv").is_file() and (result.out_dir / "index.html").is_file()
    assert msr_run(SCENARIO) is result
    assert list(result.summary[result.summary["engine"] == "dart"]["stage"]) == ["1", "2", "3", "all"]


def test_engines_agree_within_a_loose_tolerance(msr_run):
    assert_engines_agree(msr_run(SCENARIO), "max_base_attitude_deg", ["reference", "dart"], tol=0.1)


def test_engines_agree_message(msr_run):
    result = msr_run(SCENARIO)
    with pytest.raises(AssertionError) as exc:
        assert_engines_agree(result, "max_base_attitude_deg", ["reference", "dart"], tol=1e-9)
    msg = str(exc.value)
    for stage in "123":
        a = float(result.stage_row("reference", stage)["max_base_attitude_deg"])
        b = float(result.stage_row("dart", stage)["max_base_attitude_deg"])
        assert f"max_base_attitude_deg stage {{stage}}: reference = {{a:.9g}}, dart = {{b:.9g}}, " \\
               f"|diff| = {{abs(a - b):.3g}} > tol 1e-09" in msg


def test_paper_claims_message(msr_run):
    result = msr_run(SCENARIO)
    with pytest.raises(AssertionError) as exc:
        assert_paper_claims(result, engines=["reference"])
    msg = str(exc.value)
    att = next(c for c in paper_claims(result) if c["engine"] == "reference" and c["claim"].startswith("max base"))
    assert f"reference stage {{att['stage']}}: max base attitude (deg) = {{att['value']:.6g}} (claimed <= 0.32)" in msg
    assert "dart" not in msg


def test_within_project_tolerances_reference_only(msr_run, msr_tolerances):
    # the reference alone: its own momentum drift is checked against the tolerance file
    assert_within_tolerances(msr_run(SCENARIO, engines="reference"), msr_tolerances)


def test_user_sees_disagreement(msr_run):
    assert_engines_agree(msr_run(SCENARIO), "final_base_attitude_deg", ["reference", "dart"], tol=1e-9)


def test_user_sees_tolerance_violation(msr_run, msr_tolerances):
    assert_within_tolerances(msr_run(SCENARIO), msr_tolerances)
'''

TIGHT = '''
schema_version = 1
dt = 0.001
[engines.reference.max_linear_momentum_drift_rel]
tol = 1e-10
reason = "DOP853"
[engines.reference.max_angular_momentum_drift_rel]
tol = 1e-10
reason = "DOP853"
[engines.dart.attitude_error_deg]
tol = 1e-9
reason = "deliberately below DART's first-order error"
'''


def test_plugin_registered_by_entry_point():
    eps = [ep for ep in metadata.entry_points(group="pytest11") if ep.name == "msr_harness"]
    assert len(eps) == 1 and eps[0].value == "harness.pytest_plugin"


def test_external_test_file_uses_fixture_and_helpers(pytester):
    scenario = pytester.path / "mission_1s.toml"
    scenario.write_text(shortened_mission_text(1.0, 0.25))
    (pytester.path / "tight.toml").write_text(TIGHT)
    pytester.makepyfile(test_user=INNER.format(scenario=str(scenario)))
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--msr-engines", "reference,dart",
                                           "--msr-tolerances", str(pytester.path / "tight.toml"), "-q",
                                           "--tb=line", "-o", "console_output_style=classic", timeout=300)
    result.assert_outcomes(passed=5, failed=2)
    out = result.stdout.str()
    # the two deliberate failures show the user engine, stage, both values and the tolerance
    result.stdout.fnmatch_lines([
        "*AssertionError: engines disagree: final_base_attitude_deg stage 1: reference = *, dart = *,"
        " |diff| = * > tol 1e-09; final_base_attitude_deg stage 2:*",
    ])
    result.stdout.fnmatch_lines([
        "*AssertionError: 3 tolerance violation(s) of *tight.toml: dart stage 1: attitude_error_deg = * deg"
        " > tolerance 1e-09 deg; dart stage 2: *; dart stage 3: *",
    ])
    assert "FAILED" in out or "failed" in out


def test_bad_tolerance_option_is_one_line(pytester):
    (pytester.path / "bad.toml").write_text("schema_version = 1\ndt = 0.001\n[engines.rw.attitude_error_deg]\ntol = -1\nreason = 'x'\n")
    pytester.makepyfile(test_tol=textwrap.dedent('''
        def test_tol(msr_tolerances):
            pass
    '''))
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--msr-tolerances", str(pytester.path / "bad.toml"),
                                           "-q", timeout=120)
    result.assert_outcomes(errors=1)  # a fixture that cannot be set up: an error of the test using it
    result.stdout.fnmatch_lines(["*--msr-tolerances: *bad.toml: engines.rw.attitude_error_deg.tol: must not be negative, got -1"])
    assert "During handling" not in result.stdout.str() and "Traceback" not in result.stdout.str()
