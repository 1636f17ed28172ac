"""MuJoCo adapter: model, coordinates, gravity, prescribed motion against the reference solution."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from adapters.base import EngineError  # noqa: E402
from adapters.mujoco import MujocoEngine  # noqa: E402
from harness import kinematics as K  # noqa: E402
from harness.conventions import quat_to_matrix, rotation_angle  # noqa: E402
from harness.inverse_dynamics import joint_torques as ne_joint_torques  # noqa: E402
from harness.motion import JointMotion  # noqa: E402
from harness.reference import ReferenceEngine  # noqa: E402
from harness.tree import TreeState  # noqa: E402

from conftest import SAMPLES, assert_state_round_trip_and_body_frames, random_state  # noqa: E402  (stage1 and reference fixtures: tests/conftest.py)


def run(tree, state, motion, dt, samples=SAMPLES, **options):
    """Step a MuJoCo engine on a dt grid (time from the step index); states/torques at the samples."""
    eng = MujocoEngine(dt=dt, **options)
    eng.load(tree, state, 0.0)
    n = int(round(samples[-1] / dt))
    wanted = {int(round(t / dt)): t for t in samples}
    states, body, torques = {}, {}, {}
    for k in range(n):
        eng.step(k * dt, (k + 1) * dt, motion)
        if k + 1 in wanted:
            t = wanted[k + 1]
            states[t], body[t] = eng.state(), eng.body_states()
            torques[t] = eng.joint_torques(t, motion, "left")
    return eng, states, body, torques


@pytest.fixture(scope="module")
def rk4_run(stage1):
    tree, state, motion = stage1
    eng, states, body, torques = run(tree, state, motion, 1e-3)
    yield eng, states, body, torques
    eng.close()


# ---------------------------------------------------------------------------------------- model
@pytest.mark.parametrize("stage", [0, 1, 2])
def test_state_round_trip_and_body_frames(trees, stage):
    tree = trees[stage]
    eng = MujocoEngine()
    try:
        assert_state_round_trip_and_body_frames(eng, tree, random_state(tree, seed=10 + stage))
    finally:
        eng.close()


def test_free_joint_coordinates():
    """qpos = [x y z, qw qx qy qz], qvel = [world velocity of the body origin, body-frame angular velocity]:
    checked on a base whose CoM is off its frame origin, so origin and CoM velocities differ."""
    from harness.tree import Body, MultibodyTree

    body = Body("B1", 2.0, np.array([0.3, -0.2, 0.1]), np.diag([0.5, 0.7, 0.9]))
    tree = MultibodyTree((body,), ())
    st = random_state(tree, seed=3)
    eng = MujocoEngine()
    eng.load(tree, st, 0.0)
    m, d = eng.model, eng.data
    np.testing.assert_allclose(d.qpos[3:7], st.base_quat, atol=1e-15)
    mujoco.mj_forward(m, d)
    res = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_XBODY, 1, res, 0)  # at the body frame origin
    np.testing.assert_allclose(d.qvel[0:3], res[3:], atol=1e-14)
    np.testing.assert_allclose(quat_to_matrix(st.base_quat) @ d.qvel[3:6], res[:3], atol=1e-14)
    np.testing.assert_allclose(d.xpos[1], st.base_position, atol=1e-15)
    v_com = st.base_linear_velocity + np.cross(st.base_angular_velocity, st.base_rotation @ body.com)
    np.testing.assert_allclose(eng.body_states().v[0], v_com, atol=1e-13)
    assert np.linalg.norm(v_com - d.qvel[0:3]) > 0.1
    eng.close()


@pytest.mark.parametrize("stage", [0, 1, 2])
def test_mass_matrix_matches_harness(trees, stage):
    tree = trees[stage]
    st = random_state(tree, seed=20 + stage)
    eng = MujocoEngine()
    eng.load(tree, st, 0.0)
    T = eng.velocity_map()
    M = T.T @ eng.mass_matrix() @ T  # kinetic energy 1/2 u^T M u in the harness velocity u
    Mh = K.mass_matrix(tree, st)
    assert np.max(np.abs(M - Mh)) <= 1e-9 * np.max(np.abs(Mh))
    assert eng.model.ngeom == 0 and np.all(eng.model.dof_damping == 0) and np.all(eng.model.dof_armature == 0)
    eng.close()


def test_gravity_is_the_trees(stage1):
    tree, state, _ = stage1
    eng = MujocoEngine()
    eng.load(tree, state, 0.0)
    assert np.all(eng.model.opt.gravity == 0.0)  # MuJoCo's default would be (0, 0, -9.81)
    g = np.array([0.3, -0.2, -1.62])
    eng.load(replace(tree, gravity=g), state, 0.0)
    np.testing.assert_array_equal(eng.model.opt.gravity, g)
    # no joint motion: the whole tree falls rigidly (RK4 is exact on the parabola), no joint torque
    still = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), {})
    dt = 1e-3
    for k in range(200):
        eng.step(k * dt, (k + 1) * dt, still)
    s = eng.state()
    np.testing.assert_allclose(s.base_position, state.base_position + 0.5 * g * 0.2**2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.base_linear_velocity, g * 0.2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.q, 0.0, atol=1e-12)
    assert np.max(np.abs(eng.joint_torques(0.2, still))) < 1e-10
    eng.close()


def test_options_and_versions():
    with pytest.raises(EngineError):
        MujocoEngine(integrator="verlet")
    assert MujocoEngine().nominal_order == 4 and MujocoEngine(integrator="euler").nominal_order == 1
    assert MujocoEngine.versions()["mujoco"] == mujoco.__version__


# ---------------------------------------------------------------------------------------- motion
def test_rk4_joints_track_the_profile(stage1, rk4_run):
    _, _, motion = stage1
    _, states, _, _ = rk4_run
    for t, s in states.items():
        q, qd, _ = motion.evaluate(t, piece_time=t - 1e-9)
        assert np.max(np.abs(s.q - q)) < 1e-9, t
        assert np.max(np.abs(s.qd - qd)) < 1e-9, t


def test_rk4_conserves_momentum(stage1, rk4_run):
    tree, state, motion = stage1
    _, states, body, _ = rk4_run
    R0, p0 = K.body_poses(tree, state.base_rotation, state.base_position, state.q)
    h0 = K.momentum_matrix(tree, R0, p0) @ state.velocity_vector()
    lin_scale = ang_scale = 0.0
    drifts = []
    for t, s in states.items():
        R, p = K.body_poses(tree, s.base_rotation, s.base_position, s.q)
        A = K.momentum_matrix(tree, R, p)
        arm = A[:, 6:] @ s.qd  # the momentum the base must cancel
        lin_scale, ang_scale = max(lin_scale, np.linalg.norm(arm[:3])), max(ang_scale, np.linalg.norm(arm[3:]))
        drifts.append(A @ s.velocity_vector() - h0)
    assert lin_scale > 1e-2 and ang_scale > 1e-2  # the test motion moves the arm
    for dh in drifts:
        assert np.linalg.norm(dh[:3]) <= 1e-9 * lin_scale
        assert np.linalg.norm(dh[3:]) <= 1e-9 * ang_scale


def test_rk4_matches_reference_attitude(reference, rk4_run):
    _, states, body, _ = rk4_run
    assert np.degrees(rotation_angle(reference[1.0].base_rotation)) > 1.0  # the base really turns
    for t, s in states.items():
        err = np.degrees(rotation_angle(s.base_rotation.T @ reference[t].base_rotation))
        assert err < 1e-8, (t, err)
        assert np.linalg.norm(s.base_position - reference[t].base_position) < 1e-10
        # the engine's own base body pose says the same
        assert np.degrees(rotation_angle(body[t].R[0].T @ reference[t].base_rotation)) < 1e-8


def test_rk4_torques_match_newton_euler(stage1, rk4_run):
    """Torques at the engine's state equal the harness's Newton-Euler mixed dynamics (independent code)."""
    tree, _, motion = stage1
    eng, states, _, torques = rk4_run
    for t, s in states.items():
        qdd = motion.evaluate(t, piece_time=t - 1e-9)[2]
        ne = ne_joint_torques(tree, s, qdd)
        assert np.max(np.abs(ne)) > 1e-3
        assert np.max(np.abs(torques[t] - ne)) <= 1e-8 * np.max(np.abs(ne)), t


def test_torques_left_and_right_of_a_breakpoint(stage1):
    tree, state, motion = stage1
    eng, states, _, _ = run(tree, state, motion, 1e-3, samples=(0.25,))
    s = states[0.25]
    left, right = eng.joint_torques(0.25, motion, "left"), eng.joint_torques(0.25, motion, "right")
    for tau, pt in ((left, 0.25 - 1e-9), (right, 0.25 + 1e-9)):
        ne = ne_joint_torques(tree, s, motion.evaluate(0.25, piece_time=pt)[2])
        assert np.max(np.abs(tau - ne)) <= 1e-8 * np.max(np.abs(ne))
    assert np.max(np.abs(left - right)) > 1e-2  # the acceleration jumps from ramp to cruise
    with pytest.raises(EngineError):
        eng.joint_torques(0.25, motion, "middle")
    eng.close()


def test_euler_is_first_order(stage1, reference):
    tree, state, motion = stage1
    errs = []
    for dt in (2e-3, 1e-3):
        eng, states, _, _ = run(tree, state, motion, dt, samples=(1.0,), integrator="euler")
        errs.append(rotation_angle(states[1.0].base_rotation.T @ reference[1.0].base_rotation))
        eng.close()
    assert 1.8 < errs[0] / errs[1] < 2.2, errs


# ---------------------------------------------------------------------------------------- callback
def test_control_callback_is_cleared(stage1, rk4_run):
    tree, state, motion = stage1
    assert mujoco.get_mjcb_control() is None  # after every step of the fixture's run
    eng = MujocoEngine()
    eng.load(tree, state, 0.0)

    class Broken(JointMotion):  # its own evaluate: called inside the callback, at every stage
        def evaluate(self, t, piece_time=None):
            raise ValueError("profile failure")

    broken = Broken(motion.joint_names, motion.q0, motion.profiles)
    with pytest.raises(EngineError, match="profile failure"):
        eng.step(0.0, 1e-3, broken)
    assert mujoco.get_mjcb_control() is None
    eng.step(0.0, 1e-3, motion)
    eng.close()
    assert mujoco.get_mjcb_control() is None
    assert eng.data is None


from smooth_motion import sine_motion  # noqa: E402


def test_rk4_stage_times_for_a_smooth_profile(stage1):
    """A non-trapezoid profile is evaluated at every RK4 stage's own time: still fourth order."""
    tree, state, _ = stage1
    motion = sine_motion(tree)
    ref = ReferenceEngine(rtol=1e-12, atol=1e-14)
    ref.load(tree, state, 0.0)
    ref.step(0.0, 0.2, motion)
    eng, states, _, torques = run(tree, state, motion, 1e-3, samples=(0.2,))
    s = states[0.2]
    assert np.max(np.abs(s.q - motion.evaluate(0.2)[0])) < 1e-9
    assert np.max(np.abs(s.qd - motion.evaluate(0.2)[1])) < 1e-9
    assert np.degrees(rotation_angle(s.base_rotation.T @ ref.state().base_rotation)) < 1e-8
    ne = ne_joint_torques(tree, s, motion.evaluate(0.2)[2])
    assert np.max(np.abs(torques[0.2] - ne)) <= 1e-8 * np.max(np.abs(ne))
    eng.close()


def test_engine_errors_are_one_line():
    """A body whose inertia violates the triangle inequality: MuJoCo's compiler refuses it."""
    from harness.tree import Body, MultibodyTree

    tree = MultibodyTree((Body("B1", 1.0, np.zeros(3), np.diag([1.0, 1.0, 5.0])),), ())
    with pytest.raises(EngineError) as info:
        MujocoEngine().load(tree, TreeState.at_rest(0), 0.0)
    assert str(info.value).startswith("mujoco:") and "\n" not in str(info.value)
