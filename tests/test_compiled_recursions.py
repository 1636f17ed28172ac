"""The compiled per-sample recursions (harness.model.compiled_recursions) against the plain numpy model
functions they stand for: forward kinematics, body states, the momentum map's base twist, the
Newton-Euler passes and mixed dynamics, on the paper's stage trees and on a tree with sliding joints
(with gravity)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import harness.model.inverse_dynamics as ID
from harness.model import compiled_recursions as C
from harness.model import kinematics as K
from harness.model.tree import TreeState
from prismatic_tree import mixed_tree

ROOT = Path(__file__).resolve().parents[1]
CASES = ["stage1", "stage2", "stage3", "mixed"]


@pytest.fixture(scope="module", params=CASES)
def tree(request, trees):
    if request.param == "mixed":
        return mixed_tree(gravity=(0.3, -0.2, -9.81))
    return trees[CASES.index(request.param)]


def random_state(tree, seed) -> TreeState:
    rng = np.random.default_rng(seed)
    qt = rng.normal(size=4)
    return TreeState(rng.normal(size=3), qt / np.linalg.norm(qt), rng.normal(size=3), rng.normal(size=3),
                     rng.uniform(-np.pi, np.pi, tree.n_joints), rng.normal(size=tree.n_joints))


def assert_close(a, b, rel=1e-13):
    """Equal to round-off, relative to the larger entry of ``b`` (and at least 1)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    assert np.abs(a - b).max() <= rel * max(1.0, np.abs(b).max()), np.abs(a - b).max()


def test_body_poses_and_states_equal_the_plain_kinematics(tree):
    for seed in range(3):
        st = random_state(tree, seed)
        for a, b in zip(C.body_poses(tree, st.base_rotation, st.base_position, st.q),
                        K.body_poses(tree, st.base_rotation, st.base_position, st.q)):
            assert_close(a, b)
        mine, plain = C.body_states(tree, st), K.body_states(tree, st)
        for name in ("R", "origin", "com", "v", "w"):
            assert_close(getattr(mine, name), getattr(plain, name))


def test_base_twist_solves_the_momentum_map(tree):
    """For the momentum h = A nu of a state, the base twist at that configuration and joint rates is
    the state's own base velocity; other joint rates give A_base^-1 (h - A_joints qd)."""
    st = random_state(tree, 7)
    R, p = K.body_poses(tree, st.base_rotation, st.base_position, st.q)
    A = K.momentum_matrix(tree, R, p)
    h = A @ st.velocity_vector()
    nu_b = C.base_twist(tree, st.base_position, st.base_quat, st.q, st.qd, h)
    assert_close(nu_b, np.concatenate([st.base_linear_velocity, st.base_angular_velocity]), 1e-12)
    qd = np.random.default_rng(8).normal(size=tree.n_joints)
    expected = np.linalg.solve(A[:, :6], h - A[:, 6:] @ qd)
    assert_close(C.base_twist(tree, st.base_position, st.base_quat, st.q, qd, h), expected, 1e-12)


def test_newton_euler_equals_the_plain_recursion(tree):
    rng = np.random.default_rng(3)
    n = tree.n_joints
    st = random_state(tree, 4)
    R, p = K.body_poses(tree, st.base_rotation, st.base_position, st.q)
    args = (tree, R, p, *rng.normal(size=(4, 3)), rng.normal(size=n), rng.normal(size=n), np.array([0.0, 0.0, -1.62]))
    for a, b in zip(C.newton_euler(*args), ID._newton_euler_recursive(*args)):
        assert_close(a, b)


def test_mixed_dynamics_equals_the_plain_one(tree):
    """Same base accelerations and torques; the base wrench left over is round-off."""
    st = random_state(tree, 5)
    qdd = np.random.default_rng(6).normal(size=tree.n_joints)
    mine, plain = C.mixed_dynamics(tree, st, qdd), ID.mixed_dynamics(tree, st, qdd)
    for a, b in zip(mine[:3], plain[:3]):
        assert_close(a, b, 1e-12)
    assert_close(C.joint_torques(tree, st, qdd), plain[2], 1e-12)
    assert mine[3] < 1e-10 * max(1.0, np.abs(plain[2]).max())


def test_inputs_are_taken_as_given_in_any_layout(tree):
    """Strided views, integer arrays and an unnormalised quaternion give the results of their
    contiguous float, unit-quaternion forms."""
    st = random_state(tree, 9)
    n = tree.n_joints
    strided = np.zeros((n, 2))
    strided[:, 0] = st.q
    R0 = np.asfortranarray(st.base_rotation)
    for a, b in zip(C.body_poses(tree, R0, st.base_position, strided[:, 0]),
                    C.body_poses(tree, st.base_rotation, st.base_position, st.q)):
        assert np.array_equal(a, b)
    scaled = TreeState(st.base_position, 3.0 * st.base_quat, st.base_linear_velocity, st.base_angular_velocity,
                       st.q, st.qd)
    assert_close(C.body_states(tree, scaled).R, C.body_states(tree, st).R, 1e-15)
    zero = C.body_poses(tree, np.eye(3), np.zeros(3, dtype=int), np.zeros(n, dtype=int))
    assert np.allclose(zero[0], K.body_poses(tree, np.eye(3), np.zeros(3), np.zeros(n))[0], rtol=0, atol=1e-15)


def test_tree_arrays_are_built_once_per_tree(tree):
    a = C.tree_arrays(tree)
    assert C.tree_arrays(tree) is a
    assert a.parents.dtype == np.int64 and a.prismatic.dtype == np.bool_
    assert list(a.parents) == [j.parent for j in tree.joints]
    assert list(a.prismatic) == [j.is_prismatic for j in tree.joints]
    assert np.array_equal(a.support, K.support(tree))


def test_the_plain_model_layer_never_imports_numba():
    """Planning a mission, transferring a state and the plain kinematics stay Numba-free (a process
    that only needs them does not pay for Numba's import); the compiled forms bring it in."""
    code = ("import sys\n"
            "import harness.mission.plan, harness.model.kinematics, harness.model.inverse_dynamics\n"
            "import harness.model.transfer, harness.sim.runner\n"
            "before = 'numba' in sys.modules\n"
            "import harness.model.compiled_recursions\n"
            "print(before, 'numba' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "True"]


def test_adapters_share_the_model_layer_jit_helper():
    """``adapters.jit`` is the model layer's helper itself (one cache placement, one state)."""
    import adapters.jit
    import harness.model.jit

    assert adapters.jit is harness.model.jit
    from adapters.jit import njit

    assert njit is harness.model.jit.njit


def test_a_massless_system_has_no_base_twist():
    """With no mass and no inertia the momentum map is singular: an error, as numpy's solve gives."""
    from harness.model.tree import Body, MultibodyTree

    tree = MultibodyTree((Body("B1", 0.0, np.zeros(3), np.zeros((3, 3))),), ())
    with pytest.raises(np.linalg.LinAlgError, match="singular"):
        C.base_twist(tree, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(0), np.zeros(0), np.ones(6))
