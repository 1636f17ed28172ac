"""TOML scenario files -> typed, validated :class:`Scenario` objects.

The format is documented in docs/scenario-format.md.  Each table has its reader in
:mod:`harness.mission.tables` (typed access through :class:`harness.mission.toml_reader.TomlReader`);
the bounds are in :mod:`harness.mission.limits`.  Every problem is reported as a
:class:`ScenarioError` naming the file and the field, e.g.
``error: scenarios/x.toml: stages[1].motion.m12: unknown module 12 (modules are 1..10)``; lattice
feasibility is checked when the scenario is compiled (:func:`harness.mission.plan.compile_mission`).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.errors import ScenarioError
from harness.resources import NOT_FOUND, scenario_path
from harness.mission.claims import Claims
from harness.mission.robot_scenario import parse_robot_scenario
from harness.mission.limits import (
    MAX_MISSION_SAMPLES,
    MAX_MODULE_STAGES,
    MAX_SCENARIO_BYTES,
    mission_samples,
)
from harness.mission.tables import TOP_FIELDS
from harness.mission.tables.claims import read_claims
from harness.mission.tables.events import Event
from harness.mission.tables.initial import read_initial
from harness.mission.tables.meta import check_step_sizes, read_meta
from harness.mission.tables.modules import read_modules
from harness.mission.tables.motions import PathMotion
from harness.mission.tables.platform import PlatformSpec, read_platform
from harness.mission.tables.stages import Stage, read_stages
from harness.mission.toml_reader import TomlReader, load_toml
from harness.model.topology import PLATFORM, Assembly, PartLibrary, half_name

__all__ = ["Event", "PathMotion", "PlatformSpec", "Scenario", "ScenarioError", "Stage", "parse_scenario",
           "parse_scenario_bytes"]


@dataclass(frozen=True)
class Scenario:
    path: Path
    name: str
    description: str
    gravity: np.ndarray
    edge: float
    modules: dict  # id -> ModuleSpec
    platform: PlatformSpec
    initial: Assembly
    initial_angles_deg: dict
    initial_base_velocity: np.ndarray
    initial_base_angular_velocity: np.ndarray
    stages: tuple[Stage, ...]
    output_rate_hz: float
    dt: float
    assumptions: dict = field(default_factory=dict)
    raw_hash: str = ""
    claims: Claims = field(default_factory=Claims)
    engine_dt: dict = field(default_factory=dict)  # engine name -> its own time step (s)

    @property
    def module_ids(self) -> tuple[int, ...]:
        return tuple(sorted(self.modules))

    def library(self) -> PartLibrary:
        props = {PLATFORM: self.platform.props}
        for m, spec in self.modules.items():
            props[half_name(m, "active")] = spec.active
            props[half_name(m, "passive")] = spec.passive
        return PartLibrary(props)

    @property
    def total_mass(self) -> float:
        return self.platform.mass + sum(s.mass for s in self.modules.values())

    def stage_start(self, k: int) -> float:
        return float(sum(s.duration for s in self.stages[:k]))

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.stages))


def parse_scenario(path) -> Scenario:
    """A scenario file parsed and validated (feasibility is checked when it is compiled); a path
    that does not exist may name a shipped scenario (:func:`harness.resources.scenario_path`)."""
    path = scenario_path(path)
    try:
        if path.exists() and not path.is_file():
            raise ScenarioError(path, "file", "cannot read: not a regular file")
        size = path.stat().st_size
        if size > MAX_SCENARIO_BYTES:
            raise ScenarioError(path, "file", f"{size} bytes is larger than the {MAX_SCENARIO_BYTES} bytes a "
                                              "scenario file may have")
        raw_bytes = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(path, "file", NOT_FOUND if isinstance(exc, FileNotFoundError)
                            else f"cannot read: {exc.strerror}") from None
    return parse_scenario_bytes(raw_bytes, path)


def _stage_breakpoints(stage: Stage) -> int:
    """Profile breakpoints strictly inside a stage (each adds two output rows)."""
    pts = set()
    if stage.motion_deg:
        pts.update((stage.accel_time, stage.duration - stage.accel_time))
    for pm in stage.paths.values():
        pts.update(float(t) for t in pm.relative.breakpoints)
    return sum(1 for t in pts if 0.0 < t < stage.duration)


def _digest(raw_bytes: bytes, stages) -> str:
    """Hash of the scenario text and of the trajectory files it reads (16 hex digits)."""
    h = hashlib.sha256(raw_bytes)
    files = sorted({pm.source for s in stages for pm in s.paths.values() if pm.source is not None})
    for f in files:
        h.update(hashlib.sha256(Path(f).read_bytes()).digest())
    return h.hexdigest()[:16]


def _check_mission_size(path, meta, modules, stages):
    if len(modules) * len(stages) > MAX_MODULE_STAGES:
        raise ScenarioError(path, "stages", f"{len(stages)} stages of {len(modules)} modules; at most "
                                            f"{MAX_MODULE_STAGES} modules x stages are allowed")
    durations = [s.duration for s in stages]
    check_step_sizes(path, meta, durations)
    n = mission_samples(durations, meta.output_rate_hz, sum(_stage_breakpoints(s) for s in stages))
    if n > MAX_MISSION_SAMPLES:
        raise ScenarioError(path, "scenario.output_rate_hz",
                            f"{sum(durations):g} s of mission at {meta.output_rate_hz:g} Hz is {n:.3g} output samples; "
                            f"at most {MAX_MISSION_SAMPLES:.3g} are allowed (a lower rate or a shorter mission)")


def parse_scenario_bytes(raw_bytes: bytes, path):
    """A scenario from its TOML text; ``path`` names it in errors and anchors its relative files (a
    rewritten variant of a file keeps the original's path).  A file with a ``[robot]`` table is a
    robot scenario (:class:`harness.mission.robot_scenario.RobotScenario`), else a lattice
    :class:`Scenario`."""
    path = Path(path)
    top = TomlReader(path, load_toml(raw_bytes, path))
    if "robot" in top.table:
        return parse_robot_scenario(top, raw_bytes, path)
    top.check_keys(TOP_FIELDS)
    meta = read_meta(top, path.stem)
    default_spec, modules = read_modules(top)
    module_ids = frozenset(modules)
    platform = read_platform(top, default_spec.edge)
    initial = read_initial(top, module_ids, platform.ports)
    stages = read_stages(top, module_ids, platform.ports, path.parent)
    claims = read_claims(top)
    _check_mission_size(path, meta, modules, stages)
    return Scenario(
        path=path,
        name=meta.name,
        description=meta.description,
        gravity=meta.gravity,
        edge=default_spec.edge,
        modules=modules,
        platform=platform,
        initial=initial.assembly,
        initial_angles_deg=initial.angles_deg,
        initial_base_velocity=initial.base_velocity,
        initial_base_angular_velocity=initial.base_angular_velocity,
        stages=stages,
        output_rate_hz=meta.output_rate_hz,
        dt=meta.dt,
        assumptions=dict(meta.assumptions),
        raw_hash=_digest(raw_bytes, stages),
        claims=claims,
        engine_dt=dict(meta.engine_dt),
    )
