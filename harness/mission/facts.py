"""The facts of a compiled lattice mission that ``msr-harness validate`` prints: per stage its time
span, events, joint motions, the paper's L list, bodies and hinges, the closest module approach of
the sweep, and at the stage end every module's lattice cell, joint angle and orientation.

:func:`plan_facts` gives them as one JSON-ready dict (``validate --json``), :func:`facts_lines` as
text.  An orientation is the module's active half's integer rotation matrix (rows, platform frame);
the text gives it as an axis-angle, e.g. ``120 about (1,1,1)`` or ``-90 about (1,0,0)``
(right-handed, deg; ``identity``).
"""
from __future__ import annotations

import math

import numpy as np

from harness.model.conventions import joint_name


def integer_axis_angle(R) -> tuple[int, tuple[int, int, int]]:
    """(signed angle in deg, smallest integer axis) of one of the cube's 24 rotations, the axis's
    first nonzero component positive (right-handed: ``-90 about (1,0,0)``); (0, (0, 0, 0)) for the
    identity."""
    R = np.asarray(R, dtype=int)
    c = (int(np.trace(R)) - 1) / 2
    angle = round(math.degrees(math.acos(max(-1.0, min(1.0, c)))))
    if angle == 0:
        return 0, (0, 0, 0)
    if angle == 180:
        S = R + np.eye(3, dtype=int)  # = 2 a a^T for a unit axis a
        axis = S[:, int(np.argmax(np.abs(S).sum(axis=0)))]
    else:
        axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    g = math.gcd(*(int(abs(v)) for v in axis))
    axis = axis // g
    if axis[np.nonzero(axis)[0][0]] < 0:
        axis = -axis
        angle = angle if angle == 180 else -angle
    return angle, tuple(int(v) for v in axis)


def rotation_text(R) -> str:
    angle, axis = integer_axis_angle(R)
    return "identity" if angle == 0 else f"{angle} about ({','.join(str(v) for v in axis)})"


def _motion_facts(source_stage, lat) -> dict:
    out = {}
    for m in source_stage.moved:
        start = 120.0 * lat.steps_start[m]
        out[joint_name(m)] = {"form": source_stage.form(m), "start_deg": start,
                              "end_deg": 120.0 * lat.steps_end[m]}
    return out


def robot_facts(plan) -> dict:
    """The validate facts of a compiled robot mission: the robot's joints and bodies, the stages'
    motions (start and end coordinates, rad or m) and the warnings (URDF limits left, meshes)."""
    sc = plan.source
    tree = plan.tree
    stages = []
    for stage in plan.stages:
        q0, q1 = stage.motion.evaluate(stage.start)[0], stage.motion.evaluate(stage.end)[0]
        src = sc.stages[stage.index]
        motion = {j: {"form": "polynomial" if j in src.paths and src.paths[j].form == "polynomial" else
                      "trajectory" if j in src.paths else "trapezoid",
                      "start": float(a), "end": float(b), "unit": "m" if j in plan.prismatic else "rad"}
                  for j, a, b in zip(plan.joints, q0, q1) if j in src.moved}
        stages.append({"number": stage.number, "name": stage.name, "start_s": stage.start, "end_s": stage.end,
                       "motion": motion})
    return {
        "path": str(plan.path), "name": plan.name, "ok": True, "source": "robot",
        "robot": plan.description["robot"], "total_mass_kg": tree.total_mass,
        "bodies": [{"name": b.name, "mass_kg": float(b.mass)} for b in tree.bodies],
        "joints": [{"name": j.name, "kind": j.kind, "parent": tree.bodies[j.parent].name,
                    "child": tree.bodies[j.child].name} for j in tree.joints],
        "duration_s": plan.duration, "dt_s": plan.dt, "output_rate_hz": plan.output_rate_hz,
        "stages": stages, "warnings": list(plan.warnings),
    }


def robot_facts_lines(facts: dict) -> list[str]:
    robot = facts["robot"]
    lines = [f"{facts['path']}: ok — robot scenario {facts['name']!r}",
             f"  robot {robot['robot_name']!r} ({robot['urdf']}): {len(facts['joints'])} joints, "
             f"{len(facts['bodies'])} bodies, total mass {facts['total_mass_kg']:.6g} kg"
             + (f", on a {robot['platform']['mass']:g} kg platform" if robot.get("platform") else ", root floating"),
             f"  duration {facts['duration_s']:g} s, dt {facts['dt_s']:g} s, output {facts['output_rate_hz']:g} Hz",
             "  joints: " + ", ".join(f"{j['name']} ({j['kind']}, {j['parent']}->{j['child']})" for j in facts["joints"])]
    for s in facts["stages"]:
        moving = ", ".join(f"{j} {v['start']:.4g} -> {v['end']:.4g} {v['unit']}"
                           + ("" if v["form"] == "trapezoid" else f" ({v['form']})") for j, v in s["motion"].items())
        lines.append(f"  stage {s['number']} ({s['name']}): {s['start_s']:g} .. {s['end_s']:g} s; motion {moving or 'none'}")
    lines += [f"  warning: {w}" for w in facts["warnings"]]
    return lines


def plan_facts(plan) -> dict:
    """The validate facts of a compiled mission (see the module docstring; robot missions:
    :func:`robot_facts`)."""
    if plan.description.get("source") == "robot":
        return robot_facts(plan)
    sc = plan.source
    stages = []
    for stage in plan.stages:
        lat = stage.lattice
        src = sc.stages[stage.index]
        tree = stage.tree
        bodies = [{"name": b.name, "mass_kg": float(b.mass), "parts": [p.name for p in b.parts]} for b in tree.bodies]
        hinges = [{"joint": j.name, "parent": tree.bodies[j.parent].name, "child": tree.bodies[j.child].name}
                  for j in tree.joints]
        modules = {}
        for m in sc.module_ids:
            R = lat.orientations_end[m]
            angle, axis = integer_axis_angle(R)
            modules[joint_name(m)] = {"cell": list(lat.cells_end[m]), "joint_angle_deg": 120.0 * lat.steps_end[m],
                                      "orientation": [list(row) for row in R], "rotation_angle_deg": angle,
                                      "rotation_axis": list(axis), "stowed": m in lat.assembly.stowed}
        closest = lat.min_distance_cells
        stages.append({
            "number": stage.number, "name": stage.name, "start_s": stage.start, "end_s": stage.end,
            "events": [str(e) for e in stage.events], "motion": _motion_facts(src, lat),
            "inboard_list": list(lat.inboard_list), "n_bodies": lat.n_bodies, "n_hinges": tree.n_joints,
            "bodies": bodies, "hinges": hinges,
            "closest_approach_cells": None if not math.isfinite(closest) else closest,
            "modules_end": modules,
        })
    masses = sorted({s.mass for s in sc.modules.values()})
    return {
        "path": str(plan.path), "name": plan.name, "ok": True,
        "modules": len(sc.modules), "module_mass_kg": masses[0] if len(masses) == 1 else masses,
        "module_edge_m": sc.edge, "platform_mass_kg": sc.platform.mass, "total_mass_kg": sc.total_mass,
        "duration_s": plan.duration, "dt_s": plan.dt, "output_rate_hz": plan.output_rate_hz,
        "joints": list(plan.joints), "stages": stages,
    }


def facts_lines(facts: dict) -> list[str]:
    """The facts as the text ``validate`` prints."""
    if facts.get("source") == "robot":
        return robot_facts_lines(facts)
    mass = facts["module_mass_kg"]
    mass_text = f"{mass:g} kg" if not isinstance(mass, list) else f"{min(mass):g}..{max(mass):g} kg"
    lines = [f"{facts['path']}: ok — scenario {facts['name']!r}",
             (f"  modules: {facts['modules']} x {mass_text} (edge {facts['module_edge_m']:g} m), "
              f"platform {facts['platform_mass_kg']:g} kg, total mass {facts['total_mass_kg']:.6g} kg"),
             f"  duration {facts['duration_s']:g} s, dt {facts['dt_s']:g} s, output {facts['output_rate_hz']:g} Hz"]
    for s in facts["stages"]:
        L = " ".join(str(v) for v in s["inboard_list"])
        moving = ", ".join(f"{j} {v['end_deg'] - v['start_deg']:+g} deg"
                           + ("" if v["form"] == "trapezoid" else f" ({v['form']})")
                           for j, v in s["motion"].items()) or "none"
        closest = "-" if s["closest_approach_cells"] is None else f"{s['closest_approach_cells']:.3f}"
        lines.append(f"  stage {s['number']} ({s['name']}): {s['start_s']:g} .. {s['end_s']:g} s, {s['n_bodies']} bodies, "
                     f"{s['n_hinges']} hinges, L = ({L}); motion {moving}; events {len(s['events'])}; "
                     f"closest module approach {closest} cells")
        for e in s["events"]:
            lines.append(f"    event: {e}")
        lines.append("    bodies:")
        lines += [f"      {b['name']:<5s} {b['mass_kg']:>10.6g} kg  {' '.join(b['parts'])}" for b in s["bodies"]]
        lines.append("    hinges: " + ", ".join(f"{h['joint']} {h['parent']}->{h['child']}" for h in s["hinges"]))
        lines.append("    at the end:  module  cell          joint deg  orientation (active half)")
        for j, m in s["modules_end"].items():
            cell = "(" + ", ".join(str(v) for v in m["cell"]) + ")"
            R = rotation_text(m["orientation"])
            stowed = "  stowed" if m["stowed"] else ""
            lines.append(f"                 {j:<7s} {cell:<13s} {m['joint_angle_deg']:>9g}  {R}{stowed}")
    return lines
