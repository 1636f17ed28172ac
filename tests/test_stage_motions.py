"""Joint motions of lattice stages in their three forms: trapezoids (``motion``), quintic tables
(``[stages.polynomial.m<k>]``) and CSV trajectories (``trajectory``), compiled into the plan, checked
against the lattice (absolute start, end a multiple of 120 deg, the sweep along the actual path) and
run on the reference engine."""
import hashlib
import math
import re
import tomllib

import numpy as np
import pytest
from conftest import PAPER, shortened_mission_text

from harness.errors import ScenarioError
from harness.mission.plan import compile_mission
from harness.mission.scenario import parse_scenario_bytes
from harness.mission.variants import dumps_toml
from harness.model.motion import CubicSplineProfile, QuinticSegments, Trapezoid
from harness.sim.runner import run_engine

DURATION, ACCEL = 2.0, 0.5  # the shortened stage 1: 2 s, 0.5 s ramps


def stage1_only() -> dict:
    """The paper mission's stage 1 alone, shortened to 2 s with 0.5 s ramps (parsed TOML)."""
    data = tomllib.loads(shortened_mission_text(DURATION, ACCEL))
    data["stages"] = data["stages"][:1]
    return data


def write(tmp_path, data: dict, name: str) -> str:
    p = tmp_path / f"{name}.toml"
    p.write_text(dumps_toml(data))
    return str(p)


def unit_law(t: float, piece_time=None):
    return Trapezoid(0.0, DURATION, ACCEL, 1.0).evaluate(t, piece_time)


def as_polynomial(data: dict, step: float) -> dict:
    """Stage 1's trapezoids as quintic tables through their q, q', q'' every ``step`` s (at a knot
    on an acceleration jump, the acceleration of the piece on its left)."""
    stage = data["stages"][0]
    motion = stage.pop("motion")
    knots = np.linspace(0.0, DURATION, int(round(DURATION / step)) + 1)
    ev = np.array([unit_law(k, min(k, DURATION - 1e-3)) for k in knots])
    stage["polynomial"] = {j: {"knots_s": knots.tolist(), "positions_deg": (deg * ev[:, 0]).tolist(),
                               "velocities_deg_s": (deg * ev[:, 1]).tolist(),
                               "accelerations_deg_s2": (deg * ev[:, 2]).tolist()} for j, deg in motion.items()}
    return data


def as_csv(data: dict, tmp_path, rate: int) -> dict:
    """Stage 1's trapezoids sampled at ``rate`` Hz into a CSV file beside the scenario."""
    stage = data["stages"][0]
    motion = stage.pop("motion")
    names = list(motion)
    lines = ["t," + ",".join(f"{j}_deg" for j in names)]
    for i in range(int(round(DURATION * rate)) + 1):
        t = i / rate
        lines.append(f"{t!r}," + ",".join(repr(motion[j] * unit_law(t)[0]) for j in names))
    (tmp_path / f"stage1_{rate}hz.csv").write_text("\n".join(lines) + "\n")
    stage["trajectory"] = f"stage1_{rate}hz.csv"
    return data


def attitude_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) between attitudes (w, x, y, z) row by row, accurate for small angles."""
    w = a[:, 0] * b[:, 0] + np.sum(a[:, 1:] * b[:, 1:], axis=1)
    v = a[:, :1] * b[:, 1:] - b[:, :1] * a[:, 1:] - np.cross(a[:, 1:], b[:, 1:])
    return np.degrees(2 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w)))


def base_attitudes(run) -> dict:
    """Output instant (rounded to 1e-9 s) -> base quaternion, from the rows of one run."""
    c = run.columns
    q = np.stack([c["base_qw"], c["base_qx"], c["base_qy"], c["base_qz"]], axis=1)
    return {round(float(t), 9): q[i] for i, t in enumerate(c["t"])}


def compare(run, ref) -> tuple[float, float]:
    """(largest, final) base attitude difference (deg) between two runs over their common instants."""
    a, b = base_attitudes(run), base_attitudes(ref)
    times = sorted(set(a) & set(b))
    assert len(times) >= DURATION * 100
    d = attitude_deg(np.array([a[t] for t in times]), np.array([b[t] for t in times]))
    return float(d.max()), float(d[-1])


@pytest.fixture(scope="module")
def trapezoid_run(tmp_path_factory):
    path = write(tmp_path_factory.mktemp("trap"), stage1_only(), "trapezoid")
    plan = compile_mission(path)
    run = run_engine(plan, "reference")
    assert run.status == "ok", run.message
    return plan, run


def test_polynomial_and_csv_stage1_give_the_trapezoids_base_attitude(tmp_path, trapezoid_run):
    """Every joint of the paper's stage 1 follows one time law scaled by its angle, so the quintic
    tables (knots every 0.125 s through the trapezoid's q, q', q'') and the CSV splines trace the
    trapezoids' path in joint space; from rest the base attitude depends on that path only (zero
    momentum), so all three end stage 1 at the same attitude to the reference's integration
    tolerance (measured: quintic 1.4e-13 deg, CSV 5e-10 .. 6e-9 deg; bound 1e-7 deg; the base turns
    by 3.45 deg).  During the stage the timing shows: the quintic cannot follow the acceleration
    jumps at 0.5 s and 1.5 s (largest difference measured 1.64e-3 deg), and the clamped splines
    through CSV samples at rate f converge to the trapezoid as f grows.  Measured largest difference
    over the stage: 3.9e-4 deg at 20 Hz, 9.6e-5 at 40 Hz, 9.4e-6 at 80 Hz, 1.3e-6 at 160 Hz, 2.3e-8
    at 320 Hz (every breakpoint on a sample: the spline error is O(h^2) next to the jumps of q''
    and smaller away from them; from 40 to 160 Hz the error falls by 75).  Bounds: 2e-4 deg at
    40 Hz, 3e-6 deg at 160 Hz, a fall of at least 16 (second order) between them."""
    plan_t, ref = trapezoid_run
    poly = compile_mission(write(tmp_path, as_polynomial(stage1_only(), 0.125), "poly"))
    csv40 = compile_mission(write(tmp_path, as_csv(stage1_only(), tmp_path, 40), "csv40"))
    csv160 = compile_mission(write(tmp_path, as_csv(stage1_only(), tmp_path, 160), "csv160"))
    lat_t = plan_t.stages[0].lattice
    for plan, kind in ((poly, QuinticSegments), (csv40, CubicSplineProfile), (csv160, CubicSplineProfile)):
        assert all(isinstance(p, kind) for p in plan.stages[0].motion.profiles.values())
        lat = plan.stages[0].lattice
        assert lat.cells_end == lat_t.cells_end and lat.orientations_end == lat_t.orientations_end
        assert lat.steps_end == lat_t.steps_end
    results = {}
    for name, plan in (("poly", poly), ("csv40", csv40), ("csv160", csv160)):
        run = run_engine(plan, "reference")
        assert run.status == "ok", run.message
        np.testing.assert_allclose(run.columns["q_m3_deg"][-1], 240.0, rtol=0, atol=1e-9)
        results[name] = compare(run, ref)
    assert max(ref.columns["base_attitude_deg"]) > 1.0  # the base does turn
    for name, (largest, final) in results.items():
        assert final < 1e-7, (name, final)
    assert 1e-5 < results["poly"][0] < 3e-3
    assert results["csv40"][0] < 2e-4 and results["csv160"][0] < 3e-6
    assert results["csv40"][0] / results["csv160"][0] > 16


def test_a_stage_with_paths_only_needs_no_accel_time(tmp_path):
    data = as_polynomial(stage1_only(), 0.5)
    del data["stages"][0]["accel_time"]
    plan = compile_mission(write(tmp_path, data, "no_accel"))
    assert plan.source.stages[0].accel_time is None
    assert set(plan.stages[0].moving) == {"m3", "m4", "m6", "m7"}
    data = stage1_only()
    del data["stages"][0]["accel_time"]
    with pytest.raises(ScenarioError, match=r"stages\[0\]\.accel_time: missing required field"):
        compile_mission(write(tmp_path, data, "trapezoids_without_accel"))


# --- absolute positions against the lattice plan ---------------------------------------------------------
STAGE2 = "motion = { m6 = 120, m7 = -120 }"


def paper_with(stage2: str, tmp_path=None, files: dict | None = None):
    """The paper mission with stage 2's motion replaced; compiled (raises ScenarioError)."""
    text = PAPER.read_text()
    assert STAGE2 in text
    text = text.replace(STAGE2, stage2)
    base = tmp_path if tmp_path is not None else PAPER.parent
    for name, content in (files or {}).items():
        (base / name).write_text(content)
    return compile_mission(parse_scenario_bytes(text.encode(), base / "paper_variant.toml"))


def poly(m: int, knots, positions) -> str:
    return f"[stages.polynomial.m{m}]\nknots_s = {list(knots)}\npositions_deg = {list(positions)}\n"


def test_polynomials_in_absolute_angles_reproduce_stage_two():
    # after stage 1, module 6 is at -120 deg and module 7 at +120 deg
    plan = paper_with(poly(6, [0, 10], [-120, 0]) + poly(7, [0, 10], [120, 0]))
    ref = compile_mission(PAPER)
    assert plan.stages[1].lattice.cells_end == ref.stages[1].lattice.cells_end
    assert plan.stages[1].lattice.steps_end == ref.stages[1].lattice.steps_end
    assert plan.stages[1].moving == pytest.approx(ref.stages[1].moving, abs=1e-15)


@pytest.mark.parametrize("case", ["start", "end", "two forms", "locked", "unknown key", "too many knots"])
def test_polynomial_errors_name_the_field(case):
    text, field, message = {
        "start": (poly(6, [0, 10], [0, 120]) + poly(7, [0, 10], [120, 0]), r"stages\[1\]\.polynomial\.m6\.positions_deg\[0\]",
                  "joint m6 starts at 0 deg, but it is at -120 deg at the stage start (positions are absolute joint angles)"),
        "end": (poly(6, [0, 10], [-120, -20]) + poly(7, [0, 10], [120, 0]), r"stages\[1\]\.polynomial\.m6\.positions_deg\[1\]",
                "joint m6 ends the stage at -20 deg, 100 deg from its start at -120 deg; on the lattice a stage moves a "
                "joint by a multiple of 120 deg"),
        "two forms": ("motion = { m6 = 120, m7 = -120 }\n" + poly(6, [0, 10], [-120, 0]), r"stages\[1\]\.polynomial\.m6",
                      "joint m6 also moves in stages[1].motion.m6; a joint takes one motion form per stage"),
        "locked": (poly(10, [0, 10], [0, 120]), r"stages\[1\]\.polynomial\.m10", "module 10's joint is locked (stowed) in this stage"),
        "unknown key": ("[stages.polynomial.m6]\nknots_s = [0, 10]\npositions_deg = [-120, 0]\nvelocity_deg_s = [0, 0]\n",
                        r"stages\[1\]\.polynomial\.m6\.velocity_deg_s", "unknown field (did you mean 'velocities_deg_s'?)"),
        "too many knots": (poly(6, np.linspace(0, 10, 201).tolist(), np.linspace(-120, 0, 201).tolist()),
                           r"stages\[1\]\.polynomial\.m6\.knots_s", "201 knots; a polynomial table has at most 200"),
    }[case]
    with pytest.raises(ScenarioError) as info:
        paper_with(text)
    assert re.fullmatch(rf"{re.escape(str(PAPER.parent / 'paper_variant.toml'))}: {field}: {re.escape(message)}.*",
                        str(info.value)), str(info.value)


def test_csv_errors_name_the_file_row_and_column(tmp_path):
    csv = "t,m6_deg,m7_deg\n0,0,120\n10,120,0\n"
    with pytest.raises(ScenarioError) as info:
        paper_with('trajectory = "s2.csv"', tmp_path, {"s2.csv": csv})
    assert str(info.value) == (f"{tmp_path / 'paper_variant.toml'}: stages[1].trajectory: {tmp_path / 's2.csv'}: row 1, "
                               "column 'm6_deg': joint m6 starts at 0 deg, but it is at -120 deg at the stage start "
                               "(positions are absolute joint angles)")
    with pytest.raises(ScenarioError, match=r"stages\[1\]\.trajectory: .*nope\.csv: no such file$"):
        paper_with('trajectory = "nope.csv"', tmp_path)
    with pytest.raises(ScenarioError, match=r"stages\[1\]\.trajectory: .*s3\.csv: column 'm66_deg': unknown joint 'm66'"):
        paper_with('trajectory = "s3.csv"', tmp_path, {"s3.csv": "t,m66_deg\n0,0\n10,0\n"})
    with pytest.raises(ScenarioError, match=r"stages\[1\]\.trajectory: .*s2\.csv, column 'm6_deg': joint m6 also moves "
                                            r"in stages\[1\]\.motion\.m6"):
        paper_with('motion = { m6 = 120 }\ntrajectory = "s2.csv"', tmp_path, {"s2.csv": csv})
    good = paper_with('trajectory = "s2.csv"', tmp_path, {"s2.csv": "t,m6_deg,m7_deg\n0,-120,120\n5,-60,60\n10,0,0\n"})
    assert good.stages[1].lattice.steps_end[6] == 0 and good.stages[1].lattice.steps_end[7] == 0


def test_the_sweep_follows_the_path_not_the_end_angles():
    """Two polynomial paths of stage 2 with the same end angles: straight (accepted, as the
    trapezoids) and a detour of module 6 to -240 deg first (module 7 swings through the platform).
    Scaling the end angles, as a check without the path would, sees no difference."""
    straight = paper_with(poly(6, [0, 5, 10], [-120, -60, 0]) + poly(7, [0, 5, 10], [120, 60, 0]))
    assert straight.stages[1].lattice.min_distance_cells == pytest.approx(1.0)
    with pytest.raises(ScenarioError, match=r"stages\[1\]: module 7 sweeps through the platform during stage 2 \(0\.4\d+ s "
                                            r"after its start\)$"):
        paper_with(poly(6, [0, 5, 10], [-120, -240, 0]) + poly(7, [0, 5, 10], [120, 60, 0]))


def test_path_positions_are_the_joint_coordinates_of_the_run(tmp_path):
    """The plan's motion of a polynomial stage gives the table's absolute angles as q (the tree's
    joint offset plus the displacement): at the middle knot module 6 is at -60 deg."""
    plan = paper_with(poly(6, [0, 5, 10], [-120, -60, 0]) + poly(7, [0, 5, 10], [120, 60, 0]))
    stage = plan.stages[1]
    q, qd, _ = stage.motion.evaluate(stage.start + 5.0)
    i = stage.tree.joint_names.index("m6")
    assert math.degrees(stage.tree.joints[i].offset + q[i]) == pytest.approx(-60.0, abs=1e-12)
    assert qd[i] == pytest.approx(0.0, abs=1e-12)


def test_the_scenario_hash_covers_its_trajectory_files(tmp_path):
    a = paper_with('trajectory = "s2.csv"', tmp_path, {"s2.csv": "t,m6_deg,m7_deg\n0,-120,120\n5,-60,60\n10,0,0\n"})
    b = paper_with('trajectory = "s2.csv"', tmp_path, {"s2.csv": "t,m6_deg,m7_deg\n0,-120,120\n4,-60,60\n10,0,0\n"})
    assert a.checksum != b.checksum and len(a.checksum) == 16
    assert compile_mission(PAPER).checksum == hashlib.sha256(PAPER.read_bytes()).hexdigest()[:16]
