"""Docking graph -> rigid bodies -> kinematic tree, and the paper's L, S, T matrices.

Parts are the platform and the module halves (``m<k>.active``, ``m<k>.passive``).  A docking joins two
parts rigidly; a stowed module (held in the platform's cabin) has its joint locked, so its halves are
rigid too.  Bodies are the rigid clusters of parts that no free joint separates; B1 is the cluster
holding the platform, and every free module joint is one revolute hinge of the tree (the paper's
H2.., H1 being the virtual 6-DoF hinge of B1).  Bodies are numbered as in the paper: the child of
module k's joint comes in increasing module order, kept regular (an inboard body always has a
smaller number).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from harness.model.conventions import DIAGONAL, joint_name
from harness.model.lattice import (
    ACTIVE_FACES,
    PASSIVE_FACES,
    docked_orientation,
    face_normal,
    joint_rotation,
    rotations,
)
from harness.model.module import MassProperties, combine
from harness.model.tree import Body, Joint, MultibodyTree, Part, TreeState


class TopologyError(ValueError):
    """An impossible docking graph (loops, faces in use, disconnected modules, ...)."""


PLATFORM = "platform"


def half_name(module: int, half: str) -> str:
    return f"m{module}.{half}"


def parse_part(name: str) -> tuple[int, str]:
    mod, half = name.split(".")
    return int(mod[1:]), half


@dataclass(frozen=True)
class Port:
    """A docking face: ``platform.<port>`` or ``m<k>.<active|passive>.<face>``."""

    part: str
    face: str

    def __str__(self) -> str:
        return f"{self.part}.{self.face}"

    @property
    def is_platform(self) -> bool:
        return self.part == PLATFORM


def parse_port(text: str, module_ids, platform_ports) -> Port:
    """Parse and check a port string; raises ValueError with a short reason."""
    if not isinstance(text, str):
        raise ValueError(f"expected a port string, got {text!r}")
    pieces = text.split(".")
    if pieces[0] == PLATFORM:
        if len(pieces) != 2 or pieces[1] not in platform_ports:
            raise ValueError(f"unknown platform port {text!r} (ports: {', '.join(sorted(platform_ports))})")
        return Port(PLATFORM, pieces[1])
    if len(pieces) != 3 or not pieces[0].startswith("m") or not (pieces[0][1:].isascii() and pieces[0][1:].isdigit()):
        raise ValueError(f"malformed port {text!r} (expected m<k>.<active|passive>.<face> or platform.<port>)")
    mod = int(pieces[0][1:])
    if mod not in module_ids:
        raise ValueError(f"unknown module {mod} in port {text!r}")
    half, face = pieces[1], pieces[2]
    if half == "active":
        if face not in ACTIVE_FACES:
            raise ValueError(f"{text!r}: an active half has faces {', '.join(ACTIVE_FACES)}")
    elif half == "passive":
        if face not in PASSIVE_FACES:
            raise ValueError(f"{text!r}: a passive half has faces {', '.join(PASSIVE_FACES)}")
    else:
        raise ValueError(f"{text!r}: half must be 'active' or 'passive'")
    return Port(half_name(mod, half), face)


@dataclass(frozen=True)
class Dock:
    a: Port  # host
    b: Port  # guest
    twist: int = 0

    def involves(self, port: Port) -> bool:
        return port in (self.a, self.b)

    def __str__(self) -> str:
        return f"{self.a} <-> {self.b}"


@dataclass(frozen=True)
class Assembly:
    """The docking graph: modules, rigid dockings and the set of stowed (locked) modules."""

    modules: tuple[int, ...]
    docks: tuple[Dock, ...]
    stowed: frozenset = field(default_factory=frozenset)

    def dock(self, a: Port, b: Port, twist: int = 0) -> "Assembly":
        for d in self.docks:
            for port in (a, b):
                if d.involves(port):
                    raise TopologyError(f"face {port} is already in use ({d})")
        if a.part == b.part:
            raise TopologyError(f"cannot dock {a.part} to itself")
        return replace(self, docks=self.docks + (Dock(a, b, twist),))

    def undock(self, a: Port, b: Port) -> "Assembly":
        keep = tuple(d for d in self.docks if not (d.involves(a) and d.involves(b)))
        if len(keep) == len(self.docks):
            raise TopologyError(f"{a} and {b} are not docked")
        return replace(self, docks=keep)

    def stow(self, module: int) -> "Assembly":
        return replace(self, stowed=self.stowed | {module})

    def release(self, module: int) -> "Assembly":
        if module not in self.stowed:
            raise TopologyError(f"module {module} is not stowed")
        return replace(self, stowed=self.stowed - {module})

    def parts(self) -> list[str]:
        return [PLATFORM] + [half_name(m, h) for m in self.modules for h in ("active", "passive")]


@dataclass(frozen=True)
class Structure:
    """Bodies (clusters of parts) and hinges of an assembly, in the paper's numbering."""

    clusters: tuple[tuple[str, ...], ...]  # clusters[i] = parts of body B(i+1)
    hinges: tuple[tuple[int, int, int, bool], ...]  # (module, parent body, child body, parent holds active)

    def body_of(self, part: str) -> int:
        for i, c in enumerate(self.clusters):
            if part in c:
                return i
        raise KeyError(part)

    @property
    def inboard_list(self) -> tuple[int, ...]:
        """The paper's L (1-based; 0 = inertial space)."""
        L = [0] * len(self.clusters)
        for _, parent, child, _ in self.hinges:
            L[child] = parent + 1
        return tuple(L)


def structure(assembly: Assembly) -> Structure:
    parts = assembly.parts()
    root = {p: p for p in parts}

    def find(x):
        while root[x] != x:
            root[x] = root[root[x]]
            x = root[x]
        return x

    def union(a, b):
        root[find(a)] = find(b)

    for d in assembly.docks:
        union(d.a.part, d.b.part)
    for m in assembly.stowed:
        union(half_name(m, "active"), half_name(m, "passive"))
    groups: dict[str, list[str]] = {}
    for p in parts:
        groups.setdefault(find(p), []).append(p)
    cluster_of = {p: find(p) for p in parts}
    free = [m for m in sorted(assembly.modules) if m not in assembly.stowed]
    for m in free:
        if cluster_of[half_name(m, "active")] == cluster_of[half_name(m, "passive")]:
            raise TopologyError(f"closed kinematic loop through module {m}'s joint")
    base_key = cluster_of[PLATFORM]
    order = [base_key]
    placed = {base_key: 0}
    hinges = []
    remaining = list(free)
    while remaining:
        for m in remaining:
            ka, kp = cluster_of[half_name(m, "active")], cluster_of[half_name(m, "passive")]
            if ka in placed or kp in placed:
                break
        else:
            raise TopologyError(f"module {remaining[0]} is not connected to the platform")
        remaining.remove(m)
        parent_active = ka in placed
        parent_key, child_key = (ka, kp) if parent_active else (kp, ka)
        if child_key in placed:
            raise TopologyError(f"closed kinematic loop through module {m}'s joint")
        placed[child_key] = len(order)
        order.append(child_key)
        hinges.append((m, placed[parent_key], placed[child_key], parent_active))
    if len(order) != len(groups):
        loose = sorted(set(groups) - set(placed))
        raise TopologyError(f"parts {', '.join(sorted(groups[loose[0]]))} are not connected to the platform")
    return Structure(tuple(tuple(groups[k]) for k in order), tuple(hinges))


# ----------------------------------------------------------------------------------------------
# The paper's topology matrices (bodies B1..BN, hinges H1..HN; H1 is the virtual hinge of B1).


def incidence_matrix(L) -> np.ndarray:
    """S: S[i, j] = +1 if body i is the inboard body of hinge j, -1 if it is hinge j's outboard body."""
    N = len(L)
    S = np.zeros((N, N), dtype=int)
    for j in range(N):
        S[j, j] = -1
        if L[j] > 0:
            S[L[j] - 1, j] = 1
    return S


def path_matrix(L) -> np.ndarray:
    """T: T[j, i] = -1 if hinge j lies on the path from body i to inertial space, else 0."""
    N = len(L)
    T = np.zeros((N, N), dtype=int)
    for i in range(N):
        b = i + 1
        while b > 0:
            T[b - 1, i] = -1
            b = L[b - 1]
    return T


# ----------------------------------------------------------------------------------------------
# Ideal lattice configuration (integer bookkeeping)


@dataclass(frozen=True)
class LatticePose:
    R: np.ndarray  # integer orientation of the part frame
    cell: np.ndarray  # integer cell (module parts); platform: None

    def key(self):
        return (tuple(self.R.ravel()), None if self.cell is None else tuple(self.cell))


def lattice_poses(assembly: Assembly, steps: dict[int, int], platform_ports: dict) -> dict[str, LatticePose]:
    """Integer poses of every part for joint angles ``steps`` (multiples of 120 deg) per module.

    ``platform_ports``: port name -> (face label on the platform, integer cell of the docked module).
    Raises TopologyError when two dockings disagree (a loop of docks that does not close).
    """
    poses: dict[str, LatticePose] = {PLATFORM: LatticePose(np.eye(3, dtype=int), None)}
    edges: dict[str, list] = {p: [] for p in assembly.parts()}
    for d in assembly.docks:
        edges[d.a.part].append(("dock", d, d.a, d.b))
        edges[d.b.part].append(("dock", d, d.b, d.a))
    for m in assembly.modules:
        a, p = half_name(m, "active"), half_name(m, "passive")
        edges[a].append(("joint", m, a, p))
        edges[p].append(("joint", m, p, a))

    def place(kind, item, host, guest) -> LatticePose | None:
        if kind == "joint":
            J = joint_rotation(steps.get(item, 0))
            hp = poses[host]
            return LatticePose(hp.R @ (J if host.endswith("active") else J.T), hp.cell)
        d = item
        hp = poses[host.part]
        if guest.is_platform:
            return None
        twist = d.twist if host == d.a else None
        if host.is_platform:
            face, cell = platform_ports[host.face]
            R = docked_orientation(hp.R, face, guest.face, twist or 0)
            return LatticePose(R, np.asarray(cell, dtype=int))
        if twist is None:
            # reverse direction: the guest's pose is the one whose docking onto it reproduces the host
            for R in rotations():
                if np.array_equal(docked_orientation(R, guest.face, host.face, d.twist), hp.R):
                    return LatticePose(R, hp.cell + hp.R @ face_normal(host.face))
            raise TopologyError(f"docking {d} cannot be reversed")
        R = docked_orientation(hp.R, host.face, guest.face, twist)
        return LatticePose(R, hp.cell + hp.R @ face_normal(host.face))

    queue = [PLATFORM]
    while queue:
        cur = queue.pop(0)
        for kind, item, host, guest in edges[cur]:
            gname = guest if kind == "joint" else guest.part
            if gname == PLATFORM:
                continue
            new = place(kind, item, host, guest)
            if new is None:
                continue
            if gname in poses:
                if kind == "dock" and poses[gname].key() != new.key():
                    raise TopologyError(f"docking {item} does not fit: the faces are not adjacent on the lattice")
                continue
            poses[gname] = new
            queue.append(gname)
    missing = [p for p in assembly.parts() if p not in poses]
    if missing:
        raise TopologyError(f"{missing[0]} is not connected to the platform")
    return poses


def check_dock_fits(poses: dict[str, LatticePose], a: Port, b: Port, platform_ports: dict) -> int:
    """A docking event must join faces that are adjacent and opposed in the current lattice state.

    Returns the twist (quarter turns) the two parts have relative to each other, so that the docked
    assembly reproduces their current orientations.
    """
    if a.is_platform or b.is_platform:
        plat, half = (a, b) if a.is_platform else (b, a)
        face, cell = platform_ports[plat.face]
        n_world = -face_normal(face)
        hp = poses[half.part]
        if tuple(hp.cell) != tuple(cell) or tuple(hp.R @ face_normal(half.face)) != tuple(n_world):
            raise TopologyError(f"{half} is not against platform port {plat.face}")
        host_R, host_face, guest = poses[PLATFORM].R, face, half
        if not a.is_platform:
            raise TopologyError("list the platform port first (a = platform.<port>) when docking to the platform")
        return _twist_between(host_R, host_face, hp.R, guest.face)
    pa, pb = poses[a.part], poses[b.part]
    na, nb = pa.R @ face_normal(a.face), pb.R @ face_normal(b.face)
    if tuple(pb.cell - pa.cell) != tuple(na) or tuple(nb) != tuple(-na):
        raise TopologyError(f"faces {a} and {b} are not adjacent and opposed")
    return _twist_between(pa.R, a.face, pb.R, b.face)


def _twist_between(R_host, host_face: str, R_guest, guest_face: str) -> int:
    for t in range(4):
        if np.array_equal(docked_orientation(R_host, host_face, guest_face, t), R_guest):
            return t
    raise TopologyError(f"no docking twist joins {host_face} and {guest_face}")


# ----------------------------------------------------------------------------------------------
# Building the engine-neutral tree from the parts' current world poses


@dataclass(frozen=True)
class PartLibrary:
    """Mass properties of every part, each in its own frame."""

    props: dict  # part name -> MassProperties

    def __getitem__(self, name: str) -> MassProperties:
        return self.props[name]


def build_tree(
    assembly: Assembly,
    part_poses: dict[str, tuple[np.ndarray, np.ndarray]],
    library: PartLibrary,
    module_angles: dict[int, float],
    gravity=(0.0, 0.0, 0.0),
    label: str = "",
) -> tuple[MultibodyTree, TreeState]:
    """Tree whose zero configuration is the given world poses of the parts (float R, origin p).

    Returns the tree and a state at that configuration (zero velocities, q = 0).
    ``module_angles``: each module's absolute joint angle (rad) at this configuration.
    """
    st = structure(assembly)
    R_base = np.asarray(part_poses[PLATFORM][0], dtype=float)
    world_props = []
    for cluster in st.clusters:
        world_props.append(combine([library[p].transformed(*part_poses[p]) for p in cluster]))
    origins = [world_props[0].com]
    for m, _, child, _ in st.hinges:
        origins.append(np.asarray(part_poses[half_name(m, "active")][1], dtype=float))
    origins = np.array(origins)
    bodies = []
    for i, cluster in enumerate(st.clusters):
        wp = world_props[i]
        o = origins[i]
        parts = tuple(
            Part(p, R_base.T @ part_poses[p][0], R_base.T @ (np.asarray(part_poses[p][1]) - o)) for p in cluster
        )
        bodies.append(
            Body(
                name=f"B{i + 1}",
                mass=wp.mass,
                com=R_base.T @ (wp.com - o),
                inertia=R_base.T @ wp.inertia @ R_base,
                parts=parts,
            )
        )
    joints = []
    for m, parent, child, parent_active in st.hinges:
        R_half = np.asarray(part_poses[half_name(m, "active" if parent_active else "passive")][0], dtype=float)
        axis_world = R_half @ DIAGONAL * (1.0 if parent_active else -1.0)
        axis = R_base.T @ axis_world
        axis /= np.linalg.norm(axis)
        joints.append(
            Joint(
                name=joint_name(m),
                module=m,
                parent=parent,
                child=child,
                axis=axis,
                origin=R_base.T @ (origins[child] - origins[parent]),
                offset=float(module_angles.get(m, 0.0)),
            )
        )
    tree = MultibodyTree(tuple(bodies), tuple(joints), np.asarray(gravity, dtype=float), label)
    state = TreeState.at_rest(len(joints), position=origins[0], R=R_base)
    return tree, state


def part_world_poses(tree: MultibodyTree, R: np.ndarray, origin: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """World pose of every part, from the bodies' world frames."""
    out = {}
    for i, b in enumerate(tree.bodies):
        for part in b.parts:
            out[part.name] = (R[i] @ part.R, origin[i] + R[i] @ part.p)
    return out


def module_angle_from_poses(R_active: np.ndarray, R_passive: np.ndarray, near: float) -> float:
    """Signed joint angle of a module (rad) from its halves' world orientations, unwrapped near ``near``."""
    Rrel = R_active.T @ R_passive
    c = 0.5 * (np.trace(Rrel) - 1.0)
    u = DIAGONAL
    s = 0.5 * u @ np.array([Rrel[2, 1] - Rrel[1, 2], Rrel[0, 2] - Rrel[2, 0], Rrel[1, 0] - Rrel[0, 1]])
    angle = float(np.arctan2(s, c))
    return angle + 2 * np.pi * round((near - angle) / (2 * np.pi))
