"""The ``[module]`` table (every module's geometry and mass) and ``[modules]`` (the count and
per-module overrides ``[modules.m<k>]``, which take the ``[module]`` fields they do not set)."""
from __future__ import annotations

import math

from harness.mission.limits import LENGTH_M, MASS_KG, MAX_INERTIA_KG_M2, MAX_MODULES
from harness.mission.tables.names import module_of_key
from harness.mission.toml_reader import TomlReader, module_key
from harness.model.conventions import joint_name
from harness.model.module import ModuleSpec, make_module_spec

MODULE_FIELDS = ("edge", "sphere_radius", "mass", "active", "passive")
HALF_FIELDS = ("mass", "com", "inertia")
MODULES_FIELDS = ("count",)  # and m<k> tables with MODULE_FIELDS


def _half_override(r: TomlReader, key: str, edge: float) -> dict | None:
    """``active`` / ``passive``: the half's mass (kg), CoM (m, half frame, inside the module's cube)
    and inertia about the CoM (kg m^2), each optional."""
    if not r.has(key):
        return None
    s = r.sub(key)
    s.check_keys(HALF_FIELDS)
    out = {}
    if s.has("mass"):
        out["mass"] = s.number("mass", bounds=MASS_KG, unit="kg")
    if s.has("com"):
        out["com"] = s.vector("com", bound=edge / 2, unit="m (inside the module's cube, |com| <= edge/2)")
    if s.has("inertia"):
        out["inertia"] = s.inertia("inertia", MAX_INERTIA_KG_M2)
    return out


def read_module_spec(r: TomlReader, defaults: dict | None = None) -> ModuleSpec:
    """One module's spec from a table with MODULE_FIELDS; ``defaults`` (the ``[module]`` values)
    fill the fields the table leaves out."""
    defaults = defaults or {}
    r.check_keys(MODULE_FIELDS)
    edge = r.number("edge", defaults.get("edge"), required="edge" not in defaults, bounds=LENGTH_M, unit="m")
    radius = r.number("sphere_radius", defaults.get("sphere_radius"), required="sphere_radius" not in defaults,
                      bounds=LENGTH_M, unit="m")
    mass = r.number("mass", defaults.get("mass"), required="mass" not in defaults, bounds=MASS_KG, unit="kg")
    if not edge / 2 < radius < edge * math.sqrt(3) / 2 + 1e-15:
        r.fail("sphere_radius", f"must lie between edge/2 and edge*sqrt(3)/2 "
                                f"({edge / 2:g} .. {edge * math.sqrt(3) / 2:g} m) "
                                f"so that the sphere truncates the cube, got {radius:g}")
    active = _half_override(r, "active", edge)
    passive = _half_override(r, "passive", edge)
    active = active if active is not None else defaults.get("active")
    passive = passive if passive is not None else defaults.get("passive")
    return make_module_spec(edge, radius, mass, active, passive)


def read_modules(top: TomlReader) -> tuple[ModuleSpec, dict]:
    """(the ``[module]`` spec, module id -> spec for ids 1..count)."""
    mod = top.sub("module", required=True, what="the [module] table")
    default = read_module_spec(mod)
    defaults = {"edge": default.edge, "sphere_radius": default.sphere_radius, "mass": default.mass,
                "active": _half_override(mod, "active", default.edge),
                "passive": _half_override(mod, "passive", default.edge)}

    mods = top.sub("modules", required=True, what="the [modules] table")
    mods.check_keys(MODULES_FIELDS, accept=lambda k: module_key(k) is not None, expected="count or m<k> tables")
    count = mods.integer("count", required=True, bounds=(1, MAX_MODULES), what="a module count")
    ids = range(1, count + 1)
    for key in mods.table:
        if key != "count":
            module_of_key(mods, key, ids)
    modules = {}
    for k in ids:
        key = joint_name(k)
        if mods.has(key):
            spec = read_module_spec(mods.sub(key), defaults)
            if spec.edge != default.edge:
                mods.sub(key).fail("edge", f"all modules share the lattice edge ({default.edge:g} m in [module])")
            modules[k] = spec
        else:
            modules[k] = default
    return default, modules
