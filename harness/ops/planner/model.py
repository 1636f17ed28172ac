"""The optimiser's model of one stage: the R-W engine's compiled kernel on a coarse step.

:class:`StageModel` integrates the free base of a stage's tree (from rest, base frame = world frame at
the stage start) under the joint paths of a :class:`~harness.ops.planner.paths.KnotPath`, with the
R-W kernel's RK4 (:func:`adapters.rw.kernel.advance`, the motion handed over as arrays), and records
at ``samples`` instants the base attitude (angle of the base rotation from the stage start, rad), the
joint rates and the joint torques of the mixed dynamics (:func:`adapters.rw.kernel.mixed_dynamics`).

With no external force and the system at rest at the stage start the momenta stay zero, so the base
attitude along a path depends only on the path in joint space, not on its timing (the base angular
velocity is linear in the joint rates); the time step only sets the integration error, which the
engine runs of the planned scenario (``msr-harness plan``'s ``runs/planned``) measure.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adapters.rw.matrices import build_model
from harness.model.motion import JointMotion
from harness.ops.planner import trace_kernel
from harness.ops.planner.paths import KnotPath


@dataclass
class StageTrace:
    """What the model records along a stage (``S`` samples after the start, ``n`` tree joints)."""

    t: np.ndarray  # (S,) s from the stage start
    attitude: np.ndarray  # (S,) rad: angle of the base rotation from the stage start
    rotvec: np.ndarray  # (3,) rad: rotation vector of the base at the stage end (world frame)
    rate: np.ndarray  # (S, n) rad/s joint rates
    accel: np.ndarray  # (S, n) rad/s^2 joint accelerations
    torque: np.ndarray  # (S, n) N m joint torques (mixed dynamics)

    @property
    def max_attitude(self) -> float:
        return float(self.attitude.max()) if self.attitude.size else 0.0

    @property
    def final_attitude(self) -> float:
        return float(self.attitude[-1]) if self.attitude.size else 0.0

    @property
    def power(self) -> np.ndarray:
        """(S, n) W: |torque x rate|."""
        return np.abs(self.torque * self.rate)


def _rotvec(qt: np.ndarray) -> np.ndarray:
    w, v = qt[0], qt[1:]
    s = np.linalg.norm(v)
    if s == 0.0:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(s, abs(w))
    return (angle / s) * v * (1.0 if w >= 0 else -1.0)


class StageModel:
    """One stage's tree (``stage.tree``, joints starting at ``stage.motion.q0``) on the R-W kernel.

    ``steps``: RK4 steps over the stage (between two knots at least one); ``samples``: instants at which
    attitude, rates and torques are recorded (evenly spaced; the stage end is one of them)."""

    def __init__(self, stage, steps: int = 200, samples: int = 50):
        self.stage = stage
        self.tree = stage.tree
        self.joint_names = tuple(self.tree.joint_names)
        self.index = {j: i for i, j in enumerate(self.joint_names)}
        self.q0 = np.asarray(stage.motion.q0, dtype=float)
        self.duration = float(stage.duration)
        model = build_model(self.tree)
        self._args = (
            np.ascontiguousarray(model.parent, dtype=np.int64), np.ascontiguousarray(model.axes),
            np.ascontiguousarray(model.joint_origin), np.ascontiguousarray(model.com),
            np.ascontiguousarray(model.inertia), np.ascontiguousarray(model.mass),
            np.ascontiguousarray(model.mass_moments), np.ascontiguousarray(model.prismatic, dtype=np.bool_),
            np.ascontiguousarray(model.subtree_mass), float(model.total_mass))
        self._gravity = np.zeros(3)
        self.steps = int(steps)
        self.samples = int(samples)
        self.evaluations = 0
        self._grids: dict = {}

    def motion(self, path: KnotPath) -> JointMotion:
        """The path as the stage's :class:`JointMotion` (tree joint order, absolute times)."""
        return JointMotion(self.joint_names, self.q0, path.profiles(self.stage.start), self.stage.start, self.stage.end)

    def _arrays(self, path: KnotPath):
        n = len(self.joint_names)
        c = path.coefficients()  # (J, m, 6)
        m = path.knots.size - 1
        C = np.zeros((m + 2, 6, 3, n))
        jj = np.array([self.index[j] for j in path.joints], dtype=int)
        C[1:m + 1, :, 0, jj] = c.transpose(1, 2, 0)
        d1 = np.zeros_like(c)
        d1[..., :5] = c[..., 1:] * np.arange(1, 6)
        d2 = np.zeros_like(c)
        d2[..., :4] = c[..., 2:] * np.array([2.0, 6.0, 12.0, 20.0])
        C[1:m + 1, :, 1, jj] = d1.transpose(1, 2, 0)
        C[1:m + 1, :, 2, jj] = d2.transpose(1, 2, 0)
        C[m + 1, 0, 0, jj] = path.positions[:, -1]
        knots = np.ascontiguousarray(path.knots, dtype=float)  # times from the stage start (the model runs from t = 0)
        return (np.ascontiguousarray(self.q0), np.zeros((0, 3)), np.zeros((0, n)), knots,
                np.array([0, knots.size], dtype=np.int64), np.array([6], dtype=np.int64), C.ravel(),
                np.array([0, C.size], dtype=np.int64)), knots

    def grid(self, path: KnotPath) -> tuple[np.ndarray, np.ndarray]:
        """Step ends (s from the stage start; every knot and sample instant among them) and the index of
        each sample's step end."""
        key = path.knots.tobytes()
        if key not in self._grids:
            self._grids[key] = self._grid(path.knots)
        return self._grids[key]

    def _grid(self, knots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T = self.duration
        t_samples = np.linspace(0.0, T, self.samples + 1)[1:]
        ends = np.unique(np.concatenate([np.linspace(0.0, T, self.steps + 1)[1:], knots[1:], t_samples]))
        ends = ends[np.concatenate([[True], np.diff(ends) > 1e-9])]
        where = np.abs(ends[None, :] - t_samples[:, None]).argmin(axis=1).astype(np.int64)
        return ends, where

    def trace(self, path: KnotPath, torques: bool = True) -> StageTrace:
        """Integrate the stage under ``path`` and record the :class:`StageTrace`."""
        self.evaluations += 1
        margs, knots = self._arrays(path)
        ends, where = self.grid(path)
        y = np.zeros(13)
        y[3] = 1.0
        S, n = len(where), len(self.joint_names)
        att = np.full(S, np.pi)
        rate, accel, tau = np.zeros((S, n)), np.zeros((S, n)), np.zeros((S, n))
        trace_kernel.trace(y, ends, where, *margs, knots, *self._args, self._gravity,
                           bool(torques), att, rate, accel, tau)
        t = ends[where]
        return StageTrace(t, att, _rotvec(y[3:7]), rate, accel, tau)
