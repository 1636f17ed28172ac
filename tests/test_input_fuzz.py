"""Input fuzzing: mutated scenario, tolerance and nightly-configuration files either load or end in
exactly one ``error:`` line with exit code 2, no traceback and no output file.

The inputs are mutated from the shipped files (scenarios/paper_mission.toml, tolerances.toml,
nightly.toml): fields deleted, added and retyped (huge, NaN, infinite and negative numbers,
unicode, very long strings, nested lists and tables) and the TOML written again, or the raw bytes
flipped, inserted, deleted and truncated.  Hypothesis runs derandomized with bounded examples.

Inputs that once broke the rule have their own tests below as well: text with line-break characters
(echoed into the error line, which escapes them), huge ``modules.count`` values (refused before any
module is built), and paths too long for the file system or starting with an unknown ``~user``.
"""
from __future__ import annotations

import copy
import math
import resource
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from harness import cli
from harness.mission.variants import dumps_toml

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
PAPER = SCENARIOS / "paper_mission.toml"
TOLERANCES = SCENARIOS / "tolerances.toml"
NIGHTLY = SCENARIOS / "nightly.toml"


def fuzz_settings(n: int):
    return settings(derandomize=True, max_examples=n, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                           HealthCheck.data_too_large, HealthCheck.filter_too_much])


# ---------------------------------------------------------------------------------------------- mutations

WEIRD_NUMBERS = (0, -1, -1.5, 1e308, -1e308, math.nan, math.inf, -math.inf, 2 ** 63 - 1, -2 ** 63, 5e-324, 10 ** 6)
#: any text TOML can hold (no surrogates), line breaks included
CHARACTERS = st.characters(exclude_categories=("Cs",))
KEYS = st.text(alphabet=CHARACTERS, min_size=1, max_size=10)
SCALARS = st.one_of(
    st.sampled_from(WEIRD_NUMBERS),
    st.integers(-10 ** 6, 10 ** 6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(alphabet=CHARACTERS, max_size=20),
    st.text(alphabet=st.characters(min_codepoint=0x80, max_codepoint=0x10FFFF, exclude_categories=("Cs",)),
            min_size=1, max_size=8),
    st.integers(1_000, 100_000).map(lambda n: "x" * n),  # very long strings
)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(KEYS, inner, max_size=3)),
                      max_leaves=6)


def _paths(node, prefix=()):
    """Paths (keys and list indices) of every value below ``node``, and of every table."""
    values, tables = [], [prefix] if isinstance(node, dict) else []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        values.append(prefix + (k,))
        sub_values, sub_tables = _paths(v, prefix + (k,))
        values += sub_values
        tables += sub_tables
    return values, tables


def _at(doc, path):
    for p in path:
        doc = doc[p]
    return doc


@st.composite
def mutated_documents(draw, doc: dict) -> dict:
    """``doc`` with one to three fields deleted, added or retyped."""
    doc = copy.deepcopy(doc)
    names = sorted({k for path in _paths(doc)[0] for k in path if isinstance(k, str)}) or ["x"]
    for _ in range(draw(st.integers(1, 3))):
        values, tables = _paths(doc)
        op = draw(st.sampled_from(("retype", "delete", "add")))
        if op == "add" or not values:
            table = _at(doc, draw(st.sampled_from(tables)))
            table[draw(st.one_of(st.sampled_from(names), KEYS))] = draw(VALUES)
            continue
        path = draw(st.sampled_from(values))
        parent = _at(doc, path[:-1])
        if op == "delete":
            del parent[path[-1]]
        else:
            parent[path[-1]] = draw(VALUES)
    return doc


@st.composite
def mutated_bytes(draw, raw: bytes) -> bytes:
    data = bytearray(raw)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(("replace", "insert", "delete", "truncate")))
        i = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "replace" and data:
            data[i] = draw(st.integers(0, 255))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete":
            del data[i:i + draw(st.integers(1, 32))]
        else:
            del data[i:]
    return bytes(data)


def inputs(raw: bytes, doc: dict | None = None):
    """Mutations of a real file's text ``raw`` (parsed: ``doc``): rewritten TOML, mutated bytes,
    random bytes, empty, huge."""
    doc = doc if doc is not None else tomllib.loads(raw.decode())
    return st.one_of(
        mutated_documents(doc).map(lambda d: dumps_toml(d).encode()),
        mutated_bytes(raw),
        st.binary(max_size=200),
        st.just(b""),
        st.just(raw * 200),
    )


def assert_loads_or_one_error_line(rc: int, err: str, ok=(0,)) -> None:
    assert "Traceback" not in err, err
    if rc in ok:
        return
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err[:2000])
    assert len(lines) == 1, err[:2000]
    assert lines[0].startswith("error: "), lines[0][:500]
    assert not lines[0].startswith("error: internal"), lines[0][:500]


def _write(path: Path, raw: bytes) -> str:
    path.write_bytes(raw)
    return str(path)


# ---------------------------------------------------------------------------------------------- scenarios


@fuzz_settings(300)
@given(raw=inputs(PAPER.read_bytes()))
def test_mutated_scenarios_validate_or_fail_in_one_line(tmp_path, capsys, raw):
    before = sorted(p.name for p in tmp_path.iterdir())
    path = _write(tmp_path / "scenario.toml", raw)
    capsys.readouterr()
    rc = cli.main(["validate", path])
    captured = capsys.readouterr()
    assert_loads_or_one_error_line(rc, captured.err)
    if rc == 0:
        assert ": ok — scenario " in captured.out.splitlines()[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(set(before) | {"scenario.toml"})


# ---------------------------------------------------------------------------------------------- tolerances


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A run of a one-module mission on the reference and Pinocchio (the directory `check` reads)."""
    out = tmp_path_factory.mktemp("fuzz-run") / "run"
    scenario = tmp_path_factory.mktemp("fuzz-scenario") / "one_module.toml"
    scenario.write_text(dumps_toml(one_module_document()))
    assert cli.main(["run", str(scenario), "--engines", "reference,pinocchio", "--in-process", "--out", str(out)]) == 0
    return out


@fuzz_settings(200)
@given(raw=inputs(TOLERANCES.read_bytes()))
def test_mutated_tolerance_files_check_or_fail_in_one_line(tmp_path, capsys, run_dir, raw):
    path = _write(tmp_path / "tolerances.toml", raw)
    files = sorted(p.name for p in run_dir.iterdir())
    capsys.readouterr()
    rc = cli.main(["check", str(run_dir), "--tolerances", path])
    captured = capsys.readouterr()
    assert_loads_or_one_error_line(rc, captured.err, ok=(0, 1))
    if rc in (0, 1):
        assert captured.out.strip().splitlines()[-1].startswith(("OK:", "FAIL:")), captured.out[-500:]
    assert sorted(p.name for p in run_dir.iterdir()) == files


# ---------------------------------------------------------------------------------------------- nightly


@fuzz_settings(300)
@given(raw=inputs(NIGHTLY.read_bytes()))
def test_mutated_nightly_configs_load_or_fail_in_one_line(tmp_path, raw):
    from harness.errors import InputError
    from harness.ops.nightly import NightlyConfig, load_config

    (tmp_path / "paper_mission.toml").write_bytes(PAPER.read_bytes())  # the scenario the config names
    path = _write(tmp_path / "nightly.toml", raw)
    try:
        config = load_config(path)
    except InputError as exc:
        text = f"error: {exc}"
        assert len(text.splitlines()) == 1, text[:2000]
        assert str(exc).startswith(path), text[:500]
    else:
        assert isinstance(config, NightlyConfig)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nightly.toml", "paper_mission.toml"]


# ---------------------------------------------------------------------------------------------- run


def one_module_document() -> dict:
    """The paper mission cut down to its first module and one short stage (its own TOML rewritten)."""
    doc = tomllib.loads(PAPER.read_text())
    doc["modules"]["count"] = 1
    doc["initial"]["docks"] = doc["initial"]["docks"][:1]
    doc["initial"].pop("stowed", None)
    doc["platform"]["ports"] = {"arm": doc["platform"]["ports"]["arm"]}
    doc["stages"] = [{"name": "stage 1", "duration": 0.2, "accel_time": 0.05, "motion": {"m1": 120}}]
    return doc


def test_one_module_mission_is_valid_and_short(tmp_path):
    from harness.mission.plan import compile_mission

    path = tmp_path / "one.toml"
    path.write_text(dumps_toml(one_module_document()))
    plan = compile_mission(path)
    assert plan.tree.n_joints == 1 and plan.duration == pytest.approx(0.2)


@fuzz_settings(60)
@given(raw=inputs(dumps_toml(one_module_document()).encode(), one_module_document()))
def test_mutated_one_module_runs_or_fail_in_one_line_without_output(tmp_path, capsys, raw):
    from harness.errors import InputError
    from harness.mission.plan import compile_mission

    path = _write(tmp_path / "one.toml", raw)
    out = tmp_path / "out"
    try:
        plan = compile_mission(path)
    except (InputError, ValueError):
        pass
    else:  # a valid mutation: only run it when it stays short
        assume(plan.duration * max(1.0 / plan.dt, plan.output_rate_hz) <= 2000)
    capsys.readouterr()
    rc = cli.main(["run", path, "--in-process", "--engines", "reference", "--out", str(out)])
    captured = capsys.readouterr()
    assert_loads_or_one_error_line(rc, captured.err, ok=(0, 1))
    if rc == 2:
        assert not out.exists()
    else:
        assert (out / "summary.csv").is_file()
    if out.exists():
        import shutil

        shutil.rmtree(out)


# ---------------------------------------------------------------------------------------------- inputs that once broke the rule


def test_key_with_a_line_break_gives_one_error_line(tmp_path, capsys):
    text = PAPER.read_text().replace("[platform]\n", '[platform]\n"bad\\nkey" = 1\n', 1)
    path = _write(tmp_path / "key.toml", text.encode())
    capsys.readouterr()
    rc = cli.main(["validate", path])
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1, err


def _limit_cpu():
    resource.setrlimit(resource.RLIMIT_CPU, (5, 5))


def test_huge_module_count_fails_fast(tmp_path):
    path = tmp_path / "count.toml"
    path.write_text(PAPER.read_text().replace("count = 10 ", "count = 1000000000 ", 1))
    r = subprocess.run([sys.executable, "-m", "harness", "validate", str(path)], capture_output=True, text=True,
                       timeout=120, preexec_fn=_limit_cpu, cwd=tmp_path)  # 5 s of CPU: imports and parsing take ~2
    assert r.returncode == 2, (r.returncode, r.stderr[-500:])
    assert len(r.stderr.strip().splitlines()) == 1


def test_path_with_a_line_break_gives_one_error_line(tmp_path):
    from harness.errors import InputError
    from harness.ops.nightly import load_config

    path = _write(tmp_path / "nightly.toml", b'[nightly]\nscenarios = ["a\\nb.toml"]\n')
    with pytest.raises(InputError) as exc:
        load_config(path)
    assert len(f"error: {exc.value}".splitlines()) == 1, str(exc.value)


def test_too_long_scenario_path_in_nightly_config_gives_one_error_line(tmp_path, capsys):
    name = "x" * 300 + ".toml"
    path = _write(tmp_path / "nightly.toml", f'[nightly]\nscenarios = ["{name}"]\n'.encode())
    capsys.readouterr()
    rc = cli.main(["nightly", "--config", path])
    err = capsys.readouterr().err
    assert_loads_or_one_error_line(rc, err)


def test_unknown_home_directory_in_nightly_config_gives_one_error_line(tmp_path, capsys):
    path = _write(tmp_path / "nightly.toml", b'[nightly]\nscenarios = ["~no-such-user-here/x.toml"]\n')
    capsys.readouterr()
    rc = cli.main(["nightly", "--config", path])
    err = capsys.readouterr().err
    assert_loads_or_one_error_line(rc, err)


def test_too_long_tolerance_path_gives_one_error_line(run_dir, capsys):
    capsys.readouterr()
    rc = cli.main(["check", str(run_dir), "--tolerances", "z" * 300 + ".toml"])
    err = capsys.readouterr().err
    assert_loads_or_one_error_line(rc, err, ok=())
