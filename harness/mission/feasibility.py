"""Lattice feasibility of a scenario, checked with the exact integer lattice model.

For every stage: its events must be possible (docked faces adjacent and opposed, faces free, the
result a tree connected to the platform), its joint rotations multiples of 120 deg, and at its end no
two modules may share a lattice cell and no module may overlap the platform.  The continuous sweep
is sampled too: the closest approach of two module centres is reported (not a collision check).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.errors import ScenarioError
from harness.model.conventions import DIAGONAL, axis_angle_matrix
from harness.model.lattice import angle_to_steps
from harness.model.topology import (
    PLATFORM,
    Assembly,
    TopologyError,
    check_dock_fits,
    half_name,
    lattice_poses,
    structure,
)


@dataclass(frozen=True)
class LatticeStage:
    """The ideal (lattice) course of one stage."""

    index: int
    assembly: Assembly  # after the stage's events
    steps_start: dict  # module -> joint angle in 120-deg steps at the stage start
    steps_end: dict
    cells_end: dict  # module -> integer cell (x, y, z) of its centre at the stage end, in module edges
    orientations_end: dict  # module -> its active half's integer rotation matrix (platform frame) at the stage end
    inboard_list: tuple
    n_bodies: int
    min_distance_cells: float  # closest approach of two module centres during the sweep
    closest_pair: tuple = ()  # the two modules (ids, ascending) of that closest approach; () without motion
    closest_fraction: float = float("nan")  # sweep fraction (0..1 of every joint's stage rotation) where it occurs


def _fail(scenario, field, message):
    raise ScenarioError(scenario.path, field, message)


def _cells(scenario, poses) -> dict[int, np.ndarray]:
    return {m: poses[half_name(m, "active")].cell for m in scenario.module_ids}


def _check_cells(scenario, cells: dict, where: str, field: str):
    seen = {}
    for m, c in cells.items():
        key = tuple(int(v) for v in c)
        if key in seen:
            _fail(scenario, field, f"modules {seen[key]} and {m} overlap in lattice cell {key} {where}")
        seen[key] = m
    pl = scenario.platform
    half = np.asarray(pl.size) / 2
    e = scenario.edge
    for m, c in cells.items():
        centre = np.asarray(c, dtype=float) * e
        gap = np.abs(centre - pl.centre) - half - e / 2
        if np.all(gap < -1e-9):
            _fail(scenario, field, f"module {m} in cell {tuple(int(v) for v in c)} overlaps the platform {where}")


def _float_centres(scenario, assembly, poses, fractions_deg: dict) -> np.ndarray:
    """Module centres (cells) with joints at the lattice ``poses`` turned further by ``fractions_deg``."""
    R = {p: pose.R.astype(float) for p, pose in poses.items() if p != PLATFORM}
    c = {p: pose.cell.astype(float) for p, pose in poses.items() if p != PLATFORM}
    st = structure(assembly)
    # rotate every part outboard of each moving hinge, root first (hinges are in tree order)
    parent_of = {child: parent for _, parent, child, _ in st.hinges}
    for m, parent, child, parent_active in st.hinges:
        ang = np.radians(fractions_deg.get(m, 0.0))
        if ang == 0.0:
            continue
        side = "active" if parent_active else "passive"
        axis = R[half_name(m, side)] @ DIAGONAL * (1.0 if parent_active else -1.0)
        Q = axis_angle_matrix(axis, ang)
        pivot = c[half_name(m, side)].copy()
        for b in range(len(st.clusters)):
            x = b
            while x in parent_of and x != child:
                x = parent_of[x]
            if x != child:
                continue
            for part in st.clusters[b]:
                if part == PLATFORM:
                    continue
                R[part] = Q @ R[part]
                c[part] = pivot + Q @ (c[part] - pivot)
    return np.array([c[half_name(m, "active")] for m in scenario.module_ids])


def _check_deck(scenario, centres_cells: np.ndarray, k: int):
    """A swinging module must not pass through the platform (centre closer than edge/2 to its box)."""
    pl = scenario.platform
    e = scenario.edge
    gap = np.abs(centres_cells * e - pl.centre) - np.asarray(pl.size) / 2
    dist = np.linalg.norm(np.maximum(gap, 0.0), axis=1)
    inside = np.all(gap < 0, axis=1)
    bad = np.nonzero(inside | (dist < e / 2 - 1e-9))[0]
    if bad.size:
        m = scenario.module_ids[bad[0]]
        _fail(scenario, f"stages[{k}].motion", f"module {m} sweeps through the platform during stage {k + 1}")


def check_feasibility(scenario, sweep_samples: int = 24) -> list[LatticeStage]:
    """Raise ScenarioError at the first infeasible point; return the ideal plan per stage."""
    ports = scenario.platform.ports
    assembly = scenario.initial
    steps = {m: angle_to_steps(scenario.initial_angles_deg.get(m, 0.0)) for m in scenario.module_ids}
    try:
        structure(assembly)
        poses = lattice_poses(assembly, steps, ports)
    except TopologyError as exc:
        _fail(scenario, "initial.docks", str(exc))
    _check_cells(scenario, _cells(scenario, poses), "in the initial configuration", "initial.docks")
    plans = []
    for k, stage in enumerate(scenario.stages):
        for i, ev in enumerate(stage.events):
            fld = f"stages[{k}].events[{i}]"
            try:
                if ev.action == "dock":
                    twist = check_dock_fits(poses, ev.a, ev.b, ports)
                    assembly = assembly.dock(ev.a, ev.b, twist)
                elif ev.action == "undock":
                    assembly = assembly.undock(ev.a, ev.b)
                elif ev.action == "stow":
                    assembly = assembly.stow(ev.module)
                else:
                    assembly = assembly.release(ev.module)
            except TopologyError as exc:
                _fail(scenario, fld, str(exc))
        try:
            st = structure(assembly)
        except TopologyError as exc:
            _fail(scenario, f"stages[{k}].events", f"after the events: {exc}")
        free = {m for m, *_ in st.hinges}
        start = dict(steps)
        for m, deg in stage.motion_deg.items():
            fld = f"stages[{k}].motion.m{m}"
            if m not in free:
                _fail(scenario, fld, f"module {m}'s joint is locked (stowed) in this stage")
            try:
                steps[m] = steps[m] + angle_to_steps(deg)
            except ValueError as exc:
                _fail(scenario, fld, f"{exc}: the modules would leave the lattice")
        try:
            poses = lattice_poses(assembly, steps, ports)
        except TopologyError as exc:
            _fail(scenario, f"stages[{k}]", str(exc))
        cells = _cells(scenario, poses)
        _check_cells(scenario, cells, f"at the end of stage {k + 1}", f"stages[{k}].motion")
        dmin, pair, fraction = np.inf, (), float("nan")
        if stage.motion_deg:
            ids = scenario.module_ids
            start_poses = lattice_poses(assembly, start, ports)
            for s in np.linspace(0.0, 1.0, sweep_samples + 1)[1:-1]:
                centres = _float_centres(scenario, assembly, start_poses, {m: s * d for m, d in stage.motion_deg.items()})
                _check_deck(scenario, centres, k)
                diff = centres[:, None, :] - centres[None, :, :]
                dist = np.linalg.norm(diff, axis=-1) + np.eye(len(ids)) * 1e9
                i, j = np.unravel_index(int(np.argmin(dist)), dist.shape)
                if float(dist[i, j]) < dmin:
                    dmin, pair, fraction = float(dist[i, j]), tuple(sorted((ids[i], ids[j]))), float(s)
        orientations = {m: tuple(tuple(int(v) for v in row) for row in poses[half_name(m, "active")].R)
                        for m in scenario.module_ids}
        cells = {m: tuple(int(v) for v in c) for m, c in cells.items()}
        plans.append(
            LatticeStage(k, assembly, start, dict(steps), cells, orientations, st.inboard_list, len(st.clusters), dmin,
                         pair, fraction)
        )
    return plans
