"""Engine-neutral multibody tree: a static :class:`MultibodyTree` and a mutable :class:`TreeState`.

Pinocchio-style Model/Data split.  Frames:

* body 0 is the base (the paper's B1, which always contains the platform).  Its frame has its origin
  at the base body's centre of mass and the platform's orientation;
* joint ``j`` (0-based) is the joint whose child is body ``j + 1`` (regular labelling: the parent
  index is always smaller than the child index);
* a child body's frame has its origin at the joint anchor (the module centre, on the joint axis) and,
  at q = 0, the orientation of its parent's frame.  So at q = 0 every body frame is aligned with the
  base frame, and every joint axis is simply a unit vector (unaligned with the frame axes).

Joint kinds (``Joint.kind``):

* ``"revolute"`` (every module hinge): the child frame turns by ``q`` (rad) right-handedly about
  ``axis`` through ``origin``; its origin stays at ``origin`` in the parent frame;
* ``"prismatic"``: the child frame keeps its parent's orientation and its origin slides to
  ``origin + axis * q`` (q in m) in the parent frame.

The tree's zero configuration is the configuration it was built in (the harness rebuilds the tree at
every topology event from the bodies' current poses).  ``Joint.offset`` is the joint's absolute
position at the tree's zero (a module's absolute angle, rad; a prismatic joint's position, m), so the
joint position is ``offset + q``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from harness.model.conventions import matrix_to_quat, quat_to_matrix


@dataclass(frozen=True)
class Part:
    """A rigid part of a body: the platform or one module half, with its frame in the body frame."""

    name: str  # "platform" or "m<k>.active" / "m<k>.passive"
    R: np.ndarray  # part frame orientation in the body frame
    p: np.ndarray  # part frame origin (module centre / platform centre) in the body frame


@dataclass(frozen=True)
class Body:
    name: str  # "B<i>", the paper's numbering (B1 = base)
    mass: float
    com: np.ndarray  # centre of mass in the body frame
    inertia: np.ndarray  # about the CoM, in the body frame
    parts: tuple[Part, ...] = ()


#: the joint kinds a tree can hold (see the module docstring for their frame conventions)
JOINT_KINDS = ("revolute", "prismatic")


@dataclass(frozen=True)
class Joint:
    name: str  # "m<k>" for a module hinge; any unique name otherwise (e.g. a URDF joint's)
    module: int | None  # lattice module id, None for a joint that is not a module's
    parent: int  # body index
    child: int  # body index (= joint index + 1)
    axis: np.ndarray  # unit vector in the parent frame (rotation axis, or translation direction)
    origin: np.ndarray  # anchor in the parent frame = child frame origin at q = 0
    offset: float = 0.0  # joint position at q = 0: module angle (rad), or displacement (m)
    kind: str = "revolute"  # one of JOINT_KINDS

    @property
    def is_prismatic(self) -> bool:
        return self.kind == "prismatic"


@dataclass(frozen=True)
class MultibodyTree:
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    gravity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    label: str = ""

    def __post_init__(self):
        if len(self.joints) != len(self.bodies) - 1:
            raise ValueError("a tree has one joint per non-base body")
        for j, joint in enumerate(self.joints):
            if joint.child != j + 1 or not 0 <= joint.parent < joint.child:
                raise ValueError(f"joint {joint.name}: bodies must be regularly labelled")
            if abs(np.linalg.norm(joint.axis) - 1.0) > 1e-12:
                raise ValueError(f"joint {joint.name}: axis must be a unit vector")
            if joint.kind not in JOINT_KINDS:
                raise ValueError(f"joint {joint.name}: kind must be one of {', '.join(JOINT_KINDS)}, not {joint.kind!r}")
        names = [j.name for j in self.joints]
        if len(set(names)) != len(names):
            raise ValueError(f"joint names must be unique: {sorted({n for n in names if names.count(n) > 1})}")

    @property
    def n_bodies(self) -> int:
        return len(self.bodies)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def nv(self) -> int:
        return 6 + len(self.joints)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def body_names(self) -> list[str]:
        return [b.name for b in self.bodies]

    @property
    def parents(self) -> np.ndarray:
        """Paper's inboard list L (1-based, 0 = inertial space) for bodies B1..BN."""
        return np.array([0] + [j.parent + 1 for j in self.joints], dtype=int)

    @property
    def total_mass(self) -> float:
        return float(sum(b.mass for b in self.bodies))

    @property
    def prismatic(self) -> np.ndarray:
        """Boolean (n_joints,): which joints are prismatic."""
        return np.array([j.is_prismatic for j in self.joints], dtype=bool)

    @property
    def has_prismatic(self) -> bool:
        return any(j.is_prismatic for j in self.joints)

    def joint_index(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise KeyError(name)

    def module_angles(self, q: np.ndarray) -> dict[str, float]:
        """Absolute joint position ``offset + q`` by joint name (rad, or m for a prismatic joint)."""
        return {j.name: j.offset + float(qi) for j, qi in zip(self.joints, q)}


@dataclass
class TreeState:
    """Generalized state, world frame.

    ``base_position``: world position of the base frame origin (the base CoM);
    ``base_quat``: base orientation, (w, x, y, z); ``base_linear_velocity``: world velocity of the base
    frame origin; ``base_angular_velocity``: world angular velocity; ``q``, ``qd``: joint positions
    relative to the tree's zero (rad for a revolute joint, m for a prismatic one) and rates, in
    ``tree.joints`` order.
    """

    base_position: np.ndarray
    base_quat: np.ndarray
    base_linear_velocity: np.ndarray
    base_angular_velocity: np.ndarray
    q: np.ndarray
    qd: np.ndarray

    @property
    def base_rotation(self) -> np.ndarray:
        return quat_to_matrix(self.base_quat)

    @classmethod
    def at_rest(cls, n: int, position=None, R=None) -> "TreeState":
        return cls(
            np.zeros(3) if position is None else np.asarray(position, float),
            np.array([1.0, 0, 0, 0]) if R is None else matrix_to_quat(R),
            np.zeros(3),
            np.zeros(3),
            np.zeros(n),
            np.zeros(n),
        )

    def copy(self) -> "TreeState":
        return TreeState(*(np.array(a, dtype=float, copy=True) for a in (
            self.base_position, self.base_quat, self.base_linear_velocity, self.base_angular_velocity, self.q, self.qd)))

    def velocity_vector(self) -> np.ndarray:
        """[v_base (world), w_base (world), qd]."""
        return np.concatenate([self.base_linear_velocity, self.base_angular_velocity, self.qd])


@dataclass
class BodyStates:
    """World-frame states of every body of a tree at one instant (what adapters hand to metrics).

    ``R``: (N,3,3) body frame orientation; ``origin``: (N,3) body frame origin; ``com``: (N,3) centre of
    mass; ``v``: (N,3) CoM linear velocity; ``w``: (N,3) angular velocity.
    """

    R: np.ndarray
    origin: np.ndarray
    com: np.ndarray
    v: np.ndarray
    w: np.ndarray

    def is_finite(self) -> bool:
        """Every entry finite (one sum per array: a NaN or an infinity anywhere makes its sum non-finite)."""
        with np.errstate(invalid="ignore", over="ignore"):
            total = float(np.sum(self.R)) + float(np.sum(self.origin)) + float(np.sum(self.com)) \
                + float(np.sum(self.v)) + float(np.sum(self.w))
        return bool(np.isfinite(total))
