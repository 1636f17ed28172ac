"""The ``[initial]`` table: the docking graph at t = 0 (``docks``, ``stowed``), the joints' initial
angles (multiples of 120 deg) and the base's initial velocity and angular velocity."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.mission.limits import MAX_ANGULAR_VELOCITY_RAD_S, MAX_JOINT_EXCURSION_DEG, MAX_VELOCITY_M_S
from harness.mission.tables.names import module_of_key, read_port
from harness.mission.toml_reader import TomlReader, show
from harness.model.topology import Assembly, Dock, Port

INITIAL_FIELDS = ("docks", "stowed", "angles_deg", "base_velocity", "base_angular_velocity")
DOCK_FIELDS = ("a", "b", "twist")


@dataclass(frozen=True)
class InitialSpec:
    assembly: Assembly
    angles_deg: dict  # module -> absolute joint angle at t = 0 (deg, a multiple of 120)
    base_velocity: np.ndarray  # m/s, world frame
    base_angular_velocity: np.ndarray  # rad/s, world frame


def read_initial(top: TomlReader, module_ids, platform_ports) -> InitialSpec:
    ini = top.sub("initial", required=True, what="the [initial] table")
    ini.check_keys(INITIAL_FIELDS)
    docks = []
    used: dict[Port, str] = {}
    for dr in ini.table_list("docks", required=True, nonempty=True, what="dockings"):
        dr.check_keys(DOCK_FIELDS)
        a = read_port(dr, "a", module_ids, platform_ports)
        b = read_port(dr, "b", module_ids, platform_ports)
        twist = dr.integer("twist", 0, bounds=(0, 3), what="an integer (quarter turns)")
        for key, port in (("a", a), ("b", b)):
            if port in used:
                dr.fail(key, f"face {port} is already in use by {used[port]}")
            used[port] = dr.prefix
        if a.part == b.part:
            dr.fail("b", "a part cannot dock to itself")
        docks.append(Dock(a, b, twist))
    stowed = ini.get("stowed", [])
    if not isinstance(stowed, list):
        ini.fail("stowed", f"expected a list of module numbers, got {show(stowed)}")
    for i, m in enumerate(stowed):
        if isinstance(m, bool) or not isinstance(m, int) or m not in module_ids:
            ini.fail(f"stowed[{i}]", f"expected a module number in 1..{max(module_ids)}, got {show(m)}")
    if len(set(stowed)) != len(stowed):
        ini.fail("stowed", f"lists a module twice: {show(stowed)}")
    angles = ini.sub("angles_deg")
    angles_deg = {}
    for key, val in angles.table.items():
        m = module_of_key(angles, key, module_ids)
        deg = angles.as_number(key, val, bounds=(-MAX_JOINT_EXCURSION_DEG, MAX_JOINT_EXCURSION_DEG), unit="deg")
        if abs(deg / 120 - round(deg / 120)) > 1e-9:
            angles.fail(key, f"initial angles must be multiples of 120 deg (lattice), got {deg:g}")
        angles_deg[m] = float(deg)
    v0 = ini.vector("base_velocity", [0.0, 0.0, 0.0], bound=MAX_VELOCITY_M_S, unit="m/s")
    w0 = ini.vector("base_angular_velocity", [0.0, 0.0, 0.0], bound=MAX_ANGULAR_VELOCITY_RAD_S, unit="rad/s")
    assembly = Assembly(tuple(sorted(module_ids)), tuple(docks), frozenset(stowed))
    return InitialSpec(assembly, angles_deg, v0, w0)


