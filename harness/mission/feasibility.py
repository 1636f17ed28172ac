"""Lattice feasibility of a scenario, checked with the exact integer lattice model.

For every stage: its events must be possible (docked faces adjacent and opposed, faces free, the
result a tree connected to the platform; a docking that does not fit names the faces that would),
its joints must end multiples of 120 deg from where they start (a trapezoid's rotation, or the last
value of a polynomial or CSV path, whose first value must be the joint's angle at the stage start),
and at its end no two modules may share a lattice cell and no module may overlap the platform.  The
continuous sweep is sampled in time along the stage's actual joint profiles (at least
``sweep_samples`` instants, and one per :data:`SWEEP_STEP_DEG` of the largest joint excursion): no
module centre may come within edge/2 of the platform box, and the closest approach of two module
centres is reported (not a collision check).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harness.errors import ScenarioError
from harness.mission.trajectory import START_TOL
from harness.model.conventions import DIAGONAL, joint_name
from harness.model.lattice import ACTIVE_FACES, PASSIVE_FACES, angle_to_steps, face_normal
from harness.model.topology import (
    Assembly,
    Port,
    TopologyError,
    check_dock_fits,
    half_name,
    lattice_poses,
    structure,
)

#: largest joint turn (deg) between two sweep samples
SWEEP_STEP_DEG = 10.0
#: sweep instants of a stage at least
SWEEP_SAMPLES = 24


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
    closest_time: float = float("nan")  # s from the stage start at which that closest approach occurs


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


class _Sweep:
    """Module centres (cells) of one stage's assembly with the joints at the lattice ``poses`` turned
    further by given angles.  Each body's rigid motion is its parent's composed with the turn of its
    hinge about the hinge's lattice axis and pivot (hinges are in tree order, parents first)."""

    def __init__(self, scenario, st, poses):
        self.hinges = [(m, parent, child) for m, parent, child, _ in st.hinges]
        axes, pivots = [], []
        for m, parent, child, parent_active in st.hinges:
            half = poses[half_name(m, "active" if parent_active else "passive")]
            axes.append(half.R.astype(float) @ DIAGONAL * (1.0 if parent_active else -1.0))
            pivots.append(half.cell.astype(float))
        self.axes = np.array(axes).reshape(-1, 3)
        self.pivots = np.array(pivots).reshape(-1, 3)
        self.n_bodies = len(st.clusters)
        body = {part: i for i, cluster in enumerate(st.clusters) for part in cluster}
        names = [half_name(m, "active") for m in scenario.module_ids]
        self.module_body = np.array([body[n] for n in names])
        self.cells = np.array([poses[n].cell.astype(float) for n in names])

    def centres(self, turned_deg: dict) -> np.ndarray:
        """Module centres (in module order) with joint m turned by ``turned_deg[m]`` (deg)."""
        ang = np.radians([turned_deg.get(m, 0.0) for m, _, _ in self.hinges])
        # Rodrigues' formula for every hinge at once
        k = self.axes
        K = np.zeros((len(k), 3, 3))
        K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
        K -= K.transpose(0, 2, 1)
        Q = np.eye(3) + np.sin(ang)[:, None, None] * K + (1 - np.cos(ang))[:, None, None] * (K @ K)
        shift = self.pivots - np.einsum("hij,hj->hi", Q, self.pivots)
        A = np.empty((self.n_bodies, 3, 3))
        b = np.empty((self.n_bodies, 3))
        A[0], b[0] = np.eye(3), 0.0
        for h, (_, parent, child) in enumerate(self.hinges):
            if ang[h] == 0.0:
                A[child], b[child] = A[parent], b[parent]
            else:
                A[child] = A[parent] @ Q[h]
                b[child] = A[parent] @ shift[h] + b[parent]
        Ab, bb = A[self.module_body], b[self.module_body]
        return np.einsum("nij,nj->ni", Ab, self.cells) + bb


def _check_deck(scenario, centres_cells: np.ndarray, k: int, t: float):
    """A swinging module must not pass through the platform (centre closer than edge/2 to its box)
    at ``t`` s after the start of stage k; the field is the stage's motion (``stages[k].motion``
    where it has only trapezoids, else ``stages[k]``)."""
    pl = scenario.platform
    e = scenario.edge
    gap = np.abs(centres_cells * e - pl.centre) - np.asarray(pl.size) / 2
    dist = np.linalg.norm(np.maximum(gap, 0.0), axis=1)
    inside = np.all(gap < 0, axis=1)
    bad = np.nonzero(inside | (dist < e / 2 - 1e-9))[0]
    if bad.size:
        m = scenario.module_ids[bad[0]]
        stage = scenario.stages[k]
        fld = f"stages[{k}]" if stage.paths else f"stages[{k}].motion"
        _fail(scenario, fld, f"module {m} sweeps through the platform during stage {k + 1} "
                             f"({t:.6g} s after its start)")


def _faces_towards(poses, module: int, cell, normal) -> list[Port]:
    """Faces of ``module`` in ``cell`` whose outward normal is ``normal`` (lattice poses)."""
    out = []
    for half, faces in (("active", ACTIVE_FACES), ("passive", PASSIVE_FACES)):
        pose = poses[half_name(module, half)]
        if tuple(pose.cell) != tuple(cell):
            continue
        out += [Port(half_name(module, half), f) for f in faces if tuple(pose.R @ face_normal(f)) == tuple(normal)]
    return out


def _pointing(poses, port: Port, ports):
    """(the cell a port's face points into, the normal a face docking to it must have)."""
    if port.is_platform:
        face, cell = ports[port.face]
        return tuple(int(v) for v in cell), tuple(-face_normal(face))
    pose = poses[port.part]
    n = pose.R @ face_normal(port.face)
    return tuple(int(v) for v in pose.cell + n), tuple(-n)


def _module_of(port: Port) -> int:
    return int(port.part.split(".")[0][1:])


def dock_hint(poses, assembly: Assembly, a: Port, b: Port, ports) -> str:
    """Which faces would dock where ``a`` and ``b`` do not, at these lattice poses (a sentence to
    append to a docking error; empty when there is nothing to add)."""
    if b.is_platform:
        return ""
    used = {p for d in assembly.docks for p in (d.a, d.b)}

    def names(faces):
        return ", ".join(f"{p} (in use)" if p in used else str(p) for p in faces)

    target, normal = _pointing(poses, a, ports)
    mb = _module_of(b)
    fits = _faces_towards(poses, mb, target, normal)
    if fits:
        return f"; faces of m{mb} adjacent to and opposite {a}: {names(fits)}"
    if not a.is_platform:
        ma = _module_of(a)
        back_target, back_normal = _pointing(poses, b, ports)
        back = _faces_towards(poses, ma, back_target, back_normal)
        if back:
            return f"; faces of m{ma} adjacent to and opposite {b}: {names(back)}"
    cells = {m: tuple(int(v) for v in poses[half_name(m, "active")].cell) for m in assembly.modules}
    holder = next((m for m, c in cells.items() if c == target), None)
    if holder is None:
        there = "which is empty"
    else:
        there = f"which holds m{holder}, whose face {names(_faces_towards(poses, holder, target, normal))} is opposite"
    return f"; no face of m{mb} is adjacent to {a} (m{mb} is in cell {cells[mb]}, {a} points to cell {target}, {there})"


def sweep_sample_count(excursion_deg: float, minimum: int = SWEEP_SAMPLES) -> int:
    """Sweep instants of a stage whose largest joint excursion is ``excursion_deg``: ``minimum``, or one
    per SWEEP_STEP_DEG of it."""
    return max(minimum, math.ceil(excursion_deg / SWEEP_STEP_DEG))


def sweep_fractions(excursion_deg: float, minimum: int = SWEEP_SAMPLES) -> np.ndarray:
    """The interior sweep instants as fractions of the stage duration (evenly spaced)."""
    return np.linspace(0.0, 1.0, sweep_sample_count(excursion_deg, minimum) + 1)[1:-1]


def _sweep_samples(stage, minimum: int) -> int:
    """Sweep instants of a stage: ``minimum``, or one per SWEEP_STEP_DEG of its largest joint excursion."""
    excursion = max([abs(d) for d in stage.motion_deg.values()]
                    + [math.degrees(pm.excursion) for pm in stage.paths.values()] + [0.0])
    return sweep_sample_count(excursion, minimum)


def _path_steps(scenario, stage, m: int, start_steps: int) -> int:
    """120-deg steps a polynomial or CSV path moves joint m by; its first value must be the joint's
    angle at the stage start and its value at the stage end a multiple of 120 deg from it."""
    pm = stage.paths[m]
    at_start = math.radians(120.0 * start_steps)
    if abs(pm.first - at_start) > START_TOL:
        _fail(scenario, pm.start_field, f"joint m{m} starts at {math.degrees(pm.first):.6g} deg, but it is at "
                                        f"{120.0 * start_steps:.6g} deg at the stage start (positions are absolute "
                                        "joint angles)")
    moved = pm.relative.evaluate(stage.duration)[0]
    steps = round(math.degrees(moved) / 120.0)
    if abs(moved - math.radians(120.0 * steps)) > START_TOL:
        a0 = math.degrees(pm.first)
        _fail(scenario, pm.end_field, f"joint m{m} ends the stage at {a0 + math.degrees(moved):.6g} deg, "
                                      f"{math.degrees(moved):.6g} deg from its start at {a0:.6g} deg; on the lattice a "
                                      "stage moves a joint by a multiple of 120 deg")
    return steps


def check_feasibility(scenario, sweep_samples: int = SWEEP_SAMPLES) -> list[LatticeStage]:
    """Raise ScenarioError at the first infeasible point; return the ideal plan per stage."""
    from scipy.spatial import cKDTree  # imported here: an engine's process never needs it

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
                    try:
                        twist = check_dock_fits(poses, ev.a, ev.b, ports)
                    except TopologyError as exc:
                        raise TopologyError(f"{exc}{dock_hint(poses, assembly, ev.a, ev.b, ports)}") from None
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
        for m in stage.moved:
            fld = stage.motion_field(m)
            if m not in free:
                _fail(scenario, fld, f"module {m}'s joint is locked (stowed) in this stage")
            if m in stage.paths:
                steps[m] = steps[m] + _path_steps(scenario, stage, m, start[m])
                continue
            try:
                steps[m] = steps[m] + angle_to_steps(stage.motion_deg[m])
            except ValueError as exc:
                _fail(scenario, fld, f"{exc}: the modules would leave the lattice")
        try:
            poses = lattice_poses(assembly, steps, ports)
        except TopologyError as exc:
            _fail(scenario, f"stages[{k}]", str(exc))
        cells = _cells(scenario, poses)
        _check_cells(scenario, cells, f"at the end of stage {k + 1}", f"stages[{k}].motion")
        dmin, pair, when = np.inf, (), float("nan")
        if stage.moved and len(scenario.module_ids) > 1:
            ids = scenario.module_ids
            sweep = _Sweep(scenario, st, lattice_poses(assembly, start, ports))
            profiles = stage.profiles(0.0)
            n = _sweep_samples(stage, sweep_samples)
            for s in np.linspace(0.0, 1.0, n + 1)[1:-1]:  # sweep_fractions
                t = float(s * stage.duration)
                turned = {m: math.degrees(profiles[joint_name(m)].evaluate(t)[0]) for m in stage.moved}
                centres = sweep.centres(turned)
                _check_deck(scenario, centres, k, t)
                dist, nearest = cKDTree(centres).query(centres, k=2)
                i = int(np.argmin(dist[:, 1]))
                if float(dist[i, 1]) < dmin:
                    dmin, pair, when = float(dist[i, 1]), tuple(sorted((ids[i], ids[int(nearest[i, 1])]))), t
        orientations = {m: tuple(tuple(int(v) for v in row) for row in poses[half_name(m, "active")].R)
                        for m in scenario.module_ids}
        cells = {m: tuple(int(v) for v in c) for m, c in cells.items()}
        plans.append(
            LatticeStage(k, assembly, start, dict(steps), cells, orientations, st.inboard_list, len(st.clusters), dmin,
                         pair, when)
        )
    return plans
