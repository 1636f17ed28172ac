"""Pinocchio adapter: model, conventions, mixed dynamics, integrator order and its pitfalls."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from adapters.base import EngineError  # noqa: E402
from adapters.registry import engine_class  # noqa: E402
from adapters.pinocchio import PinocchioEngine, build_model, to_pinocchio, velocity_map  # noqa: E402
from harness.model import kinematics as K  # noqa: E402
from harness.model.conventions import axis_angle_matrix, rotation_vector  # noqa: E402
from harness.mission.plan import initial_tree, stage_motion_profiles  # noqa: E402
from harness.model.motion import JointMotion, Trapezoid  # noqa: E402
from probe import probe_motion, probe_tree, serial_chain  # noqa: E402
from harness.model.tree import MultibodyTree, TreeState  # noqa: E402



@pytest.fixture(scope="module")
def stage1(scenario):
    return initial_tree(scenario)


def short_motion(scenario, tree, duration=1.0, accel_time=0.25):
    """Stage-1 joint angles on a shorter trapezoid (breakpoints 0.25, 0.75, 1.0 s)."""
    full = stage_motion_profiles(scenario, 0, tree, 0.0)
    return JointMotion(full.joint_names, full.q0,
                       {k: Trapezoid(0.0, duration, accel_time, p.delta) for k, p in full.profiles.items()})


def random_state(tree, rng, scale=1.0):
    qt = rng.normal(size=4)
    return TreeState(rng.normal(size=3), qt / np.linalg.norm(qt), scale * rng.normal(size=3), scale * rng.normal(size=3),
                     rng.uniform(-np.pi, np.pi, tree.n_joints), scale * rng.normal(size=tree.n_joints))


def run(engine, tree, state, motion, t_end, dt):
    engine.load(tree, state, 0.0)
    n = int(round(t_end / dt))
    for i in range(n):
        engine.step(i * dt, (i + 1) * dt, motion)  # time from the step index, never accumulated
    return engine.state()


def momentum(tree, state):
    R, p = K.body_poses(tree, state.base_rotation, state.base_position, state.q)
    return K.momentum_matrix(tree, R, p) @ state.velocity_vector()


def with_gravity(tree, g):
    return dataclasses.replace(tree, gravity=np.asarray(g, float))


# ------------------------------------------------------------------------------------------------
# model


def test_registry_finds_the_adapter():
    assert engine_class("pinocchio") is PinocchioEngine
    assert PinocchioEngine.nominal_order == 4
    assert PinocchioEngine.versions()["pinocchio"] == pin.__version__


def test_gravity_is_the_trees_not_pinocchios_default(trees):
    # the pitfall: a fresh Pinocchio model falls at 9.81 m/s^2
    assert np.allclose(pin.Model().gravity.linear, [0.0, 0.0, -9.81])
    model = build_model(trees[0])
    assert np.array_equal(model.gravity.linear, np.zeros(3)) and np.array_equal(model.gravity.angular, np.zeros(3))
    g = np.array([0.3, -1.2, -1.62])
    assert np.array_equal(build_model(with_gravity(trees[0], g)).gravity.linear, g)


@pytest.mark.parametrize("stage", [0, 1, 2])
def test_model_names_mass_and_com(trees, stage):
    tree = trees[stage]
    model = build_model(tree)
    assert model.njoints == tree.n_bodies + 1 and model.nq == 7 + tree.n_joints and model.nv == tree.nv
    assert list(model.names)[2:] == tree.joint_names
    for i, body in enumerate(tree.bodies):
        assert model.frames[model.getFrameId(body.name)].parentJoint == i + 1
    assert pin.computeTotalMass(model) == pytest.approx(tree.total_mass, rel=1e-15)
    rng = np.random.default_rng(stage)
    for _ in range(3):
        state = random_state(tree, rng)
        q, _ = to_pinocchio(tree, state)
        bs = K.body_states(tree, state)
        masses = np.array([b.mass for b in tree.bodies])
        com = masses @ bs.com / masses.sum()
        c = pin.centerOfMass(model, model.createData(), q)
        assert np.allclose(c, com, rtol=0, atol=1e-13 * (1 + np.abs(com).max()))


def test_paper_trees_parent_structure(trees):
    # stage 2 branches at B2 (L = 0 1 2 3 4 5 1 7 8 9): the Pinocchio parents must follow
    model = build_model(trees[1])
    assert [model.parents[j] - 1 for j in range(2, model.njoints)] == [j.parent for j in trees[1].joints]
    assert list(trees[1].parents) == [0, 1, 2, 3, 4, 5, 1, 7, 8, 9]


def test_axes_are_unit_and_a_scaled_axis_is_refused(trees):
    tree = trees[0]
    # the pitfall: RevoluteUnaligned keeps a non-unit axis as given (it would scale the joint)
    assert np.allclose(pin.JointModelRevoluteUnaligned(np.array([1.0, 1.0, 1.0])).axis, [1.0, 1.0, 1.0])
    model = build_model(tree)
    for j, joint in enumerate(tree.joints):
        axis = model.joints[j + 2].extract().axis
        assert abs(np.linalg.norm(axis) - 1.0) < 1e-15
        assert np.allclose(axis, joint.axis, rtol=0, atol=1e-16)
    bad = dataclasses.replace(tree.joints[0])
    object.__setattr__(bad, "axis", 2.0 * tree.joints[0].axis)  # bypass the tree's own check
    broken = MultibodyTree.__new__(MultibodyTree)
    for f in dataclasses.fields(MultibodyTree):
        object.__setattr__(broken, f.name, getattr(tree, f.name))
    object.__setattr__(broken, "joints", (bad,) + tree.joints[1:])
    with pytest.raises(EngineError, match="not a unit vector"):
        build_model(broken)


@pytest.mark.parametrize("stage", [0, 1, 2])
def test_mass_matrix_equals_the_harness(trees, stage):
    tree = trees[stage]
    model = build_model(tree)
    data = model.createData()
    rng = np.random.default_rng(10 + stage)
    for _ in range(5):
        state = random_state(tree, rng)
        q, _ = to_pinocchio(tree, state)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        T = velocity_map(state.base_rotation, tree.n_joints)
        Mh = T.T @ M @ T
        Mref = K.mass_matrix(tree, state)
        assert np.abs(Mh - Mref).max() <= 1e-10 * np.abs(Mref).max()


# ------------------------------------------------------------------------------------------------
# state conventions


def test_state_round_trip_and_conventions(trees):
    tree = trees[1]
    rng = np.random.default_rng(3)
    eng = PinocchioEngine()
    for _ in range(5):
        state = random_state(tree, rng)
        eng.load(tree, state)
        out = eng.state()
        # position, quaternion, joints: bit for bit.  The base velocities go through R^T (load) and R
        # (state) of a rounded rotation matrix, so they come back to a few ulps (measured <= 4 ulps).
        for a, b in [(out.base_position, state.base_position), (out.base_quat, state.base_quat), (out.q, state.q), (out.qd, state.qd)]:
            assert np.array_equal(a, b)
        for a, b in [(out.base_linear_velocity, state.base_linear_velocity), (out.base_angular_velocity, state.base_angular_velocity)]:
            assert np.abs(a - b).max() <= 8 * np.spacing(np.abs(b).max())
        q, v = eng.pinocchio_state()
        # Pinocchio stores (x, y, z, w); pin.Quaternion takes (w, x, y, z)
        w, x, y, z = state.base_quat
        assert np.array_equal(q[3:7], [x, y, z, w])
        assert np.allclose(pin.Quaternion(w, x, y, z).matrix(), state.base_rotation, atol=1e-15)
        assert np.allclose(pin.XYZQUATToSE3(q[:7]).rotation, state.base_rotation, atol=1e-15)
        # the free-flyer velocity is the base twist in the base frame
        R = state.base_rotation
        assert np.allclose(v[:3], R.T @ state.base_linear_velocity, atol=1e-15)
        assert np.allclose(v[3:6], R.T @ state.base_angular_velocity, atol=1e-15)
        assert not np.allclose(v[:3], state.base_linear_velocity, atol=1e-3)  # a random R really rotates it


def test_body_states_from_pinocchio_kinematics(trees):
    rng = np.random.default_rng(4)
    eng = PinocchioEngine()
    for tree in trees:
        state = random_state(tree, rng)
        eng.load(tree, state)
        got = eng.body_states()
        ref = K.body_states(tree, state)
        for name in ("R", "origin", "com", "v", "w"):
            a, b = getattr(got, name), getattr(ref, name)
            assert np.abs(a - b).max() <= 1e-13 * (1 + np.abs(b).max()), name


def test_errors_are_engine_errors(trees):
    eng = PinocchioEngine()
    with pytest.raises(EngineError):
        eng.state()
    tree = trees[0]
    state = TreeState.at_rest(tree.n_joints)
    state.base_quat = np.array([2.0, 0.0, 0.0, 0.0])
    with pytest.raises(EngineError, match="unit quaternion"):
        eng.load(tree, state)
    with pytest.raises(EngineError, match="joints"):
        eng.load(tree, TreeState.at_rest(tree.n_joints + 1))


# ------------------------------------------------------------------------------------------------
# dynamics


def newton_euler(tree, state, a_base, qdd):
    """Independent world-frame recursive Newton-Euler: base wrench (about the base origin) and torques.

    a_base = [classical acceleration of the base frame origin, angular acceleration], world frame.
    """
    g = np.asarray(tree.gravity, float)
    N = tree.n_bodies
    R = np.empty((N, 3, 3)); p = np.empty((N, 3)); w = np.empty((N, 3)); al = np.empty((N, 3)); ao = np.empty((N, 3))
    R[0], p[0] = state.base_rotation, state.base_position
    w[0], al[0], ao[0] = state.base_angular_velocity, a_base[3:], a_base[:3]
    axes = []
    for j, jt in enumerate(tree.joints):
        P, C = jt.parent, jt.child
        R[C] = R[P] @ axis_angle_matrix(jt.axis, state.q[j])
        p[C] = p[P] + R[P] @ jt.origin
        u = R[P] @ jt.axis
        axes.append(u)
        w[C] = w[P] + u * state.qd[j]
        al[C] = al[P] + np.cross(w[P], u * state.qd[j]) + u * qdd[j]
        r = p[C] - p[P]
        ao[C] = ao[P] + np.cross(al[P], r) + np.cross(w[P], np.cross(w[P], r))
    f = np.zeros((N, 3)); n = np.zeros((N, 3))
    for i in range(N - 1, -1, -1):
        b = tree.bodies[i]
        rc = R[i] @ b.com
        ac = ao[i] + np.cross(al[i], rc) + np.cross(w[i], np.cross(w[i], rc))
        Iw = R[i] @ b.inertia @ R[i].T
        F = b.mass * (ac - g)
        f[i] += F
        n[i] += Iw @ al[i] + np.cross(w[i], Iw @ w[i]) + np.cross(rc, F)
        if i > 0:
            P = tree.joints[i - 1].parent
            f[P] += f[i]
            n[P] += n[i] + np.cross(p[i] - p[P], f[i])
    tau = np.array([axes[j] @ n[j + 1] for j in range(tree.n_joints)])
    return np.concatenate([f[0], n[0]]), tau


def newton_euler_mixed(tree, state, qdd):
    """Base acceleration with zero base wrench (linear in a_base), then the torques."""
    w0, _ = newton_euler(tree, state, np.zeros(6), qdd)
    A = np.column_stack([newton_euler(tree, state, e, qdd)[0] - w0 for e in np.eye(6)])
    a_base = np.linalg.solve(A, -w0)
    wrench, tau = newton_euler(tree, state, a_base, qdd)
    return a_base, tau, wrench


def world_base_acceleration(state, a_local, v_local):
    """Pinocchio's free-flyer acceleration (local, d/dt of the local twist) -> world classical."""
    R = state.base_rotation
    alpha = R @ a_local[3:]
    a = R @ (a_local[:3] + np.cross(v_local[3:], v_local[:3]))
    return np.concatenate([a, alpha])


@pytest.mark.parametrize("which", ["stage1", "stage2", "probe"])
@pytest.mark.parametrize("g", [(0.0, 0.0, 0.0), (0.0, 0.0, -9.81)])
def test_torques_equal_an_independent_newton_euler(scenario, trees, which, g):
    tree = {"stage1": trees[0], "stage2": trees[1], "probe": probe_tree()}[which]
    tree = with_gravity(tree, g)
    if which == "probe":
        motion = probe_motion(tree)
    else:
        motion = short_motion(scenario, tree)
    rng = np.random.default_rng(7)
    state = random_state(tree, rng, scale=0.5)
    t = 0.2  # inside the acceleration phase: q'' != 0
    eng = PinocchioEngine()
    eng.load(tree, state, t)
    tau = eng.joint_torques(t, motion, motion.side_time(t, "left"))
    qdd = motion.evaluate(t)[2]
    assert np.any(qdd != 0)
    a_ref, tau_ref, wrench = newton_euler_mixed(tree, state, qdd)
    assert np.abs(wrench).max() < 1e-9 * (1 + np.abs(tau_ref).max())
    scale = np.abs(tau_ref).max()
    assert scale > 1e-3
    assert np.abs(tau - tau_ref).max() <= 1e-9 * scale
    # the base acceleration too (and the six base rows of RNEA vanish)
    q, v = eng.pinocchio_state()
    a = eng.accelerations(t, motion, motion.side_time(t, "left"))
    assert np.abs(world_base_acceleration(state, a[:6], v[:6]) - a_ref).max() <= 1e-9 * (1 + np.abs(a_ref).max())
    rows = pin.rnea(eng.model, eng.data, q, v, a)[:6]
    assert np.abs(rows).max() <= 1e-9 * scale


def test_uniform_gravity_does_not_change_the_torques(scenario, trees):
    tree = trees[0]
    motion = short_motion(scenario, tree)
    state = random_state(tree, np.random.default_rng(8), scale=0.3)
    eng = PinocchioEngine()
    eng.load(tree, state)
    tau0 = eng.joint_torques(0.1, motion, motion.side_time(0.1, "left"))
    a0 = eng.accelerations(0.1, motion, motion.side_time(0.1, "left"))
    g = np.array([0.0, 0.0, -9.81])
    eng.load(with_gravity(tree, g), state)
    tau_g = eng.joint_torques(0.1, motion, motion.side_time(0.1, "left"))
    a_g = eng.accelerations(0.1, motion, motion.side_time(0.1, "left"))
    # a free-floating tree falls as a whole: same torques, base acceleration shifted by g
    assert np.abs(tau_g - tau0).max() <= 1e-9 * np.abs(tau0).max()
    assert np.allclose(state.base_rotation @ (a_g[:3] - a0[:3]), g, rtol=0, atol=1e-9)
    assert np.allclose(a_g[3:], a0[3:], rtol=0, atol=1e-12)


def test_torque_side_at_a_breakpoint(scenario, trees):
    tree = trees[0]
    motion = short_motion(scenario, tree)
    eng = PinocchioEngine(dt=1e-3)
    eng.load(tree, random_state(tree, np.random.default_rng(9), scale=0.1), 0.25)
    left = eng.joint_torques(0.25, motion, motion.side_time(0.25, "left"))
    right = eng.joint_torques(0.25, motion, motion.side_time(0.25, "right"))
    qdd_left = motion.evaluate(0.25, piece_time=0.2)[2]
    qdd_right = motion.evaluate(0.25, piece_time=0.3)[2]
    assert np.any(qdd_left != qdd_right) and not np.any(qdd_right)
    state = eng.state()
    assert np.abs(left - newton_euler_mixed(tree, state, qdd_left)[1]).max() <= 1e-9 * np.abs(left).max()
    assert np.abs(right - newton_euler_mixed(tree, state, qdd_right)[1]).max() <= 1e-9 * np.abs(left).max()


def momentum_drift(tree, state0, motion, dt, t_end=1.0, every=10):
    """Largest relative drift of the linear and of the angular momentum along a run."""
    eng = PinocchioEngine(dt=dt)
    eng.load(tree, state0)
    h0 = momentum(tree, eng.state())
    worst = np.zeros(2)
    n = int(round(t_end / dt))
    for i in range(n):
        eng.step(i * dt, (i + 1) * dt, motion)
        if (i + 1) % every == 0 or i + 1 == n:
            h = momentum(tree, eng.state())
            worst = np.maximum(worst, [np.linalg.norm(h[:3] - h0[:3]) / np.linalg.norm(h0[:3]),
                                       np.linalg.norm(h[3:] - h0[3:]) / np.linalg.norm(h0[3:])])
    return worst, eng.state()


def test_momentum_is_conserved(scenario, stage1):
    tree, state0 = stage1
    state0 = state0.copy()
    state0.base_linear_velocity = np.array([0.02, -0.01, 0.005])  # non-zero momentum to compare with
    state0.base_angular_velocity = np.array([0.01, 0.02, -0.015])
    motion = short_motion(scenario, tree)  # 1 s, 0.25 s ramps: up to 22 rad/s^2 and 5.6 rad/s
    # Integrating the dynamics (not the momentum map) conserves momentum up to the RK4 truncation
    # error.  On this violent 1 s motion that is 5.5e-12 (linear) / 5.9e-12 (angular) relative at
    # 1 ms and 3.5e-13 / 2.7e-13 at 0.5 ms (measured): fourth order, i.e. truncation, not a model error.
    drift_1ms, _ = momentum_drift(tree, state0, motion, 1e-3, every=20)
    drift, end = momentum_drift(tree, state0, motion, 5e-4)
    assert np.all(drift <= 1e-12), drift
    assert np.all(drift_1ms / drift > 12.0), (drift_1ms, drift)
    # the joints did follow the motion (so the base had something to respond to)
    assert np.abs(end.q - motion.evaluate(1.0)[0]).max() < 1e-12
    assert np.abs(end.q).max() > 1.0


def test_matches_the_momentum_map_reference(scenario, stage1):
    from adapters.reference import ReferenceEngine

    tree, state0 = stage1
    state0 = state0.copy()
    state0.base_angular_velocity = np.array([0.01, 0.02, -0.015])
    motion = short_motion(scenario, tree)
    ref = run(ReferenceEngine(dt=1e-3), tree, state0, motion, 1.0, 1e-2)
    got = run(PinocchioEngine(dt=1e-3), tree, state0, motion, 1.0, 1e-3)
    assert np.linalg.norm(rotation_vector(got.base_rotation.T @ ref.base_rotation)) < 1e-10
    assert np.abs(got.base_position - ref.base_position).max() < 1e-10
    assert np.abs(got.base_angular_velocity - ref.base_angular_velocity).max() < 1e-10


class NaiveLieRK4(PinocchioEngine):
    """RK4 that adds the stage twists (each in its own stage's local frame) and calls pin.integrate."""

    def step(self, t0, t1, motion):
        h, pt, m = t1 - t0, motion.piece_time(t0, t1), self.model

        def f(q, v, t):
            qj, qdj, qddj = motion.evaluate(t, piece_time=pt)
            q, v = q.copy(), v.copy()
            q[7:], v[6:] = qj, qdj
            return np.concatenate([self._base_acceleration(q, v, qddj), qddj])

        q0, v0 = self._q.copy(), self._v.copy()
        a1 = f(q0, v0, t0)
        v2 = v0 + h / 2 * a1
        a2 = f(pin.integrate(m, q0, h / 2 * v0), v2, t0 + h / 2)
        v3 = v0 + h / 2 * a2
        a3 = f(pin.integrate(m, q0, h / 2 * v2), v3, t0 + h / 2)
        v4 = v0 + h * a3
        a4 = f(pin.integrate(m, q0, h * v3), v4, t1)
        q = pin.integrate(m, q0, h / 6 * (v0 + 2 * v2 + 2 * v3 + v4))
        v = v0 + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        q[7:], v[6:] = motion.evaluate(t1, piece_time=pt)[:2]
        self._q, self._v = q, v


def test_integrator_is_fourth_order_on_the_rotating_base(scenario, stage1):
    tree, state0 = stage1
    state0 = state0.copy()
    state0.base_angular_velocity = np.array([0.3, -0.2, 0.5])  # a fast-tumbling base exercises SE(3)
    state0.base_linear_velocity = np.array([0.1, 0.0, 0.05])
    motion = short_motion(scenario, tree)
    ref = run(PinocchioEngine(dt=1 / 1600), tree, state0, motion, 1.0, 1 / 1600)

    def errors(cls):
        out = []
        for dt in (1 / 100, 1 / 200):  # both land on the breakpoints 0.25 and 0.75
            s = run(cls(dt=dt), tree, state0, motion, 1.0, dt)
            out.append(np.linalg.norm(rotation_vector(s.base_rotation.T @ ref.base_rotation)))
        return out

    rkmk = errors(PinocchioEngine)
    naive = errors(NaiveLieRK4)
    assert rkmk[0] / rkmk[1] > 12.0, rkmk  # measured 16.0: fourth order
    # the pitfall: without dexp^-1 the same RK4 is second order on SE(3) (measured ratio 4.0)
    assert 3.5 < naive[0] / naive[1] < 4.5, naive
    assert naive[1] > 10 * rkmk[1]


class NaiveMotion(JointMotion):
    """Evaluates every stage at its own time (no piece selection): the breakpoint pitfall."""

    def piece_time(self, t0, t1):
        return None


def test_breakpoint_pitfall(scenario, stage1):
    tree, state0 = stage1
    motion = short_motion(scenario, tree)  # steps land on the breakpoints 0.25, 0.75, 1.0
    naive = NaiveMotion(motion.joint_names, motion.q0, motion.profiles)
    # evaluated at its own time, the stage at the end of [0.249, 0.25] takes the cruise piece (q'' = 0)
    assert not naive.evaluate(0.25, naive.piece_time(0.249, 0.25))[2].any()
    assert motion.evaluate(0.25, motion.piece_time(0.249, 0.25))[2].any()
    ref = run(PinocchioEngine(dt=5e-4), tree, state0, motion, 1.0, 5e-4)

    def err(s):
        return np.linalg.norm(rotation_vector(s.base_rotation.T @ ref.base_rotation))

    good = err(run(PinocchioEngine(dt=1e-3), tree, state0, motion, 1.0, 1e-3))
    bad_1 = err(run(PinocchioEngine(dt=1e-3), tree, state0, naive, 1.0, 1e-3))
    bad_2 = err(run(PinocchioEngine(dt=5e-4), tree, state0, naive, 1.0, 5e-4))
    assert good < 1e-12
    assert bad_1 > 1e4 * good and bad_1 > 1e-9
    assert 1.8 < bad_1 / bad_2 < 2.2  # O(h): halving the step halves the error


# ------------------------------------------------------------------------------------------------
# the 3-body probe (tests/probe.py): expected values from the reference engine


def test_probe_attitude_depends_only_on_the_path_and_matches_the_reference():
    from adapters.reference import ReferenceEngine

    # zero momentum: the base attitude is a function of the joint path, not of the timing, so the
    # two acceleration times must give the same final attitude
    tree = probe_tree()
    eng = PinocchioEngine(dt=2e-3)
    finals = []
    for ta in (0.5, 2.0):
        s = run(eng, tree, TreeState.at_rest(2), probe_motion(tree, accel_time=ta), 10.0, 2e-3)
        finals.append(s.base_rotation)
        assert abs(momentum(tree, s)).max() < 1e-12
    angle = np.degrees(np.linalg.norm(rotation_vector(finals[0])))
    assert angle > 1.0
    assert np.linalg.norm(rotation_vector(finals[0].T @ finals[1])) < 1e-10
    ref = run(ReferenceEngine(), tree, TreeState.at_rest(2), probe_motion(tree), 10.0, 0.5)
    assert np.linalg.norm(rotation_vector(finals[0].T @ ref.base_rotation)) < 1e-10


def test_probe_torques_match_the_reference():
    from adapters.reference import ReferenceEngine

    tree = probe_tree()
    motion = probe_motion(tree)
    taus = []
    for eng, dt in ((PinocchioEngine(dt=1e-3), 1e-3), (ReferenceEngine(dt=1e-3), 0.05)):
        run(eng, tree, TreeState.at_rest(2), motion, 0.25, dt)
        taus.append(eng.joint_torques(0.25, motion, motion.side_time(0.25, "left")))
    assert np.abs(taus[0]).min() > 0.1
    assert np.abs(taus[0] - taus[1]).max() <= 1e-9 * np.abs(taus[1]).max()


# ------------------------------------------------------------------------------------------------
# URDF cross-check


@pytest.mark.parametrize("stage", [0, 1, 2])
def test_urdf_model_has_the_same_mass_matrix(trees, stage):
    urdf = pytest.importorskip("harness.model.urdf")
    tree = trees[stage]
    text = urdf.tree_to_urdf(tree)
    model_u = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
    model = build_model(tree)
    assert model_u.nq == model.nq and model_u.nv == model.nv
    assert list(model_u.names)[2:] == tree.joint_names
    assert np.array_equal(model_u.gravity.linear, [0.0, 0.0, -9.81])  # the URDF loader's default
    rng = np.random.default_rng(20 + stage)
    du, d = model_u.createData(), model.createData()
    for _ in range(3):
        q, _ = to_pinocchio(tree, random_state(tree, rng))
        # full-precision URDF floats: the loaded model is the same model, bit for bit
        assert np.array_equal(np.triu(pin.crba(model_u, du, q)), np.triu(pin.crba(model, d, q)))
    # the pitfall the exporter avoids: a "continuous" joint takes two coordinates (cos, sin)
    continuous = pin.buildModelFromXML(text.replace('type="revolute"', 'type="continuous"'), pin.JointModelFreeFlyer())
    assert continuous.nq == 7 + 2 * tree.n_joints and continuous.nv == model.nv


def test_serial_chain_builder():
    tree = serial_chain(10)
    assert tree.n_bodies == 11 and tree.total_mass == pytest.approx(815.0)
    model = build_model(tree)
    assert model.nv == 16
