"""Trajectories from plain data: CSV samples -> cubic splines, TOML-like tables -> quintic segments,
their one-line errors, and a stage-1 run of the reference engine on each kind of profile."""
import math
import re
import tomllib

import numpy as np
import pytest

from harness.mission.trajectory import (
    MIN_ROWS,
    TrajectoryError,
    check_profile_start,
    quintic_from_table,
    read_trajectory_csv,
)
from harness.model.motion import CubicSplineProfile, JointMotion, QuinticSegments

JOINTS = tuple(f"m{i}" for i in range(1, 10)) + ("p1",)
PRISMATIC = {"p1"}


def write(tmp_path, text, name="traj.csv", mode="w"):
    path = tmp_path / name
    if mode == "wb":
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def read(path, start=0.0, duration=1.0, fail=None):
    return read_trajectory_csv(path, JOINTS, start, duration, fail, prismatic=PRISMATIC)


def test_csv_samples_become_absolute_times_and_si_values(tmp_path):
    path = write(tmp_path, "t, m3_deg ,m4,p1\n0,10,0.5,0.01\n0.5,40,0.6,0.02\n1.0,70,0.7,0.03\n")
    tr = read(path, start=20.0)
    np.testing.assert_array_equal(tr.times, [20.0, 20.5, 21.0])
    np.testing.assert_allclose(tr.values["m3"], np.radians([10, 40, 70]), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(tr.values["p1"], [0.01, 0.02, 0.03])
    assert tr.columns == {"m3": "m3_deg", "m4": "m4", "p1": "p1"} and tr.degrees == {"m3"}
    assert tr.value_at_start("m4") == 0.5
    profiles = tr.profiles()
    assert set(profiles) == {"m3", "m4", "p1"} and all(isinstance(p, CubicSplineProfile) for p in profiles.values())
    m3 = profiles["m3"]
    q, qd, _ = m3.evaluate(20.0)
    assert q == 0.0 and abs(qd) < 1e-15  # displacement from the first sample; clamped: at rest
    assert m3.evaluate(20.5, 20.6)[0] == pytest.approx(math.radians(30.0), abs=1e-15)
    assert m3.value_at_start == pytest.approx(math.radians(10.0))
    assert tr.profiles("natural")["m4"].boundary == "natural"


def test_csv_first_value_is_checked_against_the_stage_start(tmp_path):
    path = write(tmp_path, "t,m3_deg,m4\n0,10,0.5\n1.0,70,0.7\n")
    tr = read(path)
    tr.check_start({"m3": math.radians(10.0), "m4": 0.5})  # agrees
    with pytest.raises(TrajectoryError) as e:
        tr.check_start({"m3": math.radians(12.0), "m4": 0.5})
    assert str(e.value) == (f"{path}: row 1 (line 2), column 'm3_deg': "
                            "joint m3 starts at 10 deg, but it is at 12 deg at the stage start")


def test_csv_errors_go_through_the_fail_callback(tmp_path):
    seen = []

    class ScenarioLike(ValueError):
        pass

    def fail(field, message):
        seen.append((field, message))
        raise ScenarioLike(f"error: scenario.toml: stages[0].trajectory: {field}: {message}")

    path = write(tmp_path, "t,m3\n0,0\n1,x\n")
    with pytest.raises(ScenarioLike, match=r"^error: scenario.toml: stages\[0\].trajectory: .*traj.csv: row 2"):
        read(path, fail=fail)
    assert seen == [(f"{path}: row 2 (line 3), column 'm3'", "not a number: 'x'")]
    # a callback that returns does not let the bad table through
    with pytest.raises(TrajectoryError, match="not a number"):
        read(path, fail=lambda field, message: None)


BAD_CSV = {
    "missing file": (None, r"no such file$"),
    "directory": ("<dir>", r"is a directory"),
    "not UTF-8": (b"t,m3\n0,\xff\xfe\n", r"not a CSV file: not UTF-8"),
    "binary": (b"t,m3\x00\n0,0\n", r"not a CSV file: it holds NUL bytes"),
    "empty": ("", r"empty: no header line"),
    "blank lines only": ("\n  \n\n", r"empty: no header line"),
    "no header": ("0,0.1\n1,0.2\n", r"line 1: no header: the first line holds numbers"),
    "no t column": ("time,m3\n0,0\n1,1\n", r"line 1: no column 't' \(times in s from the stage start\); column 'time' should be named 't'$"),
    "no t column, no alias": ("m3,m4\n0,0\n1,1\n", r"line 1: no column 't' \(times in s from the stage start\)$"),
    "no joint column": ("t\n0\n1\n", r"line 1: no joint columns"),
    "empty column name": ("t,,m3\n0,0,0\n1,0,1\n", r"line 1: column 2 has no name"),
    "unknown joint": ("t,m33\n0,0\n1,1\n", r"column 'm33': unknown joint 'm33'; did you mean 'm3'\?$"),
    "unknown degree column": ("t,m3_dge\n0,0\n1,1\n", r"column 'm3_dge': unknown joint 'm3_dge'; did you mean 'm3_deg'\?$"),
    "unknown, nothing close": ("t,xyz\n0,0\n1,1\n", r"column 'xyz': unknown joint 'xyz'$"),
    "duplicate column": ("t,m3,m3\n0,0,0\n1,1,1\n", r"column 'm3': duplicate column \(columns 2 and 3\)"),
    "radians and degrees": ("t,m3,m3_deg\n0,0,0\n1,1,1\n", r"column 'm3_deg': joint m3 is also given by column 'm3'"),
    "prismatic in degrees": ("t,p1_deg\n0,0\n1,1\n", r"column 'p1_deg': joint p1 is prismatic: give it in m"),
    "ragged row": ("t,m3\n0,0\n1,1,2\n", r"row 2 \(line 3\): has 3 fields, the header has 2"),
    "text value": ("t,m3\n0,0\n1,abc\n", r"row 2 \(line 3\), column 'm3': not a number: 'abc'"),
    "empty value": ("t,m3\n0,0\n1,\n", r"row 2 \(line 3\), column 'm3': empty value"),
    "unicode digit": ("t,m3\n0,0\n1,\u0663\n", r"row 2 \(line 3\), column 'm3': not a number: '\u0663'"),
    "underscore number": ("t,m3\n0,0\n1,1_000\n", r"row 2 \(line 3\), column 'm3': not a number: '1_000'"),
    "nan": ("t,m3\n0,0\n1,NaN\n", r"row 2 \(line 3\), column 'm3': must be a finite number, got 'NaN'"),
    "inf": ("t,m3\n0,0\n1,-inf\n", r"row 2 \(line 3\), column 'm3': must be a finite number, got '-inf'"),
    "overflow": ("t,m3\n0,0\n1,1e999\n", r"row 2 \(line 3\), column 'm3': must be a finite number, got '1e999' \(out of range\)"),
    "non-numeric time": ("t,m3\n0,0\none,1\n", r"row 2 \(line 3\), column 't': not a number: 'one'"),
    "one row": ("t,m3\n0,0\n", rf"has 1 data row; a trajectory needs at least {MIN_ROWS}"),
    "no rows": ("t,m3\n", r"has 0 data rows; a trajectory needs at least 2"),
    "not starting at 0": ("t,m3\n0.1,0\n1,1\n", r"row 1 \(line 2\), column 't': the first time must be 0 s"),
    "times not increasing": ("t,m3\n0,0\n0.5,1\n0.5,2\n1,3\n", r"row 3 \(line 4\), column 't': times must increase strictly: 0.5 s after 0.5 s"),
    "times decreasing": ("t,m3\n0,0\n0.6,1\n0.4,2\n1,3\n", r"row 3 \(line 4\), column 't': times must increase strictly: 0.4 s after 0.6 s"),
    "not covering the stage": ("t,m3\n0,0\n0.5,1\n0.9,2\n", r"row 3 \(line 4\), column 't': the table ends at 0.9 s, before the stage ends \(1 s"),
    "bad quoting": ('t,m3\n0,"0\n1,1\n', r"not a CSV file"),
}


@pytest.mark.parametrize("case", list(BAD_CSV))
def test_csv_error_is_one_line_naming_file_row_and_column(tmp_path, case):
    content, pattern = BAD_CSV[case]
    if content is None:
        path = tmp_path / "absent.csv"
    elif content == "<dir>":
        path = tmp_path / "adir.csv"
        path.mkdir()
    elif isinstance(content, bytes):
        path = write(tmp_path, content, mode="wb")
    else:
        path = write(tmp_path, content)
    with pytest.raises(TrajectoryError) as e:
        read(path)
    message = str(e.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert re.search(pattern, message), message


def test_csv_accepts_a_byte_order_mark_blank_lines_and_a_time_just_short_of_the_end(tmp_path):
    path = write(tmp_path, "\ufefft,m3\n0,0\n\n0.5,1\n0.9999999999,2\n\n")
    tr = read(path)
    assert list(tr.values) == ["m3"] and len(tr.times) == 3


# --- quintic tables ----------------------------------------------------------------------------------
def test_quintic_table_in_degrees_from_toml():
    table = tomllib.loads("m3 = { knots_s = [0, 5, 10], positions_deg = [0, 60, 120], "
                          "velocities_deg_s = [0, 20, 0], accelerations_deg_s2 = [0, 0, 0] }")["m3"]
    q = quintic_from_table(table, 10.0, 10.0)
    assert isinstance(q, QuinticSegments) and q.knots == (10.0, 15.0, 20.0) and q.breakpoints == q.knots
    assert q.evaluate(15.0, 15.1)[0] == pytest.approx(math.radians(60.0), abs=1e-15)
    assert q.evaluate(15.0, 15.1)[1] == pytest.approx(math.radians(20.0), abs=1e-12)
    assert q.evaluate(20.0, 19.9)[:2] == pytest.approx((math.radians(120.0), 0.0), abs=1e-12)


def test_quintic_table_defaults_and_si_units():
    q = quintic_from_table({"knots_s": [0.0, 2.0], "positions": [0.1, 0.3]}, 0.0, 2.0, prismatic=True)
    assert q.velocities == (0.0, 0.0) and q.accelerations == (0.0, 0.0)
    assert q.value_at_start == 0.1 and q.evaluate(2.0, 1.9)[0] == pytest.approx(0.2, abs=1e-15)


def test_quintic_start_value_is_checked_against_the_stage_start():
    q = quintic_from_table({"knots_s": [0, 1], "positions_deg": [30, 60]}, 0.0, 1.0)
    check_profile_start(q, "m3", math.radians(30.0))
    with pytest.raises(TrajectoryError, match=r"^positions_deg\[0\]: joint m3 starts at 30 deg, but it is at 0 deg at the stage start$"):
        check_profile_start(q, "m3", 0.0, field_name="positions_deg", degrees=True)


BAD_TABLES = {
    "not a table": ([0, 1], r"^expected a table with knots_s and positions"),
    "unknown key": ({"knots_s": [0, 1], "positions_deg": [0, 1], "velocity_deg_s": [0, 0]},
                    r"^velocity_deg_s: unknown field; did you mean 'velocities_deg_s'\?$"),
    "knots missing": ({"positions_deg": [0, 1]}, r"^knots_s: missing required field"),
    "knots not a list": ({"knots_s": 1.0, "positions_deg": [0, 1]}, r"^knots_s: expected a list of numbers"),
    "one knot": ({"knots_s": [0], "positions_deg": [0]}, r"^knots_s: needs at least 2 knots"),
    "string number": ({"knots_s": [0, "1"], "positions_deg": [0, 1]}, r"^knots_s\[1\]: expected a number, got '1'$"),
    "unicode digit string": ({"knots_s": [0, 1], "positions_deg": [0, "\u0661"]}, r"^positions_deg\[1\]: expected a number, got '\u0661'$"),
    "boolean": ({"knots_s": [0, 1], "positions_deg": [0, True]}, r"^positions_deg\[1\]: expected a number, got True$"),
    "nan": ({"knots_s": [0, 1], "positions_deg": [0, float("nan")]}, r"^positions_deg\[1\]: must be finite, got nan$"),
    "not from 0": ({"knots_s": [0.5, 1], "positions_deg": [0, 1]}, r"^knots_s\[0\]: the first knot must be 0 s"),
    "not increasing": ({"knots_s": [0, 0.6, 0.6, 1], "positions_deg": [0, 1, 2, 3]},
                       r"^knots_s\[2\]: knots must increase strictly: 0.6 s after 0.6 s$"),
    "not to the end": ({"knots_s": [0, 0.8], "positions_deg": [0, 1]}, r"^knots_s\[1\]: the last knot must be the stage duration 1 s, got 0.8$"),
    "positions missing": ({"knots_s": [0, 1]}, r"^positions_deg: missing required field"),
    "both units": ({"knots_s": [0, 1], "positions_deg": [0, 1], "positions": [0, 1]},
                   r"^positions_deg: give either 'positions' or 'positions_deg', not both$"),
    "length mismatch": ({"knots_s": [0, 0.5, 1], "positions_deg": [0, 1, 2], "velocities_deg_s": [0, 0]},
                        r"^velocities_deg_s: has 2 values, knots_s has 3$"),
}


@pytest.mark.parametrize("case", list(BAD_TABLES))
def test_quintic_table_error_is_one_line_naming_the_field(case):
    table, pattern = BAD_TABLES[case]
    with pytest.raises(TrajectoryError, match=pattern):
        quintic_from_table(table, 0.0, 1.0)


def test_quintic_table_prismatic_takes_no_degrees():
    with pytest.raises(TrajectoryError, match=r"^positions_deg: the joint is prismatic: give 'positions' in m"):
        quintic_from_table({"knots_s": [0, 1], "positions_deg": [0, 1]}, 0.0, 1.0, prismatic=True)
    with pytest.raises(TrajectoryError, match=r"^positions: missing required field"):
        quintic_from_table({"knots_s": [0, 1]}, 0.0, 1.0, prismatic=True)


def test_quintic_table_errors_go_through_the_fail_callback():
    seen = []
    with pytest.raises(TrajectoryError):
        quintic_from_table({"knots_s": [0, 1], "positions_deg": [0]}, 0.0, 1.0, fail=lambda f, m: seen.append((f, m)))
    assert seen == [("positions_deg", "has 1 values, knots_s has 2")]


# --- one stage on the reference engine -----------------------------------------------------------------
def _run_reference(tree, state, motion, end):
    from adapters.reference import ReferenceEngine
    from harness.sim.grid import step_ends as time_grid

    eng = ReferenceEngine()
    eng.load(tree, state, 0.0)
    t0, quats = 0.0, []
    for t1 in time_grid(0.0, end, 1e-3, 0.01, motion.breakpoints, True):
        eng.step(t0, float(t1), motion)
        t0 = float(t1)
        quats.append(eng.state().base_quat)
    return eng.state(), np.array(quats)


def attitude_angle_deg(a, b) -> float:
    """Rotation angle (deg) between two attitudes (w, x, y, z), accurate for small angles."""
    w = a[0] * b[0] + a[1:] @ b[1:]
    v = a[0] * b[1:] - b[0] * a[1:] - np.cross(a[1:], b[1:])
    return math.degrees(2 * math.atan2(np.linalg.norm(v), abs(w)))


def test_reference_engine_follows_trapezoid_quintic_and_csv_spline_alike(stage1, tmp_path):
    """Stage-1 tree at rest, its motion shortened to 1 s (0.25 s ramps) as a trapezoid, as quintic
    segments through the trapezoid's q, q', q'' every 0.125 s, and as a 200 Hz CSV read into
    clamped splines.  Each joint follows the same time law scaled by its angle, so the three motions
    trace one path in joint space; from rest, the base attitude depends on that path only (zero
    momentum), so all three end at the same attitude within the integration tolerance, while at
    intermediate times the quintic's other timing shows (it cannot follow the acceleration jump at
    0.25 s)."""
    tree, state, trap = stage1
    knots = np.linspace(0.0, 1.0, 9)
    quint = {}
    for j, p in trap.profiles.items():
        ev = np.array([p.evaluate(k, min(k, 1.0 - 1e-3)) for k in knots])
        quint[j] = QuinticSegments(knots, ev[:, 0], ev[:, 1], ev[:, 2])
    rate, names = 200, list(trap.profiles)
    lines = ["t," + ",".join(f"{j}_deg" for j in names)]
    for t in np.arange(int(rate) + 1) / rate:
        lines.append(f"{float(t)!r}," + ",".join(repr(math.degrees(trap.profiles[j].evaluate(t)[0])) for j in names))
    csv_path = write(tmp_path, "\n".join(lines) + "\n", "stage1.csv")
    traj = read_trajectory_csv(csv_path, tree.joint_names, 0.0, 1.0)
    traj.check_start({j: 0.0 for j in traj.values})
    motions = {
        "trapezoid": trap,
        "quintic": JointMotion(trap.joint_names, trap.q0, quint, 0.0, 1.0),
        "spline": JointMotion(trap.joint_names, trap.q0, traj.profiles(), 0.0, 1.0),
    }
    runs = {k: _run_reference(tree, state, m, 1.0) for k, m in motions.items()}
    end_a, path_a = runs["trapezoid"]
    assert attitude_angle_deg(state.base_quat, end_a.base_quat) > 0.1  # the base does turn
    for kind in ("quintic", "spline"):
        end, path = runs[kind]
        np.testing.assert_allclose(end.q, end_a.q, rtol=0, atol=1e-12)
        assert attitude_angle_deg(end.base_quat, end_a.base_quat) < 1e-8, kind
    during = max(attitude_angle_deg(a, b) for a, b in zip(path_a, runs["quintic"][1]))
    assert during > 1e-5  # the quintic's timing differs near the acceleration jumps
