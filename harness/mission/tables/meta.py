"""The ``[scenario]`` table: name, description, gravity, output rate, engine time step (one for every
engine, ``engine_dt`` for some engines by name), assumptions."""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from harness.mission.limits import (
    MAX_GRAVITY_M_S2,
    MAX_LABEL_CHARS,
    MAX_NAME_CHARS,
    NAME_PATTERN,
    OUTPUT_RATE_HZ,
    dt_problem,
)
from harness.errors import ScenarioError, did_you_mean
from harness.mission.toml_reader import TomlReader, show

SCENARIO_FIELDS = ("name", "description", "gravity", "output_rate_hz", "dt", "engine_dt", "assumptions")

DEFAULT_OUTPUT_RATE_HZ = 100.0
DEFAULT_DT_S = 1e-3

_NAME = re.compile(NAME_PATTERN)


@dataclass(frozen=True)
class ScenarioMeta:
    name: str
    description: str
    gravity: np.ndarray  # m/s^2, world frame
    output_rate_hz: float
    dt: float  # s
    assumptions: dict = field(default_factory=dict)  # label -> text
    engine_dt: dict = field(default_factory=dict)  # engine name -> its own time step (s), instead of dt


def name_problem(name: str) -> str | None:
    """Why ``name`` is not a safe scenario name (it becomes a directory name), or None."""
    if not name:
        return "must not be empty"
    if len(name) > MAX_NAME_CHARS:
        return f"longer than {MAX_NAME_CHARS} characters ({len(name)})"
    if ".." in name or not _NAME.fullmatch(name):
        return (f"{show(name)} is not a safe name: it is used as a directory name, so it must start with an ASCII "
                "letter or digit and hold only letters, digits, '_', '.' and '-' (no '..', no path separators)")
    return None


def read_meta(top: TomlReader, default_name: str) -> ScenarioMeta:
    meta = top.sub("scenario", required=True, what="the [scenario] table")
    meta.check_keys(SCENARIO_FIELDS)
    if meta.has("name"):
        name = meta.string("name")
        problem = name_problem(name)
        if problem:
            meta.fail("name", problem)
    else:
        name = default_name
        problem = name_problem(name)
        if problem:
            meta.fail("name", f"missing, and the file name {show(name)} cannot stand in for it: {problem}")
    description = meta.string("description", "")
    gravity = meta.vector("gravity", [0.0, 0.0, 0.0], bound=MAX_GRAVITY_M_S2, unit="m/s^2")
    rate = meta.number("output_rate_hz", DEFAULT_OUTPUT_RATE_HZ, bounds=OUTPUT_RATE_HZ, unit="Hz")
    dt = meta.get("dt", DEFAULT_DT_S)
    problem = dt_problem([], rate, dt)  # against the stage durations once the stages are read
    if problem:
        meta.fail("dt", problem)
    dt = float(dt)
    engine_dt = read_engine_dt(meta, rate)
    notes = meta.sub("assumptions")
    assumptions = {}
    for key, text in notes.table.items():
        if not isinstance(text, str):
            notes.fail(key, f"expected a string (the assumption's text), got {show(text)}")
        if len(key) > MAX_LABEL_CHARS:
            notes.fail(key, f"a label longer than {MAX_LABEL_CHARS} characters")
        assumptions[key] = text
    return ScenarioMeta(name, description, gravity, rate, dt, assumptions, engine_dt)


def read_engine_dt(meta: TomlReader, rate: float) -> dict:
    """``engine_dt = { dart = 1e-4, ... }``: engine name (as in ``--engines``) -> that engine's time step
    (s), each under the limits of ``dt``; an engine not named steps at ``dt``."""
    from adapters.registry import ENGINES

    table = meta.sub("engine_dt")
    out = {}
    for name, value in table.table.items():
        if name not in ENGINES:
            table.fail(name, f"unknown engine {show(name)} (known: {', '.join(ENGINES)}){did_you_mean(name, ENGINES)}")
        problem = dt_problem([], rate, value)
        if problem:
            table.fail(name, problem)
        out[name] = float(value)
    return out


def check_step_sizes(path, meta: ScenarioMeta, durations) -> None:
    """``scenario.dt`` and every ``scenario.engine_dt`` entry against the stage durations (s)."""
    steps = [("scenario.dt", meta.dt)] + [(f"scenario.engine_dt.{k}", v) for k, v in meta.engine_dt.items()]
    for field_name, dt in steps:
        problem = dt_problem(durations, meta.output_rate_hz, dt)
        if problem:
            raise ScenarioError(path, field_name, problem)
