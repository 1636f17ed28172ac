"""The optimiser: SLSQP (scipy) on the stage problem's variables, with forward-difference Jacobians.

Every objective is written in epigraph form so that the non-smooth maxima become smooth constraints:

* ``max-attitude``: minimise z subject to attitude(t_s) <= z at every model sample and the final
  attitude <= ``FINAL_FRACTION`` z (the base returns close to its start attitude);
* ``final-attitude``: minimise z subject to the final attitude <= z;
* ``effort``: minimise the integrated squared torque (relative to the start's) subject to
  attitude(t_s) <= ``limit`` and final attitude <= ``FINAL_FRACTION`` limit; it starts from the
  ``max-attitude`` optimum (a feasible point when the limit can be met).

All of them subject to the joint limits and the sweep constraints of
:meth:`~harness.ops.planner.problem.StageProblem.constraint_vector`.  One evaluation of the measures
(one R-W run of the stage) gives every constraint; the Jacobian takes one more per variable, run on
``workers`` threads.

SLSQP's iterates meet active constraints only in the limit (modules grazing the deck sit a fraction of
a millimetre inside it), so the result is the best iterate that meets every constraint, or the best
iterate that misses them by at most ``NEAR_VIOLATION`` projected onto them (:func:`project`: SLSQP
on their per-sample form, aiming ``PROJECTION_MARGIN`` inside them) when that projection meets them
and scores better.  When neither exists the result is the start (the straight line by default).

The work is set by counts, never by the clock, so that the same problem and options give the same
result at any machine load and with any number of ``workers``: SLSQP stops after ``iterations``
iterations, or at the end of the first iteration at which the model runs reach ``evaluations``
(:attr:`StageOptimum.stop` says which ended it); the projection's model runs come on top
(:attr:`StageOptimum.search_evaluations` counts the search's alone).  The Jacobian's columns are independent model runs,
each computed whole by one thread and put in its place, so no sum depends on the threads' order.  An
optional :class:`~harness.ops.planner.guard.WallGuard` raises
:class:`~harness.ops.planner.guard.PlanningCutShort` when the wall time runs past it (an error, not a
shorter search).
"""
from __future__ import annotations

import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from harness.ops.planner import guard as wall_guard
from harness.ops.planner.objectives import OBJECTIVES
from harness.ops.planner.paths import KnotPath
from harness.ops.planner.problem import StageProblem

#: the final attitude of a stage is held below this fraction of the bound on its excursion
FINAL_FRACTION = 0.1
#: the effort objective keeps the max attitude below this fraction of the limit (the model's samples
#: can miss the true peak between them)
EFFORT_LIMIT_FRACTION = 0.8
#: an iterate whose constraints (scaled) are violated by at most this much is projected onto them at the end
NEAR_VIOLATION = 1.0
#: SLSQP iterations of one round of that projection, and rounds at most (a round that ends outside
#: the constraints is followed by another from its point, on the constraints selected there)
PROJECTION_ITERATIONS = 15
PROJECTION_ROUNDS = 3
#: the projection aims this far (scaled constraint units) inside the constraints, so that SLSQP's own
#: small misses still meet them
PROJECTION_MARGIN = 1e-4
#: the projection works on the per-sample constraints within this much (scaled units) of their bounds
PROJECTION_SELECT = 0.5
#: forward-difference step of the variables (rad)
FD_STEP = 1e-5
#: what ended a stage's SLSQP run (:attr:`StageOptimum.stop`)
STOPS = {"converged": "SLSQP converged", "iterations": "the iteration limit", "evaluations": "the model-run budget",
         "optimiser": "SLSQP's other exits (its message says which)"}


@dataclass
class StageOptimum:
    """What the optimiser found for one stage."""

    path: KnotPath
    x: np.ndarray
    measures: dict
    path_at_start: KnotPath  # the optimiser's start (the straight line by default)
    start_measures: dict
    objective: str
    iterations: int
    evaluations: int
    message: str
    feasible: bool  # every constraint holds at the result (on the model)
    wall_s: float  # measurements of the run; nothing else depends on them
    cpu_s: float
    history: list = field(default_factory=list)  # (evaluation, max attitude deg) of accepted iterates
    stop: str = "converged"  # what ended the SLSQP run: a key of STOPS
    evaluation_budget: int | None = None  # the model runs its search was given (None: no budget)
    search_evaluations: int = 0  # model runs up to the end of the search (``evaluations`` adds the projection's)

    @property
    def max_attitude_deg(self) -> float:
        return float(np.max(self.measures["attitude_deg"]))


def default_workers() -> int:
    """Threads of the finite-difference Jacobian: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


class _Evaluator:
    """Measures and their forward-difference Jacobian, cached at the last point; the Jacobian's columns
    are evaluated by ``workers`` threads (the model's compiled loop releases the GIL)."""

    def __init__(self, problem: StageProblem, workers: int = 1, guard=None, where: str = "the optimiser"):
        self.problem = problem
        self.guard, self.where = guard, where
        self.workers = max(1, int(workers))
        self.param = problem.param
        self._key = None
        self._vec = None
        self._jkey = None
        self._jac = None
        self.count = 0

    def _evaluate(self, x: np.ndarray) -> tuple[np.ndarray, dict]:
        m = self.problem.measures(self.param.path(x))
        return np.concatenate([m["attitude_deg"], [m["final_deg"], m["effort"]], self.problem.constraint_vector(m)]), m

    def vector(self, x: np.ndarray) -> tuple[np.ndarray, dict]:
        key = x.tobytes()
        if key != self._key:
            wall_guard.check(self.guard, self.where)
            self._vec, self._m = self._evaluate(x)
            self.count += 1
            self._key = key
        return self._vec, self._m

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        key = x.tobytes()
        if key != self._jkey:
            f0, _ = self.vector(x)
            wall_guard.check(self.guard, self.where)

            def column(i):
                xp = x.copy()
                xp[i] += FD_STEP
                return (self._evaluate(xp)[0] - f0) / FD_STEP

            if self.workers > 1:  # map keeps the columns' order, whichever thread ends first
                with ThreadPoolExecutor(self.workers) as pool:
                    cols = list(pool.map(column, range(x.size)))
            else:
                cols = [column(i) for i in range(x.size)]
            self.count += x.size
            self._jkey, self._jac = key, np.stack(cols, axis=1)
        return self._jac


class _SampleEvaluator(_Evaluator):
    """The entries ``select`` of the per-sample constraints
    (:meth:`~harness.ops.planner.problem.StageProblem.sample_constraints`) at the check instants
    ``t_check``, and their Jacobian, on ``parent``'s threads and guard."""

    def __init__(self, parent: _Evaluator, t_check: np.ndarray, select: np.ndarray):
        super().__init__(parent.problem, parent.workers, parent.guard, parent.where)
        self.t_check, self.select = t_check, select

    def _evaluate(self, x: np.ndarray) -> tuple[np.ndarray, None]:
        return self.problem.sample_constraints(self.param.path(x), self.t_check)[self.select], None


def project(ev: _Evaluator, x: np.ndarray, bounds, iterations: int = PROJECTION_ITERATIONS,
            rounds: int = PROJECTION_ROUNDS, margin: float = PROJECTION_MARGIN) -> np.ndarray:
    """The point nearest ``x`` (least squares in the variables) where the stage's joint-limit and sweep
    constraints hold.  SLSQP works on the per-sample constraints (smooth, where the maxima and minima
    of :meth:`~harness.ops.planner.problem.StageProblem.constraint_vector` have kinks that stall it a
    little outside them) within ``PROJECTION_SELECT`` of their bounds at its start, at the check
    instants of its start, ``margin`` inside them; up to ``rounds`` runs of ``iterations``
    iterations, each from the last one's point, ending at the first point that meets every
    constraint (the last point when none does).  Its model runs are counted in ``ev.count``."""
    problem = ev.problem
    v = np.asarray(x, dtype=float)
    for _ in range(max(1, int(rounds))):
        path = problem.param.path(v)
        t_check = problem.check_times(path)
        g = problem.sample_constraints(path, t_check)
        ev.count += 1
        select = np.flatnonzero(g < PROJECTION_SELECT)
        if select.size == 0:
            break
        sev = _SampleEvaluator(ev, t_check, select)
        res = minimize(lambda u: 0.5 * float(np.sum((u - x) ** 2)), v, jac=lambda u: u - x, method="SLSQP",
                       bounds=bounds, constraints=[{"type": "ineq", "fun": lambda u: sev.vector(u)[0] - margin,
                                                    "jac": sev.jacobian}],
                       options={"maxiter": int(iterations), "ftol": 1e-14})
        ev.count += sev.count
        v = np.asarray(res.x, dtype=float)
        if feasible(problem, ev.vector(v)[1]):
            break
    return v


def feasible(problem: StageProblem, m: dict, tol: float = 1e-7) -> bool:
    """Every constraint of the stage problem holds (``tol``: on the scaled constraint values)."""
    return bool(np.all(problem.constraint_vector(m) >= -tol))


def optimise_stage(problem: StageProblem, objective: str = "max-attitude", limit_deg: float = 0.32,
                   iterations: int = 150, x0: np.ndarray | None = None, workers: int = 1,
                   evaluations: int | None = None, guard=None, where: str = "the optimiser") -> StageOptimum:
    """Optimise one stage's joint paths (``x0``: start variables, default the straight line;
    ``workers``: threads of the Jacobian, without effect on the result; ``iterations``: SLSQP
    iterations at most; ``evaluations``: model runs after which SLSQP stops at the end of its current
    iteration, keeping the best point visited (the final projection adds its own);
    ``guard``: a :class:`~harness.ops.planner.guard.WallGuard`, checked before every model run
    outside the Jacobian's threads and named ``where`` in its error)."""
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    ev = _Evaluator(problem, workers, guard, where)
    x0 = np.zeros(problem.param.size) if x0 is None else np.asarray(x0, dtype=float)
    _f0, m0 = ev.vector(x0)
    S = m0["attitude_deg"].size
    history = []
    if objective == "effort":
        first = optimise_stage(problem, "max-attitude", limit_deg, max(iterations // 2, 1), x0, workers,
                               None if evaluations is None else evaluations // 2, guard, where)
        x0, history = first.x, list(first.history)
        ev.count += first.evaluations
    effort0 = max(float(m0["effort"]), 1e-12)

    def split(v):
        return v[:-1], v[-1]

    if objective == "effort":
        bound = EFFORT_LIMIT_FRACTION * limit_deg

        def fun(v):
            f, _ = ev.vector(v)
            return f[S + 1] / effort0

        def grad(v):
            return ev.jacobian(v)[S + 1] / effort0

        def cons(v):
            f, _ = ev.vector(v)
            return np.concatenate([bound - f[:S], [FINAL_FRACTION * bound - f[S]], f[S + 2:]])

        def cons_jac(v):
            J = ev.jacobian(v)
            return np.vstack([-J[:S], -J[S:S + 1], J[S + 2:]])

        v0 = x0
    else:
        def fun(v):
            return v[-1]

        def grad(v):
            g = np.zeros_like(v)
            g[-1] = 1.0
            return g

        def cons(v):
            x, z = split(v)
            f, _ = ev.vector(x)
            if objective == "max-attitude":
                head = np.concatenate([z - f[:S], [FINAL_FRACTION * z - f[S]]])
            else:
                head = np.array([z - f[S]])
            return np.concatenate([head, f[S + 2:]])

        def cons_jac(v):
            x, _ = split(v)
            J = ev.jacobian(x)
            n = x.size
            if objective == "max-attitude":
                head = np.zeros((S + 1, n + 1))
                head[:S, :n], head[:S, n] = -J[:S], 1.0
                head[S, :n], head[S, n] = -J[S], FINAL_FRACTION
            else:
                head = np.zeros((1, n + 1))
                head[0, :n], head[0, n] = -J[S], 1.0
            tail = np.hstack([J[S + 2:], np.zeros((J.shape[0] - S - 2, 1))])
            return np.vstack([head, tail])

        f_start, _ = ev.vector(x0)
        z0 = (max(f_start[:S].max(), f_start[S] / FINAL_FRACTION) if objective == "max-attitude" else f_start[S]) * 1.01
        v0 = np.concatenate([x0, [z0 + 1e-6]])

    best = {"v": v0.copy(), "score": math.inf}
    near = {"v": None, "score": math.inf}

    def score_of(f) -> float:
        if objective == "max-attitude":
            return max(float(f[:S].max()), float(f[S]) / FINAL_FRACTION)
        if objective == "final-attitude":
            return float(f[S])
        return float(f[S + 1]) if np.all(f[:S] <= EFFORT_LIMIT_FRACTION * limit_deg + 1e-9) else math.inf

    def track(v):
        x = v if objective == "effort" else v[:-1]
        f, m = ev.vector(x)
        score = score_of(f)
        g = problem.constraint_vector(m)
        if feasible(problem, m):
            if score < best["score"]:
                best["v"], best["score"] = v.copy(), score
        elif g.min() >= -NEAR_VIOLATION and score < near["score"]:
            near["v"], near["score"] = v.copy(), score
        history.append((ev.count, float(f[:S].max())))

    halted = []

    def callback(v):
        track(v)
        if evaluations is not None and ev.count >= evaluations:
            halted.append(ev.count)
            raise StopIteration  # SLSQP ends at this iteration

    track(v0)
    bounds = problem.param.bounds(problem.limits.rate) + ([] if objective == "effort" else [(0.0, None)])
    v0 = np.clip(v0, [b[0] for b in bounds], [np.inf if b[1] is None else b[1] for b in bounds])
    res = minimize(fun, v0, jac=grad, method="SLSQP", bounds=bounds,
                   constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                   options={"maxiter": int(iterations), "ftol": 1e-10}, callback=callback)
    search_count = ev.count
    if halted:
        stop, message = "evaluations", f"model-run budget reached: {halted[0]} model runs of {evaluations}"
    elif res.status == 9:
        stop, message = "iterations", f"iteration limit reached: {int(res.nit)} iterations"
    elif res.status == 0:
        stop, message = "converged", str(res.message)
    else:
        stop, message = "optimiser", str(res.message)
    track(res.x)
    if near["v"] is not None and near["score"] < best["score"]:
        # the best iterate that misses the constraints by a little, projected onto them
        xn = near["v"] if objective == "effort" else near["v"][:-1]
        xp = project(ev, xn, problem.param.bounds(problem.limits.rate))
        fp, mp = ev.vector(xp)
        if feasible(problem, mp) and score_of(fp) < best["score"]:
            best["v"] = xp if objective == "effort" else np.concatenate([xp, [score_of(fp)]])
            best["score"] = score_of(fp)
    if math.isfinite(best["score"]):
        v = best["v"]
        x = v if objective == "effort" else v[:-1]
    else:  # nothing feasible was visited: keep the start (the source's path when x0 is the straight line)
        x = x0
    _, m = ev.vector(x)
    return StageOptimum(problem.param.path(x), x, m, problem.param.path(x0), m0, objective, int(res.nit), ev.count,
                        message, feasible(problem, m), time.perf_counter() - wall0, time.process_time() - cpu0, history,
                        stop, evaluations, search_count)
