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


@pytest.mark.parametrize("engines, words", [("", "no engine given"), ("rw,rw", "given twice"),
                                            ("rw:kernal=numpy", "unknown option"), ("warp", "unknown engine")])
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
