"""``msr-harness bench``: cost per step, scaling with module count, accuracy per cost, for every engine.

Everything is measured in one process run, engines interleaved case by case (so a change of machine
load hits every engine alike), and every time is also given as a ratio to the Pinocchio adapter,
because absolute times vary between machines.

Measurements (one row each in ``bench.csv``; ``measure`` says which):

* ``mission``: the paper mission through the harness (:func:`harness.sim.runner.run_engine`: sampling at
  100 Hz, metrics, torques, docking events with state transfer), run on a subclass of the engine
  whose ``load``/``step``/``state``/``body_states``/``joint_torques`` are timed: ``step_s``,
  ``engine_sampling_s`` (the engine's state, body states and torques the harness asks for at every
  sample), ``harness_s`` (the rest: metrics, sampling logic, state transfer, feasibility and tree
  building) and ``harness_share = harness_s / wall_s``; error versus ``reference`` from
  :func:`harness.results.summary.summarize`.  ``mission_stepping``: the ``engine.step`` calls of that run
  alone (the engine's cost per step on the paper mission);
* ``scaling``: generated serial chains and branched trees (:mod:`harness.mission.generate`) of N modules,
  every joint turning 120 deg, timed ``engine.step`` loops, several repeats (min and median in
  ``bench_summary.csv``); the scaling exponent per engine is the log-log slope of the minimum (over
  repeats) cost per step against N (``scaling_exponent_median`` uses the medians; ``*_last_pair`` the
  two largest N only, the asymptotic growth);
* ``accuracy``: a sweep of time steps on one short case (the paper mission's stage-1 tree and joint
  angles in 1 s): error in final base attitude and in peak torque versus the reference, against wall
  time (work-precision); the observed convergence order next to the integrator's nominal order.
  Error-controlled engines (``stepping == "adaptive"``: Drake's continuous plant) are swept over their
  ``accuracy`` option instead, since their time step is chosen by the integrator.

Agreement is checked on every run before its time is used: a run whose final base attitude differs
from the reference by more than ``AGREE_ATTITUDE_REL`` of the reference's attitude excursion, or
whose joint torques differ by more than ``AGREE_TORQUE_REL`` of the reference's peak torque, gets
``status = disagrees`` (its times are still written, flagged).

Times: ``wall_s`` is the timed stepping (or the whole ``run_engine`` for ``mission``), ``load_s`` the
model build, ``us_per_step`` = wall_s / steps (one ``step`` call; adaptive engines make one call per
output sample), ``wall_per_sim_s`` = wall_s / simulated seconds: the measure comparable across
engines; ``ratio_to_pinocchio`` = this row's wall_per_sim_s over Pinocchio's median in the same case
and step.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from adapters.base import Engine, EngineError, close_quietly, failure_message
from adapters.registry import EngineSpec, is_available, parse_engine_list, parse_spec
from harness.errors import UsageError
from harness.resources import PAPER_MISSION, shipped
from harness.model.metrics import orientation_difference_deg
from harness.model.motion import JointMotion, Trapezoid
from harness.model.tree import MultibodyTree, TreeState
from harness.sim.grid import step_ends as time_grid

CSV_COLUMNS = [
    "engine", "options", "label", "measure", "case", "kind", "n_modules", "n_bodies", "dt", "accuracy_option",
    "repeat", "steps", "sim_s", "wall_s", "load_s", "us_per_step", "wall_per_sim_s", "ratio_to_pinocchio",
    "attitude_error_deg", "max_attitude_error_deg", "torque_error_rel", "peak_torque_error_rel",
    "step_s", "engine_sampling_s", "harness_s", "harness_share",
    "nominal_order", "stepping", "status", "message",
]
SUMMARY_COLUMNS = ["label", "engine", "options", "quantity", "case", "kind", "n_modules", "dt", "value", "detail"]

DEFAULT_NS = (10, 25, 50, 100, 200)
QUICK_NS = (10, 50)
DEFAULT_DTS = (8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4)
QUICK_DTS = (4e-3, 2e-3, 1e-3)
DRAKE_ACCURACIES = (1e-4, 1e-6, 1e-8, 1e-10)
QUICK_DRAKE_ACCURACIES = (1e-6, 1e-10)
# Option variants measured by the full bench besides each engine's default (when installed).
VARIANTS = ("rw:kernel=numpy", "mujoco:integrator=euler", "drake:plant=discrete")

AGREE_ATTITUDE_REL = 0.05  # of the reference's base attitude excursion
AGREE_ATTITUDE_ABS_DEG = 1e-6  # floor, for cases whose base barely turns
AGREE_TORQUE_REL = 0.05  # of the reference's peak joint torque
ORDER_FLOOR_REL = 1e-10  # errors below this fraction of the quantity's scale are at the reference's noise floor

PIN = "pinocchio"


# ----------------------------------------------------------------------------------------------
# engines


def engine_specs(spec: str | None, quick: bool) -> tuple[list[EngineSpec], list[str]]:
    """The engines to measure (reference always first); ``all``/None adds the option variants
    (full bench only)."""
    specs, notes = parse_engine_list(spec or "all", with_reference=True)
    if (spec is None or spec == "all") and not quick:
        for v in VARIANTS:
            s = parse_spec(v)
            if is_available(s.name):
                specs.append(s)
    return specs, notes


# ----------------------------------------------------------------------------------------------
# cases


@dataclass
class Case:
    """A tree, its initial state, a prescribed motion and the horizon to simulate."""

    name: str
    kind: str  # chain | tree | paper
    n_modules: int
    tree: MultibodyTree
    state: TreeState
    motion: JointMotion
    t_end: float

    @property
    def t0(self) -> float:
        return self.motion.start

    @property
    def sim_s(self) -> float:
        return self.t_end - self.t0


def generated_case(kind: str, n: int, horizon: float, duration: float = 1.0, accel_time: float = 0.2) -> Case:
    from harness.mission.generate import generate

    from dataclasses import replace

    g = generate(kind, n, motion_deg=120.0, duration=duration, accel_time=accel_time)
    t_end = g.motion.start + min(horizon, duration)
    # the motion ends with the horizon, so no engine (the reference integrates whole smooth pieces)
    # works past it
    return Case(g.name, kind, n, g.tree, g.state, replace(g.motion, end=t_end), t_end)


def paper_stage_case(scenario, duration: float, accel_time: float) -> Case:
    """The paper mission's stage-1 tree and joint angles, done in ``duration`` seconds."""
    from harness.mission.plan import initial_tree

    tree, state = initial_tree(scenario)
    stage = scenario.stages[0]
    profiles = {f"m{m}": Trapezoid(0.0, duration, accel_time, math.radians(d)) for m, d in stage.motion_deg.items()}
    motion = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), profiles, 0.0, duration)
    name = f"paper_stage1_{duration:g}s"
    return Case(name, "paper", len(scenario.modules), tree, state, motion, duration)


# ----------------------------------------------------------------------------------------------
# one timed simulation


@dataclass
class Sim:
    status: str = "ok"
    message: str = ""
    steps: int = 0
    wall_s: float = float("nan")
    load_s: float = float("nan")
    nominal_order: float = float("nan")
    stepping: str = ""
    completed: bool = False
    samples: dict = field(default_factory=dict)  # (round(t, 9), side) -> (quat, tau)


def sample_plan(grid: np.ndarray, t0: float, t1: float, sample_dt: float, breakpoints) -> dict[int, list[str]]:
    """Grid index -> sides sampled after that step: every ``sample_dt``, breakpoints (both sides), the end."""
    marks = {}
    n = int(round((t1 - t0) / sample_dt))
    for j in range(1, n + 1):
        marks[t0 + j * sample_dt] = ["left"]
    for b in breakpoints:
        if t0 < b < t1:
            marks = {t: s for t, s in marks.items() if abs(t - b) > 1e-9}
            marks[b] = ["left", "right"]
    marks = {t: s for t, s in marks.items() if abs(t - t1) > 1e-9 and t < t1}
    marks[t1] = ["left"]
    plan = {}
    for t, sides in marks.items():
        i = int(np.argmin(np.abs(grid - t)))
        if abs(grid[i] - t) <= 1e-9:
            plan[i] = sides
    return plan


def simulate(spec: EngineSpec, case: Case, dt: float, sample_dt: float, budget_s: float | None = None,
             extra_options: dict | None = None) -> Sim:
    """Load the case on an engine and step it to ``case.t_end``; time only the ``step`` calls.

    Samples (base quaternion, joint torques) are taken every ``sample_dt``, at the profile breakpoints
    (left and right) and at the end, outside the timed sections.  Never raises for engine failures.
    """
    sim = Sim()
    try:
        cls = spec.engine_class()
    except EngineError as exc:
        sim.status, sim.message = "unavailable", str(exc)
        return sim
    engine = None
    motion = case.motion
    try:
        engine = cls(dt=dt, **spec.kwargs, **(extra_options or {}))
        sim.nominal_order = float(getattr(engine, "nominal_order", float("nan")))
        sim.stepping = getattr(engine, "stepping", "step")
        t = time.perf_counter()
        engine.load(case.tree, case.state.copy(), case.t0)
        sim.load_s = time.perf_counter() - t
        adaptive = sim.stepping == "adaptive"
        grid = time_grid(case.t0, case.t_end, dt, sample_dt, motion.breakpoints, adaptive)
        plan = sample_plan(grid, case.t0, case.t_end, sample_dt, motion.breakpoints)

        def record(t1: float, sides) -> None:
            st = engine.state()
            quat = np.asarray(st.base_quat, dtype=float)
            if not np.all(np.isfinite(quat)) or not np.all(np.isfinite(st.base_angular_velocity)):
                raise EngineError(f"non-finite base state at t = {t1:.4f} s")
            for side in sides:
                tau = np.asarray(engine.joint_torques(t1, motion, motion.side_time(t1, side)), dtype=float)
                if not np.all(np.isfinite(tau)):
                    raise EngineError(f"non-finite joint torque at t = {t1:.4f} s")
                sim.samples[(round(t1, 9), side)] = (quat, tau)

        record(case.t0, ["right"])
        wall = 0.0
        t_prev = case.t0
        seg = time.perf_counter()
        for i, t1 in enumerate(grid):
            t1 = float(t1)
            engine.step(t_prev, t1, motion)
            sim.steps += 1
            t_prev = t1
            if i in plan:
                wall += time.perf_counter() - seg
                record(t1, plan[i])
                if budget_s is not None and wall > budget_s and i < len(grid) - 1:
                    sim.message = f"stopped at t = {t1:.3f} s of {case.t_end:g} s: over the {budget_s:g} s budget"
                    break
                seg = time.perf_counter()
        else:
            sim.completed = True
        sim.wall_s = wall
    except Exception as exc:  # an engine failing must not stop the bench
        sim.status, sim.message = "failed", failure_message(exc)
    finally:
        close_quietly(engine)
    return sim


@dataclass
class RefSolution:
    samples: dict
    attitude_scale_deg: float  # the base's attitude excursion over the case
    torque_scale: float  # peak |tau|
    status: str = "ok"
    message: str = ""


def reference_solution(ref: Sim) -> RefSolution:
    if ref.status != "ok" or not ref.completed:
        return RefSolution({}, float("nan"), float("nan"), ref.status if ref.status != "ok" else "failed",
                           ref.message or "reference did not complete")
    keys = sorted(ref.samples)
    q0 = ref.samples[keys[0]][0]
    quats = np.array([ref.samples[k][0] for k in keys])
    att = float(np.max(orientation_difference_deg(np.broadcast_to(q0, quats.shape), quats)))
    taus = [np.abs(ref.samples[k][1]) for k in keys if ref.samples[k][1].size]
    peak = float(np.max(np.concatenate(taus))) if taus else float("nan")
    return RefSolution(ref.samples, att, peak)


def errors(sim: Sim, ref: RefSolution | None) -> dict:
    """Errors of a completed run versus the reference on the common samples."""
    out = dict(attitude_error_deg=np.nan, max_attitude_error_deg=np.nan, torque_error_rel=np.nan,
               peak_torque_error_rel=np.nan)
    if ref is None or not ref.samples or sim.status != "ok" or not sim.completed:
        return out
    keys = [k for k in sorted(sim.samples) if k in ref.samples]
    if not keys:
        return out
    qa = np.array([sim.samples[k][0] for k in keys])
    qb = np.array([ref.samples[k][0] for k in keys])
    att = orientation_difference_deg(qa, qb)
    out["attitude_error_deg"] = float(att[-1])
    out["max_attitude_error_deg"] = float(att.max())
    ta = np.array([sim.samples[k][1] for k in keys])
    tb = np.array([ref.samples[k][1] for k in keys])
    if ta.size and ref.torque_scale > 0:
        out["torque_error_rel"] = float(np.max(np.abs(ta - tb)) / ref.torque_scale)
        out["peak_torque_error_rel"] = float(abs(np.max(np.abs(ta)) - np.max(np.abs(tb))) / ref.torque_scale)
    return out


def agreement(err: dict, attitude_scale_deg: float) -> str:
    """'' if the run agrees with the reference within the sane bounds, else the reason.

    ``attitude_scale_deg``: the reference's base attitude excursion over the same run."""
    bound = max(AGREE_ATTITUDE_REL * attitude_scale_deg, AGREE_ATTITUDE_ABS_DEG)
    reasons = []
    if np.isfinite(err["max_attitude_error_deg"]) and err["max_attitude_error_deg"] > bound:
        reasons.append(f"base attitude off the reference by {err['max_attitude_error_deg']:.3g} deg "
                       f"(> {bound:.3g} deg = {AGREE_ATTITUDE_REL:g} of its {attitude_scale_deg:.3g} deg excursion)")
    if np.isfinite(err["torque_error_rel"]) and err["torque_error_rel"] > AGREE_TORQUE_REL:
        reasons.append(f"joint torques off by {err['torque_error_rel']:.3g} of the peak (> {AGREE_TORQUE_REL:g})")
    return "; ".join(reasons)


# ----------------------------------------------------------------------------------------------
# the harness's run loop with the engine's calls timed


SAMPLING_METHODS = ("state", "body_states", "joint_torques")
_TIMED_METHODS = ("load", "step") + SAMPLING_METHODS


class TimedEngine(Engine):
    """An engine instance with its calls timed: ``times[method] = [seconds, calls]`` (``step`` counts
    the steps of ``advance`` calls too).  The run loop drives it like any engine."""

    def __init__(self, inner: Engine):
        self.inner = inner
        self.times = {m: [0.0, 0] for m in _TIMED_METHODS}
        self.name, self.label = inner.name, getattr(inner, "label", inner.name)
        self.stepping, self.nominal_order = inner.stepping, inner.nominal_order
        self.torque_semantics = inner.torque_semantics
        self.dt = inner.dt

    def _timed(self, method, calls, fn, *args):
        t = time.perf_counter()
        try:
            return fn(*args)
        finally:
            self.times[method][0] += time.perf_counter() - t
            self.times[method][1] += calls

    def load(self, tree, state, t=0.0):
        return self._timed("load", 1, self.inner.load, tree, state, t)

    def step(self, t0, t1, motion):
        return self._timed("step", 1, self.inner.step, t0, t1, motion)

    def advance(self, t0, ends, motion):
        return self._timed("step", len(ends), self.inner.advance, t0, ends, motion)

    def state(self):
        return self._timed("state", 1, self.inner.state)

    def body_states(self):
        return self._timed("body_states", 1, self.inner.body_states)

    def joint_torques(self, t, motion, piece_time):
        return self._timed("joint_torques", 1, self.inner.joint_torques, t, motion, piece_time)

    def versions(self):
        return self.inner.versions()

    def close(self):
        self.inner.close()


def timed_run_engine(plan, spec: EngineSpec, dt: float):
    """:func:`harness.sim.runner.run_engine` on the engine wrapped in a :class:`TimedEngine`:
    (EngineRun, times)."""
    from harness.sim.runner import EngineRun, run_engine

    times = {m: [0.0, 0] for m in _TIMED_METHODS}
    try:
        engine = spec.make(dt)
    except Exception as exc:  # a bad option value: that engine's rows fail, the bench goes on
        return EngineRun(engine=spec.label, dt=dt, status="failed", message=failure_message(exc)), times
    timed = TimedEngine(engine)
    timed.label = spec.label
    times["stepping"] = engine.stepping
    try:
        run = run_engine(plan, timed, dt=dt)
    finally:
        close_quietly(engine)
    times.update(timed.times)
    return run, times


# ----------------------------------------------------------------------------------------------
# the bench


@dataclass
class BenchSettings:
    quick: bool = False
    ns: tuple = DEFAULT_NS
    kinds: tuple = ("chain", "tree")
    dts: tuple = DEFAULT_DTS
    drake_accuracies: tuple = DRAKE_ACCURACIES
    repeats: int = 3
    scaling_dt: float = 1e-3
    scaling_horizon: float = 0.3  # s of the 1 s motion (ramp-up and cruise)
    scaling_sample_dt: float = 0.01
    accuracy_duration: float = 1.0
    accuracy_accel: float = 0.2
    accuracy_sample_dt: float = 0.04  # a multiple of every swept step, so all runs share the samples
    mission_stage_duration: float | None = None  # None: the paper mission as written
    mission_stage_accel: float | None = None
    budget_s: float = 120.0  # per timed run: longer runs stop (and take no further repeats)
    measures: tuple = ("mission", "scaling", "accuracy")
    scenario: str = ""

    @classmethod
    def make(cls, quick: bool, **over) -> "BenchSettings":
        s = cls()
        if quick:
            s = cls(quick=True, ns=QUICK_NS, dts=QUICK_DTS, drake_accuracies=QUICK_DRAKE_ACCURACIES, repeats=1,
                    scaling_horizon=0.05, accuracy_duration=0.2, accuracy_accel=0.04, mission_stage_duration=0.25,
                    mission_stage_accel=0.05, budget_s=20.0)
        for k, v in over.items():
            if v is not None:
                setattr(s, k, v)
        return s


class Bench:
    def __init__(self, specs: list[EngineSpec], settings: BenchSettings, log=print):
        self.specs = specs
        self.settings = settings
        self.rows: list[dict] = []
        self.log = log
        self.refs: dict = {}
        self.info: dict = {}

    # -- rows -------------------------------------------------------------------------------
    def _row(self, spec: EngineSpec, measure: str, case_name: str, kind: str, n: int, n_bodies: int, dt: float,
             repeat: int, sim_s: float, steps: int, wall: float, load: float, status: str, message: str,
             nominal, stepping: str, err: dict | None = None, accuracy_option=np.nan, harness_share=np.nan) -> dict:
        err = err or {}
        row = dict(engine=spec.name, options=spec.options_text, label=spec.label, measure=measure, case=case_name,
                   kind=kind, n_modules=n, n_bodies=n_bodies, dt=dt, accuracy_option=accuracy_option, repeat=repeat,
                   steps=steps, sim_s=sim_s, wall_s=wall, load_s=load,
                   us_per_step=wall / steps * 1e6 if steps and np.isfinite(wall) else np.nan,
                   wall_per_sim_s=wall / sim_s if sim_s and np.isfinite(wall) else np.nan,
                   ratio_to_pinocchio=np.nan, step_s=wall if measure != "mission" else np.nan,
                   engine_sampling_s=np.nan, harness_s=np.nan, harness_share=harness_share, nominal_order=nominal,
                   stepping=stepping, status=status, message=message)
        for k in ("attitude_error_deg", "max_attitude_error_deg", "torque_error_rel", "peak_torque_error_rel"):
            row[k] = err.get(k, np.nan)
        self.rows.append(row)
        return row

    def _sim_row(self, spec, measure, case: Case, dt, repeat, sim: Sim, ref: RefSolution | None,
                 accuracy_option=np.nan) -> dict:
        err = errors(sim, ref) if spec.name != "reference" else None
        status, message = sim.status, sim.message
        if status == "ok" and err is not None and ref is not None and ref.samples:
            bad = agreement(err, ref.attitude_scale_deg)
            if bad:
                status, message = "disagrees", (message + "; " if message else "") + bad
        sim_s = (max(k[0] for k in sim.samples) - case.t0) if sim.samples and not sim.completed else case.sim_s
        return self._row(spec, measure, case.name, case.kind, case.n_modules, case.tree.n_bodies, dt, repeat, sim_s,
                         sim.steps, sim.wall_s, sim.load_s, status, message, sim.nominal_order, sim.stepping, err,
                         accuracy_option)

    def _reference(self, case: Case, sample_dt: float) -> RefSolution:
        key = (case.name, case.t_end, sample_dt)
        if key not in self.refs:
            sim = simulate(EngineSpec("reference"), case, self.settings.scaling_dt, sample_dt)
            self.refs[key] = (reference_solution(sim), sim)
        return self.refs[key][0]

    # -- measures ---------------------------------------------------------------------------
    def run_scaling(self) -> None:
        s = self.settings
        for kind in s.kinds:
            for n in s.ns:
                case = generated_case(kind, n, s.scaling_horizon)
                ref = self._reference(case, s.scaling_sample_dt)
                ref_sim = self.refs[(case.name, case.t_end, s.scaling_sample_dt)][1]
                self.log(f"scaling {case.name}: {case.tree.n_bodies} bodies, {case.sim_s:g} s at dt {s.scaling_dt * 1e3:g} ms")
                slow: set = set()
                for r in range(1, s.repeats + 1):
                    for spec in self.specs:
                        if spec.label in slow:
                            continue
                        sim = ref_sim if (spec.name == "reference" and r == 1 and not spec.options) else \
                            simulate(spec, case, s.scaling_dt, s.scaling_sample_dt, s.budget_s)
                        row = self._sim_row(spec, "scaling", case, s.scaling_dt, r, sim, ref)
                        self._print_row(row)
                        if sim.status != "ok" or not sim.completed or (sim.wall_s > s.budget_s / 3):
                            slow.add(spec.label)

    def run_accuracy(self) -> None:
        from harness.mission.plan import load_scenario

        s = self.settings
        case = paper_stage_case(load_scenario(s.scenario), s.accuracy_duration, s.accuracy_accel)
        ref = self._reference(case, s.accuracy_sample_dt)
        self.log(f"accuracy {case.name}: {case.tree.n_bodies} bodies, steps {', '.join(f'{d * 1e3:g}' for d in s.dts)} ms")
        for dt in s.dts:
            for spec in self.specs:
                if spec.name == "reference":
                    continue
                cls_adaptive = self._adaptive(spec)
                if cls_adaptive:
                    continue
                sim = simulate(spec, case, dt, s.accuracy_sample_dt, s.budget_s)
                self._print_row(self._sim_row(spec, "accuracy", case, dt, 1, sim, ref))
        # error-controlled engines: sweep their accuracy option, output grid = the sample grid
        for spec in self.specs:
            if spec.name == "reference" or not self._adaptive(spec):
                continue
            if "accuracy" in spec.kwargs:
                accs = (spec.kwargs["accuracy"],)
            else:
                accs = s.drake_accuracies
            for acc in accs:
                extra = {} if "accuracy" in spec.kwargs else {"accuracy": acc}
                sim = simulate(spec, case, s.scaling_dt, s.accuracy_sample_dt, s.budget_s, extra)
                self._print_row(self._sim_row(spec, "accuracy", case, np.nan, 1, sim, ref, accuracy_option=acc))

    def _adaptive(self, spec: EngineSpec) -> bool:
        try:
            e = spec.make(1e-3)
        except Exception:
            return False
        try:
            return getattr(e, "stepping", "step") == "adaptive"
        finally:
            try:
                e.close()
            except Exception:
                pass

    def run_mission(self) -> None:
        from harness.mission.plan import compile_mission
        from harness.mission.variants import with_stage_timing

        s = self.settings
        path = Path(s.scenario)
        if s.mission_stage_duration is None:
            plan = compile_mission(path)
        else:
            plan = compile_mission(with_stage_timing(path, s.mission_stage_duration, s.mission_stage_accel))
        scenario = plan.source
        name = scenario.name if s.mission_stage_duration is None else f"{scenario.name}_{s.mission_stage_duration:g}s_stages"
        dt = scenario.dt
        self.log(f"mission {name}: {scenario.duration:g} s at dt {dt * 1e3:g} ms (run_engine, engine calls timed inside it)")
        ref_run = None
        n_bodies = plan.max_bodies
        for spec in self.specs:
            run, times = timed_run_engine(plan, spec, dt)
            err = {}
            if spec.name == "reference" and not spec.options:
                ref_run = run
            elif ref_run is not None and run.n_rows and ref_run.n_rows:
                err = self._mission_errors(plan, ref_run, run)
            status, message = run.status, run.message
            if status == "ok" and err:
                bad = agreement(err, float(np.max(ref_run.columns["base_attitude_deg"])))
                if bad:
                    status, message = "disagrees", bad
            stepping = times.get("stepping", "")
            step_s, load_s = times["step"][0], times["load"][0]
            sampling_s = sum(times[m][0] for m in SAMPLING_METHODS)
            row = self._row(spec, "mission", name, "paper", len(scenario.modules), n_bodies, dt, 1, scenario.duration,
                            run.steps, run.wall_time_s, load_s, status, message, run.nominal_order, stepping, err)
            row_step = self._row(spec, "mission_stepping", name, "paper", len(scenario.modules), n_bodies, dt, 1,
                                 scenario.duration, times["step"][1], step_s, load_s, run.status,
                                 "engine.step calls inside run_engine", run.nominal_order, stepping)
            if run.wall_time_s > 0 and times["step"][1]:
                harness_s = run.wall_time_s - step_s - load_s - sampling_s
                for r in (row, row_step):
                    r.update(step_s=step_s, engine_sampling_s=sampling_s, harness_s=harness_s,
                             harness_share=harness_s / run.wall_time_s)
            self._print_row(row)
            self._print_row(row_step)
        self.info["mission"] = {"scenario": str(s.scenario), "name": name, "duration_s": scenario.duration, "dt": dt}

    @staticmethod
    def _mission_errors(plan, ref_run, run) -> dict:
        from harness.results.run_result import timeseries_frame
        from harness.results.summary import summarize

        ts = timeseries_frame([ref_run, run], plan.columns)
        if run.engine == "reference":  # an option variant of the reference: rename to compare
            return {}
        summ = summarize(ts, [ref_run, run])
        whole = summ[(summ["engine"] == run.engine) & (summ["stage"] == "all")]
        if whole.empty:
            return {}
        w = whole.iloc[0]
        ref_ts = ts[ts["engine"] == "reference"]
        taus = [c for c in ts.columns if c.startswith("tau_")]
        ref_peak = float(np.nanmax(np.abs(ref_ts[taus].to_numpy()))) if taus else np.nan
        run_peak = float(np.nanmax(np.abs(ts[ts["engine"] == run.engine][taus].to_numpy()))) if taus else np.nan
        return dict(attitude_error_deg=float(w["final_attitude_error_deg"]), max_attitude_error_deg=float(w["attitude_error_deg"]),
                    torque_error_rel=float(w["torque_error_rel"]),
                    peak_torque_error_rel=abs(run_peak - ref_peak) / ref_peak if ref_peak else np.nan)

    # -- driver -----------------------------------------------------------------------------
    def run(self) -> pd.DataFrame:
        s = self.settings
        self.info["load_average_start"] = list(os.getloadavg())
        t0 = time.perf_counter()
        if "mission" in s.measures:
            self.run_mission()
        if "scaling" in s.measures:
            self.run_scaling()
        if "accuracy" in s.measures:
            self.run_accuracy()
        self.info["bench_wall_s"] = time.perf_counter() - t0
        self.info["load_average_end"] = list(os.getloadavg())
        df = pd.DataFrame(self.rows, columns=CSV_COLUMNS)
        add_ratios(df)
        return df

    def _print_row(self, row: dict) -> None:
        what = row["measure"]
        dt = f"dt {row['dt'] * 1e3:g} ms" if np.isfinite(row["dt"]) else f"acc {row['accuracy_option']:g}"
        err = row["attitude_error_deg"]
        text = (f"  {row['label']:<24s} {what:<16s} {row['case']:<22s} {dt:<12s} r{row['repeat']} "
                f"{row['status']:<9s} {_fmt(row['us_per_step'], 'us/step', '.0f')} {_fmt(row['wall_s'], 's', '.2f')}"
                f" att.err {_fmt(err, 'deg', '.2e')}")
        if row["status"] != "ok" and row["message"]:
            text += f"  [{row['message'][:90]}]"
        self.log(text)


def _fmt(v, unit, spec) -> str:
    return f"{v:{spec}} {unit}" if isinstance(v, (int, float)) and np.isfinite(v) else f"- {unit}"


# ----------------------------------------------------------------------------------------------
# derived quantities


def add_ratios(df: pd.DataFrame) -> None:
    """ratio_to_pinocchio: wall per simulated second over Pinocchio's median in the same group."""
    if df.empty:
        return
    pin = df[(df["label"] == PIN) & (df["status"].isin(["ok", "disagrees"]))]
    med = pin.groupby(["measure", "case", "dt"], dropna=False)["wall_per_sim_s"].median()
    keys = list(zip(df["measure"], df["case"], df["dt"]))
    vals = []
    for key, w in zip(keys, df["wall_per_sim_s"]):
        try:
            base = med.loc[key]
        except KeyError:
            base = np.nan
        vals.append(w / base if np.isfinite(base) and base > 0 else np.nan)
    df["ratio_to_pinocchio"] = vals


def scaling_exponent(ns, costs) -> float:
    ns, costs = np.asarray(ns, float), np.asarray(costs, float)
    ok = np.isfinite(costs) & (costs > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(ns[ok]), np.log(costs[ok]), 1)[0])


def observed_order(dts, errs, scale: float) -> tuple[float, str]:
    """Least-squares log-log slope of error against step over the points above the noise floor.

    Points whose error is below ``ORDER_FLOOR_REL * scale`` are at the reference's accuracy (or
    round-off) and are left out; the slope uses the remaining points (at least two)."""
    dts, errs = np.asarray(dts, float), np.asarray(errs, float)
    floor = ORDER_FLOOR_REL * scale if np.isfinite(scale) and scale > 0 else 0.0
    ok = np.isfinite(errs) & (errs > floor) & (errs > 0)
    if ok.sum() < 2:
        return float("nan"), f"{int(ok.sum())} point(s) above the floor {floor:.2g}"
    used = ", ".join(f"{d * 1e3:g}" for d in sorted(dts[ok]))
    return float(np.polyfit(np.log(dts[ok]), np.log(errs[ok]), 1)[0]), f"steps {used} ms"


def summarize_bench(df: pd.DataFrame, refs: dict | None = None) -> pd.DataFrame:
    """Derived quantities: min/median costs, scaling exponents, convergence orders, mission overhead."""
    out = []
    if df.empty:
        return pd.DataFrame(columns=SUMMARY_COLUMNS)
    good = df[df["status"].isin(["ok", "disagrees"])]

    def add(label, quantity, value, case="", kind="", n=np.nan, dt=np.nan, detail=""):
        sub = df[df["label"] == label]
        eng = sub["engine"].iloc[0] if len(sub) else label
        opt = sub["options"].iloc[0] if len(sub) else ""
        out.append(dict(label=label, engine=eng, options=opt, quantity=quantity, case=case, kind=kind, n_modules=n,
                        dt=dt, value=value, detail=detail))

    sc = good[good["measure"] == "scaling"]
    for (label, kind, n, case), g in sc.groupby(["label", "kind", "n_modules", "case"], sort=False):
        add(label, "us_per_step_min", float(g["us_per_step"].min()), case, kind, n, detail=f"{len(g)} repeat(s)")
        add(label, "us_per_step_median", float(g["us_per_step"].median()), case, kind, n, detail=f"{len(g)} repeat(s)")
        add(label, "ratio_to_pinocchio_median", float(g["ratio_to_pinocchio"].median()), case, kind, n)
    for (label, kind), g in sc.groupby(["label", "kind"], sort=False):
        # the minimum over repeats: the cost least disturbed by other processes on a shared machine
        for quantity, cost in (("scaling_exponent", g.groupby("n_modules")["us_per_step"].min()),
                               ("scaling_exponent_median", g.groupby("n_modules")["us_per_step"].median())):
            if len(cost) < 2:
                continue
            p = scaling_exponent(cost.index, cost.values)
            detail = f"log-log fit over N = {', '.join(str(int(v)) for v in cost.index)}"
            if len(cost) >= 3:
                p_last = scaling_exponent(cost.index[-2:], cost.values[-2:])
                detail += f"; last pair N = {int(cost.index[-2])}->{int(cost.index[-1])}: {p_last:.2f}"
                add(label, quantity.replace("exponent", "exponent_last_pair"), p_last, kind=kind,
                    detail=f"N = {int(cost.index[-2])}->{int(cost.index[-1])}")
            add(label, quantity, p, kind=kind, detail=detail)
    acc = good[good["measure"] == "accuracy"]
    ref_scales = refs or {}
    for label, g in acc.groupby("label", sort=False):
        g = g[np.isfinite(g["dt"])]
        if len(g) < 2:
            continue
        case = g["case"].iloc[0]
        att_scale, tau_scale = ref_scales.get(case, (np.nan, np.nan))
        p, detail = observed_order(g["dt"], g["attitude_error_deg"], att_scale)
        add(label, "observed_order_attitude", p, case, detail=detail)
        p, detail = observed_order(g["dt"], g["torque_error_rel"], 1.0)
        add(label, "observed_order_torque", p, case, detail=detail)
        add(label, "nominal_order", float(g["nominal_order"].iloc[0]), case)
    mi = df[df["measure"] == "mission"]
    for _, r in mi.iterrows():
        add(r["label"], "mission_wall_s", float(r["wall_s"]), r["case"], detail=r["status"])
        add(r["label"], "mission_harness_share", float(r["harness_share"]), r["case"])
    return pd.DataFrame(out, columns=SUMMARY_COLUMNS)


def stdout_table(df: pd.DataFrame, summary: pd.DataFrame) -> str:
    """One line per engine: mission (wall, ratio, harness share), chain cost per step (minimum over
    repeats) and median ratio to Pinocchio at the smallest and largest N, scaling exponents (fit over
    all N / the last pair of N), observed and nominal order."""
    labels = list(dict.fromkeys(df["label"]))
    sc = df[df["measure"] == "scaling"]
    ns = sorted(sc["n_modules"].unique()) if len(sc) else []
    lo, hi = (ns[0], ns[-1]) if ns else (None, None)

    def q(label, quantity, **kw):
        s = summary[(summary["label"] == label) & (summary["quantity"] == quantity)]
        for k, v in kw.items():
            s = s[s[k] == v]
        return float(s["value"].iloc[0]) if len(s) else np.nan

    head = f"{'engine':<24s} {'mission s':>9s} {'x pin':>6s} {'harness':>7s}"
    if lo is not None:
        head += f" {'chain' + str(lo) + ' us':>11s} {'x pin':>6s} {'chain' + str(hi) + ' us':>12s} {'x pin':>6s} {'p chain/last':>12s} {'p tree/last':>12s}"
    head += f" {'order':>6s} {'nominal':>7s}"
    lines = [head, "-" * len(head)]
    mi = df[df["measure"] == "mission"]
    for label in labels:
        m = mi[mi["label"] == label]
        line = f"{label:<24s} {_num(m['wall_s'].iloc[0] if len(m) else np.nan, 9, '.2f')} " \
               f"{_num(m['ratio_to_pinocchio'].iloc[0] if len(m) else np.nan, 6, '.2f')} " \
               f"{_num(100 * m['harness_share'].iloc[0] if len(m) else np.nan, 6, '.0f')}%"
        if lo is not None:
            for n in (lo, hi):
                line += f" {_num(q(label, 'us_per_step_min', kind='chain', n_modules=n), 11 if n == lo else 12, '.0f')}"
                line += f" {_num(q(label, 'ratio_to_pinocchio_median', kind='chain', n_modules=n), 6, '.2f')}"
            for kind in ("chain", "tree"):
                fit, last = q(label, "scaling_exponent", kind=kind), q(label, "scaling_exponent_last_pair", kind=kind)
                line += f" {_num(fit, 5, '.2f')}/{_num(last, 4, '.1f')}"
        line += f" {_num(q(label, 'observed_order_attitude'), 6, '.2f')} {_num(q(label, 'nominal_order'), 7, '.0f')}"
        lines.append(line)
    flagged = df[~df["status"].isin(["ok"])]
    if len(flagged):
        lines.append("")
        lines.append("flagged runs:")
        for _, r in flagged.drop_duplicates(["label", "measure", "case", "status"]).iterrows():
            lines.append(f"  {r['label']} {r['measure']} {r['case']}: {r['status']}: {r['message']}")
    return "\n".join(lines)


def _num(v, width, spec) -> str:
    return f"{v:>{width}{spec}}" if np.isfinite(v) else f"{'-':>{width}s}"


# ----------------------------------------------------------------------------------------------
# output


def write_bench(out: Path, df: pd.DataFrame, summary: pd.DataFrame, info: dict) -> list[str]:
    from harness.results.run_result import write_files_atomically

    files = {
        "bench.csv": df.to_csv(index=False, float_format="%.9g").encode(),
        "bench_summary.csv": summary.to_csv(index=False, float_format="%.9g").encode(),
        "bench.json": json.dumps(info, indent=2, default=_json_default).encode(),
    }
    try:
        from reports.bench_html import render_bench_html

        files["bench.html"] = render_bench_html(df, summary, info).encode()
    except ImportError as exc:  # the HTML needs plotly; the CSV does not
        info.setdefault("notes", []).append(f"bench.html not written: {exc}")
    write_files_atomically(out, files)
    return sorted(files)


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
    from harness.results.provenance import git_revision, machine, package_versions

    if not settings.get("scenario"):
        settings["scenario"] = str(shipped(PAPER_MISSION))
    s = BenchSettings.make(quick, **settings)
    specs, notes = engine_specs(engines, quick)
    bench = Bench(specs, s, log=log)
    df = bench.run()
    ref_scales = {}
    for (case, _t, _sdt), (ref, _sim) in bench.refs.items():
        ref_scales[case] = (ref.attitude_scale_deg, ref.torque_scale)
    summary = summarize_bench(df, ref_scales)
    info = dict(bench.info)
    info.update({
        "settings": {k: getattr(s, k) for k in s.__dataclass_fields__},
        "engines": [sp.label for sp in specs],
        "notes": notes,
        "reference_scales": {c: {"attitude_excursion_deg": a, "peak_torque_Nm": t} for c, (a, t) in ref_scales.items()},
        "agreement_bounds": {"attitude_rel": AGREE_ATTITUDE_REL, "attitude_abs_deg": AGREE_ATTITUDE_ABS_DEG,
                             "torque_rel": AGREE_TORQUE_REL},
        "git_revision": git_revision(),
        "machine": machine(),
        "cpu_count": os.cpu_count(),
        "packages": package_versions(),
    })
    if out_dir is not None:
        info["files"] = write_bench(Path(out_dir), df, summary, info)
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


def cmd_bench(args) -> int:
    out = Path(args.out)
    over = dict(ns=args.ns, dts=tuple(d * 1e-3 for d in args.dts_ms) if args.dts_ms else None, repeats=args.repeats,
                budget_s=args.budget, measures=tuple(args.measures.split(",")) if args.measures else None,
                scenario=args.scenario, kinds=tuple(args.kinds.split(",")) if args.kinds else None)
    from harness.mission.generate import KINDS

    for m in over["measures"] or ():
        if m not in ("mission", "scaling", "accuracy"):
            raise UsageError(f"--measures: unknown measure {m!r} (mission, scaling, accuracy)")
    for k in over["kinds"] or ():
        if k not in KINDS:
            raise UsageError(f"--kinds: unknown kind {k!r} ({', '.join(KINDS)})")
    if args.repeats is not None and args.repeats < 1:
        raise UsageError(f"--repeats: must be at least 1, got {args.repeats}")
    if args.budget is not None and not args.budget > 0:
        raise UsageError(f"--budget: must be positive, got {args.budget:g}")
    engine_specs(args.engines, args.quick)  # unknown engines or malformed options: one line, exit 2
    t0 = time.perf_counter()
    df, summary, info = run_bench(args.engines, quick=args.quick, out_dir=out, **over)
    print()
    print(f"machine: {info['cpu_count']} cores, load average {info['load_average_start'][0]:.2f} at start, "
          f"{info['load_average_end'][0]:.2f} at end; times relative to pinocchio ('x pin') travel between machines")
    print(stdout_table(df, summary))
    print(f"\nwrote {', '.join(str(out / f) for f in info.get('files', []))} in {time.perf_counter() - t0:.1f} s")
    return 0


def register(subparsers) -> None:
    b = subparsers.add_parser("bench", help="cost per step, scaling with module count and accuracy per cost of every engine")
    b.add_argument("--engines", default=None,
                   help="comma list (options after ':' e.g. mujoco:integrator=euler), 'core' or 'all' (default: all "
                        "installed engines plus the mujoco-euler and drake-discrete variants)")
    b.add_argument("--quick", action="store_true", help="smoke test: N = 10, 50, steps 4, 2, 1 ms, one repeat, short horizons")
    b.add_argument("--out", default="out/bench", help="output directory (bench.csv, bench_summary.csv, bench.json, bench.html)")
    b.add_argument("--ns", type=_ints, default=None, help="module counts of the generated trees (default 10,25,50,100,200)")
    b.add_argument("--kinds", default=None, help="generated kinds: chain,tree")
    b.add_argument("--dts-ms", type=_floats, default=None, help="swept time steps in ms (default 8,4,2,1,0.5,0.25,0.125)")
    b.add_argument("--repeats", type=int, default=None, help="repeats of each scaling measurement (default 3)")
    b.add_argument("--budget", type=float, default=None, help="seconds per timed run before it is stopped (default 120)")
    b.add_argument("--measures", default=None, help="subset of mission,scaling,accuracy")
    b.add_argument("--scenario", default=None, help="mission scenario (default scenarios/paper_mission.toml)")
    b.set_defaults(func=cmd_bench)
