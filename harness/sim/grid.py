"""The time grid of a stage: the step end points and the output samples with their sides.

Made once per (stage, dt, output interval, stepping) and shared by every engine of a run and by the
bench.  Times come from indices (``t0 + i * dt``), never from accumulated sums.

* Step ends: every ``dt`` (fixed-step engines), every output interval, every profile breakpoint inside
  the stage and the stage end; points closer than 1e-9 s are merged, and points within 1e-9 s of a
  breakpoint or of the stage end are that exact instant, so no step straddles a breakpoint.
* Samples: every output interval, and at each breakpoint both limits (sides ``left`` and ``right``:
  peak torques at the end of an acceleration phase are not missed); the stage start is sampled on
  its ``right`` side and the stage end on its ``left`` side; ordinary samples have side ``""``.
* Each output row carries the *piece time* that selects the motion's polynomial piece for its
  torques (:meth:`harness.model.motion.JointMotion.side_time`): the only place a side becomes a piece.
* ``t`` of a row is its instant rounded to 1e-12 s, so the grid's decimal times print as such
  (29.99, not 29.990000000000002); engines step between the exact step ends.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

MERGE_TOL = 1e-9  # s
TIME_DECIMALS = 12


@dataclass(frozen=True, eq=False)
class StageGrid:
    start: float
    end: float
    step_ends: np.ndarray  # (n_steps,) exact step end points in (start, end]
    sample_t: np.ndarray  # (n_samples,) sample instants (exact grid values)
    sample_steps: np.ndarray  # (n_samples,) steps completed when the sample is taken (0 = at start)
    row_sample: np.ndarray  # (n_rows,) the sample each output row belongs to
    row_side: tuple  # (n_rows,) "", "left" or "right"
    row_piece_time: np.ndarray  # (n_rows,) piece time of each row's torques
    row_t: np.ndarray  # (n_rows,) instants rounded to 1e-12 s (the ``t`` column)

    @property
    def n_steps(self) -> int:
        return len(self.step_ends)

    @property
    def n_samples(self) -> int:
        return len(self.sample_t)

    @property
    def n_rows(self) -> int:
        return len(self.row_sample)


def step_ends(t0: float, t1: float, dt: float, out_dt: float, breakpoints, adaptive: bool) -> np.ndarray:
    """Sorted step end points in (t0, t1] (see the module docstring); in array arithmetic (the same
    ``t0 + i * dt`` values as a Python loop).  Merging keeps the first point of every run of points
    closer than MERGE_TOL to each other (runs are clusters of coinciding grid points: dt is at least
    1e-7 s, far above MERGE_TOL)."""
    n_out = int(round((t1 - t0) / out_dt))
    parts = [t0 + np.arange(1, n_out + 1) * out_dt]
    if not adaptive:
        n = int(math.floor((t1 - t0) / dt + 1e-9))
        parts.append(t0 + np.arange(1, n + 1) * dt)
    inner = sorted(b for b in breakpoints if t0 < b < t1)
    parts += [np.array(inner, dtype=float), np.array([t1])]
    pts = np.concatenate(parts)
    pts = np.sort(pts[(pts > t0) & (pts <= t1 + 1e-12)])
    out = pts[np.concatenate([[True], np.diff(pts) > MERGE_TOL])] if pts.size else pts
    exact = np.array(sorted(set(inner + [t1])))
    i = np.clip(np.searchsorted(exact, out), 1, len(exact) - 1) if len(exact) > 1 else np.zeros(len(out), int)
    for cand in (i - 1, i):
        cand = np.clip(cand, 0, len(exact) - 1)
        near = np.abs(exact[cand] - out) <= MERGE_TOL
        out = np.where(near, exact[cand], out)
    return out


def samples(t0: float, t1: float, out_dt: float, breakpoints) -> dict:
    """Sample instant -> sides ('' ordinary, 'left'/'right' at breakpoints and the stage bounds)."""
    n_out = int(round((t1 - t0) / out_dt))
    merged = {t0 + j * out_dt: [""] for j in range(0, n_out + 1)}
    for b in breakpoints:
        if t0 < b < t1:
            key = next((t for t in merged if abs(t - b) <= MERGE_TOL), None)
            if key is not None:
                del merged[key]
            merged[b] = ["left", "right"]
    for bound, side in ((t0, "right"), (t1, "left")):
        key = next(t for t in merged if abs(t - bound) <= MERGE_TOL)
        del merged[key]
        merged[bound] = [side]
    return dict(sorted(merged.items()))


def _step_indices(ends: np.ndarray, times: list, start: float) -> list:
    """For each sample instant: 1 + the index of the step end equal to it to 9 decimals (the last
    such), 0 for the stage start, None for neither."""
    start_key = round(start, 9)
    t = np.array(times, dtype=float)
    lo, hi = np.searchsorted(ends, t - 2e-9).tolist(), np.searchsorted(ends, t + 2e-9).tolist()
    out = []
    for ti, a, b in zip(times, lo, hi):
        key = round(ti, 9)
        k = 0 if key == start_key else None
        if k is None:
            for i in range(a, b):
                if round(float(ends[i]), 9) == key:
                    k = i + 1
        out.append(k)
    return out


def build_grid(start: float, end: float, dt: float, out_dt: float, motion, adaptive: bool) -> StageGrid:
    ends = step_ends(start, end, dt, out_dt, motion.breakpoints, adaptive)
    marks = samples(start, end, out_dt, motion.breakpoints)
    sample_t, sample_steps, row_sample, row_side, row_piece = [], [], [], [], []
    for (t, sides), k in zip(marks.items(), _step_indices(ends, list(marks), start)):
        if k is None:
            continue
        s = len(sample_t)
        sample_t.append(float(ends[k - 1]) if k else start)
        sample_steps.append(k)
        for side in sides:
            row_sample.append(s)
            row_side.append(side)
            row_piece.append(motion.side_time(sample_t[-1], side or "left"))
    sample_t = np.array(sample_t)
    row_sample = np.array(row_sample, dtype=int)
    return StageGrid(start, end, ends, sample_t, np.array(sample_steps, dtype=int), row_sample, tuple(row_side),
                     np.array(row_piece), np.round(sample_t[row_sample], TIME_DECIMALS))


def _key(dt: float, out_dt: float, adaptive: bool) -> tuple:
    return float(dt), float(out_dt), bool(adaptive)


@lru_cache(maxsize=256)
def stage_grid(stage, dt: float, out_dt: float, adaptive: bool) -> StageGrid:
    """The grid of a :class:`harness.mission.plan.StagePlan` (cached: one per stage and settings; one
    made by :func:`prepare_grids` is taken from the stage)."""
    made = getattr(stage, "grids", {}).get(_key(dt, out_dt, adaptive))
    if made is not None:
        return made
    return build_grid(stage.start, stage.end, float(dt), float(out_dt), stage.motion, bool(adaptive))


def prepare_grids(plan, steps, output_rate_hz: float | None = None) -> None:
    """Make the grids of every stage for each engine time step in ``steps`` (fixed-step and adaptive
    stepping) once, kept with the plan's stages (a pickled plan carries them to isolated engines,
    which then do not build them again)."""
    out_dt = 1.0 / float(output_rate_hz or plan.output_rate_hz)
    for stage in plan.stages:
        for dt in sorted(set(float(d) for d in steps)):
            for adaptive in (False, True):
                key = _key(dt, out_dt, adaptive)
                if key not in stage.grids:
                    stage.grids[key] = stage_grid(stage, dt, out_dt, adaptive)
