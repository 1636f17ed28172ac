"""DART adapter: model equivalence, state round trip, DART's stepping semantics, first-order convergence of
the prescribed-motion base response, and joint torques against an independent Newton-Euler computation.

The independent references here use only harness.model.kinematics and plain numpy: a vectorised momentum map
(checked against harness.model.kinematics.momentum_matrix) integrated with RK4 for the base, and a recursive
Newton-Euler hybrid dynamics (base wrench zero, joint accelerations given) for the torques.
"""
from __future__ import annotations

import numpy as np
import pytest

dart = pytest.importorskip("dartpy")

from adapters.base import EngineError  # noqa: E402
from adapters.registry import engine_class  # noqa: E402
from adapters.dart import DartEngine  # noqa: E402
from harness.model import kinematics as K  # noqa: E402
from harness.model.conventions import axis_angle_matrix, matrix_to_quat, quat_multiply, quat_to_matrix, rotation_angle, rotation_vector, skew  # noqa: E402
from harness.mission.plan import initial_tree, stage_motion_profiles  # noqa: E402
from harness.model.motion import JointMotion, Trapezoid  # noqa: E402
from harness.model.tree import MultibodyTree, TreeState  # noqa: E402

T_END = 1.0  # short test motion: 1 s trapezoids with 0.25 s ramps


@pytest.fixture(scope="module")
def stage1(scenario):
    tree, state = initial_tree(scenario)
    full = stage_motion_profiles(scenario, 0, tree, 0.0)
    motion = JointMotion(full.joint_names, full.q0,
                         {k: Trapezoid(0.0, T_END, 0.25, p.delta) for k, p in full.profiles.items()})
    return tree, state, motion


def random_state(tree: MultibodyTree, seed: int) -> TreeState:
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    R = axis_angle_matrix(axis / np.linalg.norm(axis), rng.uniform(0.3, 2.5))
    n = tree.n_joints
    return TreeState(rng.normal(size=3), matrix_to_quat(R), rng.normal(size=3), rng.normal(size=3),
                     rng.uniform(-3, 3, size=n), rng.normal(size=n))


def swap_base(n_joints: int) -> np.ndarray:
    """P with harness velocity [v, w, qd] = P @ DART velocity [w, v, qd] (DART 6.20 FreeJoint is world-aligned)."""
    P = np.zeros((6 + n_joints, 6 + n_joints))
    P[0:3, 3:6] = np.eye(3)
    P[3:6, 0:3] = np.eye(3)
    P[6:, 6:] = np.eye(n_joints)
    return P


# --------------------------------------------------------------------------- independent references
def momentum_map(tree: MultibodyTree, R: np.ndarray, P: np.ndarray) -> np.ndarray:
    """[linear momentum; angular momentum about the world origin] = A @ [v_base, w_base, qd] (vectorised)."""
    m = np.array([b.mass for b in tree.bodies])
    com = P + np.einsum("iab,ib->ia", R, np.array([b.com for b in tree.bodies]))
    Iw = np.einsum("iab,ibc,idc->iad", R, np.array([b.inertia for b in tree.bodies]), R)
    Sc = skew(com)
    G = Iw - m[:, None, None] * (Sc @ Sc)
    mc = m[:, None] * com
    mask = K.support(tree).astype(float)
    axes, anchors = K.world_axes(tree, R, P)
    Gs, mcs, ms = np.einsum("jn,nab->jab", mask, G), mask @ mc, mask @ m
    A = np.zeros((6, tree.nv))
    M, mc_tot, p0 = m.sum(), mc.sum(axis=0), P[0]
    A[0:3, 0:3] = M * np.eye(3)
    A[0:3, 3:6] = -skew(mc_tot - M * p0)
    A[3:6, 0:3] = skew(mc_tot)
    A[3:6, 3:6] = G.sum(axis=0) + skew(mc_tot) @ skew(p0)
    A[0:3, 6:] = np.cross(axes, mcs - ms[:, None] * anchors).T
    A[3:6, 6:] = (np.einsum("jab,jb->ja", Gs, axes) + np.cross(mcs, np.cross(anchors, axes))).T
    return A


def base_velocity(tree, p, quat, q, qd, H0):
    R, P = K.body_poses(tree, quat_to_matrix(quat), p, q)
    A = momentum_map(tree, R, P)
    x = np.linalg.solve(A[:, :6], H0 - A[:, 6:] @ qd)
    return x[:3], x[3:]


def rk4_reference(tree, state, motion, h, t_end):
    """Base pose on the grid k*h from momentum conservation (the joints follow the profile exactly)."""
    R, P = K.body_poses(tree, state.base_rotation, state.base_position, state.q)
    H0 = momentum_map(tree, R, P) @ state.velocity_vector()
    p, qt = state.base_position.copy(), state.base_quat.copy()

    def f(t, pt, p, qt):
        q, qd, _ = motion.evaluate(t, piece_time=pt)
        v, w = base_velocity(tree, p, qt, q, qd, H0)
        return v, 0.5 * quat_multiply(np.concatenate([[0.0], w]), qt)

    out = {0: (p.copy(), qt.copy())}
    for k in range(int(round(t_end / h))):
        t0, t1 = k * h, (k + 1) * h
        pt = 0.5 * (t0 + t1)
        k1 = f(t0, pt, p, qt)
        k2 = f(t0 + h / 2, pt, p + h / 2 * k1[0], qt + h / 2 * k1[1])
        k3 = f(t0 + h / 2, pt, p + h / 2 * k2[0], qt + h / 2 * k2[1])
        k4 = f(t1, pt, p + h * k3[0], qt + h * k3[1])
        p = p + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        qt = qt + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        qt = qt / np.linalg.norm(qt)
        out[k + 1] = (p.copy(), qt.copy())
    return out, H0


def newton_euler_hybrid(tree: MultibodyTree, state: TreeState, qdd: np.ndarray):
    """Joint torques and base acceleration [a_origin, alpha] (world) for a free, unloaded base.

    Plain recursive Newton-Euler in world coordinates; the base acceleration solves base wrench = 0
    (the wrench is affine in it, its 6x6 matrix taken column by column).
    """
    bs = K.body_states(tree, state)
    m = np.array([b.mass for b in tree.bodies])
    Iw = np.einsum("iab,ibc,idc->iad", bs.R, np.array([b.inertia for b in tree.bodies]), bs.R)
    axes, anchors = K.world_axes(tree, bs.R, bs.origin)
    w, qd = bs.w, state.qd

    def wrenches(a0, al0):
        N = tree.n_bodies
        al, ao = np.empty((N, 3)), np.empty((N, 3))
        al[0], ao[0] = al0, a0
        for j, joint in enumerate(tree.joints):
            Pj, C = joint.parent, joint.child
            r = bs.origin[C] - bs.origin[Pj]
            al[C] = al[Pj] + np.cross(w[Pj], axes[j] * qd[j]) + axes[j] * qdd[j]
            ao[C] = ao[Pj] + np.cross(al[Pj], r) + np.cross(w[Pj], np.cross(w[Pj], r))
        c = bs.com - bs.origin
        ac = ao + np.cross(al, c) + np.cross(w, np.cross(w, c))
        f = m[:, None] * ac
        n = np.einsum("iab,ib->ia", Iw, al) + np.cross(w, np.einsum("iab,ib->ia", Iw, w))
        F, L = f.copy(), n + np.cross(bs.com, f)  # force, moment about the world origin
        for joint in reversed(tree.joints):
            F[joint.parent] += F[joint.child]
            L[joint.parent] += L[joint.child]
        tau = np.array([axes[j] @ (L[j + 1] - np.cross(anchors[j], F[j + 1])) for j in range(tree.n_joints)])
        base = np.concatenate([F[0], L[0] - np.cross(bs.origin[0], F[0])])
        return base, tau

    W0, _ = wrenches(np.zeros(3), np.zeros(3))
    Kb = np.empty((6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = 1.0
        Kb[:, k] = wrenches(e[:3], e[3:])[0] - W0
    x = np.linalg.solve(Kb, -W0)
    base, tau = wrenches(x[:3], x[3:])
    assert np.max(np.abs(base)) < 1e-9 * max(1.0, np.max(np.abs(W0)))
    return tau, x


def run_dart(tree, state, motion, h, t_end, tracking="velocity", record=None):
    eng = DartEngine(dt=h, tracking=tracking)
    eng.load(tree, state, 0.0)
    out = {}
    for k in range(int(round(t_end / h))):
        t0, t1 = k * h, (k + 1) * h
        eng.step(t0, t1, motion)
        if record is None or (k + 1) in record:
            out[k + 1] = eng.state()
    return eng, out


# --------------------------------------------------------------------------- model
def test_registry_resolves_dart():
    assert engine_class("dart") is DartEngine
    assert DartEngine.name == "dart" and DartEngine.nominal_order == 1


@pytest.mark.parametrize("stage", [0, 1, 2])
def test_skeleton_matches_canonical_model(trees, stage):
    tree = trees[stage]
    eng = DartEngine()
    st = random_state(tree, seed=stage)
    eng.load(tree, st)
    skel = eng.skel
    assert skel.getNumDofs() == tree.nv
    assert [n.getName() for n in eng.nodes] == tree.body_names
    assert [j.getName() for j in eng.joints] == tree.joint_names
    assert abs(skel.getMass() - tree.total_mass) < 1e-12 * tree.total_mass

    bs = K.body_states(tree, st)
    m = np.array([b.mass for b in tree.bodies])
    np.testing.assert_allclose(skel.getCOM(), m @ bs.com / m.sum(), rtol=0, atol=1e-12)

    # DART's generalized velocity is [w_world, v_world, qd] for the FreeJoint in 6.20: its relative
    # Jacobian maps it to the body-frame spatial velocity with diag(R^T, R^T)
    R = st.base_rotation
    np.testing.assert_allclose(eng.free.getRelativeJacobian(), np.kron(np.eye(2), R.T), rtol=0, atol=1e-14)
    P = swap_base(tree.n_joints)
    np.testing.assert_allclose(skel.getVelocities(), P.T @ st.velocity_vector(), rtol=0, atol=1e-14)
    M_dart = skel.getMassMatrix()
    M_harness = K.mass_matrix(tree, st)
    np.testing.assert_allclose(M_dart, P.T @ M_harness @ P, rtol=0, atol=1e-9)
    assert abs(skel.computeKineticEnergy() - 0.5 * st.velocity_vector() @ M_harness @ st.velocity_vector()) < 1e-9

    # body states read from DART's body nodes equal the harness's forward kinematics
    ds = eng.body_states()
    for name in ("R", "origin", "com", "v", "w"):
        np.testing.assert_allclose(getattr(ds, name), getattr(bs, name), rtol=0, atol=1e-12, err_msg=name)


def test_state_round_trip(stage1):
    tree, _, _ = stage1
    st = random_state(tree, seed=11)
    st.base_quat = -st.base_quat  # the other sign of the same rotation
    eng = DartEngine()
    eng.load(tree, st)
    out = eng.state()
    np.testing.assert_allclose(quat_to_matrix(out.base_quat), st.base_rotation, rtol=0, atol=1e-14)
    assert out.base_quat[0] >= 0
    for name in ("base_position", "base_linear_velocity", "base_angular_velocity", "q", "qd"):
        np.testing.assert_allclose(getattr(out, name), getattr(st, name), rtol=0, atol=1e-13, err_msg=name)
    # joint angles beyond pi are kept (DART's revolute DOFs are "cyclic" but positions are not wrapped)
    st.q[:] = 4.0
    eng.set_state(st)
    assert np.allclose(eng.state().q, 4.0, rtol=0, atol=1e-15)


def test_world_has_no_gravity_damping_limits_contacts_or_sleep(stage1):
    tree, state, _ = stage1
    eng = DartEngine(dt=1e-3)
    eng.load(tree, state)
    assert np.all(eng.world.getGravity() == 0.0) and np.all(eng.skel.getGravity() == 0.0)
    # dartpy's defaults, which load replaces: Earth gravity on worlds and skeletons
    np.testing.assert_array_equal(dart.simulation.World("default").getGravity(), [0.0, 0.0, -9.81])
    np.testing.assert_array_equal(dart.dynamics.Skeleton("default").getGravity(), [0.0, 0.0, -9.81])
    assert not eng.world.getDeactivationOptions().mEnabled
    assert all(n.getNumShapeNodes() == 0 for n in eng.nodes)
    hold = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), {})
    # at rest with the joints held: nothing moves, exactly (no gravity, springs or contacts)
    p0 = eng.skel.getPositions().copy()
    for k in range(200):
        eng.step(k * 1e-3, (k + 1) * 1e-3, hold)
    assert np.all(eng.skel.getPositions() == p0) and np.all(eng.skel.getVelocities() == 0.0)
    assert eng.world.getLastCollisionResult().getNumContacts() == 0
    # a slow drift below DART's default sleep thresholds (0.01 m/s, 0.05 rad/s, 0.5 s) keeps going
    slow = state.copy()
    slow.base_linear_velocity = np.array([1e-3, 0.0, 0.0])
    eng.load(tree, slow)
    for k in range(1500):
        eng.step(k * 1e-3, (k + 1) * 1e-3, hold)
    np.testing.assert_allclose(eng.state().base_position, state.base_position + [1.5e-3, 0, 0], rtol=0, atol=1e-12)
    assert eng.world.getLastCollisionResult().getNumContacts() == 0


def test_gravity_comes_from_the_tree(stage1):
    tree, state, _ = stage1
    g = np.array([0.0, 0.0, -1.62])
    moon = MultibodyTree(tree.bodies, tree.joints, gravity=g, label="moon")
    eng = DartEngine(dt=1e-3)
    eng.load(moon, state)
    hold = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), {})
    for k in range(10):
        eng.step(k * 1e-3, (k + 1) * 1e-3, hold)
    s = eng.state()
    np.testing.assert_allclose(s.base_linear_velocity, 10e-3 * g, rtol=0, atol=1e-14)
    np.testing.assert_allclose(s.base_angular_velocity, 0.0, rtol=0, atol=1e-14)
    # gravity does no work on held joints in free fall: the torques vanish
    assert np.max(np.abs(eng.last_step_torques)) < 1e-10


def test_step_semantics_and_step_torques(stage1):
    """world.step is semi-implicit Euler; the ACCELERATION command is the joint acceleration; the torques
    DART applied over a step are its hybrid inverse dynamics at the step's start state."""
    tree, state, motion = stage1
    h = 1e-3
    eng = DartEngine(dt=h)
    eng.load(tree, state)
    for k in range(40):
        eng.step(k * h, (k + 1) * h, motion)
    t0 = 40 * h
    tau_expected = eng.joint_torques(t0 + 0.5 * h, motion, motion.side_time(t0 + 0.5 * h, "left"))  # same piece, same state
    q0, v0 = eng.skel.getPositions().copy(), eng.skel.getVelocities().copy()
    eng.step(t0, t0 + h, motion)
    a0 = eng.skel.getAccelerations()
    np.testing.assert_allclose(a0[6:], motion.evaluate(t0 + 0.5 * h)[2], rtol=0, atol=1e-12)
    np.testing.assert_allclose(eng.skel.getVelocities(), v0 + h * a0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(eng.skel.getPositions()[6:], q0[6:] + h * eng.skel.getVelocities()[6:], rtol=0, atol=1e-15)
    np.testing.assert_allclose(eng.last_step_torques, tau_expected, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(eng.last_step_torques)) > 1.0

    # dartpy's default world.step() (resetCommand=True) uses the command but then zeroes the joint
    # forces and commands: the torques are lost, which is why the adapter steps with step(False)
    eng2 = DartEngine(dt=h)
    eng2.load(tree, eng.state())
    cmd = np.concatenate([np.zeros(6), motion.evaluate(t0 + 1.5 * h)[2]])
    eng2.skel.setCommands(cmd)
    eng2.world.step()
    assert np.all(eng2.skel.getForces() == 0.0) and np.all(eng2.skel.getCommands() == 0.0)
    eng.step(t0 + h, t0 + 2 * h, motion)
    np.testing.assert_allclose(eng2.skel.getVelocities(), eng.skel.getVelocities(), rtol=0, atol=1e-15)


def test_errors_are_engine_errors(stage1):
    tree, state, motion = stage1
    eng = DartEngine(dt=1e-3)
    eng.load(tree, state)
    with pytest.raises(EngineError):
        eng.step(0.1, 0.1, motion)
    with pytest.raises(EngineError):
        DartEngine(tracking="exact")
    bad = state.copy()
    bad.base_angular_velocity = np.array([np.nan, 0.0, 0.0])
    with pytest.raises(EngineError, match="non-finite"):
        eng.load(tree, bad)
    # a blow-up inside DART (which zeroes non-finite accelerations itself) still surfaces
    eng.load(tree, state)
    eng.skel.setVelocities(np.full(tree.nv, np.inf))
    with pytest.raises(EngineError, match="non-finite"):
        eng.step(0.0, 1e-3, motion)


# --------------------------------------------------------------------------- prescribed motion
@pytest.fixture(scope="module")
def reference(stage1):
    tree, state, motion = stage1
    # RK4 on the momentum map at 1 ms (breakpoints on the grid, piece chosen at the step midpoint): its
    # error is ~1e-14 rad against RK4 at 0.5 ms (measured while writing this test), far below DART's
    out, H0 = rk4_reference(tree, state, motion, 1e-3, T_END)
    return out, H0


def test_momentum_map_matches_harness(stage1):
    tree, _, _ = stage1
    st = random_state(tree, seed=5)
    R, P = K.body_poses(tree, st.base_rotation, st.base_position, st.q)
    np.testing.assert_allclose(momentum_map(tree, R, P), K.momentum_matrix(tree, R, P), rtol=0, atol=1e-10)


@pytest.fixture(scope="module")
def dart_runs(stage1):
    tree, state, motion = stage1
    runs = {}
    for h in (1e-3, 5e-4):
        runs[h] = run_dart(tree, state, motion, h, T_END)[1]
    return runs


def test_joints_follow_the_profile(stage1, dart_runs):
    """Velocity tracking: qd exact at every step end, q ahead by exactly (h/2) qd_ref (first order)."""
    tree, state, motion = stage1
    for h, states in dart_runs.items():
        ks = sorted(states)
        ref = [motion.evaluate(k * h, piece_time=(k - 0.5) * h) for k in ks]
        q = np.array([states[k].q for k in ks])
        qd = np.array([states[k].qd for k in ks])
        q_ref = np.array([r[0] for r in ref])
        qd_ref = np.array([r[1] for r in ref])
        np.testing.assert_allclose(qd, qd_ref, rtol=0, atol=1e-11)
        np.testing.assert_allclose(q - q_ref, 0.5 * h * (qd_ref - state.qd), rtol=0, atol=1e-11)
        vmax = max(p.v_max for p in motion.profiles.values())
        assert np.max(np.abs(q - q_ref)) == pytest.approx(0.5 * h * vmax, rel=1e-6)
        assert np.max(np.abs(q[-1] - motion.evaluate(T_END)[0])) < 1e-11  # back on the profile


def test_position_tracking_option(stage1):
    tree, state, motion = stage1
    h = 1e-3
    _, states = run_dart(tree, state, motion, h, 0.5, tracking="position")
    amax = max(p.accel for p in motion.profiles.values())
    for k, s in states.items():
        q_ref, qd_ref, _ = motion.evaluate(k * h, piece_time=(k - 0.5) * h)
        np.testing.assert_allclose(s.q, q_ref, rtol=0, atol=1e-12)
        assert np.max(np.abs(s.qd - qd_ref)) <= 0.5 * h * amax * (1 + 1e-9)


def test_base_attitude_converges_first_order(stage1, reference, dart_runs):
    tree, state, motion = stage1
    ref, H0 = reference
    h_ref = 1e-3
    errs = {}
    for h, states in dart_runs.items():
        e = []
        for k, s in states.items():
            kr = k * h / h_ref
            if abs(kr - round(kr)) < 1e-9:
                e.append(rotation_angle(s.base_rotation.T @ quat_to_matrix(ref[int(round(kr))][1])))
        errs[h] = max(e)
    total = rotation_angle(quat_to_matrix(ref[len(ref) - 1][1]))
    order = np.log2(errs[1e-3] / errs[5e-4])
    print(f"\nDART base attitude error: h=1ms {errs[1e-3]:.3e} rad, h=0.5ms {errs[5e-4]:.3e} rad, "
          f"order {order:.3f}, base rotation {total:.4f} rad")
    assert 0.7 < order < 1.5
    # first-order bound: the error of a first-order step is h times the variation it misses; the base's
    # angular velocity varies by sum|dw| over the motion (from the reference); measured: 0.39 of it
    w_var = 0.0
    w_prev = np.zeros(3)
    for k in range(1, len(ref)):
        q, qd, _ = motion.evaluate(k * h_ref, piece_time=(k - 0.5) * h_ref)
        _, w = base_velocity(tree, ref[k][0], ref[k][1], q, qd, H0)
        w_var += np.linalg.norm(w - w_prev)
        w_prev = w
    print(f"first-order bound h * sum|dw| = {1e-3 * w_var:.3e} rad at 1 ms")
    for h, err in errs.items():
        assert err < h * w_var, (h, err, h * w_var)
    # the base really turned (the check is not vacuous), and the error is the first-order term: the
    # Richardson combination 2 e(h/2) - e(h) of the error rotation vectors nearly cancels
    assert total > 100 * errs[1e-3]
    R_ref = quat_to_matrix(ref[int(round(T_END / h_ref))][1])
    e1 = rotation_vector(R_ref.T @ dart_runs[1e-3][int(round(T_END / 1e-3))].base_rotation)
    e2 = rotation_vector(R_ref.T @ dart_runs[5e-4][int(round(T_END / 5e-4))].base_rotation)
    assert np.linalg.norm(2 * e2 - e1) < 0.1 * np.linalg.norm(e2)


def test_momentum_drift_is_first_order(stage1, reference, dart_runs):
    """DART's semi-implicit Euler does not conserve the system momentum exactly during the motion; the
    drift halves with h (and the motion ends with a small residual base rate)."""
    tree, _, _ = stage1
    _, H0 = reference
    drift = {}
    for h, states in dart_runs.items():
        s = states[len(states)]
        R, P = K.body_poses(tree, s.base_rotation, s.base_position, s.q)
        drift[h] = np.linalg.norm(momentum_map(tree, R, P) @ s.velocity_vector() - H0)
    print(f"\nmomentum drift at t=1 s: h=1ms {drift[1e-3]:.3e}, 0.5ms {drift[5e-4]:.3e}; "
          f"final base rate {np.linalg.norm(dart_runs[1e-3][1000].base_angular_velocity):.3e} rad/s at 1 ms")
    assert 1.7 < drift[1e-3] / drift[5e-4] < 2.3


# --------------------------------------------------------------------------- torques
@pytest.mark.parametrize("t_fix", [0.1, 0.6])
def test_torques_match_newton_euler_at_the_same_state(stage1, t_fix):
    tree, state, motion = stage1
    h = 1e-3
    eng = DartEngine(dt=h)
    eng.load(tree, state)
    for k in range(int(round(t_fix / h))):
        eng.step(k * h, (k + 1) * h, motion)
    s = eng.state()
    tau = eng.joint_torques(t_fix, motion, motion.side_time(t_fix, "left"))
    qdd = motion.evaluate(t_fix, piece_time=t_fix - 1e-9)[2]
    tau_ne, acc_ne = newton_euler_hybrid(tree, s, qdd)
    scale = np.max(np.abs(tau_ne))
    assert scale > 1e-3
    np.testing.assert_allclose(tau, tau_ne, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(eng.base_acceleration(), acc_ne, rtol=0, atol=1e-9 * max(1.0, np.max(np.abs(acc_ne))))


def test_breakpoint_sides(stage1):
    tree, state, motion = stage1
    eng = DartEngine(dt=1e-3)
    eng.load(tree, state)
    left, right = eng.joint_torques(0.25, motion, motion.side_time(0.25, "left")), eng.joint_torques(0.25, motion, motion.side_time(0.25, "right"))
    s = eng.state()
    np.testing.assert_allclose(left, newton_euler_hybrid(tree, s, motion.evaluate(0.25, piece_time=0.2)[2])[0], atol=1e-9)
    np.testing.assert_allclose(right, newton_euler_hybrid(tree, s, motion.evaluate(0.25, piece_time=0.3)[2])[0], atol=1e-9)
    assert np.max(np.abs(left - right)) > 1.0


@pytest.mark.parametrize("t_fix", [0.1, 0.6])
def test_torques_match_reference_to_first_order(stage1, reference, t_fix):
    """Against Newton-Euler at the reference state (profile q, qd; RK4 base): the difference comes from
    DART's O(h) state error, so it must halve with h; it is essentially the effect of the known joint lead
    (h/2) qd_ref (measured 1.00x at t = 0.1 s, 1.03x at 0.6 s), asserted within 2x of it."""
    tree, state, motion = stage1
    ref, H0 = reference
    k_ref = int(round(t_fix / 1e-3))
    q, qd, _ = motion.evaluate(t_fix, piece_time=t_fix - 1e-9)
    qdd = motion.evaluate(t_fix, piece_time=t_fix - 1e-9)[2]
    p, quat = ref[k_ref]
    v, w = base_velocity(tree, p, quat, q, qd, H0)
    ref_state = TreeState(p, quat, v, w, q, qd)
    tau_ref, _ = newton_euler_hybrid(tree, ref_state, qdd)
    diffs = {}
    for h in (1e-3, 5e-4):
        eng = DartEngine(dt=h)
        eng.load(tree, state)
        for k in range(int(round(t_fix / h))):
            eng.step(k * h, (k + 1) * h, motion)
        diffs[h] = np.max(np.abs(eng.joint_torques(t_fix, motion, motion.side_time(t_fix, "left")) - tau_ref))
    lead = ref_state.copy()
    lead.q = q + 0.5 * 1e-3 * qd
    predicted = np.max(np.abs(newton_euler_hybrid(tree, lead, qdd)[0] - tau_ref))
    print(f"\nt={t_fix}: |dtau| h=1ms {diffs[1e-3]:.3e}, 0.5ms {diffs[5e-4]:.3e} N m; "
          f"from the joint lead alone {predicted:.3e}; |tau| {np.max(np.abs(tau_ref)):.3e}")
    assert 1.6 < diffs[1e-3] / diffs[5e-4] < 2.4
    assert diffs[1e-3] < 2.0 * predicted
