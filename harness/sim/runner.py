"""The run loop: stages, topology events with state transfer, sampling on a fixed output grid.

For each engine: load the initial tree; for each stage apply its events (the harness reads the
engine's body states, builds the new tree from the parts' actual poses, transfers the state with
:mod:`harness.model.transfer` and loads the engine again), then step through the stage on a time grid made
of the engine step (``dt``), the output grid (default 100 Hz) and the profile breakpoints; samples are
taken on the output grid and at each breakpoint (left and right limits, so peak torques at the end of
an acceleration phase are not missed).  Times come from indices, never from accumulated sums.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from adapters.base import EngineError, close_quietly, engine_class, failure_message
from harness.model.lattice import face_normal
from harness.model.metrics import add_drifts, momentum_scales, sample_row
from harness.mission.plan import initial_tree, stage_motion_profiles
from harness.model.topology import PLATFORM, TopologyError, part_world_poses
from harness.model.transfer import transfer_state

DIVERGENCE_RATE = 1e3  # rad/s: any body spinning faster than this has diverged
DOCK_POSITION_TOL = 1e-3  # m
DOCK_ANGLE_TOL = np.radians(0.5)


class Diverged(RuntimeError):
    pass


@dataclass
class EngineRun:
    engine: str
    dt: float
    status: str = "ok"
    message: str = ""
    steps: int = 0
    wall_time_s: float = 0.0
    stage_wall_s: list = field(default_factory=list)
    stage_steps: list = field(default_factory=list)
    stage_status: list = field(default_factory=list)
    rows: list = field(default_factory=list)
    events: list = field(default_factory=list)
    versions: dict = field(default_factory=dict)
    torque_semantics: str = ""
    nominal_order: int | None = None


def time_grid(t0: float, t1: float, dt: float, out_dt: float, breakpoints, adaptive: bool) -> np.ndarray:
    """Sorted step end points in (t0, t1], from indices; points closer than 1e-9 s are merged."""
    pts = []
    n_out = int(round((t1 - t0) / out_dt))
    pts += [t0 + j * out_dt for j in range(1, n_out + 1)]
    if not adaptive:
        n = int(math.floor((t1 - t0) / dt + 1e-9))
        pts += [t0 + i * dt for i in range(1, n + 1)]
    pts += [b for b in breakpoints if t0 < b < t1]
    pts.append(t1)
    pts = np.array(sorted(p for p in pts if t0 < p <= t1 + 1e-12))
    keep = [pts[0]]
    for p in pts[1:]:
        if p - keep[-1] > 1e-9:
            keep.append(p)
    # snap to exact breakpoints / ends
    out = []
    exact = sorted(set([b for b in breakpoints if t0 < b < t1] + [t1]))
    for p in keep:
        near = [e for e in exact if abs(e - p) <= 1e-9]
        out.append(near[0] if near else p)
    return np.array(out)


def sample_times(t0: float, t1: float, out_dt: float, breakpoints) -> dict:
    """Sample time -> list of sides ('' ordinary, 'left'/'right' at breakpoints and stage ends)."""
    n_out = int(round((t1 - t0) / out_dt))
    samples = {}
    for j in range(0, n_out + 1):
        samples[t0 + j * out_dt] = [""]
    merged = {}
    for t, sides in samples.items():
        merged[t] = sides
    for b in breakpoints:
        if t0 < b < t1:
            key = next((t for t in merged if abs(t - b) <= 1e-9), None)
            if key is not None:
                del merged[key]
            merged[b] = ["left", "right"]
    key0 = next(t for t in merged if abs(t - t0) <= 1e-9)
    del merged[key0]
    merged[t0] = ["right"]
    key1 = next(t for t in merged if abs(t - t1) <= 1e-9)
    del merged[key1]
    merged[t1] = ["left"]
    return dict(sorted(merged.items()))


def check_docking_geometry(scenario, tree, bs, event) -> None:
    """A dock event joins faces whose actual poses are adjacent and opposed (no teleporting)."""
    poses = part_world_poses(tree, bs.R, bs.origin)
    e = scenario.edge

    def face(port):
        if port.part == PLATFORM:
            face_label, cell = scenario.platform.ports[port.face]
            R, c = poses[PLATFORM]
            n = R @ face_normal(face_label)
            # the docked module's centre sits edge/2 outside the face
            centre = c + R @ (np.asarray(cell, dtype=float) * e - scenario.platform.centre)
            return centre - n * e / 2, n, centre - n * e
        R, c = poses[port.part]
        n = R @ face_normal(port.face)
        return c + n * e / 2, n, c

    pa, na, ca = face(event.a)
    pb, nb, cb = face(event.b)
    gap = float(np.linalg.norm(pa - pb))
    ang = float(np.arccos(np.clip(-na @ nb, -1.0, 1.0)))
    if gap > DOCK_POSITION_TOL or ang > DOCK_ANGLE_TOL:
        raise TopologyError(
            f"cannot {event.action} {event.a} and {event.b}: faces are {gap * 1e3:.3f} mm apart and {np.degrees(ang):.3f} deg from opposed"
        )


def run_engine(scenario, name: str, dt: float | None = None, output_rate_hz: float | None = None, progress=None,
               engine_options: dict | None = None) -> EngineRun:
    """Run the whole scenario on one engine; never raises for engine failures (status instead)."""
    dt = float(dt or scenario.dt)
    out_dt = 1.0 / float(output_rate_hz or scenario.output_rate_hz)
    run = EngineRun(engine=name, dt=dt)
    t_wall0 = time.perf_counter()
    engine = None
    try:
        cls = engine_class(name)
        run.versions = cls.versions()
        engine = cls(dt=dt, **(engine_options or {}))
        run.torque_semantics = engine.torque_semantics
        run.nominal_order = engine.nominal_order  # options may change it (e.g. MuJoCo Euler)
        _run_stages(scenario, engine, run, dt, out_dt, progress)
    except Diverged as exc:
        run.status, run.message = "diverged", str(exc)
    except (EngineError, TopologyError) as exc:
        run.status, run.message = "failed", str(exc)
    except Exception as exc:  # an engine raising anything else must not hide the others
        run.status, run.message = "failed", failure_message(exc)
    finally:
        close_quietly(engine)
    run.wall_time_s = time.perf_counter() - t_wall0
    add_drifts(run.rows)
    lin, ang = momentum_scales(run.rows)
    for r in run.rows:
        r["linear_momentum_drift_rel"] = r["linear_momentum_drift"] / lin if lin > 0 else 0.0
        r["angular_momentum_drift_rel"] = r["angular_momentum_drift"] / ang if ang > 0 else 0.0
        r.pop("_lin_scale", None)
        r.pop("_ang_scale", None)
    return run


def _run_stages(scenario, engine, run: EngineRun, dt: float, out_dt: float, progress) -> None:
    from harness.mission.feasibility import check_feasibility

    plans = check_feasibility(scenario)
    tree, state = initial_tree(scenario)
    assembly = scenario.initial
    library = scenario.library()
    engine.load(tree, state, 0.0)
    angles = {m: math.radians(scenario.initial_angles_deg.get(m, 0.0)) for m in scenario.module_ids}
    R0 = None
    adaptive = engine.stepping == "adaptive"
    for k, stage in enumerate(scenario.stages):
        t_start = scenario.stage_start(k)
        t_end = t_start + stage.duration
        stage_t0 = time.perf_counter()
        if stage.events:
            bs = engine.body_states()
            q_now = engine.state().q
            for j, qi in zip(tree.joints, q_now):
                angles[j.module] = j.offset + float(qi)
            for ev in stage.events:
                if ev.action == "dock":
                    check_docking_geometry(scenario, tree, bs, ev)
            assembly = plans[k].assembly  # the events applied on the lattice (with the docking twists)
            tree, state, report = transfer_state(
                tree, bs, assembly, library, scenario.gravity, angles, label=f"stage {k + 1}"
            )
            engine.load(tree, state, t_start)
            run.events.append({"stage": k + 1, "t": t_start, "events": [str(e) for e in stage.events], **report.as_dict()})
        motion = stage_motion_profiles(scenario, k, tree, t_start)
        samples = sample_times(t_start, t_end, out_dt, motion.breakpoints)
        grid = time_grid(t_start, t_end, dt, out_dt, motion.breakpoints, adaptive)
        sample_at = {round(t, 9): t for t in samples}  # step end time -> sample key
        fixed = {m: a for m, a in angles.items() if m not in {j.module for j in tree.joints}}

        def record(t):
            nonlocal R0
            key = sample_at.get(round(t, 9))
            if key is None:
                return
            bs = engine.body_states()
            if not bs.is_finite():
                raise Diverged(f"non-finite body state at t = {t:.4f} s (stage {k + 1})")
            if np.max(np.linalg.norm(bs.w, axis=1)) > DIVERGENCE_RATE:
                raise Diverged(f"body angular velocity above {DIVERGENCE_RATE:g} rad/s at t = {t:.4f} s (stage {k + 1})")
            if R0 is None:
                R0 = bs.R[0].copy()
            base = sample_row(tree, bs, R0)
            q_now = engine.state().q
            qdeg = {f"q_m{m}_deg": math.degrees(a) for m, a in fixed.items()}
            for j, qi in zip(tree.joints, q_now):
                qdeg[f"q_{j.name}_deg"] = math.degrees(j.offset + float(qi))
            for side in samples[key]:
                tau = engine.joint_torques(t, motion, motion.side_time(t, side or "left"))
                if not np.all(np.isfinite(tau)):
                    raise Diverged(f"non-finite joint torque at t = {t:.4f} s (stage {k + 1})")
                row = {"engine": run.engine, "stage": k + 1, "t": float(t), "side": side}
                row.update(base)
                row.update(qdeg)
                for m in scenario.module_ids:
                    row[f"tau_m{m}"] = float("nan")
                for j, tj in zip(tree.joints, tau):
                    row[f"tau_{j.name}"] = float(tj)
                run.rows.append(row)

        record(t_start)
        t0 = t_start
        n = len(grid)
        for i, t1 in enumerate(grid):
            engine.step(t0, float(t1), motion)
            run.steps += 1
            record(float(t1))
            t0 = float(t1)
            if progress is not None and (i % 500 == 0 or i == n - 1):
                progress(run.engine, k + 1, len(scenario.stages), (i + 1) / n)
        run.stage_steps.append(n)
        run.stage_wall_s.append(time.perf_counter() - stage_t0)
        run.stage_status.append("ok")
        q_end = engine.state().q
        for j, qi in zip(tree.joints, q_end):
            angles[j.module] = j.offset + float(qi)
