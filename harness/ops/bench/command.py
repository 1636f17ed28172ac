"""The ``msr-harness bench`` command: orchestration of the measures, the output files, the CLI.

Engines are interleaved case by case (so a change of machine load hits every engine alike); the
reference runs first on every case and its run is what the other engines' errors are measured
against.  Every measurement with the harness around it is one :func:`harness.sim.runner.run_engine`
run on a timed engine (:func:`harness.ops.bench.measure.timed_run`); the native measurement times
the engine's own step calls (:func:`harness.ops.bench.measure.native_run`).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from adapters.registry import EngineSpec
from harness.errors import UsageError
from harness.outputs import check_output_dir, check_output_file
from harness.resources import PAPER_MISSION, shipped
from harness.ops.bench.analysis import add_native_ratios, add_ratios, stdout_table, summarize_bench
from harness.ops.bench.cases import ROBOTS, BenchCase, generated_case, mission_case, paper_stage_case, robot_case
from harness.ops.bench.errors import (
    AGREE_ATTITUDE_ABS_DEG,
    AGREE_ATTITUDE_REL,
    AGREE_TORQUE_REL,
    ERROR_KEYS,
    agreement,
    reference_scales,
    run_errors,
)
from harness.ops.bench.measure import TimedRun, make_engine, native_run, timed_run
from harness.ops.bench.settings import GENERATED_KINDS, MEASURES, ROBOTS_KIND, SCALING_KINDS, BenchSettings, engine_specs

CSV_COLUMNS = [
    "engine", "options", "label", "measure", "case", "kind", "n_modules", "n_bodies", "dt", "accuracy_option",
    "repeat", "steps", "sim_s", "wall_s", "load_s", "us_per_step", "wall_per_sim_s", "ratio_to_pinocchio",
    "native_us_per_step", "adapter_to_native",
    "attitude_error_deg", "max_attitude_error_deg", "torque_error_rel", "peak_torque_error_rel",
    "step_s", "engine_sampling_s", "harness_s", "harness_share",
    "nominal_order", "stepping", "status", "message",
]
REFERENCE = EngineSpec("reference")


def _is_reference(spec: EngineSpec) -> bool:
    return spec.name == "reference" and not spec.options and not spec.target


class Bench:
    def __init__(self, specs: list[EngineSpec], settings: BenchSettings, log=print):
        self.specs = specs
        self.settings = settings
        self.rows: list[dict] = []
        self.log = log
        self.refs: dict = {}  # case name -> the reference's EngineRun
        self.info: dict = {"notes": []}

    # -- rows -------------------------------------------------------------------------------
    def _row(self, spec: EngineSpec, measure: str, case: BenchCase, dt: float, repeat: int, sim_s: float, steps: int,
             wall: float, load: float, status: str, message: str, nominal, stepping: str, err: dict | None = None,
             accuracy_option=np.nan) -> dict:
        err = err or {}
        row = dict(engine=spec.name, options=spec.options_text, label=spec.label, measure=measure, case=case.name,
                   kind=case.kind, n_modules=case.n_modules, n_bodies=case.n_bodies, dt=dt,
                   accuracy_option=accuracy_option, repeat=repeat, steps=steps, sim_s=sim_s, wall_s=wall, load_s=load,
                   us_per_step=wall / steps * 1e6 if steps and np.isfinite(wall) else np.nan,
                   wall_per_sim_s=wall / sim_s if sim_s and np.isfinite(wall) else np.nan,
                   ratio_to_pinocchio=np.nan, native_us_per_step=np.nan, adapter_to_native=np.nan,
                   step_s=wall if measure not in ("mission", "native") else np.nan,
                   engine_sampling_s=np.nan, harness_s=np.nan, harness_share=np.nan, nominal_order=nominal,
                   stepping=stepping, status=status, message=message)
        for k in ERROR_KEYS:
            row[k] = err.get(k, np.nan)
        self.rows.append(row)
        return row

    def _run_row(self, spec: EngineSpec, measure: str, case: BenchCase, dt: float, repeat: int, tr: TimedRun,
                 accuracy_option=np.nan) -> dict:
        """A row of a timed run: wall = the timed stepping; errors versus the case's reference."""
        run = tr.run
        ref = self.refs.get(case.name)
        err = run_errors(run, ref) if ref is not None and run is not ref else None
        status, message = run.status, run.message
        if status == "ok" and err is not None:
            bad = agreement(err, reference_scales(ref).attitude_deg)
            if bad:
                status, message = "disagrees", (message + "; " if message else "") + bad
        sim_s = case.sim_s if run.completed else tr.sim_s
        wall = tr.step_s if tr.steps else np.nan
        return self._row(spec, measure, case, dt, repeat, sim_s, tr.steps, wall, tr.load_s, status, message,
                         tr.nominal_order, tr.stepping, err, accuracy_option)

    def _reference(self, case: BenchCase, dt: float) -> TimedRun:
        """Run the reference on the case (once); its run is kept for the errors of the others."""
        tr = timed_run(case.plan, REFERENCE, dt)
        if tr.status != "ok" or not tr.run.completed:
            self.info["notes"].append(f"reference on {case.name}: {tr.status}: {tr.run.message or 'did not complete'}")
        else:
            self.refs[case.name] = tr.run
        return tr

    # -- measures ---------------------------------------------------------------------------
    def scaling_cases(self) -> list[BenchCase]:
        s = self.settings
        cases = []
        for kind in s.kinds:
            if kind in GENERATED_KINDS:
                cases += [generated_case(kind, n, s.scaling_horizon, output_rate_hz=s.scaling_output_rate_hz,
                                         dt=s.scaling_dt) for n in s.ns]
            elif kind == ROBOTS_KIND:
                for name in s.robots:
                    try:
                        cases.append(robot_case(name, s.scaling_horizon, s.scaling_output_rate_hz, s.scaling_dt))
                    except (FileNotFoundError, ValueError) as exc:  # no URDF, or a URDF the loader refuses
                        self.info["notes"].append(f"robot {name} not measured: {exc}")
                        self.log(f"robot {name} not measured: {exc}")
        return cases

    def run_scaling(self, cases: list[BenchCase], native: bool) -> None:
        s = self.settings
        for case in cases:
            self.log(f"scaling {case.name}: {case.n_bodies} bodies, {case.sim_s:g} s at dt {s.scaling_dt * 1e3:g} ms")
            slow: set = set()
            ref = self._reference(case, s.scaling_dt)
            for r in range(1, s.repeats + 1):
                for spec in self.specs:
                    if spec.label in slow:
                        continue
                    tr = ref if (r == 1 and _is_reference(spec)) else timed_run(case.plan, spec, s.scaling_dt, s.budget_s)
                    row = self._run_row(spec, "scaling", case, s.scaling_dt, r, tr)
                    self._print_row(row)
                    if tr.status != "ok" or not tr.run.completed or not tr.step_s <= s.budget_s / 3:
                        slow.add(spec.label)
            if native:
                self.run_native(case)

    def run_native(self, case: BenchCase) -> None:
        s = self.settings
        for spec in self.specs:
            nr = native_run(case.plan, spec, s.scaling_dt, s.native_warmup_steps, s.native_steps, s.native_repeats,
                            s.budget_s / 3)
            message = nr.message or f"{len(nr.repeat_us)} repeat(s) of {nr.steps // max(len(nr.repeat_us), 1)} native_step calls"
            row = self._row(spec, "native", case, s.scaling_dt, 1, nr.sim_s, nr.steps, nr.wall_s, nr.load_s, nr.status,
                            message, nr.nominal_order, nr.stepping)
            row["us_per_step"] = row["native_us_per_step"] = nr.us_per_step
            self._print_row(row)

    def run_accuracy(self, mission) -> None:
        s = self.settings
        case = paper_stage_case(mission, s.accuracy_duration, s.accuracy_accel, s.accuracy_output_rate_hz, s.scaling_dt)
        self.log(f"accuracy {case.name}: {case.n_bodies} bodies, steps {', '.join(f'{d * 1e3:g}' for d in s.dts)} ms")
        self._reference(case, s.scaling_dt)
        adaptive = {spec.label: self._adaptive(spec) for spec in self.specs}
        for dt in s.dts:
            for spec in self.specs:
                if _is_reference(spec) or adaptive[spec.label]:
                    continue
                tr = timed_run(case.plan, spec, dt, s.budget_s)
                self._print_row(self._run_row(spec, "accuracy", case, dt, 1, tr))
        # error-controlled engines: sweep their accuracy option, output grid = the sample grid
        for spec in self.specs:
            if _is_reference(spec) or not adaptive[spec.label]:
                continue
            given = "accuracy" in spec.kwargs
            for acc in ((spec.kwargs["accuracy"],) if given else s.drake_accuracies):
                tr = timed_run(case.plan, spec, s.scaling_dt, s.budget_s, {} if given else {"accuracy": acc})
                self._print_row(self._run_row(spec, "accuracy", case, np.nan, 1, tr, accuracy_option=acc))

    @staticmethod
    def _adaptive(spec: EngineSpec) -> bool:
        engine, _, _ = make_engine(spec, 1e-3)
        if engine is None:
            return False
        try:
            return engine.stepping == "adaptive"
        finally:
            engine.close()

    def run_mission(self, case: BenchCase, compile_s: float) -> None:
        """The mission through run_engine on timed engines: its time split per engine."""
        from harness.sim.grid import prepare_grids

        plan = case.plan
        dt = plan.dt
        t = time.perf_counter()
        prepare_grids(plan, [dt])  # as an isolated run does once for all its engines
        grids_s = time.perf_counter() - t
        self.log(f"mission {case.name}: {plan.duration:g} s at dt {dt * 1e3:g} ms (run_engine, engine calls timed "
                 f"inside it; plan compiled once in {compile_s:.2f} s, its grids made in {grids_s:.3f} s)")
        for spec in self.specs:
            tr = self._reference(case, dt) if _is_reference(spec) else timed_run(plan, spec, dt)
            run = tr.run
            row = self._run_row(spec, "mission", case, dt, 1, tr)
            row.update(wall_s=run.wall_time_s, us_per_step=run.wall_time_s / run.steps * 1e6 if run.steps else np.nan,
                       wall_per_sim_s=run.wall_time_s / row["sim_s"] if row["sim_s"] else np.nan)
            row_step = self._row(spec, "mission_stepping", case, dt, 1, row["sim_s"], tr.steps,
                                 tr.step_s if tr.steps else np.nan, tr.load_s, run.status,
                                 "engine.step calls inside run_engine", tr.nominal_order, tr.stepping)
            if run.wall_time_s > 0 and tr.steps:
                load_s = tr.load_s if np.isfinite(tr.load_s) else 0.0
                harness_s = run.wall_time_s - tr.step_s - load_s - tr.sampling_s
                for r in (row, row_step):
                    r.update(step_s=tr.step_s, engine_sampling_s=tr.sampling_s, harness_s=harness_s,
                             harness_share=harness_s / run.wall_time_s)
            self._print_row(row)
            self._print_row(row_step)
        self.info["mission"] = {"scenario": str(self.settings.scenario), "name": case.name, "duration_s": plan.duration,
                                "dt": dt, "compile_s": compile_s, "grids_s": grids_s}

    # -- driver -----------------------------------------------------------------------------
    def run(self) -> pd.DataFrame:
        s = self.settings
        self.info["started"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        self.info["load_average_start"] = list(os.getloadavg())
        t0 = time.perf_counter()
        if "mission" in s.measures or "accuracy" in s.measures:
            mission, compile_s = mission_case(s.scenario, s.mission_stage_duration, s.mission_stage_accel)
        if "mission" in s.measures:
            self.run_mission(mission, compile_s)
        if "scaling" in s.measures or "native" in s.measures:
            cases = self.scaling_cases()
            if "scaling" in s.measures:
                self.run_scaling(cases, native="native" in s.measures)
            else:
                for case in cases:
                    self.run_native(case)
        if "accuracy" in s.measures:  # stage 1's tree and displacements: the same with shortened stages
            self.run_accuracy(mission.plan)
        self.info["bench_wall_s"] = time.perf_counter() - t0
        self.info["load_average_end"] = list(os.getloadavg())
        df = pd.DataFrame(self.rows, columns=CSV_COLUMNS)
        add_ratios(df)
        add_native_ratios(df)
        return df

    def _print_row(self, row: dict) -> None:
        what = row["measure"]
        dt = f"dt {row['dt'] * 1e3:g} ms" if np.isfinite(row["dt"]) else f"acc {row['accuracy_option']:g}"
        err = row["attitude_error_deg"]
        text = (f"  {row['label']:<24s} {what:<16s} {row['case']:<22s} {dt:<12s} r{row['repeat']} "
                f"{row['status']:<11s} {_fmt(row['us_per_step'], 'us/step', '.0f')} {_fmt(row['wall_s'], 's', '.2f')}"
                f" att.err {_fmt(err, 'deg', '.2e')}")
        if row["status"] != "ok" and row["message"]:
            text += f"  [{row['message'][:90]}]"
        self.log(text)


def _fmt(v, unit, spec) -> str:
    return f"{v:{spec}} {unit}" if isinstance(v, (int, float)) and np.isfinite(v) else f"- {unit}"


# ----------------------------------------------------------------------------------------------
# output


def write_bench(out: Path, df: pd.DataFrame, summary: pd.DataFrame, info: dict) -> list[str]:
    from harness.results.run_result import write_files_atomically

    files = {
        "bench.csv": df.to_csv(index=False, float_format="%.9g").encode(),
        "bench_summary.csv": summary.to_csv(index=False, float_format="%.9g").encode(),
    }
    try:
        from reports.bench_html import render_bench_html

        files["bench.html"] = render_bench_html(df, summary, info).encode()
    except ImportError as exc:  # the HTML needs plotly; the CSV does not
        info.setdefault("notes", []).append(f"bench.html not written: {exc}")
    info["files"] = sorted(list(files) + ["bench.json"])
    files["bench.json"] = json.dumps(info, indent=2, default=_json_default).encode()
    write_files_atomically(out, files)
    return info["files"]


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def run_bench(engines: str | None = None, quick: bool = False, out_dir=None, log=print, **settings) -> tuple:
    """Run the bench; returns (bench DataFrame, summary DataFrame, info dict)."""
    from harness.ops.bench.markdown import cpu_model
    from harness.results.lockfile import compare_with_lock
    from harness.results.provenance import git_revision, machine, package_versions

    if not settings.get("scenario"):
        settings["scenario"] = str(shipped(PAPER_MISSION))
    s = BenchSettings.make(quick, **settings)
    specs, notes = engine_specs(engines, quick)
    bench = Bench(specs, s, log=log)
    df = bench.run()
    ref_scales = {}
    for case, ref in bench.refs.items():
        sc = reference_scales(ref)
        ref_scales[case] = (sc.attitude_deg, sc.torque)
    summary = summarize_bench(df, ref_scales)
    info = dict(bench.info)
    info.update({
        "settings": {k: getattr(s, k) for k in s.__dataclass_fields__},
        "engines": [sp.label for sp in specs],
        "notes": notes + bench.info["notes"],
        "reference_scales": {c: {"attitude_excursion_deg": a, "peak_torque": t} for c, (a, t) in ref_scales.items()},
        "agreement_bounds": {"attitude_rel": AGREE_ATTITUDE_REL, "attitude_abs_deg": AGREE_ATTITUDE_ABS_DEG,
                             "torque_rel": AGREE_TORQUE_REL},
        "git_revision": git_revision(),
        "machine": machine(),
        "cpu_count": os.cpu_count(),
        "cpu_model": cpu_model(),
        "packages": package_versions(),
        "lock": compare_with_lock().as_dict(),
    })
    if out_dir is not None:
        write_bench(Path(out_dir), df, summary, info)
    return df, summary, info


# ----------------------------------------------------------------------------------------------
# CLI


def _floats(text: str) -> tuple:
    try:
        vals = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma list of numbers, got {text!r}") from None
    if not vals or any(not v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"expected positive numbers, got {text!r}")
    return vals


def _ints(text: str) -> tuple:
    vals = _floats(text)
    if any(v != int(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected whole numbers, got {text!r}")
    return tuple(int(v) for v in vals)


def _names(text: str | None, option: str, known) -> tuple | None:
    if text is None:
        return None
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    if not names:
        raise UsageError(f"{option}: empty list (choose from {', '.join(known)})")
    for v in names:
        if v not in known:
            raise UsageError(f"{option}: unknown {option.strip('-').rstrip('s')} {v!r} ({', '.join(known)})")
    return names


def markdown_path(args) -> Path | None:
    """``--markdown FILE``: FILE; ``--markdown`` alone: OUT/bench.md; absent: None."""
    if args.markdown is None:
        return None
    return Path(args.markdown) if args.markdown else Path(args.out) / "bench.md"


def cmd_bench(args) -> int:
    from harness.ops.bench.markdown import bench_markdown

    out = Path(args.out)
    over = dict(ns=args.ns, dts=tuple(d * 1e-3 for d in args.dts_ms) if args.dts_ms else None, repeats=args.repeats,
                budget_s=args.budget, measures=_names(args.measures, "--measures", MEASURES), scenario=args.scenario,
                kinds=_names(args.kinds, "--kinds", SCALING_KINDS), robots=_names(args.robots, "--robots", tuple(ROBOTS)))
    if args.repeats is not None and args.repeats < 1:
        raise UsageError(f"--repeats: must be at least 1, got {args.repeats}")
    if args.budget is not None and not args.budget > 0:
        raise UsageError(f"--budget: must be positive, got {args.budget:g}")
    check_output_dir(out, "--out")
    md = markdown_path(args)
    if md is not None:
        check_output_file(md, "--markdown")
    engine_specs(args.engines, args.quick)  # unknown engines or malformed options: one line, exit 2
    t0 = time.perf_counter()
    df, summary, info = run_bench(args.engines, quick=args.quick, out_dir=out, **over)
    written = [str(out / f) for f in info.get("files", [])]
    if md is not None:
        md.parent.mkdir(parents=True, exist_ok=True)
        tmp = md.with_name(md.name + ".tmp")
        tmp.write_text(bench_markdown(df, summary, info))
        os.replace(tmp, md)
        written.append(str(md))
    print()
    print(f"machine: {info['cpu_count']} cores ({info['cpu_model']}), load average {info['load_average_start'][0]:.2f} "
          f"at start, {info['load_average_end'][0]:.2f} at end; times relative to pinocchio ('x pin') travel between "
          "machines")
    print(stdout_table(df, summary))
    print(f"\nwrote {', '.join(written)} in {time.perf_counter() - t0:.1f} s")
    problem = unmeasured(df)
    if problem:
        print(f"error: bench: {problem}", file=sys.stderr)
        return 1
    return 0


def unmeasured(df) -> str:
    """What the bench did not measure, in one line: no measurement at all, or the engines without
    a single successful row (their rows stay in the files); "" when every engine was measured."""
    if df.empty or not (df["status"] == "ok").any():
        return "no measurement succeeded" + (f" (first: {df['message'].iloc[0]})" if len(df) else " (no rows)")
    ok = df.groupby("label", sort=False)["status"].apply(lambda s: (s == "ok").any())
    failed = [label for label, good in ok.items() if not good]
    if not failed:
        return ""
    first = df[df["label"] == failed[0]]["message"].iloc[0]
    return f"no measurement of {', '.join(failed)} succeeded (first: {first})"


def register(subparsers) -> None:
    b = subparsers.add_parser("bench", help="cost per step, scaling with module count and accuracy per cost of every engine")
    b.add_argument("--engines", default=None,
                   help="comma list (options after ':' e.g. mujoco:integrator=euler), 'core' or 'all' (default: all "
                        "installed engines plus the mujoco-euler and drake-discrete variants)")
    b.add_argument("--quick", action="store_true",
                   help="smoke test: N = 10, 50, the UR5, steps 4, 2, 1 ms, one repeat, short horizons")
    b.add_argument("--out", default="out/bench", help="output directory (bench.csv, bench_summary.csv, bench.json, bench.html)")
    b.add_argument("--ns", type=_ints, default=None, help="module counts of the generated trees (default 10,25,50,100,200)")
    b.add_argument("--kinds", default=None, help=f"scaling cases: subset of {','.join(SCALING_KINDS)}")
    b.add_argument("--robots", default=None, help=f"robots of the robots kind: subset of {','.join(ROBOTS)} "
                                                  "(default all; --quick: ur5)")
    b.add_argument("--dts-ms", type=_floats, default=None, help="swept time steps in ms (default 8,4,2,1,0.5,0.25,0.125)")
    b.add_argument("--repeats", type=int, default=None, help="repeats of each scaling measurement (default 3)")
    b.add_argument("--budget", type=float, default=None, help="seconds per timed run before it is stopped (default 120)")
    b.add_argument("--measures", default=None, help=f"subset of {','.join(MEASURES)}")
    b.add_argument("--scenario", default=None, help="mission scenario (default: the shipped paper mission)")
    b.add_argument("--markdown", nargs="?", const="", default=None, metavar="FILE",
                   help="also write the results as Markdown tables to FILE (without FILE: OUT/bench.md)")
    b.set_defaults(func=cmd_bench)
