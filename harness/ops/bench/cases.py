"""The bench's cases, each one a :class:`~harness.mission.plan.MissionPlan` that every engine runs.

* generated serial chains and branched trees of N modules (:mod:`harness.mission.generate`), every
  joint turning 120 deg in 1 s, cut at the horizon (:func:`generated_case`);
* URDF robots of example-robot-data on a platform, every joint moving 30 deg (a prismatic joint
  2 cm) in 1 s, cut at the horizon (:func:`robot_case`); ``n_modules`` is their moving joint count;
* the paper mission's stage-1 tree and joint angles done in a shorter time (:func:`paper_stage_case`:
  the accuracy sweep);
* the paper mission itself, as written or with every stage shortened (:func:`mission_case`).

Trapezoids are the harness's :class:`~harness.model.motion.Trapezoid` (uniform acceleration and
deceleration).  A case's motion ends with its horizon, so no engine (the reference integrates whole
smooth pieces) works past it.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import numpy as np

from harness.mission.plan import MissionPlan, compile_mission, single_stage_plan
from harness.model.motion import JointMotion, Trapezoid
from harness.model.tree import TreeState

GENERATED_MOTION_DEG = 120.0
GENERATED_ACCEL_S = 0.2
ROBOT_REVOLUTE_DEG = 30.0
ROBOT_PRISMATIC_M = 0.02
ROBOT_DURATION_S = 1.0
ROBOT_ACCEL_S = 0.2


@dataclass(frozen=True)
class BenchCase:
    """A measured case: its plan, and what the bench rows say about it."""

    name: str
    kind: str  # chain | tree | robots | paper
    n_modules: int  # modules (generated, paper); moving joints (robots)
    plan: MissionPlan

    @property
    def start(self) -> float:
        return self.plan.stages[0].start

    @property
    def sim_s(self) -> float:
        return self.plan.duration - self.start

    @property
    def n_bodies(self) -> int:
        return self.plan.max_bodies


def generated_case(kind: str, n: int, horizon: float, duration: float = 1.0, accel_time: float = GENERATED_ACCEL_S,
                   output_rate_hz: float = 100.0, dt: float = 1e-3) -> BenchCase:
    """A generated ``kind`` of ``n`` modules, every joint turning 120 deg in ``duration``, cut at
    ``horizon`` seconds."""
    from harness.mission.generate import generate

    g = generate(kind, n, motion_deg=GENERATED_MOTION_DEG, duration=duration, accel_time=accel_time)
    end = g.motion.start + min(horizon, duration)
    plan = single_stage_plan(g.name, g.tree, g.state, replace(g.motion, end=end), end, output_rate_hz, dt,
                             description={"name": g.name, "kind": kind, "n_modules": n})
    return BenchCase(g.name, kind, n, plan)


def paper_stage_case(mission: MissionPlan, duration: float, accel_time: float, output_rate_hz: float = 25.0,
                     dt: float = 1e-3) -> BenchCase:
    """The mission's stage-1 tree and joint displacements, done in ``duration`` seconds."""
    stage = mission.stages[0]
    if stage.transition is not None:
        raise ValueError(f"{mission.name}: stage 1 has events; the accuracy case needs the initial tree")
    tree = stage.tree
    moving = stage.moving
    profiles = {j: Trapezoid(0.0, duration, accel_time, d) for j, d in moving.items()}
    motion = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), profiles, 0.0, duration)
    name = f"paper_stage1_{duration:g}s"
    plan = single_stage_plan(name, tree, mission.state, motion, duration, output_rate_hz, dt,
                             description={"name": name, "mission": mission.name})
    return BenchCase(name, "paper", len(mission.joints), plan)


def mission_case(scenario_path, stage_duration: float | None = None,
                 stage_accel: float | None = None) -> tuple[BenchCase, float]:
    """The mission of ``scenario_path`` (every stage lasting ``stage_duration`` s with
    ``stage_accel`` s ramps when given), compiled once; (case, compile seconds)."""
    from harness.mission.variants import with_stage_timing

    path = Path(scenario_path)
    t = time.perf_counter()
    if stage_duration is None:
        plan = compile_mission(path)
    else:
        plan = compile_mission(with_stage_timing(path, stage_duration, stage_accel))
    compile_s = time.perf_counter() - t
    name = plan.name if stage_duration is None else f"{plan.name}_{stage_duration:g}s_stages"
    return BenchCase(name, "paper", len(plan.joints), plan), compile_s


# ---------------------------------------------------------------------------------------------- robots


@dataclass(frozen=True)
class RobotSpec:
    """A URDF robot of example-robot-data mounted on the top face of a uniform cubic platform."""

    urdf: str  # path under example-robot-data's robots directory
    platform_mass: float  # kg
    platform_edge: float  # m


ROBOTS = {
    "ur5": RobotSpec("ur_description/urdf/ur5_robot.urdf", 800.0, 1.2),
    "panda": RobotSpec("panda_description/urdf/panda.urdf", 800.0, 1.2),  # two prismatic finger joints
    "z1": RobotSpec("z1_description/urdf/z1.urdf", 50.0, 0.5),
}


def robots_dir() -> Path | None:
    """example-robot-data's ``robots`` directory, or None when the package is not installed."""
    try:
        d = Path(distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data/robots"))
    except PackageNotFoundError:
        return None
    return d if d.is_dir() else None


def robot_case(name: str, horizon: float, output_rate_hz: float = 100.0, dt: float = 1e-3) -> BenchCase:
    """Robot ``name`` of :data:`ROBOTS` on its platform, every joint moving by a trapezoid
    (:data:`ROBOT_REVOLUTE_DEG`, or :data:`ROBOT_PRISMATIC_M` for a prismatic joint, in
    :data:`ROBOT_DURATION_S`), cut at ``horizon`` seconds.  FileNotFoundError without the URDF."""
    from harness.mission.urdf_robot import load_urdf_robot

    spec = ROBOTS[name]
    root = robots_dir()
    path = root / spec.urdf if root is not None else None
    if path is None or not path.is_file():
        raise FileNotFoundError(f"robot {name}: {spec.urdf} not found (pip install example-robot-data)")
    edge = spec.platform_edge
    platform = {"mass": spec.platform_mass, "size": [edge, edge, edge], "mount": [0.0, 0.0, edge / 2]}
    tree, _ = load_urdf_robot(path, [root.parents[1]], platform)
    profiles = {j.name: Trapezoid(0.0, ROBOT_DURATION_S, ROBOT_ACCEL_S,
                                  ROBOT_PRISMATIC_M if j.kind == "prismatic" else math.radians(ROBOT_REVOLUTE_DEG))
                for j in tree.joints}
    end = min(horizon, ROBOT_DURATION_S)
    motion = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), profiles, 0.0, end)
    case_name = f"{name}_{spec.platform_mass:g}kg"
    plan = single_stage_plan(case_name, tree, TreeState.at_rest(tree.n_joints), motion, end, output_rate_hz, dt,
                             description={"name": case_name, "urdf": str(path), "platform": platform})
    return BenchCase(case_name, "robots", tree.n_joints, plan)
