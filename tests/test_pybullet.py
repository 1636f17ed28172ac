"""PyBullet adapter: model, conventions, the defaults it must switch off, prescribed motion accuracy
(first order against an engine-free fine solution), torques and determinism."""
from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import pytest

p = pytest.importorskip("pybullet")

from adapters.base import EngineError  # noqa: E402
from adapters.registry import engine_class  # noqa: E402
from adapters.pybullet import PyBulletEngine  # noqa: E402
from harness.model.conventions import quat_multiply, quat_to_matrix, quat_wxyz, quat_xyzw, rotation_angle  # noqa: E402
from harness.model.kinematics import body_poses, body_states, mass_matrix, momentum_matrix  # noqa: E402
from harness.mission.plan import initial_tree, stage_motion_profiles  # noqa: E402
from harness.model.motion import JointMotion, Trapezoid  # noqa: E402
from harness.mission.plan import load_scenario  # noqa: E402
from harness.model.tree import Body, Joint, MultibodyTree, TreeState  # noqa: E402
from harness.model.urdf import tree_to_urdf  # noqa: E402

SCENARIO = str(Path(__file__).resolve().parents[1] / "scenarios" / "paper_mission.toml")


# ------------------------------------------------------------------------------------------------
# fixtures and helpers
@pytest.fixture(scope="module")
def stage1():
    sc = load_scenario(SCENARIO)
    tree, state = initial_tree(sc)
    m0 = stage_motion_profiles(sc, 0, tree, 0.0)
    # the stage-1 joints and angles, in 1 s with 0.25 s ramps (keeps the test short)
    motion = JointMotion(m0.joint_names, m0.q0, {k: Trapezoid(0.0, 1.0, 0.25, v.delta) for k, v in m0.profiles.items()})
    return tree, state, motion


def branched_tree(n: int, parents=None) -> MultibodyTree:
    """A module chain (or a tree with the given 0-based parents) built directly from harness.model.tree."""
    I0 = np.array([[193.2, -0.045, -0.049], [-0.045, 193.0, -0.166], [-0.049, -0.166, 192.2]])
    Im = np.array([[0.0085, 0.0003, 0.0], [0.0003, 0.0044, 0.0002], [0.0, 0.0002, 0.0091]])
    bodies = [Body("B1", 802.25, np.zeros(3), I0)]
    joints = []
    parents = list(range(n)) if parents is None else list(parents)
    for k in range(1, n + 1):
        bodies.append(Body(f"B{k + 1}", 1.5, np.array([0.0, -0.075, 0.0193]), Im))
        ax = np.array([1.0, 1.0, 1.0] if k % 2 else [1.0, -1.0, 1.0]) / np.sqrt(3.0)
        origin = np.array([0.0, 0.3, 0.675]) if parents[k - 1] == 0 else np.array([0.0, -0.15, 0.0])
        joints.append(Joint(f"m{k}", k, parents[k - 1], k, ax, origin))
    return MultibodyTree(tuple(bodies), tuple(joints), label=f"tree{n}")


def random_state(tree, seed=0) -> TreeState:
    rng = np.random.default_rng(seed)
    A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    A *= np.sign(np.linalg.det(A))
    st = TreeState.at_rest(tree.n_joints, position=rng.uniform(-1, 1, 3), R=A)
    st.base_linear_velocity = rng.uniform(-0.1, 0.1, 3)
    st.base_angular_velocity = rng.uniform(-0.2, 0.2, 3)
    st.q = rng.uniform(-2.0, 2.0, tree.n_joints)
    st.qd = rng.uniform(-1.0, 1.0, tree.n_joints)
    return st


def momentum(tree, st: TreeState) -> np.ndarray:
    R, pp = body_poses(tree, st.base_rotation, st.base_position, st.q)
    return momentum_matrix(tree, R, pp) @ st.velocity_vector()


def fine_solution(tree, state, motion, T, h):
    """Engine-free fine solution: the base from the momentum map (zero gravity: constant momentum),
    base pose integrated with classical RK4 at step h (profile breakpoints on the step grid)."""
    h0 = momentum(tree, state)

    def f(t, y, pt):
        q, qd, _ = motion.evaluate(t, pt)
        quat = y[3:] / np.linalg.norm(y[3:])
        R, pp = body_poses(tree, quat_to_matrix(quat), y[:3], q)
        A = momentum_matrix(tree, R, pp)
        nu = np.linalg.solve(A[:, :6], h0 - A[:, 6:] @ qd)
        return np.concatenate([nu[:3], 0.5 * quat_multiply(np.r_[0.0, nu[3:]], quat)])

    y = np.concatenate([state.base_position, state.base_quat])
    n = int(round(T / h))
    for k in range(n):
        t0, t1 = k * h, (k + 1) * h
        pt = motion.piece_time(t0, t1)
        k1 = f(t0, y, pt)
        k2 = f(t0 + h / 2, y + h / 2 * k1, pt)
        k3 = f(t0 + h / 2, y + h / 2 * k2, pt)
        k4 = f(t1, y + h * k3, pt)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        y[3:] /= np.linalg.norm(y[3:])
    return y[:3], y[3:]


def run(tree, state, motion, T, h, **options) -> PyBulletEngine:
    e = PyBulletEngine(dt=h, **options)
    e.load(tree, state)
    for k in range(int(round(T / h))):
        e.step(k * h, (k + 1) * h, motion)
    return e


def pinocchio_model(tree):
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromXML(tree_to_urdf(tree), pin.JointModelFreeFlyer())
    model.gravity = pin.Motion(np.asarray(tree.gravity, float), np.zeros(3))
    assert [model.names[i] for i in range(2, model.njoints)] == tree.joint_names
    return pin, model, model.createData()


def pin_qv(st):
    R = st.base_rotation
    q = np.concatenate([st.base_position, quat_xyzw(st.base_quat), st.q])
    v = np.concatenate([R.T @ st.base_linear_velocity, R.T @ st.base_angular_velocity, st.qd])
    return q, v


def pin_mixed_torques(tree, st, qdd):
    """Joint torques for prescribed qdd with a free base, from Pinocchio (independent of PyBullet)."""
    pin, model, data = pinocchio_model(tree)
    q, v = pin_qv(st)
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    a = np.zeros(model.nv)
    a[6:] = qdd
    a[:6] = -np.linalg.solve(M[:6, :6], pin.rnea(model, data, q, v, a)[:6])
    return pin.rnea(model, data, q, v, a)[6:]


# ------------------------------------------------------------------------------------------------
# model and conventions
def test_registry_and_versions():
    assert engine_class("pybullet") is PyBulletEngine
    assert PyBulletEngine.name == "pybullet" and PyBulletEngine.nominal_order == 1
    assert PyBulletEngine.versions()["pybullet"].count(".") == 2


@pytest.mark.parametrize("which", ["stage1", "branched"])
def test_model_matches_canonical(stage1, which):
    """Mass, CoM, mass matrix and body states of the loaded model, at a random state with a rotated
    base, equal the canonical ones; state() returns the state that was loaded."""
    tree = stage1[0] if which == "stage1" else branched_tree(9, parents=[0, 1, 2, 3, 4, 1, 6, 7, 8])
    st = random_state(tree, 3)
    e = PyBulletEngine()
    e.load(tree, st)
    try:
        back = e.state()
        for a, b in zip(dataclasses.astuple(back), dataclasses.astuple(st)):
            assert np.abs(np.asarray(a) - np.asarray(b)).max() <= 1e-14
        masses = [p.getDynamicsInfo(e._body, link, physicsClientId=e._cid)[0] for link in e._links]
        assert np.array_equal(masses, [b.mass for b in tree.bodies])
        T = e.velocity_map()
        M = T.T @ e.mass_matrix() @ T
        Mc = mass_matrix(tree, st)
        assert np.abs(M - Mc).max() <= 1e-13 * np.abs(Mc).max()
        bs, bc = e.body_states(), body_states(tree, st)
        for name in ("R", "origin", "com", "v", "w"):
            assert np.abs(getattr(bs, name) - getattr(bc, name)).max() <= 1e-13, name
        m = np.array([b.mass for b in tree.bodies])
        assert np.abs(m @ bs.com / m.sum() - m @ bc.com / m.sum()).max() <= 1e-14
    finally:
        e.close()


def test_pybullet_link_frames_are_single_precision(stage1):
    """Why body_states rebuilds the link frames: getLinkState's worldLinkFrame outputs are ~1e-7 off."""
    tree = stage1[0]
    st = random_state(tree, 4)
    e = PyBulletEngine()
    e.load(tree, st)
    try:
        bc = body_states(tree, st)
        s = p.getLinkState(e._body, e._idx[-1], computeForwardKinematics=1, physicsClientId=e._cid)
        err = rotation_angle(quat_to_matrix(quat_wxyz(s[5])).T @ bc.R[-1])
        assert 1e-12 < err < 1e-5
        assert np.abs(e.body_states().R[-1] - bc.R[-1]).max() < 1e-14
    finally:
        e.close()


def test_inertia_from_file_needed(stage1, tmp_path):
    """Without URDF_USE_INERTIA_FROM_FILE PyBullet replaces the inertias (no collision shapes here)."""
    tree = stage1[0]
    path = tmp_path / "t.urdf"
    path.write_text(tree_to_urdf(tree, principal_axes=True))
    cid = p.connect(p.DIRECT)
    try:
        raw = p.loadURDF(str(path), physicsClientId=cid)
        good = p.loadURDF(str(path), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        d_raw = np.array(p.getDynamicsInfo(raw, -1, physicsClientId=cid)[2])
        d_good = np.array(p.getDynamicsInfo(good, -1, physicsClientId=cid)[2])
        assert np.abs(d_raw - d_good).max() > 100.0  # 5e-4 vs 192 kg m^2
        assert np.allclose(sorted(d_good), np.linalg.eigvalsh(tree.bodies[0].inertia), rtol=1e-14, atol=0)
    finally:
        p.disconnect(cid)


def test_floating_base_mass_matrix_and_inverse_dynamics_conventions(stage1):
    """Pin down calculateMassMatrix / calculateInverseDynamics with a floating base against Pinocchio
    (joints, base velocities, classical base acceleration, gravity with a rotated base)."""
    tree = dataclasses.replace(stage1[0], gravity=np.array([0.3, -0.5, -9.81]))
    st = random_state(tree, 5)
    e = PyBulletEngine()
    e.load(tree, st)
    try:
        pin, model, data = pinocchio_model(tree)
        rng = np.random.default_rng(6)
        q, v = pin_qv(st)
        a_pin = rng.uniform(-1, 1, model.nv)  # local spatial acceleration of the base, then qdd
        Q_pin = pin.rnea(model, data, q, v, a_pin)  # [force, moment] in base coordinates, tau
        R = st.base_rotation
        Tp = np.eye(tree.nv)  # harness velocity = Tp @ pinocchio velocity
        Tp[0:3, 0:3] = R
        Tp[3:6, 3:6] = R
        T = e.velocity_map(st)
        u_pb = T @ Tp @ v
        # PyBullet wants the classical acceleration of the base CoM (= base origin), base inertial axes
        Rl = e._R_loc0
        a_pb = np.zeros(tree.nv)
        a_pb[0:3] = Rl.T @ a_pin[3:6]
        a_pb[3:6] = Rl.T @ (a_pin[0:3] + np.cross(v[3:6], v[0:3]))
        a_pb[6 + np.array(e._idx)] = a_pin[6:]
        Q_pb = e.generalized_forces(u_pb, a_pb)
        Q1 = T.T @ Q_pb  # generalized forces in the harness velocity
        Q2 = np.linalg.inv(Tp).T @ Q_pin
        assert np.abs(Q1 - Q2).max() <= 1e-12 * np.abs(Q2).max()
        # affine in the acceleration with the mass matrix: Q(a) - Q(0) = M a
        M = e.mass_matrix()
        assert np.abs(Q_pb - e.generalized_forces(u_pb, np.zeros(tree.nv)) - M @ a_pb).max() <= 1e-12 * np.abs(Q_pb).max()
        # the raw call with the plain quaternion gets gravity wrong (what _id_orientation fixes)
        pos, orn = p.getBasePositionAndOrientation(e._body, physicsClientId=e._cid)
        qj = list(st.q[e._perm])
        raw = np.array(p.calculateInverseDynamics(e._body, list(pos) + list(orn) + qj, list(u_pb), list(a_pb), physicsClientId=e._cid))
        assert np.abs(np.r_[raw[3:6], raw[0:3], raw[6:]] - Q_pb).max() > 1e-3 * np.abs(Q_pb).max()
        # wrongly sized inputs: PyBullet silently returns another matrix; the adapter refuses
        wrong = np.array(p.calculateMassMatrix(e._body, [0.0] * 7 + qj, physicsClientId=e._cid))
        assert wrong.shape == M.shape and np.abs(wrong - M).max() > 1e-6 * np.abs(M).max()
        with pytest.raises(EngineError):
            e.mass_matrix(np.zeros(tree.n_joints + 7))
        with pytest.raises(EngineError):
            e.generalized_forces(np.zeros(tree.n_joints), np.zeros(tree.n_joints))
    finally:
        e.close()


# ------------------------------------------------------------------------------------------------
# defaults that must be off
def test_damping_is_off(stage1):
    """A free tree (no motion command, motors off) keeps its momentum up to the integrator's drift,
    which halves with the step (first order; measured 5.6e-4 relative in 1 s at 1 ms); with Bullet's
    default 0.04 damping put back, 4 % is lost whatever the step."""
    tree = stage1[0]
    st = random_state(tree, 7)
    drift = {}
    for damping, h in ((None, 1e-3), (None, 5e-4), (0.04, 1e-3)):
        e = PyBulletEngine(dt=h)
        e.load(tree, st)
        try:
            if damping is not None:  # put Bullet's default back, to show what the test detects
                for link in e._links:
                    p.changeDynamics(e._body, link, linearDamping=damping, angularDamping=damping, physicsClientId=e._cid)
            h0 = momentum(tree, e.state())
            for _ in range(int(round(1.0 / h))):
                p.stepSimulation(physicsClientId=e._cid)
            h1 = momentum(tree, e.state())
            drift[damping, h] = max(np.linalg.norm(h1[:3] - h0[:3]) / np.linalg.norm(h0[:3]),
                                    np.linalg.norm(h1[3:] - h0[3:]) / np.linalg.norm(h0[3:]))
        finally:
            e.close()
    assert drift[None, 1e-3] < 2e-3
    assert 0.7 < np.log2(drift[None, 1e-3] / drift[None, 5e-4]) < 1.5
    assert drift[0.04, 1e-3] > 0.02


def test_joint_damping_and_motors_are_off(stage1):
    """A joint with an initial speed and no command keeps moving with the momentum-consistent motion:
    total momentum and kinetic energy stay (first-order drift only); the default motor brakes it."""
    tree = stage1[0]
    st = TreeState.at_rest(tree.n_joints, position=np.zeros(3))
    st.qd[-1] = 1.0
    st.base_linear_velocity, st.base_angular_velocity = np.zeros(3), np.zeros(3)
    e = PyBulletEngine(dt=1e-3)
    e.load(tree, st)
    try:
        info = [p.getJointInfo(e._body, i, physicsClientId=e._cid) for i in range(tree.n_joints)]
        assert all(i[6] == 0.0 and i[7] == 0.0 for i in info)  # jointDamping, jointFriction
        s0 = e.state()
        # make the base move consistently with momentum zero before the test (as a real state would)
        R, pp = body_poses(tree, s0.base_rotation, s0.base_position, s0.q)
        A = momentum_matrix(tree, R, pp)
        nu = np.linalg.solve(A[:, :6], -A[:, 6:] @ s0.qd)
        s0.base_linear_velocity, s0.base_angular_velocity = nu[:3], nu[3:]
        e.load(tree, s0)
        E0 = 0.5 * s0.velocity_vector() @ mass_matrix(tree, s0) @ s0.velocity_vector()
        for _ in range(500):
            p.stepSimulation(physicsClientId=e._cid)
        s1 = e.state()
        E1 = 0.5 * s1.velocity_vector() @ mass_matrix(tree, s1) @ s1.velocity_vector()
        scale = np.abs(A[:, 6:] @ s0.qd).max()
        assert np.abs(momentum(tree, s1)).max() < 1e-4 * scale
        assert abs(E1 - E0) < 1e-3 * E0
        assert abs(s1.q[-1] - 0.5) < 0.01  # kept turning at ~1 rad/s (the light end link)
    finally:
        e.close()
    # the default motor of a freshly loaded URDF brakes the joint within a step
    cid = p.connect(p.DIRECT)
    try:
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "t.urdf"
            path.write_text(tree_to_urdf(tree, principal_axes=True))
            body = p.loadURDF(str(path), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        p.resetJointState(body, tree.n_joints - 1, 0.0, 1.0, physicsClientId=cid)
        p.stepSimulation(physicsClientId=cid)
        assert abs(p.getJointState(body, tree.n_joints - 1, physicsClientId=cid)[1]) < 0.01
        # ... and clamps joint speeds at 100 rad/s
        p.setJointMotorControl2(body, tree.n_joints - 1, p.VELOCITY_CONTROL, force=0.0, physicsClientId=cid)
        p.resetJointState(body, tree.n_joints - 1, 0.0, 150.0, physicsClientId=cid)
        p.stepSimulation(physicsClientId=cid)
        assert p.getJointState(body, tree.n_joints - 1, physicsClientId=cid)[1] == pytest.approx(100.0, abs=1e-9)
    finally:
        p.disconnect(cid)


def test_speed_clamp_and_time_step_are_off(stage1):
    tree, state, motion = stage1
    cid = p.connect(p.DIRECT)
    try:  # PyBullet's default gravity is zero (the adapter sets tree.gravity anyway)
        params = p.getPhysicsEngineParameters(physicsClientId=cid)
        assert (params["gravityAccelerationX"], params["gravityAccelerationY"], params["gravityAccelerationZ"]) == (0, 0, 0)
    finally:
        p.disconnect(cid)
    e = PyBulletEngine(dt=1e-3)
    e.load(tree, state)
    try:
        params = p.getPhysicsEngineParameters(physicsClientId=e._cid)
        assert params["fixedTimeStep"] == 1e-3 and params["numSubSteps"] == 0
        assert (params["gravityAccelerationX"], params["gravityAccelerationY"], params["gravityAccelerationZ"]) == (0, 0, 0)
        last = e._idx[-1]
        p.resetJointState(e._body, last, 0.0, 150.0, physicsClientId=e._cid)
        p.stepSimulation(physicsClientId=e._cid)
        assert p.getJointState(e._body, last, physicsClientId=e._cid)[1] > 140.0
        # a step of another length changes Bullet's step
        e.load(tree, state)
        e.step(0.0, 2.5e-4, motion)
        assert p.getPhysicsEngineParameters(physicsClientId=e._cid)["fixedTimeStep"] == 2.5e-4
    finally:
        e.close()


def test_gravity_is_applied(stage1):
    """With tree.gravity, the free-falling tree's CoM falls with g (semi-implicit Euler: exactly
    g h^2 n (n + 1) / 2), and the torques holding the joints still are zero (uniform field)."""
    tree = dataclasses.replace(stage1[0], gravity=np.array([0.0, 0.0, -9.81]))
    st = random_state(tree, 8)
    st.base_linear_velocity, st.base_angular_velocity, st.qd = np.zeros(3), np.zeros(3), np.zeros(tree.n_joints)
    hold = JointMotion(tuple(tree.joint_names), st.q.copy(), {})
    e = PyBulletEngine(dt=1e-3)
    e.load(tree, st)
    try:
        m = np.array([b.mass for b in tree.bodies])
        c0 = m @ e.body_states().com / m.sum()
        n = 100
        for k in range(n):
            e.step(k * 1e-3, (k + 1) * 1e-3, hold)
        c1 = m @ e.body_states().com / m.sum()
        assert c1 - c0 == pytest.approx([0.0, 0.0, -9.81 * 1e-6 * n * (n + 1) / 2], abs=1e-12)
        assert np.abs(e.joint_torques(n * 1e-3, hold, hold.side_time(n * 1e-3, "left"))).max() < 1e-9
        assert np.abs(e.applied_torques()).max() < 1e-6
    finally:
        e.close()


# ------------------------------------------------------------------------------------------------
# prescribed motion
@pytest.mark.parametrize("tracking", ["velocity", "position"])
def test_prescribed_motion_first_order(stage1, tracking):
    """1 s motion of the stage-1 tree: the joints end on the profile's end position (both trackings:
    the profile has stopped), momentum stays, and the base pose converges to the fine solution at first order
    (0.7 < order < 1.5), the error matching the first-order estimate |x(h) - x(2h)|."""
    tree, state, motion = stage1
    pos_f, quat_f = fine_solution(tree, state, motion, 1.0, 1 / 32)
    pos_f2, quat_f2 = fine_solution(tree, state, motion, 1.0, 1 / 64)
    # the fine solution is fine: RK4 at 1/32 s and 1/64 s agree to 1.5e-8 rad (measured), so the
    # 1/64 s one is about 1e-9 off, far below PyBullet's errors (>= 3.8e-5 rad here)
    assert rotation_angle(quat_to_matrix(quat_f).T @ quat_to_matrix(quat_f2)) < 5e-8
    assert np.abs(pos_f - pos_f2).max() < 1e-8
    Rf = quat_to_matrix(quat_f2)
    att, pos, quats, drift = {}, {}, {}, {}
    for h in (2e-3, 1e-3, 5e-4):
        e = run(tree, state, motion, 1.0, h, tracking=tracking)
        try:
            st = e.state()
            assert e.tracking_error < 1e-12
            assert np.abs(st.q - motion.evaluate(1.0)[0]).max() < 1e-12
            if tracking == "velocity":  # "position" ends on the last step's secant (see below)
                assert np.abs(st.qd).max() < 1e-12
        finally:
            e.close()
        # the initial momentum (zero) drifts at first order: Bullet's semi-implicit Euler in
        # generalized coordinates does not conserve it (the velocity update uses A(x_n), the
        # position update moves to A(x_n+1)); relative to the arm's momentum A_q q' at mid-motion
        R, pp = body_poses(tree, st.base_rotation, st.base_position, st.q)
        R5, pp5 = body_poses(tree, st.base_rotation, st.base_position, motion.evaluate(0.5)[0])
        scale = np.abs(momentum_matrix(tree, R5, pp5)[:, 6:] @ motion.evaluate(0.5)[1]).max()
        drift[h] = np.abs(momentum_matrix(tree, R, pp) @ st.velocity_vector()).max() / scale
        quats[h] = st.base_quat
        att[h] = rotation_angle(st.base_rotation.T @ Rf)
        pos[h] = np.linalg.norm(st.base_position - pos_f2)
    total = rotation_angle(Rf)  # the base turns by 0.059 rad
    assert total > 0.05
    assert att[1e-3] < 2e-4  # measured 1.52e-4 rad (0.26 % of the attitude change)
    assert drift[1e-3] < 6e-3  # measured 4.1e-3 (0.0756 kg m^2/s of 18.3)
    for h in (1e-3, 5e-4):
        order_att = np.log2(att[2 * h] / att[h])
        order_pos = np.log2(pos[2 * h] / pos[h])
        order_mom = np.log2(drift[2 * h] / drift[h])
        assert 0.7 < order_att < 1.5 and 0.7 < order_pos < 1.5 and 0.7 < order_mom < 1.5, (order_att, order_pos, order_mom)
        estimate = rotation_angle(quat_to_matrix(quats[h]).T @ quat_to_matrix(quats[2 * h]))
        assert 0.5 < att[h] / estimate < 2.0


def test_tracking_velocity_ends_steps_on_the_profile_velocity(stage1):
    """tracking="velocity": at every step end the joint velocity is q'_ref(t1) and the positions are
    ahead by (h/2) q'_ref(t1) (the right Riemann sum of the piecewise-linear velocity, from rest);
    tracking="position": the positions are on q_ref(t1) and the velocity is the step's secant."""
    tree, state, motion = stage1
    h = 1e-3
    ev = PyBulletEngine(dt=h)
    ep = PyBulletEngine(dt=h, tracking="position")
    ev.load(tree, state)
    ep.load(tree, state)
    try:
        checked = 0
        for k in range(600):  # ramp up (to 0.25 s), then cruise
            t0, t1 = k * h, (k + 1) * h
            ev.step(t0, t1, motion)
            ep.step(t0, t1, motion)
            if (k + 1) % 50 == 0:
                q, qd, _ = motion.evaluate(t1, motion.piece_time(t0, t1))
                sv, sp = ev.state(), ep.state()
                assert np.abs(qd).max() > 0.1
                assert np.abs(sv.qd - qd).max() < 1e-12
                assert np.abs(sv.q - (q + 0.5 * h * qd)).max() < 1e-12
                assert np.abs(sp.q - q).max() < 1e-12
                secant = (q - motion.evaluate(t0, motion.piece_time(t0, t1))[0]) / h
                assert np.abs(sp.qd - secant).max() < 1e-9
                checked += 1
        assert checked == 12
    finally:
        ev.close()
        ep.close()


@pytest.mark.parametrize("tracking", ["velocity", "position"])
def test_base_rate_at_the_end_of_a_stage(tracking):
    """One module turning 120 deg in 10 s with 0.5 s ramps: when the joint stops at the stage end the
    base rate is zero with tracking="velocity" (the joint ends at rest; one joint leaves no momentum
    drift here); with tracking="position" the joint ends at the secant a h / 2 of the last step and
    the base rate is h / (2 t_accel) = 1/1000 of its peak (the half-step lag of that scheme)."""
    from harness.mission.generate import generate

    g = generate("chain", 1, motion_deg=120.0, duration=10.0, accel_time=0.5)
    h = 1e-3
    e = PyBulletEngine(dt=h, tracking=tracking)
    e.load(g.tree, g.state, g.motion.start)
    try:
        peak = 0.0
        n = int(round((g.motion.end - g.motion.start) / h))
        assert g.motion.breakpoints[-1] == pytest.approx(g.motion.start + n * h, abs=1e-12)  # the joint stops at the end
        for k in range(n):
            e.step(g.motion.start + k * h, g.motion.start + (k + 1) * h, g.motion)
            peak = max(peak, np.linalg.norm(e.state().base_angular_velocity))
        end = e.state()
        rate = np.linalg.norm(end.base_angular_velocity)
        assert np.degrees(peak) > 1e-4
        if tracking == "velocity":
            assert np.abs(end.qd).max() < 1e-12
            assert rate < 1e-12 * peak
        else:
            assert rate == pytest.approx(h / (2 * 0.5) * peak, rel=1e-6)
    finally:
        e.close()


def test_torque_control_is_the_same_dynamics(stage1):
    """control="torque" (PyBullet inverse dynamics) and the velocity motors give the same motion and
    torques; the motor torques are first-order close to the inverse dynamics torques (Pinocchio)."""
    tree, state, motion = stage1
    T, h = 0.3, 1e-3
    ev = PyBulletEngine(dt=h)
    et = PyBulletEngine(dt=h, control="torque")
    ev.load(tree, state)
    et.load(tree, state)
    try:
        worst_app, worst_id, worst_same = 0.0, 0.0, 0.0
        for k in range(int(round(T / h))):
            t1 = (k + 1) * h
            ev.step(k * h, t1, motion)
            et.step(k * h, t1, motion)
            if (k + 1) % 20 == 0:
                tau_app = ev.applied_torques()
                tau_cmd = et.applied_torques()
                st = ev.state()
                qdd = motion.evaluate(t1, motion.piece_time(t1 - h, t1))[2]
                tau_pin = pin_mixed_torques(tree, st, qdd)
                tau_id = ev.joint_torques(t1, motion, motion.side_time(t1, "left"))
                scale = np.abs(tau_pin).max()
                worst_same = max(worst_same, np.abs(tau_app - tau_cmd).max() / scale)
                worst_id = max(worst_id, np.abs(tau_id - tau_pin).max() / scale)
                worst_app = max(worst_app, np.abs(tau_app - tau_pin).max() / scale)
        assert worst_id < 1e-12  # measured 1e-15
        assert worst_same < 1e-9  # measured 1e-13
        assert 1e-5 < worst_app < 1e-2  # O(h): measured 5.3e-3 at 1 ms (1.3e-3 at 0.25 ms)
        assert et.tracking_error < 1e-12
        sv, stt = ev.state(), et.state()
        assert rotation_angle(sv.base_rotation.T @ stt.base_rotation) < 1e-10
    finally:
        ev.close()
        et.close()


def test_joint_torques_side_at_breakpoint(stage1):
    """At a profile breakpoint, 'left' and 'right' use the accelerations of the adjoining steps."""
    tree, state, motion = stage1
    e = run(tree, state, motion, 0.25, 1e-3)
    try:
        left = e.joint_torques(0.25, motion, motion.side_time(0.25, "left"))
        right = e.joint_torques(0.25, motion, motion.side_time(0.25, "right"))
        st = e.state()
        assert np.allclose(left, pin_mixed_torques(tree, st, motion.evaluate(0.25, 0.2495)[2]), rtol=1e-12, atol=1e-12)
        assert np.allclose(right, pin_mixed_torques(tree, st, motion.evaluate(0.25, 0.2505)[2]), rtol=1e-12, atol=1e-12)
        assert np.abs(left - right).max() > 1.0
    finally:
        e.close()


def test_deterministic(stage1):
    tree, state, motion = stage1
    runs = []
    for _ in range(2):
        e = run(tree, state, motion, 0.3, 1e-3)
        try:
            runs.append((e.state(), e.body_states(), e.applied_torques()))
        finally:
            e.close()
    (s1, b1, t1), (s2, b2, t2) = runs
    for a, b in zip(dataclasses.astuple(s1), dataclasses.astuple(s2)):
        assert np.array_equal(a, b)
    for name in ("R", "origin", "com", "v", "w"):
        assert np.array_equal(getattr(b1, name), getattr(b2, name))
    assert np.array_equal(t1, t2)


def test_chain_of_ten_modules_tracks():
    tree = branched_tree(10)
    motion = JointMotion(tuple(tree.joint_names), np.zeros(10), {f"m{k}": Trapezoid(0.0, 0.1, 0.025, 0.3) for k in range(1, 11)})
    e = run(tree, TreeState.at_rest(10), motion, 0.1, 1e-3)
    try:
        assert e.tracking_error < 1e-12
        assert np.abs(e.state().q - 0.3).max() < 1e-12
        st = e.state()
        T = e.velocity_map()
        assert np.abs(T.T @ e.mass_matrix() @ T - mass_matrix(tree, st)).max() < 1e-13 * 200.0
    finally:
        e.close()


# ------------------------------------------------------------------------------------------------
# errors, files, clients
def test_errors_are_engine_errors(stage1):
    tree, state, motion = stage1
    with pytest.raises(EngineError):
        PyBulletEngine(control="position")
    with pytest.raises(EngineError, match="tracking must be one of velocity, position"):
        PyBulletEngine(tracking="secant")
    e = PyBulletEngine()
    with pytest.raises(EngineError):
        e.step(0.0, 1e-3, motion)
    bad = state.copy()
    bad.q = np.zeros(3)
    with pytest.raises(EngineError):
        e.load(tree, bad)
    bad = state.copy()
    bad.base_quat = np.array([2.0, 0.0, 0.0, 0.0])
    with pytest.raises(EngineError):
        e.load(tree, bad)
    e.load(tree, state)
    with pytest.raises(EngineError):
        e.step(1e-3, 1e-3, motion)
    # a solver that does not land on q_ref is reported, not hidden
    e.tracking_tolerance = -1.0
    with pytest.raises(EngineError, match="missed the prescribed motion"):
        e.step(0.0, 1e-3, motion)
    e.close()
    with pytest.raises(EngineError):
        e.state()


def test_private_client_and_no_files_in_cwd(stage1, tmp_path, monkeypatch):
    tree, state, motion = stage1
    monkeypatch.chdir(tmp_path)
    a, b = PyBulletEngine(), PyBulletEngine()
    a.load(tree, state)
    b.load(tree, state)
    try:
        assert a._cid != b._cid
        for k in range(10):
            a.step(k * 1e-3, (k + 1) * 1e-3, motion)
        assert np.array_equal(b.state().q, state.q)  # b untouched by a's steps
        a.load(tree, state)  # reload: a fresh client, the old one is disconnected
        assert list(tmp_path.iterdir()) == []
    finally:
        cids = (a._cid, b._cid)
        a.close()
        b.close()
    for cid in cids:
        assert not p.isConnected(physicsClientId=cid)


def test_link_limit_is_a_clear_error():
    from adapters.base import EngineError
    from adapters.pybullet import MAX_LINKS, PyBulletEngine
    from probe import serial_chain

    ok = serial_chain(MAX_LINKS)
    eng = PyBulletEngine(dt=1e-3)
    st = TreeState.at_rest(ok.n_joints)
    st.q = np.full(ok.n_joints, 0.01)
    eng.load(ok, st, 0.0)
    assert np.allclose(eng.state().q, 0.01, atol=1e-12)  # every joint state is really there
    eng.close()
    big = serial_chain(MAX_LINKS + 1)
    with pytest.raises(EngineError, match=f"at most {MAX_LINKS} joints"):
        PyBulletEngine(dt=1e-3).load(big, TreeState.at_rest(big.n_joints), 0.0)
