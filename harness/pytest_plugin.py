"""pytest plugin (registered through the ``pytest11`` entry point): the ``msr_run`` fixture.

``msr_run(scenario_path, engines=None, dt=None)`` runs a scenario once per distinct arguments in the
session (cached) and returns a :class:`harness.results.run_result.RunResult` (``summary`` and ``timeseries`` as
pandas DataFrames, ``out_dir``).  Options ``--msr-engines`` and ``--msr-dt`` choose the default
engines and time step.  ``msr_tolerances`` is the tolerance file (``--msr-tolerances FILE``,
default ``scenarios/tolerances.toml``) loaded once per session, for
:func:`harness.testing.assert_within_tolerances`.

Example (no imports needed for the fixtures; see examples/test_user_example.py)::

    from harness.testing import assert_engines_agree, assert_within_tolerances

    def test_mission(msr_run, msr_tolerances):
        result = msr_run("scenarios/paper_mission.toml")          # engines from --msr-engines
        assert_within_tolerances(result, msr_tolerances)
        assert_engines_agree(result, "max_base_attitude_deg", ["reference", "rw"], tol=1e-6)
"""
from __future__ import annotations

import pytest


def pytest_addoption(parser):
    group = parser.getgroup("msr-harness")
    group.addoption("--msr-engines", default=None, help="engines for msr_run (comma list, 'core' or 'all')")
    group.addoption("--msr-dt", type=float, default=None, help="time step for msr_run (s)")
    group.addoption("--msr-tolerances", default=None,
                    help="tolerance file for msr_tolerances (default: scenarios/tolerances.toml)")


@pytest.fixture(scope="session")
def msr_run(request, tmp_path_factory):
    from harness.api import run_scenario

    cache = {}
    default_engines = request.config.getoption("--msr-engines")
    default_dt = request.config.getoption("--msr-dt")

    def run(scenario_path, engines=None, dt=None):
        engines = engines if engines is not None else default_engines
        dt = dt if dt is not None else default_dt
        key = (str(scenario_path), engines if isinstance(engines, (str, type(None))) else tuple(engines), dt)
        if key not in cache:
            out = tmp_path_factory.mktemp("msr_run")
            cache[key] = run_scenario(scenario_path, engines=engines, dt=dt, out_dir=out)
        return cache[key]

    return run


@pytest.fixture(scope="session")
def msr_tolerances(request):
    """The tolerance file (``--msr-tolerances``) as a :class:`harness.results.compare.Tolerances`."""
    from harness.results.compare import ToleranceError, load_tolerances

    try:
        return load_tolerances(request.config.getoption("--msr-tolerances"))
    except ToleranceError as exc:
        message = f"--msr-tolerances: {exc}"
    pytest.fail(message, pytrace=False)  # outside the except block: one line, no chained traceback
