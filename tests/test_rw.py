"""Native R-W solver: topology matrices, eq. (28) against Pinocchio, mixed dynamics, RK4, the engine."""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from adapters.base import EngineError
from adapters.rw import dynamics as dyn
from adapters.rw.adapter import RWEngine
from adapters.rw.integrator import Stepper, base_rates
from adapters.rw.matrices import build_model, com_positions, world_path_vectors
from harness.model import kinematics as hk
from harness.model.conventions import axis_angle_matrix, quat_to_matrix, quat_xyzw, rotation_angle
from harness.mission.plan import stage_motion_profiles, stage_trees
from harness.model.motion import JointMotion, Trapezoid
from harness.mission.plan import load_scenario
from harness.model.topology import incidence_matrix, path_matrix
from harness.model.tree import Body, Joint, MultibodyTree, TreeState

pin = pytest.importorskip("pinocchio")

from conftest import PAPER as SCENARIO  # noqa: E402
GRAVITY = np.array([0.4, -9.81, 1.3])


@functools.lru_cache(maxsize=1)
def _scenario():
    return load_scenario(SCENARIO)


@functools.lru_cache(maxsize=1)
def _stage_trees():
    return tuple(stage_trees(_scenario()))


def chain_tree(n_bodies: int, seed: int = 0, gravity=(0.0, 0.0, 0.0)) -> MultibodyTree:
    """A long serial chain with random axes, offsets and full inertia tensors (base much heavier; its
    CoM off its frame origin, to exercise the general case c_11 != 0)."""
    rng = np.random.default_rng(seed)
    bodies = [Body("B1", 800.0, np.array([0.05, -0.02, 0.03]), np.array([[300.0, 5.0, -3.0], [5.0, 320.0, 2.0], [-3.0, 2.0, 280.0]]))]
    joints = []
    for i in range(1, n_bodies):
        A = rng.normal(size=(3, 3))
        bodies.append(Body(f"B{i + 1}", 3.0 + rng.random(), rng.normal(size=3) * 0.05 + 0.1, A @ A.T * 0.01 + 0.02 * np.eye(3)))
        axis = rng.normal(size=3)
        origin = np.array([0.5, 0.3, 0.1]) if i == 1 else 0.2 + 0.02 * rng.normal(size=3)
        joints.append(Joint(f"m{i}", i, i - 1, i, axis / np.linalg.norm(axis), origin))
    return MultibodyTree(tuple(bodies), tuple(joints), np.asarray(gravity, dtype=float), f"chain{n_bodies}")


def random_state(tree: MultibodyTree, rng) -> TreeState:
    n = tree.n_joints
    axis = rng.normal(size=3)
    R = axis_angle_matrix(axis / np.linalg.norm(axis), rng.uniform(0.3, 2.5))
    st = TreeState.at_rest(n, position=rng.normal(size=3), R=R)
    st.base_linear_velocity = rng.normal(size=3)
    st.base_angular_velocity = rng.normal(size=3)
    st.q = rng.uniform(-np.pi, np.pi, size=n)
    st.qd = rng.normal(size=n)
    return st


def rw_kinematics(model, st: TreeState):
    return dyn.kinematics(model, st.base_position, st.base_rotation, st.base_linear_velocity, st.base_angular_velocity, st.q, st.qd)


# ---------------------------------------------------------------------------------------------
# Pinocchio model built here, independently of adapters/pinocchio.py


def pin_model(tree: MultibodyTree):
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    b0 = tree.bodies[0]
    model.appendBodyToJoint(jid, pin.Inertia(b0.mass, np.asarray(b0.com), np.asarray(b0.inertia)), pin.SE3.Identity())
    for joint in tree.joints:
        jid = model.addJoint(
            joint.parent + 1,
            pin.JointModelRevoluteUnaligned(np.asarray(joint.axis, float)),
            pin.SE3(np.eye(3), np.asarray(joint.origin, float)),
            joint.name,
        )
        b = tree.bodies[joint.child]
        model.appendBodyToJoint(jid, pin.Inertia(b.mass, np.asarray(b.com), np.asarray(b.inertia)), pin.SE3.Identity())
    model.gravity = pin.Motion(np.asarray(tree.gravity, float), np.zeros(3))  # default is -9.81 z
    return model


def pin_state(st: TreeState):
    """Pinocchio q (quaternion x, y, z, w) and v (base twist in the base frame) and G (nu_h = G nu_pin)."""
    R = st.base_rotation
    q = np.concatenate([st.base_position, quat_xyzw(st.base_quat), st.q])
    v = np.concatenate([R.T @ st.base_linear_velocity, R.T @ st.base_angular_velocity, st.qd])
    G = np.eye(6 + len(st.q))
    G[0:3, 0:3] = R
    G[3:6, 3:6] = R
    return q, v, G


def pin_to_world_acceleration(st: TreeState, a_pin: np.ndarray) -> np.ndarray:
    """d/dt of the local-frame twist -> d/dt [v world, w world, qd]: v' = R a_lin + w x v, w' = R a_ang."""
    R = st.base_rotation
    out = a_pin.copy()
    out[0:3] = R @ a_pin[0:3] + np.cross(st.base_angular_velocity, st.base_linear_velocity)
    out[3:6] = R @ a_pin[3:6]
    return out


def world_to_pin_acceleration(st: TreeState, a_h: np.ndarray) -> np.ndarray:
    R = st.base_rotation
    out = a_h.copy()
    out[0:3] = R.T @ (a_h[0:3] - np.cross(st.base_angular_velocity, st.base_linear_velocity))
    out[3:6] = R.T @ a_h[3:6]
    return out


def trees_with_gravity():
    out = []
    for t in _stage_trees():
        out.append(t)
        out.append(dataclasses.replace(t, gravity=GRAVITY, label=t.label + " + g"))
    out.append(chain_tree(25, seed=3, gravity=GRAVITY))
    return out


# ---------------------------------------------------------------------------------------------
# Topology matrices (Section 3.3)


def test_paper_example_matrices():
    """The paper's 6-body example: printed T^T, the C and d sparsity patterns, and d14 = d13."""
    L = [0, 1, 1, 3, 1, 1]
    T_printed_transposed = -np.array(
        [
            [1, 0, 0, 0, 0, 0],
            [1, 1, 0, 0, 0, 0],
            [1, 0, 1, 0, 0, 0],
            [1, 0, 1, 1, 0, 0],
            [1, 0, 0, 0, 1, 0],
            [1, 0, 0, 0, 0, 1],
        ]
    )
    T = path_matrix(L)
    S = incidence_matrix(L)
    assert np.array_equal(T.T, T_printed_transposed)
    assert np.array_equal(S @ T, np.eye(6, dtype=int))
    rng = np.random.default_rng(7)
    bodies = [Body("B1", 10.0, np.zeros(3), np.eye(3))] + [
        Body(f"B{i + 1}", 1.0, rng.normal(size=3) * 0.1, np.eye(3) * 0.1) for i in range(1, 6)
    ]
    joints = [Joint(f"m{j}", j, L[j] - 1, j, np.array([1.0, 0, 0]), rng.normal(size=3)) for j in range(1, 6)]
    model = build_model(MultibodyTree(tuple(bodies), tuple(joints)))
    c_pattern = np.array(
        [[1, 1, 1, 0, 1, 1], [0, 1, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]
    )
    d_pattern = np.array(
        [[1, 1, 1, 1, 1, 1], [0, 1, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]
    )
    # c_11 = d_11 = 0 here (H1 sits at the base CoM); every other pattern entry is a nonzero vector
    c_pattern[0, 0] = d_pattern[0, 0] = 0
    assert np.array_equal(np.linalg.norm(model.C, axis=2) > 0, c_pattern.astype(bool))
    assert np.array_equal(np.linalg.norm(model.d, axis=2) > 0, d_pattern.astype(bool))
    assert np.array_equal(model.d[0, 3], model.d[0, 2])  # d14 = d13 (both lead to H3)
    # signs: C_ij = +c_ij for an outboard hinge, -c_ii for the inboard one
    assert np.array_equal(model.C[2, 3], model.c[2, 3]) and np.array_equal(model.C[2, 2], -model.c[2, 2])


@pytest.mark.parametrize("k", [0, 1, 2])
def test_stage_tree_matrices(k):
    tree = _stage_trees()[k]
    model = build_model(tree)
    N = tree.n_bodies
    assert np.array_equal(model.S @ model.T, np.eye(N, dtype=int))
    assert np.array_equal(model.L, tree.parents)
    # d = -C T (eq. after 11) against the path vectors built from their definition: in body k, from
    # H_k (the body frame origin) to the next hinge towards body i, or to the CoM when k = i
    support = hk.support(tree)  # support[j, i]: joint j on body i's path
    on_path = np.zeros((N, N), dtype=bool)
    on_path[0, :] = True
    on_path[1:, :] = support
    d_def = np.zeros((N, N, 3))
    for i in range(N):
        for kk in range(N):
            if not on_path[kk, i]:
                continue
            if kk == i:
                d_def[kk, i] = tree.bodies[kk].com
            else:
                nxt = [j for j in range(1, N) if tree.joints[j - 1].parent == kk and on_path[j, i]]
                assert len(nxt) == 1
                d_def[kk, i] = tree.joints[nxt[0] - 1].origin
    assert np.allclose(model.d, d_def, rtol=0, atol=1e-15)
    assert np.array_equal(model.d, -np.einsum("kja,ji->kia", model.C, model.T))
    # r_i = r_0 - sum_k T_ki d_ki reproduces the harness's recursive CoM positions
    rng = np.random.default_rng(k)
    for _ in range(3):
        st = random_state(tree, rng)
        bs = hk.body_states(tree, st)
        R = dyn.orientations(model, st.base_rotation, st.q)
        assert np.allclose(R, bs.R, rtol=0, atol=1e-14)
        d_world = world_path_vectors(model, R)
        r_explicit = st.base_position - np.einsum("ki,kia->ia", model.T, d_world)
        assert np.allclose(r_explicit, bs.com, rtol=0, atol=1e-13)
        assert np.allclose(com_positions(model, st.base_position, R), bs.com, rtol=0, atol=1e-13)
        kin = rw_kinematics(model, st)
        assert np.allclose(kin.a, bs.origin, rtol=0, atol=1e-13)
        assert np.allclose(kin.omega, bs.w, rtol=0, atol=1e-13)
        assert np.allclose(dyn.com_velocities(model, kin), bs.v, rtol=0, atol=1e-13)


# ---------------------------------------------------------------------------------------------
# Eq. (28) against Pinocchio


def test_jacobians_match_harness():
    tree = _stage_trees()[1]
    model = build_model(tree)
    st = random_state(tree, np.random.default_rng(11))
    kin = rw_kinematics(model, st)
    alpha, beta = dyn.jacobians(model, kin)
    R, p = hk.body_poses(tree, st.base_rotation, st.base_position, st.q)
    Jv, Jw, _ = hk.com_jacobians(tree, R, p)
    assert np.allclose(alpha, Jv, rtol=0, atol=1e-13)
    assert np.allclose(beta, Jw, rtol=0, atol=1e-15)


@pytest.mark.parametrize("tree", trees_with_gravity(), ids=lambda t: t.label)
def test_Z_z_against_pinocchio(tree):
    model = build_model(tree)
    pm = pin_model(tree)
    data = pm.createData()
    rng = np.random.default_rng(42)
    for _ in range(3):
        st = random_state(tree, rng)
        kin = rw_kinematics(model, st)
        Z, z = dyn.equations_of_motion(model, kin, tree.gravity)
        q, v, G = pin_state(st)
        M_pin = pin.crba(pm, data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        h_pin = pin.nonLinearEffects(pm, data, q, v)
        M_h = G @ M_pin @ G.T
        # z = M_h c - G h_pin with c = [w x v; 0; 0] (derivative of the world-frame base velocity)
        c = np.zeros(tree.nv)
        c[0:3] = np.cross(st.base_angular_velocity, st.base_linear_velocity)
        z_ref = M_h @ c - G @ h_pin
        assert np.linalg.norm(Z - M_h) <= 1e-10 * np.linalg.norm(M_h)
        assert np.linalg.norm(Z - Z.T) <= 1e-14 * np.linalg.norm(Z)
        assert np.linalg.norm(dyn.base_inertia(model, kin) - Z[:6, :6]) <= 1e-13 * np.linalg.norm(Z[:6, :6])
        assert np.linalg.norm(z - z_ref) <= 1e-10 * max(np.linalg.norm(z_ref), np.linalg.norm(M_h) * 1e-6)
        # and the harness's own recursive mass matrix
        assert np.linalg.norm(Z - hk.mass_matrix(tree, st)) <= 1e-12 * np.linalg.norm(Z)

        # forward dynamics with random joint torques: world-frame base and joint accelerations
        tau = rng.normal(size=tree.n_joints) * 5.0
        a_rw = dyn.forward_from_full(Z, z, tau)
        a_pin = pin.aba(pm, data, q, v, np.concatenate([np.zeros(6), tau]))
        a_ref = pin_to_world_acceleration(st, a_pin)
        assert np.linalg.norm(a_rw - a_ref) <= 1e-10 * np.linalg.norm(a_ref)

        # mixed dynamics: efficient == partitioned full eq. (28); torques == Pinocchio RNEA, whose base
        # rows must vanish at the mixed solution
        qdd = rng.normal(size=tree.n_joints)
        acc_full, tau_full = dyn.mixed_from_full(Z, z, qdd)
        acc_fast, tau_fast = dyn.mixed_dynamics(model, kin, qdd, tree.gravity)
        assert np.linalg.norm(acc_fast - acc_full) <= 1e-12 * max(1.0, np.linalg.norm(acc_full))
        assert np.linalg.norm(tau_fast - tau_full) <= 1e-12 * np.linalg.norm(tau_full)
        acc_only, none = dyn.mixed_dynamics(model, kin, qdd, tree.gravity, torques=False)
        assert none is None and np.array_equal(acc_only, acc_fast)
        # the integrator's base-frame fast path (cached joint-only terms)
        cfg = dyn.configuration(model, st.q, st.qd, qdd)
        acc_cfg = dyn.base_acceleration(model, cfg, st.base_rotation, st.base_angular_velocity, tree.gravity)
        assert np.linalg.norm(acc_cfg - acc_fast) <= 1e-12 * max(1.0, np.linalg.norm(acc_fast))
        gen = pin.rnea(pm, data, q, v, world_to_pin_acceleration(st, np.concatenate([acc_fast, qdd])))
        scale = np.linalg.norm(gen) + np.linalg.norm(tau_fast)
        assert np.linalg.norm(gen[:6]) <= 1e-10 * scale
        assert np.linalg.norm(gen[6:] - tau_fast) <= 1e-10 * np.linalg.norm(tau_fast)


def test_free_fall_under_gravity():
    """Uniform gravity on a free tree: with joints locked the whole tree falls at g with no torques."""
    tree = dataclasses.replace(_stage_trees()[2], gravity=GRAVITY)
    model = build_model(tree)
    st = random_state(tree, np.random.default_rng(5))
    st.base_angular_velocity = np.zeros(3)
    st.qd = np.zeros(tree.n_joints)
    acc, tau = dyn.mixed_dynamics(model, rw_kinematics(model, st), np.zeros(tree.n_joints), tree.gravity)
    assert np.allclose(acc, np.concatenate([GRAVITY, np.zeros(3)]), rtol=0, atol=1e-13)
    assert np.allclose(tau, 0.0, rtol=0, atol=1e-11)


# ---------------------------------------------------------------------------------------------
# Integration


def short_motion(tree, k, duration=1.0, accel=0.25):
    """Stage k's joint moves compressed into ``duration`` seconds (fast: strong base reaction)."""
    m = stage_motion_profiles(_scenario(), k, tree, 0.0)
    return JointMotion(m.joint_names, m.q0, {n: Trapezoid(0.0, duration, accel, p.delta) for n, p in m.profiles.items()})


def momentum(tree, st):
    R, p = hk.body_poses(tree, st.base_rotation, st.base_position, st.q)
    return hk.momentum_matrix(tree, R, p) @ st.velocity_vector()


def gross_momentum(tree, st):
    """Sum of the bodies' momentum magnitudes (linear; angular about the world origin): the scale of
    the momentum exchanged inside the system."""
    bs = hk.body_states(tree, st)
    m = np.array([b.mass for b in tree.bodies])
    I = hk.world_inertias(tree, bs.R)
    lin = np.sum(m * np.linalg.norm(bs.v, axis=1))
    ang = np.sum(np.linalg.norm(np.cross(bs.com, m[:, None] * bs.v), axis=1)) + np.sum(
        np.linalg.norm(np.einsum("iab,ib->ia", I, bs.w), axis=1)
    )
    return lin, ang


@pytest.mark.parametrize("k", [0, 1, 2])
def test_momentum_conservation(k):
    """1 s of the paper's stage motion at h = 1 ms (through the 0.5 s breakpoint), spinning base."""
    tree = _stage_trees()[k]
    motion = stage_motion_profiles(_scenario(), k, tree, 0.0)
    st = TreeState.at_rest(tree.n_joints, position=[0.3, -0.2, 0.5])
    st.base_linear_velocity = np.array([0.01, -0.02, 0.005])
    st.base_angular_velocity = np.array([0.01, 0.02, -0.015])
    eng = RWEngine(dt=1e-3)
    eng.load(tree, st, 0.0)
    h0 = momentum(tree, eng.state())
    lin, ang = gross_momentum(tree, eng.state())
    dev = np.zeros(2)
    for i in range(1000):
        eng.step(i * 1e-3, (i + 1) * 1e-3, motion)
        if (i + 1) % 50 == 0:
            s = eng.state()
            dh = momentum(tree, s) - h0
            g = gross_momentum(tree, s)
            lin, ang = max(lin, g[0]), max(ang, g[1])
            dev = np.maximum(dev, [np.linalg.norm(dh[:3]), np.linalg.norm(dh[3:])])
    assert np.max(np.abs(eng.state().q)) > 0.01  # the joints did move
    assert dev[0] <= 1e-12 * lin, dev[0] / lin
    assert dev[1] <= 1e-12 * ang, dev[1] / ang


def test_rk4_order():
    """Final base attitude after a 1 s fast motion (stage 1's moves in 1 s instead of 10 s) with a
    spinning base, against a tiny-step solution: observed order ~4.  The momentum drift of the same
    runs is RK4's truncation error and shrinks at the same rate (RK4 conserves no nonlinear invariant
    exactly; this is why the 1e-12 conservation check runs at the paper's own motion rates)."""
    tree = _stage_trees()[0]
    model = build_model(tree)
    motion = short_motion(tree, 0)
    st = TreeState.at_rest(tree.n_joints, position=[0.1, 0.2, -0.3])
    st.base_linear_velocity = np.array([0.02, -0.01, 0.03])
    st.base_angular_velocity = np.array([0.05, -0.04, 0.03])
    y0 = np.concatenate([st.base_position, st.base_quat, st.base_linear_velocity, st.base_angular_velocity])
    h0 = momentum(tree, st)

    def run(h):
        y = y0.copy()
        stepper = Stepper(model)
        for i in range(round(1.0 / h)):  # steps land on the 0.25 s / 0.75 s breakpoints
            y, _ = stepper.step(y, i * h, (i + 1) * h, motion)
        q, qd, _ = motion.evaluate(1.0)
        end = TreeState(y[0:3], y[3:7], y[7:10], y[10:13], q, qd)
        return quat_to_matrix(y[3:7]), np.linalg.norm(momentum(tree, end) - h0)

    R_ref, _ = run(0.625e-3)
    runs = [run(h) for h in (10e-3, 5e-3, 2.5e-3)]
    errs = [rotation_angle(R.T @ R_ref) for R, _ in runs]
    drifts = [d for _, d in runs]
    orders = [np.log2(errs[0] / errs[1]), np.log2(errs[1] / errs[2])]
    assert errs[2] > 1e-12  # well above round-off, so the ratios mean something
    assert all(3.5 < p < 4.5 for p in orders), (errs, orders)
    drift_orders = [np.log2(drifts[0] / drifts[1]), np.log2(drifts[1] / drifts[2])]
    assert all(3.5 < p < 4.5 for p in drift_orders), (drifts, drift_orders)


@pytest.mark.parametrize("form", Stepper.FORMS)
def test_cached_rk4_matches_world_formulation(form):
    """The stepper (base-frame configurations, cached across steps) == RK4 on the world-frame
    right-hand side, step after step, through a profile breakpoint, with gravity; it forms two new
    configurations per step, one more where a breakpoint separates two steps' pieces."""
    tree = dataclasses.replace(_stage_trees()[2], gravity=GRAVITY)
    model = build_model(tree)
    motion = short_motion(tree, 2)
    y0 = np.concatenate([[0.1, 0.2, -0.3], [0.9, 0.1, -0.3, 0.2], [0.02, -0.01, 0.03], [0.05, -0.04, 0.03]])
    y0[3:7] /= np.linalg.norm(y0[3:7])
    stepper = Stepper(model, tree.gravity, form)
    y_fast, y_world, h = y0.copy(), y0.copy(), 0.05
    for i in range(8):  # the 0.25 s breakpoint is a step end
        t0, t1 = i * h, (i + 1) * h
        y_fast, joints = stepper.step(y_fast, t0, t1, motion)
        pt, tm = motion.piece_time(t0, t1), t0 + 0.5 * h
        k1 = base_rates(model, y_world, *motion.evaluate(t0, piece_time=pt), tree.gravity)
        k2 = base_rates(model, y_world + 0.5 * h * k1, *motion.evaluate(tm, piece_time=pt), tree.gravity)
        k3 = base_rates(model, y_world + 0.5 * h * k2, *motion.evaluate(tm, piece_time=pt), tree.gravity)
        k4 = base_rates(model, y_world + h * k3, *motion.evaluate(t1, piece_time=pt), tree.gravity)
        y_world = y_world + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        y_world[3:7] /= np.linalg.norm(y_world[3:7])
        assert np.allclose(y_fast, y_world, rtol=0, atol=1e-13), i
        assert all(np.array_equal(a, b) for a, b in zip(joints, motion.evaluate(t1, piece_time=pt)))
    assert stepper.configurations == 1 + 2 * 8 + 1  # t = 0, two per step, the 0.25 s breakpoint
    with pytest.raises(ValueError, match="unknown configuration form"):
        Stepper(model, form="fortran")


# ---------------------------------------------------------------------------------------------
# The engine


def test_engine_interface():
    tree = _stage_trees()[1]
    motion = short_motion(tree, 1)
    rng = np.random.default_rng(3)
    st0 = random_state(tree, rng)
    st0.q = np.zeros(tree.n_joints)
    st0.qd = np.zeros(tree.n_joints)
    eng = RWEngine(dt=0.01)
    assert eng.name == "rw" and eng.nominal_order == 4
    assert eng.versions()["numpy"] == np.__version__
    with pytest.raises(EngineError):
        eng.state()
    eng.load(tree, st0, 0.0)
    assert np.allclose(eng.state().base_quat, st0.base_quat, rtol=0, atol=1e-15)
    for i in range(30):  # up to t = 0.3 s, past the 0.25 s breakpoint
        eng.step(i * 0.01, (i + 1) * 0.01, motion)
    st = eng.state()
    q, qd, _ = motion.evaluate(0.3)
    assert np.allclose(st.q, q, rtol=0, atol=1e-15) and np.allclose(st.qd, qd, rtol=0, atol=1e-15)
    assert abs(np.linalg.norm(st.base_quat) - 1.0) < 1e-15
    assert not np.allclose(st.base_angular_velocity, st0.base_angular_velocity)  # the base reacted
    # body states from the formulation itself agree with the harness's recursive kinematics
    bs, ref = eng.body_states(), hk.body_states(tree, st)
    for name in ("R", "origin", "com", "v", "w"):
        assert np.allclose(getattr(bs, name), getattr(ref, name), rtol=0, atol=1e-13), name
    # torques at the current state against Pinocchio's RNEA with the engine's own base acceleration
    pm = pin_model(tree)
    data = pm.createData()
    for t, side in ((0.3, "left"), (0.3, "right")):
        tau = eng.joint_torques(t, motion, motion.side_time(t, side))
        acc = eng.base_acceleration(t, motion, motion.side_time(t, side))
        qdd = motion.evaluate(t, piece_time=t - 0.005 if side == "left" else t + 0.005)[2]
        pq, pv, _ = pin_state(st)
        gen = pin.rnea(pm, data, pq, pv, world_to_pin_acceleration(st, np.concatenate([acc, qdd])))
        assert np.linalg.norm(gen[:6]) <= 1e-10 * np.linalg.norm(gen)
        assert np.allclose(tau, gen[6:], rtol=0, atol=1e-10 * np.linalg.norm(tau))
    # at a breakpoint the two sides differ (the acceleration jumps), away from one they agree
    eng2 = RWEngine(dt=0.01)
    eng2.load(tree, st0, 0.0)
    for i in range(25):
        eng2.step(i * 0.01, (i + 1) * 0.01, motion)
    left, right = eng2.joint_torques(0.25, motion, motion.side_time(0.25, "left")), eng2.joint_torques(0.25, motion, motion.side_time(0.25, "right"))
    assert np.linalg.norm(left - right) > 1e-3 * np.linalg.norm(left)
    assert np.allclose(eng.joint_torques(0.3, motion, motion.side_time(0.3, "left")), eng.joint_torques(0.3, motion, motion.side_time(0.3, "right")), rtol=0, atol=1e-12)
    other = JointMotion(("x",) * tree.n_joints, np.zeros(tree.n_joints), {})
    with pytest.raises(EngineError):
        eng.step(0.3, 0.31, other)
    with pytest.raises(EngineError):
        eng.step(0.3, 0.3, motion)


def test_engine_reports_divergence():
    tree = _stage_trees()[0]
    eng = RWEngine(dt=1e-3)
    st = TreeState.at_rest(tree.n_joints)
    st.base_angular_velocity = np.array([np.nan, 0.0, 0.0])
    eng.load(tree, st, 0.0)
    with pytest.raises(EngineError, match="rw:"):
        eng.step(0.0, 1e-3, short_motion(tree, 0))


def test_engine_applies_tree_gravity():
    """tree.gravity reaches the engine: with the joints held, the tree falls freely (r = r0 + v t + g t^2/2)."""
    tree = dataclasses.replace(_stage_trees()[0], gravity=GRAVITY)
    held = JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), {})
    st = TreeState.at_rest(tree.n_joints, position=[1.0, 2.0, 3.0])
    st.base_linear_velocity = np.array([0.1, 0.2, -0.3])
    eng = RWEngine(dt=0.01)
    eng.load(tree, st, 0.0)
    for i in range(50):
        eng.step(i * 0.01, (i + 1) * 0.01, held)
    s = eng.state()
    assert np.allclose(s.base_position, st.base_position + 0.5 * st.base_linear_velocity + 0.125 * GRAVITY, rtol=0, atol=1e-12)
    assert np.allclose(s.base_linear_velocity, st.base_linear_velocity + 0.5 * GRAVITY, rtol=0, atol=1e-12)
    assert np.allclose(eng.joint_torques(0.5, held, held.side_time(0.5, "left")), 0.0, rtol=0, atol=1e-10)


# ---------------------------------------------------------------------------------------------
# The compiled kernel (the engine's default) against the matrix form


@pytest.mark.parametrize("which", ["stage0", "stage1", "stage2", "chain40"])
def test_compiled_configuration_matches_matrix_form(which):
    """The kernel's path sums by recursion along the labelling == the matrix form's path^T products,
    for every packed term, and its RK4 stage rates == the matrix form's base acceleration (gravity on)."""
    from adapters.rw import kernel
    from adapters.rw.integrator import quat_to_rotation

    tree = chain_tree(40, seed=3) if which == "chain40" else _stage_trees()[int(which[-1])]
    model = build_model(tree)
    stepper = Stepper(model, GRAVITY)
    rng = np.random.default_rng(17)
    for _ in range(3):
        q, qd, qdd = (rng.normal(size=tree.n_joints) for _ in range(3))
        ref = dyn.configuration(model, q, qd, qdd).packed()
        out = np.empty(kernel.CFG_SIZE)
        kernel.configuration(*stepper._args, q, qd, qdd, out)
        for block in (kernel.CFG_C, kernel.CFG_L, kernel.CFG_E, kernel.CFG_K, kernel.CFG_QC, kernel.CFG_CM, kernel.CFG_CHOL):
            # q_c is a sum of axial vectors that nearly cancel: its scale is that of the K block (kg m^2)
            scale = np.abs(ref[kernel.CFG_K if block == kernel.CFG_QC else block]).max()
            assert np.abs(out[block] - ref[block]).max() <= 1e-13 * scale, (block, np.abs(out[block] - ref[block]).max(), scale)
        y = np.concatenate([rng.normal(size=3), rng.normal(size=4), rng.normal(size=3), rng.normal(size=3)])
        y[3:7] /= np.linalg.norm(y[3:7])
        acc = dyn.base_acceleration(model, dyn.configuration(model, q, qd, qdd), quat_to_rotation(y[3:7]), y[10:13], GRAVITY)
        rates = kernel.rates(y, out, model.total_mass, GRAVITY, True)
        assert np.allclose(rates[7:], acc, rtol=0, atol=1e-12 * np.abs(acc).max())
        assert np.array_equal(rates[:3], y[7:10])


def test_compiled_engine_matches_numpy_engine():
    """The engine with either configuration form steps the same trajectory (gravity, spinning base,
    through the 0.25 s breakpoint) to round-off."""
    tree = dataclasses.replace(_stage_trees()[2], gravity=GRAVITY)
    motion = short_motion(tree, 2)
    st = TreeState.at_rest(tree.n_joints, position=[0.1, 0.2, -0.3])
    st.base_linear_velocity = np.array([0.02, -0.01, 0.03])
    st.base_angular_velocity = np.array([0.05, -0.04, 0.03])
    engines = [RWEngine(dt=0.01, kernel=k) for k in ("compiled", "numpy")]
    for eng in engines:
        eng.load(tree, st.copy(), 0.0)
    assert [eng._stepper.form for eng in engines] == ["compiled", "numpy"]
    for i in range(40):
        for eng in engines:
            eng.step(i * 0.01, (i + 1) * 0.01, motion)
        a, b = (eng.state() for eng in engines)
        for name in ("base_position", "base_quat", "base_linear_velocity", "base_angular_velocity", "q", "qd"):
            assert np.allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-13), (i, name)
    assert np.max(np.abs(engines[0].state().base_angular_velocity - st.base_angular_velocity)) > 1e-3
    with pytest.raises(EngineError, match="unknown kernel"):
        RWEngine(kernel="fortran")


def test_spd_solve_refuses_an_indefinite_matrix():
    """The compiled Cholesky factor gives NaN for a negative pivot; the solver turns that into the
    ValueError the engine reports, and solves an SPD system to round-off."""
    A = np.array([[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]])
    b = np.array([1.0, -2.0, 0.5])
    assert np.allclose(dyn.solve_spd3(A, b), np.linalg.solve(A, b), rtol=0, atol=1e-15)
    for bad in (np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, 1.0, 0.0]), np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])):
        with pytest.raises(ValueError, match="not positive definite"):
            dyn.solve_spd3(bad, b)
