"""Compiled per-sample work of the reference engine for a block of samples (``record_block``).

The reference integrates the base pose with SciPy's DOP853 (in :mod:`adapters.reference`); at each
sample it then needs the base twist from the momentum map, the world state of every body and the
joint torques of the mixed dynamics at the sample's output rows.  :func:`sample_states` does those
for every sample of a block in one compiled call, with the kernels the per-sample calls use
(:mod:`harness.model.kinematics_kernels`, :mod:`harness.model.newton_euler_kernels`) and the joint
values of the motion's array form (:mod:`adapters.compiled_motion`: equal to
``JointMotion.evaluate`` to round-off).
"""
from __future__ import annotations

import numpy as np

from adapters import compiled_motion
from adapters.jit import njit
from harness.model import kinematics_kernels as kk
from harness.model import newton_euler_kernels as nk


@njit(error_model="numpy", depends=(compiled_motion, kk, nk))
def sample_states(parents, axes, origins, K, K2, prismatic, masses, coms, inertias, support, gravity, q0, trapezoids,
                  deltas, knots, knot_ptr, orders, coefficients, coef_ptr, state_t, state_pt, stepped, pos, quat, h,
                  q, qd, nu, row_sample, row_t, row_pt, R, origin, com, v, w, tau):
    """For each sample s: when ``stepped[s]``, the joint values q, q' of the motion at ``state_t[s]``
    on the piece of ``state_pt[s]`` into ``q``, ``qd`` [s] and the base twist nu = [v of the base frame
    origin; w] (world) that gives the momentum ``h[s]`` into ``nu[s]`` (otherwise ``q``, ``qd``, ``nu``
    [s] are the engine's state, given); then the body states (world) into ``R``, ``origin``, ``com``,
    ``v``, ``w`` [s].  For each output row r (of sample ``row_sample[r]``): the joint torques with the
    motion's q'' at ``row_t[r]`` on the piece of ``row_pt[r]`` into ``tau[r]`` (Newton-Euler with the base at rest,
    the base accelerations that cancel its wrench, Newton-Euler again)."""
    S = state_t.shape[0]
    n = parents.shape[0]
    jt = np.empty((3, n))
    zero = np.zeros(3)
    for s in range(S):
        if stepped[s]:
            compiled_motion.evaluate_into(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr,
                                          state_t[s], state_pt[s], jt)
            for j in range(n):
                q[s, j] = jt[0, j]
                qd[s, j] = jt[1, j]
            A, rhs = kk.momentum_map(parents, axes, origins, K, K2, prismatic, masses, coms, inertias, support, pos[s],
                                     quat[s], q[s], qd[s], h[s])
            nu[s] = np.linalg.solve(A, rhs)
        Rs, ps = kk.poses(parents, axes, origins, K, K2, prismatic, kk.quat_matrix(quat[s]), pos[s], q[s])
        cs, vs, ws = kk.velocities(parents, axes, prismatic, coms, Rs, ps, nu[s, :3], nu[s, 3:], qd[s])
        R[s] = Rs
        origin[s] = ps
        com[s] = cs
        v[s] = vs
        w[s] = ws
    wrench = np.empty(6)
    for r in range(row_sample.shape[0]):
        s = row_sample[r]
        compiled_motion.evaluate_into(q0, trapezoids, deltas, knots, knot_ptr, orders, coefficients, coef_ptr,
                                      row_t[r], row_pt[r], jt)
        F, Nm, _ = nk.newton_euler(parents, axes, prismatic, masses, coms, inertias, R[s], origin[s], nu[s, 3:],
                                   nu[s, :3], zero, zero, qd[s], jt[2], gravity)
        for a in range(3):
            wrench[a] = F[a]
            wrench[3 + a] = Nm[a]
        acc = -np.linalg.solve(nk.locked_inertia(masses, coms, inertias, R[s], origin[s]), wrench)
        _, _, t = nk.newton_euler(parents, axes, prismatic, masses, coms, inertias, R[s], origin[s], nu[s, 3:],
                                  nu[s, :3], acc[3:], acc[:3], qd[s], jt[2], gravity)
        tau[r] = t
