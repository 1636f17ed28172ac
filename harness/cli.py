"""Command-line interface: ``msr-harness validate|export|run|report|check|bench|nightly|history|sweep``.

Bad input ends in one line ``error: FILE: field: what is wrong`` and exit code 2, with no traceback
and no output file written.  Set MSR_DEBUG=1 to see tracebacks of internal errors.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from adapters.base import EngineError
from harness.errors import InputError, UsageError
from harness.outputs import check_output_dir
from harness.model.topology import TopologyError
from harness.ops import bench, fuzz, nightly, sweep
from reports import cli as report_cli

EXIT_BAD_INPUT = 2
CLIError = UsageError  # the name sub-commands raise


class ProgressPrinter:
    """Progress of the engines on ``stream``: a line updated in place on a terminal; one line per
    engine and finished stage otherwise (a log file or a CI job gets no silent minutes)."""

    def __init__(self, stream):
        self.stream = stream
        self.tty = stream.isatty()
        self.done: set = set()

    def __call__(self, engine, stage, n_stages, fraction):
        if self.tty:
            self.stream.write(f"\r  {engine:<12s} stage {stage}/{n_stages} {fraction * 100:5.1f}%\x1b[K")
        elif fraction >= 1.0 and (engine, stage) not in self.done:
            self.done.add((engine, stage))
            self.stream.write(f"  {engine}: stage {stage}/{n_stages} done\n")
        self.stream.flush()

    def engine_done(self, run):
        status = run.status if run.status == "ok" else f"{run.status}: {run.message}"
        self.stream.write(("\r\x1b[K" if self.tty else "") + f"  {run.engine}: {status} ({run.wall_time_s:.1f} s)\n")
        self.stream.flush()


def cmd_validate(args) -> int:
    from harness.mission.plan import compile_mission

    plan = compile_mission(args.scenario)
    sc = plan.source
    print(f"{plan.path}: ok — scenario {sc.name!r}")
    print(f"  modules: {len(sc.modules)} x {next(iter(sc.modules.values())).mass:g} kg (edge {sc.edge:g} m), "
          f"platform {sc.platform.mass:g} kg, total mass {sc.total_mass:.6g} kg")
    for stage in plan.stages:
        lat = stage.lattice
        L = " ".join(str(v) for v in lat.inboard_list)
        moving = ", ".join(f"m{m} {d:+g} deg" for m, d in sc.stages[stage.index].motion_deg.items()) or "none"
        print(f"  stage {stage.number} ({stage.name}): {lat.n_bodies} bodies, {stage.tree.n_joints} hinges, L = ({L}); "
              f"motion {moving}; events {len(stage.events)}; closest module approach {lat.min_distance_cells:.3f} cells")
    return 0


def cmd_export(args) -> int:
    from harness.mission.plan import compile_mission, start_trees
    from harness.model.urdf import tree_to_urdf
    from harness.results.run_result import write_files_atomically

    if args.format != "urdf":
        raise CLIError(f"--format: unsupported format {args.format!r} (supported: urdf)")
    out = Path(args.output)
    if out.is_dir():
        raise CLIError(f"{out}: -o: is a directory")
    plan = compile_mission(args.scenario)
    if not 1 <= args.stage <= len(plan.stages):
        raise CLIError(f"{plan.path}: --stage: must be between 1 and {len(plan.stages)}, got {args.stage}")
    tree = start_trees(plan)[args.stage - 1]
    text = tree_to_urdf(tree, name=f"{plan.name}_stage{args.stage}")
    write_files_atomically(out.parent if str(out.parent) else Path("."), {out.name: text.encode()})
    print(f"wrote {out} ({tree.n_bodies} links, {tree.n_joints} revolute joints, total mass {tree.total_mass:.6g} kg)")
    return 0


def cmd_run(args) -> int:
    from adapters.registry import parse_engine_list
    from harness.api import run_scenario
    from harness.mission.plan import compile_mission

    if args.dt is not None and not args.dt > 0:
        raise CLIError(f"--dt: must be positive, got {args.dt:g}")
    out = Path(args.out)
    if args.jobs < 1:
        raise CLIError(f"--jobs: must be at least 1, got {args.jobs}")
    if args.timeout is not None and not args.timeout > 0:
        raise CLIError(f"--timeout: must be positive, got {args.timeout:g}")
    check_output_dir(out, "--out")
    parse_engine_list(args.engines)  # bad engine lists end here, before any work
    plan = compile_mission(args.scenario)
    printer = ProgressPrinter(sys.stderr)
    result = run_scenario(plan, engines=args.engines, dt=args.dt, out_dir=out, progress=printer,
                          on_engine_done=printer.engine_done, isolate=not args.in_process, timeout=args.timeout,
                          jobs=args.jobs)
    df = result.summary
    for note in result.info.get("notes", []):
        print(f"note: {note}")
    report_cli.warn_unreadable_tolerances(result)
    whole = df[df["stage"] == "all"]
    print(f"wrote {out}/summary.csv, timeseries.csv, run.json" + (", index.html" if (out / "index.html").exists() else ""))
    for _, r in whole.iterrows():
        status = r["status"] if r["status"] == "ok" else f"{r['status']}: {r['message']}"
        print(f"  {r['engine']:<10s} {status:<8s} max attitude {r['max_base_attitude_deg']:.6f} deg, "
              f"attitude error {r['attitude_error_deg']:.3g} deg, wall {r['wall_time_s']:.2f} s")
    return 0 if (whole["status"] == "ok").all() else 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="msr-harness", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    v = sub.add_parser("validate", help="check a scenario file and its lattice feasibility")
    v.add_argument("scenario")
    v.set_defaults(func=cmd_validate)
    e = sub.add_parser("export", help="export the tree of a stage (after its events)")
    e.add_argument("scenario")
    e.add_argument("--stage", type=int, default=1)
    e.add_argument("--format", default="urdf")
    e.add_argument("-o", "--output", required=True)
    e.set_defaults(func=cmd_export)
    r = sub.add_parser("run", help="run a scenario on engines and write summary.csv, timeseries.csv, run.json")
    r.add_argument("scenario")
    r.add_argument("--engines", default="all",
                   help="comma list of engine specs (name, name:key=value, label=module:Class), 'core' or 'all'")
    r.add_argument("--dt", type=float, default=None, help="engine time step (s); default: the scenario's")
    r.add_argument("--out", default="out", help="output directory")
    r.add_argument("--in-process", action="store_true",
                   help="run every engine in this process (default: one child process per engine, so a crash "
                        "inside an engine's C++ code only costs that engine's rows)")
    r.add_argument("--timeout", type=float, default=None, help="wall-time limit per engine (s), isolated runs only")
    r.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="engines run at a time in isolated runs (default: the number of CPUs)")
    r.set_defaults(func=cmd_run)
    for module in (report_cli, bench, nightly, sweep, fuzz):
        module.register(sub)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (InputError, TopologyError, UsageError, EngineError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if os.environ.get("MSR_DEBUG"):
            raise
        print(f"error: internal: {type(exc).__name__}: {exc}".splitlines()[0], file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
