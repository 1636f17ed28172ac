"""Prismatic joints in the model layer: kinematics, Jacobians, mass and momentum matrices, Newton-Euler,
the URDF export and the reference engine, on a tree that mixes prismatic and revolute joints (a
prismatic joint after a revolute one, so the slide direction turns)."""
from __future__ import annotations

import numpy as np
import pytest

import harness.model.inverse_dynamics as ID
from harness.model import kinematics as K
from harness.model.conventions import axis_angle_matrix, matrix_to_quat, quat_xyzw, rotation_vector
from harness.model.metrics import system_quantities
from harness.model.module import MassProperties
from harness.model.motion import JointMotion, Trapezoid
from harness.model.transfer import momentum_matrix_parts, part_motions
from harness.model.tree import Joint, MultibodyTree, Part, TreeState
from prismatic_tree import mixed_tree


def random_state(tree, rng, scale=1.0):
    qt = rng.normal(size=4)
    return TreeState(rng.normal(size=3), qt / np.linalg.norm(qt), scale * rng.normal(size=3), scale * rng.normal(size=3),
                     rng.uniform(-1.0, 1.0, tree.n_joints), scale * rng.normal(size=tree.n_joints))


def _advance(state, nu, h):
    """State moved by h along the generalized velocity nu (first order; for central differences)."""
    s = state.copy()
    s.base_position = state.base_position + h * nu[0:3]
    w = nu[3:6]
    s.base_quat = matrix_to_quat(axis_angle_matrix(w / np.linalg.norm(w), h * np.linalg.norm(w)) @ state.base_rotation)
    s.q = state.q + h * nu[6:]
    return s


@pytest.fixture(scope="module")
def tree():
    return mixed_tree()


def test_tree_checks_joint_kinds_and_names(tree):
    assert list(tree.prismatic) == [True, False, True, False] and tree.has_prismatic
    bad = Joint("x", None, 0, 1, np.array([1.0, 0, 0]), np.zeros(3), kind="helical")
    with pytest.raises(ValueError, match="kind must be one of revolute, prismatic"):
        MultibodyTree(tree.bodies[:2], (bad,))
    twin = Joint("slide", None, 1, 2, np.array([0.0, 1.0, 0.0]), np.zeros(3))
    with pytest.raises(ValueError, match="unique"):
        MultibodyTree(tree.bodies[:3], (tree.joints[0], twin))


def test_prismatic_frames_follow_the_convention(tree):
    """A prismatic child keeps its parent's orientation; its origin moves by axis * q."""
    rng = np.random.default_rng(1)
    st = random_state(tree, rng)
    R, p = K.body_poses(tree, st.base_rotation, st.base_position, st.q)
    for j, jt in enumerate(tree.joints):
        P, C = jt.parent, jt.child
        local = R[P].T @ (p[C] - p[P])
        if jt.is_prismatic:
            assert np.array_equal(R[C], R[P])
            assert np.allclose(local, jt.origin + jt.axis * st.q[j], rtol=0, atol=1e-15)
        else:
            assert np.allclose(local, jt.origin, rtol=0, atol=1e-15)
            assert np.allclose((R[P].T @ R[C]) @ jt.axis, jt.axis, atol=1e-15)  # turns about its axis
            assert abs(np.linalg.norm(rotation_vector(R[P].T @ R[C])) - abs(st.q[j])) < 1e-12


def test_body_velocities_are_the_derivatives_of_the_poses(tree):
    rng = np.random.default_rng(2)
    st = random_state(tree, rng)
    nu = st.velocity_vector()
    bs = K.body_states(tree, st)
    h = 1e-6
    plus, minus = (K.body_states(tree, _advance(st, nu, s * h)) for s in (1.0, -1.0))
    v_fd = (plus.com - minus.com) / (2 * h)
    assert np.abs(v_fd - bs.v).max() <= 1e-8 * np.abs(bs.v).max()
    for i in range(tree.n_bodies):
        w_fd = rotation_vector(plus.R[i] @ minus.R[i].T) / (2 * h)
        assert np.abs(w_fd - bs.w[i]).max() <= 1e-8 * np.abs(bs.w).max()


def test_jacobians_mass_and_momentum_matrices(tree):
    rng = np.random.default_rng(3)
    for _ in range(3):
        st = random_state(tree, rng)
        nu = st.velocity_vector()
        bs = K.body_states(tree, st)
        R, p = K.body_poses(tree, st.base_rotation, st.base_position, st.q)
        Jv, Jw, com = K.com_jacobians(tree, R, p)
        assert np.allclose(np.einsum("iak,k->ia", Jv, nu), bs.v, rtol=0, atol=1e-13)
        assert np.allclose(np.einsum("iak,k->ia", Jw, nu), bs.w, rtol=0, atol=1e-13)
        s = system_quantities(tree, bs)
        M = K.mass_matrix(tree, st)
        assert 0.5 * nu @ M @ nu == pytest.approx(s["kinetic_energy"], rel=1e-13)
        h = K.momentum_matrix(tree, R, p) @ nu
        assert np.allclose(h[:3], s["P"], rtol=0, atol=1e-12 * s["lin_scale"])
        L_origin = s["L"] + np.cross(s["com"], s["P"])
        assert np.allclose(h[3:], L_origin, rtol=0, atol=1e-12 * (s["ang_scale"] + np.abs(L_origin).max()))


def test_transfer_jacobians_of_parts_follow_the_joint_kinds(tree):
    """Parts equal to their bodies: the parts' momentum map is the tree's."""
    import dataclasses

    bodies = tuple(dataclasses.replace(b, parts=(Part(f"p{i}", np.eye(3), np.zeros(3)),)) for i, b in enumerate(tree.bodies))
    with_parts = dataclasses.replace(tree, bodies=bodies)
    library = {f"p{i}": MassProperties(b.mass, b.com, b.inertia) for i, b in enumerate(tree.bodies)}
    st = random_state(with_parts, np.random.default_rng(4))
    parts = part_motions(with_parts, K.body_states(with_parts, st), library)
    R, p = K.body_poses(with_parts, st.base_rotation, st.base_position, st.q)
    A = K.momentum_matrix(with_parts, R, p)
    assert np.abs(momentum_matrix_parts(with_parts, st, parts) - A).max() <= 1e-12 * np.abs(A).max()


def test_vectorised_newton_euler_equals_the_recursion(tree):
    rng = np.random.default_rng(5)
    n = tree.n_joints
    R0, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R0 *= np.sign(np.linalg.det(R0))
    R, p = K.body_poses(tree, R0, rng.normal(size=3), rng.normal(size=n))
    args = (tree, R, p, *rng.normal(size=(4, 3)), rng.normal(size=n), rng.normal(size=n), np.array([0.0, 0.0, -1.62]))
    for a, b in zip(ID._newton_euler_recursive(*args), ID._newton_euler(*args)):
        assert np.allclose(a, b, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(a).max()))


def test_inverse_dynamics_is_the_mass_matrix_plus_the_bias(tree):
    """[wrench; tau](acc) - [wrench; tau](0) = M acc, with velocities and gravity present."""
    import dataclasses

    g_tree = dataclasses.replace(tree, gravity=np.array([0.2, -0.4, -9.81]))
    rng = np.random.default_rng(6)
    st = random_state(g_tree, rng)
    M = K.mass_matrix(g_tree, st)
    acc = rng.normal(size=g_tree.nv)
    w1, t1 = ID.inverse_dynamics(g_tree, st, acc[:6], acc[6:])
    w0, t0 = ID.inverse_dynamics(g_tree, st, np.zeros(6), np.zeros(g_tree.n_joints))
    # generalized velocity [v_origin, w, qd] (world): its rate is [classical origin acceleration,
    # angular acceleration, qdd], and the base's generalized force the wrench about the base origin
    lhs = np.concatenate([w1 - w0, t1 - t0])
    assert np.abs(lhs - M @ acc).max() <= 1e-12 * np.abs(M @ acc).max()
    # mixed dynamics: the base acceleration it returns zeroes the base wrench
    a0, alpha0, tau, residual = ID.mixed_dynamics(g_tree, st, acc[6:])
    wrench, tau2 = ID.inverse_dynamics(g_tree, st, np.concatenate([a0, alpha0]), acc[6:])
    assert residual < 1e-10 and np.abs(wrench).max() < 1e-10 * np.abs(tau).max()
    assert np.array_equal(tau, tau2)


def test_urdf_export_writes_prismatic_joints_that_pinocchio_reads(tree):
    import xml.etree.ElementTree as ET

    pin = pytest.importorskip("pinocchio")
    from adapters.pinocchio import velocity_map
    from harness.model.urdf import tree_to_urdf

    text = tree_to_urdf(tree)
    types = {j.get("name"): j.get("type") for j in ET.fromstring(text).findall("joint")}
    assert types == {j.name: j.kind for j in tree.joints}
    model = pin.buildModelFromXML(text, pin.JointModelFreeFlyer())
    model.gravity = pin.Motion(np.zeros(3), np.zeros(3))
    assert model.nq == 7 + tree.n_joints and model.nv == tree.nv
    data = model.createData()
    rng = np.random.default_rng(7)
    for _ in range(3):
        st = random_state(tree, rng)
        R = st.base_rotation
        q = np.concatenate([st.base_position, quat_xyzw(st.base_quat), np.zeros(tree.n_joints)])
        T = velocity_map(R, tree.n_joints)
        idx_q = [model.joints[model.getJointId(j.name)].idx_q for j in tree.joints]
        idx_v = [model.joints[model.getJointId(j.name)].idx_v for j in tree.joints]
        q[idx_q] = st.q
        perm = np.zeros((tree.nv, tree.nv))  # Pinocchio's joint order -> the tree's
        perm[:6, :6] = np.eye(6)
        perm[idx_v, 6 + np.arange(tree.n_joints)] = 1.0
        T = perm @ T
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        Mref = K.mass_matrix(tree, st)
        assert np.abs(T.T @ M @ T - Mref).max() <= 1e-12 * np.abs(Mref).max()
        v = T @ st.velocity_vector()
        a = rng.normal(size=tree.nv)
        a_world = R @ (a[:3] + np.cross(v[3:6], v[:3]))  # local free-flyer acceleration -> classical world
        tau_pin = pin.rnea(model, data, q, v, a)
        wrench, tau = ID.inverse_dynamics(tree, st, np.concatenate([a_world, R @ a[3:6]]), a[idx_v])
        assert np.abs(tau - tau_pin[idx_v]).max() <= 1e-12 * np.abs(tau_pin).max()
        assert np.abs(R.T @ wrench[:3] - tau_pin[:3]).max() <= 1e-12 * np.abs(tau_pin).max()
        assert np.abs(R.T @ wrench[3:] - tau_pin[3:6]).max() <= 1e-12 * np.abs(tau_pin).max()


def _motion(tree, accel_time, duration=2.0):
    deltas = {"slide": 0.3, "elbow": 1.2, "extend": -0.2, "shoulder": -0.8}
    return JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints),
                       {k: Trapezoid(0.0, duration, accel_time, d) for k, d in deltas.items()}, 0.0, duration)


def _run(tree, motion, t_end, dt, observe=None):
    from adapters.reference import ReferenceEngine

    eng = ReferenceEngine()
    eng.load(tree, TreeState.at_rest(tree.n_joints, position=[1.0, -2.0, 0.5]), 0.0)
    n = int(round(t_end / dt))
    for i in range(n):
        eng.step(i * dt, (i + 1) * dt, motion)
        if observe is not None:
            observe(eng.state())
    return eng


def test_reference_engine_conserves_zero_momentum(tree):
    """From rest, the sliding and turning joints move the base while the momentum stays zero and the
    system's centre of mass stays where it was."""
    start = np.array([1.0, -2.0, 0.5])
    motion = _motion(tree, accel_time=0.5)
    c0 = system_quantities(tree, K.body_states(tree, TreeState.at_rest(tree.n_joints, position=start)))["com"]
    samples = []

    def observe(st):
        bs = K.body_states(tree, st)
        s = system_quantities(tree, bs)
        samples.append((np.linalg.norm(s["P"]), s["lin_scale"], np.linalg.norm(s["L"]), s["ang_scale"],
                        np.linalg.norm(s["com"] - c0), np.linalg.norm(bs.origin[0] - start)))

    eng = _run(tree, motion, 2.0, 0.05, observe)
    P, P_scale, L, L_scale, com_drift, moved = np.array(samples).T
    # relative to the largest momentum scale sum_i m_i |v_i| (and its angular counterpart) of the run
    assert P.max() <= 1e-12 * P_scale.max() and L.max() <= 1e-12 * L_scale.max(), (P.max() / P_scale.max(), L.max() / L_scale.max())
    assert moved.max() > 0.02  # the base moved by centimetres
    # the base position is integrated with rtol 1e-12 (relative to |position|): the CoM stays to that
    assert com_drift.max() <= 1e-12 * (np.linalg.norm(start) + moved.max()), com_drift.max()
    end = eng.state()
    assert np.degrees(np.linalg.norm(rotation_vector(end.base_rotation))) > 1.0
    assert np.abs(end.q - motion.evaluate(2.0)[0]).max() < 1e-15
    # with zero momentum the final attitude depends on the joint path only, not on its timing
    other = _run(tree, _motion(tree, accel_time=0.8), 2.0, 0.05).state()
    assert np.linalg.norm(rotation_vector(other.base_rotation.T @ end.base_rotation)) < 1e-10
    assert np.abs(other.base_position - end.base_position).max() < 1e-10


def test_reference_base_velocity_solves_the_momentum_map(tree):
    from adapters.reference import ReferenceEngine

    rng = np.random.default_rng(8)
    st = random_state(tree, rng)
    eng = ReferenceEngine()
    eng.load(tree, st)
    R, p = K.body_poses(tree, st.base_rotation, st.base_position, st.q)
    A = K.momentum_matrix(tree, R, p)
    qd = rng.normal(size=tree.n_joints)
    nu_b = eng._base_velocity(0.0, st.base_position, st.base_quat, st.q, qd)
    expected = np.linalg.solve(A[:, :6], A @ st.velocity_vector() - A[:, 6:] @ qd)
    assert np.abs(nu_b - expected).max() <= 1e-12 * np.abs(expected).max()
