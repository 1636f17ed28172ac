import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_mission.toml"


def shortened_mission_text(duration: float = 2.0, accel: float = 0.5) -> str:
    """The paper mission with shorter stages (same events and angles), for fast tests."""
    text = PAPER.read_text()
    text = re.sub(r"^duration = 10\.0", f"duration = {duration}", text, flags=re.M)
    text = re.sub(r"^accel_time = 0\.5", f"accel_time = {accel}", text, flags=re.M)
    return text


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return PAPER


@pytest.fixture(scope="session")
def short_mission(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scenarios") / "short_mission.toml"
    p.write_text(shortened_mission_text())
    return p


@pytest.fixture(scope="session")
def paper():
    from harness.scenario import load_scenario

    return load_scenario(PAPER)


@pytest.fixture(scope="session")
def scenario(paper):
    """The paper mission scenario (alias used by the adapter tests)."""
    return paper


@pytest.fixture(scope="session")
def trees(paper):
    """The three paper stage trees (after each stage's events)."""
    from harness.mission import stage_trees

    return stage_trees(paper)
