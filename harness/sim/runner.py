"""The run loop: one engine over a mission plan.

``run_engine(plan, engine)`` loads the plan's initial tree; for each stage it applies the stage's
events (the engine's body states go to the plan's transition, which builds the new tree from the
parts' actual poses and transfers the state; the engine is loaded again), then advances through the
stage's :class:`~harness.sim.grid.StageGrid` and records, at every sample, the engine's body states,
joint values and joint torques (both sides at a breakpoint) into arrays.  The metrics are computed
from those arrays once the run ends (:mod:`harness.model.metrics`), so the loop itself does only
the engine's calls.

An engine that fails, diverges (non-finite state, a body spinning faster than
:data:`DIVERGENCE_RATE`) or raises anything gives the run a status and a one-line message, never an
exception: one failing engine never hides the others.  The samples recorded up to the failure are
kept.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from adapters.base import Engine, EngineError, SampleBlock, close_quietly, failure_message
from adapters.registry import EngineSpec, parse_spec
from harness.mission.plan import MissionPlan
from harness.model.metrics import SAMPLE_COLUMNS, add_drift_columns, matrices_to_quats, stage_metrics
from harness.model.topology import TopologyError
from harness.sim.grid import stage_grid

DIVERGENCE_RATE = 1e3  # rad/s: any body spinning faster than this has diverged
BLOCK_SAMPLES = 250  # samples per record_block call of an engine that records blocks (checked block by block)
#: samples recorded one by one between two divergence checks (and at a stage's end, a failure, the
#: budget): as many as in a block
CHECK_EVERY = BLOCK_SAMPLES


class Diverged(RuntimeError):
    pass


@dataclass
class StageRecord:
    """What one engine reported at the samples of one stage (arrays over samples S and rows)."""

    stage: int  # 1-based
    tree: object  # the engine's tree in this stage (built from its actual poses at the events)
    sample_t: np.ndarray  # (S,)
    R: np.ndarray  # (S, N, 3, 3) body orientations
    origin: np.ndarray  # (S, N, 3) body frame origins
    com: np.ndarray  # (S, N, 3)
    v: np.ndarray  # (S, N, 3) CoM velocities
    w: np.ndarray  # (S, N, 3) angular velocities
    q: np.ndarray  # (S, n) absolute joint values of the tree's joints (offset + q)
    qd: np.ndarray  # (S, n) joint rates
    row_sample: np.ndarray  # (rows,)
    row_side: tuple
    row_t: np.ndarray  # (rows,)
    tau: np.ndarray  # (rows, n)
    locked: dict = field(default_factory=dict)  # joints outside the tree -> their absolute angle (rad)
    n_samples: int = 0  # samples filled (a failed run stops early)
    n_rows: int = 0

    def trimmed(self) -> "StageRecord":
        s, r = self.n_samples, self.n_rows
        return StageRecord(self.stage, self.tree, self.sample_t[:s], self.R[:s], self.origin[:s], self.com[:s],
                           self.v[:s], self.w[:s], self.q[:s], self.qd[:s], self.row_sample[:r], self.row_side[:r],
                           self.row_t[:r],
                           self.tau[:r], self.locked, s, r)


@dataclass
class EngineRun:
    engine: str
    dt: float
    status: str = "ok"
    message: str = ""
    steps: int = 0
    wall_time_s: float = 0.0
    completed: bool = False
    stage_wall_s: list = field(default_factory=list)
    stage_steps: list = field(default_factory=list)
    stage_status: list = field(default_factory=list)
    columns: dict = field(default_factory=dict)  # timeseries columns of this engine (the plan's schema)
    poses: list = field(default_factory=list)  # per stage: dict(stage, t, bodies, quat (S,N,4), origin (S,N,3))
    events: list = field(default_factory=list)
    versions: dict = field(default_factory=dict)
    torque_semantics: str = ""
    nominal_order: int | None = None
    options: dict = field(default_factory=dict)

    @property
    def n_rows(self) -> int:
        return len(self.columns.get("t", ()))

    def frame(self):
        """This engine's timeseries as a DataFrame (the plan's column order)."""
        import pandas as pd

        return pd.DataFrame(self.columns)


def _engine(engine, dt: float) -> tuple[str, Engine | None, EngineSpec | None]:
    if isinstance(engine, Engine):
        return getattr(engine, "label", engine.name), engine, None
    spec = engine if isinstance(engine, EngineSpec) else parse_spec(str(engine))
    return spec.label, None, spec


def run_engine(plan: MissionPlan, engine, dt: float | None = None, output_rate_hz: float | None = None, progress=None,
               budget_s: float | None = None) -> EngineRun:
    """Run the whole plan on one engine: ``engine`` is a spec (``"rw"``, ``"rw:kernel=numpy"``, an
    :class:`~adapters.registry.EngineSpec`) or an engine instance (used as is and not closed).

    ``progress(engine, stage, n_stages, fraction)`` is called as the run goes; ``budget_s`` stops the
    run (status ok, ``completed`` False) once that much wall time has passed.  Never raises for engine
    failures: the run's status says what happened."""
    dt = float(dt or plan.dt)
    out_dt = 1.0 / float(output_rate_hz or plan.output_rate_hz)
    label, instance, spec = _engine(engine, dt)
    run = EngineRun(engine=label, dt=dt, options=dict(spec.options) if spec else {})
    t_wall0 = time.perf_counter()
    eng = instance
    records: list[StageRecord] = []
    try:
        if eng is None:
            cls = spec.engine_class()
            run.versions = cls.versions()
            eng = cls(dt=dt, **spec.kwargs)
        else:
            run.versions = eng.versions()
        run.torque_semantics = eng.torque_semantics
        run.nominal_order = eng.nominal_order  # options may change it (e.g. MuJoCo Euler)
        _run_stages(plan, eng, run, dt, out_dt, progress, records, t_wall0, budget_s)
    except Diverged as exc:
        run.status, run.message = "diverged", str(exc)
    except (EngineError, TopologyError) as exc:
        run.status, run.message = "failed", str(exc)
    except Exception as exc:  # an engine raising anything else must not hide the others
        run.status, run.message = "failed", failure_message(exc)
    finally:
        if instance is None:
            close_quietly(eng)
    run.columns, run.poses = _columns(plan, run.engine, [r.trimmed() for r in records])
    run.wall_time_s = time.perf_counter() - t_wall0
    return run


def _run_stages(plan: MissionPlan, engine: Engine, run: EngineRun, dt: float, out_dt: float, progress, records: list,
                t_wall0: float, budget_s: float | None) -> None:
    tree, state = plan.tree, plan.state
    engine.load(tree, state.copy(), plan.stages[0].start if plan.stages else 0.0)
    angles = dict(plan.initial_angles)
    adaptive = engine.stepping == "adaptive"
    n_stages = len(plan.stages)
    for stage in plan.stages:
        stage_t0 = time.perf_counter()
        k = stage.number
        if budget_s is not None and k > 1 and stage_t0 - t_wall0 > budget_s:
            run.message = f"stopped at t = {stage.start:.3f} s of {plan.duration:g} s: over the {budget_s:g} s budget"
            return
        if stage.transition is not None:
            bs = engine.body_states()
            for j, qi in zip(tree.joints, engine.state().q):
                angles[j.name] = j.offset + float(qi)
            tree, state, report = stage.transition.apply(tree, bs, angles)
            engine.load(tree, state, stage.start)
            run.events.append({"stage": k, "t": stage.start, "events": [str(e) for e in stage.events], **report})
        if tuple(tree.joint_names) != tuple(stage.motion.joint_names):
            raise TopologyError(f"stage {k}: the engine's tree has joints {tree.joint_names}, the plan's motion "
                                f"{list(stage.motion.joint_names)}")
        motion = stage.motion
        grid = stage_grid(stage, dt, out_dt, adaptive)
        rec = _new_record(k, tree, grid)
        in_tree = set(tree.joint_names)
        rec.locked = {j: a for j, a in angles.items() if j not in in_tree}
        records.append(rec)
        offsets = np.array([j.offset for j in tree.joints])
        sample = _sample_blocks if engine.records_blocks(motion) else _sample_one_by_one
        if not sample(engine, run, rec, grid, stage, motion, offsets, progress, n_stages, t_wall0, budget_s,
                      plan.duration):
            return
        run.stage_steps.append(grid.n_steps)
        run.stage_wall_s.append(time.perf_counter() - stage_t0)
        run.stage_status.append("ok")
        for j, qi in zip(tree.joints, engine.state().q):
            angles[j.name] = j.offset + float(qi)
    run.completed = True


def _sample_one_by_one(engine: Engine, run: EngineRun, rec: StageRecord, grid, stage, motion, offsets, progress,
                       n_stages: int, t_wall0: float, budget_s: float | None, duration: float) -> bool:
    """Advance through the stage's samples, recording each with the engine's per-sample calls (body
    states, joint state, the torques of its output rows at their piece times); checked for divergence
    every :data:`CHECK_EVERY` samples; False when the budget stopped the run.  The loop binds what
    it uses once (it runs at every sample, between engine calls); the joint offsets are added to the
    recorded q once per stage, as in blocks."""
    k = stage.number
    ends = grid.step_ends.tolist()  # slices of Python floats for the engines' advance calls
    done = 0
    t_prev = stage.start
    checked, checked_row = 0, 0  # samples and output rows checked for divergence
    last = grid.n_samples - 1
    row_bounds = np.searchsorted(grid.row_sample, np.arange(grid.n_samples + 1)).tolist()  # rows of sample s
    piece_times = grid.row_piece_time.tolist()
    advance, body_states, state, torques = engine.advance, engine.body_states, engine.state, engine.joint_torques
    R, origin, com, v, w, q, qd, tau = rec.R, rec.origin, rec.com, rec.v, rec.w, rec.q, rec.qd, rec.tau
    row = 0
    try:
        for s, (t, n_done) in enumerate(zip(grid.sample_t.tolist(), grid.sample_steps.tolist())):
            try:
                if n_done > done:
                    advance(t_prev, ends[done:n_done], motion)
                    run.steps += n_done - done
                    done = n_done
                    t_prev = ends[done - 1]
                bs = body_states()
                R[s], origin[s], com[s], v[s], w[s] = bs.R, bs.origin, bs.com, bs.v, bs.w
                st = state()
                q[s], qd[s] = st.q, st.qd
                rec.n_samples = s + 1
                end = row_bounds[s + 1]
                while row < end:
                    tau[row] = torques(t, motion, piece_times[row])
                    row += 1
                    rec.n_rows = row
            except Exception:
                _check_samples(rec, checked, checked_row, k)  # a divergence before the failure is what happened
                raise
            if s - checked >= CHECK_EVERY - 1 or s == last:
                _check_samples(rec, checked, checked_row, k)
                checked, checked_row = s + 1, row
            if progress is not None and (s % 100 == 0 or s == last):
                progress(run.engine, k, n_stages, (s + 1) / grid.n_samples)
            if budget_s is not None and time.perf_counter() - t_wall0 > budget_s and s < last:
                _check_samples(rec, checked, checked_row, k)
                run.message = f"stopped at t = {t:.3f} s of {duration:g} s: over the {budget_s:g} s budget"
                return False
        return True
    finally:
        q[:rec.n_samples] += offsets


def _sample_blocks(engine: Engine, run: EngineRun, rec: StageRecord, grid, stage, motion, offsets, progress,
                   n_stages: int, t_wall0: float, budget_s: float | None, duration: float) -> bool:
    """The stage's samples in blocks of :data:`BLOCK_SAMPLES`, each advanced and recorded by one
    ``engine.record_block`` call (the same steps and records as :func:`_sample_one_by_one`), checked
    for divergence block by block; False when the budget stopped the run."""
    k = stage.number
    S = grid.n_samples
    row_bounds = np.searchsorted(grid.row_sample, np.arange(S + 1))
    steps_at = np.asarray(grid.sample_steps, dtype=np.int64)
    piece_times = np.asarray(grid.row_piece_time, dtype=float)
    t_prev = stage.start
    done = 0
    for s0 in range(0, S, BLOCK_SAMPLES):
        s1 = min(s0 + BLOCK_SAMPLES, S)
        r0, r1 = int(row_bounds[s0]), int(row_bounds[s1])
        n1 = int(steps_at[s1 - 1])
        block = SampleBlock(grid.step_ends[done:n1], steps_at[s0:s1] - done, grid.sample_t[s0:s1],
                            row_bounds[s0:s1 + 1] - r0, piece_times[r0:r1], rec.R[s0:s1], rec.origin[s0:s1],
                            rec.com[s0:s1], rec.v[s0:s1], rec.w[s0:s1], rec.q[s0:s1], rec.qd[s0:s1], rec.tau[r0:r1])
        try:
            engine.record_block(t_prev, block, motion)
        finally:
            filled = block.filled
            rec.q[s0:s0 + filled] += offsets
            rec.n_samples, rec.n_rows = s0 + filled, int(row_bounds[s0 + filled])
            run.steps += block.steps
            _check_samples(rec, s0, r0, k)  # after a failure too: a divergence before it is what happened
        done = n1
        if done:
            t_prev = float(grid.step_ends[done - 1])
        if progress is not None:
            progress(run.engine, k, n_stages, s1 / S)
        if budget_s is not None and time.perf_counter() - t_wall0 > budget_s and s1 < S:
            run.message = (f"stopped at t = {float(grid.sample_t[s1 - 1]):.3f} s of {duration:g} s: over the "
                           f"{budget_s:g} s budget")
            return False
    return True


def _new_record(k: int, tree, grid) -> StageRecord:
    S, N, n, rows = grid.n_samples, tree.n_bodies, tree.n_joints, grid.n_rows
    return StageRecord(k, tree, grid.sample_t, np.empty((S, N, 3, 3)), np.empty((S, N, 3)), np.empty((S, N, 3)),
                       np.empty((S, N, 3)), np.empty((S, N, 3)), np.empty((S, n)), np.empty((S, n)), grid.row_sample,
                       grid.row_side,
                       grid.row_t, np.empty((rows, n)))


def _check_samples(rec: StageRecord, s0: int, row0: int, k: int) -> None:
    """Raise :class:`Diverged` at the first sample from ``s0`` (output row from ``row0``) on with a
    non-finite body state, a body angular velocity above DIVERGENCE_RATE, or a non-finite torque; the
    record is cut before that sample."""
    s1, row1 = rec.n_samples, rec.n_rows
    if s1 <= s0 and row1 <= row0:
        return
    sl = slice(s0, s1)
    with np.errstate(invalid="ignore", over="ignore"):
        finite = np.ones(s1 - s0, dtype=bool)
        for a in (rec.R, rec.origin, rec.com, rec.v, rec.w):
            finite &= np.isfinite(a[sl].reshape(s1 - s0, -1)).all(axis=1)
        w2 = np.einsum("sij,sij->si", rec.w[sl], rec.w[sl]).max(axis=1, initial=0.0)
        tau_ok = np.isfinite(rec.tau[row0:row1]).all(axis=1)
    problems = []  # (sample, priority, message)
    if not finite.all():
        i = s0 + int(np.argmin(finite))
        problems.append((i, 0, f"non-finite body state at t = {rec.sample_t[i]:.4f} s (stage {k})"))
    fast = finite & (w2 > DIVERGENCE_RATE ** 2)
    if fast.any():
        i = s0 + int(np.argmax(fast))
        problems.append((i, 1, f"body angular velocity above {DIVERGENCE_RATE:g} rad/s at t = {rec.sample_t[i]:.4f} s "
                               f"(stage {k})"))
    if not tau_ok.all():
        r = row0 + int(np.argmin(tau_ok))
        i = int(rec.row_sample[r])
        problems.append((i, 2, f"non-finite joint torque at t = {rec.sample_t[i]:.4f} s (stage {k})"))
    if problems:
        first, _, message = min(problems)
        rec.n_samples = first  # the record keeps the samples before the divergence
        rec.n_rows = int(np.searchsorted(rec.row_sample[:row1], first))
        raise Diverged(message)


def _columns(plan: MissionPlan, engine: str, records: list[StageRecord]) -> tuple[dict, list]:
    """The engine's timeseries columns (plan schema) and body poses from its stage records."""
    cols: dict[str, list] = {}
    poses = []
    R0 = records[0].R[0, 0] if records and records[0].n_samples else np.eye(3)
    parts = []
    for rec in records:
        if rec.n_rows == 0:
            continue
        m = stage_metrics(rec.tree, rec.R, rec.com, rec.v, rec.w, R0)
        idx = rec.row_sample
        part = {name: values[idx] for name, values in m.items()}
        part["engine"] = np.full(rec.n_rows, engine, dtype=object)
        part["stage"] = np.full(rec.n_rows, rec.stage, dtype=int)
        part["t"] = rec.row_t
        part["side"] = np.array(rec.row_side, dtype=object)
        tree_joints = {j.name: i for i, j in enumerate(rec.tree.joints)}
        for name in plan.joints:
            unit = (lambda x: x) if name in plan.prismatic else np.degrees  # the q column in m or deg
            if name in tree_joints:
                i = tree_joints[name]
                part[plan.q_column(name)] = unit(rec.q[idx, i])
                part[plan.qd_column(name)] = unit(rec.qd[idx, i])
                part[f"tau_{name}"] = rec.tau[:, i]
            else:  # a locked joint (stowed module): its angle since the last event, no rate, no torque
                part[plan.q_column(name)] = np.full(rec.n_rows, unit(rec.locked.get(name, 0.0)))
                part[plan.qd_column(name)] = np.zeros(rec.n_rows)
                part[f"tau_{name}"] = np.full(rec.n_rows, np.nan)
        parts.append(part)
        poses.append({"stage": rec.stage, "t": rec.sample_t, "bodies": list(rec.tree.body_names),
                      "quat": matrices_to_quats(rec.R), "origin": rec.origin.copy()})
    names = [c for c in plan.columns]
    if not parts:
        return {c: np.zeros(0) for c in names}, poses
    for c in names:
        if c in SAMPLE_COLUMNS[-5:]:
            continue
        cols[c] = np.concatenate([p[c] for p in parts])
    cols["_lin_scale"] = np.concatenate([p["_lin_scale"] for p in parts])
    cols["_ang_scale"] = np.concatenate([p["_ang_scale"] for p in parts])
    add_drift_columns(cols)
    return {c: cols[c] for c in names}, poses
