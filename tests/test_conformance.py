"""One conformance suite for every engine adapter, through the Engine interface only.

Same tree, same checks: state round trip, body states, gravity off, prescribed tracking, momentum, and
joint torques at a known instant.  A new engine is a new adapter file and one entry in ENGINES.
Tolerances follow each integrator's order: RK4-class engines are exact to round-off on these checks,
first-order engines (dart, pybullet) drift by O(h) in momentum (a property of their integrators,
measured and explained in their own test files).
"""
import numpy as np
import pytest

from adapters.registry import CORE_ENGINES, EXTRA_ENGINES, engine_class, is_available
from harness.model.inverse_dynamics import joint_torques as ne_torques
from harness.model.kinematics import body_poses, body_states, momentum_matrix
from harness.model.metrics import system_quantities
from harness.mission.plan import initial_tree
from harness.model.motion import JointMotion, Trapezoid

ENGINES = [e for e in CORE_ENGINES + EXTRA_ENGINES if e != "reference"]
# relative momentum drift allowed after the short (violent: 60 deg in 0.2 s) motion below at h = 1 ms.
# Measured: rw 1.8e-11, pinocchio 2.0e-11, exudyn 5.9e-11, mujoco 5.9e-11, drake 2.5e-11 (RK4/RK3
# truncation); dart 1.24e-3, pybullet 1.23e-3 (first-order integrators, halving with h).
MOMENTUM_TOL = {"rw": 1e-9, "pinocchio": 1e-9, "mujoco": 1e-9, "drake": 1e-9, "exudyn": 1e-9, "dart": 5e-3, "pybullet": 5e-3}
# joint tracking at the end of the motion (rad)
TRACKING_TOL = {"dart": 1e-9, "pybullet": 1e-9}


@pytest.fixture(scope="module")
def setup(paper):
    tree, state = initial_tree(paper)
    names = tree.joint_names
    profiles = {n: Trapezoid(0.0, 0.2, 0.05, np.radians(d)) for n, d in (("m3", 60.0), ("m4", -40.0), ("m7", 30.0))}
    motion = JointMotion(tuple(names), np.zeros(len(names)), profiles, 0.0, 0.3)
    return tree, state, motion


def _engine(name):
    if not is_available(name):
        pytest.skip(f"{name} is not installed")
    return engine_class(name)(dt=1e-3)


def _momentum(tree, st):
    R, p = body_poses(tree, st.base_rotation, st.base_position, st.q)
    return momentum_matrix(tree, R, p) @ st.velocity_vector()


@pytest.mark.parametrize("name", ENGINES)
def test_conformance(name, setup):
    tree, state0, motion = setup
    eng = _engine(name)
    try:
        # 1. round trip of a general state, and body states agreeing with the canonical kinematics
        rng = np.random.default_rng(0)
        st = state0.copy()
        st.base_linear_velocity = rng.normal(size=3) * 1e-3
        st.base_angular_velocity = rng.normal(size=3) * 1e-3
        eng.load(tree, st, 0.0)
        back = eng.state()
        assert np.allclose(back.base_position, st.base_position, atol=1e-12)
        assert np.allclose(back.base_linear_velocity, st.base_linear_velocity, atol=1e-12)
        assert np.allclose(back.base_angular_velocity, st.base_angular_velocity, atol=1e-12)
        assert abs(abs(back.base_quat @ st.base_quat) - 1) < 1e-12
        bs, ref = eng.body_states(), body_states(tree, st)
        for a, b in ((bs.R, ref.R), (bs.com, ref.com), (bs.v, ref.v), (bs.w, ref.w)):
            assert np.allclose(a, b, atol=1e-9)
        # 2. no gravity, no damping: a drifting robot with still joints keeps its momentum exactly
        still = JointMotion(motion.joint_names, np.zeros(tree.n_joints), {}, 0.0, 1.0)
        h0 = _momentum(tree, st)
        for i in range(20):
            eng.step(i * 1e-3, (i + 1) * 1e-3, still)
        assert np.allclose(_momentum(tree, eng.state()), h0, atol=1e-12)
        # 3. prescribed motion from rest
        eng.close()
        eng = _engine(name)
        eng.load(tree, state0.copy(), 0.0)
        torques_checked = False
        scale = 0.0
        for i in range(300):
            t0, t1 = i * 1e-3, (i + 1) * 1e-3
            eng.step(t0, t1, motion)
            s = system_quantities(tree, eng.body_states())
            scale = max(scale, s["lin_scale"] + s["ang_scale"])
            if i == 99 and not torques_checked:  # t = 0.1 s, inside the cruise phase
                tau = eng.joint_torques(t1, motion, motion.side_time(t1, "left"))
                ne = ne_torques(tree, eng.state(), motion.evaluate(t1, t1 - 1e-9)[2])
                assert np.allclose(tau, ne, rtol=1e-6, atol=1e-9 * max(1.0, np.abs(ne).max())), (tau, ne)
                torques_checked = True
        end = eng.state()
        q_ref = motion.evaluate(0.3)[0]
        assert np.abs(end.q - q_ref).max() <= TRACKING_TOL.get(name, 1e-9)
        h = _momentum(tree, end)  # zero at the start; relative to the run's peak momentum scale
        assert np.linalg.norm(h) <= MOMENTUM_TOL[name] * scale, (np.linalg.norm(h), scale)
        # the base really moved in reaction
        assert np.degrees(np.arccos(min(1.0, abs(end.base_quat[0])))) * 2 > 0.01
    finally:
        eng.close()
