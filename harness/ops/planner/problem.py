"""One stage's planning problem: the free variables of its joint paths and what a path costs.

Parametrisation (:class:`Parametrisation`): every planned joint follows quintic segments through
``knots`` interior knots evenly spaced over the stage, shared by the joints; at the stage start and
end each joint is at rest (zero rate and acceleration) at its start and end angle.  At an interior
knot a joint has two free variables: its position, as an offset (rad) from the straight line between
its end angles, and its rate, as an offset from that line's rate times the stage duration (rad); the
acceleration there is zero.  x = 0 is the straight joint-space line (every joint moving at once,
smoothly).  Planned joints are the stage's moving joints and, unless ``moving_only``, every other free
joint of the stage's tree, which then leaves and returns to its angle (reaction null space motion:
Yoshida's idea of using redundant joints so that the base does not turn).

Measures (:meth:`StageProblem.measures`) of a path, from the R-W kernel (:class:`StageModel`) and the
module geometry (:class:`ModuleGeometry`) at ``GEOMETRY_SAMPLES`` even instants and at the instants the
lattice check of the written scenario samples (:meth:`StageProblem.check_times`): base attitude at the samples (deg), the final attitude
(deg), per joint the peak rate, acceleration, torque and power over their limits (ratios), the deck
clearance and the closest module approach over the sweep, and the effort (integrated squared
torque, N^2 m^2 s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harness.mission.feasibility import sweep_fractions
from harness.ops.planner.geometry import ModuleGeometry
from harness.ops.planner.limits import JointLimits
from harness.ops.planner.model import StageModel
from harness.ops.planner.paths import KnotPath

#: RK4 steps of the model per stage, and the instants at which it records attitude, torque and power: dense
#: enough that the peaks of the quintic paths between the instants stay within the model margin (with 40
#: instants the optimiser finds paths whose torque peaks between them)
MODEL_STEPS = 400
MODEL_SAMPLES = 200
#: geometry samples per stage (the joint path is cheap to sample; the lattice check samples fewer)
GEOMETRY_SAMPLES = 120
#: the model samples peaks at a finite number of instants: its limits are this fraction of the true ones
MODEL_MARGIN = 0.92
#: scale of the sweep constraints (cells) in the optimiser: SLSQP's small violations shrink with it
SWEEP_SCALE = 100.0
#: the sweep constraints are the smallest clearance of each module (distance of each module pair) within
#: this many equal windows of the stage
SWEEP_WINDOWS = 12
#: the closest-approach bound lies this far (edges) below the source motion's own closest approach
CLEARANCE_SLACK_CELLS = 1e-4


@dataclass(frozen=True)
class Parametrisation:
    joints: tuple[str, ...]
    displacement: np.ndarray  # (J,) rad over the stage
    duration: float  # s
    knots: int  # interior knots

    @property
    def size(self) -> int:
        return len(self.joints) * self.knots * 2

    @property
    def times(self) -> np.ndarray:
        return np.linspace(0.0, self.duration, self.knots + 2)

    def path(self, x: np.ndarray) -> KnotPath:
        J, K, T = len(self.joints), self.knots, self.duration
        x = np.asarray(x, dtype=float).reshape(J, K, 2)
        t = self.times
        D = self.displacement[:, None]
        P = np.zeros((J, K + 2))
        V = np.zeros_like(P)
        P[:, -1] = self.displacement
        P[:, 1:-1] = D * t[None, 1:-1] / T + x[:, :, 0]
        V[:, 1:-1] = D / T + x[:, :, 1] / T
        return KnotPath(self.joints, t, P, V, np.zeros_like(P))

    def bounds(self, rate_limit: float) -> list[tuple[float, float]]:
        """Bounds of the variables: positions within a turn of the straight line, rates within the rate
        limit of it (keeps the optimiser's steps where the model is meaningful)."""
        T = self.duration
        return [(-2.0 * math.pi, 2.0 * math.pi), (-rate_limit * T, rate_limit * T)] * (len(self.joints) * self.knots)

    def encode(self, path: KnotPath) -> np.ndarray:
        """The variables of a path on this parametrisation's knots (with zero interior accelerations)."""
        _J, T = len(self.joints), self.duration
        t = self.times
        idx = [path.joints.index(j) for j in self.joints]
        P, V = path.positions[idx], path.velocities[idx]
        D = self.displacement[:, None]
        x = np.stack([P[:, 1:-1] - D * t[None, 1:-1] / T, (V[:, 1:-1] - D / T) * T], axis=-1)
        return x.reshape(-1)


class StageProblem:
    """Stage ``stage`` of a compiled lattice plan, planned with ``knots`` interior knots."""

    def __init__(self, plan, stage, limits: JointLimits, knots: int = 8, moving_only: bool = False,
                 clearance_cells: float | None = None, steps: int = MODEL_STEPS, samples: int = MODEL_SAMPLES):
        self.plan, self.stage, self.limits = plan, stage, limits
        self.model = StageModel(stage, steps, samples)
        scenario = plan.source
        self.geometry = ModuleGeometry(stage.tree, scenario.platform.size, scenario.edge)
        moving = stage.moving
        names = list(stage.tree.joint_names)
        joints = [j for j in names if j in moving] + ([] if moving_only else [j for j in names if j not in moving])
        self.param = Parametrisation(tuple(joints), np.array([moving.get(j, 0.0) for j in joints]), stage.duration,
                                     int(knots))
        self.index = np.array([names.index(j) for j in joints])
        self.geo_t = np.linspace(0.0, stage.duration, GEOMETRY_SAMPLES + 1)
        self.sweep_constraints = True  # False: joint limits only (a first pass of the optimiser)
        if clearance_cells is None:
            clearance_cells = min(1.0, self.baseline_closest())
        self.clearance_cells = float(clearance_cells) - CLEARANCE_SLACK_CELLS

    def baseline_closest(self) -> float:
        """Closest module approach (edges) along the stage's motion as the scenario writes it, and along
        the straight joint-space line between its end angles (x = 0), whichever is closer."""
        st = self.stage
        q = np.array([st.motion.evaluate(t)[0] for t in st.start + self.geo_t])
        Q, _, _ = self.joint_coordinates(self.param.path(np.zeros(self.param.size)), self.geo_t)
        return float(min(self.geometry.closest_approach(self.geometry.centres(q)).min(),
                         self.geometry.closest_approach(self.geometry.centres(Q)).min()))

    def check_times(self, path: KnotPath) -> np.ndarray:
        """The instants (s from the stage start) at which the lattice check of the written scenario
        samples this path's sweep (:func:`harness.mission.feasibility.sweep_fractions` of its largest
        knot excursion)."""
        excursion_deg = math.degrees(float(np.max(np.abs(path.positions)))) if path.positions.size else 0.0
        return sweep_fractions(excursion_deg) * self.stage.duration

    def joint_coordinates(self, path: KnotPath, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tree coordinates, rates and accelerations (S, n) of a path at times t (s from the stage start)."""
        q, qd, qdd = path.sample(t)
        n = self.stage.tree.n_joints
        Q = np.tile(np.asarray(self.stage.motion.q0, dtype=float), (len(t), 1))
        Qd, Qdd = np.zeros((len(t), n)), np.zeros((len(t), n))
        idx = [self.stage.tree.joint_names.index(j) for j in path.joints]
        Q[:, idx] += q.T
        Qd[:, idx], Qdd[:, idx] = qd.T, qdd.T
        return Q, Qd, Qdd

    def measures(self, path: KnotPath) -> dict:
        """Everything the objectives and constraints look at (see the module docstring)."""
        tr = self.model.trace(path)
        if not (np.all(np.isfinite(tr.torque)) and np.all(np.abs(tr.torque) < 1e6)):
            tr.torque = np.clip(np.nan_to_num(tr.torque, nan=1e6, posinf=1e6, neginf=-1e6), -1e6, 1e6)
        lim = self.limits
        Q, Qd, Qdd = self.joint_coordinates(path, self.geo_t)
        t_check = self.check_times(path)
        Qc = self.joint_coordinates(path, t_check)[0]
        centres = self.geometry.centres(np.vstack([Q, Qc]))
        order = np.argsort(np.concatenate([self.geo_t, t_check]), kind="stable")
        centres = centres[order]
        idx = self.index
        dt = self.stage.duration / len(tr.t)
        return {
            "attitude_deg": np.degrees(tr.attitude),
            "final_deg": math.degrees(tr.final_attitude),
            "rotvec_deg": np.degrees(tr.rotvec),
            "rate": np.abs(Qd[:, idx]).max(axis=0) / lim.rate,
            "accel": np.abs(Qdd[:, idx]).max(axis=0) / lim.accel,
            "torque": np.abs(tr.torque[:, idx]).max(axis=0) / lim.torque,
            "power": tr.power[:, idx].max(axis=0) / lim.power,
            "deck_cells": self.geometry.deck_clearance(centres) / self.geometry.edge,
            "closest_cells": self.geometry.closest_approach(centres),
            "module_deck_cells": self._windows(self.geometry.module_clearances(centres) / self.geometry.edge),
            "pair_cells": self._windows(self.geometry.pair_distances(centres)),
            "effort": float(np.sum(tr.torque[:, idx] ** 2) * dt),
        }

    def sample_constraints(self, path: KnotPath, t_check: np.ndarray) -> np.ndarray:
        """Inequalities g >= 0 of :meth:`constraint_vector` at every sample instead of their maxima and
        minima: each joint's rate and acceleration at the geometry samples, torque and power at the model
        samples (over the model margin of the limits), every moving module's deck clearance and every
        module pair's distance at the interior geometry samples and the check instants ``t_check``
        (fixed, unlike :meth:`measures`, whose check instants follow the path's excursion).  Smooth in
        the variables where the maxima and minima have kinks: the projection onto the constraints
        (:func:`harness.ops.planner.optimise.project`) works on these."""
        tr = self.model.trace(path)
        tau = np.clip(np.nan_to_num(tr.torque, nan=1e6, posinf=1e6, neginf=-1e6), -1e6, 1e6)
        lim, idx = self.limits, self.index
        Q, Qd, Qdd = self.joint_coordinates(path, self.geo_t)
        Qc = self.joint_coordinates(path, t_check)[0]
        centres = self.geometry.centres(np.vstack([Q, Qc]))
        centres = centres[np.argsort(np.concatenate([self.geo_t, t_check]), kind="stable")][1:-1]
        joint = [MODEL_MARGIN - np.abs(Qd[:, idx]) / lim.rate, MODEL_MARGIN - np.abs(Qdd[:, idx]) / lim.accel,
                 MODEL_MARGIN - np.abs(tau[:, idx]) / lim.torque,
                 MODEL_MARGIN - np.abs(tau[:, idx] * tr.rate[:, idx]) / lim.power]
        sweep = [SWEEP_SCALE * self.geometry.module_clearances(centres) / self.geometry.edge,
                 SWEEP_SCALE * (self.geometry.pair_distances(centres) - self.clearance_cells)]
        if not self.sweep_constraints:
            sweep = []
        return np.concatenate([a.ravel() for a in joint + sweep])

    def _windows(self, values: np.ndarray) -> np.ndarray:
        """(W, K) smallest of (S, K) per-sample values (the interior geometry samples) in each window."""
        inner = values[1:-1]
        if inner.shape[1] == 0:
            return np.zeros((SWEEP_WINDOWS, 0))
        return np.stack([w.min(axis=0) for w in np.array_split(inner, SWEEP_WINDOWS)])

    def constraint_vector(self, m: dict) -> np.ndarray:
        """Inequalities g >= 0 of the limits and the sweep: joint limits (with the model margin); every
        moving module's deck clearance and every module pair's distance (above the closest-approach
        bound), their smallest in each of ``SWEEP_WINDOWS`` windows of the stage."""
        lim = MODEL_MARGIN
        joint = [lim - m["rate"], lim - m["accel"], lim - m["torque"], lim - m["power"]]
        if not self.sweep_constraints:
            return np.concatenate(joint)
        return np.concatenate(joint + [SWEEP_SCALE * m["module_deck_cells"].ravel(),
                                       SWEEP_SCALE * (m["pair_cells"].ravel() - self.clearance_cells)])
