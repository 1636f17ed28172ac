"""The ``[[stages]]`` array: per stage its name, duration, events (:mod:`.events`) and joint
motions (:mod:`.motions`: trapezoids ``motion``, quintic tables ``polynomial``, a CSV ``trajectory``)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from harness.mission.limits import MAX_LABEL_CHARS, MAX_STAGES, MIN_ACCEL_TIME_S, STAGE_DURATION_S
from harness.mission.tables.events import Event, read_events
from harness.mission.tables.motions import read_motions
from harness.mission.toml_reader import TomlReader
from harness.model.conventions import joint_name
from harness.model.motion import Trapezoid

STAGE_FIELDS = ("name", "duration", "accel_time", "events", "motion", "polynomial", "trajectory")


@dataclass(frozen=True)
class Stage:
    name: str
    duration: float  # s
    accel_time: float | None  # s, of the trapezoids (None: the stage has none)
    events: tuple[Event, ...]
    motion_deg: dict  # module -> trapezoid: relative joint rotation (deg)
    paths: dict = field(default_factory=dict)  # module -> PathMotion (absolute positions)
    where: str = ""  # the stage's dotted name in the file, e.g. stages[0]

    @property
    def moved(self) -> tuple[int, ...]:
        """Modules whose joint the stage moves (any motion form), in increasing order."""
        return tuple(sorted(set(self.motion_deg) | set(self.paths)))

    def motion_field(self, m: int) -> str:
        """Where module m's motion is given: stages[0].motion.m3, stages[0].polynomial.m3, ..."""
        if m in self.paths:
            return self.paths[m].field
        return f"{self.where}.motion.{joint_name(m)}"

    def form(self, m: int) -> str:
        """"trapezoid", "polynomial" or "trajectory"."""
        return self.paths[m].form if m in self.paths else "trapezoid"

    def profiles(self, start: float) -> dict:
        """Joint name -> displacement profile of the stage starting at ``start`` (s, absolute)."""
        out = {joint_name(m): Trapezoid(start, self.duration, self.accel_time, math.radians(deg))
               for m, deg in self.motion_deg.items()}
        out.update({joint_name(m): pm.profile(start) for m, pm in self.paths.items()})
        return out


def read_stage(sr: TomlReader, index: int, module_ids, platform_ports, base_dir: Path) -> Stage:
    sr.check_keys(STAGE_FIELDS)
    name = sr.label("name", f"stage {index + 1}", max_chars=MAX_LABEL_CHARS)
    duration = sr.number("duration", required=True, positive=True, bounds=STAGE_DURATION_S, unit="s")
    events = read_events(sr, module_ids, platform_ports)
    trapezoids, paths = read_motions(sr, duration, module_ids, base_dir)
    accel = read_accel_time(sr, duration, trapezoids)
    return Stage(name, duration, accel, events, trapezoids, paths, sr.prefix)


def read_stages(top: TomlReader, module_ids, platform_ports, base_dir: Path) -> tuple[Stage, ...]:
    readers = top.table_list("stages", required=True, nonempty=True, max_items=MAX_STAGES, what="[[stages]]")
    return tuple(read_stage(sr, k, module_ids, platform_ports, base_dir) for k, sr in enumerate(readers))


def read_accel_time(sr, duration: float, trapezoids) -> float | None:
    """A stage's ``accel_time`` (s): required when the stage has trapezoids, at least
    MIN_ACCEL_TIME_S and at most half the stage."""
    if trapezoids and not sr.has("accel_time"):
        sr.fail("accel_time", "missing required field (the acceleration time of the motion's trapezoids, s)")
    if not sr.has("accel_time"):
        return None
    accel = sr.number("accel_time", positive=True, unit="s")
    if accel < MIN_ACCEL_TIME_S:
        sr.fail("accel_time", f"must be at least {MIN_ACCEL_TIME_S:g} s, got {accel:g}")
    if accel > duration / 2:
        sr.fail("accel_time", f"{accel:g} s is longer than half the motion ({duration:g} s)")
    return accel
