"""Every kind of bad input: one line 'error: FILE: field: ...', exit 2, no traceback, no output file."""
import re
import subprocess
import sys
import time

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
    assert r.returncode == 2 and r.stderr.startswith("error: ") and "no such file, nor a shipped scenario" in r.stderr
    r = run_cli("run", str(PAPER), "--engines", "warp", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "unknown engine 'warp'" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_validate_prints_summary():
    r = run_cli("validate", str(PAPER))
    assert r.returncode == 0, r.stderr
    assert "L = (0 1 2 3 4 5 1 7 8 9)" in r.stdout
    assert "L = (0 1 2 3 4 5 1 7 8 9 10)" in r.stdout
    assert "total mass 815 kg" in r.stdout


# --- hostile input: every class refused early, on one line -----------------------------------------
# Each case: (text in the paper mission, its replacement, field, message), the replacement done
# once; or ([(text, replacement[, count]), ...], None, field, message).  One case per class of bad input: misspelt keys, wrong types, values out of bounds that
# would make the work unbounded, unsafe names, malformed structure.
STAGE1 = 'motion = { m3 = 240, m4 = 120, m6 = -120, m7 = 120 }'
HOSTILE = {
    # unknown keys are named before missing required fields
    "misspelt key": ("duration = 10.0", "duraton = 10.0", r"stages\[0\]\.duraton",
                     r"unknown field \(did you mean 'duration'\?\)$"),
    "misspelt table": ("[platform]\nmass", "[platfrom]\nmass", "platfrom", r"unknown field \(did you mean 'platform'\?\)$"),
    # types
    "events not a list": (STAGE1, STAGE1 + "\nevents = 5", r"stages\[0\]\.events", "expected an array of event tables, got 5$"),
    "boolean module id": ("stowed = [10]", "stowed = [true]", r"initial\.stowed\[0\]", "expected a module number in 1..10, got True$"),
    "superscript digit key": ("motion = { m3 = 240,", 'motion = { "m\u00b2" = 240,', r'stages\[0\]\.motion\."m\u00b2"',
                              r"expected a module joint name m<k> \(k in ASCII digits\) \(did you mean 'm2'\?\)$"),
    "full-width digit key": ("motion = { m3 = 240,", 'motion = { "m\uff13" = 240,', r'stages\[0\]\.motion\."m\uff13"',
                             r"expected a module joint name m<k> \(k in ASCII digits\) \(did you mean 'm3'\?\)$"),
    "full-width digit port": ('b = "m2.active.+y", twist = 1', 'b = "m\uff12.active.+y", twist = 1', r"initial\.docks\[1\]\.b",
                              "malformed port"),
    "deep nesting": ("stowed = [10]", "stowed = " + "[" * 5000 + "]" * 5000, "toml", "nested too deeply$"),
    "huge integer": ("count = 10 ", "count = 1" + "0" * 5000 + " ", "toml", "an integer of more than 4300 digits$"),
    "non-string name": ('name = "paper_mission"', "name = 5", r"scenario\.name", "expected a string, got 5$"),
    "non-string stage name": ('name = "stage 1: joint rotations"', "name = 7", r"stages\[0\]\.name", "expected a string, got 7$"),
    "newline in a key": ("[platform]\nmass", '[platform]\n"a\\nb" = 1\nmass', r'platform\."a\\nb"', "unknown field"),
    "line separator in a key": ("[platform]\nmass", '[platform]\n"a\\u2028b" = 1\nmass', r'platform\."a\\u2028b"', "unknown field"),
    "table for a number": ("duration = 10.0", "duration = { s = 10 }", r"stages\[0\]\.duration", "expected a number, got"),
    # bounds that keep the work bounded
    "module count": ("count = 10 ", "count = 1000000000000 ", r"modules\.count", r"expected a module count in 1 \.\. 1000, got 1000000000000$"),
    "dt above the output interval": ("dt = 0.001", "dt = 100", r"scenario\.dt",
                                     "100 s is longer than the output interval 0.01 s"),
    "tiny dt": ("dt = 0.001", "dt = 1e-300", r"scenario\.dt", "must be at least 1e-07 s, got 1e-300 s$"),
    "dt above a stage": ([("dt = 0.001", "dt = 0.008"), ("duration = 10.0\naccel_time = 0.5", "duration = 0.005\naccel_time = 0.001")],
                         None, r"scenario\.dt", r"0\.008 s is longer than stage 1 \(0\.005 s\)"),
    "too many steps": ("duration = 10.0", "duration = 1e5", r"scenario\.dt", r"engine steps; at most 2e\+07 are allowed"),
    "huge duration": ("duration = 10.0", "duration = 1e300", r"stages\[0\]\.duration", r"must lie in 0\.001 \.\. 1e\+06 s, got 1e\+300$"),
    "output rate": ("output_rate_hz = 100.0", "output_rate_hz = 1e9", r"scenario\.output_rate_hz",
                    r"must lie in 0\.1 \.\. 10000 Hz, got 1e\+09$"),
    "too many samples": ([("output_rate_hz = 100.0\ndt = 0.001", "output_rate_hz = 10000.0\ndt = 0.0001"),
                          ("duration = 10.0", "duration = 50.0", 3)], None, r"scenario\.output_rate_hz",
                         r"150 s of mission at 10000 Hz is 1\.5e\+06 output samples; at most 1e\+06 are allowed"),
    "huge edge": ("edge = 0.15 ", "edge = 1e200 ", r"module\.edge", r"must lie in 0\.001 \.\. 1000 m, got 1e\+200$"),
    "huge mass": ("mass = 800.0                    # kg", "mass = 1e308 # kg", r"platform\.mass", r"must lie in 0\.001 \.\. 1e\+07 kg, got 1e\+308$"),
    "infinite size": ("size = [1.2, 1.2, 1.2]", "size = [1.2, inf, 1.2]", r"platform\.size\[1\]", "must be finite, got inf$"),
    "huge rotation": ("motion = { m3 = 240,", "motion = { m3 = 1e12,", r"stages\[0\]\.motion\.m3", r"must lie in -3600 \.\. 3600 deg"),
    # unsafe names (the name becomes a directory)
    "path in name": ('name = "paper_mission"', 'name = "../x"', r"scenario\.name", "is not a safe name"),
    "separator in name": ('name = "paper_mission"', 'name = "a/b"', r"scenario\.name", "is not a safe name"),
    "control character in name": ('name = "paper_mission"', 'name = "a\\u0007b"', r"scenario\.name", "is not a safe name"),
    "empty name": ('name = "paper_mission"', 'name = ""', r"scenario\.name", "must not be empty$"),
    "long name": ('name = "paper_mission"', 'name = "' + "a" * 101 + '"', r"scenario\.name", r"longer than 100 characters \(101\)$"),
    # a docking that does not fit names the faces that would
    "dock names the fitting face": ('{ action = "dock", a = "m1.active.+x", b = "m6.active.+x" }',
                                    '{ action = "dock", a = "m1.active.+x", b = "m6.active.+y" }', r"stages\[1\]\.events\[1\]",
                                    "faces m1.active.+x and m6.active.+y are not adjacent and opposed; faces of m6 adjacent to "
                                    "and opposite m1.active.+x: m6.active.+x$"),
    "dock names where the module is": ('{ action = "dock", a = "m1.active.+x", b = "m6.active.+x" }',
                                       '{ action = "dock", a = "m1.active.+x", b = "m8.active.+y" }', r"stages\[1\]\.events\[1\]",
                                       re.escape("no face of m8 is adjacent to m1.active.+x (m8 is in cell (2, 1, 0), m1.active.+x "
                                                 "points to cell (1, 0, 0), which holds m6, whose face m6.active.+x is opposite)") + "$"),
    "event field of another action": ('{ action = "release", module = 10 }', '{ action = "release", module = 10, a = "m1.active.+x" }',
                                      r"stages\[2\]\.events\[2\]\.a", "not a field of a 'release' event"),
}


@pytest.fixture(scope="module")
def cli_startup_s():
    """Wall time of the command line doing no work (interpreter and imports), the baseline of the
    hang guard below."""
    t0 = time.perf_counter()
    run_cli("validate", "--help")
    return time.perf_counter() - t0


HANG_GUARD_S = 5.0  # s of work beyond start-up: a hang guard, not a benchmark (each case takes < 0.5 s)


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_scenario_is_refused_early_on_one_line(tmp_path, name, cli_startup_s):
    old, new, field, message = HOSTILE[name]
    if new is None:
        text = PAPER.read_text()
        for old_text, new_text, *count in old:
            assert old_text in text, old_text
            text = text.replace(old_text, new_text, *(count or [1]))
        path = str(tmp_path / "bad.toml")
        (tmp_path / "bad.toml").write_text(text)
    else:
        path = variant(tmp_path, old, new)
    t0 = time.perf_counter()
    r = run_cli("validate", path, cwd=tmp_path)
    elapsed = time.perf_counter() - t0
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr[:2000]
    assert "Traceback" not in r.stderr and r.stdout == ""
    assert re.match(rf"error: {re.escape(path)}: {field}: .*{message}", lines[0]), lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
    assert elapsed < cli_startup_s + HANG_GUARD_S, elapsed


def test_hostile_scenario_is_refused_by_run_before_any_output(tmp_path):
    path = variant(tmp_path, "dt = 0.001", "dt = 1e-300")
    r = run_cli("run", path, "--engines", "reference", "--out", str(tmp_path / "run"), cwd=tmp_path)
    assert r.returncode == 2 and "scenario.dt: must be at least 1e-07 s" in r.stderr
    assert not (tmp_path / "run").exists()


def test_oversized_and_irregular_files_are_refused(tmp_path):
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (4 * 1024 * 1024 + 1))
    r = run_cli("validate", str(big))
    assert r.returncode == 2 and re.match(rf"error: {re.escape(str(big))}: file: 4194305 bytes is larger than", r.stderr)
    r = run_cli("validate", str(tmp_path))
    assert r.returncode == 2 and r.stderr.strip() == f"error: {tmp_path}: file: cannot read: not a regular file"


def test_a_file_name_that_is_not_a_safe_name_needs_a_name_field(tmp_path):
    text = PAPER.read_text().replace('name = "paper_mission"\n', "")
    p = tmp_path / "my mission.toml"
    p.write_text(text)
    r = run_cli("validate", str(p))
    assert r.returncode == 2
    assert re.match(rf"error: {re.escape(str(p))}: scenario\.name: missing, and the file name 'my mission' cannot stand in", r.stderr)
    good = tmp_path / "my_mission.toml"
    good.write_text(text)
    r = run_cli("validate", str(good))
    assert r.returncode == 0 and "scenario 'my_mission'" in r.stdout
