"""Bounds on a scenario's values: what keeps parsing, feasibility and a run bounded in time and memory.

Every bound a scenario (or a ``--dt`` given on the command line) is checked against lives here; the
table readers (:mod:`harness.mission.tables`), :func:`check_dt` and docs/scenario-format.md use these
names, and the messages print the bound they enforce.  Units are SI (degrees only in names ending
``_DEG``).

The work of a run grows with the number of engine steps (the mission's duration / dt) and of output
samples (duration x output rate, plus two rows at every profile breakpoint); both are bounded for the
whole mission, so a dt of 1e-300 s or a duration of 1e300 s is refused instead of running for ever.
"""
from __future__ import annotations

import math

from harness.errors import InputError

#: largest scenario file (bytes); the paper mission is about 7 kB
MAX_SCENARIO_BYTES = 4 * 1024 * 1024

#: modules of a scenario (``modules.count``)
MAX_MODULES = 1000
#: ``[[stages]]`` of a scenario, and events of one stage
MAX_STAGES = 200
MAX_EVENTS_PER_STAGE = 4 * MAX_MODULES
#: modules x stages: the lattice check of a stage costs about 1 s at 1000 modules (0.1 s at 100),
#: so this keeps ``validate`` within about half a minute (measured at the bound, 1000 modules x 20
#: stages and 100 x 200: 27 s each on a loaded 2-core machine)
MAX_MODULE_STAGES = 20000

#: the scenario name is used as a directory name: an ASCII letter or digit, then letters, digits,
#: ``_``, ``.`` or ``-``, no ``..``, at most this many characters
MAX_NAME_CHARS = 100
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_.-]*"
#: stage names and platform port names: printable text of at most this many characters
MAX_LABEL_CHARS = 200
PORT_NAME_PATTERN = r"[A-Za-z0-9_-]+"

#: lengths (m): module edge and sphere radius, platform size
LENGTH_M = (1e-3, 1e3)
#: masses (kg): modules, module halves, the platform
MASS_KG = (1e-3, 1e7)
#: largest absolute entry of an inertia matrix (kg m^2): the heaviest mass at the largest length squared
MAX_INERTIA_KG_M2 = MASS_KG[1] * LENGTH_M[1] ** 2
#: largest absolute coordinate of a position (m): the platform centre
MAX_POSITION_M = 1e4
#: largest absolute component of gravity (m/s^2), of the initial base velocity (m/s) and angular
#: velocity (rad/s)
MAX_GRAVITY_M_S2 = 1e3
MAX_VELOCITY_M_S = 1e4
MAX_ANGULAR_VELOCITY_RAD_S = 1e2

#: output sampling rate (Hz)
OUTPUT_RATE_HZ = (0.1, 1e4)
#: shortest engine time step (s); dt must also be at most every stage's duration and the output
#: interval (1 / output_rate_hz, so at most 10 s)
MIN_DT_S = 1e-7
#: a stage's duration (s) and its trapezoid acceleration time (s, at most half the duration)
STAGE_DURATION_S = (1e-3, 1e6)
MIN_ACCEL_TIME_S = 1e-6
#: engine steps of the whole mission at dt (sum of stage durations / dt)
MAX_MISSION_STEPS = 2e7
#: output samples of the whole mission (duration x output rate + 2 per profile breakpoint)
MAX_MISSION_SAMPLES = 1e6

#: a joint's excursion within one stage (deg): trapezoid rotations, and every value of a polynomial
#: or CSV trajectory relative to its first
MAX_JOINT_EXCURSION_DEG = 3600.0
#: knots of one polynomial table and the shortest interval between two of its knots (s); every
#: knot is a breakpoint of the time grid (two output rows, and a sample merge in harness/sim/grid.py
#: whose cost grows as samples x breakpoints)
MAX_POLYNOMIAL_KNOTS = 200
MIN_KNOT_INTERVAL_S = 1e-6
#: largest CSV trajectory file (bytes)
MAX_TRAJECTORY_BYTES = 64 * 1024 * 1024


# ------------------------------------------------------------------------------------------------ dt


def dt_problem(durations, output_rate_hz: float, dt) -> str | None:
    """Why ``dt`` (s) cannot run stages of ``durations`` (s) sampled at ``output_rate_hz``, or None."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float)):
        return f"expected a number of seconds, got {dt!r}"
    dt = float(dt)
    if not math.isfinite(dt) or not dt > 0:
        return f"must be a positive finite number of seconds, got {dt:g}"
    if dt < MIN_DT_S:
        return f"must be at least {MIN_DT_S:g} s, got {dt:g} s"
    out_dt = 1.0 / float(output_rate_hz)
    if dt > out_dt * (1 + 1e-12):
        return (f"{dt:g} s is longer than the output interval {out_dt:g} s (1 / output_rate_hz); "
                f"dt must be at most the output interval")
    durations = [float(d) for d in durations]
    if durations and dt > min(durations) * (1 + 1e-12):
        k = min(range(len(durations)), key=lambda i: durations[i])
        return f"{dt:g} s is longer than stage {k + 1} ({durations[k]:g} s); dt must be at most every stage's duration"
    steps = sum(durations) / dt
    if steps > MAX_MISSION_STEPS:
        return (f"{sum(durations):g} s of mission at dt = {dt:g} s is {steps:.3g} engine steps; "
                f"at most {MAX_MISSION_STEPS:.3g} are allowed (a larger dt or a shorter mission)")
    return None


def check_dt(plan_or_scenario, dt, where, field_name: str = "", output_rate_hz: float | None = None) -> float:
    """``dt`` (s) checked against the limits for the mission of a plan or a scenario: its stage
    durations and its output rate (or ``output_rate_hz`` where a run overrides it).  Raises
    :class:`~harness.errors.InputError` ``WHERE: [field:] what`` (``where`` is e.g. ``"--dt"`` or a
    file).  Returns dt as a float."""
    durations = [s.duration for s in plan_or_scenario.stages]
    problem = dt_problem(durations, output_rate_hz or plan_or_scenario.output_rate_hz, dt)
    if problem:
        raise InputError(where, field_name, problem)
    return float(dt)


def mission_samples(durations, output_rate_hz: float, breakpoints: int = 0) -> float:
    """Output samples of a mission: per stage duration x rate + 1, plus two per profile breakpoint."""
    return sum(float(d) * output_rate_hz + 1 for d in durations) + 2 * breakpoints
