"""Robot scenarios: a URDF robot as a mission source ([robot], joint-named motions), compiled into the
same mission plan the engines run, and bad robot input refused with one line."""
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.errors import ScenarioError
from harness.mission.plan import compile_mission
from harness.mission.robot_scenario import RobotScenario
from harness.mission.scenario import parse_scenario_bytes
from harness.mission.tables import ROBOT_TABLE_FIELDS
from harness.mission.tables.robot import robot_data_dir
from harness.sim.runner import run_engine

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = sorted((ROOT / "scenarios" / "robots").glob("*.toml"))
needs_robots = pytest.mark.skipif(robot_data_dir() is None, reason="example-robot-data is not installed")

ARM_URDF = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"><inertial><mass value="10"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="upper"><inertial><origin xyz="0.25 0 0"/><mass value="2"/>
    <inertia ixx="0.01" iyy="0.05" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="slider"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><origin xyz="0 0 0.5"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="2" effort="10"/></joint>
  <joint name="extend" type="prismatic"><parent link="upper"/><child link="slider"/><origin xyz="0.5 0 0"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.3" velocity="1" effort="10"/></joint>
</robot>
"""


def robot_file(tmp_path, body: str, urdf: str = ARM_URDF) -> Path:
    (tmp_path / "arm.urdf").write_text(urdf)
    p = tmp_path / "arm.toml"
    p.write_text(textwrap.dedent("""\
        [scenario]
        name = "arm"
        dt = 0.001
        [robot]
        urdf = "arm.urdf"
        """) + textwrap.dedent(body))
    return p


STAGE = """
[[stages]]
duration = 1.0
accel_time = 0.25
motion = { shoulder = 30 }
motion_m = { extend = 0.1 }
"""


def test_a_small_robot_compiles_and_conserves_momentum(tmp_path):
    p = robot_file(tmp_path, "[initial]\npositions = { extend = 0.05 }\n" + STAGE)
    plan = compile_mission(p)
    assert isinstance(plan.source, RobotScenario) and plan.joints == ("shoulder", "extend")
    assert plan.prismatic == {"extend"} and "q_extend_m" in plan.columns and "q_shoulder_deg" in plan.columns
    assert plan.state.q.tolist() == [0.0, 0.05] and plan.stages[0].transition is None
    run = run_engine(plan, "reference")
    assert run.status == "ok", run.message
    q = run.frame()
    assert q["q_extend_m"].iloc[0] == pytest.approx(0.05) and q["q_extend_m"].iloc[-1] == pytest.approx(0.15)
    assert q["q_shoulder_deg"].iloc[-1] == pytest.approx(30.0)
    assert q["linear_momentum_drift_rel"].max() < 1e-12 and q["angular_momentum_drift_rel"].max() < 1e-12
    assert q["base_attitude_deg"].max() > 0.1  # the base reacts


def test_every_robot_field_is_accepted_and_others_refused(tmp_path):
    (tmp_path / "meshes").mkdir()
    body = """
        [robot]
        package_dirs = ["meshes"]
        platform = { mass = 50.0, size = [0.4, 0.4, 0.4], mount = [0.0, 0.0, 0.2], mount_rpy = [0.0, 0.0, 0.1] }
        [initial]
        positions = { extend = 0.05 }
        positions_deg = { shoulder = 10 }
        base_velocity = [0.0, 0.0, 0.0]
        base_angular_velocity = [0.0, 0.0, 0.0]
        [[stages]]
        name = "one"
        duration = 1.0
        accel_time = 0.2
        motion = { shoulder = 20 }
        motion_m = { extend = 0.1 }
        [[stages]]
        duration = 1.0
        trajectory = "t.csv"
        [stages.polynomial.shoulder]
        knots_s = [0.0, 1.0]
        positions_deg = [30.0, 0.0]
        [claims]
        max_base_attitude_deg = 90.0
    """
    (tmp_path / "t.csv").write_text("t,extend\n0,0.15\n1,0.05\n")
    p = tmp_path / "full.toml"
    text = '[scenario]\nname = "full"\n' + textwrap.dedent(body).replace("[robot]\n", '[robot]\nurdf = "arm.urdf"\n')
    (tmp_path / "arm.urdf").write_text(ARM_URDF)
    p.write_text(text)
    plan = compile_mission(p)
    assert plan.source.robot.platform["mount_rpy"] == [0.0, 0.0, 0.1] and plan.tree.total_mass == pytest.approx(63.0)
    assert math.degrees(plan.state.q[0]) == pytest.approx(10.0)
    import tomllib
    d = tomllib.loads(text)
    present = {"robot: top level": set(d), "robot: [robot]": set(d["robot"]),
               "robot: robot.platform": set(d["robot"]["platform"]), "robot: [initial]": set(d["initial"]),
               "robot: [[stages]]": {k for s in d["stages"] for k in s}}
    for table, fields in ROBOT_TABLE_FIELDS.items():
        assert present[table] == set(fields), (table, set(fields) ^ present[table])
    q = robot_file(tmp_path, STAGE)
    q.write_text(q.read_text().replace('urdf = "arm.urdf"\n', 'urdf = "arm.urdf"\nurdff = 1\n'))
    with pytest.raises(ScenarioError, match=r"robot.urdff: unknown field \(did you mean 'urdf'\?\)"):
        compile_mission(q)
    q = robot_file(tmp_path, "[initial]\nposition = {}\n" + STAGE)
    with pytest.raises(ScenarioError, match="initial.position: unknown field"):
        compile_mission(q)


@pytest.mark.parametrize("body, urdf, field, words", [
    (STAGE.replace("shoulder = 30", "shouldr = 30"), ARM_URDF, "stages[0].motion.shouldr", "did you mean 'shoulder'"),
    (STAGE.replace("motion_m = { extend = 0.1 }", "motion = { extend = 10 }").replace("motion = { shoulder = 30 }\n", ""),
     ARM_URDF, "stages[0].motion.extend", "a prismatic joint"),
    ("[[stages]]\nduration = 1.0\ntrajectory = 'x.csv'\n", ARM_URDF, "stages[0].trajectory", "x.csv"),
    ("[[stages]]\nduration = 1.0\n[stages.polynomial.shoulder]\nknots_s = [0, 1]\npositions_deg = [5, 10]\n", ARM_URDF,
     "stages[0].polynomial.shoulder.positions_deg[0]", "starts at 5 deg"),
    (STAGE, ARM_URDF.replace('<mass value="2"/>', '<mass value="-2"/>'), "robot.urdf", "upper"),
    (STAGE, ARM_URDF.replace('ixx="0.01" iyy="0.05" izz="0.05"', 'ixx="0.01" iyy="0.05" izz="0.5"'), "robot.urdf",
     "upper"),
    (STAGE, ARM_URDF.replace("</robot>", ""), "robot.urdf", "XML"),
    (STAGE, ARM_URDF.replace('type="prismatic"', 'type="floating"'), "robot.urdf", "floating"),
])
def test_bad_robot_input_is_one_line(tmp_path, capsys, body, urdf, field, words):
    p = robot_file(tmp_path, body, urdf)
    assert main(["validate", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {p}: {field}") and words in err and err.count("\n") == 1, err


def test_csv_times_must_increase_and_cover_the_stage(tmp_path, capsys):
    for rows, words in (("0,0\n0.5,0.1\n0.4,0.2\n1,0.3\n", "increase strictly"), ("0,0\n0.5,0.1\n", "before the stage ends")):
        (tmp_path / "t.csv").write_text("t,extend\n" + rows)
        p = robot_file(tmp_path, "[[stages]]\nduration = 1.0\ntrajectory = 't.csv'\n")
        assert main(["validate", str(p)]) == 2
        err = capsys.readouterr().err
        assert "stages[0].trajectory" in err and words in err and err.count("\n") == 1, err


def test_joint_limits_are_warnings(tmp_path):
    p = robot_file(tmp_path, STAGE.replace("shoulder = 30", "shoulder = 90"))
    plan = compile_mission(p)
    assert any("shoulder" in w and "URDF limits" in w for w in plan.warnings)
    assert plan.description["warnings"] == list(plan.warnings)


def test_missing_urdf(tmp_path, capsys):
    p = tmp_path / "r.toml"
    p.write_text('[scenario]\nname = "r"\n[robot]\nurdf = "none.urdf"\n' + STAGE)
    assert main(["validate", str(p)]) == 2
    err = capsys.readouterr().err
    assert "robot.urdf" in err and "none.urdf: no such file" in err


@needs_robots
@pytest.mark.parametrize("path", ROBOTS, ids=lambda p: p.stem)
def test_the_shipped_robot_scenarios_compile(path):
    plan = compile_mission(path)
    assert plan.source.robot.info.robot_name and len(plan.joints) >= 2
    moved = {j for s in plan.stages for j in s.moving}
    assert moved == set(plan.joints)  # every joint moves
    assert not [w for w in plan.warnings if "limit" in w]  # the motions stay inside the URDF limits


@needs_robots
def test_ur5_engines_agree_with_the_reference_on_a_short_motion(tmp_path):
    text = (ROOT / "scenarios" / "robots" / "ur5_on_satellite.toml").read_text()
    text = text.replace("duration = 10.0", "duration = 1.0").replace("knots_s = [0.0, 5.0, 10.0]", "knots_s = [0.0, 0.5, 1.0]")
    text = text.replace("knots_s = [0.0, 10.0]", "knots_s = [0.0, 1.0]").replace("accel_time = 1.0", "accel_time = 0.25")
    text = text.replace("velocities_deg_s = [0.0, 13.5, 0.0]", "velocities_deg_s = [0.0, 135.0, 0.0]")
    p = tmp_path / "ur5.toml"
    p.write_text(text)
    plan = compile_mission(parse_scenario_bytes(text.encode(), ROOT / "scenarios" / "robots" / "ur5.toml"))
    ref = run_engine(plan, "reference")
    for engine in ("rw", "pinocchio"):
        run = run_engine(plan, engine)
        assert run.status == "ok", run.message
        qa = np.stack([run.columns[f"base_q{a}"] for a in "wxyz"], axis=1)
        qb = np.stack([ref.columns[f"base_q{a}"] for a in "wxyz"], axis=1)
        from harness.model.metrics import orientation_difference_deg
        assert orientation_difference_deg(qa, qb).max() < 1e-6, engine
