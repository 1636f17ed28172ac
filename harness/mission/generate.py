"""Generated lattice assemblies for benchmarks: serial chains and branched trees of N real modules.

Every generated case is built exactly like the paper mission: real modules (:mod:`harness.model.module`,
the paper mission's 0.15 m, 1.5 kg module by default), docked face to face on the integer lattice
(:class:`harness.model.topology.Assembly`, checked by :func:`harness.model.topology.lattice_poses`), turned into
the engine-neutral tree by :func:`harness.model.topology.build_tree`.

Platform: the paper's 800 kg, 1.2 m uniform cube, placed so that its top face (z = -edge/2) is a deck
of 8 x 8 lattice cells (cells x, y = 0..7 at z = 0).

* ``chain``: a serial chain lying on the deck, module 1 docked to the deck at cell (0, 0, 0), folded
  boustrophedon along the rows of the deck; past 64 modules it folds back over itself layer by layer
  (z = 1, 2, ...), so it stays on the lattice and on the deck for every N.
* ``tree``: several arms from the platform (four deck ports, at cells (1,1), (1,6), (6,1), (6,6)),
  grown breadth-first; every module carries up to two children on its passive half (straight on and
  one side branch), so the tree branches at modules (the paper's L has repeated entries).

A module's active half faces its parent; its children dock to its passive faces.  Which faces and
docking twists that takes is solved on the lattice (:func:`orient_layout`): the active face toward
the parent, one passive face toward each child.  Cells are distinct and above the deck; no collision
check is made for the prescribed motion (every joint turning 120 deg in a folded chain sweeps modules
through each other): these cases are for timing and accuracy, not for feasibility.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.model.lattice import FACE_NORMALS, docked_orientation, face_normal, rotations
from harness.model.module import ModuleSpec, box_properties, make_module_spec
from harness.model.motion import JointMotion, Trapezoid
from harness.model.topology import (
    PLATFORM,
    Assembly,
    Dock,
    PartLibrary,
    Port,
    TopologyError,
    build_tree,
    half_name,
    lattice_poses,
)
from harness.model.tree import MultibodyTree, TreeState

EDGE = 0.15
SPHERE_RADIUS = 0.0975
MODULE_MASS = 1.5
PLATFORM_MASS = 800.0
PLATFORM_SIZE = (1.2, 1.2, 1.2)
DECK = 8  # cells per side of the deck
TREE_PORT_CELLS = ((1, 1), (1, 6), (6, 1), (6, 6))
KINDS = ("chain", "tree")

_AXES = ("x", "y", "z")


def platform_centre(edge: float = EDGE) -> np.ndarray:
    """Platform centre putting its top face at z = -edge/2 under deck cells 0..DECK-1 (x and y)."""
    half = PLATFORM_SIZE[2] / 2
    return np.array([(DECK - 1) / 2 * edge, (DECK - 1) / 2 * edge, -half - edge / 2])


@dataclass(frozen=True)
class Layout:
    """Cells and parents of N modules (module k at ``cells[k-1]``; parent 0 = the platform port)."""

    cells: tuple[tuple[int, int, int], ...]
    parents: tuple[int, ...]  # parent module of module k (0: docked to a platform port)
    ports: dict  # port name -> (face label, cell); the root modules sit in these cells

    def __post_init__(self):
        if len(set(self.cells)) != len(self.cells):
            raise TopologyError("generated layout: two modules share a lattice cell")
        for k, p in enumerate(self.parents, start=1):
            if not 0 <= p < k:
                raise TopologyError(f"generated layout: module {k} has parent {p} (must be 0..{k - 1})")


def chain_layout(n: int) -> Layout:
    """Serial chain folded boustrophedon over the deck, layer after layer."""
    if n < 1:
        raise ValueError("a chain needs at least one module")
    # boustrophedon path over the deck: row y = 0 runs x = 0..7, row 1 back, ...; it ends above (0, 7)
    path = [(x if y % 2 == 0 else DECK - 1 - x, y) for y in range(DECK) for x in range(DECK)]
    cells = []
    for k in range(n):
        z, r = divmod(k, len(path))
        x, y = path[r] if z % 2 == 0 else path[len(path) - 1 - r]  # odd layers run the path backwards
        cells.append((x, y, z))
    _check_path(cells)
    return Layout(tuple(cells), tuple(range(n)), {"arm": ("+z", cells[0])})


def _check_path(cells) -> None:
    for a, b in zip(cells, cells[1:]):
        if sum(abs(u - v) for u, v in zip(a, b)) != 1:
            raise AssertionError(f"chain layout: cells {a} and {b} are not adjacent")


def tree_layout(n: int, max_children: int = 2) -> Layout:
    """Branched tree: four arms from deck ports, grown breadth-first with up to two children each."""
    if n < 1:
        raise ValueError("a tree needs at least one module")
    roots = TREE_PORT_CELLS[: min(len(TREE_PORT_CELLS), n)]
    ports = {f"arm{i + 1}": ("+z", (x, y, 0)) for i, (x, y) in enumerate(roots)}
    cells = [(x, y, 0) for x, y in roots]
    parents = [0] * len(roots)
    d_in = [(0, 0, 1)] * len(roots)
    occupied = set(cells)
    queue = list(range(len(roots)))  # indices (0-based) of modules that may still get children
    head = 0
    while len(cells) < n:
        if head >= len(queue):
            raise TopologyError(f"generated tree: no free lattice cell for module {len(cells) + 1}")
        k = queue[head]
        head += 1
        c, d = np.array(cells[k]), np.array(d_in[k])
        chosen: list[np.ndarray] = []
        perps = [np.array(v) for v in FACE_NORMALS.values() if np.dot(v, d) == 0]
        for cand in [d] + perps:
            if len(chosen) >= max_children or len(cells) + len(chosen) >= n:
                break
            # passive faces point along d and two mutually perpendicular directions: never +u and -u
            if any(np.array_equal(cand, -u) for u in chosen):
                continue
            cell = tuple(int(v) for v in c + cand)
            if cell in occupied or not (0 <= cell[0] < DECK and 0 <= cell[1] < DECK and cell[2] >= 0):
                continue
            chosen.append(cand)
            occupied.add(cell)
        for cand in chosen:
            cells.append(tuple(int(v) for v in c + cand))
            parents.append(k + 1)
            d_in.append(tuple(int(v) for v in cand))
            queue.append(len(cells) - 1)
    return Layout(tuple(cells), tuple(parents), ports)


@dataclass(frozen=True)
class Orientation:
    R: np.ndarray  # integer orientation of the module (both halves at joint angle 0)
    active_face: str  # faces the parent
    child_faces: dict  # child module -> passive face toward it


def orient_layout(layout: Layout) -> tuple[dict[int, Orientation], tuple[Dock, ...]]:
    """Orientation of every module and the dockings (with twists) that realise the layout."""
    n = len(layout.cells)
    children: dict[int, list[int]] = {k: [] for k in range(1, n + 1)}
    for k, p in enumerate(layout.parents, start=1):
        if p:
            children[p].append(k)
    port_of_cell = {tuple(cell): (name, face) for name, (face, cell) in layout.ports.items()}
    out: dict[int, Orientation] = {}
    docks = []
    for k in range(1, n + 1):
        cell = np.array(layout.cells[k - 1])
        p = layout.parents[k - 1]
        if p == 0:
            if tuple(cell) not in port_of_cell:
                raise TopologyError(f"module {k} has no parent and no platform port in its cell")
            pname, pface = port_of_cell[tuple(cell)]
            d_in = face_normal(pface)
            host_R, host_face, host_port = np.eye(3, dtype=int), pface, Port(PLATFORM, pname)
        else:
            d_in = cell - np.array(layout.cells[p - 1])
            host_R = out[p].R
            host_face = out[p].child_faces[k]
            host_port = Port(half_name(p, "passive"), host_face)
        dirs = {c: np.array(layout.cells[c - 1]) - cell for c in children[k]}
        found = None
        for R in rotations():
            active = [a for a in range(3) if np.array_equal(R[:, a], -d_in)]
            if not active:
                continue
            faces = {}
            for c, dc in dirs.items():
                b = [i for i in range(3) if np.array_equal(-R[:, i], dc)]
                if not b:
                    break
                faces[c] = f"-{_AXES[b[0]]}"
            else:
                if len(set(faces.values())) == len(faces):
                    found = (R, f"+{_AXES[active[0]]}", faces)
                    break
        if found is None:
            raise TopologyError(f"module {k}: no orientation docks its parent and children on the lattice")
        R, aface, faces = found
        twist = next((t for t in range(4) if np.array_equal(docked_orientation(host_R, host_face, aface, t), R)), None)
        if twist is None:
            raise TopologyError(f"module {k}: no docking twist gives its orientation")
        out[k] = Orientation(R, aface, faces)
        docks.append(Dock(host_port, Port(half_name(k, "active"), aface), twist))
    return out, tuple(docks)


@dataclass(frozen=True)
class GeneratedCase:
    """A generated assembly, its tree at rest in the lattice configuration and a prescribed motion."""

    name: str
    kind: str
    n_modules: int
    layout: Layout
    assembly: Assembly
    module: ModuleSpec
    tree: MultibodyTree
    state: TreeState
    motion: JointMotion

    @property
    def cells(self) -> dict[int, tuple]:
        return {k: self.layout.cells[k - 1] for k in range(1, self.n_modules + 1)}

    @property
    def horizon(self) -> float:
        return self.motion.end - self.motion.start


def module_spec(edge: float = EDGE, sphere_radius: float = SPHERE_RADIUS, mass: float = MODULE_MASS) -> ModuleSpec:
    return make_module_spec(edge, sphere_radius, mass)


def generate(kind: str, n: int, motion_deg: float = 120.0, duration: float = 1.0, accel_time: float = 0.25,
             start: float = 0.0, spec: ModuleSpec | None = None) -> GeneratedCase:
    """A ``kind`` ('chain' or 'tree') of ``n`` modules; every joint moves ``motion_deg`` in ``duration``."""
    if kind not in KINDS:
        raise ValueError(f"unknown generated kind {kind!r} (kinds: {', '.join(KINDS)})")
    spec = spec or module_spec()
    layout = chain_layout(n) if kind == "chain" else tree_layout(n)
    orient, docks = orient_layout(layout)
    modules = tuple(range(1, n + 1))
    assembly = Assembly(modules, docks)
    # check the dockings on the lattice: every module must land in its planned cell and orientation
    poses = lattice_poses(assembly, {}, layout.ports)
    for k in modules:
        for half in ("active", "passive"):
            pose = poses[half_name(k, half)]
            if tuple(pose.cell) != layout.cells[k - 1] or not np.array_equal(pose.R, orient[k].R):
                raise TopologyError(f"generated {kind}: module {k} {half} half is off its planned pose")
    edge = spec.edge
    part_poses = {PLATFORM: (np.eye(3), platform_centre(edge))}
    for k in modules:
        for half in ("active", "passive"):
            pose = poses[half_name(k, half)]
            part_poses[half_name(k, half)] = (pose.R.astype(float), pose.cell.astype(float) * edge)
    props = {PLATFORM: box_properties(PLATFORM_MASS, PLATFORM_SIZE)}
    for k in modules:
        props[half_name(k, "active")] = spec.active
        props[half_name(k, "passive")] = spec.passive
    name = f"{kind}{n}"
    tree, state = build_tree(assembly, part_poses, PartLibrary(props), {k: 0.0 for k in modules}, label=name)
    profile = Trapezoid(start, duration, accel_time, float(np.radians(motion_deg)))
    motion = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), {j: profile for j in tree.joint_names},
                         start, start + duration)
    return GeneratedCase(name, kind, n, layout, assembly, spec, tree, state, motion)
