"""The installed package carries the files it needs: the wheel holds the shipped scenarios, the
tolerance file, the nightly config and the dependency lock as package data."""
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(out), str(ROOT)], capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        pytest.skip(f"cannot build a wheel here: {proc.stderr.strip().splitlines()[-1:]}")
    (whl,) = out.glob("msr_harness-*.whl")
    return zipfile.ZipFile(whl)


def test_wheel_ships_the_default_files(wheel):
    names = set(wheel.namelist())
    for f in ("scenarios/__init__.py", "scenarios/paper_mission.toml", "scenarios/tolerances.toml",
              "scenarios/nightly.toml", "scenarios/robots/ur5_on_satellite.toml", "harness/resources.py",
              "harness/data/requirements.lock", "reports/templates/report.html.j2"):
        assert f in names, f
    assert not any(n.startswith("tests/") for n in names)
