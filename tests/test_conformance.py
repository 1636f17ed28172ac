"""One conformance suite for every engine adapter, through the Engine interface only.

Same tree, same checks: state round trip, body states, gravity off, prescribed tracking, momentum, and
joint torques at a known instant.  A new engine is a new adapter file and one entry in ENGINES.
Tolerances follow each integrator's order: RK4-class engines are exact to round-off on these checks,
first-order engines (dart, pybullet) drift by O(h) in momentum (a property of their integrators,
measured and explained in their own test files).
"""
from pathlib import Path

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


# ------------------------------------------------------------------------------------------------
# prismatic joints and URDF robots (joints named by the URDF, no module numbers)
#: the adapters that build prismatic tree joints as the engine's own prismatic/slide joints.  The R-W
#: solver's joint coordinates are always the motion's (prescribed joints are not part of its integrated
#: state), so the random states off the motion used here do not apply to it: its prismatic checks,
#: on states that follow the motion, are in tests/test_prismatic_engines.py.
PRISMATIC_ENGINES = ["pinocchio", "dart", "pybullet", "exudyn", "mujoco", "drake"]
#: first-order engines: error at 1 ms over error at 0.5 ms (the step halves, so does the error)
HALVING = (1.8, 2.2)


def _unit(v):
    return np.asarray(v, float) / np.linalg.norm(v)


def _general_state(tree, seed):
    from harness.model.tree import TreeState

    rng = np.random.default_rng(seed)
    qt = rng.normal(size=4)
    return TreeState(rng.normal(size=3), qt / np.linalg.norm(qt), rng.normal(size=3), rng.normal(size=3),
                     rng.uniform(-0.5, 0.5, tree.n_joints), rng.normal(size=tree.n_joints))


def _run_to(name, tree, state, motion, t_end, dt):
    from adapters.reference import ReferenceEngine

    _engine(name).close()  # skips an engine that is not installed
    eng = engine_class(name)(dt=dt)
    eng.load(tree, state.copy(), 0.0)
    n = int(round(t_end / dt))
    eng.advance(0.0, [(i + 1) * dt for i in range(n)], motion)
    out = eng.state()
    eng.close()
    ref = ReferenceEngine(rtol=1e-12, atol=1e-14)
    ref.load(tree, state.copy(), 0.0)
    t0 = 0.0
    for t1 in [b for b in motion.breakpoints if 0.0 < b < t_end] + [t_end]:  # one smooth piece per call
        ref.step(t0, t1, motion)
        t0 = t1
    return out, ref.state()


def _errors(out, ref):
    from harness.model.conventions import rotation_angle

    return (float(np.degrees(rotation_angle(out.base_rotation.T @ ref.base_rotation))),
            float(np.linalg.norm(out.base_position - ref.base_position)), float(np.abs(out.q - ref.q).max()))


def _check_against_reference(name, tree, state, motion, t_end):
    """RK4/RK3 engines within the project's 1e-6 deg at 1 ms; first-order engines halve their error
    with the step.  The base must have turned (so the check means something).  ``motion.end`` must
    be finite: the reference integrates the whole smooth piece that holds a step."""
    from harness.model.conventions import rotation_angle

    from harness.model.conventions import rotation_vector

    out, ref = _run_to(name, tree, state, motion, t_end, 1e-3)
    assert np.degrees(rotation_angle(ref.base_rotation.T @ state.base_rotation)) > 1.0
    att, pos, q = _errors(out, ref)
    assert q < 1e-9  # the profiles have stopped: the joints are back on them
    if engine_class(name).nominal_order >= 3:
        assert att < 1e-6 and pos < 1e-9, (att, pos)
        return
    half, _ = _run_to(name, tree, state, motion, t_end, 5e-4)
    att2, pos2, _ = _errors(half, ref)
    assert 1e-6 < att < 0.1, att
    assert HALVING[0] < att / att2 < HALVING[1] and HALVING[0] < pos / pos2 < HALVING[1], (att, att2, pos, pos2)
    # the error is all first order: Richardson's 2 x(h/2) - x(h) is ten times closer to the reference
    # than x(h/2) (a model error, which does not shrink with h, stays whole in it)
    e1, e2 = (rotation_vector(ref.base_rotation.T @ s.base_rotation) for s in (out, half))
    assert np.linalg.norm(2 * e2 - e1) < 0.1 * np.linalg.norm(e2)
    p1, p2 = out.base_position - ref.base_position, half.base_position - ref.base_position
    assert np.linalg.norm(2 * p2 - p1) < 0.1 * np.linalg.norm(p2)


@pytest.mark.parametrize("name", PRISMATIC_ENGINES)
def test_prismatic_joints(name):
    """A tree mixing prismatic and revolute joints (a slide after a hinge, so the slide direction
    turns): the engine's bodies, its torques and its motion are those of the harness's model
    (harness.model.kinematics, inverse_dynamics, the reference engine).  An engine that built every
    joint as a hinge is off by metres and degrees here."""
    from prismatic_tree import mixed_tree

    tree = mixed_tree()
    assert tree.has_prismatic and all(j.module is None for j in tree.joints)
    eng = _engine(name)
    try:
        for seed in (1, 2):
            st = _general_state(tree, seed)
            eng.load(tree, st, 0.0)
            back = eng.state()
            assert np.allclose(back.q, st.q, atol=1e-12) and np.allclose(back.qd, st.qd, atol=1e-12)
            bs, ref = eng.body_states(), body_states(tree, st)
            for a, b in ((bs.R, ref.R), (bs.origin, ref.origin), (bs.com, ref.com), (bs.v, ref.v), (bs.w, ref.w)):
                assert np.allclose(a, b, rtol=0, atol=1e-12)
            # torques for a constant joint acceleration (inside the profiles' ramps) at this state
            deltas = np.array([0.2, -0.7, 0.1, 0.5])
            motion = JointMotion(tuple(tree.joint_names), np.zeros(4),
                                 {n: Trapezoid(0.0, 1.0, 0.25, d) for n, d in zip(tree.joint_names, deltas)})
            tau = eng.joint_torques(0.1, motion, 0.1)
            ne = ne_torques(tree, st, motion.evaluate(0.1, 0.1)[2])
            assert np.abs(ne).max() > 0.1
            assert np.allclose(tau, ne, rtol=0, atol=1e-10 * np.abs(ne).max()), (tau, ne)
    finally:
        eng.close()
    deltas = {"slide": 0.3, "elbow": 1.2, "extend": -0.2, "shoulder": -0.8}
    motion = JointMotion(tuple(tree.joint_names), np.zeros(4), {k: Trapezoid(0.0, 0.4, 0.1, d) for k, d in deltas.items()},
                         0.0, 0.5)
    from harness.model.tree import TreeState

    _check_against_reference(name, tree, TreeState.at_rest(4, position=[1.0, -2.0, 0.5]), motion, 0.5)


def _robot(which):
    from importlib.metadata import PackageNotFoundError, distribution

    from harness.mission.urdf_robot import load_urdf_robot

    try:
        root = Path(distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data/robots"))
    except PackageNotFoundError:
        pytest.skip("example-robot-data is not installed")
    path = root / {"ur5": "ur_description/urdf/ur5_robot.urdf", "panda": "panda_description/urdf/panda.urdf"}[which]
    if not path.is_file():
        pytest.skip(f"{path} is missing")
    return load_urdf_robot(path)[0]


@pytest.mark.parametrize("which", ["ur5", "panda"])
@pytest.mark.parametrize("name", PRISMATIC_ENGINES)
def test_urdf_robot_against_reference(name, which):
    """Real robots of example-robot-data floating freely (the UR5 on its 4 kg base link named
    ``world``; the Panda with its two prismatic finger joints): every revolute joint turns, every
    prismatic one slides, and the base's reaction matches the reference engine."""
    from harness.model.tree import TreeState

    tree = _robot(which)
    assert tree.has_prismatic == (which == "panda")
    deltas = [0.03 if j.is_prismatic else (0.8 if i % 2 == 0 else -0.6) for i, j in enumerate(tree.joints)]
    motion = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints),
                         {j.name: Trapezoid(0.0, 0.4, 0.1, d) for j, d in zip(tree.joints, deltas)}, 0.0, 0.5)
    _check_against_reference(name, tree, TreeState.at_rest(tree.n_joints), motion, 0.5)


# ------------------------------------------------------------------------------------------------
# multi-step advance, native_step, gravity
class _NoEvaluation(JointMotion):
    """A motion that must not be evaluated (native_step runs the engine's own calls only)."""

    def evaluate(self, t, piece_time=None):
        raise AssertionError("native_step evaluated the motion")


#: adapters whose native step is the engine's stepping call on its state as it is (Pinocchio and R-W
#: prepare their native calls from the motion instead: tests/test_compiled_kernels.py)
STEPPING_NATIVE = ["dart", "pybullet", "exudyn", "mujoco", "drake"]


@pytest.mark.parametrize("name", STEPPING_NATIVE)
def test_advance_equals_single_steps_and_native_step_is_the_engine_alone(name, setup):
    """``advance`` over sample intervals (the run loop's call) gives the same motion as one ``step``
    per step, to round-off, across the profiles' breakpoints; ``native_step`` advances the engine by
    its own calls without evaluating the motion."""
    from harness.model.conventions import rotation_angle

    tree, state0, motion = setup
    if engine_class(name).stepping == "adaptive":  # error-controlled: samples are its steps
        ends = [0.01 * (k + 1) for k in range(30)]
        groups = [ends[k:k + 1] for k in range(30)]
    else:
        ends = [1e-3 * (k + 1) for k in range(300)]
        groups = [ends[k:k + 10] for k in range(0, 300, 10)]  # breakpoints 0.05, 0.15, 0.2 on sample ends
    one, many = _engine(name), _engine(name)
    try:
        one.load(tree, state0.copy(), 0.0)
        many.load(tree, state0.copy(), 0.0)
        t0 = 0.0
        for t1 in ends:
            one.step(t0, t1, motion)
            t0 = t1
        t0 = 0.0
        for g in groups:
            many.advance(t0, g, motion)
            t0 = g[-1]
        a, b = one.state(), many.state()
        assert np.degrees(rotation_angle(a.base_rotation)) > 0.01  # the base turned
        assert rotation_angle(a.base_rotation.T @ b.base_rotation) < 1e-14
        assert np.abs(a.q - b.q).max() < 1e-13 and np.abs(a.qd - b.qd).max() < 1e-12
        assert np.abs(a.base_angular_velocity - b.base_angular_velocity).max() < 1e-13
        before = many.state()
        frozen = _NoEvaluation(motion.joint_names, motion.q0, {}, 0.0, 1.0)
        for k in range(3):
            many.native_step(0.3 + 0.01 * k, 0.3 + 0.01 * (k + 1), frozen)()
        after = many.state()
        assert np.abs(after.base_position - before.base_position).max() > 0.0  # the engine stepped
    finally:
        one.close()
        many.close()


@pytest.mark.parametrize("name", ENGINES)
def test_gravity_is_the_trees(name, setup):
    """DART, MuJoCo and Drake default to Earth gravity, PyBullet and Exudyn's kinematic tree to none:
    every adapter takes the tree's.  With the joints held, the whole system falls with g (exactly,
    for the integrators here: the CoM's acceleration is g whatever the configuration)."""
    import dataclasses

    tree, state0, motion = setup
    g = np.array([0.3, -0.5, -1.62])
    moon = dataclasses.replace(tree, gravity=g)
    hold = JointMotion(motion.joint_names, np.zeros(tree.n_joints), {}, 0.0, 1.0)
    eng = _engine(name)
    try:
        eng.load(moon, state0.copy(), 0.0)
        m = np.array([b.mass for b in tree.bodies])
        c0 = m @ eng.body_states().com / m.sum()
        t0 = 0.0
        for k in range(10):
            t1 = 0.01 * (k + 1)
            eng.advance(t0, [t0 + 1e-3 * (i + 1) for i in range(10)], hold)
            t0 = t1
        bs = eng.body_states()
        v = m @ bs.v / m.sum()
        assert np.allclose(v, 0.1 * g, rtol=0, atol=1e-9), v
        assert np.abs(eng.state().q).max() < 1e-12
        tau = eng.joint_torques(0.1, hold, 0.1)
        assert np.abs(tau).max() < 1e-8  # a uniform field needs no joint torque in free fall
        # the CoM's fall (semi-implicit Euler lands 1/2 g h t ahead of the exact 1/2 g t^2)
        fall = m @ bs.com / m.sum() - c0
        assert np.allclose(fall, 0.5 * g * 0.1 ** 2, rtol=0, atol=0.6 * np.abs(g).max() * 1e-3 * 0.1)
    finally:
        eng.close()


@pytest.mark.parametrize("name", PRISMATIC_ENGINES)
def test_names_that_engines_use_themselves(name):
    """Bodies and joints named like the engines' own elements (MuJoCo's and Drake's ``world`` body,
    the adapters' free joints, Drake's anchor frames) load and keep their meaning: the joint named
    ``base`` is still the tree's first joint."""
    import dataclasses

    from prismatic_tree import mixed_tree

    tree = mixed_tree()
    bodies = tuple(dataclasses.replace(b, name=n) for b, n in zip(tree.bodies, ("world", "base", "slide_anchor", "B1", "free")))
    joints = tuple(dataclasses.replace(j, name=n) for j, n in zip(tree.joints, ("base", "world", "slide", "anchor:base")))
    tree = dataclasses.replace(tree, bodies=bodies, joints=joints)
    st = _general_state(tree, 3)
    eng = _engine(name)
    try:
        eng.load(tree, st, 0.0)
        assert np.allclose(eng.state().q, st.q, atol=1e-12)
        bs, ref = eng.body_states(), body_states(tree, st)
        assert np.allclose(bs.origin, ref.origin, rtol=0, atol=1e-12) and np.allclose(bs.R, ref.R, rtol=0, atol=1e-12)
    finally:
        eng.close()
