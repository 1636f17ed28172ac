"""Prescribed joint trajectories from plain data: a CSV table of samples, a table of quintic knots.

Independent of any TOML reader.  Every problem is reported by calling ``fail(field, message)``: the
scenario parser passes a callback that turns it into ``error: FILE: field: message``; without one a
:class:`TrajectoryError` is raised.  (If a callback returns instead of raising, the reader raises
:class:`TrajectoryError` itself: bad data never goes through.)

* CSV (:func:`read_trajectory_csv`): ``field`` is the CSV path, followed by the row (``row 3 (line
  4)``, data rows counted from 1, lines of the file from 1 with the header on line 1) and the column
  where there is one, e.g. ``stage1.csv: row 3 (line 4), column 'm3_deg'``.
* Quintic table (:func:`quintic_from_table`): ``field`` is the key inside the table, with the index
  of an element, e.g. ``positions_deg[2]`` (``""``: the table itself).

Units: times in s from the stage start (returned profiles use absolute times: ``start + t``);
revolute joints in rad (a CSV column or table key ending ``_deg`` in degrees), prismatic joints in m.
Values are the joint's *absolute* coordinate; profiles are displacements from the first value, which
the caller compares with the joint's coordinate at the stage start (:meth:`SampledTrajectory.check_start`,
:func:`check_profile_start`).
"""
from __future__ import annotations

import csv
import difflib
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.model.profiles import CubicSplineProfile, PiecewisePolynomial, QuinticSegments

#: times (s) closer than this count as equal: a table starting within it of 0 starts at 0, and one
#: ending within it of the stage duration covers the stage
TIME_TOL = 1e-9

#: fewest data rows of a CSV trajectory: an interpolating spline (clamped, natural or not-a-knot)
#: needs two samples
MIN_ROWS = 2

#: largest difference (rad, or m) between a trajectory's first value and the joint's coordinate at the
#: stage start: a table written with six decimals of degrees is within 1e-8 rad
START_TOL = 1e-6

# An ASCII decimal number (Python's float() also takes Unicode digits, underscores, "nan" and "inf").
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NON_FINITE = {"nan", "inf", "infinity"}
_TIME_ALIASES = {"t", "time", "t_s", "time_s", "times"}


class TrajectoryError(ValueError):
    def __init__(self, field_name: str, message: str):
        self.field = field_name
        self.message = message
        super().__init__(f"{field_name}: {message}" if field_name else message)


def _reporter(fail):
    def report(field_name: str, message: str):
        if fail is not None:
            fail(field_name, message)
        raise TrajectoryError(field_name, message)

    return report


def _suggestion(name: str, candidates) -> str:
    close = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.6)
    if not close:
        lowered = {c.lower(): c for c in candidates}
        close = difflib.get_close_matches(name.lower(), list(lowered), n=1, cutoff=0.6)
        close = [lowered[c] for c in close]
    return f"; did you mean {close[0]!r}?" if close else ""


def parse_number(text: str) -> float | str:
    """A finite float from ASCII decimal text, or a one-line reason why the text is not one."""
    s = text.strip(" \t")
    if s.lstrip("+-").lower() in _NON_FINITE:
        return f"must be a finite number, got {text!r}"
    if not _NUMBER.fullmatch(s):
        return f"not a number: {text!r}" if s else "empty value"
    x = float(s)
    if not math.isfinite(x):
        return f"must be a finite number, got {text!r} (out of range)"
    return x


# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SampledTrajectory:
    """Joint samples read from a CSV file: absolute times and absolute joint coordinates (SI)."""

    path: str
    start: float  # s, the stage start
    times: np.ndarray  # s, absolute: start + the table's t
    values: dict  # joint name -> coordinates at ``times`` (rad or m)
    columns: dict  # joint name -> the CSV column it came from
    degrees: frozenset  # joints given in degrees (their column ends in _deg)

    def value_at_start(self, joint: str) -> float:
        return float(self.values[joint][0])

    def profiles(self, boundary: str = "clamped") -> dict:
        """Joint name -> :class:`CubicSplineProfile` through the samples (displacement from the
        first sample)."""
        return {j: CubicSplineProfile(self.times, y, boundary) for j, y in self.values.items()}

    def check_start(self, coordinates: dict, fail=None, tol: float = START_TOL) -> None:
        """Report a joint whose first sample differs from its coordinate at the stage start
        (``coordinates``: joint name -> rad or m)."""
        report = _reporter(fail)
        for j, y in self.values.items():
            diff = float(y[0]) - float(coordinates[j])
            if abs(diff) > tol:
                where = f"{self.path}: row 1 (line 2), column {self.columns[j]!r}"
                report(where, _start_message(j, float(y[0]), float(coordinates[j]), j in self.degrees))


def _start_message(joint: str, first: float, actual: float, degrees: bool) -> str:
    if degrees:
        return (f"joint {joint} starts at {math.degrees(first):.6g} deg, but it is at "
                f"{math.degrees(actual):.6g} deg at the stage start")
    return f"joint {joint} starts at {first:.9g}, but it is at {actual:.9g} at the stage start"


def check_profile_start(profile: PiecewisePolynomial, joint: str, coordinate: float, fail=None,
                        field_name: str = "positions", degrees: bool = False, tol: float = START_TOL) -> None:
    """Report a profile (e.g. from :func:`quintic_from_table`) whose first value differs from the
    joint's coordinate at the stage start (rad or m)."""
    if abs(profile.value_at_start - float(coordinate)) > tol:
        _reporter(fail)(f"{field_name}[0]", _start_message(joint, profile.value_at_start, float(coordinate), degrees))


def read_trajectory_csv(path, joint_names, start: float, duration: float, fail=None,
                        prismatic=frozenset()) -> SampledTrajectory:
    """Read a CSV trajectory for one stage.

    Columns: ``t`` (s from the stage start: strictly increasing, starting at 0, the last at least the
    stage ``duration``) and one column per moved joint, named by the joint (rad, or m for a joint in
    ``prismatic``) or ``<joint>_deg`` (degrees; revolute joints only).  At least :data:`MIN_ROWS`
    data rows.  Values are the joints' absolute coordinates."""
    report = _reporter(fail)
    where = str(path)
    joint_names = tuple(joint_names)
    prismatic = frozenset(prismatic)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        report(where, "no such file")
    except IsADirectoryError:
        report(where, "is a directory, not a CSV file")
    except UnicodeDecodeError:
        report(where, "not a CSV file: not UTF-8 text")
    except OSError as e:
        report(where, f"cannot be read: {e.strerror or e}")
    if "\0" in text:
        report(where, "not a CSV file: it holds NUL bytes (binary data)")
    lines = []  # (line number, fields)
    try:
        reader = csv.reader(io.StringIO(text), strict=True)
        for fields in reader:
            if any(f.strip() for f in fields):
                lines.append((reader.line_num, fields))
    except csv.Error as e:
        report(f"{where}: line {reader.line_num}", f"not a CSV file: {e}")
    if not lines:
        report(where, "empty: no header line (expected the columns t and joint names)")

    header_line, header = lines[0]
    names = [h.strip() for h in header]
    if all(isinstance(parse_number(h), float) for h in names):
        report(f"{where}: line {header_line}", "no header: the first line holds numbers; expected column names (t and joint names)")
    if "t" not in names:
        alias = next((n for n in names if n.lower() in _TIME_ALIASES), None)
        hint = f"; column {alias!r} should be named 't'" if alias else ""
        report(f"{where}: line {header_line}", f"no column 't' (times in s from the stage start){hint}")
    seen: dict = {}
    joint_of: dict = {}  # column index -> joint
    revolute_units = [f"{j}_deg" for j in joint_names if j not in prismatic]
    for c, name in enumerate(names):
        if not name:
            report(f"{where}: line {header_line}", f"column {c + 1} has no name")
        if name in seen:
            report(f"{where}: column {name!r}", f"duplicate column (columns {seen[name] + 1} and {c + 1})")
        seen[name] = c
        if name == "t":
            continue
        joint = name[: -len("_deg")] if name.endswith("_deg") else name
        if joint not in joint_names:
            hint = _suggestion(name, ("t",) + joint_names + tuple(revolute_units))
            report(f"{where}: column {name!r}", f"unknown joint {joint!r}{hint}")
        if name.endswith("_deg") and joint in prismatic:
            report(f"{where}: column {name!r}", f"joint {joint} is prismatic: give it in m (column {joint!r}), not degrees")
        if joint in joint_of.values():
            other = next(names[i] for i, j in joint_of.items() if j == joint)
            report(f"{where}: column {name!r}", f"joint {joint} is also given by column {other!r}")
        joint_of[c] = joint
    if not joint_of:
        report(f"{where}: line {header_line}", "no joint columns (expected joint names, or <joint>_deg for degrees)")

    data = lines[1:]
    if len(data) < MIN_ROWS:
        report(where, f"has {len(data)} data row{'s' if len(data) != 1 else ''}; a trajectory needs at least {MIN_ROWS}")
    table = np.empty((len(data), len(names)))
    for r, (line, fields) in enumerate(data, start=1):
        if len(fields) != len(names):
            report(f"{where}: row {r} (line {line})", f"has {len(fields)} fields, the header has {len(names)}")
        for c, text_value in enumerate(fields):
            x = parse_number(text_value)
            if isinstance(x, str):
                report(f"{where}: row {r} (line {line}), column {names[c]!r}", x)
            table[r - 1, c] = x

    t = table[:, seen["t"]]
    t_field = f"{where}: row 1 (line {data[0][0]}), column 't'"
    if abs(t[0]) > TIME_TOL:
        report(t_field, f"the first time must be 0 s (times are seconds from the stage start), got {t[0]:g}")
    t = t.copy()
    t[0] = 0.0
    for r in range(1, len(t)):
        if not t[r] > t[r - 1]:
            report(f"{where}: row {r + 1} (line {data[r][0]}), column 't'",
                   f"times must increase strictly: {t[r]:.9g} s after {t[r - 1]:.9g} s")
    if t[-1] < duration - TIME_TOL:
        report(f"{where}: row {len(t)} (line {data[-1][0]}), column 't'",
               f"the table ends at {t[-1]:g} s, before the stage ends ({duration:g} s after its start)")

    values, columns, degrees = {}, {}, set()
    for c, joint in joint_of.items():
        y = table[:, c]
        if names[c].endswith("_deg"):
            y = np.radians(y)
            degrees.add(joint)
        values[joint] = y
        columns[joint] = names[c]
    return SampledTrajectory(where, float(start), float(start) + t, values, columns, frozenset(degrees))


# ------------------------------------------------------------------------------------------------
#: keys of a quintic table: quantity -> (key in SI units, key in degrees)
_QUINTIC_KEYS = {
    "positions": ("positions", "positions_deg"),
    "velocities": ("velocities", "velocities_deg_s"),
    "accelerations": ("accelerations", "accelerations_deg_s2"),
}


def _number_list(table: dict, key: str, report) -> list[float]:
    v = table[key]
    if not isinstance(v, (list, tuple)):
        report(key, f"expected a list of numbers, got {v!r}")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
            report(f"{key}[{i}]", f"expected a number, got {x!r}")
        x = float(x)
        if not math.isfinite(x):
            report(f"{key}[{i}]", f"must be finite, got {x}")
        out.append(x)
    return out


def quintic_from_table(table, start: float, duration: float, fail=None, prismatic: bool = False) -> QuinticSegments:
    """:class:`QuinticSegments` from a table such as ``{knots_s = [0, 5, 10], positions_deg = [0, 60,
    120], velocities_deg_s = [0, 20, 0], accelerations_deg_s2 = [0, 0, 0]}``.

    ``knots_s``: s from the stage start, strictly increasing from 0 to ``duration``.  Positions are
    absolute coordinates at the knots: ``positions_deg`` (deg) or ``positions`` (rad; m for a
    prismatic joint, which takes no ``_deg`` keys); likewise ``velocities_deg_s`` / ``velocities``
    (rad/s or m/s) and ``accelerations_deg_s2`` / ``accelerations`` (rad/s^2 or m/s^2), 0 at every
    knot by default.  Every list has one value per knot."""
    report = _reporter(fail)
    if not isinstance(table, dict):
        report("", f"expected a table with knots_s and positions, got {table!r}")
    allowed = ["knots_s"] + [si for si, _ in _QUINTIC_KEYS.values()]
    if not prismatic:
        allowed += [deg for _, deg in _QUINTIC_KEYS.values()]
    for key in table:
        if key not in allowed:
            if prismatic and key in {deg for _, deg in _QUINTIC_KEYS.values()}:
                si = next(s for s, d in _QUINTIC_KEYS.values() if d == key)
                report(key, f"the joint is prismatic: give {si!r} in m, not degrees")
            report(key, f"unknown field{_suggestion(str(key), allowed)}")
    if "knots_s" not in table:
        report("knots_s", "missing required field (knot times in s from the stage start)")
    knots = _number_list(table, "knots_s", report)
    if len(knots) < 2:
        report("knots_s", f"needs at least 2 knots (the stage start and end), got {len(knots)}")
    if abs(knots[0]) > TIME_TOL:
        report("knots_s[0]", f"the first knot must be 0 s (the stage start), got {knots[0]:g}")
    for i in range(1, len(knots)):
        if not knots[i] > knots[i - 1]:
            report(f"knots_s[{i}]", f"knots must increase strictly: {knots[i]:g} s after {knots[i - 1]:g} s")
    if abs(knots[-1] - duration) > TIME_TOL:
        report(f"knots_s[{len(knots) - 1}]", f"the last knot must be the stage duration {duration:g} s, got {knots[-1]:g}")
    knots[0], knots[-1] = 0.0, float(duration)

    quantities = {}
    for quantity, (si, deg) in _QUINTIC_KEYS.items():
        if si in table and deg in table:
            report(deg, f"give either {si!r} or {deg!r}, not both")
        key = si if si in table else deg if deg in table else None
        if key is None:
            if quantity == "positions":
                report("positions_deg" if not prismatic else "positions", "missing required field (the joint coordinate at every knot)")
            continue
        values = _number_list(table, key, report)
        if len(values) != len(knots):
            report(key, f"has {len(values)} values, knots_s has {len(knots)}")
        quantities[quantity] = np.radians(values) if key == deg else np.array(values)
    absolute = float(start) + np.array(knots)
    return QuinticSegments(absolute, quantities["positions"], quantities.get("velocities"), quantities.get("accelerations"))
