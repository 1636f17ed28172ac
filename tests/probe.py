"""Small trees for cross-checks: a 3-body probe and serial module chains.

The 3-body probe: an 800 kg base with 400/3 kg m^2 about each axis (a 1 m uniform cube), two 10 kg
links in a chain, each a uniform 1 m x 0.1 m x 0.1 m rod along its x axis with its centre of mass
0.5 m from its joint; joint 1 (axis (1,1,1)/sqrt(3)) at the centre of the base's +x face, joint 2
(axis z) at the far end of link 1; the joints turn by +120 deg and -120 deg in 10 s with 0.5 s of
uniform acceleration and deceleration.  Its expected values come from the momentum-map reference
engine and the engines under test (tests/test_pinocchio.py), never from constants written here.
"""
from __future__ import annotations

import numpy as np

from harness.model.conventions import joint_name
from harness.model.motion import JointMotion, Trapezoid
from harness.model.tree import Body, Joint, MultibodyTree

BASE_MASS = 800.0
BASE_INERTIA = 400.0 / 3.0  # 1 m uniform cube: m a^2 / 6
LINK_MASS = 10.0
AXIS_1 = np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)
AXIS_2 = np.array([0.0, 0.0, 1.0])
DELTA_DEG = (120.0, -120.0)
DURATION = 10.0
ACCEL_TIME = 0.5


def box_inertia(mass: float, size) -> np.ndarray:
    a, b, c = (float(s) for s in size)
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


LINK_SIZE = (1.0, 0.1, 0.1)  # m, along the link's x axis
ANCHOR_1 = (0.5, 0.0, 0.0)  # joint 1 in the base frame: the centre of the +x face
LINK_COM = (0.5, 0.0, 0.0)  # each link's centre of mass from its joint
ANCHOR_2 = (1.0, 0.0, 0.0)  # joint 2 in link 1's frame: its far end


def probe_tree(gravity=None) -> MultibodyTree:
    """The 3-body probe (base B1, links B2, B3; joints m1: B1->B2, m2: B2->B3)."""
    size, anchor1, com, anchor2 = LINK_SIZE, ANCHOR_1, LINK_COM, ANCHOR_2
    link_I = box_inertia(LINK_MASS, size)
    bodies = (
        Body("B1", BASE_MASS, np.zeros(3), BASE_INERTIA * np.eye(3)),
        Body("B2", LINK_MASS, np.array(com, float), link_I),
        Body("B3", LINK_MASS, np.array(com, float), link_I),
    )
    joints = (
        Joint(joint_name(1), 1, 0, 1, AXIS_1.copy(), np.array(anchor1, float)),
        Joint(joint_name(2), 2, 1, 2, AXIS_2.copy(), np.array(anchor2, float)),
    )
    return MultibodyTree(bodies, joints, np.zeros(3) if gravity is None else np.asarray(gravity, float), "probe")


def probe_motion(tree: MultibodyTree, accel_time: float = ACCEL_TIME, duration: float = DURATION, start: float = 0.0) -> JointMotion:
    profiles = {
        j.name: Trapezoid(start, duration, accel_time, float(np.radians(d))) for j, d in zip(tree.joints, DELTA_DEG)
    }
    return JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), profiles)


def serial_chain(n: int, module_mass: float = 1.5, offset: float = 0.15, base_mass: float = 800.0,
                 base_inertia: float = 192.0) -> MultibodyTree:
    """Base plus n module bodies in a serial chain (for cost benchmarks).

    Each body: ``module_mass`` kg, CoM half an offset from its joint, the inertia of a uniform cube of
    edge ``offset`` (module-like); joint origins ``offset`` along -y of the parent; axes alternate
    between the module diagonal (1,1,1)/sqrt(3) and z.
    """
    bodies = [Body("B1", base_mass, np.zeros(3), base_inertia * np.eye(3))]
    joints = []
    I = module_mass * offset * offset / 6.0 * np.eye(3)
    for k in range(1, n + 1):
        bodies.append(Body(f"B{k + 1}", module_mass, np.array([0.0, -0.5 * offset, 0.0]), I))
        axis = AXIS_1.copy() if k % 2 else AXIS_2.copy()
        origin = np.array([0.0, -offset, 0.0]) if k > 1 else np.array([0.0, -0.6 - 0.5 * offset, 0.0])
        joints.append(Joint(joint_name(k), k, k - 1, k, axis, origin))
    return MultibodyTree(tuple(bodies), tuple(joints), np.zeros(3), f"chain {n}")


def chain_motion(tree: MultibodyTree, duration: float = 1.0, accel_time: float = 0.25, start: float = 0.0) -> JointMotion:
    """Every joint moves by alternately +120 and -120 deg."""
    profiles = {
        j.name: Trapezoid(start, duration, accel_time, float(np.radians(120.0 if i % 2 == 0 else -120.0)))
        for i, j in enumerate(tree.joints)
    }
    return JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), profiles)
