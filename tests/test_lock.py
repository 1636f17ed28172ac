"""The dependency lock: every requirement of pyproject.toml locked at a version its range allows,
and the comparison of the installed packages with the lock that runs and nightlies record."""
import tomllib

import pandas as pd
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from conftest import ROOT
from harness.ops.nightly import packages_line
from harness.results.lockfile import changed_packages, compare_with_lock, locked_versions

# the package an extra of a requirement adds, e.g. dask[distributed]
EXTRA_PACKAGES = {("dask", "distributed"): "distributed", ("psycopg", "binary"): "psycopg-binary"}
LOCK = (ROOT / "harness" / "data" / "requirements.lock").read_text()


def _requirements():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    groups = {"core": project["dependencies"], **project["optional-dependencies"]}
    return [(group, Requirement(r)) for group, reqs in groups.items() for r in reqs]


def test_every_requirement_of_every_extra_is_locked_within_its_range():
    locked = locked_versions(LOCK)
    problems = []
    for group, req in _requirements():
        if req.marker is not None and not req.marker.evaluate():
            continue
        name = canonicalize_name(req.name)
        if name not in locked:
            problems.append(f"{group}: {req} is not in the lock")
        elif not req.specifier.contains(locked[name], prereleases=True):
            problems.append(f"{group}: {req} does not allow the locked {locked[name]}")
        for extra in req.extras:
            brings = EXTRA_PACKAGES.get((name, extra))
            if brings is None:
                problems.append(f"{group}: {req}: what extra {extra!r} brings is not known to this test")
            elif brings not in locked:
                problems.append(f"{group}: {req}: {brings} (extra {extra!r}) is not in the lock")
    assert not problems, "\n".join(problems)


def test_the_lock_pins_exact_versions_only():
    pins = [line for line in LOCK.splitlines() if line and not line.startswith((" ", "#"))]
    assert len(pins) > 50
    assert all("==" in line and not any(op in line.split(";")[0] for op in (">", "<", "~", "!")) for line in pins), pins


def test_this_environment_is_the_locked_one_or_says_which_packages_differ():
    c = compare_with_lock()
    assert c.installed, "no package of the lock is installed"
    assert c.as_dict()["matches"] == (not c.differs)
    if c.differs:  # an unlocked install: the line names each package
        assert all(p in c.line() for p in c.differs)
    else:
        assert c.line() == f"all {len(c.installed)} installed packages of the lock match it"


def test_a_package_at_another_version_than_the_lock_is_named():
    numpy_line = next(line for line in LOCK.splitlines() if line.startswith("numpy==") and
                      (";" not in line or locked_versions(line)))
    edited = LOCK.replace(numpy_line, "numpy==0.0.1")
    c = compare_with_lock(edited)
    assert not c.matches and set(c.differs) == {"numpy"}
    import numpy
    assert c.differs["numpy"] == (numpy.__version__, "0.0.1")
    assert c.line() == f"differ from the lock: numpy {numpy.__version__} (locked 0.0.1)"
    assert c.as_dict()["differs"] == {"numpy": {"installed": numpy.__version__, "locked": "0.0.1"}}


def test_markers_of_other_pythons_and_platforms_are_left_out():
    text = "a==1 ; python_full_version < '3.0'\na==2 ; python_full_version >= '3.0'\nb==3 ; sys_platform == 'nonexistent'\n"
    assert locked_versions(text) == {"a": "2"}


def test_changed_packages_names_changes_and_disappearances_not_newly_recorded_ones():
    before = {"mujoco": "4.0.1", "numpy": "2.4.6", "drake": "1.51.1"}
    after = {"mujoco": "4.1.0", "numpy": "2.4.6", "numba": "0.68.1", "pin": "4.1.0"}
    assert changed_packages(before, after, always=("pin",)) == {
        "drake": ("1.51.1", None), "mujoco": ("4.0.1", "4.1.0"), "pin": (None, "4.1.0")}


def test_nightly_packages_line_against_the_previous_run():
    now = {"mujoco": "4.2.0", "numpy": "2.4.6"}
    first = packages_line(now, pd.DataFrame(columns=["run_id", "packages"]))
    assert first.endswith("; no previous run in the history")
    runs = pd.DataFrame([{"run_id": "r1", "packages": {"mujoco": "4.2.0", "numpy": "2.4.6"}},
                         {"run_id": "r2", "packages": {"mujoco": "4.1.0", "numpy": "2.4.6"}}])
    assert packages_line(now, runs).endswith("; since run r2: mujoco 4.1.0 -> 4.2.0")
    assert packages_line(now, runs.iloc[:1]).endswith("; since run r1: none changed")


def test_packaging_tools_of_the_environment_are_not_compared():
    c = compare_with_lock("setuptools==0.0.1\nwheel==0.0.1\npip==0.0.1\nnumpy==0.0.1\n")
    assert set(c.locked) == {"numpy"} and set(c.differs) == {"numpy"}
