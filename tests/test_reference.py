"""The reference engine (momentum map + DOP853): what it reports at its own state is the plain model's
(body states from harness.model.kinematics, torques from harness.model.inverse_dynamics), and under
uniform gravity its momentum follows the known law, on a paper stage tree and on a tree with sliding
joints."""
from __future__ import annotations

import numpy as np
import pytest

from adapters.reference import ReferenceEngine
from conftest import assert_state_round_trip_and_body_frames, random_state
from harness.model import inverse_dynamics as ID
from harness.model import kinematics as K
from harness.model.motion import JointMotion, Trapezoid
from harness.model.tree import TreeState
from prismatic_tree import mixed_tree


def make_case(trees, name):
    """A tree (with gravity for the sliding one), a rest state and a 1 s trapezoid motion of every joint."""
    tree = trees[0] if name == "paper" else mixed_tree(gravity=(0.0, 0.5, -1.62))
    rng = np.random.default_rng(11)
    deltas = rng.uniform(-0.6, 0.6, tree.n_joints)
    motion = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints),
                         {name: Trapezoid(0.0, 1.0, 0.25, d) for name, d in zip(tree.joint_names, deltas)}, 0.0, 1.0)
    return tree, TreeState.at_rest(tree.n_joints, position=[0.2, -0.1, 0.3]), motion


@pytest.fixture(scope="module", params=["paper", "mixed"])
def case(request, trees):
    return make_case(trees, request.param)


def test_load_round_trip_and_body_frames(case):
    tree, _, _ = case
    assert_state_round_trip_and_body_frames(ReferenceEngine(), tree, random_state(tree, 3))


#: sample times: steps end at the ramps' breakpoints (0.25, 0.75), as the run loop's do
SAMPLES = (0.1, 0.25, 0.6, 0.75, 0.9, 1.0)


def test_body_states_and_torques_are_the_plain_models_at_its_state(case):
    tree, state, motion = case
    eng = ReferenceEngine()
    eng.load(tree, state, 0.0)
    t0 = 0.0
    pairs = []
    for t1 in SAMPLES:
        eng.step(t0, t1, motion)
        t0 = t1
        st = eng.state()
        mine, plain = eng.body_states(), K.body_states(tree, st)
        for name in ("R", "origin", "com", "v", "w"):
            np.testing.assert_allclose(getattr(mine, name), getattr(plain, name), rtol=0, atol=1e-13, err_msg=name)
        for side in ("left", "right"):
            piece_time = motion.side_time(t1, side)
            pairs.append((eng.joint_torques(t1, motion, piece_time),
                          ID.joint_torques(tree, st, motion.evaluate(t1, piece_time)[2])))
    scale = max(np.abs(expected).max() for _, expected in pairs)
    assert scale > 1e-3
    for tau, expected in pairs:
        assert np.abs(tau - expected).max() <= 1e-12 * scale


def test_momentum_follows_uniform_gravity(trees):
    """P(t) = P0 + M g t; the CoM falls as c0 + g t^2 / 2 from rest (the base pose is integrated with
    rtol 1e-12)."""
    tree, state, motion = make_case(trees, "mixed")
    eng = ReferenceEngine()
    eng.load(tree, state, 0.0)
    M = tree.total_mass
    bs0 = K.body_states(tree, state)
    c0 = sum(b.mass * bs0.com[i] for i, b in enumerate(tree.bodies)) / M
    t0 = 0.0
    for t1 in SAMPLES:
        eng.step(t0, t1, motion)
        t0 = t1
        bs = eng.body_states()
        P = sum(b.mass * bs.v[i] for i, b in enumerate(tree.bodies))
        c = sum(b.mass * bs.com[i] for i, b in enumerate(tree.bodies)) / M
        np.testing.assert_allclose(P, M * tree.gravity * t1, rtol=0, atol=1e-12 * M * np.linalg.norm(tree.gravity))
        np.testing.assert_allclose(c, c0 + 0.5 * tree.gravity * t1 ** 2, rtol=0, atol=1e-12)
