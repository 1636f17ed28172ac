"""What the README documents runs: its Python API and pytest snippets, and the example test file
``examples/test_user_example.py``, each executed as a user would (in a directory of their own)."""
from __future__ import annotations

import os
import re
import subprocess
import sys

from conftest import ROOT, shortened_mission_text

pytest_plugins = ["pytester"]


def readme_python_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_the_readme_has_the_api_and_the_pytest_snippets():
    blocks = readme_python_blocks()
    assert len(blocks) == 2
    assert "run_scenario(" in blocks[0] and "def test_" in blocks[1]


def test_readme_api_snippet_runs(tmp_path):
    api = readme_python_blocks()[0]
    names = set(re.findall(r'run_scenario\("([^"]+)"', api))
    assert names == {"my_mission.toml"}
    (tmp_path / "my_mission.toml").write_text(shortened_mission_text(duration=1.0, accel=0.25))
    check = ("\nassert set(result.summary['engine']) == {'reference', 'rw', 'dart'}"
             "\nassert (result.summary[result.summary['stage'] == 'all']['status'] == 'ok').all()"
             "\nassert len(result.timeseries) > 0 and (result.out_dir / 'index.html').is_file()"
             "\nposes = result.poses('rw')\nassert len(poses) > 0\nprint('snippet ok')\n")
    r = subprocess.run([sys.executable, "-c", api + check], cwd=tmp_path, capture_output=True, text=True,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().endswith("snippet ok")
    assert (tmp_path / "out" / "mine" / "summary.csv").is_file()


def test_readme_pytest_snippet_passes_through_the_plugin(pytester):
    pytester.makepyfile(test_readme_snippet=readme_python_blocks()[1])
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-p", "no:xdist", "-q",
                                           "--msr-engines", "reference,rw")
    result.assert_outcomes(passed=1)


def test_the_example_test_file_passes(tmp_path):
    """The example, copied into a directory of the user's, on a shortened paper mission (its
    MSR_SCENARIO override) with three engines: every test passes, none is skipped."""
    (tmp_path / "mission.toml").write_text(shortened_mission_text(duration=1.0, accel=0.25))
    (tmp_path / "test_user_example.py").write_text((ROOT / "examples" / "test_user_example.py").read_text())
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "no:xdist", "-q", "-s",
                        "test_user_example.py", "--msr-engines", "reference,rw,pinocchio"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=900,
                       env={**os.environ, "MSR_SCENARIO": "mission.toml"})
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert re.match(r"4 passed", r.stdout.strip().splitlines()[-1]), r.stdout[-1500:]
    assert "report: " in r.stdout and "index.html" in r.stdout
