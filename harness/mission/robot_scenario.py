"""Robot scenarios: a URDF robot (``[robot]``, :mod:`harness.mission.tables.robot`) with joint motions
per stage (:mod:`harness.mission.tables.robot_stages`), the second source of a mission plan beside the
lattice scenarios of :mod:`harness.mission.scenario`.  Same ``[scenario]`` and ``[claims]`` tables;
no docking events.

Joint limits of the URDF (position, velocity) are not enforced by any engine: a motion that leaves
them is reported as a warning (``warnings``; printed by ``validate`` and ``run``, kept in run.json),
not refused.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from harness.errors import ScenarioError
from harness.mission.claims import Claims
from harness.mission.limits import MAX_MISSION_SAMPLES, mission_samples
from harness.mission.tables import ROBOT_TOP_FIELDS
from harness.mission.tables.claims import read_claims
from harness.mission.tables.meta import check_step_sizes, read_meta
from harness.mission.tables.robot import RobotSpec, read_robot
from harness.mission.tables.robot_stages import (JointNames, RobotInitial, RobotStage, read_robot_initial,
                                                 read_robot_stages)
from harness.mission.toml_reader import TomlReader
from harness.model.motion import JointMotion

LIMIT_SAMPLES = 200  # samples per stage at which the motion is held against the URDF's joint limits


@dataclass(frozen=True, eq=False)
class RobotScenario:
    path: Path
    name: str
    description: str
    gravity: np.ndarray
    robot: RobotSpec
    initial: RobotInitial
    stages: tuple[RobotStage, ...]
    output_rate_hz: float
    dt: float
    assumptions: dict = field(default_factory=dict)
    raw_hash: str = ""
    claims: Claims = field(default_factory=Claims)
    warnings: tuple[str, ...] = ()
    engine_dt: dict = field(default_factory=dict)  # engine name -> its own time step (s)

    @property
    def total_mass(self) -> float:
        return self.robot.tree.total_mass

    def stage_start(self, k: int) -> float:
        return float(sum(s.duration for s in self.stages[:k]))

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.stages))


def stage_motions(scenario: RobotScenario, fail) -> list[JointMotion]:
    """Each stage's motion in the tree's joint order; the absolute path motions must start where their
    joint is at the stage start (``fail(field, message)`` otherwise)."""
    tree = scenario.robot.tree
    names = tuple(tree.joint_names)
    q = np.array([scenario.initial.positions.get(j, 0.0) for j in names])
    out = []
    for k, stage in enumerate(scenario.stages):
        start = scenario.stage_start(k)
        for j, pm in stage.paths.items():
            now = q[names.index(j)]
            if abs(pm.first - now) > 1e-6:
                unit = "m" if j in {x.name for x in tree.joints if x.kind == "prismatic"} else "deg"
                shown = (lambda v: f"{v:.9g} m") if unit == "m" else (lambda v: f"{math.degrees(v):.9g} deg")
                fail(pm.start_field, f"joint {j} starts at {shown(pm.first)}, but it is at {shown(now)} at the stage "
                                     "start (positions are absolute joint coordinates)")
        motion = JointMotion(names, q.copy(), stage.profiles(start), start, start + stage.duration)
        out.append(motion)
        q = motion.evaluate(start + stage.duration)[0]
    return out


def limit_warnings(scenario: RobotScenario, motions: list[JointMotion]) -> tuple[str, ...]:
    """Where the motion leaves a joint's URDF position or velocity limit (one line per joint and stage)."""
    tree, info = scenario.robot.tree, scenario.robot.info
    out = []
    for k, (stage, motion) in enumerate(zip(scenario.stages, motions)):
        ts = np.linspace(motion.start, motion.end, LIMIT_SAMPLES + 1)
        qs = np.array([motion.evaluate(t)[0] for t in ts])
        qds = np.array([motion.evaluate(t)[1] for t in ts])
        for i, j in enumerate(tree.joints):
            lim = info.limits.get(j.name)
            if lim is None or info.joint_types.get(j.name) == "continuous":
                continue
            lo, hi = lim.lower, lim.upper
            if lo is not None and hi is not None and hi > lo and (qs[:, i].min() < lo - 1e-12 or qs[:, i].max() > hi + 1e-12):
                out.append(f"stages[{k}]: joint {j.name} moves over {qs[:, i].min():.6g} .. {qs[:, i].max():.6g} "
                           f"beyond its URDF limits {lo:.6g} .. {hi:.6g}")
            if lim.velocity is not None and lim.velocity > 0 and np.abs(qds[:, i]).max() > lim.velocity * (1 + 1e-9):
                out.append(f"stages[{k}]: joint {j.name} reaches {np.abs(qds[:, i]).max():.6g}/s, beyond its URDF "
                           f"velocity limit {lim.velocity:.6g}/s")
    return tuple(out)


def parse_robot_scenario(top: TomlReader, raw_bytes: bytes, path: Path) -> RobotScenario:
    top.check_keys(ROBOT_TOP_FIELDS)
    meta = read_meta(top, path.stem)
    robot = read_robot(top, path.parent)
    joints = JointNames(robot.tree)
    initial = read_robot_initial(top, joints)
    stages = read_robot_stages(top, joints, path.parent)
    claims = read_claims(top)
    durations = [s.duration for s in stages]
    check_step_sizes(path, meta, durations)
    n = mission_samples(durations, meta.output_rate_hz)
    if n > MAX_MISSION_SAMPLES:
        raise ScenarioError(path, "scenario.output_rate_hz", f"{sum(durations):g} s of mission at "
                            f"{meta.output_rate_hz:g} Hz is {n:.3g} output samples; at most {MAX_MISSION_SAMPLES:.3g}")
    h = hashlib.sha256(raw_bytes)
    h.update(hashlib.sha256(robot.urdf.read_bytes()).digest())
    for f in sorted({pm.source for s in stages for pm in s.paths.values() if pm.source is not None}):
        h.update(hashlib.sha256(Path(f).read_bytes()).digest())
    sc = RobotScenario(path, meta.name, meta.description, meta.gravity, robot, initial, stages, meta.output_rate_hz,
                       meta.dt, dict(meta.assumptions), h.hexdigest()[:16], claims)

    def fail(field_name, message):
        raise ScenarioError(path, field_name, message)

    motions = stage_motions(sc, fail)
    warnings = robot.warnings + limit_warnings(sc, motions)
    return replace(sc, warnings=warnings, engine_dt=dict(meta.engine_dt))
