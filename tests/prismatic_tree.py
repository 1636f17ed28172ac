"""A small tree mixing prismatic and revolute joints (for the model-layer and URDF tests)."""
from __future__ import annotations

import numpy as np

from harness.model.tree import Body, Joint, MultibodyTree


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _spd(rng, scale):
    """A physically realisable inertia (that of a few point masses: positive definite, triangle
    inequality), non-diagonal."""
    r = rng.normal(size=(6, 3))
    return scale * sum(np.dot(x, x) * np.eye(3) - np.outer(x, x) for x in r)


def mixed_tree(gravity=(0.0, 0.0, 0.0)) -> MultibodyTree:
    """Base, a slider on the base (prismatic), an arm on the slider (revolute), a tip sliding along
    the arm (prismatic), and a side arm on the base (revolute)."""
    rng = np.random.default_rng(42)
    bodies = (
        Body("base", 40.0, np.zeros(3), _spd(rng, 1.0)),
        Body("slider", 6.0, np.array([0.05, 0.02, -0.03]), _spd(rng, 0.02)),
        Body("arm", 3.0, np.array([0.3, 0.0, 0.01]), _spd(rng, 0.01)),
        Body("tip", 1.5, np.array([0.02, 0.05, 0.1]), _spd(rng, 0.005)),
        Body("side", 2.0, np.array([0.0, -0.2, 0.05]), _spd(rng, 0.01)),
    )
    joints = (
        Joint("slide", None, 0, 1, _unit([1.0, 0.5, -0.3]), np.array([0.4, 0.1, 0.2]), kind="prismatic"),
        Joint("elbow", None, 1, 2, _unit([0.2, 1.0, 0.1]), np.array([0.1, 0.0, 0.05])),
        Joint("extend", None, 2, 3, _unit([0.0, 0.3, 1.0]), np.array([0.5, 0.0, 0.0]), offset=0.1, kind="prismatic"),
        Joint("shoulder", None, 0, 4, _unit([1.0, 0.0, 1.0]), np.array([-0.3, -0.4, 0.0])),
    )
    return MultibodyTree(bodies, joints, np.asarray(gravity, float), "mixed")
