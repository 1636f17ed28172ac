"""Checks shared by the adapter tests that run the stage-1 test motion (MuJoCo, Drake): joint tracking,
momentum conservation, attitude against the reference, torques against the harness's Newton-Euler,
a smooth profile, and one-line load errors.  ``states``/``body``/``torques`` map a sample time to the
engine's TreeState, BodyStates and joint torques there."""
from __future__ import annotations

import numpy as np
import pytest

from harness.model import kinematics as K
from harness.model.conventions import rotation_angle
from harness.model.inverse_dynamics import joint_torques as ne_joint_torques
from adapters.reference import ReferenceEngine
from harness.model.tree import Body, MultibodyTree, TreeState


def attitude_error_deg(R, R_ref) -> float:
    return float(np.degrees(rotation_angle(R.T @ R_ref)))


def assert_joints_track(motion, states, tol=1e-9) -> None:
    """q and q' at every sample equal the profile's (left side of a breakpoint)."""
    for t, s in states.items():
        q, qd, _ = motion.evaluate(t, piece_time=t - 1e-9)
        assert np.max(np.abs(s.q - q)) < tol, t
        assert np.max(np.abs(s.qd - qd)) < tol, t


def assert_momentum_conserved(tree, state, states, rel=1e-9) -> None:
    """Total momentum at every sample equals the initial one, relative to the momentum the arm's
    motion carries (the part the base must cancel), which must be substantial."""
    R0, p0 = K.body_poses(tree, state.base_rotation, state.base_position, state.q)
    h0 = K.momentum_matrix(tree, R0, p0) @ state.velocity_vector()
    lin_scale = ang_scale = 0.0
    drifts = []
    for s in states.values():
        R, p = K.body_poses(tree, s.base_rotation, s.base_position, s.q)
        A = K.momentum_matrix(tree, R, p)
        arm = A[:, 6:] @ s.qd
        lin_scale, ang_scale = max(lin_scale, np.linalg.norm(arm[:3])), max(ang_scale, np.linalg.norm(arm[3:]))
        drifts.append(A @ s.velocity_vector() - h0)
    assert lin_scale > 1e-2 and ang_scale > 1e-2  # the test motion moves the arm
    for dh in drifts:
        assert np.linalg.norm(dh[:3]) <= rel * lin_scale
        assert np.linalg.norm(dh[3:]) <= rel * ang_scale


def assert_matches_reference(reference, states, body, tol_deg=1e-8, tol_m=1e-10) -> None:
    """Base attitude and position at every sample against the reference solution; the engine's own
    base body pose says the same."""
    assert np.degrees(rotation_angle(reference[1.0].base_rotation)) > 1.0  # the base really turns
    for t, s in states.items():
        err = attitude_error_deg(s.base_rotation, reference[t].base_rotation)
        assert err < tol_deg, (t, err)
        assert np.linalg.norm(s.base_position - reference[t].base_position) < tol_m
        assert attitude_error_deg(body[t].R[0], reference[t].base_rotation) < tol_deg


def assert_torques_match_newton_euler(tree, motion, states, torques, rel=1e-8) -> None:
    """Torques at the engine's state equal the harness's Newton-Euler mixed dynamics (independent code)."""
    for t, s in states.items():
        ne = ne_joint_torques(tree, s, motion.evaluate(t, piece_time=t - 1e-9)[2])
        assert np.max(np.abs(ne)) > 1e-3
        assert np.max(np.abs(torques[t] - ne)) <= rel * np.max(np.abs(ne)), t


def assert_smooth_profile_followed(tree, state, motion, s, tau, t=0.2) -> None:
    """After a smooth (non-trapezoid) motion up to t: joints on the profile, base attitude as the
    reference's and torques as Newton-Euler's, so the profile was evaluated at every stage's time."""
    ref = ReferenceEngine(rtol=1e-12, atol=1e-14)
    ref.load(tree, state, 0.0)
    ref.step(0.0, t, motion)
    q, qd, qdd = motion.evaluate(t)
    assert np.max(np.abs(s.q - q)) < 1e-9
    assert np.max(np.abs(s.qd - qd)) < 1e-9
    assert attitude_error_deg(s.base_rotation, ref.state().base_rotation) < 1e-8
    ne = ne_joint_torques(tree, s, qdd)
    assert np.max(np.abs(tau - ne)) <= 1e-8 * np.max(np.abs(ne))


def assert_bad_inertia_is_a_one_line_error(engine, error_type, prefix: str) -> None:
    """A body whose inertia violates the triangle inequality: the engine refuses it at load with one
    line that names the engine."""
    tree = MultibodyTree((Body("B1", 1.0, np.zeros(3), np.diag([1.0, 1.0, 5.0])),), ())
    with pytest.raises(error_type) as info:
        engine.load(tree, TreeState.at_rest(0), 0.0)
    assert str(info.value).startswith(prefix) and "\n" not in str(info.value)
