"""Command-line interface: ``msr-harness validate|export|run|...``.

Bad input ends in one line ``error: FILE: field: what is wrong`` and exit code 2, with no traceback
and no output file written.  Set MSR_DEBUG=1 to see tracebacks of internal errors.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from adapters.base import EngineError
from harness.mission.scenario import ScenarioError
from harness.model.topology import TopologyError

EXIT_BAD_INPUT = 2


class CLIError(Exception):
    """A one-line user-facing error (exit code 2)."""


def _progress_printer(stream):
    if not stream.isatty():
        return None

    def show(engine, stage, n_stages, fraction):
        stream.write(f"\r  {engine:<10s} stage {stage}/{n_stages} {fraction * 100:5.1f}%")
        if stage == n_stages and fraction >= 1.0:
            stream.write("\n")
        stream.flush()

    return show


def cmd_validate(args) -> int:
    from harness.mission.feasibility import check_feasibility
    from harness.mission.plan import stage_trees
    from harness.mission.scenario import load_scenario

    sc = load_scenario(args.scenario)
    plans = check_feasibility(sc)
    trees = stage_trees(sc)
    print(f"{sc.path}: ok — scenario {sc.name!r}")
    print(f"  modules: {len(sc.modules)} x {next(iter(sc.modules.values())).mass:g} kg (edge {sc.edge:g} m), "
          f"platform {sc.platform.mass:g} kg, total mass {sc.total_mass:.6g} kg")
    for plan, tree, stage in zip(plans, trees, sc.stages):
        L = " ".join(str(v) for v in plan.inboard_list)
        moving = ", ".join(f"m{m} {d:+g} deg" for m, d in stage.motion_deg.items()) or "none"
        print(f"  stage {plan.index + 1} ({stage.name}): {plan.n_bodies} bodies, {tree.n_joints} hinges, L = ({L}); "
              f"motion {moving}; events {len(stage.events)}; closest module approach {plan.min_distance_cells:.3f} cells")
    return 0


def cmd_export(args) -> int:
    from harness.mission.plan import stage_trees
    from harness.mission.scenario import load_scenario
    from harness.model.urdf import tree_to_urdf

    sc = load_scenario(args.scenario)
    if args.format != "urdf":
        raise CLIError(f"unsupported format {args.format!r} (supported: urdf)")
    if not 1 <= args.stage <= len(sc.stages):
        raise CLIError(f"{sc.path}: --stage: must be between 1 and {len(sc.stages)}, got {args.stage}")
    tree = stage_trees(sc)[args.stage - 1]
    text = tree_to_urdf(tree, name=f"{sc.name}_stage{args.stage}")
    from harness.results.run_result import write_files_atomically

    out = Path(args.output)
    if out.is_dir():
        raise CLIError(f"{out}: -o: is a directory")
    write_files_atomically(out.parent if str(out.parent) else Path("."), {out.name: text.encode()})
    print(f"wrote {out} ({tree.n_bodies} links, {tree.n_joints} revolute joints, total mass {tree.total_mass:.6g} kg)")
    return 0


def cmd_run(args) -> int:
    from harness.api import run_scenario

    if args.dt is not None and not args.dt > 0:
        raise CLIError(f"--dt: must be positive, got {args.dt:g}")
    out = Path(args.out)
    if args.jobs < 1:
        raise CLIError(f"--jobs: must be at least 1, got {args.jobs}")
    if args.timeout is not None and not args.timeout > 0:
        raise CLIError(f"--timeout: must be positive, got {args.timeout:g}")
    result = run_scenario(args.scenario, engines=args.engines, dt=args.dt, out_dir=out,
                          progress=_progress_printer(sys.stderr), isolate=not args.in_process, timeout=args.timeout,
                          jobs=args.jobs)
    df = result.summary
    for note in result.info.get("notes", []):
        print(f"note: {note}")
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
    r.add_argument("--engines", default="all", help="comma list (reference,rw,pinocchio,dart,pybullet,exudyn,mujoco,drake), 'core' or 'all'")
    r.add_argument("--dt", type=float, default=None, help="engine time step (s); default: the scenario's")
    r.add_argument("--out", default="out", help="output directory")
    r.add_argument("--in-process", action="store_true",
                   help="run every engine in this process (default: one child process per engine, so a crash "
                        "inside an engine's C++ code only costs that engine's rows)")
    r.add_argument("--timeout", type=float, default=None, help="wall-time limit per engine (s), isolated runs only")
    r.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="engines run at a time in isolated runs (default: the number of CPUs)")
    r.set_defaults(func=cmd_run)
    for register in _extra_commands():
        register(sub)
    return p


def _extra_commands():
    """Sub-commands living in their own modules (reports, benchmarks, nightly)."""
    regs = []
    for mod in ("reports.cli", "harness.ops.bench", "harness.ops.nightly"):
        try:
            m = __import__(mod, fromlist=["register"])
        except ImportError:
            continue
        regs.append(m.register)
    return regs


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ScenarioError, TopologyError, CLIError, EngineError, FileNotFoundError) as exc:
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
