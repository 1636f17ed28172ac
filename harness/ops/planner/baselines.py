"""The sequential baseline: one joint at a time, in the order that turns the base least.

The stage is cut into equal time slots, one per moving joint; in its slot a joint moves rest to rest
along one quintic (zero rate and acceleration at both slot ends) and holds still outside it.  Every
order of the moving joints is tried on the optimiser's model (at most ``MAX_ORDERS`` of them); the
best order is the one with the smallest max base attitude among those whose sweep satisfies the
planner's constraints (deck clearance and closest approach), or among all orders when none does.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from harness.ops.planner import guard as wall_guard
from harness.ops.planner.paths import KnotPath

#: orders tried at most (5 moving joints: 120 orders)
MAX_ORDERS = 720


@dataclass
class SequentialSchedule:
    order: tuple[str, ...]
    path: KnotPath
    measures: dict
    sweep_ok: bool  # deck clearance and closest approach hold
    orders_tried: int

    @property
    def max_attitude_deg(self) -> float:
        return float(np.max(self.measures["attitude_deg"]))


def sequential_path(order, displacement: dict, duration: float) -> KnotPath:
    """Joints of ``order`` moving one after the other in equal slots (rest-to-rest quintics)."""
    n = len(order)
    knots = np.linspace(0.0, duration, n + 1)
    P = np.zeros((n, n + 1))
    for i, j in enumerate(order):
        P[i, i + 1:] = displacement[j]
    return KnotPath(tuple(order), knots, P, np.zeros_like(P), np.zeros_like(P))


def sweep_ok(problem, m: dict) -> bool:
    return bool(np.all(m["deck_cells"][1:-1] >= -1e-9) and np.all(m["closest_cells"][1:-1] >= problem.clearance_cells))


def best_sequential(problem, guard=None, where: str = "the sequential baseline") -> SequentialSchedule:
    """The best sequential schedule of a stage problem's moving joints (``guard``: a
    :class:`~harness.ops.planner.guard.WallGuard` checked before each order)."""
    moving = problem.stage.moving
    joints = [j for j in problem.stage.tree.joint_names if j in moving]
    best, best_any, tried = None, None, 0
    for order in itertools.islice(itertools.permutations(joints), MAX_ORDERS):
        wall_guard.check(guard, where)
        path = sequential_path(order, moving, problem.stage.duration)
        m = problem.measures(path)
        tried += 1
        att = float(np.max(m["attitude_deg"]))
        ok = sweep_ok(problem, m)
        if best_any is None or att < best_any[0]:
            best_any = (att, order, path, m, ok)
        if ok and (best is None or att < best[0]):
            best = (att, order, path, m, ok)
    att, order, path, m, ok = best or best_any
    return SequentialSchedule(tuple(order), path, m, ok, tried)


def slot_description(schedule: SequentialSchedule) -> str:
    n = len(schedule.order)
    T = schedule.path.duration
    return ", ".join(f"{j} {i * T / n:.3g}-{(i + 1) * T / n:.3g} s ({math.degrees(schedule.path.positions[i, -1]):+.0f} deg)"
                     for i, j in enumerate(schedule.order))
