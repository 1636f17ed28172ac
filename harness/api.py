"""Public Python API: run a scenario on engines and get a :class:`RunResult`."""
from __future__ import annotations

import datetime as _dt
import tempfile
from pathlib import Path

import pandas as pd

from adapters.base import resolve_engines
from harness.results.provenance import git_revision, machine, package_versions
from harness.results.run_result import RunResult, write_result
from harness.sim.runner import run_engine
from harness.mission.scenario import load_scenario
from harness.results.summary import summarize


def timeseries_frame(runs) -> pd.DataFrame:
    rows = [r for run in runs for r in run.rows]
    if not rows:
        return pd.DataFrame(columns=["engine", "stage", "t", "side"])
    df = pd.DataFrame(rows)
    first = ["engine", "stage", "t", "side"]
    q = sorted([c for c in df.columns if c.startswith("q_m")], key=lambda c: int(c[3:].split("_")[0]))
    tau = sorted([c for c in df.columns if c.startswith("tau_m")], key=lambda c: int(c[5:]))
    rest = [c for c in df.columns if c not in first + q + tau]
    return df[first + rest + q + tau]


def run_info(scenario, runs, names, dt, output_rate_hz=None, notes=(), settings=None) -> dict:
    """The run.json provenance of a run (scenario, settings, versions, machine, per-engine status)."""
    return {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "scenario": {"path": str(scenario.path), "name": scenario.name, "hash": scenario.raw_hash,
                     "assumptions": scenario.assumptions,
                     "module_mass_kg": {m: s.mass for m, s in scenario.modules.items()},
                     "module_edge_m": scenario.edge,
                     "platform_mass_kg": scenario.platform.mass,
                     "platform_size_m": list(scenario.platform.size),
                     "platform_inertia_kg_m2": scenario.platform.props.inertia.tolist(),
                     "stages": [s.name for s in scenario.stages],
                     "stage_starts_s": [scenario.stage_start(k) for k in range(len(scenario.stages))],
                     "duration_s": scenario.duration},
        "settings": {"engines": list(names), "dt": dt, "output_rate_hz": output_rate_hz or scenario.output_rate_hz,
                     **(settings or {})},
        "notes": list(notes),
        "git_revision": git_revision(),
        "packages": package_versions(),
        "machine": machine(),
        "engines": {
            r.engine: {"status": r.status, "message": r.message, "versions": r.versions, "wall_time_s": r.wall_time_s,
                       "steps": r.steps, "nominal_order": r.nominal_order, "torque_semantics": r.torque_semantics,
                       "events": r.events}
            for r in runs
        },
    }


def run_scenario(path, engines=None, dt=None, out_dir=None, output_rate_hz=None, progress=None,
                 write=True, report=True, engine_options=None, isolate=False, timeout=None, jobs=1) -> RunResult:
    """Run a scenario on engines.

    ``isolate`` runs each engine in its own child process (a crash or a hang of one engine, with
    wall-time limit ``timeout`` s, then only costs that engine's rows); ``jobs`` child processes run
    at a time (each engine's wall time is then measured while others run on the other cores).
    """
    scenario = load_scenario(path)
    names, notes = resolve_engines(engines)
    dt = float(dt or scenario.dt)
    if isolate:
        from concurrent.futures import ThreadPoolExecutor

        from harness.ops.isolation import run_isolated

        def one(name):
            run = run_isolated(path, name, dt=dt, timeout=timeout, engine_options=(engine_options or {}).get(name),
                               output_rate_hz=output_rate_hz)
            if progress is not None:
                progress(name, len(scenario.stages), len(scenario.stages), 1.0)
            return run

        with ThreadPoolExecutor(max_workers=max(1, int(jobs))) as pool:
            runs = list(pool.map(one, names))
    else:
        runs = [run_engine(scenario, name, dt=dt, output_rate_hz=output_rate_hz, progress=progress,
                           engine_options=(engine_options or {}).get(name)) for name in names]
    ts = timeseries_frame(runs)
    summary = summarize(ts, runs)
    settings = {"isolation": "one child process per engine", "timeout_s": timeout, "jobs": jobs} if isolate else {}
    info = run_info(scenario, runs, names, dt, output_rate_hz, notes, settings)
    if out_dir is None and write:
        out_dir = Path(tempfile.mkdtemp(prefix="msr-run-"))
    result = RunResult(summary, ts, Path(out_dir) if out_dir else None, info)
    if write:
        extra = {}
        if report:
            try:
                from reports.html import render_report

                extra["index.html"] = render_report(result).encode()
            except Exception as exc:  # the CSVs are the result: a broken report must not lose them
                note = f"index.html not written: {type(exc).__name__}: {exc}".splitlines()[0]
                result.info.setdefault("notes", []).append(note)
        write_result(result, extra)
    return result
