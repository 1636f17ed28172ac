"""The reference solution (engine ``reference``): momentum map integrated with DOP853.

With no external force the total momentum is constant (with uniform gravity it changes by the known
amounts M g t and c(t) x M g), so for prescribed q(t), q'(t) the base velocity follows from the
momentum map  A_base(x) nu_base = h(t) - A_joints(x) q'(t).  Only the base pose is integrated
(scipy DOP853, rtol 1e-12, atol 1e-14), piecewise between the profile breakpoints where the
accelerations jump, and through the docking events (handled by the harness like any engine).

Torques come from the harness's own recursive Newton-Euler mixed dynamics
(:mod:`harness.model.inverse_dynamics`) on the reference trajectory: not the R-W solver (under test) and
not any engine.  The per-sample recursions (the momentum map's base twist, the body states, the
Newton-Euler passes) run compiled (:mod:`harness.model.compiled_recursions`).  For a block of samples
(``record_block``) the dense output is evaluated at all of a smooth piece's sample times at once and
the joint values come from the motion's array form (:mod:`adapters.compiled_motion`).
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from adapters.base import Engine, EngineError, SampleBlock, keeps_methods
from adapters.compiled_motion import motion_arrays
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

    def _covers(self, t0: float, t1: float, motion, piece: float) -> bool:
        sol = self._solution
        return sol is not None and sol.t0 <= t0 + 1e-15 and t1 <= sol.t1 + 1e-15 and sol.piece == motion.piece(piece)

    def _integrate_piece(self, t0: float, motion, piece: float, y0: np.ndarray):
        """Integrate the whole smooth piece that contains ``piece`` from the base pose ``y0`` at ``t0``,
        once, with dense output."""
        end = motion.segment_end(piece)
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
        self._solution = res
        self.nfev = getattr(self, "nfev", 0) + res.nfev
        return res

    @staticmethod
    def _pose_at(sol, t: float) -> np.ndarray:
        """[position, unit quaternion] of the base at t on the dense solution ``sol``."""
        y = sol.y_end if abs(t - sol.t1) < 1e-15 else sol.sol(t)
        return np.concatenate([y[:3], y[3:7] / np.linalg.norm(y[3:7])])

    def step(self, t0: float, t1: float, motion) -> None:
        if t1 <= t0:
            return
        piece = motion.piece_time(t0, t1)
        if not self._covers(t0, t1, motion, piece):
            self._integrate_piece(t0, motion, piece, np.concatenate([self._state.base_position, self._state.base_quat]))
        pose = self._pose_at(self._solution, t1)
        quat = pose[3:]
        q, qd, _ = motion.evaluate(t1, piece)
        nu_b = self._base_velocity(t1, pose[:3], quat, q, qd)
        self._state = TreeState(pose[:3].copy(), quat, nu_b[:3], nu_b[3:], q, qd)
        self._t = t1

    def records_blocks(self, motion) -> bool:
        """This class's own stepping and sampling, and a motion with an array form."""
        return keeps_methods(self, ReferenceEngine) and motion_arrays(motion) is not None

    def record_block(self, t0: float, block: SampleBlock, motion) -> None:
        """The steps of ``block`` (the smooth pieces integrated as ``step`` does, each piece's dense output
        evaluated at all its sample times in one call), then every sample's base twist, body states and
        torques by the compiled recursions of the per-sample calls, with the joint values of the motion's
        array form (equal to ``motion.evaluate`` to round-off; trapezoids bit for bit)."""
        arrays = motion_arrays(motion)
        S, n, ends = block.n_samples, self.tree.n_joints, block.step_ends
        st = self._state
        state_t, state_pt = np.full(S, self._t), np.zeros(S)
        stepped = np.zeros(S, dtype=np.bool_)
        pos, quat, h = np.empty((S, 3)), np.empty((S, 4)), np.empty((S, 6))
        q, qd, nu = np.empty((S, n)), np.empty((S, n)), np.empty((S, 6))
        pos[:], quat[:], q[:], qd[:] = st.base_position, st.base_quat, st.q, st.qd  # samples before any step
        nu[:, :3], nu[:, 3:] = st.base_linear_velocity, st.base_angular_velocity
        by_solution: dict = {}  # id -> (solution, samples, times) whose poses come from its dense output
        done, t_prev, piece = 0, float(t0), 0.0
        pose_known = True  # the pose at t_prev is st's (no step taken yet)
        for s in range(S):
            k = int(block.sample_steps[s])
            for i in range(done, k):
                t1 = float(ends[i])
                if not t1 > t_prev:
                    raise EngineError(f"reference: step ends are not increasing after {t_prev}")
                piece = motion.piece_time(t_prev, t1)
                if not self._covers(t_prev, t1, motion, piece):
                    y0 = (np.concatenate([st.base_position, st.base_quat]) if pose_known
                          else self._pose_at(self._solution, t_prev))
                    self._integrate_piece(t_prev, motion, piece, y0)
                t_prev, pose_known = t1, False
            if k > done:
                sol = self._solution
                by_solution.setdefault(id(sol), (sol, [], []))
                by_solution[id(sol)][1].append(s)
                by_solution[id(sol)][2].append(t_prev)
                state_t[s], state_pt[s], stepped[s] = t_prev, piece, True
            elif s > 0:  # no step since the previous sample: its state
                state_t[s], state_pt[s], stepped[s] = state_t[s - 1], state_pt[s - 1], stepped[s - 1]
            done = k
        for sol, samples, times in by_solution.values():
            times = np.array(times)
            ys = np.atleast_2d(sol.sol(times).T)
            at_end = np.abs(times - sol.t1) < 1e-15
            ys[at_end] = sol.y_end
            pos[samples] = ys[:, :3]
            quat[samples] = ys[:, 3:7] / np.linalg.norm(ys[:, 3:7], axis=1)[:, None]
        for s in range(1, S):
            if int(block.sample_steps[s]) == int(block.sample_steps[s - 1]):
                pos[s], quat[s] = pos[s - 1], quat[s - 1]
        for s in range(S):
            h[s] = self._momentum(float(state_t[s]))
        tree, bounds, pts = self.tree, block.row_bounds, block.row_piece_time
        block.steps = done
        try:
            for s in range(S):  # the per-sample recursions: the compiled calls of state, body_states, joint_torques
                if stepped[s]:
                    joints = arrays.evaluate(state_t[s], state_pt[s])
                    q[s], qd[s] = joints[0], joints[1]
                    nu[s] = compiled.base_twist(tree, pos[s], quat[s], q[s], qd[s], h[s])
                R, p, block.com[s], block.v[s], block.w[s] = compiled.body_state_arrays(
                    tree, pos[s], quat[s], nu[s, :3], nu[s, 3:], q[s], qd[s])
                block.R[s], block.origin[s], block.q[s], block.qd[s] = R, p, q[s], qd[s]
                for r in range(int(bounds[s]), int(bounds[s + 1])):
                    qdd = arrays.evaluate(float(block.sample_t[s]), float(pts[r]))[2]
                    block.tau[r] = compiled.mixed_at(tree, R, p, nu[s, 3:], nu[s, :3], qd[s], qdd)[2]
                block.filled = s + 1
        except np.linalg.LinAlgError as exc:
            raise EngineError(f"reference: singular momentum map or base inertia at t = {block.sample_t[block.filled]:.6f} s: "
                              f"{exc}") from None
        if done:
            self._state = TreeState(pos[-1].copy(), quat[-1].copy(), nu[-1, :3].copy(), nu[-1, 3:].copy(), q[-1].copy(),
                                    qd[-1].copy())
            self._t = t_prev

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
