"""Small trees for cross-checks and benchmarks: the issue's 3-body probe and serial module chains.

The 3-body probe (the issue's cross-engine check): an 800 kg base with 400/3 kg m^2 about each axis
(a 1 m uniform cube), two 10 kg links in a chain, joint axes (1,1,1)/sqrt(3) (base -> link 1) and z
(link 1 -> link 2), moved by +120 deg and -120 deg in 10 s.  The issue quotes a base attitude of
5.2921064 deg at t = 10 s and joint torques of 1.6990045 / 0.2233597 N m at t = 0.25 s.

THE ISSUE DOES NOT GIVE THE LINK GEOMETRY, nor the acceleration time.  The geometry encoded here is
a guess (the most natural one tried, see ``PROBE_GEOMETRIES``): each link a 1 m x 0.1 m x 0.1 m
uniform rod along its x axis, joint 1 at the centre of the base's +x face, each link's CoM 0.5 m from
its joint along x, joint 2 at the far end of link 1, 0.5 s uniform acceleration and deceleration.
None of the guesses tried reproduces the issue's numbers, so the probe is only used for checks that
do not depend on its geometry (tests/test_pinocchio.py).  Measured with the Pinocchio adapter (dt = 1
ms, 0.5 s ramps; the momentum-map reference agrees to 1e-13 rad and 1e-9 N m):

    geometry      attitude at 10 s (deg)   torques at 0.25 s (N m)
    rod-face      12.0664303               4.1513377 / 0.3987737
    rod-corner    12.6389469               3.9970350 / 0.3594754
    cube-face      4.3133497               1.4134646 / 0.0928279
    cube-corner    5.0292541               1.3707931 / 0.0812389

(issue: 5.2921064 deg, 1.6990045 / 0.2233597 N m).  Also tried without a match: 1 m slender rods,
1 m cubes, 0.5 m rods, 0.1 m cubes, point masses, the link CoM at the joint or at the link end,
joint 1 at the base centre or on an edge, joint 2 at link 1's CoM, and both links on the base.
With zero momentum the final attitude depends only on the joint path, not on the acceleration time,
so the attitude alone already rules these geometries out.

A systematic search (second session; a zero-momentum integration over the path parameter, checked
against the four rows above) tried 180,960 geometries with two identical links pointing the same way:
slender rods, 0.05/0.1/0.2 m square rods, 0.05/0.1 m cylinders, cubes, spheres, hollow spheres and
point masses of 10 kg; lengths 0.05-3 m (13 round values, and the exact root in each family);
link directions +-x, +-y, +-z, +-(1,1,1)/sqrt(3) and 12 directions normal to joint axis 1; joint 1 at
the base centre, its 6 face centres, 12 edge midpoints, 8 corners or along the link direction; CoM at
the link middle or end, joint 2 at the link end or middle.  Nearest at a round length: 1.4e-4 deg
off (what chance gives among that many), so none of these is the issue's probe.  Two checks with the
R-W engine (dt = 1 ms): 1 m slender rods from the +x face 12.0567607 deg, 0.5 m spheres from the +x
face 4.1396757 deg.  The issue's numbers need the author's geometry.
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
ACCEL_TIME = 0.5  # ASSUMPTION (not given in the issue)

# values quoted by the issue (geometry unknown)
ISSUE_ATTITUDE_DEG = 5.2921064  # base attitude at t = 10 s
ISSUE_TORQUES = (1.6990045, 0.2233597)  # N m at t = 0.25 s


def box_inertia(mass: float, size) -> np.ndarray:
    a, b, c = (float(s) for s in size)
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


# name -> (link size (m), joint 1 anchor in the base frame, link CoM from its joint, joint 2 anchor in link 1)
PROBE_GEOMETRIES = {
    "rod-face": ((1.0, 0.1, 0.1), (0.5, 0.0, 0.0), (0.5, 0.0, 0.0), (1.0, 0.0, 0.0)),
    "rod-corner": ((1.0, 0.1, 0.1), (0.5, 0.5, 0.5), (0.5, 0.0, 0.0), (1.0, 0.0, 0.0)),
    "cube-face": ((0.5, 0.5, 0.5), (0.5, 0.0, 0.0), (0.25, 0.0, 0.0), (0.5, 0.0, 0.0)),
    "cube-corner": ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5), (0.25, 0.0, 0.0), (0.5, 0.0, 0.0)),
}
DEFAULT_GEOMETRY = "rod-face"


def probe_tree(geometry: str = DEFAULT_GEOMETRY, gravity=None) -> MultibodyTree:
    """The 3-body probe (base B1, links B2, B3; joints m1: B1->B2, m2: B2->B3)."""
    size, anchor1, com, anchor2 = PROBE_GEOMETRIES[geometry]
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
    return MultibodyTree(bodies, joints, np.zeros(3) if gravity is None else np.asarray(gravity, float), f"probe {geometry}")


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
