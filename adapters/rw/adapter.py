"""The native Roberson-Wittenburg engine: the paper's formulation (Section 3) integrated with RK4.

* ``load`` builds the constant R-W data (S, T, C, d = -C T, axes, inertias) of the tree;
* ``step`` advances the free base with classical RK4 (:mod:`adapters.rw.integrator`), the joints
  following the prescribed profile at each stage time (piece chosen by the step midpoint); option
  ``kernel``: the form of the per-time configurations, "compiled" (default, the Numba kernel of
  :mod:`adapters.rw.kernel`) or "numpy" (the vectorised matrix form of :mod:`adapters.rw.dynamics`;
  same equations, same results to round-off; the RK4 stages are the kernel's in both);
* ``joint_torques`` solves the actuated rows of eq. (28) at the current state (mixed dynamics);
* ``body_states`` comes from the formulation's own kinematics (eq. 1, 4, 14, 16), not the harness's.
"""
from __future__ import annotations

import numpy as np

from adapters.base import Engine, EngineError
from adapters.rw.dynamics import com_velocities, kinematics, mixed_dynamics
from adapters.rw.integrator import Stepper, quat_to_rotation
from adapters.rw.matrices import RWModel, build_model
from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState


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
        self._check(motion)
        if not t1 > t0:
            raise EngineError(f"rw: step end {t1} is not after its start {t0}")
        try:
            y, (q, qd, _) = self._stepper.step(self._y, float(t0), float(t1), motion)
        except (FloatingPointError, ValueError, ZeroDivisionError, np.linalg.LinAlgError) as exc:
            raise EngineError(f"rw: step {t0:.6g}->{t1:.6g} s failed: {exc}") from None
        if not np.all(np.isfinite(y)):
            raise EngineError(f"rw: non-finite base state after the step to t = {t1:.6g} s")
        self._y = y
        self._q = np.asarray(q, dtype=float)
        self._qd = np.asarray(qd, dtype=float)
        self.t = float(t1)

    def state(self) -> TreeState:
        self._check()
        y = self._y
        return TreeState(y[0:3].copy(), y[3:7].copy(), y[7:10].copy(), y[10:13].copy(), self._q.copy(), self._qd.copy())

    def _kinematics(self, q, qd):
        y = self._y
        return kinematics(self.model, y[0:3], quat_to_rotation(y[3:7]), y[7:10], y[10:13], q, qd)

    def body_states(self) -> BodyStates:
        self._check()
        kin = self._kinematics(self._q, self._qd)
        return BodyStates(R=kin.R, origin=kin.a.copy(), com=kin.r, v=com_velocities(self.model, kin), w=kin.omega)

    def joint_torques(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        """Torques of the actuated rows of eq. (28) at the current base state and the motion at t."""
        self._check(motion)
        q, qd, qdd = motion.evaluate(t, piece_time=piece_time)
        try:
            _, tau = mixed_dynamics(self.model, self._kinematics(q, qd), qdd, self._gravity)
        except (FloatingPointError, ValueError, ZeroDivisionError, np.linalg.LinAlgError) as exc:
            raise EngineError(f"rw: joint torques at t = {t:.6g} s failed: {exc}") from None
        if not np.all(np.isfinite(tau)):
            raise EngineError(f"rw: non-finite joint torques at t = {t:.6g} s")
        return tau

    def base_acceleration(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        """[v0', w0'] (world) of the mixed dynamics at the current base state and the motion at t."""
        self._check(motion)
        q, qd, qdd = motion.evaluate(t, piece_time=piece_time)
        acc, _ = mixed_dynamics(self.model, self._kinematics(q, qd), qdd, self._gravity, torques=False)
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
