"""The mission plan: compiled once, the one seam between the scenario and the engines."""
import subprocess

import numpy as np
import pytest

import harness.mission.plan as plan_module
from harness.cli import main
from harness.mission.plan import compile_mission, start_trees, stage_trees

from conftest import shortened_mission_text


@pytest.fixture
def counted(monkeypatch):
    calls = []
    real = plan_module.check_feasibility

    def counting(scenario, *a, **k):
        calls.append(scenario.path)
        return real(scenario, *a, **k)

    monkeypatch.setattr(plan_module, "check_feasibility", counting)
    return calls


@pytest.fixture(scope="module")
def short_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("plan") / "short.toml"
    p.write_text(shortened_mission_text(0.2, 0.05))
    return p


def test_one_feasibility_check_for_a_run_of_six_isolated_engines(counted, short_path, tmp_path, monkeypatch):
    commands = []
    real_popen = subprocess.Popen

    def recording(cmd, *a, **k):
        commands.append(list(cmd))
        return real_popen(cmd, *a, **k)

    monkeypatch.setattr(subprocess, "Popen", recording)
    assert main(["run", str(short_path), "--engines", "core", "--out", str(tmp_path / "run")]) == 0
    assert len(counted) == 1
    children = [c for c in commands if "harness.ops.isolation" in c]
    assert len(children) == 6
    for c in children:  # each child gets the pickled plan, never the scenario file
        assert "--plan" in c and str(short_path) not in " ".join(c)


def test_validate_checks_once(counted, short_path, capsys):
    assert main(["validate", str(short_path)]) == 0
    assert len(counted) == 1


def test_plan_stages_and_schema(short_path):
    plan = compile_mission(short_path)
    assert compile_mission(plan) is plan
    assert [s.number for s in plan.stages] == [1, 2, 3]
    assert [s.start for s in plan.stages] == pytest.approx([0.0, 0.2, 0.4]) and plan.duration == pytest.approx(0.6)
    assert plan.joints == tuple(f"m{k}" for k in range(1, 11))
    assert plan.columns[:4] == ["engine", "stage", "t", "side"]
    assert plan.columns[-30:] == ([f"q_m{k}_deg" for k in range(1, 11)] + [f"qd_m{k}_deg_s" for k in range(1, 11)]
                                  + [f"tau_m{k}" for k in range(1, 11)])
    # each stage's motion is in its tree's joint order; events rebuild the tree
    for s in plan.stages:
        assert s.motion.joint_names == tuple(s.tree.joint_names)
    assert plan.stages[0].transition is None and plan.stages[1].transition is not None
    assert plan.claims.max_base_attitude_deg == 0.32 and plan.path.is_absolute()
    # the export trees (zero at each stage start) equal the plan's trees for stages with events
    for a, b in zip(start_trees(plan), stage_trees(plan.source)):
        np.testing.assert_allclose([x.mass for x in a.bodies], [x.mass for x in b.bodies], rtol=0, atol=0)
