"""The shipped scenarios by name from any directory, ``msr-harness scenarios`` and ``--version``.

The commands run in a temporary directory outside the checkout, so they use the installed package
(its package data), as a user's shell does.
"""
import subprocess
import sys
from importlib import metadata

import pytest

from conftest import PAPER
from harness.resources import scenario_path, shipped_scenarios


def run_elsewhere(cwd, *args):
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=600)


def test_shipped_scenarios_are_the_scenario_files_of_the_package():
    found = shipped_scenarios()
    assert {"paper_mission", "robots/ur5_on_satellite", "robots/panda_on_satellite"} <= set(found)
    # tolerances and the nightly configuration are shipped files, not scenarios
    assert not {"tolerances", "fuzz_tolerances", "nightly"} & set(found)
    assert all(p.is_file() and p.suffix == ".toml" for p in found.values())


def test_a_name_resolves_to_the_shipped_file_and_an_existing_path_wins(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = shipped_scenarios()["paper_mission"]
    for spelling in ("paper_mission", "paper_mission.toml", "scenarios/paper_mission.toml"):
        assert scenario_path(spelling) == shipped
    assert scenario_path("robots/ur5_on_satellite") == shipped_scenarios()["robots/ur5_on_satellite"]
    (tmp_path / "paper_mission.toml").write_text(PAPER.read_text())
    assert scenario_path("paper_mission.toml").resolve() == (tmp_path / "paper_mission.toml").resolve()
    # neither a file nor a shipped scenario (nor a way out of the package): unchanged, for the reader to report
    for name in ("no_such_mission", "../pyproject", "tolerances"):
        assert str(scenario_path(name)) == name


def test_scenarios_command_lists_every_shipped_scenario_once(tmp_path):
    r = run_elsewhere(tmp_path, "scenarios")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    names = [line.split()[0] for line in lines]
    assert names == sorted(shipped_scenarios()) and len(set(names)) == len(names)
    paper = next(line for line in lines if line.startswith("paper_mission "))
    assert "lattice" in paper and "3 stage(s)" in paper
    assert "robot" in next(line for line in lines if line.startswith("robots/ur5_on_satellite "))


def test_validate_finds_shipped_scenarios_by_name_from_another_directory(tmp_path):
    r = run_elsewhere(tmp_path, "validate", "paper_mission", "--json")
    assert r.returncode == 0, r.stderr
    assert '"paper_mission"' in r.stdout
    r = run_elsewhere(tmp_path, "validate", "robots/ur5_on_satellite")
    assert r.returncode == 0, r.stderr
    assert "shoulder_pan_joint" in r.stdout


def test_an_unknown_name_is_one_input_error(tmp_path):
    r = run_elsewhere(tmp_path, "run", "no_such_mission", "--engines", "rw", "--out", "out")
    assert r.returncode == 2
    assert r.stderr.strip() == ("error: no_such_mission: file: no such file, nor a shipped scenario of that name "
                                "(msr-harness scenarios lists them)")
    assert not (tmp_path / "out").exists()


def test_run_by_name_from_another_directory_writes_the_run(tmp_path):
    r = run_elsewhere(tmp_path, "run", "paper_mission", "--engines", "rw", "--out", "out")
    assert r.returncode == 0, r.stderr
    assert {"summary.csv", "timeseries.csv", "poses.parquet", "run.json", "index.html"} <= {
        p.name for p in (tmp_path / "out").iterdir()}


def test_version_prints_the_installed_version(tmp_path):
    r = run_elsewhere(tmp_path, "--version")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[:2] == ["msr-harness", metadata.version("msr-harness")]


def test_scenarios_takes_no_argument(tmp_path):
    r = run_elsewhere(tmp_path, "scenarios", "extra")
    assert r.returncode == 2 and "unrecognized arguments: extra" in r.stderr


def test_a_nightly_config_names_shipped_scenarios(tmp_path):
    from harness.ops.nightly import ConfigError, load_config

    cfg = tmp_path / "nightly.toml"
    cfg.write_text('[nightly]\nscenarios = ["paper_mission", "robots/ur5_on_satellite"]\nengines = ["rw"]\n')
    config = load_config(cfg)
    found = shipped_scenarios()
    assert list(config.scenarios) == [found["paper_mission"], found["robots/ur5_on_satellite"]]
    cfg.write_text('[nightly]\nscenarios = ["no_such_mission"]\nengines = ["rw"]\n')
    with pytest.raises(ConfigError, match=r"nightly\.scenarios\[0\]: .*no_such_mission: no such file, nor a shipped"):
        load_config(cfg)


def test_scenarios_names_the_extra_a_robot_scenario_needs(monkeypatch, capsys):
    import harness.mission.tables.robot as robot
    from harness.cli import main

    needs = "(needs the robots extra: pip install 'msr-harness[robots]')"
    monkeypatch.setattr(robot, "robot_data_dir", lambda: None)
    assert main(["scenarios"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert all(line.endswith(needs) for line in lines if line.startswith("robots/ur5_on_satellite "))
    assert not next(line for line in lines if line.startswith("paper_mission ")).endswith(needs)
    monkeypatch.undo()
    if robot.robot_data_dir() is not None:
        assert main(["scenarios"]) == 0
        assert needs not in capsys.readouterr().out
