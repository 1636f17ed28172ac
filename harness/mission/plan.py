"""The mission plan: compiled once from a mission source, then only read.

``plan = compile_mission(source)`` turns a source (a scenario file or a parsed
:class:`~harness.mission.scenario.Scenario`; generated cases through :func:`single_stage_plan`) into
a :class:`MissionPlan`: the initial tree and state, and per stage its times, events, the ideal tree
in which its motion runs, the motion in that tree's joint order, the facts ``validate`` prints, the
timeseries schema and the claims.  Lattice feasibility runs here, once.  Every consumer reads the
plan: the run loop (``run_engine(plan, engine)``), isolated engine processes (which receive it
pickled), the bench, the nightly, sweeps and the report.  Engines never see the scenario.

Trees are built from the parts' world poses on the lattice, so a tree's zero configuration is the
configuration it is built in.  A stage with events runs in the tree built after them (the run loop
rebuilds that tree from each engine's actual poses at the event, :mod:`harness.mission.lattice_events`);
a stage without events continues in the previous stage's tree, its motion starting from the joint
values the previous stage ended at.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from harness.mission.claims import Claims
from harness.mission.feasibility import LatticeStage, check_feasibility
from harness.mission.lattice_events import LatticeEvents
from harness.errors import ScenarioError
from harness.mission.robot_scenario import RobotScenario, stage_motions
from harness.mission.scenario import Scenario, parse_scenario
from harness.model.conventions import joint_name
from harness.model.lattice import angle_to_steps
from harness.model.metrics import SAMPLE_COLUMNS
from harness.model.motion import JointMotion
from harness.model.topology import PLATFORM, Assembly, build_tree, lattice_poses
from harness.model.tree import MultibodyTree, TreeState


@dataclass(frozen=True, eq=False)
class StagePlan:
    """One stage of a mission (``index`` 0-based; reports number stages from 1)."""

    index: int
    name: str
    start: float  # s
    end: float  # s
    events: tuple  # the source's events (their str() in reports)
    tree: MultibodyTree  # the ideal tree the stage's motion runs in
    motion: JointMotion  # in ``tree``'s joint order
    transition: LatticeEvents | None = None  # applies the events to an engine's state (None: no events)
    lattice: LatticeStage | None = None  # the lattice course of the stage (lattice sources)
    #: the run loop's time grids of this stage, by (dt, output interval, adaptive), made once where the
    #: plan is run (harness.sim.grid.prepare_grids) and carried with the plan to isolated engines
    grids: dict = field(default_factory=dict, repr=False)

    @property
    def number(self) -> int:
        return self.index + 1

    @property
    def duration(self) -> float:
        return self.end - self.start

    @property
    def moving(self) -> dict[str, float]:
        """Joint -> displacement over the stage (rad, or m for a prismatic joint)."""
        q0, _, _ = self.motion.evaluate(self.start)
        q1, _, _ = self.motion.evaluate(self.end)
        return {n: float(b - a) for n, a, b in zip(self.motion.joint_names, q0, q1) if b != a}


@dataclass(frozen=True, eq=False)
class MissionPlan:
    name: str
    source: object  # the Scenario (or a description of a generated case)
    path: Path | None  # absolute, resolved path of the source file
    dt: float  # the source's engine time step (s)
    output_rate_hz: float
    tree: MultibodyTree  # at t = 0
    state: TreeState  # at t = 0
    stages: tuple[StagePlan, ...]
    joints: tuple[str, ...]  # every joint of the mission, in column order
    initial_angles: dict  # joint -> absolute angle at t = 0 (rad)
    claims: Claims = field(default_factory=Claims)
    description: dict = field(default_factory=dict)  # the run.json "scenario" block
    checksum: str = ""  # of the source text
    prismatic: frozenset = frozenset()  # joints whose coordinate is a length (m), not an angle
    warnings: tuple = ()  # what the source noted without refusing it (e.g. URDF joint limits left)

    @property
    def engine_dt(self) -> dict[str, float]:
        """Engine name -> the source's time step for that engine (``scenario.engine_dt``; the others
        step at :attr:`dt`)."""
        return dict(getattr(self.source, "engine_dt", None) or {})

    def step_for(self, engine_name: str, dt: float | None = None) -> float:
        """The time step an engine runs this plan at: ``dt`` when given (one step for every engine),
        else the source's for that engine, else the source's ``dt``."""
        if dt:
            return float(dt)
        return float(self.engine_dt.get(engine_name, self.dt))

    @property
    def duration(self) -> float:
        return self.stages[-1].end if self.stages else 0.0

    @property
    def columns(self) -> list[str]:
        """The timeseries schema (timeseries.csv's header)."""
        return (["engine", "stage", "t", "side"] + list(SAMPLE_COLUMNS) + [self.q_column(j) for j in self.joints]
                + [self.qd_column(j) for j in self.joints] + [f"tau_{j}" for j in self.joints])

    def q_column(self, joint: str) -> str:
        """``q_<joint>_deg`` (a revolute joint's angle) or ``q_<joint>_m`` (a prismatic joint)."""
        return f"q_{joint}_m" if joint in self.prismatic else f"q_{joint}_deg"

    def qd_column(self, joint: str) -> str:
        """``qd_<joint>_deg_s`` (a revolute joint's rate) or ``qd_<joint>_m_s`` (a prismatic joint)."""
        return f"qd_{joint}_m_s" if joint in self.prismatic else f"qd_{joint}_deg_s"

    @property
    def max_bodies(self) -> int:
        return max([self.tree.n_bodies] + [s.tree.n_bodies for s in self.stages])


# ---------------------------------------------------------------------------------------------- lattice


def lattice_world_poses(scenario, assembly: Assembly, steps: dict) -> dict:
    """Float world poses (R, centre) of every part for an ideal lattice state."""
    poses = lattice_poses(assembly, steps, scenario.platform.ports)
    out = {PLATFORM: (np.eye(3), np.asarray(scenario.platform.centre, dtype=float))}
    for name, pose in poses.items():
        if name != PLATFORM:
            out[name] = (pose.R.astype(float), pose.cell.astype(float) * scenario.edge)
    return out


def initial_tree(scenario) -> tuple[MultibodyTree, TreeState]:
    """Stage-1 tree at t = 0 and its initial state (scenario's initial base velocity)."""
    steps = {m: angle_to_steps(scenario.initial_angles_deg.get(m, 0.0)) for m in scenario.module_ids}
    parts = lattice_world_poses(scenario, scenario.initial, steps)
    angles = {m: math.radians(scenario.initial_angles_deg.get(m, 0.0)) for m in scenario.module_ids}
    tree, state = build_tree(scenario.initial, parts, scenario.library(), angles, scenario.gravity, label="initial")
    state.base_linear_velocity = np.array(scenario.initial_base_velocity, dtype=float)
    state.base_angular_velocity = np.array(scenario.initial_base_angular_velocity, dtype=float)
    return tree, state


def lattice_stage_tree(scenario, lattice: LatticeStage) -> MultibodyTree:
    """The ideal tree of a stage whose zero is the stage's start configuration on the lattice."""
    parts = lattice_world_poses(scenario, lattice.assembly, lattice.steps_start)
    angles = {m: math.radians(120.0 * s) for m, s in lattice.steps_start.items()}
    tree, _ = build_tree(lattice.assembly, parts, scenario.library(), angles, scenario.gravity,
                         label=f"stage {lattice.index + 1}")
    return tree


def stage_trees(scenario) -> list[MultibodyTree]:
    """The ideal tree of every stage with its zero at the stage start (after its events): what
    ``export`` writes.  Checks feasibility; use :func:`start_trees` with a compiled plan instead."""
    return [lattice_stage_tree(scenario, lat) for lat in check_feasibility(scenario)]


def start_trees(plan: MissionPlan) -> list[MultibodyTree]:
    """Per stage, the tree with its zero at the stage start: the plan's own tree where the stage has
    events (or is the first), else rebuilt from the lattice (for export)."""
    out = []
    for s in plan.stages:
        if s.transition is not None or s.index == 0 or s.lattice is None:
            out.append(s.tree)
        else:
            out.append(lattice_stage_tree(plan.source, s.lattice))
    return out


def stage_motion(stage, tree: MultibodyTree, q0: np.ndarray, start: float) -> JointMotion:
    """A stage's joint profiles (trapezoids, quintic segments, cubic splines: each joint's
    displacement, :meth:`harness.mission.scenario.Stage.profiles`) in ``tree``'s joint order, from
    the tree coordinates ``q0`` at ``start`` (s)."""
    return JointMotion(tuple(tree.joint_names), q0, stage.profiles(start), start, start + stage.duration)


def stage_motion_profiles(scenario, k: int, tree: MultibodyTree, t_start: float) -> JointMotion:
    """Stage k's motion in ``tree``'s joint order, starting at ``t_start`` from the tree's zero."""
    return stage_motion(scenario.stages[k], tree, np.zeros(tree.n_joints), t_start)


def scenario_description(scenario) -> dict:
    return {"path": str(scenario.path), "name": scenario.name, "hash": scenario.raw_hash,
            "assumptions": scenario.assumptions,
            "module_mass_kg": {m: s.mass for m, s in scenario.modules.items()},
            "module_edge_m": scenario.edge,
            "platform_mass_kg": scenario.platform.mass,
            "platform_size_m": list(scenario.platform.size),
            "platform_inertia_kg_m2": scenario.platform.props.inertia.tolist(),
            "stages": [s.name for s in scenario.stages],
            "stage_starts_s": [scenario.stage_start(k) for k in range(len(scenario.stages))],
            "duration_s": scenario.duration}


def compile_scenario(scenario) -> MissionPlan:
    """The plan of a parsed lattice scenario (feasibility checked here, once)."""
    lattice = check_feasibility(scenario)
    tree0, state0 = initial_tree(scenario)
    library = scenario.library()
    initial_angles = {joint_name(m): math.radians(scenario.initial_angles_deg.get(m, 0.0)) for m in scenario.module_ids}
    stages = []
    tree, q_end = tree0, np.zeros(tree0.n_joints)
    for k, (stage, lat) in enumerate(zip(scenario.stages, lattice)):
        start = scenario.stage_start(k)
        transition = None
        if stage.events:
            tree = lattice_stage_tree(scenario, lat)
            q0 = np.zeros(tree.n_joints)
            transition = LatticeEvents(stage.events, lat.assembly, library, scenario.gravity, scenario.edge,
                                       np.asarray(scenario.platform.centre, dtype=float), scenario.platform.ports,
                                       f"stage {k + 1}")
        else:
            q0 = q_end
        motion = stage_motion(stage, tree, q0, start)
        q_end = motion.evaluate(start + stage.duration)[0]
        stages.append(StagePlan(k, stage.name, start, start + stage.duration, stage.events, tree, motion, transition, lat))
    path = Path(scenario.path).resolve() if scenario.path else None
    desc = scenario_description(scenario)
    desc["path"] = str(path)
    return MissionPlan(scenario.name, scenario, path, scenario.dt, scenario.output_rate_hz, tree0, state0, tuple(stages),
                       tuple(joint_name(m) for m in scenario.module_ids), initial_angles, scenario.claims, desc,
                       scenario.raw_hash)


def robot_description(sc: RobotScenario) -> dict:
    tree, info = sc.robot.tree, sc.robot.info
    return {"path": str(Path(sc.path).resolve()), "name": sc.name, "hash": sc.raw_hash, "assumptions": sc.assumptions,
            "source": "robot",
            "robot": {"urdf": sc.robot.given, "urdf_path": str(sc.robot.urdf), "robot_name": info.robot_name,
                      "joints": list(tree.joint_names), "prismatic": [j.name for j in tree.joints if j.kind == "prismatic"],
                      "bodies": list(tree.body_names), "total_mass_kg": tree.total_mass, "platform": sc.robot.platform},
            "stages": [s.name for s in sc.stages],
            "stage_starts_s": [sc.stage_start(k) for k in range(len(sc.stages))], "duration_s": sc.duration,
            "warnings": list(sc.warnings)}


def compile_robot(sc: RobotScenario) -> MissionPlan:
    """The plan of a robot scenario: one tree (the URDF robot, zero = the URDF zero configuration),
    no events; each stage's motion starts where the previous one ended."""
    tree = sc.robot.tree
    names = tuple(tree.joint_names)

    def fail(field_name, message):
        raise ScenarioError(sc.path, field_name, message)

    motions = stage_motions(sc, fail)
    q0 = np.array([sc.initial.positions.get(j, 0.0) for j in names])
    state = TreeState(np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array(sc.initial.base_velocity, dtype=float),
                      np.array(sc.initial.base_angular_velocity, dtype=float), q0.copy(), np.zeros(len(names)))
    if sc.gravity is not None and np.any(sc.gravity):
        tree = replace(tree, gravity=np.asarray(sc.gravity, dtype=float))
    stages = []
    for k, (stage, motion) in enumerate(zip(sc.stages, motions)):
        stages.append(StagePlan(k, stage.name, motion.start, motion.end, (), tree, motion))
    prismatic = frozenset(j.name for j in tree.joints if j.kind == "prismatic")
    return MissionPlan(sc.name, sc, Path(sc.path).resolve(), sc.dt, sc.output_rate_hz, tree, state, tuple(stages), names,
                       dict(zip(names, q0)), sc.claims, robot_description(sc), sc.raw_hash, prismatic, sc.warnings)


def compile_mission(source) -> MissionPlan:
    """The plan of a mission source: a scenario path, a parsed Scenario or RobotScenario, or a plan
    (returned as is)."""
    if isinstance(source, MissionPlan):
        return source
    scenario = source if isinstance(source, (Scenario, RobotScenario)) else parse_scenario(source)
    if isinstance(scenario, RobotScenario):
        return compile_robot(scenario)
    return compile_scenario(scenario)


def load_scenario(path) -> Scenario:
    """A scenario file parsed and checked for lattice feasibility (what the check finds is kept by
    :func:`compile_mission`; prefer it where the plan is used)."""
    return compile_mission(path).source


def single_stage_plan(name: str, tree: MultibodyTree, state: TreeState, motion: JointMotion, end: float,
                      output_rate_hz: float = 100.0, dt: float = 1e-3, claims: Claims | None = None,
                      description: dict | None = None) -> MissionPlan:
    """A one-stage plan without events for a tree built elsewhere (generated assemblies, bench cases)."""
    start = motion.start
    stage = StagePlan(0, "stage 1", start, end, (), tree, motion)
    angles = {j.name: j.offset for j in tree.joints}
    return MissionPlan(name, description or {"name": name}, None, dt, output_rate_hz, tree, state, (stage,),
                       tuple(tree.joint_names), angles, claims or Claims(), description or {"name": name})
