"""The harness's Newton-Euler (reference torques): vectorised sums equal the plain recursion."""
import numpy as np
import pytest

import harness.model.inverse_dynamics as ID
from harness.model.kinematics import body_poses, mass_matrix
from harness.model.tree import TreeState


@pytest.mark.parametrize("stage", [0, 1, 2])
def test_vectorised_newton_euler_equals_the_recursion(trees, stage):
    tree = trees[stage]
    rng = np.random.default_rng(stage)
    n = tree.n_joints
    R0, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R0 *= np.sign(np.linalg.det(R0))
    R, p = body_poses(tree, R0, rng.normal(size=3), rng.normal(size=n))
    args = (tree, R, p, *rng.normal(size=(4, 3)), rng.normal(size=n), rng.normal(size=n), np.array([0.0, 0.0, -1.62]))
    for a, b in zip(ID._newton_euler_recursive(*args), ID._newton_euler(*args)):
        assert np.allclose(a, b, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(a).max()))


def test_mixed_dynamics_matches_the_mass_matrix(trees):
    """Base rows vanish and torques equal M nu' + h from the canonical mass matrix (h by difference)."""
    tree = trees[1]
    rng = np.random.default_rng(5)
    st = TreeState.at_rest(tree.n_joints)
    st.q = rng.normal(size=tree.n_joints)
    qdd = rng.normal(size=tree.n_joints)
    a0, alpha0, tau, residual = ID.mixed_dynamics(tree, st, qdd)  # at rest: no velocity terms
    M = mass_matrix(tree, st)
    acc = np.concatenate([a0, alpha0, qdd])
    assert residual < 1e-10
    assert np.allclose(M @ acc, np.concatenate([np.zeros(6), tau]), atol=1e-10 * np.abs(M).max())
