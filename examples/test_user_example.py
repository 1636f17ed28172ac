"""Example: cross-validate engines on a mission in your own pytest suite.  Copy this file.

With msr-harness installed, its pytest plugin (entry point ``pytest11``) provides the fixtures; no
import or conftest is needed for them:

* ``msr_run(scenario, engines=None, dt=None)`` runs a scenario once per session and argument set
  and returns a :class:`harness.results.run_result.RunResult`: ``summary`` (pandas DataFrame, one row per
  engine and stage plus ``stage == "all"``), ``timeseries``, ``out_dir`` (with ``index.html``);
* ``msr_tolerances``: the tolerance file (``--msr-tolerances FILE``, default the project's
  ``scenarios/tolerances.toml``).

Run it (the engines come from ``--msr-engines``; the paper mission takes a few minutes on all
engines, about 2 minutes on reference,rw,pinocchio)::

    pytest examples/test_user_example.py --msr-engines reference,rw,pinocchio
    pytest examples/test_user_example.py --msr-engines all --msr-dt 0.001
    MSR_SCENARIO=my_mission.toml pytest examples/test_user_example.py --msr-engines reference,dart

Each helper raises ``AssertionError`` with one clause per failure naming the engine, the stage,
the values and the tolerance, e.g. (real messages: the paper mission, and the paper mission with
1 s stages, at dt = 1 ms)::

    engines disagree: final_base_attitude_deg stage 1: reference = 3.39534361, dart = 3.39493968, |diff| = 0.000404 > tol 1e-06; ...
    1 tolerance violation(s) of scenarios/tolerances.toml: dart stage 3: attitude_error_deg = 0.0509324 deg > tolerance 0.05 deg
"""
import os

import pytest

from harness.results.compare import REFERENCE
from harness.testing import assert_engines_agree, assert_within_tolerances, paper_claims

# a file, or a shipped scenario by name (`msr-harness scenarios` lists them)
SCENARIO = os.environ.get("MSR_SCENARIO", "paper_mission")


@pytest.fixture(scope="module")
def result(msr_run):
    return msr_run(SCENARIO)  # engines: --msr-engines (default: the core engines)


def test_every_engine_completed(result):
    whole = result.summary[result.summary["stage"] == "all"]
    failed = whole[whole["status"] != "ok"]
    assert failed.empty, "; ".join(f"{r.engine}: {r.status}: {r.message}" for r in failed.itertuples())


def test_engines_within_tolerances_of_the_reference(result, msr_tolerances):
    """Every engine, every stage: attitude and torque errors versus the reference and momentum
    drift within the versioned tolerances (the same check as ``msr-harness check DIR``)."""
    if REFERENCE not in result.engines:
        pytest.skip("the tolerances are differences from the reference: add 'reference' to --msr-engines")
    assert_within_tolerances(result, msr_tolerances)


def test_fourth_order_engines_agree_on_the_base_attitude(result):
    """A direct comparison of one summary column between engines, stage by stage."""
    rk4 = [e for e in ("reference", "rw", "pinocchio", "exudyn", "mujoco") if e in result.engines]
    if len(rk4) < 2:
        pytest.skip("needs two of reference, rw, pinocchio, exudyn, mujoco")
    assert_engines_agree(result, "max_base_attitude_deg", rk4, tol=1e-6)
    assert_engines_agree(result, "final_base_attitude_deg", rk4, tol=1e-6)


def test_report_written(result):
    assert (result.out_dir / "index.html").is_file()
    print(f"report: {result.out_dir / 'index.html'}")
    # the paper's claims, as the report's table shows them (not asserted: with the scenario's
    # 1.5 kg modules the base turns about 3.5 deg, beyond the paper's 0.32 deg)
    for c in paper_claims(result):
        print(f"  {c['engine']:<10s} {c['claim']}: {c['value']} (claimed {c['bound']}) {'pass' if c['passed'] else 'FAIL'}")
