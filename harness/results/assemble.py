"""A run's result from its engines' runs: the timeseries frame, the per-stage summary and run.json."""
from __future__ import annotations

from harness.results.provenance import run_info
from harness.results.run_result import RunResult, timeseries_frame
from harness.results.summary import summarize


def assemble_result(plan, runs, dt: float, output_rate_hz: float | None = None, notes=(),
                    settings: dict | None = None) -> RunResult:
    """The :class:`RunResult` of ``runs`` (EngineRun list, reference first) of ``plan`` (in memory)."""
    ts = timeseries_frame(runs, plan.columns)
    summary = summarize(ts, runs)
    info = run_info(plan, runs, dt, output_rate_hz, notes, settings)
    return RunResult(summary, ts, None, info, runs=list(runs))
