"""Files shipped inside the installed package, found from any working directory.

The ``scenarios`` package carries them as package data (``scenarios/*.toml``, ``scenarios/robots/``):
the paper mission, the tolerance files (the shipped scenarios' and the fuzz generator's), the example nightly configuration and the robot scenarios.
In a source checkout or an editable install they are the repository's own ``scenarios/`` files.
"""
from __future__ import annotations

import importlib.resources
from pathlib import Path


def shipped(*parts: str) -> Path:
    """The path of a shipped file, e.g. ``shipped("tolerances.toml")``."""
    return Path(str(importlib.resources.files("scenarios").joinpath(*parts)))


PAPER_MISSION = "paper_mission.toml"
TOLERANCES = "tolerances.toml"
FUZZ_TOLERANCES = "fuzz_tolerances.toml"  # msr-harness fuzz: the generated missions' envelope
NIGHTLY_CONFIG = "nightly.toml"
