"""The ``[platform]`` table: the base body's mass, box size, centre, optional inertia, and its
docking ports ``[platform.ports.<name>]`` (a face of the box and the lattice cell a docked module
occupies)."""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from harness.mission.limits import LENGTH_M, MASS_KG, MAX_INERTIA_KG_M2, MAX_POSITION_M, PORT_NAME_PATTERN
from harness.mission.toml_reader import TomlReader, show
from harness.model.lattice import FACE_NORMALS
from harness.model.module import MassProperties, box_properties

PLATFORM_FIELDS = ("mass", "size", "centre", "inertia", "ports")
PORT_FIELDS = ("face", "cell")

DEFAULT_PLATFORM_MASS_KG = 800.0
_PORT_NAME = re.compile(PORT_NAME_PATTERN)


@dataclass(frozen=True)
class PlatformSpec:
    mass: float
    size: tuple[float, float, float]
    centre: np.ndarray
    props: MassProperties
    ports: dict  # name -> (face label, integer cell)


def _cell(r: TomlReader, key: str, bound: int) -> tuple[int, int, int]:
    cell = r.get(key, required=True, what="the integer lattice cell of the docked module")
    if not (isinstance(cell, list) and len(cell) == 3
            and all(isinstance(c, int) and not isinstance(c, bool) for c in cell)):
        r.fail(key, f"expected three integers, got {show(cell)}")
    if any(abs(c) > bound for c in cell):
        r.fail(key, f"cell coordinates must lie in -{bound} .. {bound}, got {show(cell)}")
    return tuple(cell)


def read_platform(top: TomlReader, edge: float) -> PlatformSpec:
    plat = top.sub("platform", required=True, what="the [platform] table")
    plat.check_keys(PLATFORM_FIELDS)
    mass = plat.number("mass", DEFAULT_PLATFORM_MASS_KG, bounds=MASS_KG, unit="kg")
    size = plat.vector("size", required=True)
    for i, s in enumerate(size):
        if not LENGTH_M[0] <= s <= LENGTH_M[1]:
            plat.fail(f"size[{i}]", f"must lie in {LENGTH_M[0]:g} .. {LENGTH_M[1]:g} m, got {s:g}")
    centre = plat.vector("centre", required=True, bound=MAX_POSITION_M, unit="m")
    inertia = plat.inertia("inertia", MAX_INERTIA_KG_M2)
    props = box_properties(mass, size) if inertia is None else MassProperties(mass, np.zeros(3), inertia)
    ports_r = plat.sub("ports", required=True, what="the platform's docking ports")
    if not ports_r.table:
        plat.fail("ports", "expected at least one port")
    cell_bound = int(np.ceil((MAX_POSITION_M + LENGTH_M[1]) / edge)) + 1
    ports = {}
    for pname in ports_r.table:
        if not _PORT_NAME.fullmatch(pname):
            ports_r.fail(pname, "a port name holds only ASCII letters, digits, '_' and '-'")
        pr = ports_r.sub(pname)
        pr.check_keys(PORT_FIELDS)
        face = pr.get("face", required=True, what="the platform face: +x, -x, +y, -y, +z or -z")
        if not isinstance(face, str) or face not in FACE_NORMALS:
            pr.fail("face", f"unknown face {show(face)} (faces: {', '.join(FACE_NORMALS)})")
        cell = _cell(pr, "cell", cell_bound)
        n = np.array(FACE_NORMALS[face], dtype=float)
        offset = np.array(cell, dtype=float) * edge - centre
        axis = int(np.argmax(np.abs(n)))
        if abs(offset[axis] * n[axis] - (size[axis] / 2 + edge / 2)) > 1e-9 * max(1, size[axis]):
            pr.fail("cell", f"cell {list(cell)} does not touch the platform's {face} face")
        others = [i for i in range(3) if i != axis]
        if any(abs(offset[i]) > size[i] / 2 - edge / 2 + 1e-12 for i in others):
            pr.fail("cell", f"cell {list(cell)} lies beyond the edge of the platform's {face} face")
        ports[pname] = (face, cell)
    return PlatformSpec(mass, tuple(float(s) for s in size), centre, props, ports)
