"""Timing one run: the harness's run loop on an engine whose calls are timed, and the engine's native step.

* :func:`timed_run`: :func:`harness.sim.runner.run_engine` on the engine wrapped in a
  :class:`TimedEngine` (every measurement with the harness around it goes through the one run loop);
  the wrapper's times split the run into the engine's stepping (``step`` and ``advance`` calls), its
  sampling calls (``state``, ``body_states``, ``joint_torques``), its ``load`` and the rest.  An
  engine that records whole blocks of samples in one call (``record_block``) does its stepping and
  sampling together there: those calls are counted as stepping (their steps too).
* :func:`native_run`: the engine's own calls of one step with no harness around them: the case is
  loaded and advanced a few steps through the adapter's ``advance``; then, for consecutive steps of
  the case's step grid, ``native_step(t0, t1, motion)`` gives a callable making exactly the engine's
  own calls of that step (:meth:`adapters.base.Engine.native_step`, its inputs prepared outside the
  timing), and the calls of those callables are timed, several repeats; the minimum over repeats per
  step is the native cost.  An engine whose ``native_step`` gives None (the default) or raises
  NotImplementedError is ``unsupported``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from adapters.base import Engine, EngineError, close_quietly, failure_message
from adapters.registry import EngineSpec
from harness.sim.grid import stage_grid

_clock = time.perf_counter


def _one(*args, **kwargs) -> int:
    return 1


def _timed(method: str, bucket: str, calls=_one):
    """A :class:`TimedEngine` method: the inner engine's ``method``, its time and ``calls(*args)``
    calls added to ``times[bucket]``.  One frame around the call (the wrapper's own cost is counted
    as the harness's): two clock reads and two additions."""

    def call(self, *args, **kwargs):
        rec, c = self.times[bucket], _clock()
        try:
            return getattr(self.inner, method)(*args, **kwargs)
        finally:
            rec[0] += _clock() - c
            rec[1] += calls(*args, **kwargs)

    call.__name__ = method
    return call


SAMPLING_METHODS = ("state", "body_states", "joint_torques")
TIMED_METHODS = ("load", "step", "record_block") + SAMPLING_METHODS


class TimedEngine(Engine):
    """An engine instance with its calls timed: ``times[method] = [seconds, calls]`` (``step`` counts
    the steps of ``advance`` calls too).  The run loop drives it like any engine."""

    def __init__(self, inner: Engine, label: str | None = None):
        self.inner = inner
        self.times = {m: [0.0, 0] for m in TIMED_METHODS}
        self.name, self.label = inner.name, label or getattr(inner, "label", inner.name)
        self.stepping, self.nominal_order = inner.stepping, inner.nominal_order
        self.torque_semantics = inner.torque_semantics
        self.dt = inner.dt

    load = _timed("load", "load")
    step = _timed("step", "step")
    advance = _timed("advance", "step", lambda t0, ends, motion: len(ends))

    def records_blocks(self, motion):
        return self.inner.records_blocks(motion)

    record_block = _timed("record_block", "record_block", lambda t0, block, motion: block.steps)

    state = _timed("state", "state")
    body_states = _timed("body_states", "body_states")
    joint_torques = _timed("joint_torques", "joint_torques")

    def versions(self):
        return self.inner.versions()

    def close(self):
        self.inner.close()


def make_engine(spec: EngineSpec, dt: float, extra_options: dict | None = None) -> tuple[Engine | None, str, str]:
    """(engine, status, message): ``unavailable`` when its class cannot be imported, ``failed`` when
    it cannot be built (a bad option value)."""
    try:
        cls = spec.engine_class()
    except EngineError as exc:
        return None, "unavailable", str(exc)
    try:
        return cls(dt=dt, **spec.kwargs, **(extra_options or {})), "ok", ""
    except Exception as exc:  # a bad option value: that engine's rows fail, the bench goes on
        return None, "failed", failure_message(exc)


@dataclass
class TimedRun:
    """One :func:`~harness.sim.runner.run_engine` run with the engine's calls timed."""

    run: object  # EngineRun
    times: dict = field(default_factory=lambda: {m: [0.0, 0] for m in TIMED_METHODS})
    stepping: str = ""
    nominal_order: float = float("nan")

    @property
    def status(self) -> str:
        return self.run.status

    @property
    def step_s(self) -> float:
        """The timed stepping: ``step``, ``advance`` and ``record_block`` calls (the last with their
        samples' body states and torques)."""
        return self.times["step"][0] + self.times["record_block"][0]

    @property
    def steps(self) -> int:
        return self.times["step"][1] + self.times["record_block"][1]

    @property
    def load_s(self) -> float:
        return self.times["load"][0] if self.times["load"][1] else float("nan")

    @property
    def sampling_s(self) -> float:
        return sum(self.times[m][0] for m in SAMPLING_METHODS)

    @property
    def sim_s(self) -> float:
        """Simulated seconds the run covered (to its last row)."""
        t = self.run.columns.get("t", ())
        return float(t[-1] - t[0]) if len(t) else 0.0


def timed_run(plan, spec: EngineSpec, dt: float, budget_s: float | None = None,
              extra_options: dict | None = None) -> TimedRun:
    """``run_engine(plan, TimedEngine(engine), dt, budget_s=budget_s)``; never raises for engine failures."""
    from harness.sim.runner import EngineRun, run_engine

    engine, status, message = make_engine(spec, dt, extra_options)
    if engine is None:
        return TimedRun(EngineRun(engine=spec.label, dt=dt, status=status, message=message))
    timed = TimedEngine(engine, spec.label)
    try:
        run = run_engine(plan, timed, dt=dt, budget_s=budget_s)
    finally:
        close_quietly(engine)
    nominal = run.nominal_order if run.nominal_order is not None else engine.nominal_order
    return TimedRun(run, timed.times, engine.stepping, float(nominal))


@dataclass
class NativeRun:
    status: str = "ok"
    message: str = ""
    us_per_step: float = float("nan")  # minimum over repeats of the time per native_step call
    repeat_us: list = field(default_factory=list)  # per repeat, time per call (us)
    steps: int = 0  # native_step calls timed (all repeats)
    wall_s: float = float("nan")  # their total time
    sim_s: float = float("nan")  # simulated seconds they covered
    load_s: float = float("nan")
    stepping: str = ""
    nominal_order: float = float("nan")


def native_run(plan, spec: EngineSpec, dt: float, warmup_steps: int, steps: int, repeats: int,
               budget_s: float | None = None) -> NativeRun:
    """Time ``repeats`` blocks of up to ``steps`` consecutive ``engine.native_step`` calls on the
    plan's first stage, after loading it and advancing ``warmup_steps`` steps through ``advance``
    (blocks shrink to fit the stage's steps; repeats stop once ``budget_s`` is spent)."""
    out = NativeRun()
    engine, out.status, out.message = make_engine(spec, dt)
    if engine is None:
        return out
    try:
        out.stepping, out.nominal_order = engine.stepping, float(engine.nominal_order)
        native = engine.native_step
        stage = plan.stages[0]
        motion = stage.motion
        grid = stage_grid(stage, dt, 1.0 / plan.output_rate_hz, engine.stepping == "adaptive")
        ends = [float(t) for t in grid.step_ends]
        warm = max(0, min(warmup_steps, len(ends) - repeats))
        per = max(1, min(steps, (len(ends) - warm) // max(repeats, 1)))
        t = time.perf_counter()
        engine.load(plan.tree, plan.state.copy(), stage.start)
        out.load_s = time.perf_counter() - t
        if warm:
            engine.advance(stage.start, ends[:warm], motion)
        i, t_prev, total = warm, (ends[warm - 1] if warm else stage.start), 0.0
        t_first = t_prev
        for _ in range(repeats):
            block = ends[i:i + per]
            if not block:
                break
            calls = []
            for t1 in block:
                calls.append(native(t_prev, t1, motion))
                t_prev = t1
            if any(c is None for c in calls):
                out.status, out.message = "unsupported", f"{type(engine).__name__} has no native_step"
                return out
            t = time.perf_counter()
            for call in calls:
                call()
            elapsed = time.perf_counter() - t
            total += elapsed
            out.repeat_us.append(elapsed / len(block) * 1e6)
            out.steps += len(block)
            i += len(block)
            if budget_s is not None and total > budget_s:
                break
        st = engine.state()
        if not (np.all(np.isfinite(st.base_quat)) and np.all(np.isfinite(st.base_angular_velocity))):
            raise EngineError(f"non-finite base state after native steps at t = {t_prev:.4f} s")
        out.us_per_step = min(out.repeat_us) if out.repeat_us else float("nan")
        out.wall_s, out.sim_s = total, t_prev - t_first
    except NotImplementedError as exc:
        out.status, out.message = "unsupported", failure_message(exc)
    except Exception as exc:  # an engine failing must not stop the bench
        out.status, out.message = "failed", failure_message(exc)
    finally:
        close_quietly(engine)
    return out
