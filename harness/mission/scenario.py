"""TOML scenario files -> typed, validated :class:`Scenario` objects.

Every problem is reported as a :class:`ScenarioError` naming the file and the field, e.g.
``error: scenarios/x.toml: stages[1].motion.m12: unknown module 12``.
"""
from __future__ import annotations

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness.errors import ScenarioError
from harness.mission.claims import DEFAULT_MOMENTUM_DRIFT_REL, Claims, ColumnBound
from harness.model.conventions import joint_name
from harness.model.module import MassProperties, ModuleSpec, box_properties, make_module_spec
from harness.model.topology import PLATFORM, Assembly, Dock, PartLibrary, Port, half_name, parse_port


@dataclass(frozen=True)
class Event:
    action: str  # dock | undock | stow | release
    a: Port | None = None
    b: Port | None = None
    module: int | None = None

    def __str__(self) -> str:
        if self.action in ("dock", "undock"):
            return f"{self.action} {self.a} <-> {self.b}"
        return f"{self.action} m{self.module}"


@dataclass(frozen=True)
class Stage:
    name: str
    duration: float
    accel_time: float
    events: tuple[Event, ...]
    motion_deg: dict  # module id -> relative joint rotation (deg)


@dataclass(frozen=True)
class PlatformSpec:
    mass: float
    size: tuple[float, float, float]
    centre: np.ndarray
    props: MassProperties
    ports: dict  # name -> (face label, integer cell)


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


# ----------------------------------------------------------------------------------------------


class _Reader:
    """Typed access to a TOML table that reports the file and dotted field on every error."""

    def __init__(self, file, table: dict, prefix: str = ""):
        self.file = file
        self.table = table
        self.prefix = prefix
        self.used: set[str] = set()

    def name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def fail(self, key: str, message: str):
        raise ScenarioError(self.file, self.name(key), message)

    def has(self, key: str) -> bool:
        return key in self.table

    def get(self, key: str, default=None, required: bool = False):
        self.used.add(key)
        if key not in self.table:
            if required:
                self.fail(key, "missing required field")
            return default
        return self.table[key]

    def number(self, key: str, default=None, required=False, positive=False, nonnegative=False) -> float:
        v = self.get(key, default, required)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(key, f"expected a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            self.fail(key, f"must be finite, got {v}")
        if positive and not v > 0:
            self.fail(key, f"must be positive, got {v:g}")
        if nonnegative and v < 0:
            self.fail(key, f"must not be negative, got {v:g}")
        return v

    def vector(self, key: str, default=None, required=False, length=3) -> np.ndarray:
        v = self.get(key, default, required)
        if v is None:
            return None
        if not isinstance(v, (list, tuple)) or len(v) != length:
            self.fail(key, f"expected a list of {length} numbers, got {v!r}")
        out = []
        for x in v:
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
                self.fail(key, f"expected finite numbers, got {v!r}")
            out.append(float(x))
        return np.array(out)

    def matrix(self, key: str) -> np.ndarray:
        v = self.get(key)
        if v is None:
            return None
        try:
            M = np.array(v, dtype=float)
        except (TypeError, ValueError):
            self.fail(key, "expected a 3x3 matrix of numbers")
        if M.shape != (3, 3) or not np.all(np.isfinite(M)):
            self.fail(key, "expected a finite 3x3 matrix")
        if not np.allclose(M, M.T, atol=1e-12 * max(1.0, np.abs(M).max())):
            self.fail(key, "inertia must be symmetric")
        if np.linalg.eigvalsh(0.5 * (M + M.T)).min() <= 0:
            self.fail(key, "inertia must be positive definite")
        return M

    def sub(self, key: str, required: bool = False) -> "_Reader":
        v = self.get(key, {} if not required else None, required)
        if not isinstance(v, dict):
            self.fail(key, "expected a table")
        return _Reader(self.file, v, self.name(key))

    def finish(self):
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            self.fail(unknown[0], "unknown field")


def _props_override(r: _Reader, key: str) -> dict | None:
    if not r.has(key):
        return None
    s = r.sub(key)
    out = {}
    if s.has("mass"):
        out["mass"] = s.number("mass", positive=True)
    if s.has("com"):
        out["com"] = s.vector("com")
    if s.has("inertia"):
        out["inertia"] = s.matrix("inertia")
    s.finish()
    return out


def _module_spec(r: _Reader, defaults: dict) -> ModuleSpec:
    edge = r.number("edge", defaults.get("edge"), required="edge" not in defaults, positive=True)
    radius = r.number("sphere_radius", defaults.get("sphere_radius"), required="sphere_radius" not in defaults, positive=True)
    mass = r.number("mass", defaults.get("mass"), required="mass" not in defaults, positive=True)
    if not edge / 2 < radius < edge * math.sqrt(3) / 2 + 1e-15:
        r.fail("sphere_radius", f"must lie between edge/2 and edge*sqrt(3)/2 so that the sphere truncates the cube, got {radius:g}")
    act = _props_override(r, "active") or defaults.get("active")
    pas = _props_override(r, "passive") or defaults.get("passive")
    return make_module_spec(edge, radius, mass, act, pas)


def _claims(top: _Reader) -> Claims:
    """The ``[claims]`` table (see :mod:`harness.mission.claims`); the default claims without one."""
    if not top.has("claims"):
        top.get("claims")
        return Claims()
    c = top.sub("claims")
    source = c.get("source", "scenario")
    if not isinstance(source, str):
        c.fail("source", "expected a string")
    att = c.number("max_base_attitude_deg", nonnegative=True)
    rate = c.number("final_base_rate_deg_s", nonnegative=True)
    drift = c.number("momentum_drift_rel", DEFAULT_MOMENTUM_DRIFT_REL, positive=True)
    bounds = []
    cols = c.sub("columns")
    for name in list(cols.table):
        value = cols.table[name]
        if isinstance(value, dict):
            b = cols.sub(name)
            lo, hi = b.number("min"), b.number("max")
            b.finish()
            if lo is None and hi is None:
                cols.fail(name, "expected max and/or min")
            if lo is not None and hi is not None and lo > hi:
                cols.fail(name, f"min {lo:g} is above max {hi:g}")
        else:
            lo, hi = None, cols.number(name)
        bounds.append(ColumnBound(name, lo, hi))
    cols.finish()
    c.finish()
    return Claims(att, rate, drift, tuple(bounds), source)


def parse_scenario(path) -> Scenario:
    """A scenario file parsed and validated (feasibility is checked when it is compiled)."""
    path = Path(path)
    try:
        raw_bytes = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(path, "file", f"cannot read: {exc.strerror}") from None
    return parse_scenario_bytes(raw_bytes, path)


def parse_scenario_bytes(raw_bytes: bytes, path) -> Scenario:
    """A scenario from its TOML text; ``path`` names it in errors and anchors its relative files (a
    rewritten variant of a file keeps the original's path)."""
    path = Path(path)
    try:
        data = tomllib.loads(raw_bytes.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(path, "toml", f"malformed TOML: {exc}") from None
    top = _Reader(path, data)
    meta = top.sub("scenario", required=True)
    name = meta.get("name", path.stem)
    if not isinstance(name, str):
        meta.fail("name", "expected a string")
    description = meta.get("description", "")
    gravity = meta.vector("gravity", [0.0, 0.0, 0.0])
    rate = meta.number("output_rate_hz", 100.0, positive=True)
    dt = meta.number("dt", 1e-3, positive=True)
    assumptions = meta.get("assumptions", {})
    if not isinstance(assumptions, dict):
        meta.fail("assumptions", "expected a table")
    meta.finish()

    mod = top.sub("module", required=True)
    default_spec = _module_spec(mod, {})
    mod.finish()
    defaults = dict(edge=default_spec.edge, sphere_radius=default_spec.sphere_radius, mass=default_spec.mass)

    mods = top.sub("modules", required=True)
    count = mods.get("count", required=True)
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        mods.fail("count", f"expected a positive integer, got {count!r}")
    modules = {}
    for k in range(1, count + 1):
        key = joint_name(k)
        if mods.has(key):
            s = mods.sub(key)
            spec = _module_spec(s, defaults)
            s.finish()
            if abs(spec.edge - default_spec.edge) > 0:
                mods.fail(key, "all modules share the lattice edge")
            modules[k] = spec
        else:
            modules[k] = default_spec
    for key in list(mods.table):
        if key != "count" and key not in mods.used:
            if key.startswith("m") and key[1:].isdigit():
                mods.fail(key, f"unknown module {key[1:]} (modules are 1..{count})")
    mods.finish()
    module_ids = set(modules)

    plat = top.sub("platform", required=True)
    pmass = plat.number("mass", 800.0, positive=True)
    size = plat.vector("size", required=True)
    if np.any(size <= 0):
        plat.fail("size", "every side must be positive")
    centre = plat.vector("centre", required=True)
    pinertia = plat.matrix("inertia")
    props = box_properties(pmass, size)
    if pinertia is not None:
        props = MassProperties(pmass, np.zeros(3), pinertia)
    ports_r = plat.sub("ports", required=True)
    ports = {}
    edge = default_spec.edge
    for pname in list(ports_r.table):
        pr = ports_r.sub(pname)
        face = pr.get("face", required=True)
        from harness.model.lattice import FACE_NORMALS

        if face not in FACE_NORMALS:
            pr.fail("face", f"unknown face {face!r}")
        cell = pr.get("cell", required=True)
        if not (isinstance(cell, list) and len(cell) == 3 and all(isinstance(c, int) and not isinstance(c, bool) for c in cell)):
            pr.fail("cell", f"expected three integers, got {cell!r}")
        pr.finish()
        n = np.array(FACE_NORMALS[face], dtype=float)
        c = np.array(cell, dtype=float) * edge
        offset = c - centre
        axis = int(np.argmax(np.abs(n)))
        if abs(offset[axis] * n[axis] - (size[axis] / 2 + edge / 2)) > 1e-9 * max(1, size[axis]):
            pr.fail("cell", f"cell {cell} does not touch the platform's {face} face")
        others = [i for i in range(3) if i != axis]
        if any(abs(offset[i]) > size[i] / 2 - edge / 2 + 1e-12 for i in others):
            pr.fail("cell", f"cell {cell} lies beyond the edge of the platform's {face} face")
        ports[pname] = (face, tuple(cell))
    plat.finish()
    platform = PlatformSpec(pmass, tuple(size), centre, props, ports)

    def port(reader: _Reader, key: str) -> Port:
        try:
            return parse_port(reader.get(key, required=True), module_ids, ports)
        except ValueError as exc:
            reader.fail(key, str(exc))

    ini = top.sub("initial", required=True)
    docks_raw = ini.get("docks", required=True)
    if not isinstance(docks_raw, list) or not docks_raw:
        ini.fail("docks", "expected a non-empty list of dockings")
    docks = []
    used: dict[Port, str] = {}
    for i, d in enumerate(docks_raw):
        if not isinstance(d, dict):
            ini.fail(f"docks[{i}]", "expected a table")
        dr = _Reader(path, d, ini.name(f"docks[{i}]"))
        a, b = port(dr, "a"), port(dr, "b")
        twist = dr.get("twist", 0)
        if isinstance(twist, bool) or not isinstance(twist, int) or not 0 <= twist <= 3:
            dr.fail("twist", f"expected an integer 0..3 (quarter turns), got {twist!r}")
        dr.finish()
        for pp in (a, b):
            if pp in used:
                dr.fail("a" if pp == a else "b", f"face {pp} is already in use by {used[pp]}")
            used[pp] = dr.prefix
        if a.part == b.part:
            dr.fail("b", "a part cannot dock to itself")
        docks.append(Dock(a, b, twist))
    stowed = ini.get("stowed", [])
    if not isinstance(stowed, list) or any(not isinstance(m, int) or m not in module_ids for m in stowed):
        ini.fail("stowed", f"expected a list of module ids among 1..{count}, got {stowed!r}")
    angles = ini.get("angles_deg", {})
    if not isinstance(angles, dict):
        ini.fail("angles_deg", "expected a table of module -> angle")
    angles_deg = {}
    for key, val in angles.items():
        if not (key.startswith("m") and key[1:].isdigit() and int(key[1:]) in module_ids):
            ini.fail(f"angles_deg.{key}", "unknown module")
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
            ini.fail(f"angles_deg.{key}", f"expected a number, got {val!r}")
        if abs(val / 120 - round(val / 120)) > 1e-9:
            ini.fail(f"angles_deg.{key}", "initial angles must be multiples of 120 deg (lattice)")
        angles_deg[int(key[1:])] = float(val)
    v0 = ini.vector("base_velocity", [0.0, 0.0, 0.0])
    w0 = ini.vector("base_angular_velocity", [0.0, 0.0, 0.0])
    ini.finish()
    initial = Assembly(tuple(sorted(module_ids)), tuple(docks), frozenset(stowed))

    stages_raw = top.get("stages", required=True)
    if not isinstance(stages_raw, list) or not stages_raw:
        top.fail("stages", "expected a non-empty array of [[stages]]")
    stages = []
    for k, s in enumerate(stages_raw):
        if not isinstance(s, dict):
            top.fail(f"stages[{k}]", "expected a table")
        sr = _Reader(path, s, f"stages[{k}]")
        sname = sr.get("name", f"stage {k + 1}")
        duration = sr.number("duration", required=True, positive=True)
        accel = sr.number("accel_time", required=True, positive=True)
        if accel > duration / 2:
            sr.fail("accel_time", f"{accel:g} s is longer than half the motion ({duration:g} s)")
        events = []
        for i, e in enumerate(sr.get("events", [])):
            if not isinstance(e, dict):
                sr.fail(f"events[{i}]", "expected a table")
            er = _Reader(path, e, sr.name(f"events[{i}]"))
            action = er.get("action", required=True)
            if action in ("dock", "undock"):
                events.append(Event(action, port(er, "a"), port(er, "b")))
            elif action in ("stow", "release"):
                m = er.get("module", required=True)
                if isinstance(m, bool) or not isinstance(m, int) or m not in module_ids:
                    er.fail("module", f"unknown module {m!r}")
                events.append(Event(action, module=m))
            else:
                er.fail("action", f"unknown action {action!r} (dock, undock, stow, release)")
            er.finish()
        motion = sr.get("motion", {})
        if not isinstance(motion, dict):
            sr.fail("motion", "expected a table of module -> rotation (deg)")
        motion_deg = {}
        for key, val in motion.items():
            fld = f"motion.{key}"
            if not (key.startswith("m") and key[1:].isdigit()):
                sr.fail(fld, "expected a module joint name m<k>")
            if int(key[1:]) not in module_ids:
                sr.fail(fld, f"unknown module {key[1:]}")
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
                sr.fail(fld, f"expected a finite number of degrees, got {val!r}")
            motion_deg[int(key[1:])] = float(val)
        sr.finish()
        stages.append(Stage(str(sname), duration, accel, tuple(events), motion_deg))
    claims = _claims(top)
    top.finish()
    return Scenario(
        path=path,
        name=name,
        description=str(description),
        gravity=gravity,
        edge=edge,
        modules=modules,
        platform=platform,
        initial=initial,
        initial_angles_deg=angles_deg,
        initial_base_velocity=v0,
        initial_base_angular_velocity=w0,
        stages=tuple(stages),
        output_rate_hz=rate,
        dt=dt,
        assumptions=dict(assumptions),
        raw_hash=hashlib.sha256(raw_bytes).hexdigest()[:16],
        claims=claims,
    )
