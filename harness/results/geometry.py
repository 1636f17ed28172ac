"""run.json's ``geometry`` block: what it takes to draw the robot from the recorded body poses.

``poses.parquet`` holds every body's world pose; a body is a rigid cluster of parts (the platform,
module halves) that changes at docking events.  The block holds, for a lattice mission:

* ``parts``: per part its shape: ``{"shape": "half", "half": "active"|"passive", "edge_m",
  "sphere_radius_m"}`` or ``{"shape": "box", "size_m": [x, y, z]}`` (:mod:`harness.model.mesh`
  builds the meshes from these);
* ``platform_centre_m`` and ``ports`` (name -> ``{"face", "cell", "centre_m"}``: the face label on
  the platform, the lattice cell of the module docked there, the port's centre in the world frame at
  t = 0, m);
* ``stages``: per stage (numbered from 1) the bodies of the tree its motion runs in, in tree order,
  each with its parts and their pose in the body frame (``quat`` w, x, y, z; ``p`` in m).

The part poses are the plan's ideal ones; an engine's own tree after an event is rebuilt from its
actual poses and differs from them by its integration error (sub-millimetre on the paper mission).
Plans without part geometry (generated assemblies, URDF robots) have no block (None).
"""
from __future__ import annotations

import numpy as np

from harness.model.conventions import matrix_to_quat


def _floats(v) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=float).ravel()]


def plan_geometry(plan) -> dict | None:
    """The ``geometry`` block of a compiled lattice mission, or None when the plan's source is not a
    lattice scenario."""
    from harness.mission.scenario import Scenario
    from harness.model.lattice import face_normal
    from harness.model.topology import PLATFORM, half_name

    sc = plan.source
    if not isinstance(sc, Scenario):
        return None
    parts = {PLATFORM: {"shape": "box", "size_m": _floats(sc.platform.size)}}
    for k, spec in sc.modules.items():
        for half in ("active", "passive"):
            parts[half_name(k, half)] = {"shape": "half", "half": half, "edge_m": float(spec.edge),
                                         "sphere_radius_m": float(spec.sphere_radius)}
    ports = {}
    for name, (face, cell) in sc.platform.ports.items():
        centre = np.asarray(cell, dtype=float) * sc.edge - face_normal(face) * sc.edge / 2
        ports[name] = {"face": face, "cell": [int(c) for c in cell], "centre_m": _floats(centre)}
    stages = []
    for stage in plan.stages:
        bodies = [{"name": body.name,
                   "parts": [{"part": part.name, "quat": _floats(matrix_to_quat(part.R)), "p": _floats(part.p)}
                             for part in body.parts]}
                  for body in stage.tree.bodies]
        stages.append({"stage": stage.number, "bodies": bodies})
    return {"parts": parts, "platform_centre_m": _floats(sc.platform.centre), "ports": ports, "stages": stages}
