"""Planning a whole mission: every stage optimised in turn, the baselines, the planned scenarios.

:func:`plan_mission` compiles the source (a lattice scenario, optionally shortened to its first
stages), plans each stage (:func:`harness.ops.planner.optimise.optimise_stage`) and the sequential
baseline (:func:`harness.ops.planner.baselines.best_sequential`), writes both as scenario texts
(:func:`harness.ops.planner.scenario_writer.planned_toml`) and compiles them, so the lattice check
runs on the written paths.

The SLSQP searches of all stages together get ``PlanSettings.evaluations`` model runs; each stage in
turn gets a share of what the earlier stages' searches left, in proportion to its straight-line max
attitude over the limit (:func:`stage_weight`), and at most ``PlanSettings.iterations`` SLSQP
iterations (each stage's final projection onto its constraints adds its own runs).
Counts, not the clock, so that the same scenario and settings give the same planned scenario text
at any machine load and with any number of workers.  CPU and wall time of the planning are measured
for the report only; ``PlanSettings.max_wall_s`` is a guard that ends the planning with
:class:`~harness.ops.planner.guard.PlanningCutShort` (an error, no plan).

:func:`duration_tradeoff` plans the same mission with every stage lasting each of several durations
and measures the planned max attitude on the R-W engine (the full run of the planned scenario).
"""
from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.errors import ScenarioError, UsageError
from harness.mission.plan import compile_mission
from harness.mission.scenario import Scenario, parse_scenario_bytes
from harness.ops.planner import guard as wall_guard
from harness.ops.planner.baselines import (
    SequentialSchedule,
    best_sequential,
    slot_description,
)
from harness.ops.planner.limits import JointLimits
from harness.ops.planner.optimise import (
    OBJECTIVES,
    StageOptimum,
    default_workers,
    optimise_stage,
)
from harness.ops.planner.problem import StageProblem
from harness.ops.planner.scenario_writer import planned_toml, shortened_toml


#: model runs of the SLSQP searches of all stages together, by default (the paper mission: see
#: docs/planning.md for the planning time it takes on 2 cores)
DEFAULT_EVALUATIONS = 80_000
#: SLSQP iterations per stage at most, by default
DEFAULT_ITERATIONS = 2000


@dataclass(frozen=True)
class PlanSettings:
    objective: str = "max-attitude"
    limit_deg: float = 0.32
    knots: int = 8
    iterations: int = DEFAULT_ITERATIONS  # SLSQP iterations per stage at most
    moving_only: bool = False
    stages: int | None = None  # plan only the first N stages
    evaluations: int = DEFAULT_EVALUATIONS  # model runs of the SLSQP searches of all stages together
    max_wall_s: float | None = None  # guard: wall time (s) after which the planning ends with an error
    workers: int = 0  # threads of the optimiser's Jacobian (0: the CPUs this process may use); no effect on results
    dt: float | None = None  # engine time step (s) of the planned and sequential scenarios (None: the source's)
    #: time step (s) of the first-order engines in those scenarios (scenario.engine_dt; None: a tenth of
    #: their dt; 0: none of their own)
    first_order_dt: float | None = None

    def check(self, where: str = "plan") -> None:
        if self.objective not in OBJECTIVES:
            from harness.errors import did_you_mean

            raise UsageError(f"--objective: unknown objective {self.objective!r}{did_you_mean(self.objective, OBJECTIVES)} "
                             f"(one of {', '.join(OBJECTIVES)})")
        if not (math.isfinite(self.limit_deg) and self.limit_deg > 0):
            raise UsageError(f"--limit-deg: must be a positive number of degrees, got {self.limit_deg:g}")
        if self.knots < 1 or self.knots > 40:
            raise UsageError(f"--knots: must be between 1 and 40, got {self.knots}")
        if self.iterations < 1:
            raise UsageError(f"--iterations: must be at least 1, got {self.iterations}")
        if self.stages is not None and self.stages < 1:
            raise UsageError(f"--stages: must be at least 1, got {self.stages}")
        if self.evaluations < 1:
            raise UsageError(f"--evaluations: must be at least 1, got {self.evaluations}")
        if self.max_wall_s is not None and not (math.isfinite(self.max_wall_s) and self.max_wall_s > 0):
            raise UsageError(f"--max-wall-s: must be a positive number of seconds, got {self.max_wall_s:g}")
        if self.dt is not None and not (math.isfinite(self.dt) and 0 < self.dt <= 0.1):
            raise UsageError(f"--dt: must be a time step in (0, 0.1] s, got {self.dt:g}")
        if self.workers < 0:
            raise UsageError(f"--workers: must be at least 0, got {self.workers}")
        if self.first_order_dt is not None and not (math.isfinite(self.first_order_dt) and 0 <= self.first_order_dt <= 0.1):
            raise UsageError(f"--first-order-dt: must be a time step in (0, 0.1] s, or 0 for none, got "
                             f"{self.first_order_dt:g}")

    def engine_steps(self, source_dt: float) -> dict:
        """``scenario.engine_dt`` of the written scenarios: the first-order engines (their integrators'
        error grows with dt and with the planned motions' accelerations) at ``first_order_dt``."""
        from adapters.registry import first_order_engines

        dt = self.dt or source_dt
        step = dt / 10.0 if self.first_order_dt is None else self.first_order_dt
        if not step or step >= dt:
            return {}
        return {name: step for name in first_order_engines()}


@dataclass
class StageOutcome:
    index: int
    name: str
    moving: dict  # joint -> displacement (rad)
    optimum: StageOptimum
    sequential: SequentialSchedule
    clearance_cells: float
    fallback: bool = False  # the lattice check refused the planned path: the straight line is used


@dataclass
class MissionPlanResult:
    source: Path
    settings: PlanSettings
    limits: JointLimits
    plan: object  # the compiled (possibly shortened) source plan
    stages: list[StageOutcome]
    planned_text: str
    sequential_text: str
    trapezoid_text: str
    planned_plan: object  # compiled planned scenario
    sequential_plan: object
    wall_s: float  # measurements of the planning, for the report (no output text depends on them)
    cpu_s: float
    notes: list = field(default_factory=list)

    @property
    def evaluations(self) -> int:
        """Model runs of the optimisation, all stages."""
        return sum(o.optimum.evaluations for o in self.stages)


def load_source(path, n_stages: int | None):
    """The compiled lattice plan of ``path`` (its first ``n_stages`` stages)."""
    plan = compile_mission(path)
    if not isinstance(plan.source, Scenario):
        raise UsageError(f"{path}: the planner needs a lattice scenario (modules on the lattice), not a robot scenario")
    if n_stages is not None:
        if n_stages > len(plan.stages):
            raise UsageError(f"{path}: --stages: the scenario has {len(plan.stages)} stage(s), got {n_stages}")
        if n_stages < len(plan.stages):
            plan = compile_mission(parse_scenario_bytes(shortened_toml(path, n_stages).encode(), Path(path)))
    return plan


def _compile_text(text: str, source: Path, what: str, tolerate: bool = False):
    """The compiled scenario text (``tolerate``: None when the lattice check refuses it)."""
    try:
        return compile_mission(parse_scenario_bytes(text.encode(), source))
    except ScenarioError as exc:
        if tolerate:
            return None
        raise ScenarioError(source, f"{what} scenario", str(exc)) from None


def plan_mission(path, settings: PlanSettings = PlanSettings(), log=None, stage_duration: float | None = None
                 ) -> MissionPlanResult:
    """Plan every stage of the scenario at ``path`` (``stage_duration``: every stage lasting that many
    seconds instead of the source's, trapezoid ramps scaled alike)."""
    settings.check()
    path = Path(path)
    plan = load_source(path, settings.stages)
    n = len(plan.stages)
    durations = None
    if stage_duration is not None:
        plan = compile_mission(parse_scenario_bytes(shortened_toml(path, n, stage_duration).encode(), path))
        durations = {k: stage_duration for k in range(n)}
    limits = JointLimits.from_claims(plan.claims)
    wall0, cpu0 = time.perf_counter(), time.process_time()
    guard = None if settings.max_wall_s is None else wall_guard.WallGuard(settings.max_wall_s)
    outcomes = []
    problems = [StageProblem(plan, stage, limits, knots=settings.knots, moving_only=settings.moving_only)
                for stage in plan.stages if stage.moving]
    weights = [stage_weight(pr, settings.limit_deg) for pr in problems]
    workers = settings.workers or default_workers()
    used = 0
    for k, problem in enumerate(problems):
        stage = problem.stage
        where = f"stage {stage.number}"
        share = stage_share(settings.evaluations - used, weights[k:])
        seq = best_sequential(problem, guard, where)
        opt = optimise_stage(problem, settings.objective, settings.limit_deg, settings.iterations, workers=workers,
                             evaluations=share, guard=guard, where=where)
        used += opt.search_evaluations
        outcomes.append(StageOutcome(stage.index, stage.name, stage.moving, opt, seq, problem.clearance_cells))
        if log:
            log(f"  stage {stage.number}: model max attitude {max(opt.start_measures['attitude_deg']):.4f} deg "
                f"(straight line) -> {opt.max_attitude_deg:.4f} deg planned, {seq.max_attitude_deg:.4f} deg sequential "
                f"({' '.join(seq.order)}); {opt.iterations} iterations, {opt.search_evaluations} model runs of its share "
                f"{share} in the search, {opt.evaluations} with the projection; "
                f"stopped: {opt.message}; {opt.cpu_s:.1f} s CPU, {opt.wall_s:.1f} s wall"
                f"{'' if opt.feasible else '; CONSTRAINTS NOT MET'}")
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    notes_out = []
    planned_text, planned_plan = _planned_scenario(path, plan, outcomes, settings, durations, notes_out, log)
    seq_note = "sequential baseline (one joint at a time, best order, rest-to-rest quintics in equal slots)"
    seq_notes = {o.index: f"sequential: {slot_description(o.sequential)}" for o in outcomes}
    sequential_text = planned_toml(path, plan, {o.index: o.sequential.path for o in outcomes}, "_sequential", seq_note,
                                   seq_notes, n, durations, settings.dt,
                                   settings.engine_steps(plan.dt))
    trapezoid_text = shortened_toml(path, n, stage_duration)
    sequential_plan = _compile_text(sequential_text, path, "sequential", tolerate=True)
    return MissionPlanResult(path, settings, limits, plan, outcomes, planned_text, sequential_text, trapezoid_text,
                             planned_plan, sequential_plan, wall, cpu, notes_out)


def stage_share(left: int, weights: list) -> int:
    """Model runs the next stage gets: ``left`` (what the earlier stages left of the budget) times its
    weight (``weights[0]``) over the weights of it and the stages after it, rounded down."""
    return max(0, int(max(left, 0) * weights[0] / sum(weights)))


def stage_weight(problem: StageProblem, limit_deg: float) -> float:
    """Weight of a stage in the model-run budget: its straight-line max attitude over the limit, at least 1
    (a stage far above the limit needs the most iterations)."""
    m = problem.measures(problem.param.path(np.zeros(problem.param.size)))
    return max(1.0, float(np.max(m["attitude_deg"])) / limit_deg)


def _planned_scenario(path, plan, outcomes, settings, durations, notes_out, log):
    """The planned scenario's text and compiled plan.  A stage whose planned path the lattice check
    refuses (its sweep samples fall between the optimiser's) gets the straight joint-space line between
    its end angles instead (the source's geometric path), with a note."""
    n = len(plan.stages)
    while True:
        note = (f"joint paths planned by msr-harness plan (objective {settings.objective}, {settings.knots} interior "
                f"quintic knots per joint{', moving joints only' if settings.moving_only else ', every free joint'}, "
                f"at most {settings.iterations} SLSQP iterations per stage and {settings.evaluations} model runs of the "
                "searches in all); each stage's end angles are the source's")
        notes = {o.index: f"planned: max base attitude on the planner's model {o.optimum.max_attitude_deg:.4f} deg, "
                          f"final {o.optimum.measures['final_deg']:.4f} deg" for o in outcomes}
        text = planned_toml(path, plan, {o.index: o.optimum.path for o in outcomes}, "_planned", note, notes, n,
                            durations, settings.dt, settings.engine_steps(plan.dt))
        try:
            return text, compile_mission(parse_scenario_bytes(text.encode(), path))
        except ScenarioError as exc:
            m = re.match(r"stages\[(\d+)\]", exc.field)
            bad = [o for o in outcomes if m and o.index == int(m.group(1)) and not o.fallback]
            if not bad:
                raise ScenarioError(path, "planned scenario", str(exc)) from None
            o = bad[0]
            o.fallback = True
            o.optimum.path = o.optimum.path_at_start
            msg = (f"stage {o.index + 1}: the lattice check refused the planned path ({exc.message}); the straight "
                   "joint-space line between its end angles is used instead")
            notes_out.append(msg)
            if log:
                log(f"  {msg}")


def rw_max_attitude(plan) -> tuple[float, list]:
    """(max base attitude over the mission, per stage max) in deg on the R-W engine at the plan's dt."""
    from harness.sim.runner import run_engine

    run = run_engine(plan, "rw")
    if run.status != "ok":
        return math.nan, []
    df = run.frame()
    per = [float(g["base_attitude_deg"].max()) for _, g in df.groupby("stage")]
    return float(df["base_attitude_deg"].max()), per


def time_scaled_duration(measures: dict, duration: float) -> float:
    """The shortest duration (s) at which the same joint path, run uniformly faster or slower, keeps
    every motor limit.  With zero momentum and no gravity a path run in time T instead of T0 has its
    rates scaled by T0 / T, its accelerations and torques (mixed dynamics: M(q) q'' plus terms
    quadratic in the rates) by (T0 / T)^2 and its power by (T0 / T)^3, while its base attitude
    stays the same (it depends on the joint path only); ``measures``: the model's peaks as ratios to
    the limits at ``duration``."""
    r = {k: float(np.max(measures[k])) for k in ("rate", "accel", "torque", "power")}
    return duration * max(r["rate"], math.sqrt(r["accel"]), math.sqrt(r["torque"]), max(r["power"], 0.0) ** (1.0 / 3.0))


def duration_tradeoff(path, durations, settings: PlanSettings, log=None) -> list[dict]:
    """For each stage duration (s): the mission with every stage lasting it, planned; rows of duration,
    the planned and trapezoid max attitude on the R-W engine (whole mission and per stage), whether the
    model's constraints hold, planning CPU time, and the shortest equal stage duration at which the
    planned paths, time-scaled, keep the motor limits (:func:`time_scaled_duration`)."""
    rows = []
    for d in durations:
        cpu0 = time.process_time()
        res = plan_mission(path, settings, stage_duration=float(d))
        trap_max, _ = rw_max_attitude(res.plan)
        plan_max, plan_per = rw_max_attitude(res.planned_plan)
        row = {"duration_s": float(d), "planned_max_attitude_deg": plan_max, "trapezoid_max_attitude_deg": trap_max,
               "constraints_met": all(o.optimum.feasible for o in res.stages),
               "meets_limit": bool(plan_max <= settings.limit_deg), "planning_cpu_s": time.process_time() - cpu0}
        for k, v in enumerate(plan_per, start=1):
            row[f"stage{k}_planned_max_attitude_deg"] = v
        shortest = [time_scaled_duration(o.optimum.measures, float(d)) for o in res.stages]
        row["path_min_duration_s"] = max(shortest) if shortest else math.nan
        rows.append(row)
        if log:
            log(f"  {d:g} s stages: planned {plan_max:.4f} deg, trapezoids {trap_max:.4f} deg"
                f"{'' if row['constraints_met'] else ' (constraints not met)'}")
    return rows
