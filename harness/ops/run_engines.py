"""Run a compiled mission plan on a list of engines, in this process or each engine isolated in its
own child process, and assemble the result: the one engine-running step of ``msr-harness run``
(:func:`harness.api.run_scenario`) and of the commands built on it (``msr-harness plan``)."""
from __future__ import annotations

from adapters.registry import EngineSpec
from harness.mission.plan import MissionPlan
from harness.results.assemble import assemble_result
from harness.results.run_result import RunResult
from harness.sim.runner import run_engine


def engine_steps(plan: MissionPlan, specs, dt: float | None = None) -> tuple[float, dict]:
    """(the run's time step: ``dt``, else the plan's; label -> step of each engine that steps at another
    one, the scenario's ``engine_dt``: run.json's ``settings.engine_dt``)."""
    base = plan.step_for("", dt)
    steps = {s.label: plan.step_for(s.name, dt) for s in specs}
    return base, {label: step for label, step in steps.items() if step != base}


def run_plan(plan: MissionPlan, specs: list[EngineSpec], dt: float | None = None, output_rate_hz: float | None = None,
             notes=(), progress=None, isolate: bool = False, timeout: float | None = None, jobs: int = 1,
             on_engine_done=None) -> RunResult:
    """Every engine of ``specs`` on ``plan`` (arguments as in :func:`harness.api.run_scenario`).  ``dt``
    given: every engine steps at it; else each engine at the plan's step for it
    (:meth:`~harness.mission.plan.MissionPlan.step_for`: the scenario's ``engine_dt`` or ``dt``)."""
    base, own = engine_steps(plan, specs, dt)
    if isolate:
        from harness.ops.isolation import run_plan_isolated

        runs = run_plan_isolated(plan, specs, dt=dt, timeouts={"default": timeout}, output_rate_hz=output_rate_hz,
                                 jobs=jobs, on_engine_done=on_engine_done, progress=progress)
        settings = {"isolation": "one child process per engine", "timeout_s": timeout, "jobs": jobs}
    else:  # one process: the engines share each stage's grids (harness.sim.grid.stage_grid's cache)
        runs = []
        for s in specs:
            runs.append(run_engine(plan, s, dt=own.get(s.label, base), output_rate_hz=output_rate_hz, progress=progress))
            if on_engine_done is not None:
                on_engine_done(runs[-1])
        settings = {}
    if own:
        settings["engine_dt"] = own
    return assemble_result(plan, runs, base, output_rate_hz, list(notes), settings)
