"""MuJoCo adapter: model, coordinates, gravity, prescribed motion against the reference solution."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from adapters.base import EngineError  # noqa: E402
from adapters.mujoco import MujocoEngine  # noqa: E402
from harness.model import kinematics as K  # noqa: E402
from harness.model.conventions import quat_to_matrix, rotation_angle  # noqa: E402
from harness.model.inverse_dynamics import joint_torques as ne_joint_torques  # noqa: E402
from harness.model.motion import JointMotion  # noqa: E402

from conftest import SAMPLES, assert_state_round_trip_and_body_frames, random_state  # noqa: E402  (stage1 and reference fixtures: tests/conftest.py)
from engine_checks import (  # noqa: E402
    assert_bad_inertia_is_a_one_line_error, assert_joints_track, assert_matches_reference, assert_momentum_conserved,
    assert_smooth_profile_followed, assert_torques_match_newton_euler,
)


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
            torques[t] = eng.joint_torques(t, motion, motion.side_time(t, "left"))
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
    from harness.model.tree import Body, MultibodyTree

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
    assert np.all(eng.model.opt.gravity == 0.0)
    np.testing.assert_array_equal(mujoco.MjSpec().option.gravity, [0.0, 0.0, -9.81])  # MuJoCo's default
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
    assert np.max(np.abs(eng.joint_torques(0.2, still, still.side_time(0.2, "left")))) < 1e-10
    eng.close()


def test_options_and_versions():
    with pytest.raises(EngineError):
        MujocoEngine(integrator="verlet")
    assert MujocoEngine().nominal_order == 4 and MujocoEngine(integrator="euler").nominal_order == 1
    assert MujocoEngine.versions()["mujoco"] == mujoco.__version__


# ---------------------------------------------------------------------------------------- motion
def test_rk4_joints_track_the_profile(stage1, rk4_run):
    assert_joints_track(stage1[2], rk4_run[1])


def test_rk4_conserves_momentum(stage1, rk4_run):
    tree, state, _ = stage1
    assert_momentum_conserved(tree, state, rk4_run[1])


def test_rk4_matches_reference_attitude(reference, rk4_run):
    _, states, body, _ = rk4_run
    assert_matches_reference(reference, states, body)


def test_rk4_torques_match_newton_euler(stage1, rk4_run):
    tree, _, motion = stage1
    _, states, _, torques = rk4_run
    assert_torques_match_newton_euler(tree, motion, states, torques)


def test_torques_left_and_right_of_a_breakpoint(stage1):
    tree, state, motion = stage1
    eng, states, _, _ = run(tree, state, motion, 1e-3, samples=(0.25,))
    s = states[0.25]
    left, right = eng.joint_torques(0.25, motion, motion.side_time(0.25, "left")), eng.joint_torques(0.25, motion, motion.side_time(0.25, "right"))
    for tau, pt in ((left, 0.25 - 1e-9), (right, 0.25 + 1e-9)):
        ne = ne_joint_torques(tree, s, motion.evaluate(0.25, piece_time=pt)[2])
        assert np.max(np.abs(tau - ne)) <= 1e-8 * np.max(np.abs(ne))
    assert np.max(np.abs(left - right)) > 1e-2  # the acceleration jumps from ramp to cruise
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


def test_compiled_callback_gives_the_python_callback_s_numbers(stage1):
    """The compiled control callback (adapters.mujoco_control) is the default for trapezoid motions
    and gives the Python callback's states and torques bit for bit, across a breakpoint and a change
    of step length, in runs of ten steps; the callback is removed after every call."""
    tree, state, motion = stage1
    h = 1e-3
    ends = [h * (k + 1) for k in range(int(round((motion.breakpoints[1] + 0.05) / h)))]
    ends += [ends[-1] + 0.5 * h * (k + 1) for k in range(40)]  # and a change of step length
    results = {}
    for control in ("compiled", "python"):
        eng = MujocoEngine(control=control)
        eng.load(tree, state, 0.0)
        assert (eng._compiled is not None) == (control == "compiled"), eng.control_note
        t0 = 0.0
        for k in range(0, len(ends), 10):
            eng.advance(t0, ends[k:k + 10], motion)
            assert mujoco.get_mjcb_control() is None
            t0 = ends[k:k + 10][-1]
        results[control] = (eng.state(), eng.last_step_torques.copy(), eng.body_states())
        eng.close()
    (a, ta, ba), (b, tb, bb) = results["compiled"], results["python"]
    for x, y in ((a.base_quat, b.base_quat), (a.base_position, b.base_position), (a.q, b.q), (a.qd, b.qd),
                 (ta, tb), (ba.w, bb.w)):
        assert np.array_equal(x, y)
    assert rotation_angle(a.base_rotation) > 1e-6 and np.any(ta != 0.0)


def test_compiled_callback_evaluates_splines_at_every_stage(stage1):
    """A motion of cubic splines mixed with a trapezoid (an array form, adapters.compiled_motion) is
    evaluated by the compiled callback at every RK4 stage's time: the joints follow the profile to
    round-off, as with the Python callback, whose states and torques it gives to 1e-12.  A motion
    without an array form (a subclass with its own evaluate) keeps the Python callback."""
    from harness.model.motion import Trapezoid
    from harness.model.profiles import CubicSplineProfile

    tree, state, _ = stage1
    names = tuple(tree.joint_names)
    times = np.linspace(0.0, 0.3, 7)
    profiles = {name: CubicSplineProfile(times, 0.4 * (i + 1) * np.sin((3 + i) * times)) for i, name in enumerate(names[:2])}
    profiles[names[2]] = Trapezoid(0.0, 0.3, 0.1, 0.3)
    motion = JointMotion(names, np.zeros(len(names)), profiles, 0.0, 0.3)
    ends = [1e-3 * (k + 1) for k in range(300)]
    results = {}
    for control in ("compiled", "python"):
        eng = MujocoEngine(control=control)
        eng.load(tree, state, 0.0)
        t0 = 0.0
        for k in range(0, len(ends), 10):
            eng.advance(t0, ends[k:k + 10], motion)
            t0 = ends[k + 9]
        assert (eng._compiled is not None) == (control == "compiled")
        results[control] = (eng.state(), eng.last_step_torques.copy())
        eng.close()
    (a, ta), (b, tb) = results["compiled"], results["python"]
    assert np.abs(a.q - motion.evaluate(0.3)[0]).max() < 1e-12  # on the splines at every stage
    assert np.abs(a.q - b.q).max() < 1e-12 and np.abs(a.base_quat - b.base_quat).max() < 1e-12
    assert np.abs(ta - tb).max() < 1e-9 * max(1.0, np.abs(tb).max())
    assert rotation_angle(a.base_rotation) > 1e-6
    sine = sine_motion(tree)
    eng = MujocoEngine()
    eng.load(tree, state, 0.0)
    eng.advance(0.0, ends[:10], sine)
    assert eng._constant == (sine, False, None)  # no array form: the Python callback
    eng.close()


def test_compiled_callback_finds_userdata_in_other_models():
    """The userdata field is found in mjData by its pointer value with qacc's two words before it, also
    in a model whose act_dot has a size (without activations act_dot holds userdata's address too):
    the same offset, checked on each MjData."""
    import ctypes

    from adapters.mujoco_control import _holds, compiled_control, time_offset, userdata_offset

    xml = """<mujoco><option timestep="0.001"/><size nuserdata="3"/><worldbody><body>
      <joint name="j" type="hinge"/><inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/></body></worldbody>
      <actuator><general joint="j" dyntype="filter" dynprm="0.1"/></actuator></mujoco>"""
    with_activation = mujoco.MjData(mujoco.MjModel.from_xml_string(xml))
    assert with_activation.act_dot.shape[0] == 1
    eng = MujocoEngine()
    eng.load(*_first_tree_and_state())
    offsets = {userdata_offset(d) for d in (with_activation, eng.data)}
    assert len(offsets) == 1 and None not in offsets
    offset = offsets.pop()
    assert _holds(with_activation, offset) and _holds(eng.data, offset)
    at = {time_offset(d, offset) for d in (with_activation, eng.data)}  # mjData's time, found by sentinels
    assert len(at) == 1 and None not in at
    with_activation.time = 0.125
    assert ctypes.c_double.from_address(with_activation._address + at.pop()).value == 0.125
    assert not _holds(with_activation, offset - 8)  # act_dot's own address there
    no_userdata = mujoco.MjData(mujoco.MjModel.from_xml_string(xml.replace('nuserdata="3"', 'nuserdata="0"')))
    z = np.zeros(1)
    assert compiled_control(no_userdata, np.zeros((1, 1)), z, z, z, z, np.zeros(1, np.int64), np.zeros(1, np.int64)) \
        == (None, "the model has no userdata")
    eng.close()


def _first_tree_and_state():
    from harness.ops.bench.cases import generated_case

    case = generated_case("chain", 3, 0.01)
    return case.plan.tree, case.plan.state.copy(), 0.0


def test_warnings_go_to_the_error_not_to_a_log_file(tmp_path, monkeypatch):
    """MuJoCo's warnings of an unstable state reach the engine's one-line error; MuJoCo's default
    handler would append them to MUJOCO_LOG.TXT in the working directory.  close puts the previous
    handler back."""
    monkeypatch.chdir(tmp_path)
    tree, state, t = _first_tree_and_state()
    before = mujoco.get_mju_user_warning()
    eng = MujocoEngine()
    eng.load(tree, replace(state, base_position=np.array([2e10, 0.0, 0.0])), t)
    motion = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), {})
    with pytest.raises(EngineError, match=r"mjWARN_BADQPOS\); MuJoCo: Nan, Inf or huge value in QPOS") as err:
        eng.advance(0.0, [1e-3, 2e-3], motion)
    assert "\n" not in str(err.value)
    eng.close()
    assert mujoco.get_mju_user_warning() is before
    assert list(tmp_path.iterdir()) == []


def test_control_option():
    with pytest.raises(EngineError, match="control callback"):
        MujocoEngine(control="fast")
    eng = MujocoEngine(control="python")
    eng.load(*_first_tree_and_state())
    assert eng._compiled is None and "python" in eng.control_note
    eng.close()


from smooth_motion import sine_motion  # noqa: E402


def test_rk4_stage_times_for_a_smooth_profile(stage1):
    """A non-trapezoid profile is evaluated at every RK4 stage's own time: still fourth order."""
    tree, state, _ = stage1
    motion = sine_motion(tree)
    eng, states, _, torques = run(tree, state, motion, 1e-3, samples=(0.2,))
    assert_smooth_profile_followed(tree, state, motion, states[0.2], torques[0.2])
    eng.close()


def test_engine_errors_are_one_line():
    """MuJoCo's compiler refuses an inertia that violates the triangle inequality."""
    assert_bad_inertia_is_a_one_line_error(MujocoEngine(), EngineError, "mujoco:")
