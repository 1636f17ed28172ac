"""Joint motions of a stage, in three forms (one per joint and stage):

* ``motion = { m3 = 240 }``: a trapezoid turning the joint by 240 deg *relative* to where it is,
  with the stage's ``accel_time`` of uniform acceleration and deceleration;
* ``[stages.polynomial.m3]``: quintic segments through *absolute* joint angles at knots
  (:func:`harness.mission.trajectory.quintic_from_table`: ``knots_s``, ``positions_deg`` or
  ``positions``, optional velocities and accelerations);
* ``trajectory = "file.csv"``: a CSV table (relative to the scenario file) with a column ``t`` (s from
  the stage start) and one column per moved joint (``m3`` in rad or ``m3_deg``) of *absolute* angles,
  followed by a clamped cubic spline (:func:`harness.mission.trajectory.read_trajectory_csv`).

Absolute positions must start at the joint's angle at the stage start and, on the lattice, end a
multiple of 120 deg from it; both are checked with the lattice plan (:mod:`harness.mission.feasibility`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from harness.errors import ScenarioError
from harness.mission.limits import (
    MAX_JOINT_EXCURSION_DEG,
    MAX_POLYNOMIAL_KNOTS,
    MAX_TRAJECTORY_BYTES,
    MIN_KNOT_INTERVAL_S,
)
from harness.mission.tables.names import module_of_key
from harness.mission.toml_reader import TomlReader, show
from harness.mission.trajectory import TrajectoryError, quintic_from_table, read_trajectory_csv
from harness.model.conventions import joint_name
from harness.model.profiles import CubicSplineProfile, QuinticSegments

#: keys of a ``[stages.polynomial.m<k>]`` table (read by quintic_from_table)
POLYNOMIAL_FIELDS = ("knots_s", "positions", "positions_deg", "velocities", "velocities_deg_s",
                     "accelerations", "accelerations_deg_s2")


@dataclass(frozen=True, eq=False)
class PathMotion:
    """One joint moved along absolute positions from the stage start (t = 0): quintic segments
    through knots (``form = "polynomial"``) or a cubic spline through CSV samples (``"trajectory"``).
    ``joint``: the joint's key in its scenario (a module number on the lattice, a URDF joint name)."""

    joint: int | str
    form: str  # "polynomial" | "trajectory"
    times: np.ndarray  # s from the stage start: the knots, or the CSV's sample times
    positions: np.ndarray  # rad (m for a prismatic joint), absolute joint coordinates at ``times``
    velocities: np.ndarray | None  # rad/s at the knots (polynomial)
    accelerations: np.ndarray | None  # rad/s^2 at the knots (polynomial)
    degrees: bool  # given in degrees (for messages)
    field: str  # where the motion is given: stages[0].polynomial.m3, or stages[0].trajectory: FILE, column 'm3_deg'
    start_field: str  # the field holding the first position, e.g. stages[0].polynomial.m3.positions_deg[0]
    end_field: str  # the field holding the last position
    source: Path | None = None  # the CSV file of a trajectory

    def profile(self, start: float = 0.0):
        """The displacement profile from the first position, at absolute times ``start + times``."""
        t = start + self.times
        if self.form == "polynomial":
            return QuinticSegments(t, self.positions, self.velocities, self.accelerations)
        return CubicSplineProfile(t, self.positions)

    @cached_property
    def relative(self):
        """:meth:`profile` with the stage starting at t = 0."""
        return self.profile(0.0)

    @property
    def first(self) -> float:
        return float(self.positions[0])

    @property
    def excursion(self) -> float:
        """Largest distance (rad) of a given position from the first."""
        return float(np.max(np.abs(self.positions - self.positions[0])))


def read_trapezoids(sr: TomlReader, module_ids) -> dict:
    """``motion``: module -> relative rotation (deg) of a trapezoid."""
    mr = sr.sub("motion")
    out = {}
    for key, val in mr.table.items():
        m = module_of_key(mr, key, module_ids)
        out[m] = mr.as_number(key, val, bounds=(-MAX_JOINT_EXCURSION_DEG, MAX_JOINT_EXCURSION_DEG), unit="deg")
    return out


def _check_excursion(r: TomlReader, key: str, positions: np.ndarray, what: str):
    far = np.abs(np.degrees(positions - positions[0]))
    if far.max() > MAX_JOINT_EXCURSION_DEG:
        i = int(np.argmax(far))
        r.fail(key, f"{what} {i} is {far[i]:.6g} deg from the first; a joint moves at most "
                    f"{MAX_JOINT_EXCURSION_DEG:g} deg within a stage")


def read_polynomials(sr: TomlReader, duration: float, resolve, prismatic=frozenset()) -> dict:
    """``[stages.polynomial.<joint>]`` tables: joint key -> PathMotion.  ``resolve(reader, key)``
    turns a table key into the joint's key (or fails); ``prismatic``: the keys of prismatic joints
    (positions in m)."""
    pr = sr.sub("polynomial")
    out = {}
    for key in pr.table:
        m = resolve(pr, key)
        tr = pr.sub(key)
        tr.check_keys(POLYNOMIAL_FIELDS)
        knots = tr.get("knots_s")
        if isinstance(knots, list) and len(knots) > MAX_POLYNOMIAL_KNOTS:
            tr.fail("knots_s", f"{len(knots)} knots; a polynomial table has at most {MAX_POLYNOMIAL_KNOTS} "
                               "(use a CSV trajectory for dense samples)")
        try:
            q = quintic_from_table(tr.table, 0.0, duration, fail=tr.fail, prismatic=m in prismatic)
        except TrajectoryError as exc:  # raised by the reader only if the callback returned
            tr.fail(exc.field, exc.message)
        gaps = np.diff(q.knots)
        if gaps.min() < MIN_KNOT_INTERVAL_S:
            i = int(np.argmin(gaps)) + 1
            tr.fail(f"knots_s[{i}]", f"{gaps[i - 1]:.3g} s after the previous knot; knots must be at least "
                                     f"{MIN_KNOT_INTERVAL_S:g} s apart")
        degrees = "positions_deg" in tr.table
        pkey = "positions_deg" if degrees else "positions"
        positions = np.array(q.positions)
        if m not in prismatic:
            _check_excursion(tr, pkey, positions, "position")
        n = len(positions)
        out[m] = PathMotion(m, "polynomial", np.array(q.knots), positions, np.array(q.velocities),
                            np.array(q.accelerations), degrees, tr.prefix, tr.name(f"{pkey}[0]"),
                            tr.name(f"{pkey}[{n - 1}]"))
    return out


def read_trajectory(sr: TomlReader, duration: float, joints: dict, base_dir: Path, prismatic=frozenset()) -> dict:
    """``trajectory = "file.csv"``: joint key -> PathMotion, one per joint column of the CSV file.
    ``joints``: joint name (the CSV column) -> the joint's key; ``prismatic``: keys of prismatic joints."""
    text = sr.get("trajectory")
    if text is None:
        return {}
    if not isinstance(text, str) or not text.strip():
        sr.fail("trajectory", f"expected the name of a CSV file (relative to the scenario file), got {show(text)}")
    if any(not ch.isprintable() for ch in text):
        sr.fail("trajectory", f"the file name {show(text)} holds control characters")
    path = base_dir / text
    try:
        st = path.stat()
    except OSError:
        st = None
    if st is not None and path.is_file() and st.st_size > MAX_TRAJECTORY_BYTES:
        sr.fail("trajectory", f"{path}: {st.st_size} bytes is larger than the {MAX_TRAJECTORY_BYTES} bytes a "
                              "trajectory file may have")
    if st is not None and not path.is_file() and not path.is_dir():
        sr.fail("trajectory", f"{path}: not a regular file")

    def fail(where: str, message: str):
        sr.fail("trajectory", f"{where}: {message}")

    slides = frozenset(name for name, key in joints.items() if key in prismatic)
    try:
        traj = read_trajectory_csv(path, tuple(joints), 0.0, duration, fail=fail, prismatic=slides)
    except TrajectoryError as exc:
        fail(exc.field, exc.message)
    out = {}
    n = len(traj.times)
    for joint, values in traj.values.items():
        m = joints[joint]
        col = traj.columns[joint]
        where = f"{sr.name('trajectory')}: {path}"
        far = np.abs(np.degrees(values - values[0]))
        if joint not in slides and far.max() > MAX_JOINT_EXCURSION_DEG:
            i = int(np.argmax(far))
            fail(f"{path}: row {i + 1}, column {col!r}", f"{far[i]:.6g} deg from the first row; a joint moves at most "
                                                          f"{MAX_JOINT_EXCURSION_DEG:g} deg within a stage")
        out[m] = PathMotion(m, "trajectory", traj.times - traj.start, np.array(values), None, None,
                            joint in traj.degrees, f"{where}, column {col!r}", f"{where}: row 1, column {col!r}",
                            f"{where}: row {n}, column {col!r}", path)
    return out


def merge_motion_forms(sr: TomlReader, fields: dict, *found: dict, label=str) -> dict:
    """The path motions of a stage's forms, each joint in one form only (``fields``: joint key ->
    where an earlier form already moves it; ``label(key)``: the joint's name in messages)."""
    paths = {}
    for forms in found:
        for m, pm in forms.items():
            if m in fields:
                raise ScenarioError(sr.file, pm.field, f"joint {label(m)} also moves in {fields[m]}; a joint takes "
                                                       "one motion form per stage")
            fields[m] = pm.field
            paths[m] = pm
    return paths


def read_motions(sr: TomlReader, duration: float, module_ids, base_dir: Path) -> tuple[dict, dict]:
    """(module -> trapezoid rotation (deg), module -> PathMotion); a joint given in two forms fails."""
    trapezoids = read_trapezoids(sr, module_ids)
    fields = {m: f"{sr.name('motion')}.{joint_name(m)}" for m in trapezoids}
    polynomials = read_polynomials(sr, duration, lambda r, key: module_of_key(r, key, module_ids))
    trajectory = read_trajectory(sr, duration, {joint_name(m): m for m in sorted(module_ids)}, base_dir)
    return trapezoids, merge_motion_forms(sr, fields, polynomials, trajectory, label=joint_name)
