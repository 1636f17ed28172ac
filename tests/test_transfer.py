import numpy as np
import pytest

from harness.mission.feasibility import check_feasibility
from harness.model.kinematics import body_states
from harness.model.metrics import system_quantities
from harness.mission.plan import initial_tree, stage_motion_profiles
from harness.model.transfer import kinetic_energy, momentum_of_parts, part_motions, transfer_state


def _stage_end_state(paper, rng, rigid=False):
    tree, state = initial_tree(paper)
    motion = stage_motion_profiles(paper, 0, tree, 0.0)
    state.q = motion.evaluate(10.0)[0]
    if rigid:
        state.qd = np.zeros(tree.n_joints)
    else:
        state.qd = rng.normal(size=tree.n_joints) * 0.1
    state.base_linear_velocity = rng.normal(size=3) * 0.01
    state.base_angular_velocity = rng.normal(size=3) * 0.01
    return tree, state


@pytest.mark.parametrize("stage", [1, 2])
def test_transfer_conserves_momentum_and_cannot_gain_energy(paper, stage):
    rng = np.random.default_rng(stage)
    plans = check_feasibility(paper)
    tree, state = _stage_end_state(paper, rng)
    if stage == 2:  # transfer through stage 2's events first, then move on to stage 3's
        angles = {j.module: j.offset + qi for j, qi in zip(tree.joints, state.q)}
        tree, state, _ = transfer_state(tree, body_states(tree, state), plans[1].assembly, paper.library(), paper.gravity, angles)
        state.q = stage_motion_profiles(paper, 1, tree, 10.0).evaluate(20.0)[0]
        state.qd = rng.normal(size=tree.n_joints) * 0.1
    bs = body_states(tree, state)
    parts = part_motions(tree, bs, paper.library())
    P0, L0 = momentum_of_parts(parts)
    E0 = kinetic_energy(parts)
    angles = {j.module: j.offset + qi for j, qi in zip(tree.joints, state.q)}
    angles.setdefault(10, 0.0)
    new_tree, new_state, report = transfer_state(tree, bs, plans[stage].assembly, paper.library(), paper.gravity, angles)
    after = part_motions(new_tree, body_states(new_tree, new_state), paper.library())
    P1, L1 = momentum_of_parts(after)
    scale_P = sum(pm.mass * np.linalg.norm(pm.v) for pm in parts.values())
    scale_L = sum(np.linalg.norm(pm.inertia @ pm.w) + pm.mass * np.linalg.norm(np.cross(pm.com, pm.v)) for pm in parts.values())
    assert np.linalg.norm(P1 - P0) <= 1e-12 * scale_P
    assert np.linalg.norm(L1 - L0) <= 1e-12 * scale_L
    assert kinetic_energy(after) <= E0 * (1 + 1e-12)
    assert report.kinetic_energy_after == pytest.approx(kinetic_energy(after))
    # the parts do not move: poses are continuous through the event
    for name, pm in parts.items():
        assert np.allclose(after[name].com, pm.com, atol=1e-12)
        assert np.allclose(after[name].R, pm.R, atol=1e-12)
    # system CoM and the momenta as the metrics see them agree too
    s0, s1 = system_quantities(tree, bs), system_quantities(new_tree, body_states(new_tree, new_state))
    assert np.allclose(s0["com"], s1["com"], atol=1e-12)
    assert np.allclose(s0["L"], s1["L"], atol=1e-12 * scale_L)


def test_event_on_rigid_motion_changes_nothing(paper):
    """Undock/dock while the whole robot moves rigidly: every part keeps its velocity exactly."""
    rng = np.random.default_rng(7)
    plans = check_feasibility(paper)
    tree, state = _stage_end_state(paper, rng, rigid=True)
    bs = body_states(tree, state)
    before = part_motions(tree, bs, paper.library())
    angles = {j.module: j.offset + qi for j, qi in zip(tree.joints, state.q)}
    new_tree, new_state, report = transfer_state(tree, bs, plans[1].assembly, paper.library(), paper.gravity, angles)
    after = part_motions(new_tree, body_states(new_tree, new_state), paper.library())
    assert report.joint_rate_residual < 1e-12
    for name in before:
        assert np.allclose(after[name].v, before[name].v, atol=1e-14)
        assert np.allclose(after[name].w, before[name].w, atol=1e-14)
    assert report.kinetic_energy_after == pytest.approx(report.kinetic_energy_before, rel=1e-12)
    # module angles carried over: offsets of the new tree are the modules' current angles
    for j in new_tree.joints:
        assert np.degrees(j.offset) == pytest.approx(np.degrees(angles[j.module]), abs=1e-9)


def test_capture_is_inelastic(paper):
    """Docking a part that moves relative to the arm loses kinetic energy but keeps momentum."""
    rng = np.random.default_rng(3)
    plans = check_feasibility(paper)
    tree, state = _stage_end_state(paper, rng)
    bs = body_states(tree, state)
    angles = {j.module: j.offset + qi for j, qi in zip(tree.joints, state.q)}
    _, _, report = transfer_state(tree, bs, plans[1].assembly, paper.library(), paper.gravity, angles)
    assert report.kinetic_energy_after < report.kinetic_energy_before
    assert np.allclose(report.linear_momentum_after, report.linear_momentum_before, atol=1e-13)
    assert np.allclose(report.angular_momentum_after, report.angular_momentum_before, atol=1e-13)
