"""Prismatic joints in the Pinocchio adapter and the native R-W solver: mass matrix, bias forces,
mixed dynamics, torques and body states against the harness's own kinematics and Newton-Euler on a
tree mixing sliding and turning joints, every form of the R-W solver (matrix form, compiled kernel)
against the others, and runs against the reference engine on that tree and on real robots (UR5 on a
free base, the Panda with its two prismatic fingers) within the project's tolerance for these
engines (scenarios/tolerances.toml: 1e-6 deg)."""
from __future__ import annotations

import dataclasses
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import numpy as np
import pytest

from adapters.base import EngineError
from adapters.rw import dynamics as dyn
from adapters.rw import kernel
from adapters.rw.adapter import RWEngine
from adapters.rw.integrator import Stepper, base_rates
from adapters.rw.matrices import build_model, com_positions
from harness.mission.plan import single_stage_plan
from harness.model import inverse_dynamics as ID
from harness.model import kinematics as K
from harness.model.motion import JointMotion, Trapezoid
from harness.model.tree import TreeState
from harness.results.assemble import assemble_result
from harness.sim.runner import run_engine
from prismatic_tree import mixed_tree

pin = pytest.importorskip("pinocchio")

from adapters.pinocchio import PinocchioEngine, build_model as pin_build_model, velocity_map  # noqa: E402

GRAVITY = (0.3, -9.81, 1.2)
ATTITUDE_TOL_DEG = 1e-6  # scenarios/tolerances.toml, engines.rw / engines.pinocchio attitude_error_deg
TORQUE_TOL_REL = 1e-6


def random_state(tree, rng, scale=1.0):
    qt = rng.normal(size=4)
    return TreeState(rng.normal(size=3), qt / np.linalg.norm(qt), scale * rng.normal(size=3), scale * rng.normal(size=3),
                     rng.uniform(-1.0, 1.0, tree.n_joints), scale * rng.normal(size=tree.n_joints))


def relative(a, b) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(b).max(), 1e-300))


@pytest.fixture(scope="module", params=[(0.0, 0.0, 0.0), GRAVITY], ids=["no-gravity", "gravity"])
def tree(request):
    return mixed_tree(request.param)


# ------------------------------------------------------------------------------------------------
# Pinocchio


def test_pinocchio_builds_prismatic_joints(tree):
    model = pin_build_model(tree)
    for j, joint in enumerate(tree.joints):
        jm = model.joints[j + 2]
        assert jm.shortname() == ("JointModelPrismaticUnaligned" if joint.is_prismatic else "JointModelRevoluteUnaligned")
        assert np.allclose(jm.extract().axis, joint.axis, rtol=0, atol=1e-15)


def test_pinocchio_mass_matrix_and_inverse_dynamics(tree):
    """CRBA and RNEA of the built model == the harness's mass matrix and Newton-Euler (velocities in
    the harness's world coordinates through velocity_map)."""
    model = pin_build_model(tree)
    data = model.createData()
    rng = np.random.default_rng(11)
    for _ in range(3):
        st = random_state(tree, rng)
        eng = PinocchioEngine()
        eng.load(tree, st)
        q, v = eng.pinocchio_state()
        T = velocity_map(st.base_rotation, tree.n_joints)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        assert relative(T.T @ M @ T, K.mass_matrix(tree, st)) <= 1e-13
        a = rng.normal(size=tree.nv)
        R = st.base_rotation
        a_world = np.concatenate([R @ (a[:3] + np.cross(v[3:6], v[:3])), R @ a[3:6]])
        tau_pin = pin.rnea(model, data, q, v, a)
        wrench, tau = ID.inverse_dynamics(tree, st, a_world, a[6:])
        scale = np.abs(tau_pin).max()
        assert np.abs(tau - tau_pin[6:]).max() <= 1e-12 * scale
        assert np.abs(R.T @ wrench[:3] - tau_pin[:3]).max() <= 1e-12 * scale
        assert np.abs(R.T @ wrench[3:] - tau_pin[3:6]).max() <= 1e-12 * scale


def test_pinocchio_mixed_dynamics_torques_and_body_states(tree):
    rng = np.random.default_rng(12)
    names = tuple(tree.joint_names)
    for _ in range(3):
        st = random_state(tree, rng)
        qdd = rng.normal(size=tree.n_joints)
        eng = PinocchioEngine()
        eng.load(tree, st)
        motion = _constant_acceleration(names, st.q, st.qd, qdd)
        a_local = eng.accelerations(0.0, motion, 0.0)
        a0, alpha0, tau_ref, _ = ID.mixed_dynamics(tree, st, qdd)
        R = st.base_rotation
        a_world = R @ (a_local[:3] + np.cross(R.T @ st.base_angular_velocity, R.T @ st.base_linear_velocity))
        assert relative(a_world, a0) <= 1e-12 and relative(R @ a_local[3:6], alpha0) <= 1e-12
        assert relative(eng.joint_torques(0.0, motion, 0.0), tau_ref) <= 1e-12
        got, ref = eng.body_states(), K.body_states(tree, st)
        for name in ("R", "origin", "com", "v", "w"):
            assert relative(getattr(got, name), getattr(ref, name)) <= 1e-13, name


def _constant_acceleration(names, q0, qd0, qdd):
    """A motion with q(0) = q0 (tree coordinates), q'(0) = qd0, q'' = qdd on [0, 1] (one quintic segment per joint)."""
    from harness.model.profiles import QuinticSegments

    profiles = {n: QuinticSegments([0.0, 1.0], [0.0, qd0[i] + 0.5 * qdd[i]], [qd0[i], qd0[i] + qdd[i]], [qdd[i], qdd[i]])
                for i, n in enumerate(names)}
    return JointMotion(tuple(names), np.asarray(q0, float), profiles, 0.0, 1.0)


# ------------------------------------------------------------------------------------------------
# R-W: the matrix form, the compiled kernel and the engine


def test_rw_equations_of_motion_match_the_harness(tree):
    """Z of eq. (28) is the mass matrix (nu = [v0, w0, qd], world) and z the negative bias (the
    Newton-Euler forces at zero acceleration); alpha, beta are the CoM Jacobians."""
    model = build_model(tree)
    assert list(model.prismatic[1:]) == list(tree.prismatic) and model.has_prismatic
    rng = np.random.default_rng(13)
    for _ in range(3):
        st = random_state(tree, rng)
        kin = dyn.kinematics(model, st.base_position, st.base_rotation, st.base_linear_velocity, st.base_angular_velocity,
                             st.q, st.qd)
        Z, z = dyn.equations_of_motion(model, kin, tree.gravity)
        assert relative(Z, K.mass_matrix(tree, st)) <= 1e-13
        wrench, tau0 = ID.inverse_dynamics(tree, st, np.zeros(6), np.zeros(tree.n_joints))
        bias = np.concatenate([wrench, tau0])
        assert relative(-z, bias) <= 1e-12
        alpha, beta = dyn.jacobians(model, kin)
        R, p = K.body_poses(tree, st.base_rotation, st.base_position, st.q)
        Jv, Jw, com = K.com_jacobians(tree, R, p)
        assert relative(alpha, Jv) <= 1e-13 and relative(beta, Jw) <= 1e-13
        assert relative(com_positions(model, st.base_position, kin.R, st.q), com) <= 1e-14
        with pytest.raises(ValueError, match="depend on q"):
            com_positions(model, st.base_position, kin.R)


def test_rw_mixed_dynamics_in_every_form(tree):
    """The matrix form's mixed dynamics, the full eq. (28) partitioned, the base-frame configuration
    (matrix and compiled) and the compiled recursions all give the harness's Newton-Euler mixed
    dynamics."""
    model = build_model(tree)
    stepper = Stepper(model, tree.gravity)
    rng = np.random.default_rng(14)
    for _ in range(3):
        st = random_state(tree, rng)
        qdd = rng.normal(size=tree.n_joints)
        a0, alpha0, tau_ref, _ = ID.mixed_dynamics(tree, st, qdd)
        acc_ref = np.concatenate([a0, alpha0])
        kin = dyn.kinematics(model, st.base_position, st.base_rotation, st.base_linear_velocity, st.base_angular_velocity,
                             st.q, st.qd)
        acc, tau = dyn.mixed_dynamics(model, kin, qdd, tree.gravity)
        assert relative(acc, acc_ref) <= 1e-12 and relative(tau, tau_ref) <= 1e-12
        acc_full, tau_full = dyn.mixed_from_full(*dyn.equations_of_motion(model, kin, tree.gravity), qdd)
        assert relative(acc_full, acc_ref) <= 1e-12 and relative(tau_full, tau_ref) <= 1e-12
        cfg = dyn.configuration(model, st.q, st.qd, qdd)
        assert relative(dyn.base_acceleration(model, cfg, st.base_rotation, st.base_angular_velocity, tree.gravity), acc_ref) <= 1e-12
        packed = np.empty(kernel.CFG_SIZE)
        kernel.configuration(*stepper._args, st.q, st.qd, qdd, packed)
        assert np.abs(packed - cfg.packed()).max() <= 1e-13 * np.abs(cfg.packed()).max()
        acc_c, tau_c = np.empty(6), np.empty(tree.n_joints)
        parents, axes, origin, com, inertia, mass, _, prismatic, _, total_mass = stepper._args
        kernel.mixed_dynamics(parents, axes, origin, com, inertia, mass, prismatic, total_mass, st.base_rotation,
                              st.base_angular_velocity, st.q, st.qd, qdd, stepper._gravity, stepper._has_gravity, acc_c, tau_c)
        assert relative(acc_c, acc_ref) <= 1e-12 and relative(tau_c, tau_ref) <= 1e-12
        y = np.concatenate([st.base_position, st.base_quat, st.base_linear_velocity, st.base_angular_velocity])
        rates = kernel.rates(y, packed, model.total_mass, stepper._gravity, stepper._has_gravity)
        assert relative(rates, base_rates(model, y, st.q, st.qd, qdd, tree.gravity)) <= 1e-12


@pytest.mark.parametrize("form", ["compiled", "numpy"])
def test_rw_engine_body_states_and_torques(tree, form):
    rng = np.random.default_rng(15)
    for _ in range(3):
        st = random_state(tree, rng)
        eng = RWEngine(kernel=form)
        eng.load(tree, st)
        got, ref = eng.body_states(), K.body_states(tree, st)
        for name in ("R", "origin", "com", "v", "w"):
            assert relative(getattr(got, name), getattr(ref, name)) <= 1e-13, name
        qdd = rng.normal(size=tree.n_joints)
        motion = _constant_acceleration(tree.joint_names, st.q, st.qd, qdd)
        a0, alpha0, tau_ref, _ = ID.mixed_dynamics(tree, st, qdd)
        assert relative(eng.joint_torques(0.0, motion, 0.0), tau_ref) <= 1e-12
        assert relative(eng.base_acceleration(0.0, motion, 0.0), np.concatenate([a0, alpha0])) <= 1e-12


def test_joint_kinds_without_a_model_are_refused(tree):
    """A joint kind an engine does not model is an EngineError naming the joint, never a silent
    revolute joint."""
    helical = dataclasses.replace(tree.joints[1])
    object.__setattr__(helical, "kind", "helical")  # past the tree's own check
    bad = dataclasses.replace(tree)
    object.__setattr__(bad, "joints", tree.joints[:1] + (helical,) + tree.joints[2:])
    st = TreeState.at_rest(tree.n_joints)
    for eng in (RWEngine(), RWEngine(kernel="numpy"), PinocchioEngine()):
        with pytest.raises(EngineError, match="elbow.*helical"):
            eng.load(bad, st)


# ------------------------------------------------------------------------------------------------
# Runs against the reference engine


def _short_motion(tree, rng, revolute=0.8, prismatic=0.03, duration=1.0):
    profiles = {j.name: Trapezoid(0.0, duration, 0.25 * duration, (prismatic if j.is_prismatic else revolute) * rng.choice([-1.0, 1.0]))
                for j in tree.joints}
    return JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), profiles, 0.0, duration)


def _errors_vs_reference(plan, engines):
    runs = [run_engine(plan, "reference")] + [run_engine(plan, e) for e in engines]
    for r in runs:
        assert r.status == "ok", (r.engine, r.message)
    summary = assemble_result(plan, runs, plan.dt).summary
    return summary[summary["stage"] == "all"].set_index("engine")


ENGINES = ("rw", "rw:kernel=numpy", "pinocchio")


def test_runs_match_the_reference_on_the_mixed_tree(tree):
    motion = _short_motion(tree, np.random.default_rng(16), revolute=1.0, prismatic=0.2)
    state = TreeState.at_rest(tree.n_joints, position=[0.2, -0.1, 0.3])
    state.base_angular_velocity = np.array([0.05, -0.02, 0.04])
    plan = single_stage_plan("mixed", tree, state, motion, 1.0)
    s = _errors_vs_reference(plan, ENGINES)
    assert s.loc["reference", "max_base_attitude_deg"] > 1.0  # the joints really turn the base
    for e in ENGINES:
        assert s.loc[e, "attitude_error_deg"] <= ATTITUDE_TOL_DEG, (e, s.loc[e, "attitude_error_deg"])
        assert s.loc[e, "torque_error_rel"] <= TORQUE_TOL_REL, (e, s.loc[e, "torque_error_rel"])


def _robots_dir() -> Path | None:
    try:
        d = Path(distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data/robots"))
    except PackageNotFoundError:
        return None
    return d if d.is_dir() else None


ROBOTS = _robots_dir()


@pytest.mark.skipif(ROBOTS is None, reason="example-robot-data is not installed")
@pytest.mark.parametrize("robot", ["ur_description/urdf/ur5_robot.urdf", "panda_description/urdf/panda.urdf"],
                         ids=["ur5", "panda"])
def test_real_robots_match_the_reference(robot):
    """A free-floating UR5 and the Panda (two prismatic fingers) on a 1 s motion of every joint."""
    from harness.mission.urdf_robot import load_urdf_robot

    tree, _ = load_urdf_robot(ROBOTS / robot)
    motion = _short_motion(tree, np.random.default_rng(17), revolute=0.8, prismatic=0.02)
    plan = single_stage_plan(tree.label or "robot", tree, TreeState.at_rest(tree.n_joints), motion, 1.0)
    s = _errors_vs_reference(plan, ENGINES)
    assert s.loc["reference", "max_base_attitude_deg"] > 1.0
    for e in ENGINES:
        assert s.loc[e, "attitude_error_deg"] <= ATTITUDE_TOL_DEG, (e, s.loc[e, "attitude_error_deg"])
        assert s.loc[e, "torque_error_rel"] <= TORQUE_TOL_REL, (e, s.loc[e, "torque_error_rel"])
