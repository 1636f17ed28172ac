"""Exudyn adapter: kinematic tree in minimal coordinates, RK44 with per-stage inverse-dynamics torques.

Checked against engine-free references written here or in harness.model.kinematics: the canonical mass
matrix, the harness's forward kinematics, a fine momentum-map solution (DOP853, rtol 1e-12) and a
recursive Newton-Euler inverse dynamics.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

exu = pytest.importorskip("exudyn")

from adapters.base import EngineError  # noqa: E402
from adapters.registry import engine_class  # noqa: E402
from adapters.exudyn import ExudynEngine  # noqa: E402
from harness.model.conventions import DIAGONAL, matrix_to_quat, quat_multiply, quat_to_matrix, rotation_angle  # noqa: E402
from harness.model.kinematics import body_poses, body_states, mass_matrix, momentum_matrix  # noqa: E402
from harness.mission.plan import initial_tree, stage_trees  # noqa: E402
from harness.model.motion import JointMotion, Trapezoid  # noqa: E402
from harness.model.tree import Body, Joint, MultibodyTree, TreeState  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


# ------------------------------------------------------------------------------------ references
def short_motion(scenario, tree, duration=1.0, accel=0.25, t0=0.0) -> JointMotion:
    """Stage 1's joint angles in ``duration`` seconds with ``accel`` ramps."""
    profiles = {f"m{m}": Trapezoid(t0, duration, accel, float(np.radians(d)))
                for m, d in scenario.stages[0].motion_deg.items()}
    return JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), profiles)


def fine_solution(tree, state, motion, t_end, rtol=1e-12, atol=1e-14):
    """Base pose at t_end from momentum conservation (zero gravity): [v; w] = A_b^-1 (h0 - A_j qd)."""
    R, p = body_poses(tree, state.base_rotation, state.base_position, state.q)
    h0 = momentum_matrix(tree, R, p) @ state.velocity_vector()

    def rhs(t, y, piece_time):
        q, qd, _ = motion.evaluate(t, piece_time)
        quat = y[3:7] / np.linalg.norm(y[3:7])
        A = momentum_matrix(tree, *body_poses(tree, quat_to_matrix(quat), y[:3], q))
        vw = np.linalg.solve(A[:, :6], h0 - A[:, 6:] @ qd)
        return np.r_[vw[:3], 0.5 * quat_multiply(np.r_[0.0, vw[3:]], quat)]

    y = np.r_[state.base_position, state.base_quat]
    t = 0.0
    for b in [b for b in motion.breakpoints if 0.0 < b < t_end] + [t_end]:  # integrate piece by piece
        y = solve_ivp(rhs, (t, b), y, method="DOP853", rtol=rtol, atol=atol, args=(0.5 * (t + b),)).y[:, -1]
        t = b
    return y[:3], quat_to_matrix(y[3:7] / np.linalg.norm(y[3:7]))


def newton_euler_torques(tree, state, qdd):
    """Recursive Newton-Euler (world frame) with a free base: joint torques for joint accelerations qdd."""
    R, p = body_poses(tree, state.base_rotation, state.base_position, state.q)
    N, n = tree.n_bodies, tree.n_joints
    g = np.asarray(tree.gravity, dtype=float)
    axes = np.array([R[j.parent] @ j.axis for j in tree.joints])

    def wrenches(a0, alpha0):
        w = np.empty((N, 3)); alpha = np.empty((N, 3)); ao = np.empty((N, 3))
        w[0], alpha[0], ao[0] = state.base_angular_velocity, alpha0, a0
        for j, jt in enumerate(tree.joints):
            P, C = jt.parent, jt.child
            r = p[C] - p[P]
            w[C] = w[P] + axes[j] * state.qd[j]
            alpha[C] = alpha[P] + axes[j] * qdd[j] + np.cross(w[P], axes[j]) * state.qd[j]
            ao[C] = ao[P] + np.cross(alpha[P], r) + np.cross(w[P], np.cross(w[P], r))
        F = np.empty((N, 3)); M = np.empty((N, 3))  # needed wrench of each subtree, moment about its origin
        for i, b in enumerate(tree.bodies):
            c = R[i] @ b.com
            ac = ao[i] + np.cross(alpha[i], c) + np.cross(w[i], np.cross(w[i], c))
            I = R[i] @ b.inertia @ R[i].T
            F[i] = b.mass * (ac - g)
            M[i] = I @ alpha[i] + np.cross(w[i], I @ w[i]) + np.cross(c, F[i])
        tau = np.empty(n)
        for j in reversed(range(n)):
            P, C = tree.joints[j].parent, tree.joints[j].child
            tau[j] = axes[j] @ M[C]
            F[P] += F[C]
            M[P] += M[C] + np.cross(p[C] - p[P], F[C])
        return np.r_[F[0], M[0]], tau

    w0, _ = wrenches(np.zeros(3), np.zeros(3))
    K = np.column_stack([wrenches(e[:3], e[3:])[0] - w0 for e in np.eye(6)])
    a = np.linalg.solve(K, -w0)  # the free base carries no wrench
    return wrenches(a[:3], a[3:])[1]


def chain_tree(n_modules: int) -> MultibodyTree:
    """A straight arm of n modules on an 800 kg base (for cost measurements and quick checks)."""
    bodies = [Body("B1", 800.0, np.zeros(3), np.diag([192.0, 192.0, 192.0]))]
    joints = []
    for k in range(n_modules):
        bodies.append(Body(f"B{k + 2}", 1.5, np.array([0.01, -0.05, 0.02]), np.diag([0.004, 0.005, 0.006])))
        origin = np.array([0.0, -0.15, 0.0]) if k else np.array([0.0, 0.0, 0.675])
        joints.append(Joint(f"m{k + 1}", k + 1, k, k + 1, DIAGONAL.copy(), origin))
    return MultibodyTree(tuple(bodies), tuple(joints), label=f"chain {n_modules}")


def random_state(tree, seed) -> TreeState:
    rng = np.random.default_rng(seed)
    R = Rotation.random(random_state=seed).as_matrix()
    return TreeState(rng.normal(size=3), matrix_to_quat(R), rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.2,
                     rng.uniform(-np.pi, np.pi, tree.n_joints), rng.normal(size=tree.n_joints))


def run(tree, state, motion, n_steps, t_end, record=None, **options):
    eng = ExudynEngine(dt=t_end / n_steps, **options)
    eng.load(tree, state, 0.0)
    for k in range(n_steps):
        t0, t1 = t_end * k / n_steps, t_end * (k + 1) / n_steps
        eng.step(t0, t1, motion)
        if record is not None:
            record(eng, t1)
    return eng


def momentum(tree, bs):
    m = np.array([b.mass for b in tree.bodies])
    lin = (m[:, None] * bs.v).sum(0)
    ang = sum(np.cross(bs.com[i], m[i] * bs.v[i]) + bs.R[i] @ b.inertia @ bs.R[i].T @ bs.w[i]
              for i, b in enumerate(tree.bodies))
    return np.r_[lin, ang]


@pytest.fixture(scope="module")
def tree1(paper):
    return stage_trees(paper)[0]


@pytest.fixture(scope="module")
def moving_start(tree1):
    """Stage-1 tree at its zero with a small initial base twist (so momentum is not trivially zero)."""
    st = TreeState.at_rest(tree1.n_joints)
    st.base_linear_velocity = np.array([0.01, -0.02, 0.005])
    st.base_angular_velocity = np.array([0.01, 0.02, -0.015])
    return st


@pytest.fixture(scope="module")
def fine(tree1, paper, moving_start):
    return fine_solution(tree1, moving_start, short_motion(paper, tree1), 1.0)


@pytest.fixture(scope="module")
def main_run(tree1, paper, moving_start):
    """1000 steps of 1 ms over the 1 s motion, recording tracking errors and momentum at every step."""
    motion = short_motion(paper, tree1)
    log = {"q": [], "qd": [], "h": []}

    def record(eng, t):
        st = eng.state()
        q, qd, _ = motion.evaluate(t, t - 0.5e-3)
        log["q"].append(np.abs(st.q - q).max())
        log["qd"].append(np.abs(st.qd - qd).max())
        if round(t * 1000) % 50 == 0:
            log["h"].append(momentum(tree1, eng.body_states()))

    eng = run(tree1, moving_start, motion, 1000, 1.0, record)
    return eng, motion, log


# ------------------------------------------------------------------------------------------ model
def test_registry_and_version():
    assert engine_class("exudyn") is ExudynEngine
    assert ExudynEngine.nominal_order == 4
    assert ExudynEngine.versions() == {"exudyn": exu.config.Version()}
    assert exu.config.Version().startswith("1.")


def test_mass_matrix_matches_canonical_model(paper):
    """Exudyn's kinematic-tree mass matrix equals J^T M_canonical J (J: Exudyn rates -> harness velocity)."""
    trees = [initial_tree(paper)[0], *stage_trees(paper)]
    assert [t.n_bodies for t in trees] == [10, 10, 10, 11]
    for k, tree in enumerate(trees):
        st = random_state(tree, seed=10 + k)
        eng = ExudynEngine()
        eng.load(tree, st)
        J = eng.velocity_map()
        Mh = mass_matrix(tree, st)
        Me = eng.mass_matrix_minimal()
        assert Me.shape == (tree.nv, tree.nv)
        assert np.abs(J.T @ Mh @ J - Me).max() <= 1e-12 * np.abs(Mh).max(), tree.label
        eng.close()


def test_state_round_trip_and_body_states(paper):
    tree = stage_trees(paper)[1]  # the dual-arm tree (L = 0 1 2 3 4 5 1 7 8 9)
    st = random_state(tree, seed=3)
    eng = ExudynEngine()
    eng.load(tree, st)
    got = eng.state()
    for name in ("base_position", "base_linear_velocity", "base_angular_velocity", "q", "qd"):
        assert np.allclose(getattr(got, name), getattr(st, name), rtol=0, atol=1e-13), name
    assert rotation_angle(got.base_rotation.T @ st.base_rotation) < 1e-13
    # body states come from Exudyn's link markers, not from harness kinematics: they must agree
    ref = body_states(tree, st)
    bs = eng.body_states()
    for name in ("R", "origin", "com", "v", "w"):
        assert np.abs(getattr(bs, name) - getattr(ref, name)).max() < 1e-12, name


def test_body_states_after_steps_with_base_rotation(tree1, paper):
    """Nonzero Cardan angles: Exudyn's link outputs agree with harness kinematics of Exudyn's state."""
    st = TreeState.at_rest(tree1.n_joints)
    st.base_angular_velocity = np.array([0.4, -0.3, 0.5])
    eng = run(tree1, st, short_motion(paper, tree1), 100, 0.3)
    s = eng.state()
    assert rotation_angle(s.base_rotation) > 0.1
    ref = body_states(tree1, s)
    bs = eng.body_states()
    for name in ("R", "origin", "com", "v", "w"):
        assert np.abs(getattr(bs, name) - getattr(ref, name)).max() < 1e-12, name


# ------------------------------------------------------------------------------ prescribed motion
def test_joints_track_prescribed_motion(main_run):
    """The joints follow q(t) to round-off at every step (RK44 integrates the piecewise quadratic exactly)."""
    _, _, log = main_run
    assert len(log["q"]) == 1000
    assert max(log["q"]) < 1e-11
    assert max(log["qd"]) < 1e-11


def test_base_attitude_matches_fine_solution(main_run, fine, tree1, paper, moving_start):
    """RK44 error at dt = 1 ms is within the bound extrapolated from its measured 4th-order convergence."""
    eng, motion, _ = main_run
    p_ref, R_ref = fine
    st = eng.state()
    err_1ms = rotation_angle(st.base_rotation.T @ R_ref)
    errs = {}
    for n in (100, 200):
        s = run(tree1, moving_start, motion, n, 1.0).state()
        errs[n] = rotation_angle(s.base_rotation.T @ R_ref)
    order = np.log2(errs[100] / errs[200])
    assert 3.7 < order < 4.3, errs
    bound = 2.0 * errs[200] * (200 / 1000) ** 4 + 1e-12  # + the fine solution's own tolerance
    assert err_1ms < bound, (err_1ms, bound)
    assert np.abs(st.base_position - p_ref).max() < 1e-11
    assert rotation_angle(R_ref) > 0.01  # the motion does turn the base (about 3.4 deg here)


def test_momentum_conserved(main_run, tree1, moving_start):
    _, _, log = main_run
    h0 = momentum(tree1, body_states(tree1, moving_start))
    H = np.array(log["h"])
    assert len(H) == 20
    assert np.abs(h0).max() > 1.0
    assert np.abs(H - h0).max() < 1e-10 * np.abs(h0).max()


def test_one_rk44_step_per_harness_step(tree1, paper):
    """Each step evaluates the motion at t0, t0 + h/2, t1 only (and with the step's piece time)."""
    motion = short_motion(paper, tree1)
    seen = []

    class Recording:
        joint_names = motion.joint_names
        breakpoints = motion.breakpoints

        def piece_time(self, t0, t1):
            return motion.piece_time(t0, t1)

        def evaluate(self, t, piece_time=None):
            seen.append((t, piece_time))
            return motion.evaluate(t, piece_time)

    eng = ExudynEngine(dt=0.01)
    eng.load(tree1, TreeState.at_rest(tree1.n_joints))
    for k in range(30):  # crosses the breakpoint at 0.25
        seen.clear()
        t0, t1 = 0.01 * k, 0.01 * (k + 1)
        eng.step(t0, t1, Recording())
        times = sorted({t for t, _ in seen})
        assert np.allclose(times, [t0, 0.5 * (t0 + t1), t1], rtol=0, atol=1e-15), (k, times)
        assert all(pt == 0.5 * (t0 + t1) for _, pt in seen)
    q, qd, _ = motion.evaluate(0.3, 0.295)
    assert np.abs(eng.state().q - q).max() < 1e-12


def test_pitfall_explicit_solvers_ignore_constraint_offsets():
    """Why the adapter drives the joints by torques: RK44 drops a CoordinateConstraint's offsetUserFunction.

    A point mass whose coordinate is prescribed as q(t) = t^2 by a coordinate constraint with an offset
    user function: generalized-alpha follows it, RK44 (eliminateConstraints) keeps q = 0 without a word.
    """
    import exudyn.itemInterface as eii

    results = {}
    for solver in (exu.DynamicSolverType.RK44, exu.DynamicSolverType.GeneralizedAlpha):
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        ground = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=mbs.AddNode(eii.NodePointGround()), coordinate=0))
        node = mbs.AddNode(eii.NodeGenericODE2(referenceCoordinates=[0.0], initialCoordinates=[0.0],
                                               initialCoordinates_t=[0.0], numberOfODE2Coordinates=1))
        mbs.AddObject(eii.ObjectGenericODE2(nodeNumbers=[node], massMatrix=np.eye(1), stiffnessMatrix=np.zeros((1, 1))))
        coord = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=node, coordinate=0))
        mbs.AddObject(eii.ObjectConnectorCoordinate(markerNumbers=[ground, coord],
                                                    offsetUserFunction=lambda mbs, t, i, off: t * t,
                                                    offsetUserFunction_t=lambda mbs, t, i, off: 2.0 * t))
        mbs.Assemble()
        ss = exu.SimulationSettings()
        ss.solution.file.write = False
        ss.solution.sensors.active = False
        ss.timeIntegration.verboseMode = 0
        ss.timeIntegration.endTime = 0.5
        ss.timeIntegration.numberOfSteps = 50
        ss.timeIntegration.automaticStepSize = False
        exu.SolveDynamic(mbs, ss, solverType=solver)
        results[solver] = mbs.systemData.GetODE2Coordinates()[0]
        SC.Reset()
    assert abs(results[exu.DynamicSolverType.GeneralizedAlpha] - 0.25) < 1e-10
    assert results[exu.DynamicSolverType.RK44] == 0.0


# ------------------------------------------------------------------------------------- torques
@pytest.mark.parametrize("t, side", [(0.1, "left"), (0.25, "left"), (0.25, "right"), (0.5, "left"), (0.9, "right")])
def test_torques_match_newton_euler(tree1, paper, t, side):
    motion = short_motion(paper, tree1)
    n = int(round(t / 0.005))
    st0 = TreeState.at_rest(tree1.n_joints)
    st0.base_angular_velocity = np.array([0.01, 0.02, -0.015])
    eng = run(tree1, st0, motion, n, t)
    pt = t - 0.0025 if side == "left" else t + 0.0025
    qdd = motion.evaluate(t, pt)[2]
    tau_ref = newton_euler_torques(tree1, eng.state(), qdd)
    tau = eng.joint_torques(t, motion, motion.side_time(t, side))
    assert np.abs(tau_ref).max() > 0.1
    assert np.abs(tau - tau_ref).max() < 1e-6 * np.abs(tau_ref).max(), (tau, tau_ref)


def test_torque_sides_differ_at_breakpoint(tree1, paper):
    motion = short_motion(paper, tree1)
    eng = run(tree1, TreeState.at_rest(tree1.n_joints), motion, 50, 0.25)
    left, right = eng.joint_torques(0.25, motion, motion.side_time(0.25, "left")), eng.joint_torques(0.25, motion, motion.side_time(0.25, "right"))
    # accelerating (left) vs cruising (right): the inertial part of the torque drops out
    assert np.abs(left - right).max() > 0.5 * np.abs(left).max()


def test_linear_solver_sparse_for_large_trees():
    """Exudyn's dense default is slow for large trees (measured: 200 joints 32 ms vs 12 ms per step
    sparse): "auto" takes the sparse solver from SPARSE_FROM_JOINTS joints up, and both solvers give
    the same motion to round-off."""
    from adapters.exudyn import SPARSE_FROM_JOINTS

    small, large = chain_tree(4), chain_tree(SPARSE_FROM_JOINTS)
    assert ExudynEngine().solver_type(small) == "EXUdense"
    assert ExudynEngine().solver_type(large) == "EigenSparse"
    assert ExudynEngine(linear_solver="dense").solver_type(large) == "EXUdense"
    assert ExudynEngine(linear_solver="sparse").solver_type(small) == "EigenSparse"
    from adapters.registry import parse_engine_list  # the options reach the engine from a spec

    (spec,), _ = parse_engine_list(["exudyn:linear_solver=sparse,reanchor_angle=0.5"])
    made = spec.make(1e-3)
    assert (made.linear_solver, made.reanchor_angle) == ("sparse", 0.5)
    names = tuple(large.joint_names)
    motion = JointMotion(names, np.zeros(large.n_joints), {n: Trapezoid(0.0, 0.2, 0.05, 0.05) for n in names})
    states = {}
    for option in ("auto", "dense"):
        eng = run(large, TreeState.at_rest(large.n_joints), motion, 10, 0.01, linear_solver=option)
        expected = exu.LinearSolverType.EigenSparse if option == "auto" else exu.LinearSolverType.EXUdense
        assert eng._ss.linearSolver.solverType == expected
        states[option] = eng.state()
        eng.close()
    a, b = states["auto"], states["dense"]
    assert np.abs(a.q - motion.evaluate(0.01)[0]).max() < 1e-12
    assert rotation_angle(a.base_rotation.T @ b.base_rotation) < 1e-13
    assert rotation_angle(a.base_rotation) > 1e-6  # the base turned


@pytest.mark.parametrize("linear_solver", ["dense", "sparse"])
def test_stages_use_the_solver_s_own_mass_matrix_with_the_same_numbers(tree1, paper, linear_solver):
    """Inside a Runge-Kutta stage the force user function takes the mass matrix Exudyn's solver has
    just computed at the stage state: the first stage checks it against ComputeItem(MassMatrix), and
    the steps give the same state bit for bit as with ComputeItem at every stage."""
    motion = short_motion(paper, tree1)
    h = 1e-3
    ends = [h * (k + 1) for k in range(60)]
    states = {}
    for stage_mass in (True, False):
        eng = ExudynEngine(dt=h, linear_solver=linear_solver)
        eng.load(tree1, TreeState.at_rest(tree1.n_joints))
        if not stage_mass:
            eng._stage_mass = False  # ComputeItem(MassMatrix) at every stage
        eng.advance(0.0, ends, motion)
        assert eng._stage_mass is stage_mass
        assert eng._stage_mass_checked is stage_mass  # the check ran on the first stage
        states[stage_mass] = eng.state()
        eng.close()
    a, b = states[True], states[False]
    assert np.array_equal(a.base_quat, b.base_quat) and np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd)
    assert rotation_angle(a.base_rotation) > 1e-8  # the base turned


def test_advance_runs_exudyn_s_own_loop_with_the_same_numbers(tree1, paper):
    """advance: one SolveSteps call per run of equal steps on one piece (4 user function calls per
    step, counted), the same state as one step per call to round-off, across a breakpoint."""
    motion = short_motion(paper, tree1)
    h = 1e-3
    ends = [h * (k + 1) for k in range(300)]  # crosses the breakpoint at 0.25 s
    one = ExudynEngine(dt=h)
    many = ExudynEngine(dt=h)
    st = TreeState.at_rest(tree1.n_joints)
    one.load(tree1, st)
    many.load(tree1, st)
    t0 = 0.0
    for t1 in ends:
        one.step(t0, t1, motion)
        t0 = t1
    calls = []
    solve = many._solver.SolveSteps
    inner = many._solver
    many._solver = type("Counting", (), {"it": inner.it, "GetErrorString": inner.GetErrorString,
                                         "GetSystemMassMatrix": lambda self: inner.GetSystemMassMatrix(),
                                         "SolveSteps": lambda self, *a: calls.append(1) or solve(*a)})()
    for k in range(0, 300, 10):
        many.advance(ends[k] - h, ends[k:k + 10], motion)
    assert len(calls) == 30  # one call per 10 steps (0.25 s falls on a sample end)
    a, b = one.state(), many.state()
    assert rotation_angle(a.base_rotation.T @ b.base_rotation) < 1e-14
    assert np.abs(a.q - b.q).max() < 1e-14 and np.abs(a.qd - b.qd).max() < 1e-14
    assert np.abs(b.q - motion.evaluate(0.3)[0]).max() < 1e-12


# ------------------------------------------------------------------------------- gravity, anchor
def test_gravity_is_applied_and_zero_by_default():
    import exudyn.itemInterface as eii

    assert list(eii.ObjectKinematicTree().gravity) == [0.0, 0.0, 0.0]  # Exudyn's default (the adapter sets it)
    tree = chain_tree(3)
    st = TreeState.at_rest(3)
    motion = JointMotion(tuple(tree.joint_names), np.zeros(3), {})
    eng = run(tree, st, motion, 20, 0.2)
    s = eng.state()
    assert np.abs(s.base_position).max() < 1e-15 and np.abs(s.base_linear_velocity).max() < 1e-15
    g = np.array([0.0, 0.0, -9.81])
    gtree = MultibodyTree(tree.bodies, tree.joints, gravity=g)
    eng = run(gtree, st, motion, 20, 0.2)
    s = eng.state()
    # free fall of the (locked) arm: every point accelerates with g, the joints need no torque
    assert np.allclose(s.base_position, 0.5 * g * 0.2**2, rtol=1e-12, atol=1e-15)
    assert np.allclose(s.base_linear_velocity, g * 0.2, rtol=1e-12, atol=1e-15)
    assert np.abs(eng.joint_torques(0.2, motion, motion.side_time(0.2, "left"))).max() < 1e-10


def test_reanchoring_passes_the_cardan_singularity(tree1, paper):
    """A base spinning by more than 90 deg about y: the model re-anchors and still matches the fine solution."""
    st = TreeState.at_rest(tree1.n_joints)
    st.base_angular_velocity = np.array([0.2, 2.5, -0.3])
    motion = short_motion(paper, tree1)
    anchors = []
    eng = run(tree1, st, motion, 200, 1.0, record=lambda e, t: anchors.append(e._R0.copy()))
    n_anchors = len({a.tobytes() for a in anchors})
    assert n_anchors >= 2  # re-anchored at least once
    p_ref, R_ref = fine_solution(tree1, st, motion, 1.0)
    s = eng.state()
    assert rotation_angle(R_ref) > np.radians(100)
    assert rotation_angle(s.base_rotation.T @ R_ref) < 1e-8
    assert np.abs(s.base_position - p_ref).max() < 1e-8
    q, _, _ = motion.evaluate(1.0, 0.9975)
    assert np.abs(s.q - q).max() < 1e-11


# ------------------------------------------------------------------------------ errors, hygiene
def test_errors_are_engine_errors(tree1, paper):
    eng = ExudynEngine()
    with pytest.raises(EngineError):
        eng.step(0.0, 0.001, short_motion(paper, tree1))
    st = TreeState.at_rest(tree1.n_joints)
    st.qd[0] = np.nan
    with pytest.raises(EngineError, match="non-finite"):
        eng.load(tree1, st)
    eng.load(tree1, TreeState.at_rest(tree1.n_joints))
    wrong = JointMotion(("m1",), np.zeros(1), {})
    with pytest.raises(EngineError, match="joints"):
        eng.step(0.0, 0.001, wrong)
    with pytest.raises(EngineError):
        ExudynEngine(linear_solver="magic")
    with pytest.raises(EngineError, match="unknown option"):
        ExudynEngine(integrator="euler")


def test_no_files_and_no_warnings(tree1, paper, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        motion = short_motion(paper, tree1)
        eng = run(tree1, TreeState.at_rest(tree1.n_joints), motion, 20, 0.02)
        eng.body_states()
        eng.joint_torques(0.02, motion, motion.side_time(0.02, "left"))
        ExudynEngine.versions()
        eng.close()
        eng = run(chain_tree(4), TreeState.at_rest(4), JointMotion(("m1", "m2", "m3", "m4"), np.zeros(4), {}), 5,
                  0.005, linear_solver="sparse")
        eng.close()
    assert [str(w.message) for w in caught] == []
    assert list(tmp_path.iterdir()) == []


def test_import_and_run_silent_with_warnings_as_errors(tmp_path):
    """A fresh interpreter with -W error: importing exudyn and the adapter, a few steps, nothing printed."""
    script = textwrap.dedent("""
        import numpy as np
        from adapters.exudyn import ExudynEngine
        from harness.model.motion import JointMotion, Trapezoid
        from harness.model.tree import Body, Joint, MultibodyTree, TreeState
        from harness.model.conventions import DIAGONAL
        bodies = (Body("B1", 800.0, np.zeros(3), np.eye(3) * 192.0), Body("B2", 1.5, np.array([0.0, -0.05, 0.0]), np.eye(3) * 0.005))
        tree = MultibodyTree(bodies, (Joint("m1", 1, 0, 1, DIAGONAL, np.array([0.0, 0.0, 0.675])),))
        motion = JointMotion(("m1",), np.zeros(1), {"m1": Trapezoid(0.0, 0.02, 0.005, 0.1)})
        eng = ExudynEngine(dt=0.001)
        eng.load(tree, TreeState.at_rest(1))
        for k in range(20):
            eng.step(k * 0.001, (k + 1) * 0.001, motion)
        eng.body_states(); eng.joint_torques(0.02, motion, motion.side_time(0.02, "left")); ExudynEngine.versions(); eng.close()
    """)
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-W", "error", "-c", script], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout == "" and out.stderr == ""
    assert list(tmp_path.iterdir()) == []
