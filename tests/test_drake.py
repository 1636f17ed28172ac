"""Drake adapter: plant, coordinates, gravity, prescribed motion against the reference solution."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pydrake")

from adapters.base import EngineError  # noqa: E402
from adapters.drake import DrakeEngine  # noqa: E402
from harness.model import kinematics as K  # noqa: E402
from harness.model.conventions import rotation_angle  # noqa: E402
from harness.model.inverse_dynamics import joint_torques as ne_joint_torques  # noqa: E402
from harness.model.motion import JointMotion, Trapezoid  # noqa: E402

from conftest import SAMPLES, assert_state_round_trip_and_body_frames, random_state  # noqa: E402  (stage1 and reference fixtures: tests/conftest.py)
from engine_checks import (  # noqa: E402
    assert_bad_inertia_is_a_one_line_error, assert_joints_track, assert_matches_reference, assert_momentum_conserved,
    assert_smooth_profile_followed, assert_torques_match_newton_euler,
)


def run(tree, state, motion, grid, **options):
    """Step a Drake engine over a grid of step ends (time from the grid); states/torques at each end."""
    eng = DrakeEngine(**options)
    eng.load(tree, state, 0.0)
    states, body, torques = {}, {}, {}
    t0 = 0.0
    for t1 in grid:
        eng.step(t0, t1, motion)
        states[t1], body[t1] = eng.state(), eng.body_states()
        torques[t1] = eng.joint_torques(t1, motion, motion.side_time(t1, "left"))
        t0 = t1
    return eng, states, body, torques


@pytest.fixture(scope="module")
def rk3_run(stage1):
    """Continuous plant, RK3 at 1e-10, stepped on the output samples only (adaptive engine)."""
    tree, state, motion = stage1
    eng, states, body, torques = run(tree, state, motion, SAMPLES)
    yield eng, states, body, torques
    eng.close()


# ---------------------------------------------------------------------------------------- model
@pytest.mark.parametrize("stage", [0, 1, 2])
def test_state_round_trip_and_body_frames(trees, stage):
    tree = trees[stage]
    eng = DrakeEngine()
    try:
        assert_state_round_trip_and_body_frames(eng, tree, random_state(tree, seed=10 + stage))
    finally:
        eng.close()


def test_floating_base_coordinates(stage1):
    """q = [qw qx qy qz, x y z, ...], v = [w world, v world, ...]."""
    tree, _, _ = stage1
    st = random_state(tree, seed=4)
    eng = DrakeEngine()
    eng.load(tree, st, 0.0)
    q, v = eng.raw_positions(), eng.plant.GetVelocities(eng.plant_context)
    L = eng.layout
    np.testing.assert_allclose(q[L.bq:L.bq + 7], np.concatenate([st.base_quat, st.base_position]), atol=1e-15)
    np.testing.assert_allclose(v[L.bv:L.bv + 6], np.concatenate([st.base_angular_velocity, st.base_linear_velocity]),
                               atol=1e-15)
    X = eng.bodies[0].EvalPoseInWorld(eng.plant_context)
    np.testing.assert_allclose(X.rotation().matrix(), st.base_rotation, atol=1e-15)
    V = eng.bodies[0].EvalSpatialVelocityInWorld(eng.plant_context)
    np.testing.assert_allclose(V.rotational(), st.base_angular_velocity, atol=1e-15)
    eng.close()


@pytest.mark.parametrize("stage", [0, 1, 2])
def test_mass_matrix_matches_harness(trees, stage):
    tree = trees[stage]
    st = random_state(tree, seed=20 + stage)
    eng = DrakeEngine()
    eng.load(tree, st, 0.0)
    P = eng.velocity_map()
    M = P.T @ eng.mass_matrix() @ P  # kinetic energy 1/2 u^T M u in the harness velocity u
    Mh = K.mass_matrix(tree, st)
    assert np.max(np.abs(M - Mh)) <= 1e-9 * np.max(np.abs(Mh))
    eng.close()


def test_gravity_is_the_trees(stage1):
    tree, state, _ = stage1
    eng = DrakeEngine()
    eng.load(tree, state, 0.0)
    assert np.all(eng.plant.gravity_field().gravity_vector() == 0.0)
    from pydrake.multibody.plant import MultibodyPlant

    default = MultibodyPlant(0.0).gravity_field().gravity_vector()
    np.testing.assert_array_equal(default, [0.0, 0.0, -9.81])  # Drake's default
    g = np.array([0.3, -0.2, -1.62])
    eng.load(replace(tree, gravity=g), state, 0.0)
    np.testing.assert_array_equal(eng.plant.gravity_field().gravity_vector(), g)
    # no joint motion: the whole tree falls rigidly, with no joint torque
    still = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), {})
    eng.step(0.0, 0.2, still)
    s = eng.state()
    np.testing.assert_allclose(s.base_position, state.base_position + 0.5 * g * 0.2**2, rtol=0, atol=1e-10)
    np.testing.assert_allclose(s.base_linear_velocity, g * 0.2, rtol=0, atol=1e-10)
    np.testing.assert_allclose(s.q, 0.0, atol=1e-10)
    assert np.max(np.abs(eng.joint_torques(0.2, still, still.side_time(0.2, "left")))) < 1e-10
    eng.close()


def test_options_and_versions():
    with pytest.raises(EngineError):
        DrakeEngine(plant="hybrid")
    cont, disc = DrakeEngine(), DrakeEngine(plant="discrete")
    assert (cont.nominal_order, cont.stepping) == (3, "adaptive")
    assert (disc.nominal_order, disc.stepping) == (1, "step")
    assert DrakeEngine.versions()["drake"]


# ---------------------------------------------------------------------------------------- motion
def test_rk3_joints_track_the_profile(stage1, rk3_run):
    assert_joints_track(stage1[2], rk3_run[1])


def test_rk3_conserves_momentum(stage1, rk3_run):
    tree, state, _ = stage1
    assert_momentum_conserved(tree, state, rk3_run[1])


def test_rk3_matches_reference_attitude(reference, rk3_run):
    eng, states, body, _ = rk3_run
    assert_matches_reference(reference, states, body)
    # error-controlled: many integrator steps per call on the output grid
    assert eng.integrator_statistics()["steps"] > 10 * len(states)


def test_rk3_torques_match_newton_euler(stage1, rk3_run):
    tree, _, motion = stage1
    _, states, _, torques = rk3_run
    assert_torques_match_newton_euler(tree, motion, states, torques)


def test_one_call_across_breakpoints(stage1, reference):
    """step(0, 1) stops AdvanceTo at the breakpoints 0.25 and 0.75 inside the interval."""
    tree, state, motion = stage1
    eng, states, _, _ = run(tree, state, motion, (1.0,))
    s = states[1.0]
    assert np.degrees(rotation_angle(s.base_rotation.T @ reference[1.0].base_rotation)) < 1e-8
    assert np.max(np.abs(s.q - motion.evaluate(1.0)[0])) < 1e-9
    eng.close()


def test_torques_agree_with_mujoco(trees):
    """Two engines' mixed dynamics at the same random state (stage-3 tree, with gravity)."""
    pytest.importorskip("mujoco")
    from adapters.mujoco import MujocoEngine

    tree = replace(trees[2], gravity=np.array([0.0, 0.0, -9.81]))
    st = random_state(tree, seed=7)
    qdd = np.random.default_rng(8).normal(size=tree.n_joints)
    motion = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints),
                         {n: Trapezoid(0.0, 2.0, 1.0, float(a)) for n, a in zip(tree.joint_names, qdd)})
    d, m = DrakeEngine(), MujocoEngine()
    d.load(tree, st, 0.0)
    m.load(tree, st, 0.0)
    tau_d, tau_m = d.joint_torques(0.5, motion, motion.side_time(0.5, "left")), m.joint_torques(0.5, motion, motion.side_time(0.5, "left"))
    ne = ne_joint_torques(tree, st, motion.evaluate(0.5)[2])
    scale = np.max(np.abs(ne))
    assert np.max(np.abs(tau_d - tau_m)) <= 1e-9 * scale
    assert np.max(np.abs(tau_d - ne)) <= 1e-9 * scale
    d.close()
    m.close()


# ---------------------------------------------------------------------------------------- discrete
def test_discrete_plant_normalised_quaternion_and_first_order(stage1, reference):
    tree, state, motion = stage1
    errs = []
    for dt in (2e-3, 1e-3):
        grid = [(k + 1) * dt for k in range(int(round(1.0 / dt)))]
        eng = DrakeEngine(dt=dt, plant="discrete")
        eng.load(tree, state, 0.0)
        t0 = 0.0
        for t1 in grid:
            eng.step(t0, t1, motion)
            t0 = t1
        raw = eng.raw_positions()[eng.layout.bq:eng.layout.bq + 4]
        assert abs(np.linalg.norm(raw) - 1.0) > 1e-8  # Drake's discrete update lets the norm drift
        s = eng.state()
        assert abs(np.linalg.norm(s.base_quat) - 1.0) < 1e-15
        np.testing.assert_allclose(eng.body_states().R[0], s.base_rotation, atol=1e-15)
        assert np.max(np.abs(s.q - motion.evaluate(1.0)[0])) < 1e-9  # at rest again: q back on the profile
        errs.append(rotation_angle(s.base_rotation.T @ reference[1.0].base_rotation))
        eng.close()
    assert 1.8 < errs[0] / errs[1] < 2.2, errs


def test_discrete_plant_rebuilds_for_another_step_length(stage1):
    tree, state, motion = stage1
    eng = DrakeEngine(dt=1e-3, plant="discrete")
    eng.load(tree, state, 0.0)
    eng.step(0.0, 1e-3, motion)
    eng.step(1e-3, 1.5e-3, motion)
    assert eng.plant.time_step() == pytest.approx(5e-4, rel=1e-12)
    q, qd, _ = motion.evaluate(1.5e-3, piece_time=1.25e-3)
    assert np.max(np.abs(eng.state().qd - qd)) < 1e-12  # semi-implicit Euler: joint velocities exact
    eng.close()


from smooth_motion import sine_motion  # noqa: E402


def test_rk3_stage_times_for_a_smooth_profile(stage1):
    """A non-trapezoid profile is evaluated at every integrator stage's own time."""
    tree, state, _ = stage1
    motion = sine_motion(tree)
    eng, states, _, torques = run(tree, state, motion, (0.1, 0.2))
    assert_smooth_profile_followed(tree, state, motion, states[0.2], torques[0.2])
    eng.close()


def test_engine_errors_are_one_line():
    """Drake's SpatialInertia refuses an inertia that violates the triangle inequality."""
    assert_bad_inertia_is_a_one_line_error(DrakeEngine(), EngineError, "drake:")
