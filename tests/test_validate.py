"""``msr-harness validate [--json]``: the facts of the compiled plan per stage, and the dt limits
every runner checks (harness.mission.limits.check_dt)."""
import json

import numpy as np
import pytest
from conftest import PAPER

from harness.cli import main
from harness.errors import InputError
from harness.mission import feasibility
from harness.mission.limits import MAX_MISSION_STEPS, check_dt
from harness.mission.plan import compile_mission


def test_validate_json_gives_every_stage_end(capsys):
    assert main(["validate", str(PAPER), "--json"]) == 0
    facts = json.loads(capsys.readouterr().out)
    plan = compile_mission(PAPER)
    assert facts["name"] == "paper_mission" and facts["total_mass_kg"] == pytest.approx(815.0)
    assert [s["inboard_list"] for s in facts["stages"]] == [list(s.lattice.inboard_list) for s in plan.stages]
    s1, s2, s3 = facts["stages"]
    assert s2["inboard_list"] == [0, 1, 2, 3, 4, 5, 1, 7, 8, 9]
    assert s3["n_bodies"] == 11 and s3["n_hinges"] == 10 and s3["hinges"][-1] == {"joint": "m10", "parent": "B10", "child": "B11"}
    assert sorted(p for b in s2["bodies"] for p in b["parts"]) == sorted(
        ["platform"] + [f"m{m}.{h}" for m in range(1, 11) for h in ("active", "passive")])
    assert sum(b["mass_kg"] for b in s1["bodies"]) == pytest.approx(815.0)
    # stage 2 ends with modules 7, 8, 9 on the deck in cells (1,1,0), (1,2,0), (1,3,0) (paper_mission.toml)
    assert [s2["modules_end"][f"m{m}"]["cell"] for m in (7, 8, 9)] == [[1, 1, 0], [1, 2, 0], [1, 3, 0]]
    for s, st in zip(facts["stages"], plan.stages):
        for m in range(1, 11):
            end = s["modules_end"][f"m{m}"]
            assert tuple(end["cell"]) == st.lattice.cells_end[m]
            assert tuple(tuple(r) for r in end["orientation"]) == st.lattice.orientations_end[m]
            assert end["joint_angle_deg"] == 120.0 * st.lattice.steps_end[m]
            R = np.array(end["orientation"])
            assert np.array_equal(R @ R.T, np.eye(3)) and round(np.linalg.det(R)) == 1
    assert s1["motion"]["m3"] == {"form": "trapezoid", "start_deg": 0.0, "end_deg": 240.0}
    assert s3["modules_end"]["m10"]["stowed"] is False and s1["modules_end"]["m10"]["stowed"] is True
    assert 0.9 < s1["closest_approach_cells"] <= 1.0


def test_validate_text_gives_cells_and_orientations(capsys):
    assert main(["validate", str(PAPER)]) == 0
    out = capsys.readouterr().out
    assert "L = (0 1 2 3 4 5 1 7 8 9 10)" in out and "total mass 815 kg" in out
    lines = out.splitlines()
    # module 1's active half lies with its +y face on the deck: -90 deg about x, in cell (0, 0, 0)
    m1 = [ln.split() for ln in lines if ln.strip().startswith("m1 ")]
    assert len(m1) == 3 and all(r[1:4] == ["(0,", "0,", "0)"] and r[5:] == ["-90", "about", "(1,0,0)"] for r in m1)
    assert sum("stowed" in ln for ln in lines if ln.strip().startswith("m10 ")) == 2  # stages 1 and 2
    assert sum(ln.strip().startswith("hinges: m1 B1->B2") for ln in lines) == 3


def test_validate_checks_feasibility_once(monkeypatch, capsys):
    calls = []
    real = feasibility.check_feasibility

    def counted(scenario, *a, **k):
        calls.append(scenario.name)
        return real(scenario, *a, **k)

    import harness.mission.plan as plan_module

    monkeypatch.setattr(plan_module, "check_feasibility", counted)
    assert main(["validate", str(PAPER), "--json"]) == 0
    assert calls == ["paper_mission"]
    capsys.readouterr()


def test_check_dt_uses_the_scenario_limits():
    plan = compile_mission(PAPER)  # 3 stages of 10 s, 100 Hz
    assert check_dt(plan, 1e-3, "--dt") == 1e-3
    assert check_dt(plan.source, 0.01, "--dt") == 0.01
    cases = {
        0.02: "--dt: 0.02 s is longer than the output interval 0.01 s (1 / output_rate_hz); dt must be at most the output interval",
        1e-300: "--dt: must be at least 1e-07 s, got 1e-300 s",
        0.0: "--dt: must be a positive finite number of seconds, got 0",
        float("nan"): "--dt: must be a positive finite number of seconds, got nan",
        1e-6: f"--dt: 30 s of mission at dt = 1e-06 s is 3e+07 engine steps; at most {MAX_MISSION_STEPS:.3g} are allowed "
              "(a larger dt or a shorter mission)",
    }
    for dt, message in cases.items():
        with pytest.raises(InputError) as info:
            check_dt(plan, dt, "--dt")
        assert str(info.value) == message
    # a run that samples at 10 Hz allows dt up to 0.1 s, but not beyond a stage
    assert check_dt(plan, 0.05, "--dt", output_rate_hz=10.0) == 0.05
    with pytest.raises(InputError, match=r"^--dt: 20 s is longer than stage 1 \(10 s\)"):
        check_dt(plan, 20.0, "--dt", output_rate_hz=0.01)
