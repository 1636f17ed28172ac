"""The compiled mixed-dynamics kernel (adapters/mixed_dynamics.py) against numpy's solve, with an
engine's own coordinate order, and its refusal of a base block that is not positive definite."""
import numpy as np

from adapters.mixed_dynamics import mixed_torques


def _system(rng, n):
    A = rng.normal(size=(6 + n, 6 + n))
    return A @ A.T + (6 + n) * np.eye(6 + n), rng.normal(size=6 + n), rng.normal(size=6 + n), rng.normal(size=n)


def test_kernel_equals_the_mixed_dynamics_in_any_coordinate_order():
    rng = np.random.default_rng(0)
    n = 7
    M, bias, passive, qdd = _system(rng, n)
    h = bias - passive
    a = -np.linalg.solve(M[:6, :6], M[:6, 6:] @ qdd + h[:6])
    tau = M[6:, :6] @ a + M[6:, 6:] @ qdd + h[6:]
    # the base block's acceleration and the torques make M [a; qdd] + h = [0; tau]
    assert np.abs((M @ np.r_[a, qdd] + h)[:6]).max() < 1e-12
    # the same system in an engine's order: coordinate i of [base, joints] is the engine's order[i]
    order = rng.permutation(6 + n)
    Me = np.empty_like(M)
    Me[np.ix_(order, order)] = M
    be, pe = np.empty_like(bias), np.empty_like(passive)
    be[order], pe[order] = bias, passive
    out = np.full(6 + n, np.nan)
    index = order[6:].astype(np.int64)  # written where the engine keeps the joint forces
    assert mixed_torques(Me, be, pe, qdd, order.astype(np.int64), out, index) == 0
    assert np.abs(out[index] - tau).max() <= 1e-12 * np.abs(tau).max()
    assert np.all(np.isnan(out[order[:6]]))  # base rows untouched


def test_kernel_refuses_a_base_block_that_is_not_positive_definite():
    rng = np.random.default_rng(1)
    M, bias, passive, qdd = _system(rng, 3)
    M[2, 2] = -1.0
    out = np.zeros(3)
    assert mixed_torques(M, bias, passive, qdd, np.arange(9, dtype=np.int64), out, np.arange(3, dtype=np.int64)) == 3
    assert np.all(out == 0.0)
