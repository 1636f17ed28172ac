"""Every kind of bad input: one line 'error: FILE: field: ...', exit 2, no traceback, no output file."""
import re
import subprocess
import sys

import pytest

from conftest import PAPER


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def variant(tmp_path, old: str, new: str, count: int = 1) -> str:
    text = PAPER.read_text()
    assert old in text, old
    p = tmp_path / "bad.toml"
    p.write_text(text.replace(old, new, count))
    return str(p)


CASES = {
    "malformed toml": ("[platform]\nmass = 800.0", "[platform]\nmass = = 800.0", "toml", "malformed TOML"),
    "missing field": ("size = [1.2, 1.2, 1.2]          # m", "# no size", "platform.size", "missing required field"),
    "unknown field": ("mass = 800.0                    # kg, from the paper", "mass = 800.0\ncolour = \"red\"", "platform.colour", "unknown field"),
    "unknown module in motion": ("motion = { m3 = 240,", "motion = { m12 = 240, m3 = 240,", r"stages\[0\]\.motion\.m12", "unknown module 12"),
    "unknown module in port": ('b = "m2.active.+y", twist = 1', 'b = "m11.active.+y", twist = 1', r"initial\.docks\[1\]\.b", "unknown module 11"),
    "face not adjacent": ('{ action = "dock", a = "m1.active.+x", b = "m6.active.+x" }',
                          '{ action = "dock", a = "m1.active.+z", b = "m6.active.+x" }', r"stages\[1\]\.events\[1\]", "not adjacent"),
    "face already in use": ('{ a = "m2.passive.-y", b = "m3.active.+y", twist = 2 },',
                            '{ a = "m2.passive.-y", b = "m3.active.+y", twist = 2 },\n  { a = "m2.passive.-y", b = "m4.active.+x" },',
                            r"initial\.docks\[3\]\.a", "already in use"),
    "wrong face for half": ('b = "m2.active.+y", twist = 1', 'b = "m2.active.-y", twist = 1', r"initial\.docks\[1\]\.b", "active half has faces"),
    "overlapping modules": ('{ a = "m4.passive.-y", b = "m5.active.+y", twist = 0 },', '{ a = "m4.passive.-y", b = "m5.active.+y", twist = 0 },', "", ""),
    "negative mass": ("mass = 1.5            # kg per module", "mass = -1.5 # kg per module", "module.mass", "must be positive"),
    "nan mass": ("mass = 800.0                    # kg, from the paper", "mass = nan", "platform.mass", "must be finite"),
    "zero duration": ("duration = 10.0", "duration = 0.0", r"stages\[0\]\.duration", "must be positive"),
    "acceleration too long": ("accel_time = 0.5", "accel_time = 6.0", r"stages\[0\]\.accel_time", "longer than half"),
    "off-lattice angle": ("motion = { m3 = 240,", "motion = { m3 = 200,", r"stages\[0\]\.motion\.m3", "not a multiple of 120"),
    "sweep through platform": ("motion = { m6 = 120, m7 = -120 }", "motion = { m6 = -120, m7 = -120 }", r"stages\[1\]\.motion", "platform"),
    "undock not docked": ('{ action = "undock", a = "m5.passive.-y", b = "m6.active.+y" },',
                          '{ action = "undock", a = "m5.passive.-y", b = "m7.active.+y" },', r"stages\[1\]\.events\[0\]", "are not docked"),
}
del CASES["overlapping modules"]  # covered separately below (needs a different chain)


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_scenario_gives_one_line_error(tmp_path, name):
    old, new, field, message = CASES[name]
    path = variant(tmp_path, old, new)
    commands = [["validate", path]]
    if name in ("malformed toml", "face not adjacent", "negative mass"):  # the same loader serves every command
        commands += [["export", path, "--stage", "1", "-o", str(tmp_path / "out.urdf")],
                     ["run", path, "--engines", "reference", "--out", str(tmp_path / "run")]]
    for cmd in commands:
        r = run_cli(*cmd, cwd=tmp_path)
        assert r.returncode == 2, (cmd, r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, r.stderr
        assert "Traceback" not in r.stderr
        assert re.match(rf"error: {re.escape(path)}: {field}: .*{message}", lines[0]), lines[0]
        assert not (tmp_path / "out.urdf").exists()
        assert not (tmp_path / "run").exists()
        assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_overlapping_modules_are_rejected(tmp_path):
    # move the cabin port under module 2: module 10 would be stowed in module 2's cell
    path = variant(tmp_path, 'cabin = { face = "+z", cell = [1, 4, 0] }', 'cabin = { face = "+z", cell = [0, -1, 0] }')
    r = run_cli("validate", path, cwd=tmp_path)
    assert r.returncode == 2
    assert re.match(rf"error: {re.escape(path)}: initial\.docks: modules \d+ and \d+ overlap in lattice cell", r.stderr.strip()), r.stderr


def test_missing_file_and_unknown_engine(tmp_path):
    r = run_cli("validate", str(tmp_path / "nope.toml"))
    assert r.returncode == 2 and r.stderr.startswith("error: ") and "cannot read" in r.stderr
    r = run_cli("run", str(PAPER), "--engines", "warp", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "unknown engine 'warp'" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_validate_prints_summary():
    r = run_cli("validate", str(PAPER))
    assert r.returncode == 0, r.stderr
    assert "L = (0 1 2 3 4 5 1 7 8 9)" in r.stdout
    assert "L = (0 1 2 3 4 5 1 7 8 9 10)" in r.stdout
    assert "total mass 815 kg" in r.stdout
