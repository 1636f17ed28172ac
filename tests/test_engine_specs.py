"""The one engine-spec grammar (adapters/registry.py) that run, bench, nightly and sweep read, and
engine lists refused before any work starts."""
import subprocess
import sys

import pytest

from adapters.registry import EngineSpec, parse_engine_list, parse_spec, split_list, with_options
from harness.errors import InputError

from conftest import PAPER


def test_spec_grammar():
    assert parse_spec("pinocchio") == EngineSpec("pinocchio")
    s = parse_spec("drake:plant=discrete,accuracy=1e-6")
    assert s.name == "drake" and s.kwargs == {"plant": "discrete", "accuracy": 1e-6}
    assert s.label == "drake:plant=discrete,accuracy=1e-06" and str(parse_spec(str(s))) == str(s)
    t = parse_spec("crash=fake_engines:CrashEngine:how=exit")
    assert (t.name, t.target, t.kwargs) == ("crash", "fake_engines:CrashEngine", {"how": "exit"})
    assert parse_spec(str(t)) == t
    assert parse_spec("rw:kernel=numpy").kwargs == {"kernel": "numpy"}
    assert parse_spec("x:flag=true").kwargs == {"flag": True}
    for bad in ("", "x=nocolon", "=a:b", "rw:", "rw:kernel", "m\u00b2", "a b"):
        with pytest.raises(InputError):
            parse_spec(bad)


def test_list_splitting_keeps_options_with_their_engine():
    assert split_list("reference,drake:plant=discrete,accuracy=1e-6,rw") == [
        "reference", "drake:plant=discrete,accuracy=1e-6", "rw"]
    assert split_list("a=m:C,b") == ["a=m:C", "b"]


def test_lists_are_checked_up_front():
    specs, notes = parse_engine_list("rw,reference,pinocchio")
    assert [s.label for s in specs] == ["reference", "rw", "pinocchio"]  # the reference first
    assert [s.label for s in parse_engine_list("rw", with_reference=True)[0]] == ["reference", "rw"]
    for text, words in (("", "no engine given"), ("rw,rw", "given twice"), ("warp", "unknown engine 'warp'"),
                        ("pinochio", "did you mean 'pinocchio'"), ("rw:kernal=numpy", "did you mean 'kernel'"),
                        ("x=no_such_module_here:Engine", "not available")):
        with pytest.raises(InputError, match=words):
            parse_engine_list(text)
    # options added from a configuration keep the engine's name and are checked too
    (s,) = with_options([parse_spec("rw")], {"rw": {"kernel": "numpy"}})
    assert s.label == "rw" and s.kwargs == {"kernel": "numpy"}
    with pytest.raises(InputError, match="unknown option 'kernal'"):
        with_options([parse_spec("rw")], {"rw": {"kernal": "numpy"}})
    # option values are checked by the engine's constructor, before any work
    with pytest.raises(InputError, match="engine_options: engine rw: rw: unknown kernel 'fortran'"):
        with_options([parse_spec("rw")], {"rw": {"kernel": "fortran"}})
    with pytest.raises(InputError, match="--engines: engine rw:kernel=3: rw: unknown kernel"):
        parse_engine_list("rw:kernel=3")


@pytest.mark.parametrize("engines, words", [("", "no engine given"), ("rw,rw", "given twice"),
                                            ("rw:kernal=numpy", "unknown option"), ("warp", "unknown engine"),
                                            ("rw:kernel=fortran", "engine rw:kernel=fortran: rw: unknown kernel"),
                                            ("dart:tracking=sideways", "unknown tracking scheme 'sideways'")])
def test_run_refuses_bad_engine_lists_before_any_work(tmp_path, engines, words):
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "harness", "run", str(PAPER), "--engines", engines, "--out", str(out)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and words in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert not out.exists()


def test_run_takes_engine_options(tmp_path):
    from harness.api import run_scenario
    from harness.mission.variants import with_stage_timing

    short = with_stage_timing(PAPER, 0.2, 0.05)
    res = run_scenario(short, engines="reference,rw,rw:kernel=numpy")
    assert res.engines == ["reference", "rw", "rw:kernel=numpy"] and res.out_dir is None
    a = res.summary.set_index(["engine", "stage"])["max_base_attitude_deg"]
    assert abs(a[("rw", "all")] - a[("rw:kernel=numpy", "all")]) < 1e-12


def test_registry_integrator_orders_are_the_classes_own():
    """NOMINAL_ORDERS (read without importing the engines' libraries) matches every installed class."""
    from adapters.base import EngineError
    from adapters.registry import ENGINES, NOMINAL_ORDERS, first_order_engines

    assert set(NOMINAL_ORDERS) == set(ENGINES)
    for name in ENGINES:
        try:
            cls = parse_spec(name).engine_class()
        except EngineError:  # not installed here
            continue
        assert cls.nominal_order == NOMINAL_ORDERS[name], name
    assert set(first_order_engines()) == {n for n, k in NOMINAL_ORDERS.items() if k == 1} == {"dart", "pybullet"}


def _with_engine_dt(text: str, entry: str) -> str:
    return text.replace("[scenario]\n", f"[scenario]\nengine_dt = {{ {entry} }}\n", 1)


def test_scenario_engine_dt_sets_one_engine_s_step(tmp_path):
    """``scenario.engine_dt`` gives the named engine its own step (the others step at dt); ``--dt``
    sets every engine's."""
    from conftest import shortened_mission_text
    from harness.api import run_scenario

    p = tmp_path / "edt.toml"
    p.write_text(_with_engine_dt(shortened_mission_text(0.5, 0.125), "rw = 2.5e-4"))
    res = run_scenario(p, "reference,rw,pinocchio")
    runs = {r.engine: r for r in res.runs}
    assert runs["rw"].dt == 2.5e-4 and runs["pinocchio"].dt == 1e-3
    assert runs["rw"].steps == 4 * runs["pinocchio"].steps
    assert res.info["settings"]["dt"] == 1e-3 and res.info["settings"]["engine_dt"] == {"rw": 2.5e-4}
    forced = run_scenario(p, "rw,pinocchio", dt=5e-4)
    assert {r.engine: r.dt for r in forced.runs} == {"rw": 5e-4, "pinocchio": 5e-4}
    assert "engine_dt" not in forced.info["settings"]


@pytest.mark.parametrize("entry,words", [
    ("dartt = 1e-4", "scenario.engine_dt.dartt: unknown engine 'dartt'"),
    ("dart = -1", "scenario.engine_dt.dart: must be a positive finite number of seconds"),
    ("dart = 0.05", "scenario.engine_dt.dart: 0.05 s is longer than the output interval"),
    ("dart = 'fast'", "scenario.engine_dt.dart: expected a number of seconds"),
])
def test_bad_engine_dt_is_one_line_naming_the_field(tmp_path, entry, words):
    from conftest import shortened_mission_text

    p = tmp_path / "bad.toml"
    p.write_text(_with_engine_dt(shortened_mission_text(0.5, 0.125), entry))
    out = subprocess.run([sys.executable, "-m", "harness", "run", str(p), "--engines", "rw", "--out",
                          str(tmp_path / "out")], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and words in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "out").exists()
