"""``msr-harness sweep``: a grid of scenario variants run on Dask, and where the paper's claims fail.

Parameters (``--param NAME=START:STOP:N`` for N evenly spaced values, or ``NAME=V1,V2,...``):

* ``modules.mass``: every module's mass (kg), split between its halves by volume as usual;
* ``modules.m<k>.mass``: one module's mass;
* ``platform.mass``: the platform's mass (its inertia follows when it is the uniform box of
  ``platform.size``; an explicit ``platform.inertia`` stays as written);
* ``platform.inertia_scale``: the platform inertia (explicit or box) times this factor;
* ``stages.duration`` / ``stages.accel_time``: every stage's duration / acceleration time;
* ``dt``: the engine time step;
* any other numeric field by its dotted TOML path (``module.sphere_radius``, ``stages[0].duration``,
  ``scenario.output_rate_hz``).

Engines: registered names or ``name=module:Class`` specs (see :mod:`harness.ops.isolation`).  An engine
that takes its Dask worker process down (a segfault) makes that point's rows ``crashed`` once the
scheduler gives up on the task (``distributed.scheduler.allowed-failures``); the other points stand.

Each grid point rewrites the parsed TOML, writes it to a temporary scenario file and loads it (so a
variant is validated like any scenario: a bad value is that point's ``failed`` status and one-line
message), then runs every engine with :func:`harness.sim.runner.run_engine` on a Dask worker: a
``distributed.LocalCluster`` of 2 worker processes by default, an existing scheduler with
``--scheduler ADDRESS``.  The default horizon is the scenario as written; ``--stages N`` keeps only
its first N stages (shorter, for quick looks).

Outputs in ``--out DIR``: ``sweep.csv`` (one row per grid point and engine: parameters, status, the
claim metrics, per-stage values), ``limits.csv`` (for each swept parameter, where each claim
changes from holding to failing, linearly interpolated between the two grid points around the
crossing), ``sweep.json`` and ``index.html`` (one plot per swept parameter).

Claims: the scenario's ``[claims]`` (:mod:`harness.mission.claims`; the paper mission's are the
paper's: max base attitude over the mission <= 0.32 deg, the base rate at the end of every stage <=
0.05 deg/s), as upper bounds on per-point metrics (:func:`sweep_claims`).

Default engine: ``pinocchio``.  Measured on the paper mission at dt = 1 ms (``reference`` is the
momentum-map DOP853 truth): Pinocchio's RKMK4 takes less CPU time than the reference's DOP853 and
agrees with it on the max base attitude far below the resolution of a sweep (see the README's
"Nightly runs" section for the numbers); ``rw`` is several times slower.
"""
from __future__ import annotations

import itertools
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from adapters.registry import EngineSpec, parse_engine_list, parse_spec
from harness.errors import ScenarioError, UsageError
from harness.outputs import check_output_dir
from harness.mission.claims import Claims
from harness.mission.variants import VariantError, apply_params, dumps_toml, read_toml
from harness.results.lockfile import compare_with_lock
from harness.results.provenance import git_revision, package_versions

DEFAULT_ENGINE = "pinocchio"
SweepError = VariantError  # a bad sweep parameter: ``SCENARIO: --param NAME: what is wrong`` (exit code 2)


# ---------------------------------------------------------------------------------------------- params


@dataclass(frozen=True)
class Param:
    name: str
    values: tuple[float, ...]


def parse_param(spec: str, source="--param") -> Param:
    """``NAME=START:STOP:N`` (N values, both ends included) or ``NAME=V1,V2,...``."""
    if "=" not in spec:
        raise SweepError(source, spec, "expected NAME=START:STOP:N or NAME=V1,V2,...")
    name, rng = (s.strip() for s in spec.split("=", 1))
    if not name:
        raise SweepError(source, spec, "missing parameter name")
    try:
        if ":" in rng:
            parts = rng.split(":")
            if len(parts) != 3:
                raise ValueError
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 1 or (n == 1 and a != b):
                raise SweepError(source, name, f"N must be >= 2 for a range (or 1 with START = STOP), got {n}")
            values = tuple(float(x) for x in np.linspace(a, b, n))
        else:
            values = tuple(float(x) for x in rng.split(",") if x.strip())
    except ValueError:
        raise SweepError(source, name, f"cannot read {rng!r} (expected START:STOP:N or V1,V2,...)") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise SweepError(source, name, f"expected finite values, got {rng!r}")
    if len(set(values)) != len(values):
        raise SweepError(source, name, "values repeat")
    return Param(name, values)


def grid(params: list[Param]) -> list[dict]:
    names = [p.name for p in params]
    if len(set(names)) != len(names):
        raise SweepError("--param", names[0], "a parameter is given twice")
    return [dict(zip(names, combo)) for combo in itertools.product(*(p.values for p in params))]


# ---------------------------------------------------------------------------------------------- worker


def sweep_claims(claims: Claims) -> dict:
    """Per-point metric -> (claim text, upper bound) of a mission's claims."""
    out = {}
    if claims.max_base_attitude_deg is not None:
        out["max_base_attitude_deg"] = (f"max base attitude <= {claims.max_base_attitude_deg:g} deg",
                                        claims.max_base_attitude_deg)
    if claims.final_base_rate_deg_s is not None:
        out["max_final_base_rate_deg_s"] = (f"final base rate <= {claims.final_base_rate_deg_s:g} deg/s at every "
                                            "stage end", claims.final_base_rate_deg_s)
    if claims.momentum_drift_rel is not None:
        out["max_momentum_drift_rel"] = (f"momentum drift < {claims.momentum_drift_rel:g}", claims.momentum_drift_rel)
    if claims.max_joint_power_W is not None:
        out["max_peak_joint_power_W"] = (f"peak joint power <= {claims.max_joint_power_W:g} W", claims.max_joint_power_W)
    if claims.max_joint_rate_deg_s is not None:
        out["max_peak_joint_rate_deg_s"] = (f"peak joint rate <= {claims.max_joint_rate_deg_s:g} deg/s",
                                            claims.max_joint_rate_deg_s)
    for b in claims.columns:
        if b.max is not None:
            out[f"max_{b.column}"] = (f"{b.column} <= {b.max:g} in every stage", b.max)
    return out


def run_point(task: dict) -> list[dict]:
    """One grid point on every engine (runs on a Dask worker).  Never raises for a bad variant."""
    from harness.mission.plan import compile_mission
    from harness.mission.scenario import parse_scenario_bytes
    from harness.results.run_result import timeseries_frame
    from harness.results.summary import summarize
    from harness.sim.runner import run_engine

    base = {"point": task["index"], **{f"param:{k}": v for k, v in task["params"].items()}}
    specs = [s if isinstance(s, EngineSpec) else parse_spec(s) for s in task["engines"]]
    path = task.get("path", "variant")
    try:
        plan = compile_mission(parse_scenario_bytes(task["toml"].encode(), path))
    except (ScenarioError, ValueError) as exc:
        msg = str(exc).replace(str(path), "variant").splitlines()[0]
        return [dict(base, engine=s.label, status="failed", message=msg) for s in specs]
    claims = sweep_claims(plan.claims)
    out = []
    dt = task["dt"] or plan.dt
    for spec in specs:
        t0 = time.perf_counter()
        c0 = time.process_time()
        run = run_engine(plan, spec, dt=dt)
        cpu = time.process_time() - c0
        summary = summarize(timeseries_frame([run], plan.columns), [run])
        row = dict(base, engine=spec.label, status=run.status, message=run.message, dt=dt,
                   scenario_hash=plan.checksum, total_mass_kg=plan.source.total_mass,
                   wall_time_s=time.perf_counter() - t0, cpu_time_s=cpu, steps=run.steps, worker_pid=os.getpid())
        stages = summary[summary["stage"] != "all"]
        whole = summary[summary["stage"] == "all"]
        if len(stages):
            row["max_base_attitude_deg"] = float(stages["max_base_attitude_deg"].max())
            row["max_final_base_rate_deg_s"] = float(stages["final_base_rate_deg_s"].max())
            row["max_momentum_drift_rel"] = float(stages[["max_linear_momentum_drift_rel",
                                                          "max_angular_momentum_drift_rel"]].max().max())
            row["peak_abs_torque_Nm"] = float(whole["peak_abs_torque_Nm"].iloc[0]) if len(whole) else math.nan
            for col in ("peak_joint_power_W", "peak_joint_rate_deg_s"):
                if col in stages.columns:
                    row[f"max_{col}"] = float(stages[col].max())
            for b in plan.claims.columns:
                if b.column in stages.columns:
                    row[f"max_{b.column}"] = float(stages[b.column].max())
            for r in stages.itertuples(index=False):
                row[f"stage{r.stage}_max_base_attitude_deg"] = float(r.max_base_attitude_deg)
                row[f"stage{r.stage}_final_base_rate_deg_s"] = float(r.final_base_rate_deg_s)
        complete = run.status == "ok"
        for metric, (_, limit) in claims.items():
            v = row.get(metric, math.nan)
            row[f"holds:{metric}"] = bool(complete and math.isfinite(v) and v <= limit)
        out.append(row)
    return out


# ---------------------------------------------------------------------------------------------- limits


def crossings(x, y, limit: float) -> list[dict]:
    """Where y(x) (sorted by x) crosses ``limit``: the interpolated x and the direction."""
    order = np.argsort(x)
    x, y = np.asarray(x, float)[order], np.asarray(y, float)[order]
    out = []
    for i in range(len(x) - 1):
        a, b = y[i], y[i + 1]
        if not (math.isfinite(a) and math.isfinite(b)):
            continue
        ha, hb = a <= limit, b <= limit
        if ha != hb:
            xc = x[i] + (limit - a) * (x[i + 1] - x[i]) / (b - a) if b != a else x[i]
            out.append(dict(boundary=float(xc), x_below=float(x[i]), x_above=float(x[i + 1]), y_below=float(a),
                            y_above=float(b), holds="below" if ha else "above"))
    return out


def claim_limits(df: pd.DataFrame, params: list[Param], claims: dict) -> pd.DataFrame:
    """For each swept parameter, engine and setting of the other parameters: where each claim
    (``claims``: metric -> (text, upper bound), :func:`sweep_claims`) changes."""
    rows = []
    ok = df[df["status"] == "ok"]
    for p in params:
        col = f"param:{p.name}"
        others = [f"param:{q.name}" for q in params if q.name != p.name]
        groups = ok.groupby(["engine"] + others, sort=True) if len(ok) else []
        for key, g in groups:
            key = key if isinstance(key, tuple) else (key,)
            engine = key[0]
            fixed = ", ".join(f"{c[6:]}={v:g}" for c, v in zip(others, key[1:]))
            for metric, (claim, limit) in claims.items():
                if metric not in g.columns:
                    continue
                x, y = g[col].to_numpy(float), g[metric].to_numpy(float)
                cr = crossings(x, y, limit)
                base = dict(parameter=p.name, fixed=fixed, engine=engine, claim=claim, metric=metric, limit=limit,
                            swept_min=float(x.min()), swept_max=float(x.max()))
                if not cr:
                    holds = bool(np.all(y[np.isfinite(y)] <= limit))
                    rows.append(dict(base, boundary=math.nan, holds="everywhere" if holds else "nowhere",
                                     x_below=math.nan, x_above=math.nan, y_below=math.nan, y_above=math.nan,
                                     text=f"{engine}: {claim} {'holds' if holds else 'fails'} over the whole range "
                                          f"{p.name} = {x.min():g} .. {x.max():g}" + (f" ({fixed})" if fixed else "")))
                for c in cr:
                    side = "<=" if c["holds"] == "below" else ">="
                    rows.append(dict(base, **c, text=(
                        f"{engine}: {claim} holds for {p.name} {side} {c['boundary']:.6g} (interpolated between "
                        f"{c['x_below']:g}: {c['y_below']:.6g} and {c['x_above']:g}: {c['y_above']:.6g})"
                        + (f" ({fixed})" if fixed else ""))))
    cols = ["parameter", "fixed", "engine", "claim", "metric", "limit", "holds", "boundary", "x_below", "x_above",
            "y_below", "y_above", "swept_min", "swept_max", "text"]
    return pd.DataFrame(rows, columns=cols)


# ---------------------------------------------------------------------------------------------- driver


@dataclass
class SweepResult:
    table: pd.DataFrame
    limits: pd.DataFrame
    params: list
    info: dict
    out_dir: Path | None


def run_sweep(scenario_path, params: list[Param], engines=None, scheduler: str | None = None, n_workers: int = 2,
              stages: int | None = None, out_dir=None, log=print) -> SweepResult:
    """Run the grid on Dask; write sweep.csv, limits.csv, sweep.json and index.html into ``out_dir``."""
    from harness.mission.plan import compile_mission

    scenario_path = Path(scenario_path).resolve()
    plan = compile_mission(scenario_path)  # the scenario as written must be valid (one-line error otherwise)
    claims = sweep_claims(plan.claims)
    data = read_toml(scenario_path)
    specs, _ = parse_engine_list(engines or DEFAULT_ENGINE, where=scenario_path, field="--engines")
    if stages is not None:
        if not 1 <= stages <= len(data["stages"]):
            raise SweepError(scenario_path, "--stages", f"must be between 1 and {len(data['stages'])}, got {stages}")
        data["stages"] = data["stages"][:stages]
    points = grid(params)
    tasks = []
    for i, pt in enumerate(points):
        d, dt = apply_params(data, pt, scenario_path)
        tasks.append(dict(index=i, params=pt, toml=dumps_toml(d), dt=dt, engines=specs, path=str(scenario_path)))
    from dask.distributed import Client, LocalCluster

    t0 = time.perf_counter()
    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="30s")
        where = f"scheduler {scheduler}"
    else:
        # loopback only; no dashboard; the scheduler's HTTP endpoint on a free port (its default 8787
        # may be taken by another cluster)
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                               silence_logs=40)
        client = Client(cluster)
        where = f"local Dask cluster ({n_workers} worker processes)"
    log(f"sweep: {len(points)} point(s) x {len(specs)} engine(s) on {where}")
    try:
        futures = client.map(run_point, tasks, pure=False)
        rows = []
        for fut, task in zip(futures, tasks):
            try:
                rows.extend(fut.result())
            except Exception as exc:  # e.g. KilledWorker: an engine took its worker process down (segfault)
                msg = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
                rows.extend({"point": task["index"], **{f"param:{k}": v for k, v in task["params"].items()},
                             "engine": s.label, "status": "crashed", "message": msg} for s in task["engines"])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    wall = time.perf_counter() - t0
    table = pd.DataFrame(rows).sort_values(["point", "engine"]).reset_index(drop=True)
    first = ["point"] + [f"param:{p.name}" for p in params] + ["engine", "status", "message"]
    table = table[first + [c for c in table.columns if c not in first]]
    limits = claim_limits(table, params, claims)
    info = {"scenario": str(scenario_path), "params": {p.name: list(p.values) for p in params},
            "engines": [s.label for s in specs],
            "stages": stages, "scheduler": scheduler or "local", "n_workers": None if scheduler else n_workers,
            "points": len(points), "wall_time_s": wall,
            "claims": {m: {"claim": c, "limit": lim} for m, (c, lim) in claims.items()},
            "claims_source": plan.claims.source,
            "limits": limits.drop(columns=[]).to_dict("records"),
            "git_revision": git_revision(), "packages": package_versions(), "lock": compare_with_lock().as_dict()}
    out_dir = Path(out_dir) if out_dir else None
    if out_dir is not None:
        from harness.results.run_result import csv_bytes, write_files_atomically
        from reports.sweep_html import render_sweep

        files = {"sweep.csv": csv_bytes(table), "limits.csv": csv_bytes(limits),
                 "sweep.json": json.dumps(info, indent=2, default=str).encode(),
                 "index.html": render_sweep(table, limits, params, info).encode()}
        write_files_atomically(out_dir, files)
    return SweepResult(table, limits, params, info, out_dir)


def cmd_sweep(args) -> int:
    if not args.param:
        raise UsageError("--param: give at least one parameter (e.g. --param modules.mass=0.1:3:8)")
    params = [parse_param(s) for s in args.param]
    engines = args.engines or None
    if args.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {args.workers}")
    if args.out:
        check_output_dir(args.out, "--out")
    res = run_sweep(args.scenario, params, engines=engines, scheduler=args.scheduler, n_workers=args.workers,
                    stages=args.stages, out_dir=args.out)
    t = res.table
    show = [c for c in t.columns if c.startswith("param:")] + ["engine", "status", "max_base_attitude_deg",
                                                               "max_final_base_rate_deg_s", "wall_time_s"]
    show = [c for c in show if c in t.columns]
    print(t[show].to_string(index=False, float_format=lambda v: f"{v:.6g}"))
    for line in res.limits["text"]:
        print(line)
    bad = t[t["status"] != "ok"]
    for r in bad.itertuples(index=False):
        print(f"point {r.point} {r.engine}: {r.status}: {r.message}")
    if args.out:
        print(f"wrote {args.out}/sweep.csv, limits.csv, sweep.json, index.html ({res.info['wall_time_s']:.1f} s)")
    return 0 if bad.empty else 1


def register(subparsers) -> None:
    s = subparsers.add_parser("sweep", help="run a grid of scenario variants on Dask; report where the paper's claims fail")
    s.add_argument("scenario")
    s.add_argument("--param", action="append", default=[], metavar="NAME=START:STOP:N",
                   help="swept parameter (repeatable): modules.mass, modules.m<k>.mass, platform.mass, "
                        "platform.inertia_scale, stages.duration, stages.accel_time, dt, or a dotted TOML path")
    s.add_argument("--engines", default=None, help=f"comma list (default: {DEFAULT_ENGINE})")
    s.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler (default: a local cluster)")
    s.add_argument("--workers", type=int, default=2, help="worker processes of the local cluster (default 2)")
    s.add_argument("--stages", type=int, default=None, help="keep only the first N stages (default: all, as written)")
    s.add_argument("--out", default=None, help="output directory for sweep.csv, limits.csv, sweep.json, index.html")
    s.set_defaults(func=cmd_sweep)
