"""The reference solution (engine ``reference``): momentum map integrated with DOP853.

With no external force the total momentum is constant (with uniform gravity it changes by the known
amounts M g t and c(t) x M g), so for prescribed q(t), q'(t) the base velocity follows from the
momentum map  A_base(x) nu_base = h(t) - A_joints(x) q'(t).  Only the base pose is integrated
(scipy DOP853, rtol 1e-12, atol 1e-14), piecewise between the profile breakpoints where the
accelerations jump, and through the docking events (handled by the harness like any engine).

Torques come from the harness's own recursive Newton-Euler mixed dynamics
(:mod:`harness.model.inverse_dynamics`) on the reference trajectory: not the R-W solver (under test) and
not any engine.  The per-sample recursions (the momentum map's base twist, the body states, the
Newton-Euler passes) run compiled (:mod:`harness.model.compiled_recursions`).
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from adapters.base import Engine, EngineError
from harness.model import compiled_recursions as compiled
from harness.model.conventions import quat_multiply
from harness.model.kinematics import body_poses, momentum_matrix
from harness.model.tree import BodyStates, MultibodyTree, TreeState


class ReferenceEngine(Engine):
    name = "reference"
    nominal_order = 8
    stepping = "adaptive"
    torque_semantics = "recursive Newton-Euler mixed dynamics (harness.model.inverse_dynamics) on the reference trajectory"

    def __init__(self, dt: float = 1e-3, rtol: float = 1e-12, atol: float = 1e-14, **options):
        super().__init__(dt, **options)
        self.rtol = rtol
        self.atol = atol

    # ----------------------------------------------------------------------------------------
    def load(self, tree: MultibodyTree, state: TreeState, t: float = 0.0) -> None:
        self.tree = tree
        self._state = state.copy()
        self._t = t
        R, p = body_poses(tree, state.base_rotation, state.base_position, state.q)
        A = momentum_matrix(tree, R, p)
        self._h0 = A @ state.velocity_vector()
        self._t_h0 = t
        self._mass = tree.total_mass
        com = sum(b.mass * (p[i] + R[i] @ b.com) for i, b in enumerate(tree.bodies)) / self._mass
        self._c0 = com
        self._gravity = np.asarray(tree.gravity, dtype=float)
        self._weightless = not np.any(self._gravity)
        self._solution = None

    def _momentum(self, t: float) -> np.ndarray:
        """Total momentum at t: constant (the array kept from load, not to be changed), or changed by
        uniform gravity."""
        if self._weightless:
            return self._h0
        g = self._gravity
        h = self._h0.copy()
        s = t - self._t_h0
        M = self._mass
        P0 = h[:3]
        h[:3] = P0 + M * g * s
        h[3:] = h[3:] + np.cross(M * self._c0 * s + 0.5 * P0 * s * s, g)
        return h

    def _base_velocity(self, t, pos, quat, q, qd):
        """Solve the momentum map for the base twist (compiled, body by body)."""
        return compiled.base_twist(self.tree, pos, quat, q, qd, self._momentum(t))

    def _rhs(self, t, y, motion, piece_time):
        q, qd, _ = motion.evaluate(t, piece_time)
        nu_b = self._base_velocity(t, y[:3], y[3:7], q, qd)
        v, w = nu_b[:3], nu_b[3:]
        quat = y[3:7]
        dq = 0.5 * quat_multiply(np.array([0.0, *w]), quat)
        return np.concatenate([v, dq])

    def step(self, t0: float, t1: float, motion) -> None:
        if t1 <= t0:
            return
        piece = motion.piece_time(t0, t1)
        sol = self._solution
        if sol is None or not (sol.t0 <= t0 + 1e-15 and t1 <= sol.t1 + 1e-15 and sol.piece == motion.piece(piece)):
            # integrate the whole smooth piece that contains this step, once, with dense output
            end = motion.segment_end(piece)
            y0 = np.concatenate([self._state.base_position, self._state.base_quat])
            res = solve_ivp(
                self._rhs,
                (t0, end),
                y0,
                method="DOP853",
                rtol=self.rtol,
                atol=self.atol,
                dense_output=True,
                args=(motion, piece),
            )
            if not res.success:
                raise EngineError(f"reference integration failed at t = {t0:.6f} s: {res.message}")
            res.t0, res.t1, res.piece = t0, end, motion.piece(piece)
            res.y_end = res.y[:, -1]
            self._solution = sol = res
            self.nfev = getattr(self, "nfev", 0) + res.nfev
        y = sol.y_end if abs(t1 - sol.t1) < 1e-15 else sol.sol(t1)
        quat = y[3:7] / np.linalg.norm(y[3:7])
        q, qd, _ = motion.evaluate(t1, piece)
        nu_b = self._base_velocity(t1, y[:3], quat, q, qd)
        self._state = TreeState(y[:3].copy(), quat, nu_b[:3], nu_b[3:], q, qd)
        self._t = t1

    def state(self) -> TreeState:
        return self._state.copy()

    def body_states(self) -> BodyStates:
        return compiled.body_states(self.tree, self._state)

    def joint_torques(self, t: float, motion, piece_time: float) -> np.ndarray:
        qdd = motion.evaluate(t, piece_time)[2]
        return compiled.joint_torques(self.tree, self._state, qdd)

    @classmethod
    def versions(cls) -> dict:
        import scipy

        return {"scipy": scipy.__version__}
