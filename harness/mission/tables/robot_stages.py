"""The ``[initial]`` and ``[[stages]]`` tables of a robot scenario, where joints are named by their URDF
names.

Joint coordinates: revolute joints in degrees where a key ends ``_deg`` and in rad otherwise;
prismatic joints in m.  Per stage and joint one motion form:

* ``motion = { shoulder_pan_joint = 30 }``: a trapezoid turning a revolute joint by 30 deg
  *relative* to where it is (the stage's ``accel_time`` of uniform acceleration and deceleration);
  ``motion_m = { finger_joint1 = 0.02 }``: the same for a prismatic joint, in m;
* ``[stages.polynomial.<joint>]``: quintic segments through *absolute* coordinates at knots
  (``knots_s``, ``positions_deg`` or ``positions``, optional velocities and accelerations);
* ``trajectory = "file.csv"``: a CSV table (relative to the scenario file) with ``t`` and one column
  per moved joint (``<joint>`` in rad or m, ``<joint>_deg``) of absolute coordinates, interpolated by a
  clamped cubic spline.

Absolute positions must start where the joint is at the stage start (``[initial]`` positions, then
the previous stages' motions).  Joints not listed hold their position.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.errors import did_you_mean
from harness.mission.limits import (
    MAX_ANGULAR_VELOCITY_RAD_S,
    MAX_JOINT_EXCURSION_DEG,
    MAX_LABEL_CHARS,
    MAX_STAGES,
    MAX_VELOCITY_M_S,
    STAGE_DURATION_S,
)
from harness.mission.tables.motions import merge_motion_forms, read_polynomials, read_trajectory
from harness.mission.tables.stages import read_accel_time
from harness.mission.toml_reader import TomlReader
from harness.model.motion import Trapezoid

ROBOT_INITIAL_FIELDS = ("positions", "positions_deg", "base_velocity", "base_angular_velocity")
ROBOT_STAGE_FIELDS = ("name", "duration", "accel_time", "motion", "motion_m", "polynomial", "trajectory")
MAX_SLIDE_M = 1e3  # largest prismatic displacement within a stage


@dataclass(frozen=True)
class RobotInitial:
    positions: dict  # joint -> absolute coordinate at t = 0 (rad or m)
    base_velocity: np.ndarray  # m/s, world frame
    base_angular_velocity: np.ndarray  # rad/s, world frame


@dataclass(frozen=True)
class RobotStage:
    name: str
    duration: float  # s
    accel_time: float | None  # s, of the trapezoids (None: the stage has none)
    trapezoids: dict  # joint -> relative displacement (rad or m)
    paths: dict = field(default_factory=dict)  # joint -> PathMotion (absolute coordinates)
    where: str = ""
    events: tuple = ()  # a robot stage has no topology events

    @property
    def moved(self) -> tuple[str, ...]:
        return tuple(sorted(set(self.trapezoids) | set(self.paths)))

    def profiles(self, start: float) -> dict:
        """Joint name -> displacement profile of the stage starting at ``start`` (s, absolute)."""
        out = {j: Trapezoid(start, self.duration, self.accel_time, d) for j, d in self.trapezoids.items()}
        out.update({j: pm.profile(start) for j, pm in self.paths.items()})
        return out


class JointNames:
    """The robot's moving joints: resolves a key of a scenario table to a joint name, or fails with
    the known names and a "did you mean"."""

    def __init__(self, tree):
        self.names = tuple(tree.joint_names)
        self.prismatic = frozenset(j.name for j in tree.joints if j.kind == "prismatic")

    def resolve(self, r: TomlReader, key: str, kind: str | None = None) -> str:
        if key not in self.names:
            shown = ", ".join(self.names[:12]) + (", ..." if len(self.names) > 12 else "")
            r.fail(key, f"unknown joint (the robot's moving joints: {shown}){did_you_mean(key, self.names)}")
        if kind == "revolute" and key in self.prismatic:
            r.fail(key, "a prismatic joint: give its displacement in m (motion_m, positions)")
        if kind == "prismatic" and key not in self.prismatic:
            r.fail(key, "a revolute joint: give its rotation in deg (motion) or rad (positions)")
        return key


def read_robot_initial(top: TomlReader, joints: JointNames) -> RobotInitial:
    ini = top.sub("initial")
    ini.check_keys(ROBOT_INITIAL_FIELDS)
    positions = {}
    for key, scale, kind in (("positions", 1.0, None), ("positions_deg", math.pi / 180.0, "revolute")):
        t = ini.sub(key)
        for name, val in t.table.items():
            j = joints.resolve(t, name, kind)
            if j in positions:
                t.fail(name, "given in both positions and positions_deg")
            bound = MAX_SLIDE_M if j in joints.prismatic else (MAX_JOINT_EXCURSION_DEG if scale != 1.0
                                                                else math.radians(MAX_JOINT_EXCURSION_DEG))
            positions[j] = t.as_number(name, val, bounds=(-bound, bound)) * scale
    v0 = ini.vector("base_velocity", [0.0, 0.0, 0.0], bound=MAX_VELOCITY_M_S, unit="m/s")
    w0 = ini.vector("base_angular_velocity", [0.0, 0.0, 0.0], bound=MAX_ANGULAR_VELOCITY_RAD_S, unit="rad/s")
    return RobotInitial(positions, v0, w0)


def _trapezoids(sr: TomlReader, joints: JointNames) -> tuple[dict, dict]:
    out, fields = {}, {}
    for key, kind, scale, bound, unit in (("motion", "revolute", math.pi / 180.0, MAX_JOINT_EXCURSION_DEG, "deg"),
                                          ("motion_m", "prismatic", 1.0, MAX_SLIDE_M, "m")):
        t = sr.sub(key)
        for name, val in t.table.items():
            j = joints.resolve(t, name, kind)
            out[j] = t.as_number(name, val, bounds=(-bound, bound), unit=unit) * scale
            fields[j] = t.name(name)
    return out, fields


def read_robot_stage(sr: TomlReader, index: int, joints: JointNames, base_dir: Path) -> RobotStage:
    sr.check_keys(ROBOT_STAGE_FIELDS)
    name = sr.label("name", f"stage {index + 1}", max_chars=MAX_LABEL_CHARS)
    duration = sr.number("duration", required=True, positive=True, bounds=STAGE_DURATION_S, unit="s")
    trapezoids, fields = _trapezoids(sr, joints)
    polynomials = read_polynomials(sr, duration, lambda r, key: joints.resolve(r, key), joints.prismatic)
    trajectory = read_trajectory(sr, duration, {j: j for j in joints.names}, base_dir, joints.prismatic)
    paths = merge_motion_forms(sr, fields, polynomials, trajectory)
    accel = read_accel_time(sr, duration, trapezoids)
    return RobotStage(name, duration, accel, trapezoids, paths, sr.prefix)


def read_robot_stages(top: TomlReader, joints: JointNames, base_dir: Path) -> tuple[RobotStage, ...]:
    readers = top.table_list("stages", required=True, nonempty=True, max_items=MAX_STAGES, what="[[stages]]")
    return tuple(read_robot_stage(sr, k, joints, base_dir) for k, sr in enumerate(readers))
