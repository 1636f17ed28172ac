"""Command-line interface: ``msr-harness scenarios|validate|export|view|run|report|check|bench|nightly|history|sweep|fuzz|plan``.

Bad input ends in one line ``error: FILE: field: what is wrong`` and exit code 2, with no traceback
and no output file written.  Set MSR_DEBUG=1 to see tracebacks of internal errors.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from adapters.base import EngineError
from harness.errors import InputError, UsageError, one_line
from harness.outputs import check_output_dir
from harness.model.topology import TopologyError
from harness.ops import bench, fuzz, nightly, sweep
from harness.ops.planner import command as plan_command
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
    import json

    from harness.mission.facts import facts_lines, plan_facts
    from harness.mission.plan import compile_mission

    facts = plan_facts(compile_mission(args.scenario))
    if args.json:
        print(json.dumps(facts, indent=1))
    else:
        print("\n".join(facts_lines(facts)))
    return 0


EXPORT_FORMATS = ("urdf", "mjcf")


def _stage_of(plan, stage) -> int:
    if not 1 <= stage <= len(plan.stages):
        raise CLIError(f"{plan.path}: --stage: must be between 1 and {len(plan.stages)}, got {stage}")
    return stage


def _output_file(path: str, option: str = "-o") -> Path:
    out = Path(path)
    if out.is_dir():
        raise CLIError(f"{out}: {option}: is a directory")
    return out


def cmd_export(args) -> int:
    from harness.mission.plan import compile_mission, start_trees
    from harness.mission.scenario import Scenario
    from harness.model.mesh import MESH_FILE_TYPES, mesh_files, part_shapes, relative_mesh_dir
    from harness.model.mjcf import tree_to_mjcf
    from harness.model.urdf import tree_to_urdf
    from harness.results.run_result import write_files_atomically

    if args.format not in EXPORT_FORMATS:
        raise CLIError(f"--format: unsupported format {args.format!r} (supported: {', '.join(EXPORT_FORMATS)})")
    if args.mesh_format not in MESH_FILE_TYPES:
        raise CLIError(f"--mesh-format: unsupported mesh format {args.mesh_format!r} (supported: {', '.join(MESH_FILE_TYPES)})")
    if args.segments is None:
        from harness.model.mesh import DEFAULT_SEGMENTS

        args.segments = DEFAULT_SEGMENTS
    if args.segments < 8 or args.segments % 4:
        raise CLIError(f"--segments: must be a multiple of 4, at least 8, got {args.segments}")
    out = _output_file(args.output)
    meshes = Path(args.meshes) if args.meshes is not None else None
    if meshes is not None and meshes.exists() and not meshes.is_dir():
        raise CLIError(f"{meshes}: --meshes: not a directory")
    plan = compile_mission(args.scenario)
    stage = _stage_of(plan, args.stage)
    tree = start_trees(plan)[stage - 1]
    name = f"{plan.name}_stage{stage}"
    # every file's contents first: an error leaves no file behind
    files: dict[str, bytes] = {}
    mesh_ref = None
    if meshes is not None:
        if not isinstance(plan.source, Scenario):
            raise CLIError(f"{plan.path}: --meshes: the source has no part geometry")
        files = mesh_files(tree, part_shapes(plan.source.modules, plan.source.platform.size), args.segments,
                           args.mesh_format)
        mesh_ref = relative_mesh_dir(meshes, out)
    if args.format == "urdf":
        text = tree_to_urdf(tree, name=name, mesh_dir=mesh_ref, mesh_file_type=args.mesh_format)
    else:
        text = tree_to_mjcf(tree, name=name, mesh_dir=mesh_ref, mesh_file_type=args.mesh_format)
    if meshes is not None:
        write_files_atomically(meshes, files)
    write_files_atomically(out.parent if str(out.parent) else Path("."), {out.name: text.encode()})
    kinds = sorted({j.kind for j in tree.joints})
    print(f"wrote {out} ({args.format}: {tree.n_bodies} bodies, {tree.n_joints} {'/'.join(kinds) or 'revolute'} joints, "
          f"total mass {tree.total_mass:.6g} kg)" + (f" and {len(files)} {args.mesh_format} meshes in {meshes}" if meshes else ""))
    return 0


def cmd_view(args) -> int:
    from harness.mission.plan import compile_mission
    from harness.mission.scenario import Scenario
    from harness.results.run_result import write_files_atomically
    from reports.view import render_view

    out = _output_file(args.output) if args.output else None
    plan = compile_mission(args.scenario)
    if not isinstance(plan.source, Scenario):
        raise CLIError(f"{plan.path}: the view needs a lattice scenario")
    stages = None if args.stage is None else [_stage_of(plan, args.stage)]
    out = out or Path(f"{plan.name}_view.html")
    page = render_view(plan, stages)
    write_files_atomically(out.parent if str(out.parent) else Path("."), {out.name: page.encode()})
    shown = "every stage" if stages is None else f"stage {stages[0]}"
    print(f"wrote {out} ({len(page.encode()) / 1e6:.1f} MB: {shown} of {plan.name}, start / closest approach / end)")
    return 0


def cmd_run(args) -> int:
    from adapters.registry import parse_engine_list
    from harness.api import run_scenario
    from harness.mission.limits import check_dt
    from harness.mission.plan import compile_mission
    from harness.ops.rundir import report_failure

    out = Path(args.out)
    if args.jobs < 1:
        raise CLIError(f"--jobs: must be at least 1, got {args.jobs}")
    if args.timeout is not None and not (args.timeout > 0 and math.isfinite(args.timeout)):
        raise CLIError(f"--timeout: must be a positive number of seconds, got {args.timeout:g}")
    check_output_dir(out, "--out")
    parse_engine_list(args.engines)  # bad engine lists end here, before any work
    plan = compile_mission(args.scenario)
    if args.dt is not None:
        check_dt(plan, args.dt, "--dt")
    printer = ProgressPrinter(sys.stderr)
    result = run_scenario(plan, engines=args.engines, dt=args.dt, out_dir=out, progress=printer,
                          on_engine_done=printer.engine_done, isolate=not args.in_process, timeout=args.timeout,
                          jobs=args.jobs)
    df = result.summary
    for note in result.info.get("notes", []):
        print(f"note: {note}")
    report_cli.warn_unreadable_tolerances(result)
    whole = df[df["stage"] == "all"]
    written = [n for n in ("summary.csv", "timeseries.csv", "poses.parquet", "run.json", "index.html") if (out / n).exists()]
    print(f"wrote {out}/{', '.join(written)}")
    for _, r in whole.iterrows():
        status = r["status"] if r["status"] == "ok" else f"{r['status']}: {r['message']}"
        print(f"  {r['engine']:<10s} {status:<8s} max attitude {r['max_base_attitude_deg']:.6f} deg, "
              f"attitude error {r['attitude_error_deg']:.3g} deg, wall {r['wall_time_s']:.2f} s")
    failure = report_failure(result)
    if failure:  # the data files are written; the page is incomplete or missing
        print(f"error: {failure}", file=sys.stderr)
        return 1
    return 0 if (whole["status"] == "ok").all() else 1


def version_text() -> str:
    """``msr-harness VERSION``, with the git revision when the running code is a checkout."""
    from importlib import metadata

    from harness.results.provenance import git_revision

    try:
        version = metadata.version("msr-harness")
    except metadata.PackageNotFoundError:  # a checkout used without installing it
        from harness import __version__ as version
    rev = git_revision()
    return f"msr-harness {version}" + (f" (git {rev})" if rev != "unknown" else "")


class VersionAction(argparse.Action):
    """``--version``: computed only when asked for (it may call git)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit()


def cmd_scenarios(args) -> int:
    import tomllib

    from harness.mission.tables.robot import ROBOT_DATA, robot_data_dir
    from harness.resources import shipped_scenarios

    found = shipped_scenarios()
    if not found:
        raise RuntimeError("no shipped scenario found in the installed package")
    width = max(map(len, found))
    have_robot_data = robot_data_dir() is not None
    for name, path in found.items():
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        kind = "robot" if "robot" in data else "lattice"
        stages = len(data.get("stages", []))
        needs = (" (needs the robots extra: pip install 'msr-harness[robots]')"
                 if str(data.get("robot", {}).get("urdf", "")).startswith(ROBOT_DATA) and not have_robot_data else "")
        print(f"{name:<{width}s}  {kind:<7s} {stages} stage(s)  {data['scenario'].get('description', '')}{needs}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="msr-harness", description=__doc__.splitlines()[0])
    p.add_argument("--version", action=VersionAction, help="print the package version (and git revision) and exit")
    sub = p.add_subparsers(dest="command", required=True)
    sc = sub.add_parser("scenarios", help="list the shipped scenarios, which every command finds by name from any "
                                          "directory (e.g. run paper_mission, validate robots/ur5_on_satellite)")
    sc.set_defaults(func=cmd_scenarios)
    v = sub.add_parser("validate", help="check a scenario file and its lattice feasibility, and print its stages")
    v.add_argument("scenario")
    v.add_argument("--json", action="store_true",
                   help="print the facts (per stage: L, bodies, hinges, closest approach, every module's cell "
                        "and orientation at the stage end) as one JSON document")
    v.set_defaults(func=cmd_validate)
    e = sub.add_parser("export", help="export the tree of a stage (after its events) as URDF or MJCF, optionally "
                                      "with part meshes")
    e.add_argument("scenario", help="scenario file (TOML)")
    e.add_argument("--stage", type=int, default=1, help="stage number (from 1) whose tree to export, at its start "
                                                        "after its events (default: 1)")
    e.add_argument("--format", default="urdf", help=f"model format: {' or '.join(EXPORT_FORMATS)} (default: urdf)")
    e.add_argument("-o", "--output", required=True, help="model file to write (written atomically)")
    e.add_argument("--meshes", default=None, metavar="DIR",
                   help="also write one mesh file per part into DIR (created if missing) and refer to them from the "
                        "model, relative to the model file's directory (default: no geometry in the model)")
    e.add_argument("--mesh-format", default="stl", help="mesh file format: stl (binary) or obj (default: stl)")
    e.add_argument("--segments", type=int, default=None,
                   help="mesh resolution: segments per great circle of a module's sphere (a multiple of 4, at least 8; "
                        "default: harness.model.mesh.DEFAULT_SEGMENTS, 64)")
    e.set_defaults(func=cmd_export)
    w = sub.add_parser("view", help="write one self-contained HTML page with the assembly in 3D at the start, closest "
                                    "approach and end of every stage (from the plan, no engine run)")
    w.add_argument("scenario", help="scenario file (TOML)")
    w.add_argument("--stage", type=int, default=None, help="show only this stage (number from 1; default: every stage)")
    w.add_argument("-o", "--output", default=None, metavar="FILE.html",
                   help="page to write (default: <scenario name>_view.html in the current directory)")
    w.set_defaults(func=cmd_view)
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
    for module in (report_cli, bench, nightly, sweep, fuzz, plan_command):
        module.register(sub)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (InputError, TopologyError, UsageError, EngineError, FileNotFoundError) as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if os.environ.get("MSR_DEBUG"):
            raise
        print(f"error: internal: {type(exc).__name__}: {one_line(exc)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
