"""``msr-harness plan SCENARIO``: plan every stage's joint paths for little base motion, compare them
with the baselines on the engines, and write the planned scenario and a report.

Outputs in ``--out DIR`` (default ``plan_<scenario name>``), all written at the end, atomically:

* ``planned.toml``: the source scenario with every moving stage's motion replaced by planned
  polynomial tables (absolute angles); ``sequential.toml``: the sequential baseline; ``trapezoid.toml``:
  the source as written (shortened with ``--stages``);
* ``runs/<variant>/``: a run directory (summary.csv, timeseries.csv, run.json) of each variant on
  ``--engines`` (``msr-harness check DIR/runs/planned --claims`` judges it);
* ``plan.csv``: per variant, engine and stage the max and final base attitude, peak joint rate, torque
  and power against their limits; ``tradeoff.csv`` (with ``--durations``): the planned max attitude
  against the stage duration; ``plan.json``: settings, limits, per-stage optimiser facts, timings;
* ``index.html``: the report (self-contained).

The planning's work is set by counts (``--iterations`` per stage, ``--evaluations`` model runs in
all), so the same scenario and options write the same ``planned.toml``, ``sequential.toml`` and
``trapezoid.toml``, byte for byte, at any machine load; wall and CPU times appear only in
``plan.json``, ``index.html`` and the log, as measurements.  ``--max-wall-s S`` is a guard: planning
that runs longer ends in one ``error:`` line and exit code 1, with no file written.

Bad options (an unknown objective, a non-positive limit, a stage count the scenario does not have, an
output path under a file, a bad engine list) end in one ``error:`` line and exit code 2 before any
work, with no file written.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from harness.errors import UsageError
from harness.ops.planner.objectives import OBJECTIVES

#: the defaults of ``--iterations`` and ``--evaluations`` (harness.ops.planner.mission's, repeated here:
#: the command line registers ``plan`` without importing the optimiser; a test checks they agree)
DEFAULT_ITERATIONS = 2000
DEFAULT_EVALUATIONS = 80_000
from harness.outputs import check_output_dir

VARIANTS = ("trapezoid", "sequential", "planned")


def parse_durations(text: str | None) -> list[float]:
    if not text:
        return []
    out = []
    for part in text.split(","):
        try:
            v = float(part)
        except ValueError:
            raise UsageError(f"--durations: cannot read {part.strip()!r} as seconds (a comma list, e.g. 4,6,8)") from None
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f"--durations: every duration must be a positive number of seconds, got {part.strip()}")
        out.append(v)
    return out


def cmd_plan(args) -> int:
    from adapters.registry import parse_engine_list
    from harness.ops.run_engines import run_plan
    from harness.ops.planner.guard import PlanningCutShort
    from harness.ops.planner.mission import (
        PlanSettings,
        duration_tradeoff,
        load_source,
        plan_mission,
    )
    from harness.ops.planner.report_data import plan_info, plan_table
    from harness.ops.rundir import run_files
    from harness.results.claims import evaluate_claims
    from harness.results.run_result import csv_bytes, write_files_atomically
    from reports.plan_html import render_plan

    settings = PlanSettings(objective=args.objective, limit_deg=args.limit_deg, knots=args.knots,
                            iterations=args.iterations, moving_only=args.moving_only, stages=args.stages,
                            evaluations=args.evaluations, max_wall_s=args.max_wall_s, workers=args.workers,
                            dt=args.dt, first_order_dt=args.first_order_dt)
    settings.check()
    durations = parse_durations(args.durations)
    out = Path(args.out) if args.out else None
    if out is not None:
        check_output_dir(out, "--out")
    specs, engine_notes = parse_engine_list(args.engines)
    source = load_source(args.scenario, args.stages)  # bad scenario / --stages end here
    out = out or Path(f"plan_{source.name}")
    check_output_dir(out, "--out")

    def log(line):
        print(line, file=sys.stderr, flush=True)

    log(f"plan: {source.name}, {len(source.stages)} stage(s), objective {settings.objective}, limit "
        f"{settings.limit_deg:g} deg, at most {settings.iterations} SLSQP iterations per stage and "
        f"{settings.evaluations} model runs of the searches in all")
    try:
        result = plan_mission(args.scenario, settings, log=log)
    except PlanningCutShort as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    log(f"plan: planning took {result.evaluations} model runs, {result.cpu_s:.1f} s CPU, {result.wall_s:.1f} s wall")
    tradeoff = []
    t_trade = time.process_time()
    if durations:
        log(f"plan: trade-off against the stage duration ({', '.join(f'{d:g}' for d in durations)} s)")
        try:
            tradeoff = duration_tradeoff(args.scenario, durations, settings, log=log)
        except PlanningCutShort as exc:
            print(f"error: {exc} (--durations: each duration's planning has its own guard)", file=sys.stderr)
            return 1
        ok = [r["duration_s"] for r in tradeoff if r["meets_limit"] and r["constraints_met"]]
        log(f"plan: shortest stage duration meeting {settings.limit_deg:g} deg on the R-W engine: "
            + (f"{min(ok):g} s" if ok else "none of those tried"))
    trade_cpu = time.process_time() - t_trade
    texts = {"trapezoid": result.trapezoid_text, "sequential": result.sequential_text, "planned": result.planned_text}
    plans = {"trapezoid": result.plan, "sequential": result.sequential_plan, "planned": result.planned_plan}
    runs, claims = {}, {}
    for variant in VARIANTS:
        if plans[variant] is None:
            result.notes.append(f"the {variant} scenario fails the lattice check: not run")
            log(f"plan: {result.notes[-1]}")
            continue
        log(f"plan: running the {variant} scenario on {', '.join(s.label for s in specs)}")
        res = run_plan(plans[variant], specs, notes=engine_notes, isolate=not args.in_process, jobs=args.jobs)
        runs[variant] = res
        claims[variant] = evaluate_claims(res)
    table = plan_table(result, runs)
    info = plan_info(result, runs, claims, tradeoff, trade_cpu, [s.label for s in specs])
    files = {f"{v}.toml": texts[v].encode() for v in VARIANTS}
    files["plan.csv"] = csv_bytes(table)
    files["plan.json"] = json.dumps(info, indent=2, default=str).encode()
    if tradeoff:
        import pandas as pd

        files["tradeoff.csv"] = csv_bytes(pd.DataFrame(tradeoff))
    files["index.html"] = render_plan(result, runs, table, info, tradeoff).encode()
    write_files_atomically(out, files)
    for variant, res in runs.items():
        write_files_atomically(out / "runs" / variant, run_files(res, report=False))
    whole = table[table["stage"] == "all"]
    for variant in VARIANTS:
        rows = whole[whole["variant"] == variant]
        worst = rows["max_base_attitude_deg"].max()
        log(f"  {variant:<10s} max base attitude over the mission {worst:.4f} deg (worst engine); "
            + ", ".join(f"{r.engine} {r.max_base_attitude_deg:.4f}" for r in rows.itertuples()))
    print(f"wrote {out}/planned.toml, sequential.toml, trapezoid.toml, plan.csv, plan.json, index.html"
          + (", tradeoff.csv" if tradeoff else "") + f" and runs/{{{','.join(runs)}}}")
    planned = whole[whole["variant"] == "planned"]
    return 0 if (planned["max_base_attitude_deg"] <= settings.limit_deg).all() else 1


def register(subparsers) -> None:
    p = subparsers.add_parser("plan", help="plan joint paths that turn the base little; compare with the paper's "
                                           "trapezoids and a sequential schedule on the engines")
    p.add_argument("scenario", help="lattice scenario file (TOML)")
    p.add_argument("--objective", default="max-attitude",
                   help=f"what each stage minimises: {', '.join(OBJECTIVES)} (default: max-attitude)")
    p.add_argument("--limit-deg", type=float, default=0.32,
                   help="bound on the base attitude (deg): the effort objective's constraint, and the report's "
                        "target (default: 0.32, the paper's claim)")
    p.add_argument("--stages", type=int, default=None, help="plan only the first K stages (default: all)")
    p.add_argument("--knots", type=int, default=8, help="interior quintic knots per joint and stage (default: 8)")
    p.add_argument("--iterations", type=int, default=DEFAULT_ITERATIONS,
                   help=f"SLSQP iterations per stage at most (default: {DEFAULT_ITERATIONS})")
    p.add_argument("--evaluations", type=int, default=DEFAULT_EVALUATIONS, metavar="N",
                   help="model runs (evaluations of a path on the planner's model, the Jacobian's included) of the "
                        "SLSQP searches of all stages together; each stage gets a share of what the earlier ones "
                        "left, in proportion to its straight-line max attitude over the limit, and its search stops "
                        "at the end of the iteration that reaches it (the final projection onto the constraints adds "
                        f"its own runs) (default: {DEFAULT_EVALUATIONS}; the work is set by these counts, so the same "
                        "options give the same planned.toml at any machine load)")
    p.add_argument("--max-wall-s", type=float, default=None, metavar="S",
                   help="guard: planning that takes longer than S s of wall time (each --durations planning "
                        "separately) ends with an error, exit code 1 and no file written (default: none)")
    p.add_argument("--workers", type=int, default=0,
                   help="threads of the optimiser's finite-difference Jacobian; the result does not depend on "
                        "them (default: 0, the CPUs available)")
    p.add_argument("--moving-only", action="store_true",
                   help="plan only the joints the stage moves (default: every free joint; the others return to "
                        "their angle)")
    p.add_argument("--dt", type=float, default=None,
                   help="engine time step (s) written into the planned and sequential scenarios (default: the "
                        "source's); the first-order engines' error grows with the motion's accelerations")
    p.add_argument("--first-order-dt", type=float, default=None, metavar="S",
                   help="time step (s) of the first-order engines (DART, PyBullet) in those scenarios, written as "
                        "scenario.engine_dt (default: a tenth of their dt; 0: their dt)")
    p.add_argument("--durations", default=None, metavar="S1,S2,...",
                   help="also plan the mission with every stage lasting each of these durations (s) and report the "
                        "max attitude against the duration")
    p.add_argument("--engines", default="all", help="engines the three variants run on (default: all)")
    p.add_argument("--in-process", action="store_true", help="run the engines in this process (default: isolated)")
    p.add_argument("--jobs", type=int, default=2, help="engines run at a time in isolated runs (default: 2)")
    p.add_argument("--out", default=None, help="output directory (default: plan_<scenario name>)")
    p.set_defaults(func=cmd_plan)
