"""Generated missions for differential fuzzing: valid lattice scenarios drawn by Hypothesis.

:func:`missions` is a Hypothesis strategy of :class:`FuzzCase` objects, each a complete scenario file
(TOML text) that ``msr-harness run CASE.toml`` reads like any other.  A case is drawn on the integer
lattice with the library's own lattice model (:mod:`harness.model.lattice`,
:mod:`harness.model.topology`), the way :mod:`harness.mission.generate` builds its assemblies:

* the platform of the generated assemblies (800 kg, 1.2 m cube, deck cells x, y = 0..7 at z = 0);
  ports on any of its faces, one per root module;
* 1 to ``max_modules`` real modules (half the draws up to 8; 0.15 m, 1.5 kg, a few lighter), as a
  serial chain (each module docked to a free face of the one before) or a branched tree (docked to
  a free face of any module, or to a new platform port), each docking with a random face of the
  guest (active or passive half) and a random twist; cells are distinct and outside the platform;
  random initial joint angles (multiples of 120 deg), stowed (locked) modules and a small initial
  base velocity;
* 1 to ``max_stages`` stages, each with at most one group of events and a trapezoidal motion of
  one to ``max_moving`` joints by +-120 or +-240 deg (one stage in ten holds every joint).  Events
  are drawn from what the lattice state at the stage start allows: ``stow`` a free module,
  ``release`` a stowed one (when that leaves no kinematic loop), or ``dock`` two free faces that
  are adjacent and opposed (module to module, or a module face against the platform, which gets a
  port there) together with the ``undock`` that breaks the loop the docking closes (re-routing an
  arm as in the paper's stage 2; docking a stowed module and undocking it from its port, then
  releasing it, is the paper's stage-3 capture).

Every joint added to a stage's motion is kept only if the stage still ends with distinct cells
outside the platform and its sweep keeps every module centre at least half an edge from the
platform (the checks of :mod:`harness.mission.feasibility`, redone here so that almost every draw
is feasible); compiling the scenario remains the authority and rejects the rare remaining draw.

Stage timing stays inside the envelope the shipped tolerances were measured on (peak joint rate
and acceleration of the paper mission with 2 s stages, ``scenarios/tolerances.toml`` [short]):
a drawn duration is lengthened until the trapezoid's peak rate and acceleration fit
(:class:`GeneratorOptions`).  The sizes (modules, stages) are drawn first, so that shrinking one
leaves the other draws in place; shrinking goes towards one module on the deck, one stage, no
events, one joint turning +120 deg, the base at rest.
"""
from __future__ import annotations

import hashlib
import json
import math
from collections import defaultdict, deque
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from hypothesis import strategies as st

from harness.mission.generate import (
    EDGE,
    MODULE_MASS,
    PLATFORM_MASS,
    PLATFORM_SIZE,
    SPHERE_RADIUS,
    platform_centre,
)
from harness.model.conventions import DIAGONAL, axis_angle_matrix, joint_name
from harness.model.lattice import (
    ACTIVE_FACES,
    PASSIVE_FACES,
    docked_orientation,
    face_normal,
    face_of_normal,
    joint_rotation,
    rotations,
)
from harness.model.topology import (
    PLATFORM,
    Assembly,
    Dock,
    LatticePose,
    Port,
    TopologyError,
    check_dock_fits,
    half_name,
    structure,
)

#: the faces of a module, (half, face); the order is the shrinking order
MODULE_FACES = tuple((h, f) for h, faces in (("active", ACTIVE_FACES), ("passive", PASSIVE_FACES)) for f in faces)
PLATFORM_FACES = ("+z", "+x", "-x", "+y", "-y", "-z")
MOTION_ANGLES_DEG = (120, -120, 240, -240)
INITIAL_ANGLES_DEG = (0, 120, -120, 240)
LIGHT_MODULE_MASSES = (1.0, 0.5)
DURATIONS_S = (0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)
RAMP_FRACTIONS = (0.25, 0.1, 0.2, 0.3, 0.4, 0.5)
EVENT_KINDS = ("none", "dock", "release", "stow")
SPEED_UNIT = 0.01  # m/s and rad/s per step of the drawn initial base velocity
FALLBACK_JOINTS = 5

#: platform centre and half size in lattice cells (edge units)
PLATFORM_CENTRE_CELLS = platform_centre(EDGE) / EDGE
PLATFORM_HALF_CELLS = np.asarray(PLATFORM_SIZE) / EDGE / 2


@dataclass(frozen=True)
class GeneratorOptions:
    """What the generator draws.  ``max_joint_rate_deg_s`` and ``max_joint_accel_deg_s2`` bound the
    trapezoids: the defaults are the paper mission's with 2 s stages and 0.5 s ramps (240 deg:
    160 deg/s, 320 deg/s^2), the motion the first-order engines' tolerances were set for."""

    max_modules: int = 40
    max_stages: int = 3
    max_moving: int = 6  # joints moving in one stage
    max_joint_rate_deg_s: float = 160.0
    max_joint_accel_deg_s2: float = 320.0
    dt: float = 1e-3  # s, the shipped tolerances' time step
    output_rate_hz: float = 100.0

    def __post_init__(self):
        for name in ("max_modules", "max_stages", "max_moving"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be at least 1, got {getattr(self, name)}")
        for name in ("max_joint_rate_deg_s", "max_joint_accel_deg_s2", "dt", "output_rate_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")

    def stage_timing(self, angle_deg: float, duration: float, fraction: float) -> tuple[float, float]:
        """(duration, accel_time) of a trapezoid turning ``angle_deg``: ``duration`` lengthened (in
        0.05 s steps) until its peak rate and acceleration fit the envelope."""
        a = abs(angle_deg)
        if a > 0:
            need = max(a / (self.max_joint_rate_deg_s * (1 - fraction)),
                       math.sqrt(a / (self.max_joint_accel_deg_s2 * fraction * (1 - fraction))))
            duration = max(duration, math.ceil(need / 0.05 - 1e-9) * 0.05)
        duration = round(duration, 6)
        return duration, round(fraction * duration, 6)


@dataclass(frozen=True)
class FuzzCase:
    """One generated mission: its scenario text and its size."""

    case_id: str  # hash of the scenario text (12 hex digits)
    toml: str
    kind: str  # chain | tree
    modules: int
    stages: int
    events: int
    moving: int  # joint motions over all stages
    stowed: int

    @property
    def size_key(self) -> tuple:
        """Smaller is simpler (used to keep the smallest case of a finding)."""
        return (self.modules, self.stages, self.events, self.moving, len(self.toml))

    def describe(self) -> str:
        ev = f", {self.events} event{'s' if self.events != 1 else ''}" if self.events else ""
        return f"{self.kind} of {self.modules} module{'s' if self.modules != 1 else ''}, {self.stages} stage{'s' if self.stages != 1 else ''}{ev}"


# ---------------------------------------------------------------------------------------------- lattice


def inside_platform(cell) -> bool:
    """A module centred in ``cell`` would overlap the platform."""
    return bool(np.all(np.abs(np.asarray(cell, float) - PLATFORM_CENTRE_CELLS) < PLATFORM_HALF_CELLS + 0.5 - 1e-9))


def port_cell_fits(face: str, cell) -> bool:
    """``cell`` touches the platform's ``face`` within its extent (the scenario parser's rule)."""
    n = face_normal(face)
    axis = int(np.argmax(np.abs(n)))
    off = np.asarray(cell, float) - PLATFORM_CENTRE_CELLS
    if abs(off[axis] * n[axis] - (PLATFORM_HALF_CELLS[axis] + 0.5)) > 1e-9:
        return False
    return all(abs(off[i]) <= PLATFORM_HALF_CELLS[i] - 0.5 + 1e-12 for i in range(3) if i != axis)


def _port_cells(face: str) -> list[tuple[int, int, int]]:
    n = face_normal(face)
    axis = int(np.argmax(np.abs(n)))
    lo = np.ceil(PLATFORM_CENTRE_CELLS - PLATFORM_HALF_CELLS + 0.5).astype(int)
    hi = np.floor(PLATFORM_CENTRE_CELLS + PLATFORM_HALF_CELLS - 0.5).astype(int)
    fixed = int(round(PLATFORM_CENTRE_CELLS[axis] + n[axis] * (PLATFORM_HALF_CELLS[axis] + 0.5)))
    others = [i for i in range(3) if i != axis]
    out = []
    for u in range(lo[others[0]], hi[others[0]] + 1):
        for v in range(lo[others[1]], hi[others[1]] + 1):
            c = [0, 0, 0]
            c[axis], c[others[0]], c[others[1]] = fixed, u, v
            out.append(tuple(c))
    return out


PORT_CELLS = {f: _port_cells(f) for f in PLATFORM_FACES}


@lru_cache(maxsize=None)
def _docked(host_R: tuple, host_face: str, guest_face: str, twist: int) -> tuple:
    return tuple(docked_orientation(np.array(host_R, dtype=int).reshape(3, 3), host_face, guest_face, twist).ravel())


@lru_cache(maxsize=None)
def _host_of(guest_R: tuple, guest_face: str, host_face: str, twist: int) -> tuple:
    """The host orientation whose docking reproduces ``guest_R`` (a docking walked from its guest)."""
    for R in rotations():
        if _docked(tuple(R.ravel()), host_face, guest_face, twist) == guest_R:
            return tuple(R.ravel())
    raise TopologyError(f"a docking {host_face} <- {guest_face} (twist {twist}) cannot be reversed")


def poses_of(assembly: Assembly, steps: dict, ports: dict) -> dict[str, LatticePose]:
    """Integer poses of every part, as :func:`harness.model.topology.lattice_poses` places them, for
    an assembly whose dockings are consistent (every one drawn here is); memoised orientations."""
    key = {PLATFORM: tuple(np.eye(3, dtype=int).ravel())}
    cell = {}
    edges = defaultdict(list)
    for d in assembly.docks:
        edges[d.a.part].append((d, True))
        edges[d.b.part].append((d, False))
    todo = deque([PLATFORM])
    while todo:
        cur = todo.popleft()
        if cur != PLATFORM:
            m = int(cur.split(".")[0][1:])
            other = half_name(m, "passive" if cur.endswith("active") else "active")
            if other not in key:
                J = joint_rotation(steps.get(m, 0))
                R = np.array(key[cur], dtype=int).reshape(3, 3) @ (J if cur.endswith("active") else J.T)
                key[other], cell[other] = tuple(R.ravel()), cell[cur]
                todo.append(other)
        for d, from_host in edges[cur]:
            host, guest = (d.a, d.b) if from_host else (d.b, d.a)
            if guest.part in key or guest.part == PLATFORM:
                continue
            if host.part == PLATFORM:
                face, c = ports[host.face]
                key[guest.part] = _docked(key[PLATFORM], face, guest.face, d.twist if from_host else 0)
                cell[guest.part] = np.asarray(c, dtype=int)
            else:
                hR = np.array(key[host.part], dtype=int).reshape(3, 3)
                key[guest.part] = (_docked(key[host.part], host.face, guest.face, d.twist) if from_host
                                   else _host_of(key[host.part], host.face, guest.face, d.twist))
                cell[guest.part] = cell[host.part] + hR @ face_normal(host.face)
            todo.append(guest.part)
    missing = [p for p in assembly.parts() if p not in key]
    if missing:
        raise TopologyError(f"{missing[0]} is not connected to the platform")
    out = {PLATFORM: LatticePose(np.eye(3, dtype=int), None)}
    for p, k in key.items():
        if p != PLATFORM:
            out[p] = LatticePose(np.array(k, dtype=int).reshape(3, 3), cell[p])
    return out


def _cells(poses, modules) -> dict[int, tuple]:
    return {m: tuple(int(v) for v in poses[half_name(m, "active")].cell) for m in modules}


def _used_ports(assembly: Assembly) -> set:
    return {p for d in assembly.docks for p in (d.a, d.b)}


def _face_towards(poses, m: int, normal) -> Port:
    """The face of module ``m`` whose outward normal is ``normal`` (a module's six faces point in the
    six directions at every lattice joint angle)."""
    for half, face in MODULE_FACES:
        part = half_name(m, half)
        if np.array_equal(poses[part].R @ face_normal(face), normal):
            return Port(part, face)
    raise TopologyError(f"module {m} has no face towards {tuple(normal)}")


def end_state_fits(assembly: Assembly, steps: dict, ports: dict) -> bool:
    """Distinct cells, none overlapping the platform, for joint ``steps``."""
    try:
        cells = _cells(poses_of(assembly, steps, ports), assembly.modules)
    except TopologyError:
        return False
    return len(set(cells.values())) == len(cells) and not any(inside_platform(c) for c in cells.values())


def sweep_clears_platform(assembly: Assembly, start_poses: dict, motion_deg: dict, samples: int = 24) -> bool:
    """During a stage turning joints by ``motion_deg`` (module -> deg) together from ``start_poses``,
    every module centre stays at least half an edge from the platform (sampled as the feasibility
    check samples it)."""
    moving = {m: d for m, d in motion_deg.items() if d}
    if not moving:
        return True
    s = structure(assembly)
    modules = sorted(assembly.modules)
    index = {m: i for i, m in enumerate(modules)}
    body_of = {p: b for b, parts in enumerate(s.clusters) for p in parts}
    children = defaultdict(list)
    for _, parent, child, _ in s.hinges:
        children[parent].append(child)

    def subtree(b: int) -> set:
        out, todo = set(), [b]
        while todo:
            x = todo.pop()
            out.add(x)
            todo.extend(children[x])
        return out

    hinges = []
    for m, _, child, parent_active in s.hinges:
        if m in moving:
            bodies = subtree(child)
            mask = np.array([body_of[half_name(k, "active")] in bodies for k in modules])
            side = half_name(m, "active" if parent_active else "passive")
            hinges.append((m, side, 1.0 if parent_active else -1.0, mask, bodies))
    centres0 = np.array([start_poses[half_name(k, "active")].cell for k in modules], dtype=float)
    R0 = {side: start_poses[side].R.astype(float) for _, side, _, _, _ in hinges}
    for frac in np.linspace(0.0, 1.0, samples + 1)[1:-1]:
        C = centres0.copy()
        R = dict(R0)
        for i, (m, side, sign, mask, bodies) in enumerate(hinges):
            Q = axis_angle_matrix(R[side] @ DIAGONAL * sign, math.radians(frac * moving[m]))
            pivot = C[index[m]].copy()
            C[mask] = pivot + (C[mask] - pivot) @ Q.T
            for _, later_side, _, _, _ in hinges[i + 1:]:
                if body_of[later_side] in bodies:
                    R[later_side] = Q @ R[later_side]
        gap = np.abs(C - PLATFORM_CENTRE_CELLS) - PLATFORM_HALF_CELLS
        dist = np.linalg.norm(np.maximum(gap, 0.0), axis=1)
        if np.any(np.all(gap < 0, axis=1) | (dist < 0.5 - 1e-9 / EDGE)):
            return False
    return True


def _part_path(assembly: Assembly, a: str, b: str) -> list[tuple]:
    """Edges on the path from part ``a`` to part ``b``: ("dock", Dock) or ("joint", module, free)."""
    adj = defaultdict(list)
    for d in assembly.docks:
        adj[d.a.part].append((d.b.part, ("dock", d)))
        adj[d.b.part].append((d.a.part, ("dock", d)))
    for m in assembly.modules:
        edge = ("joint", m, m not in assembly.stowed)
        adj[half_name(m, "active")].append((half_name(m, "passive"), edge))
        adj[half_name(m, "passive")].append((half_name(m, "active"), edge))
    back = {a: None}
    todo = deque([a])
    while todo:
        x = todo.popleft()
        if x == b:
            break
        for y, edge in adj[x]:
            if y not in back:
                back[y] = (x, edge)
                todo.append(y)
    if b not in back:
        return []
    path, x = [], b
    while back[x] is not None:
        x, edge = back[x]
        path.append(edge)
    return path[::-1]


def dock_candidates(assembly: Assembly, poses: dict, ports: dict) -> list[tuple[Port, Port, tuple | None]]:
    """Free faces that are adjacent and opposed now: (a, b, new port (face, cell) or None), module
    pairs once each (lower module first), a platform port first."""
    used = _used_ports(assembly)
    cells = _cells(poses, assembly.modules)
    at = {c: m for m, c in cells.items()}
    port_at = {(face, tuple(cell)): name for name, (face, cell) in ports.items()}
    out = []
    for m in sorted(assembly.modules):
        c = np.array(cells[m])
        for half, face in MODULE_FACES:
            port = Port(half_name(m, half), face)
            if port in used:
                continue
            n = poses[port.part].R @ face_normal(face)
            nb = tuple(int(v) for v in c + n)
            if nb in at:
                j = at[nb]
                if j < m:
                    continue
                other = _face_towards(poses, j, -n)
                if other not in used:
                    out.append((port, other, None))
            elif inside_platform(nb):
                pface = face_of_normal(-n)
                if not port_cell_fits(pface, cells[m]):
                    continue
                name = port_at.get((pface, cells[m]))
                if name is not None and Port(PLATFORM, name) in used:
                    continue
                out.append((Port(PLATFORM, name or ""), port, None if name else (pface, cells[m])))
    return out


# ---------------------------------------------------------------------------------------------- drafting


@dataclass
class _Draft:
    """A mission being drawn: platform ports, the initial assembly and the stages."""

    ports: dict  # name -> (face, cell)
    modules: list
    docks: list
    stowed: set
    angles_deg: dict  # module -> initial angle
    masses: dict  # module -> mass (only the lighter ones)
    base_velocity: tuple
    base_angular_velocity: tuple
    stages: list  # dicts: duration, accel_time, events (list of dicts), motion (module -> deg)

    def new_port(self, face: str, cell) -> str:
        name = f"p{len(self.ports) + 1}"
        self.ports[name] = (face, tuple(int(v) for v in cell))
        return name


def _draw_assembly(draw, opts: GeneratorOptions, n_target: int, kind: str) -> _Draft:
    draft = _Draft({}, [], [], set(), {}, {}, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), [])
    R: dict[str, np.ndarray] = {}
    cell_of: dict[int, tuple] = {}
    occupied: dict[tuple, int] = {}
    used: set = set()
    for k in range(1, n_target + 1):
        host = None
        if k == 1 or (kind == "tree" and draw(st.integers(0, 7)) == 7):
            face = draw(st.sampled_from(PLATFORM_FACES))
            free = [c for c in PORT_CELLS[face] if c not in occupied]
            if free:
                cell = free[draw(st.integers(0, len(free) - 1))]
                host = (None, face, np.eye(3, dtype=int), cell)
        if host is None:
            hosts = []
            for m in ([k - 1] if kind == "chain" else draft.modules):
                for half, face in MODULE_FACES:
                    port = Port(half_name(m, half), face)
                    if port in used:
                        continue
                    nb = tuple(int(v) for v in np.array(cell_of[m]) + R[port.part] @ face_normal(face))
                    if nb not in occupied and not inside_platform(nb):
                        hosts.append((port, face, R[port.part], nb))
            if not hosts and kind == "chain":  # the chain is boxed in: grow from any module instead
                for m in draft.modules:
                    for half, face in MODULE_FACES:
                        port = Port(half_name(m, half), face)
                        nb = tuple(int(v) for v in np.array(cell_of[m]) + R[port.part] @ face_normal(face))
                        if port not in used and nb not in occupied and not inside_platform(nb):
                            hosts.append((port, face, R[port.part], nb))
            if not hosts:
                break
            host = hosts[draw(st.integers(0, len(hosts) - 1))]
        host_port, host_face, host_R, cell = host
        half, gface = draw(st.sampled_from(MODULE_FACES))
        twist = draw(st.integers(0, 3))
        angle = draw(st.sampled_from(INITIAL_ANGLES_DEG))
        if host_port is None:
            host_port = Port(PLATFORM, draft.new_port(host_face, cell))
        guest = Port(half_name(k, half), gface)
        Rg = docked_orientation(host_R, host_face, gface, twist)
        J = joint_rotation(angle // 120)
        other = half_name(k, "passive" if half == "active" else "active")
        R[guest.part] = Rg
        R[other] = Rg @ J if half == "active" else Rg @ J.T
        cell_of[k] = cell
        occupied[cell] = k
        used |= {host_port, guest}
        draft.modules.append(k)
        draft.docks.append(Dock(host_port, guest, twist))
        if angle:
            draft.angles_deg[k] = angle
    n = len(draft.modules)
    draft.stowed = set(draw(st.lists(st.integers(1, n), max_size=min(3, n), unique=True)))
    lighter = draw(st.lists(st.tuples(st.integers(1, n), st.sampled_from(LIGHT_MODULE_MASSES)), max_size=min(3, n),
                            unique_by=lambda t: t[0]))
    draft.masses = dict(lighter)
    speed = st.tuples(st.integers(-2, 2), st.integers(-2, 2), st.integers(-2, 2))
    draft.base_velocity = tuple(SPEED_UNIT * v for v in draw(speed))
    draft.base_angular_velocity = tuple(SPEED_UNIT * v for v in draw(speed))
    return draft


def _assembly(draft: _Draft) -> Assembly:
    return Assembly(tuple(draft.modules), tuple(draft.docks), frozenset(draft.stowed))


def _steps(draft: _Draft) -> dict:
    return {m: draft.angles_deg.get(m, 0) // 120 for m in draft.modules}


def _draw_events(draw, assembly: Assembly, poses: dict, draft: _Draft) -> tuple[Assembly, list[dict]]:
    kind = draw(st.sampled_from(EVENT_KINDS))
    events: list[dict] = []
    if kind == "stow":
        free = [m for m in sorted(assembly.modules) if m not in assembly.stowed]
        if free:
            m = free[draw(st.integers(0, len(free) - 1))]
            assembly = assembly.stow(m)
            events.append({"action": "stow", "module": m})
    elif kind == "release":
        assembly, ev = _draw_release(draw, assembly)
        events += ev
    elif kind == "dock":
        cands = dock_candidates(assembly, poses, draft.ports)
        if cands:
            a, b, new = cands[draw(st.integers(0, len(cands) - 1))]
            path = _part_path(assembly, a.part, b.part)
            loop_joints = [e for e in path if e[0] == "joint" and e[2]]
            options = [e[1] for e in path if e[0] == "dock"] if loop_joints else []
            undock = options[draw(st.integers(0, len(options) - 1))] if options else None
            if new is not None:
                a = Port(PLATFORM, draft.new_port(*new))
            try:
                trial = assembly.dock(a, b, check_dock_fits(poses, a, b, draft.ports))
                if undock is not None:
                    trial = trial.undock(undock.a, undock.b)
                structure(trial)
            except TopologyError:
                trial = None
            if trial is not None:
                assembly = trial
                events.append({"action": "dock", "a": str(a), "b": str(b)})
                if undock is not None:
                    events.append({"action": "undock", "a": str(undock.a), "b": str(undock.b)})
                if draw(st.booleans()):
                    assembly, ev = _draw_release(draw, assembly)
                    events += ev
    return assembly, events


def _draw_release(draw, assembly: Assembly) -> tuple[Assembly, list[dict]]:
    options = []
    for m in sorted(assembly.stowed):
        try:
            structure(assembly.release(m))
            options.append(m)
        except TopologyError:
            pass
    if not options:
        return assembly, []
    m = options[draw(st.integers(0, len(options) - 1))]
    return assembly.release(m), [{"action": "release", "module": m}]


def _draw_stages(draw, draft: _Draft, opts: GeneratorOptions, n_stages: int) -> None:
    assembly = _assembly(draft)
    steps = _steps(draft)
    for _ in range(n_stages):
        poses = poses_of(assembly, steps, draft.ports)
        assembly, events = _draw_events(draw, assembly, poses, draft)
        free = [m for m in sorted(assembly.modules) if m not in assembly.stowed]
        motion: dict[int, int] = {}
        still = draw(st.integers(0, 9)) == 9  # one stage in ten holds every joint
        if free and not still:
            wanted = draw(st.lists(st.tuples(st.integers(0, len(free) - 1), st.sampled_from(MOTION_ANGLES_DEG)),
                                   min_size=1, max_size=min(opts.max_moving, len(free)), unique_by=lambda t: t[0]))
            # when none of the drawn joints can turn, the outermost free joints are tried at +120 deg
            fallback = [(free.index(m), 120) for m in free[::-1][:FALLBACK_JOINTS] if m not in {free[i] for i, _ in wanted}]
            start = poses_of(assembly, steps, draft.ports)
            for i, deg in wanted + fallback:
                if motion and (i, deg) in fallback:
                    break
                trial = {**motion, free[i]: deg}
                trial_steps = {m: s + trial.get(m, 0) // 120 for m, s in steps.items()}
                if end_state_fits(assembly, trial_steps, draft.ports) and sweep_clears_platform(assembly, start, trial):
                    motion = trial
        duration = draw(st.sampled_from(DURATIONS_S))
        fraction = draw(st.sampled_from(RAMP_FRACTIONS))
        peak = max((abs(d) for d in motion.values()), default=0)
        duration, accel = opts.stage_timing(peak, duration, fraction)
        for m, d in motion.items():
            steps[m] += d // 120
        draft.stages.append({"duration": duration, "accel_time": accel, "events": events, "motion": motion})


# ---------------------------------------------------------------------------------------------- TOML


def _v(x) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return repr(float(x))
    if isinstance(x, str):
        return json.dumps(x)
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_v(i) for i in x) + "]"
    if isinstance(x, dict):
        return "{ " + ", ".join(f"{k} = {_v(i)}" for k, i in x.items()) + " }"
    raise TypeError(type(x))


def render_toml(draft: _Draft, kind: str, opts: GeneratorOptions) -> tuple[str, str]:
    """(case id, scenario text) of a draft; the id hashes the text below the name."""
    body = ["", "[module]", f"edge = {EDGE!r}", f"sphere_radius = {SPHERE_RADIUS!r}", f"mass = {MODULE_MASS!r}", "",
            "[modules]", f"count = {len(draft.modules)}"]
    body += [f"{joint_name(m)} = {{ mass = {draft.masses[m]!r} }}" for m in sorted(draft.masses)]
    centre = [round(float(c), 12) for c in platform_centre(EDGE)]
    body += ["", "[platform]", f"mass = {PLATFORM_MASS!r}", f"size = {_v([float(s) for s in PLATFORM_SIZE])}",
             f"centre = {_v(centre)}", "", "[platform.ports]"]
    body += [f"{name} = {{ face = {json.dumps(face)}, cell = {_v(list(cell))} }}" for name, (face, cell) in draft.ports.items()]
    body += ["", "[initial]"]
    if draft.stowed:
        body.append(f"stowed = {_v(sorted(draft.stowed))}")
    if draft.angles_deg:
        body.append("angles_deg = " + _v({joint_name(m): a for m, a in sorted(draft.angles_deg.items())}))
    if any(draft.base_velocity):
        body.append(f"base_velocity = {_v([float(v) for v in draft.base_velocity])}")
    if any(draft.base_angular_velocity):
        body.append(f"base_angular_velocity = {_v([float(v) for v in draft.base_angular_velocity])}")
    body.append("docks = [")
    body += [f"  {{ a = {json.dumps(str(d.a))}, b = {json.dumps(str(d.b))}, twist = {d.twist} }}," for d in draft.docks]
    body.append("]")
    for k, s in enumerate(draft.stages, start=1):
        body += ["", "[[stages]]", f"name = \"stage {k}\"", f"duration = {s['duration']!r}", f"accel_time = {s['accel_time']!r}"]
        if s["events"]:
            body.append("events = [")
            body += [f"  {_v(e)}," for e in s["events"]]
            body.append("]")
        body.append("motion = " + (_v({joint_name(m): d for m, d in s["motion"].items()}) if s["motion"] else "{}"))
    text = "\n".join(body) + "\n"
    case_id = hashlib.sha256(text.encode()).hexdigest()[:12]
    n = len(draft.modules)
    head = ["# generated by msr-harness fuzz", "[scenario]", f"name = \"fuzz-{case_id}\"",
            f"description = \"generated {kind} of {n} module{'s' if n != 1 else ''}, {len(draft.stages)} stage(s)\"",
            "gravity = [0.0, 0.0, 0.0]", f"output_rate_hz = {float(opts.output_rate_hz)!r}", f"dt = {float(opts.dt)!r}"]
    return case_id, "\n".join(head) + "\n" + text


@st.composite
def _missions(draw, opts: GeneratorOptions) -> FuzzCase:
    # the sizes first, the details after: shrinking a size then leaves the other draws in place
    # half the draws small (cheap to run, and where a shrink ends anyway), half over the whole range
    n_modules = draw(st.one_of(st.integers(1, min(8, opts.max_modules)), st.integers(1, opts.max_modules)))
    n_stages = draw(st.integers(1, opts.max_stages))
    kind = draw(st.sampled_from(("chain", "tree")))
    draft = _draw_assembly(draw, opts, n_modules, kind)
    _draw_stages(draw, draft, opts, n_stages)
    case_id, text = render_toml(draft, kind, opts)
    return FuzzCase(case_id, text, kind, len(draft.modules), len(draft.stages),
                    sum(len(s["events"]) for s in draft.stages), sum(len(s["motion"]) for s in draft.stages),
                    len(draft.stowed))


def missions(options: GeneratorOptions | None = None) -> st.SearchStrategy[FuzzCase]:
    """Generated missions (see the module docstring)."""
    return _missions(options or GeneratorOptions())
