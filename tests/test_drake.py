"""Drake adapter: plant, coordinates, gravity, prescribed motion against the reference solution."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pydrake")

from adapters.base import EngineError  # noqa: E402
from adapters.drake import DrakeEngine  # noqa: E402
from harness import kinematics as K  # noqa: E402
from harness.conventions import rotation_angle  # noqa: E402
from harness.inverse_dynamics import joint_torques as ne_joint_torques  # noqa: E402
from harness.motion import JointMotion, Trapezoid  # noqa: E402
from harness.reference import ReferenceEngine  # noqa: E402
from harness.tree import TreeState  # noqa: E402

from conftest import SAMPLES, assert_state_round_trip_and_body_frames, random_state  # noqa: E402  (stage1 and reference fixtures: tests/conftest.py)


def run(tree, state, motion, grid, **options):
    """Step a Drake engine over a grid of step ends (time from the grid); states/torques at each end."""
    eng = DrakeEngine(**options)
    eng.load(tree, state, 0.0)
    states, body, torques = {}, {}, {}
    t0 = 0.0
    for t1 in grid:
        eng.step(t0, t1, motion)
        states[t1], body[t1] = eng.state(), eng.body_states()
        torques[t1] = eng.joint_torques(t1, motion, "left")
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
    assert np.all(eng.plant.gravity_field().gravity_vector() == 0.0)  # Drake's default: (0, 0, -9.81)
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
    assert np.max(np.abs(eng.joint_torques(0.2, still))) < 1e-10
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
    _, _, motion = stage1
    _, states, _, _ = rk3_run
    for t, s in states.items():
        q, qd, _ = motion.evaluate(t, piece_time=t - 1e-9)
        assert np.max(np.abs(s.q - q)) < 1e-9, t
        assert np.max(np.abs(s.qd - qd)) < 1e-9, t


def test_rk3_conserves_momentum(stage1, rk3_run):
    tree, state, _ = stage1
    _, states, _, _ = rk3_run
    R0, p0 = K.body_poses(tree, state.base_rotation, state.base_position, state.q)
    h0 = K.momentum_matrix(tree, R0, p0) @ state.velocity_vector()
    lin_scale = ang_scale = 0.0
    drifts = []
    for s in states.values():
        R, p = K.body_poses(tree, s.base_rotation, s.base_position, s.q)
        A = K.momentum_matrix(tree, R, p)
        arm = A[:, 6:] @ s.qd  # the momentum the base must cancel
        lin_scale, ang_scale = max(lin_scale, np.linalg.norm(arm[:3])), max(ang_scale, np.linalg.norm(arm[3:]))
        drifts.append(A @ s.velocity_vector() - h0)
    assert lin_scale > 1e-2 and ang_scale > 1e-2
    for dh in drifts:
        assert np.linalg.norm(dh[:3]) <= 1e-9 * lin_scale
        assert np.linalg.norm(dh[3:]) <= 1e-9 * ang_scale


def test_rk3_matches_reference_attitude(reference, rk3_run):
    eng, states, body, _ = rk3_run
    assert np.degrees(rotation_angle(reference[1.0].base_rotation)) > 1.0  # the base really turns
    for t, s in states.items():
        err = np.degrees(rotation_angle(s.base_rotation.T @ reference[t].base_rotation))
        assert err < 1e-8, (t, err)
        assert np.linalg.norm(s.base_position - reference[t].base_position) < 1e-10
        assert np.degrees(rotation_angle(body[t].R[0].T @ reference[t].base_rotation)) < 1e-8
    # error-controlled: many integrator steps per call on the output grid
    assert eng.integrator_statistics()["steps"] > 10 * len(states)


def test_rk3_torques_match_newton_euler(stage1, rk3_run):
    tree, _, motion = stage1
    _, states, _, torques = rk3_run
    for t, s in states.items():
        qdd = motion.evaluate(t, piece_time=t - 1e-9)[2]
        ne = ne_joint_torques(tree, s, qdd)
        assert np.max(np.abs(ne)) > 1e-3
        assert np.max(np.abs(torques[t] - ne)) <= 1e-8 * np.max(np.abs(ne)), t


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
    tau_d, tau_m = d.joint_torques(0.5, motion), m.joint_torques(0.5, motion)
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
    ref = ReferenceEngine(rtol=1e-12, atol=1e-14)
    ref.load(tree, state, 0.0)
    ref.step(0.0, 0.2, motion)
    eng, states, _, torques = run(tree, state, motion, (0.1, 0.2))
    s = states[0.2]
    assert np.max(np.abs(s.q - motion.evaluate(0.2)[0])) < 1e-9
    assert np.max(np.abs(s.qd - motion.evaluate(0.2)[1])) < 1e-9
    assert np.degrees(rotation_angle(s.base_rotation.T @ ref.state().base_rotation)) < 1e-8
    ne = ne_joint_torques(tree, s, motion.evaluate(0.2)[2])
    assert np.max(np.abs(torques[0.2] - ne)) <= 1e-8 * np.max(np.abs(ne))
    eng.close()


def test_engine_errors_are_one_line():
    """A body whose inertia violates the triangle inequality: Drake's SpatialInertia refuses it."""
    from harness.tree import Body, MultibodyTree

    tree = MultibodyTree((Body("B1", 1.0, np.zeros(3), np.diag([1.0, 1.0, 5.0])),), ())
    with pytest.raises(EngineError) as info:
        DrakeEngine().load(tree, TreeState.at_rest(0), 0.0)
    assert str(info.value).startswith("drake:") and "\n" not in str(info.value)
