"""The native Roberson-Wittenburg engine: the paper's formulation (Section 3) integrated with RK4.

* ``load`` builds the constant R-W data (S, T, C, d = -C T, axes, inertias) of the tree; turning
  (revolute) and sliding (prismatic) hinges;
* ``step`` / ``advance`` advance the free base with classical RK4 (:mod:`adapters.rw.integrator`), the
  joints following the prescribed profile at each stage time (piece chosen by the step midpoint);
* ``joint_torques`` solves the actuated rows of eq. (28) at the current state (mixed dynamics);
* ``body_states`` comes from the formulation's own kinematics (eq. 1, 4, 14, 16), not the harness's.

Option ``kernel``: "compiled" (default) runs the Numba kernel of :mod:`adapters.rw.kernel` -- every
step between two samples in one call, and the torques and body states by its recursions, written
straight into the run's arrays for a block of samples (``record_block``); "numpy"
forms the configurations, torques and body states in the vectorised matrix form of
:mod:`adapters.rw.dynamics` (same equations, same results to round-off; the RK4 stages are the
kernel's in both).  A motion whose profiles have no array form (:mod:`adapters.compiled_motion`)
is stepped from Python with the compiled configurations.

:meth:`RWEngine.native_step` gives the kernel's own work for one step (for the bench).
"""
from __future__ import annotations

import numpy as np

from adapters.base import Engine, EngineError, SampleBlock, keeps_methods
from adapters.rw import kernel as compiled
from adapters.rw.dynamics import com_velocities, kinematics, mixed_dynamics
from adapters.rw.integrator import Stepper, quat_to_rotation
from adapters.rw.matrices import RWModel, build_model
from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState


def _check_ends(t0: float, ends: np.ndarray) -> None:
    """Step ends (at least one) must increase from ``t0``."""
    if not (ends[0] > t0 and (ends.size == 1 or np.all(ends[1:] > ends[:-1]))):
        raise EngineError(f"rw: step ends {ends[:3]} ... are not increasing after their start {t0}")


class RWEngine(Engine):
    name = "rw"
    nominal_order = 4
    stepping = "step"
    torque_semantics = "inverse dynamics at the current state"

    def __init__(self, dt: float = 1e-3, kernel: str = "compiled", **options):
        super().__init__(dt, **options)
        kernel = str(kernel).lower()
        if kernel not in Stepper.FORMS:
            raise EngineError(f"rw: unknown kernel {kernel!r} ({', '.join(Stepper.FORMS)})")
        self.kernel = kernel
        self._stepper: Stepper | None = None
        self._one = np.empty(1)  # the end of a single step
        self._checked_motion = None
        self.model: RWModel | None = None
        self._y: np.ndarray | None = None
        self._q: np.ndarray | None = None
        self._qd: np.ndarray | None = None
        self._gravity = None
        self.t = 0.0

    # ------------------------------------------------------------------------------------------
    def load(self, tree: MultibodyTree, state: TreeState, t: float = 0.0) -> None:
        try:
            self.model = build_model(tree)
            self._stepper = Stepper(self.model, tree.gravity, self.kernel)
        except Exception as exc:  # noqa: BLE001 - any failure is an engine error with a short message
            raise EngineError(f"rw: cannot build the R-W model of {tree.label or 'the tree'}: {exc}") from None
        self.tree = tree
        self._checked_motion = None
        g = np.asarray(tree.gravity, dtype=float)
        self._gravity = g.copy() if np.any(g != 0.0) else None
        n = tree.n_joints
        q = np.asarray(state.q, dtype=float)
        qd = np.asarray(state.qd, dtype=float)
        if q.shape != (n,) or qd.shape != (n,):
            raise EngineError(f"rw: state has {q.size} joint values, the tree has {n} joints")
        quat = np.asarray(state.base_quat, dtype=float)
        norm = np.linalg.norm(quat)
        if not np.isfinite(norm) or norm == 0.0:
            raise EngineError("rw: invalid base quaternion")
        self._y = np.concatenate(
            [
                np.asarray(state.base_position, dtype=float),
                quat / norm,
                np.asarray(state.base_linear_velocity, dtype=float),
                np.asarray(state.base_angular_velocity, dtype=float),
            ]
        )
        self._q = q.copy()
        self._qd = qd.copy()
        self.t = float(t)

    def _check(self, motion: JointMotion | None = None) -> None:
        if self.model is None:
            raise EngineError("rw: no tree loaded (call load first)")
        if motion is not None and motion is not self._checked_motion:
            if tuple(motion.joint_names) != tuple(self.tree.joint_names):
                raise EngineError("rw: the motion's joints do not match the loaded tree's joints")
            self._checked_motion = motion  # a JointMotion is frozen: checked once

    def step(self, t0: float, t1: float, motion: JointMotion) -> None:
        self._one[0] = t1
        self._advance(t0, self._one, motion)

    def advance(self, t0: float, ends, motion: JointMotion) -> None:
        """RK4 steps from ``t0`` through ``ends`` in one call (:meth:`_advance`); one ``step`` call per
        step for a subclass that has its own ``step``."""
        if type(self).step is not RWEngine.step:
            return super().advance(t0, ends, motion)
        self._advance(t0, ends, motion)

    def _advance(self, t0: float, ends, motion: JointMotion) -> None:
        """RK4 steps from ``t0`` through ``ends`` (increasing), in one compiled call when it can."""
        self._check(motion)
        t0 = float(t0)
        ends = np.ascontiguousarray(ends, dtype=float).reshape(-1)
        if ends.size == 0:
            return
        _check_ends(t0, ends)
        done = self._steps(t0, ends, motion)
        if done < ends.size:
            raise EngineError(f"rw: non-finite base state after the step to t = {ends[done]:.6g} s")

    def _steps(self, t0: float, ends: np.ndarray, motion: JointMotion) -> int:
        """The stepper's RK4 steps through ``ends`` (checked by the caller); the engine's joint state and
        time follow the last step done.  Returns the steps done (fewer than ``ends`` when a step gives a
        non-finite state)."""
        try:
            done, joints = self._stepper.advance(self._y, t0, ends, motion)
        except (FloatingPointError, ValueError, ZeroDivisionError, np.linalg.LinAlgError) as exc:
            raise EngineError(f"rw: steps {t0:.6g}->{ends[-1]:.6g} s failed: {exc}") from None
        if done:  # the stepper's joint buffer (or the motion's arrays), written by nothing but advance
            self._q, self._qd = joints[0], joints[1]
            self.t = float(ends[done - 1])
        return done

    def records_blocks(self, motion: JointMotion) -> bool:
        """Compiled kernel, a motion with an array form, and this class's own stepping and sampling."""
        return (self.kernel == "compiled" and self._stepper is not None and keeps_methods(self, RWEngine)
                and self._stepper.motion_arrays(motion) is not None)

    def record_block(self, t0: float, block: SampleBlock, motion: JointMotion) -> None:
        """Every step and sample of ``block``: the compiled advance to each sample, then the compiled
        body states and torques into the block's arrays (the calls of ``advance``, ``body_states`` and
        ``joint_torques``, without their per-call objects)."""
        self._check(motion)
        stepper = self._stepper
        arrays = stepper.motion_arrays(motion)
        ends = np.ascontiguousarray(block.step_ends, dtype=float)
        if ends.size:
            _check_ends(t0, ends)
        parents, axes, origin, com, inertia, mass, _, prismatic, _, total_mass = stepper._args
        gravity, has_gravity = stepper._gravity, stepper._has_gravity
        N = self.model.n_bodies
        arm, rho, p = np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3))
        acc = np.empty(6)
        y = self._y
        fk, mixed, evaluate = compiled.forward_kinematics, compiled.mixed_dynamics, arrays.evaluate
        bounds, piece_times, steps_at = block.row_bounds, block.row_piece_time, block.sample_steps
        done, t_prev = 0, float(t0)
        for s in range(block.n_samples):
            k = int(steps_at[s])
            if k > done:
                n_done = self._steps(t_prev, ends[done:k], motion)
                block.steps = done + n_done
                if n_done < k - done:
                    raise EngineError(f"rw: non-finite base state after the step to t = {ends[done + n_done]:.6g} s")
                done, t_prev = k, float(ends[k - 1])
            R0 = quat_to_rotation(y[3:7])
            w0 = y[10:13]
            fk(parents, axes, origin, com, prismatic, R0, y[7:10], w0, self._q, self._qd, block.R[s], arm, rho, p,
               block.w[s], block.v[s])
            np.add(arm, y[0:3], out=block.origin[s])
            np.add(rho, y[0:3], out=block.com[s])
            block.q[s], block.qd[s] = self._q, self._qd
            t = float(block.sample_t[s])
            for r in range(int(bounds[s]), int(bounds[s + 1])):
                jq, jqd, jqdd = evaluate(t, float(piece_times[r]))
                mixed(parents, axes, origin, com, inertia, mass, prismatic, total_mass, R0, w0, jq, jqd, jqdd, gravity,
                      has_gravity, acc, block.tau[r])
            block.filled = s + 1

    def native_step(self, t0: float, t1: float, motion: JointMotion):
        """A callable that does the compiled kernel's work of one RK4 step [t0, t1] from the loaded state:
        the configurations at the midpoint and the end (the start's is the previous step's end in a
        run) and the four RK4 stages, on joint values evaluated here; nothing else.  Repeatable (it
        does not advance the engine); returns the base state the step reaches."""
        self._check(motion)
        t0, t1 = float(t0), float(t1)
        pt = motion.piece_time(t0, t1)
        stepper = self._stepper
        args = stepper._args
        joints = [tuple(np.ascontiguousarray(x, dtype=float) for x in motion.evaluate(t, piece_time=pt))
                  for t in (t0, t0 + 0.5 * (t1 - t0), t1)]
        c0, cm, c1 = (np.empty(compiled.CFG_SIZE) for _ in range(3))
        compiled.configuration(*args, *joints[0], c0)
        y, h, gravity, has_gravity, total_mass = self._y.copy(), t1 - t0, stepper._gravity, stepper._has_gravity, args[-1]
        configuration, rk4_step = compiled.configuration, compiled.rk4_step
        (qm, qdm, qddm), (q1, qd1, qdd1) = joints[1], joints[2]

        def run():
            configuration(*args, qm, qdm, qddm, cm)
            configuration(*args, q1, qd1, qdd1, c1)
            return rk4_step(y, h, c0, cm, c1, total_mass, gravity, has_gravity)

        return run

    def state(self) -> TreeState:
        self._check()
        y = self._y
        return TreeState(y[0:3].copy(), y[3:7].copy(), y[7:10].copy(), y[10:13].copy(), self._q.copy(), self._qd.copy())

    def _kinematics(self, q, qd):
        y = self._y
        return kinematics(self.model, y[0:3], quat_to_rotation(y[3:7]), y[7:10], y[10:13], q, qd)

    def body_states(self) -> BodyStates:
        self._check()
        if self.kernel == "numpy":
            kin = self._kinematics(self._q, self._qd)
            return BodyStates(R=kin.R, origin=kin.a.copy(), com=kin.r, v=com_velocities(self.model, kin), w=kin.omega)
        N = self.model.n_bodies
        R, arm, rho, p, v, w = (np.empty((N, 3, 3)),) + tuple(np.empty((N, 3)) for _ in range(5))
        y = self._y
        parents, axes, joint_origin, body_com = self._stepper._args[:4]
        compiled.forward_kinematics(parents, axes, joint_origin, body_com, self._stepper._args[7], quat_to_rotation(y[3:7]),
                                    y[7:10], y[10:13], self._q, self._qd, R, arm, rho, p, w, v)
        return BodyStates(R=R, origin=arm + y[0:3], com=rho + y[0:3], v=v, w=w)

    def _joints(self, t: float, motion: JointMotion, piece_time: float):
        arrays = self._stepper.motion_arrays(motion)
        if arrays is None:
            return tuple(np.ascontiguousarray(x, dtype=float) for x in motion.evaluate(t, piece_time=piece_time))
        return arrays.evaluate(t, piece_time)

    def _mixed(self, t: float, motion: JointMotion, piece_time: float, torques: bool = True):
        """(base accelerations [v0', w0'] (world), joint torques or None) at the current base state."""
        self._check(motion)
        q, qd, qdd = self._joints(t, motion, piece_time)
        try:
            if self.kernel == "numpy":
                return mixed_dynamics(self.model, self._kinematics(q, qd), qdd, self._gravity, torques=torques)
            acc, tau = np.empty(6), np.empty(self.model.n_joints)
            parents, axes, origin, com, inertia, mass, _, prismatic, _, total_mass = self._stepper._args
            y = self._y
            compiled.mixed_dynamics(parents, axes, origin, com, inertia, mass, prismatic, total_mass,
                                    quat_to_rotation(y[3:7]), y[10:13], q, qd, qdd, self._stepper._gravity,
                                    self._stepper._has_gravity, acc, tau)
            return acc, tau
        except (FloatingPointError, ValueError, ZeroDivisionError, np.linalg.LinAlgError) as exc:
            raise EngineError(f"rw: mixed dynamics at t = {t:.6g} s failed: {exc}") from None

    def joint_torques(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        """Torques of the actuated rows of eq. (28) at the current base state and the motion at t."""
        _, tau = self._mixed(t, motion, piece_time)
        if not np.all(np.isfinite(tau)):
            raise EngineError(f"rw: non-finite joint torques at t = {t:.6g} s")
        return tau

    def base_acceleration(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        """[v0', w0'] (world) of the mixed dynamics at the current base state and the motion at t."""
        acc, _ = self._mixed(t, motion, piece_time, torques=False)
        return acc

    @classmethod
    def versions(cls) -> dict:
        out = {"numpy": np.__version__}
        try:
            import numba

            out["numba"] = numba.__version__
        except ImportError:  # pragma: no cover - numba is a dependency
            pass
        return out
