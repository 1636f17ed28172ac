"""A URDF robot as a free-floating :class:`~harness.model.tree.MultibodyTree`.

:func:`load_urdf_robot` reads a URDF file (``xml.etree``) and builds the engine-neutral tree, so that
a user's own robot (an arm on a satellite, a flying arm, a humanoid in orbit) runs on every engine
like the modular robot does.

What is read:

* joints of type ``revolute`` and ``continuous`` (both a revolute tree joint), ``prismatic`` and
  ``fixed``; ``<origin xyz rpy>`` (fixed-axis roll-pitch-yaw, R = Rz(yaw) Ry(pitch) Rx(roll)),
  ``<axis xyz>`` (default (1, 0, 0), normalised; a zero axis is an error), ``<limit>`` (returned in
  the info, never enforced);
* links' ``<inertial>``: ``<origin xyz rpy>`` (the inertia is given in that frame and rotated into
  the link frame), ``<mass value>``, ``<inertia ixx ixy ixz iyy iyz izz>``; the ``<mesh>`` files of
  ``<visual>`` and ``<collision>`` (resolved, never needed: the tree has no geometry).

Bodies.  Links joined by ``fixed`` joints are merged exactly into one rigid body (masses, centres of
mass and inertias combined with the links' relative transforms); the body is named after its first
link (the one its moving joint, or the free root, attaches to), and the tree's joint names are the
URDF joint names.

Mass properties.  A link without ``<inertial>`` has no mass; a link whose ``<mass>`` is 0 with a zero
inertia is massless too; a negative mass, or a zero mass with a non-zero inertia, is an error.  A
link's inertia must be physically realisable: no negative principal moment and the triangle
inequality (each principal moment at most the sum of the other two, to ``TRIANGLE_RTOL`` of their
sum) -- a point mass (zero inertia) is allowed, e.g. a sensor frame merged into its parent.  Every
body of the tree, after merging, must then have a positive mass and a positive definite inertia
(the inverse dynamics and several engines need both on every body, and MuJoCo refuses inertias
that break the triangle inequality): a massless moving body is refused with an error naming its
link; merge it into a massive one with a fixed joint, or give it an ``<inertial>``.

Root.  The URDF root link floats freely (``platform=None``), or it is fixed to a platform: a uniform
box ``{"mass": kg, "size": [x, y, z] m, "mount": [x, y, z] m, "mount_rpy": [r, p, y] rad}`` whose frame
is at the box centre; ``mount`` and ``mount_rpy`` (optional, default 0) place the URDF root link's
frame in the platform frame.  The platform then belongs to the base body.

Frames.  The tree's zero configuration is the URDF zero configuration.  Every body frame has the
orientation of the base frame at q = 0 (the root link's frame, or the platform's): a URDF link whose
frame is rotated relative to its parent's (``rpy != 0``) is re-expressed, i.e. its mass properties
and the axes and anchors of the joints below it are expressed in the tree's body frame.  The base
frame's origin is the base body's centre of mass; a moving body's origin is its URDF joint frame
origin (which is on the joint axis).  ``info.link_frames[body][link] = (R, p)`` maps each merged
URDF link frame into its tree body frame: ``x_body = R @ x_link + p``.

Errors: every problem is one line naming the file and the element, e.g.
``robots/arm.urdf: joint 'elbow': type 'floating' inside the tree is not supported``, passed to
``fail`` (default: raise :class:`UrdfError`).  Meshes are never an error: the unresolved ones
(``package://`` not found under ``package_dirs``, a missing file) are collected as one warning string
in ``info.warnings``, malformed ``<mesh>`` elements as another.  Mimic joints are loaded as
independent joints (a warning says which).
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from harness.model.conventions import rpy_matrix
from harness.model.module import MassProperties, box_properties, combine
from harness.model.tree import Body, Joint, MultibodyTree

#: URDF joint types a tree can hold, and the tree joint kind each one becomes
MOVING_JOINTS = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
#: URDF joint types that need more than one coordinate (refused inside the tree)
MULTI_DOF_JOINTS = ("floating", "planar")
#: relative tolerance of the triangle inequality on the principal moments (CAD exports print
#: inertias to a few significant digits: a thin rod or disc lands a few ulps of those digits off)
TRIANGLE_RTOL = 1e-6
#: rounding allowance of the inertia checks, relative to the largest principal moment
INERTIA_RTOL = 1e-12
#: platform fields (see the module docstring)
PLATFORM_FIELDS = ("mass", "size", "mount", "mount_rpy")


class UrdfError(ValueError):
    """A URDF robot that cannot be loaded; the message names the file and the element."""


@dataclass(frozen=True)
class JointLimits:
    """A URDF joint's ``<limit>`` (rad or m, rad/s or m/s, N m or N); None where not given."""

    lower: float | None = None
    upper: float | None = None
    velocity: float | None = None
    effort: float | None = None


@dataclass(frozen=True)
class MeshRef:
    """A ``<mesh>`` of a link: its URI, the file it resolves to (None if not found), its scale and
    its pose in the link frame (``x_link = R @ x_mesh + p``)."""

    link: str
    role: str  # "visual" or "collision"
    uri: str
    path: str | None
    scale: np.ndarray
    R: np.ndarray
    p: np.ndarray


@dataclass(frozen=True)
class UrdfRobotInfo:
    """What the tree does not hold: URDF names, frames, limits, meshes and warnings.

    ``links[body]``: the URDF links merged into each body (its first link first);
    ``link_frames[body][link] = (R, p)``: the link frame in the tree body frame,
    ``x_body = R @ x_link + p``; ``joint_types[joint]``: the URDF type of every moving joint
    (``continuous`` stays distinguishable from ``revolute``); ``fixed_joints``: the merged ones;
    ``limits[joint]``: each moving joint's ``<limit>``, where given.
    """

    path: str
    robot_name: str
    root_link: str
    links: dict[str, tuple[str, ...]]
    link_frames: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]
    joint_types: dict[str, str]
    fixed_joints: tuple[str, ...]
    limits: dict[str, JointLimits]
    meshes: tuple[MeshRef, ...] = ()
    warnings: tuple[str, ...] = ()
    platform: MassProperties | None = None  # the platform box, in the base body frame

    def body_of_link(self, link: str) -> str:
        for body, names in self.links.items():
            if link in names:
                return body
        raise KeyError(link)


# ----------------------------------------------------------------------------------------------
# parsing


@dataclass
class _Link:
    name: str
    inertial: MassProperties | None  # in the link frame; None = massless
    meshes: list = field(default_factory=list)  # (role, uri, scale, R, p)


@dataclass
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    R: np.ndarray  # child link frame in the parent link frame at q = 0
    p: np.ndarray
    axis: np.ndarray  # unit, in the child link (joint) frame
    limits: JointLimits | None
    mimic: str | None


class _Reader:
    """Reports every problem as one line ``<file>: <element>: <message>`` through ``fail``."""

    def __init__(self, path: str, fail: Callable[[str], object] | None):
        self.path = path
        self._fail = fail

    def fail(self, element: str, message: str):
        text = f"{self.path}: {element}: {message}" if element else f"{self.path}: {message}"
        if self._fail is not None:
            self._fail(text)
        raise UrdfError(text)

    def numbers(self, element: str, node, attr: str, n: int, default=None) -> np.ndarray:
        text = node.get(attr) if node is not None else None
        if text is None:
            if default is None:
                self.fail(element, f"missing attribute {attr!r}")
            return np.array(default, dtype=float)
        try:
            values = [float(x) for x in text.split()]
        except ValueError:
            values = []
        if len(values) != n or not all(math.isfinite(v) for v in values):
            what = "a finite number" if n == 1 else f"{n} finite numbers"
            self.fail(element, f"{attr}={text!r} is not {what}")
        return np.array(values, dtype=float)

    def number(self, element: str, node, attr: str, default=None, optional: bool = False) -> float | None:
        if optional and (node is None or node.get(attr) is None):
            return None
        return float(self.numbers(element, node, attr, 1, None if default is None else [default])[0])

    def origin(self, element: str, node) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of an optional ``<origin xyz rpy>`` child of ``node`` (identity if absent)."""
        o = node.find("origin") if node is not None else None
        if o is None:
            return np.eye(3), np.zeros(3)
        p = self.numbers(f"{element} origin", o, "xyz", 3, default=[0.0, 0.0, 0.0])
        rpy = self.numbers(f"{element} origin", o, "rpy", 3, default=[0.0, 0.0, 0.0])
        return (rpy_matrix(rpy) if np.any(rpy) else np.eye(3)), p


def _inertial(r: _Reader, name: str, node) -> MassProperties | None:
    """A link's ``<inertial>`` in the link frame, validated; None for a massless link."""
    el = f"link {name!r}"
    inertial = node.find("inertial")
    if inertial is None:
        return None
    m_node = inertial.find("mass")
    if m_node is None:
        r.fail(f"{el} inertial", "missing <mass>")
    mass = r.number(f"{el} mass", m_node, "value")
    i_node = inertial.find("inertia")
    if i_node is None:
        r.fail(f"{el} inertial", "missing <inertia>")
    ixx, ixy, ixz, iyy, iyz, izz = (r.number(f"{el} inertia", i_node, k) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
    I = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if mass < 0:
        r.fail(f"{el} mass", f"mass {mass:g} kg must be positive")
    if mass == 0:
        if np.any(I):
            r.fail(f"{el} mass", "mass 0 kg with a non-zero inertia (a massless link has a zero inertia)")
        return None
    moments = np.linalg.eigvalsh(I)
    if moments[0] < -INERTIA_RTOL * abs(moments[2]):
        r.fail(f"{el} inertia", f"inertia is not positive definite: principal moments {_g(moments)} kg m^2")
    # eigvalsh sorts ascending: the largest moment is the only one that can break the inequality
    if moments[2] > (moments[0] + moments[1]) * (1.0 + TRIANGLE_RTOL) + INERTIA_RTOL * abs(moments[2]):
        r.fail(f"{el} inertia", f"principal moments {_g(moments)} kg m^2 violate the triangle inequality "
                                f"({moments[2]:.6g} > {moments[0]:.6g} + {moments[1]:.6g})")
    R, p = r.origin(el + " inertial", inertial)
    return MassProperties(mass, p, R @ I @ R.T)


def _g(values) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in values) + ")"


def _floats(text, n: int, default):
    """n finite floats from an attribute's text (the default when absent), None when malformed."""
    if text is None:
        return np.array(default, dtype=float)
    try:
        values = np.array([float(x) for x in text.split()], dtype=float)
    except ValueError:
        return None
    return values if values.size == n and np.all(np.isfinite(values)) else None


def _meshes(name: str, node, problems: list) -> list:
    """A link's ``<mesh>`` elements; a malformed one is a problem (a warning), never an error."""
    out = []
    for role in ("visual", "collision"):
        for geo in node.findall(role):
            mesh = geo.find("geometry/mesh")
            if mesh is None:
                continue
            uri = mesh.get("filename")
            scale = _floats(mesh.get("scale"), 3, [1.0, 1.0, 1.0])
            o = geo.find("origin")
            xyz = _floats(None if o is None else o.get("xyz"), 3, [0.0, 0.0, 0.0])
            rpy = _floats(None if o is None else o.get("rpy"), 3, [0.0, 0.0, 0.0])
            if not uri or scale is None or xyz is None or rpy is None:
                problems.append(f"link {name!r} {role} mesh {uri!r}: malformed filename, scale or origin")
                continue
            out.append((role, uri, scale, rpy_matrix(rpy) if np.any(rpy) else np.eye(3), xyz))
    return out


def _joint(r: _Reader, node, links: dict) -> _Joint:
    name = node.get("name")
    if not name:
        r.fail("joint", "a <joint> without a name")
    el = f"joint {name!r}"
    jtype = node.get("type")
    if jtype is None:
        r.fail(el, "missing attribute 'type'")
    if jtype in MULTI_DOF_JOINTS:
        r.fail(el, f"type {jtype!r} inside the tree is not supported (the root link floats freely already)")
    if jtype not in MOVING_JOINTS and jtype != "fixed":
        r.fail(el, f"unknown type {jtype!r} (expected revolute, continuous, prismatic or fixed)")
    ends = []
    for tag in ("parent", "child"):
        e = node.find(tag)
        link = e.get("link") if e is not None else None
        if not link:
            r.fail(el, f"missing <{tag} link=...>")
        if link not in links:
            r.fail(el, f"{tag} link {link!r} is not a link of the robot")
        ends.append(link)
    if ends[0] == ends[1]:
        r.fail(el, f"joins link {ends[0]!r} to itself")
    R, p = r.origin(el, node)
    axis = np.array([1.0, 0.0, 0.0])
    limits = None
    mimic = None
    if jtype in MOVING_JOINTS:
        axis = r.numbers(f"{el} axis", node.find("axis"), "xyz", 3, default=[1.0, 0.0, 0.0])
        norm = float(np.linalg.norm(axis))
        if not norm > 0:
            r.fail(f"{el} axis", "the axis is zero")
        axis = axis / norm
        lim = node.find("limit")
        if lim is not None:
            limits = JointLimits(*(r.number(f"{el} limit", lim, k, optional=True) for k in ("lower", "upper", "velocity", "effort")))
        m = node.find("mimic")
        if m is not None:
            mimic = m.get("joint") or "?"
    return _Joint(name, jtype, ends[0], ends[1], R, p, axis, limits, mimic)


def _parse(r: _Reader, path: Path, mesh_problems: list):
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        r.fail("", "no such file")
    except IsADirectoryError:
        r.fail("", "is a directory, not a URDF file")
    except ET.ParseError as exc:
        r.fail("", f"malformed XML: {exc}")
    except OSError as exc:
        r.fail("", f"cannot read the file: {exc.strerror or exc}")
    if root.tag != "robot":
        r.fail(f"<{root.tag}>", "the root element must be <robot>")
    links: dict[str, _Link] = {}
    for node in root.findall("link"):
        name = node.get("name")
        if not name:
            r.fail("link", "a <link> without a name")
        if name in links:
            r.fail(f"link {name!r}", "defined twice")
        links[name] = _Link(name, _inertial(r, name, node), _meshes(name, node, mesh_problems))
    if not links:
        r.fail("robot", "no <link>")
    joints: dict[str, _Joint] = {}
    for node in root.findall("joint"):
        j = _joint(r, node, links)
        if j.name in joints:
            r.fail(f"joint {j.name!r}", "defined twice")
        joints[j.name] = j
    return root.get("name") or path.stem, links, joints


def _structure(r: _Reader, links: dict, joints: dict):
    """Root link, the joint that carries each link, and the children of each link (file order)."""
    parent_joint: dict[str, _Joint] = {}
    children: dict[str, list[_Joint]] = {name: [] for name in links}
    for j in joints.values():
        if j.child in parent_joint:
            other = parent_joint[j.child].name
            r.fail(f"link {j.child!r}", f"has two parent joints ({other!r} and {j.name!r}): closed loops are not supported")
        parent_joint[j.child] = j
        children[j.parent].append(j)
    roots = [name for name in links if name not in parent_joint]
    if len(roots) > 1:
        shown = ", ".join(repr(x) for x in roots[:5]) + (", ..." if len(roots) > 5 else "")
        r.fail("robot", f"{len(roots)} root links ({shown}): a robot has one link without a parent joint")
    reached = {roots[0]} if roots else set()
    stack = list(roots)
    while stack:
        for j in children[stack.pop()]:
            reached.add(j.child)
            stack.append(j.child)
    if len(reached) < len(links):
        start = next(name for name in links if name not in reached)
        loop, link = [], start
        while parent_joint[link].name not in loop:
            loop.append(parent_joint[link].name)
            link = parent_joint[link].parent
        loop = loop[loop.index(parent_joint[link].name):]
        r.fail(f"joint {loop[0]!r}", f"joints {', '.join(repr(x) for x in loop)} form a closed loop: not supported")
    return roots[0], parent_joint, children


def _platform(r: _Reader, platform) -> tuple[MassProperties, np.ndarray, np.ndarray]:
    """Platform box (in its own frame) and the root link frame's pose in the platform frame."""
    if not isinstance(platform, dict):
        r.fail("platform", f"expected a table {{mass, size, mount}}, got {platform!r}")
    unknown = sorted(set(platform) - set(PLATFORM_FIELDS))
    if unknown:
        r.fail(f"platform.{unknown[0]}", f"unknown field (expected {', '.join(PLATFORM_FIELDS)})")

    def vector(key, default=None, positive=False):
        v = platform.get(key, default)
        if v is None:
            r.fail(f"platform.{key}", "missing required field")
        try:
            a = np.array(v, dtype=float)
        except (TypeError, ValueError):
            a = np.zeros(0)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or any(isinstance(x, bool) for x in np.ravel(v)):
            r.fail(f"platform.{key}", f"expected a list of 3 finite numbers, got {v!r}")
        if positive and not np.all(a > 0):
            r.fail(f"platform.{key}", f"every side must be positive, got {v!r}")
        return a

    mass = platform.get("mass")
    if isinstance(mass, bool) or not isinstance(mass, (int, float)) or not math.isfinite(mass) or not mass > 0:
        r.fail("platform.mass", f"expected a positive mass (kg), got {mass!r}")
    box = box_properties(float(mass), vector("size", positive=True))
    rpy = vector("mount_rpy", [0.0, 0.0, 0.0])
    return box, (rpy_matrix(rpy) if np.any(rpy) else np.eye(3)), vector("mount", [0.0, 0.0, 0.0])


def _resolve(uri: str, urdf_dir: Path, package_dirs: tuple[Path, ...]) -> Path | None:
    """File of a mesh URI: ``package://pkg/rest`` under a package directory (``dir/pkg/rest``, or
    ``dir/rest`` when ``dir`` is the package itself), ``file://`` paths, or paths relative to the URDF."""
    if uri.startswith("package://"):
        pkg, _, rest = uri[len("package://"):].partition("/")
        candidates = [d / pkg / rest for d in package_dirs] + [d / rest for d in package_dirs if d.name == pkg]
    elif uri.startswith("file://"):
        candidates = [Path(uri[len("file://"):])]
    elif "://" in uri:
        return None
    else:
        candidates = [urdf_dir / uri]
    return next((c for c in candidates if c.is_file()), None)


# ----------------------------------------------------------------------------------------------


def load_urdf_robot(path, package_dirs: Iterable = (), platform: dict | None = None,
                    fail: Callable[[str], object] | None = None) -> tuple[MultibodyTree, UrdfRobotInfo]:
    """Free-floating tree of the URDF robot at ``path`` (see the module docstring), and its info.

    ``package_dirs``: directories that hold the packages of ``package://`` mesh URIs (only meshes use
    them); ``platform``: ``None`` (the root link floats) or ``{mass, size, mount[, mount_rpy]}``;
    ``fail(message)``: called with a one-line message naming the file and element on bad input
    (default: raise :class:`UrdfError`).
    """
    path = Path(path)
    r = _Reader(str(path), fail)
    mesh_problems: list[str] = []
    robot_name, links, joints = _parse(r, path, mesh_problems)
    root, parent_joint, children = _structure(r, links, joints)

    # zero-configuration pose of every link frame in the base frame F (root link or platform frame)
    box = None
    R_root, p_root = np.eye(3), np.zeros(3)
    if platform is not None:
        box, R_root, p_root = _platform(r, platform)
    pose = {root: (R_root, p_root)}
    body_of = {root: 0}
    body_links: list[list[str]] = [[root]]
    moving: list[_Joint] = []  # moving joint of body k + 1
    order = []  # links in depth-first order
    stack = [root]
    while stack:  # depth first, children in file order: parents get smaller body indices
        link = stack.pop()
        for j in reversed(children[link]):
            stack.append(j.child)
        for j in children[link]:
            Rp, pp = pose[link]
            pose[j.child] = (Rp @ j.R, pp + Rp @ j.p)
        if link != root:
            j = parent_joint[link]
            if j.type == "fixed":
                body_of[link] = body_of[j.parent]
                body_links[body_of[link]].append(link)
            else:
                body_of[link] = len(body_links)
                body_links.append([link])
                moving.append(j)
        order.append(link)

    # bodies: merged mass properties in F; frame origins; bodies' frames parallel to F
    origins = []
    props = []
    for k, names in enumerate(body_links):
        parts = [links[n].inertial.transformed(*pose[n]) for n in names if links[n].inertial is not None]
        if k == 0 and box is not None:
            parts.append(box)
        if not parts:
            listed = ", ".join(repr(n) for n in names)
            if k == 0:
                r.fail(f"link {root!r}", f"the root body (links {listed}) has no mass: give a link an <inertial>, "
                                          "or mount the robot on a platform")
            r.fail(f"link {names[0]!r}", f"the body moved by joint {moving[k - 1].name!r} (links {listed}) has no "
                                         "mass: massless moving bodies are not supported")
        mp = combine(parts)
        moments = np.linalg.eigvalsh(0.5 * (mp.inertia + mp.inertia.T))
        if not moments[0] > INERTIA_RTOL * moments[2]:
            what = "root body" if k == 0 else f"body moved by joint {moving[k - 1].name!r}"
            r.fail(f"link {names[0]!r}", f"the {what} (links {', '.join(repr(n) for n in names)}) has an inertia that is "
                                         f"not positive definite: principal moments {_g(moments)} kg m^2")
        props.append(mp)
        origins.append(mp.com if k == 0 else pose[names[0]][1])
    bodies = []
    link_frames = {}
    for k, names in enumerate(body_links):
        o = origins[k]
        mp = props[k]
        bodies.append(Body(name=names[0], mass=float(mp.mass), com=mp.com - o, inertia=0.5 * (mp.inertia + mp.inertia.T)))
        link_frames[names[0]] = {n: (pose[n][0].copy(), pose[n][1] - o) for n in names}
    tree_joints = []
    for k, j in enumerate(moving):
        P = body_of[j.parent]
        R_child, p_child = pose[j.child]
        axis = R_child @ j.axis
        tree_joints.append(Joint(
            name=j.name, module=None, parent=P, child=k + 1, axis=axis / np.linalg.norm(axis),
            origin=p_child - origins[P], offset=0.0, kind=MOVING_JOINTS[j.type],
        ))
    tree = MultibodyTree(tuple(bodies), tuple(tree_joints), np.zeros(3), robot_name)

    # meshes (never an error) and warnings
    package_dirs = tuple(Path(d) for d in package_dirs)
    meshes, missing = [], []
    for name in order:
        for role, uri, scale, R, p in links[name].meshes:
            found = _resolve(uri, path.parent, package_dirs)
            meshes.append(MeshRef(name, role, uri, None if found is None else str(found), scale, R, p))
            if found is None:
                missing.append((name, uri))
    warnings = []
    if mesh_problems:
        warnings.append(f"{path}: {len(mesh_problems)} mesh elements skipped (first: {mesh_problems[0]})")
    if missing:
        warnings.append(f"{path}: {len(missing)} of {len(meshes)} mesh files not found (first: {missing[0][1]!r} of link "
                        f"{missing[0][0]!r}); meshes are not needed for the dynamics")
    mimics = [f"{j.name!r} (mimics {j.mimic!r})" for j in moving if j.mimic]
    if mimics:
        warnings.append(f"{path}: mimic joints {', '.join(mimics)} are loaded as independent joints")
    info = UrdfRobotInfo(
        path=str(path),
        robot_name=robot_name,
        root_link=root,
        links={names[0]: tuple(names) for names in body_links},
        link_frames=link_frames,
        joint_types={j.name: j.type for j in moving},
        fixed_joints=tuple(parent_joint[n].name for n in order[1:] if parent_joint[n].type == "fixed"),
        limits={j.name: j.limits for j in moving if j.limits is not None},
        meshes=tuple(meshes),
        warnings=tuple(warnings),
        platform=None if box is None else box.transformed(np.eye(3), -origins[0]),
    )
    return tree, info
