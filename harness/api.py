"""Public Python API: run a mission on engines and get a :class:`~harness.results.run_result.RunResult`."""
from __future__ import annotations

from pathlib import Path

from adapters.registry import parse_engine_list, with_options
from harness.mission.plan import compile_mission
from harness.ops.run_engines import run_plan
from harness.results.run_result import RunResult


def run_scenario(source, engines=None, dt: float | None = None, out_dir=None, output_rate_hz: float | None = None,
                 progress=None, report: bool = True, engine_options: dict | None = None, isolate: bool = False,
                 timeout: float | None = None, jobs: int = 1, on_engine_done=None) -> RunResult:
    """Run a mission on engines and return its result.

    ``source``: a scenario file path, a parsed :class:`~harness.mission.scenario.Scenario` or a
    compiled :class:`~harness.mission.plan.MissionPlan` (compiled here once otherwise).
    ``engines``: ``"core"`` (default), ``"all"``, a comma list of specs (``"reference,rw:kernel=numpy"``,
    grammar in :mod:`adapters.registry`) or a list of specs; checked before anything runs.
    ``dt``: engine time step (s; default the scenario's); ``output_rate_hz``: sampling rate (default the
    scenario's).  ``out_dir``: write the run directory there (summary.csv, timeseries.csv, run.json and,
    with ``report``, index.html; atomically); None keeps the result in memory only.
    ``isolate``: each engine in its own child process (a crash or a hang, with wall-time limit
    ``timeout`` s, costs only that engine's rows), ``jobs`` of them at a time.
    ``progress(engine, stage, n_stages, fraction)``: called as the engines run (isolated engines'
    progress is polled from their processes);
    ``on_engine_done(run)``: called when an engine finishes.  ``engine_options``: engine -> {option:
    value} added to the specs.
    """
    plan = compile_mission(source)
    specs, notes = parse_engine_list(engines)
    specs = with_options(specs, engine_options)
    result = run_plan(plan, specs, dt=dt, output_rate_hz=output_rate_hz, notes=notes, progress=progress,
                      isolate=isolate, timeout=timeout, jobs=jobs, on_engine_done=on_engine_done)
    if out_dir is not None:
        from harness.ops.rundir import write_run_directory

        write_run_directory(result, Path(out_dir), report=report)
    return result
