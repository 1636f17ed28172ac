"""The dependency lock shipped with the package, and how the installed packages compare with it.

``harness/data/requirements.lock`` holds the exact versions of every dependency of the core install
and of every extra, resolved together by ``scripts/lock`` (uv) from pyproject.toml's ranges.  The
README's installs use it as a pip constraints file, so a fresh machine gets the versions CI tested.
Each run records, per installed package of the lock, whether its version is the locked one.
"""
from __future__ import annotations

import importlib.resources
import re
from dataclasses import dataclass
from importlib import metadata

from packaging.markers import Marker
from packaging.utils import canonicalize_name

LOCK_FILE = "data/requirements.lock"  # inside the harness package
#: packaging tools a virtual environment brings itself (the test extra locks setuptools and wheel to
#: build wheels in the tests); they take no part in a run, so they are not compared with the lock
NOT_COMPARED = frozenset({"pip", "setuptools", "wheel"})
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)\s*(?:;\s*(.+?))?\s*$")


def lock_text() -> str:
    return importlib.resources.files("harness").joinpath(LOCK_FILE).read_text(encoding="utf-8")


def locked_versions(text: str | None = None) -> dict[str, str]:
    """Package (canonical name) -> locked version for this interpreter and platform (the lock's
    environment markers evaluated here)."""
    out: dict[str, str] = {}
    for line in (lock_text() if text is None else text).splitlines():
        m = _PIN.match(line.strip())
        if not m:
            continue
        name, version, marker = m.groups()
        if marker and not Marker(marker).evaluate():
            continue
        out[canonicalize_name(name)] = version
    return out


def installed_version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


@dataclass(frozen=True)
class LockComparison:
    """The installed packages of the lock against their locked versions."""

    locked: dict  # package -> locked version (for this environment)
    installed: dict  # package -> installed version, for the locked packages that are installed
    differs: dict  # package -> (installed, locked), where they differ

    @property
    def matches(self) -> bool:
        return not self.differs

    def as_dict(self) -> dict:
        return {"file": f"harness/{LOCK_FILE}", "matches": self.matches,
                "checked": len(self.installed),
                "differs": {p: {"installed": i, "locked": lk} for p, (i, lk) in self.differs.items()}}

    def line(self) -> str:
        """One line: the packages that differ from the lock, or that all match."""
        if self.matches:
            return f"all {len(self.installed)} installed packages of the lock match it"
        return "differ from the lock: " + ", ".join(f"{p} {i} (locked {lk})" for p, (i, lk) in self.differs.items())


def compare_with_lock(text: str | None = None) -> LockComparison:
    locked = {p: v for p, v in locked_versions(text).items() if p not in NOT_COMPARED}
    installed = {}
    for name in locked:
        v = installed_version(name)
        if v is not None:
            installed[name] = v
    differs = {p: (v, locked[p]) for p, v in sorted(installed.items()) if v != locked[p]}
    return LockComparison(locked, installed, differs)


def changed_packages(before: dict, after: dict, always=()) -> dict:
    """Package -> (before, after) for the packages of ``before`` whose version changed or that
    disappeared, and those of ``always`` that changed or appeared, between two ``{package:
    version}`` records (absent: None).  A package only ``after`` records may just not have been
    recorded before, so it counts only when named in ``always``."""
    names = sorted(set(before) | (set(after) & set(always)))
    return {p: (before.get(p), after.get(p)) for p in names if before.get(p) != after.get(p)}
