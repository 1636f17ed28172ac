"""Files shipped inside the installed package, found from any working directory.

The ``scenarios`` package carries them as package data (``scenarios/*.toml``, ``scenarios/robots/``):
the paper mission, the tolerance files (the shipped scenarios' and the fuzz generator's), the example nightly configuration and the robot scenarios.
In a source checkout or an editable install they are the repository's own ``scenarios/`` files.
"""
from __future__ import annotations

import importlib.resources
import os
from pathlib import Path


def shipped(*parts: str) -> Path:
    """The path of a shipped file, e.g. ``shipped("tolerances.toml")``."""
    return Path(str(importlib.resources.files("scenarios").joinpath(*parts)))


PAPER_MISSION = "paper_mission.toml"
TOLERANCES = "tolerances.toml"
FUZZ_TOLERANCES = "fuzz_tolerances.toml"  # msr-harness fuzz: the generated missions' envelope
NIGHTLY_CONFIG = "nightly.toml"


SCENARIO_SUFFIX = ".toml"
NOT_FOUND = "no such file, nor a shipped scenario of that name (msr-harness scenarios lists them)"


def _is_scenario(path: Path) -> bool:
    import tomllib

    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False
    return isinstance(data.get("scenario"), dict) and "stages" in data


def shipped_scenarios() -> dict[str, Path]:
    """The shipped scenarios by name (``paper_mission``, ``robots/ur5_on_satellite``), sorted."""
    root = shipped()
    found = {}
    for path in sorted(root.rglob(f"*{SCENARIO_SUFFIX}")):
        if _is_scenario(path):
            found[path.relative_to(root).with_suffix("").as_posix()] = path
    return found


def scenario_path(source) -> Path:
    """The file a scenario argument names: an existing path as given, otherwise a shipped scenario
    by name, with or without ``.toml`` (``paper_mission``, ``robots/ur5_on_satellite``).  A name that
    is neither comes back unchanged, for the reader to report."""
    path = Path(source)
    if os.path.lexists(path) or path.is_absolute():  # lexists: False, not an error, for a name too long
        return path
    name = path.as_posix()
    name = name[: -len(SCENARIO_SUFFIX)] if name.endswith(SCENARIO_SUFFIX) else name
    if name.startswith("scenarios/"):  # the repository's own spelling, e.g. scenarios/paper_mission.toml
        name = name[len("scenarios/"):]
    if ".." in name.split("/"):
        return path
    candidate = shipped(*f"{name}{SCENARIO_SUFFIX}".split("/"))
    return candidate if os.path.isfile(candidate) and _is_scenario(candidate) else path
