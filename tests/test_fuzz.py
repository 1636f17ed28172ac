"""msr-harness fuzz: generated missions, classification of findings, the search lane, the campaign."""
from __future__ import annotations

import csv
import html
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from adapters.registry import EngineSpec
from harness import cli
from harness.mission.plan import compile_mission
from harness.ops.fuzz.case import CaseOutcome, run_case
from harness.ops.fuzz.classify import EngineNumbers, Finding, classify, event_momentum_jumps, momentum_scales
from harness.ops.fuzz.database import CampaignDatabase, RelayDatabase
from harness.ops.fuzz.failure import CampaignFailure
from harness.ops.fuzz.strategies import (
    FuzzCase,
    GeneratorOptions,
    missions,
    poses_of,
    sweep_clears_platform,
)
from harness.results.compare import Tolerance, Tolerances, load_tolerances

SMALL = GeneratorOptions(max_modules=8, max_stages=3, max_moving=3)
GEN = settings(derandomize=True, max_examples=25, deadline=None, database=None,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def write_case(tmp_path: Path, case: FuzzCase) -> Path:
    p = tmp_path / f"{case.case_id}.toml"
    p.write_text(case.toml)
    return p


def every_stage_moves(case: FuzzCase) -> bool:
    return all("motion = {}" not in s for s in case.toml.split("[[stages]]")[1:])


_DRAWN: dict = {}


def drawn_cases(options=SMALL, n=150) -> list[FuzzCase]:
    """The first ``n`` cases a derandomized Hypothesis run draws (kept for the session)."""
    key = (options, n)
    if key not in _DRAWN:
        from hypothesis import Phase

        out = []

        @settings(derandomize=True, max_examples=n, deadline=None, database=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @given(case=missions(options))
        def collect(case):
            out.append(case)

        collect()
        _DRAWN[key] = out
    return _DRAWN[key]


def find_case(condition, options=SMALL) -> FuzzCase:
    """The smallest drawn case meeting ``condition``."""
    hits = [c for c in drawn_cases(options) if condition(c)]
    assert hits, "no drawn case meets the condition"
    return min(hits, key=lambda c: c.size_key)


# ---------------------------------------------------------------------------------------------- generator


@GEN
@given(case=missions(GeneratorOptions(max_modules=12, max_stages=3)))
def test_generated_missions_compile_and_match_their_size(tmp_path, case):
    plan = compile_mission(write_case(tmp_path, case))
    data = tomllib.loads(case.toml)
    assert data["scenario"]["name"] == f"fuzz-{case.case_id}"
    assert data["modules"]["count"] == case.modules == len(plan.joints)
    assert len(plan.stages) == case.stages == len(data["stages"])
    assert sum(len(s.events) for s in plan.stages) == case.events
    assert sum(len(s.moving) for s in plan.stages) == case.moving
    assert plan.dt == 1e-3 and plan.output_rate_hz == 100.0


@GEN
@given(case=missions(GeneratorOptions(max_modules=40)))
def test_stage_timing_stays_in_the_tolerance_envelope(case):
    opts = GeneratorOptions()
    for stage in tomllib.loads(case.toml)["stages"]:
        T, a = stage["duration"], stage["accel_time"]
        assert 0 < a <= T / 2
        for deg in stage["motion"].values():
            assert deg % 120 == 0
            assert abs(deg) / (T - a) <= opts.max_joint_rate_deg_s * (1 + 1e-9)
            assert abs(deg) / (a * (T - a)) <= opts.max_joint_accel_deg_s2 * (1 + 1e-9)


def test_stage_timing_lengthens_violent_trapezoids_only():
    opts = GeneratorOptions()
    assert opts.stage_timing(0, 0.2, 0.25) == (0.2, 0.05)
    T, a = opts.stage_timing(240, 0.5, 0.25)
    assert T == pytest.approx(2.0) and a == pytest.approx(0.5)  # the paper mission with 2 s stages
    assert 240 / (a * (T - a)) <= 320 + 1e-9
    assert opts.stage_timing(120, 3.0, 0.25) == (3.0, 0.75)


@GEN
@given(case=missions(GeneratorOptions(max_modules=20)))
def test_memoised_poses_agree_with_the_lattice_model(case):
    from harness.mission.scenario import parse_scenario_bytes
    from harness.model.lattice import angle_to_steps
    from harness.model.topology import lattice_poses

    sc = parse_scenario_bytes(case.toml.encode(), "case.toml")
    steps = {m: angle_to_steps(sc.initial_angles_deg.get(m, 0.0)) for m in sc.module_ids}
    ours = poses_of(sc.initial, steps, sc.platform.ports)
    theirs = lattice_poses(sc.initial, steps, sc.platform.ports)
    assert set(ours) == set(theirs)
    for part, pose in theirs.items():
        assert np.array_equal(ours[part].R, pose.R), part
        if pose.cell is not None:
            assert np.array_equal(ours[part].cell, pose.cell), part


def test_generator_draws_every_kind_of_event(tmp_path):
    for action in ("dock", "undock", "stow", "release"):
        case = find_case(lambda c, a=action: f'action = "{a}"' in c.toml)
        plan = compile_mission(write_case(tmp_path, case))
        assert any(action in str(e) for s in plan.stages for e in s.events), action


def test_generator_draws_trees_stowed_modules_and_base_velocity(tmp_path):
    tree = find_case(lambda c: c.kind == "tree" and c.stowed == 0 and c.toml.count("face =") >= 2)  # two root ports
    assert len(compile_mission(write_case(tmp_path, tree)).tree.joints) == tree.modules
    stowed = find_case(lambda c: c.stowed > 0)
    plan = compile_mission(write_case(tmp_path, stowed))
    assert plan.tree.n_joints == stowed.modules - stowed.stowed
    moving = find_case(lambda c: "base_angular_velocity" in c.toml)
    assert np.linalg.norm(compile_mission(write_case(tmp_path, moving)).state.base_angular_velocity) > 0


def test_sweep_check_matches_the_feasibility_check(tmp_path):
    """The paper mission's stage 2 with the wrong sign sweeps module 7 through the deck (tests/test_bad_input)."""
    from harness.errors import ScenarioError
    from harness.mission.plan import load_scenario

    paper = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper_mission.toml")
    from harness.mission.feasibility import check_feasibility

    lat = check_feasibility(paper)
    start = poses_of(lat[1].assembly, lat[1].steps_start, paper.platform.ports)
    assert sweep_clears_platform(lat[1].assembly, start, {6: 120, 7: -120})
    assert not sweep_clears_platform(lat[1].assembly, start, {6: -120, 7: -120})
    bad = tmp_path / "bad.toml"
    bad.write_text(paper.path.read_text().replace("motion = { m6 = 120, m7 = -120 }", "motion = { m6 = -120, m7 = -120 }"))
    with pytest.raises(ScenarioError, match="platform"):
        compile_mission(bad)


# ---------------------------------------------------------------------------------------------- classify


@pytest.fixture(scope="module")
def moving_case():
    """A generated case with joint motion, a docking event and a base velocity (momentum at events)."""
    return find_case(lambda c: '"dock"' in c.toml and every_stage_moves(c) and "base_velocity" in c.toml)


@pytest.fixture(scope="module")
def in_process_result(moving_case, tmp_path_factory):
    from harness.results.assemble import assemble_result
    from harness.sim.runner import run_engine

    path = write_case(tmp_path_factory.mktemp("case"), moving_case)
    plan = compile_mission(path)
    runs = [run_engine(plan, "reference"), run_engine(plan, "pinocchio")]
    return plan, runs, assemble_result(plan, runs, plan.dt)


def test_a_clean_case_has_no_findings(in_process_result):
    plan, runs, result = in_process_result
    assert all(r.status == "ok" for r in runs)
    assert runs[0].events, "the case has a docking event"
    assert classify(result, runs, load_tolerances()) == []


def test_momentum_jumps_are_relative_to_the_drift_scale(in_process_result):
    plan, runs, result = in_process_result
    lin, ang = momentum_scales(runs[1])
    assert lin > 0 and ang > 0
    jumps = event_momentum_jumps(runs[1])
    assert jumps and all(j["linear"] < 1e-12 and j["angular"] < 1e-12 for j in jumps)


def test_a_momentum_jump_at_an_event_is_a_finding(in_process_result):
    import copy

    plan, runs, result = in_process_result
    bad = copy.deepcopy(runs[1])
    lin, _ = momentum_scales(bad)
    after = np.array(bad.events[0]["linear_momentum_after"]) + [0.01 * lin, 0.0, 0.0]
    bad.events[0]["linear_momentum_after"] = after.tolist()
    findings = classify(result, [runs[0], bad], load_tolerances())
    assert [(f.kind, f.engine) for f in findings] == [("momentum_jump", "pinocchio")]
    assert "momentum jump" in findings[0].line and "> tolerance 1e-09" in findings[0].line
    assert findings[0].ratio >= 0.99 * 0.01 / 1e-9


def at_rest(tmp_path: Path, case: FuzzCase) -> Path:
    """``case`` with every joint held and the base at rest (its TOML rewritten)."""
    from harness.mission.variants import dumps_toml

    data = tomllib.loads(case.toml)
    data["initial"].pop("base_velocity", None)
    data["initial"].pop("base_angular_velocity", None)
    for stage in data["stages"]:
        stage["motion"] = {}
    p = tmp_path / "at_rest.toml"
    p.write_text(dumps_toml(data))
    return p


def _tolerances(**engines) -> Tolerances:
    return Tolerances(Path("test.toml"), 1, 1e-3, engines={
        e: {m: Tolerance(e, m, tol, "test") for m, tol in metrics.items()} for e, metrics in engines.items()})


def test_tolerance_and_torque_breaches_are_separate_findings(in_process_result):
    plan, runs, result = in_process_result
    tol = _tolerances(pinocchio={"attitude_error_deg": 1e-30, "final_attitude_error_deg": 1e-30,
                                 "torque_error_Nm": 1e-30, "max_linear_momentum_drift_rel": 1.0})
    findings = classify(result, runs, tol)
    assert [(f.kind, f.engine) for f in findings] == [("torque", "pinocchio"), ("tolerance", "pinocchio")]
    assert findings[1].line.startswith("pinocchio stage ") and "more)" in findings[1].line
    assert findings[0].signature == "torque:pinocchio" and findings[0].slug == "torque-pinocchio"


def test_unmeasured_metrics_make_one_finding_for_all_engines(in_process_result):
    """A torque error that is NaN for every engine is one finding for all of them, not one each."""
    import copy

    _plan, runs, result = in_process_result
    broken = copy.copy(result)
    broken.summary = result.summary.copy()
    broken.summary.loc[broken.summary["engine"] != "reference", "torque_error_rel"] = math.nan
    tol = _tolerances(pinocchio={"torque_error_rel": 1.0}, rw={"torque_error_rel": 1.0})
    findings = classify(broken, runs, tol)
    assert [(f.kind, f.signature) for f in findings] == [("torque", "torque:unmeasured")]
    assert set(findings[0].involved) == {"pinocchio"} and findings[0].engine == ""


@pytest.mark.parametrize("free_joints", [False, True])
def test_a_mission_at_rest_has_no_findings(tmp_path, free_joints):
    """Every joint held: the reference's torques are all zero (or, with every module stowed, there are
    none) and the relative torque error is 0 for an exact match, not NaN."""
    from harness.results.assemble import assemble_result
    from harness.sim.runner import run_engine

    case = find_case(lambda c: c.modules >= 2 and c.events == 0 and (c.moving >= 1) == free_joints)
    plan = compile_mission(at_rest(tmp_path, case))
    assert (plan.tree.n_joints > 0) == free_joints
    runs = [run_engine(plan, e) for e in ("reference", "pinocchio", "rw")]
    result = assemble_result(plan, runs, plan.dt)
    assert classify(result, runs, load_tolerances()) == []
    rel = result.summary["torque_error_rel"]
    assert (rel == 0).all() if free_joints else rel.isna().all()


def test_a_stage_without_motion_passes_check(tmp_path):
    from harness.results.assemble import assemble_result
    from harness.results.compare import check
    from harness.sim.runner import run_engine

    plan = compile_mission(at_rest(tmp_path, find_case(lambda c: c.events == 0)))
    runs = [run_engine(plan, e) for e in ("reference", "pinocchio")]
    assert check(assemble_result(plan, runs, plan.dt), load_tolerances()) == []


def test_engine_statuses_and_harness_exceptions_are_findings(tmp_path, monkeypatch):
    case = find_case(lambda c: c.moving >= 1 and c.modules <= 3)
    from adapters.registry import parse_spec

    specs = [parse_spec(s) for s in ("reference", "crash=fake_engines:CrashEngine:at=0.05",
                                     "nan=fake_engines:NaNEngine:at=0.05", "hang=fake_engines:HangEngine:at=0.05")]
    # the hanging engine is stopped after 8 s; the others get time to spare on a loaded machine
    out = run_case(case, specs, load_tolerances(), timeout_s={"default": 300, "hang": 8}, jobs=2)
    assert out.rejected == "" and out.bodies >= 2
    crash, nan, hang = (s.label for s in specs[1:])
    assert {f.engine: f.kind for f in out.findings} == {crash: "crashed", hang: "timeout", nan: "diverged"}
    assert [f.kind for f in out.findings] == ["crashed", "timeout", "diverged"]  # by priority
    assert out.numbers[crash].status == "crashed" and out.numbers[crash].findings == ["crashed"]

    import harness.results.assemble as assemble

    def broken(*args, **kwargs):
        raise KeyError("no such column")

    monkeypatch.setattr(assemble, "assemble_result", broken)
    out = run_case(case, specs[:1], load_tolerances())
    assert [f.kind for f in out.findings] == ["harness"]
    assert "assembling the result" in out.findings[0].line and "KeyError" in out.findings[0].origin
    assert isinstance(out.exception, KeyError)


def test_a_scenario_the_harness_refuses_is_a_rejected_draw():
    case = FuzzCase("0" * 12, "[scenario]\nname = 'x'\n", "chain", 1, 1, 0, 0, 0)
    out = run_case(case, [EngineSpec("reference")], load_tolerances())
    assert out.findings == [] and out.rejected.startswith("module: missing required field")


# ---------------------------------------------------------------------------------------------- search


def test_each_kind_is_raised_as_its_own_class_from_its_own_line():
    from harness.ops.fuzz.classify import KINDS
    from harness.ops.fuzz.search import FuzzFinding, finding_class, raise_finding

    lines = {}
    for kind in KINDS:
        f = Finding(kind, "" if kind == "harness" else "dart", "line", origin="KeyError at x.py:1" if kind == "harness" else "")
        outcome = CaseOutcome(None, [], exception=KeyError("x"))
        with pytest.raises(FuzzFinding) as exc:
            raise_finding(f, outcome)
        assert type(exc.value) is finding_class(f) and exc.value.finding is f
        tb = exc.value.__traceback__
        while tb.tb_next is not None:
            tb = tb.tb_next
        lines[kind] = tb.tb_lineno
    assert len(set(lines.values())) == len(KINDS)
    assert finding_class(Finding("tolerance", "dart", "a")) is not finding_class(Finding("tolerance", "rw", "a"))
    assert finding_class(Finding("tolerance", "dart", "a")) is finding_class(Finding("tolerance", "dart", "b"))


class Messages:
    """A channel that keeps the messages."""

    def __init__(self, known=None):
        self.messages, self._known = [], dict(known or {})

    def emit(self, message):
        self.messages.append(message)

    def known(self):
        return self._known

    def of(self, kind):
        return [m for m in self.messages if m["type"] == kind]


def _fake_run_case(case, specs, tolerances, timeout_s=None, jobs=1):
    """Findings that depend on the case only: dart 'crashes' from 2 stages on, rw is beyond
    tolerance from 3 modules on (so the minimal cases are known)."""
    out = CaseOutcome(case, [s.label for s in specs], bodies=case.modules + 1)
    for s in specs:
        out.numbers[s.label] = EngineNumbers(s.label, "ok", wall_time_s=0.0)
    labels = out.engines
    if case.stages >= 2 and "dart" in labels:
        out.findings.append(Finding("crashed", "dart", "dart: crashed: killed by SIGSEGV"))
        out.numbers["dart"].status = "crashed"
    if case.modules >= 3 and "rw" in labels:
        out.findings.append(Finding("tolerance", "rw", f"rw stage 1: attitude_error_deg = {case.modules} > 1"))
    return out


def test_a_lane_shrinks_each_finding_to_its_minimal_case(monkeypatch):
    import harness.ops.fuzz.search as search

    monkeypatch.setattr(search, "run_case", _fake_run_case)
    specs = [EngineSpec("reference"), EngineSpec("rw"), EngineSpec("dart")]
    channel = Messages()
    task = search.LaneTask(0, 1, specs, load_tolerances(), GeneratorOptions(max_modules=8, max_stages=3),
                           cases=60)
    stats = search.run_lane(task, channel)
    found = {}  # the smallest case of each signature (a structurally smaller one is shrunk again)
    for m in channel.of("finding"):
        if m["signature"] not in found or m["size"] < found[m["signature"]]["size"]:
            found[m["signature"]] = m
    assert set(found) == {"crashed:dart", "tolerance:rw"}
    assert (found["crashed:dart"]["stages"], found["crashed:dart"]["modules"]) == (2, 1)
    assert (found["tolerance:rw"]["modules"], found["tolerance:rw"]["stages"]) == (3, 1)
    for m in found.values():
        assert m["reproduced"] and {r["engine"] for r in m["rows"]} == {"reference", "rw", "dart"}
        assert tomllib.loads(m["toml"])["modules"]["count"] == m["modules"]
    assert stats["cases"] == 60 and stats["findings"] == len(channel.of("finding")) >= 2
    cases = channel.of("case")
    shrink = [c for c in cases if c["phase"] == "shrink"]
    assert shrink and all(set(c["engines"]) <= {"reference", "rw", "dart"} and len(c["engines"]) <= 3 for c in shrink)
    assert any(len(c["engines"]) == 2 for c in shrink)  # only the reference and the engine being shrunk
    raised_in = {}  # the first new finding of a case is raised, in the rounds that shrink it
    for c in cases:
        new = [f for f in c["findings"] if not f["known"]]
        if new:
            raised_in.setdefault(new[0]["signature"], set()).add(c["round"])
    rounds = {}
    for m in channel.of("finding"):
        rounds.setdefault(m["signature"], set()).add(m["round"])
    assert raised_in == rounds  # raised only in the rounds that reported it shrunk
    assert any(f["known"] for c in cases for f in c["findings"])  # met again, only recorded
    assert channel.of("db")  # Hypothesis saved its examples through the relay


def test_a_lane_replays_stored_findings_first(monkeypatch):
    import harness.ops.fuzz.search as search

    monkeypatch.setattr(search, "run_case", _fake_run_case)
    specs = [EngineSpec("reference"), EngineSpec("rw"), EngineSpec("dart")]
    first = Messages()
    search.run_lane(search.LaneTask(0, 7, specs, load_tolerances(), GeneratorOptions(max_modules=8, max_stages=3),
                                    cases=40), first)
    db = RelayDatabase()
    for m in first.of("db"):
        if m["op"] == "save":
            db.save(m["key"], m["value"])
        elif m["op"] == "delete":
            db.delete(m["key"], m["value"])
        else:
            db.move(m["key"], m["dest"], m["value"])
    snapshot = {k: sorted(v) for k, v in db.data.items() if v}
    from harness.ops.fuzz.search import merge_known

    known = merge_known([(m["signature"], m["size"]) for m in first.of("finding")])
    again = Messages(known=known)
    search.run_lane(search.LaneTask(0, 8, specs, load_tolerances(), GeneratorOptions(max_modules=8, max_stages=3),
                                    cases=1, replay=True, snapshot=snapshot, known=tuple(known.items())), again)
    replayed = [m for m in again.of("finding") if m["replayed"]]
    assert {m["signature"] for m in replayed} == set(known)
    smallest = {sig: min(tuple(m["size"]) for m in first.of("finding") if m["signature"] == sig) for sig in known}
    assert {m["signature"]: tuple(m["size"]) for m in replayed} == smallest  # the minimal stored example


def test_a_known_finding_is_shrunk_again_only_from_a_smaller_case(monkeypatch):
    import harness.ops.fuzz.search as search

    monkeypatch.setattr(search, "run_case", _fake_run_case)
    specs = [EngineSpec("reference"), EngineSpec("rw")]
    opts = GeneratorOptions(max_modules=8, max_stages=1)
    minimal = Messages(known={"tolerance:rw": (3, 1, 0, 0, 0)})  # smaller than any case that shows it
    search.run_lane(search.LaneTask(0, 2, specs, load_tolerances(), opts, cases=30), minimal)
    assert minimal.of("finding") == [] and any(c["findings"] for c in minimal.of("case"))
    large = Messages(known={"tolerance:rw": (8, 1, 0, 0, 10 ** 6)})  # a shrink cut short at 8 modules
    search.run_lane(search.LaneTask(0, 2, specs, load_tolerances(), opts, cases=30), large)
    found = large.of("finding")
    assert found and {m["signature"] for m in found} == {"tolerance:rw"} and min(m["modules"] for m in found) == 3


def test_a_shrink_stops_at_its_case_count_and_repeats_with_the_seed(monkeypatch):
    """The shrink limit is a count of cases run: two lanes with the same seed run the same cases,
    shrink the same ones and report the same (possibly cut) findings."""
    import harness.ops.fuzz.search as search

    monkeypatch.setattr(search, "run_case", _fake_run_case)
    specs = [EngineSpec("reference"), EngineSpec("rw"), EngineSpec("dart")]

    def lane():
        channel = Messages()
        search.run_lane(search.LaneTask(0, 11, specs, load_tolerances(), GeneratorOptions(max_modules=8, max_stages=3),
                                        cases=20, shrink_cases=3), channel)
        return channel

    a, b = lane(), lane()
    runs = [(c["round"], c["phase"], c["case"], tuple(c["engines"])) for c in a.of("case")]
    assert runs == [(c["round"], c["phase"], c["case"], tuple(c["engines"])) for c in b.of("case")]
    per_round = {}
    for r, phase, _, _ in runs:
        per_round[r] = per_round.get(r, 0) + (phase == "shrink")
    assert any(per_round.values()) and max(per_round.values()) <= 3
    found = [(m["signature"], m["case"], m["shrink_cut"]) for m in a.of("finding")]
    assert found == [(m["signature"], m["case"], m["shrink_cut"]) for m in b.of("finding")]
    assert any(cut for _, _, cut in found)  # three cases are too few for these shrinks
    assert {sig for sig, _, _ in found} <= {"crashed:dart", "tolerance:rw"} and found


@pytest.mark.parametrize("where", ["case", "lane"])
def test_a_failure_of_the_campaigns_own_code_stops_the_lane(monkeypatch, where):
    import harness.ops.fuzz.search as search

    if where == "case":  # what run_case raises when the classifier fails
        def broken(case, specs, tolerances, timeout_s=None, jobs=1):
            raise CampaignFailure("fuzz: the classifier failed: TypeError: no")

        monkeypatch.setattr(search, "run_case", broken)
        line = "fuzz: the classifier failed: TypeError: no"
    else:
        monkeypatch.setattr(search, "run_case", _fake_run_case)

        def broken(self, out, phase, raised=""):
            raise KeyError("rows")

        monkeypatch.setattr(search.Lane, "emit_case", broken)
        line = "fuzz: the search lane failed: KeyError: 'rows'"
    channel = Messages()
    stats = search.run_lane(search.LaneTask(0, 1, [EngineSpec("reference"), EngineSpec("rw")], load_tolerances(),
                                            GeneratorOptions(max_modules=4, max_stages=1), cases=5), channel)
    assert stats["failure"] == line and [m["text"] for m in channel.of("failure")] == [line]
    assert channel.of("finding") == [] and channel.of("note") == []


def test_a_failing_classifier_is_a_campaign_failure_not_a_finding(monkeypatch):
    import harness.ops.fuzz.case as case_module

    def broken(*args, **kwargs):
        raise TypeError("no finding list")

    monkeypatch.setattr(case_module, "classify", broken)
    case = find_case(lambda c: c.modules == 1 and c.events == 0)
    with pytest.raises(CampaignFailure, match=r"^fuzz: the classifier failed: TypeError: no finding list$"):
        run_case(case, [EngineSpec("reference")], load_tolerances())


def test_merge_known_keeps_the_smallest_size():
    from harness.ops.fuzz.search import merge_known

    assert merge_known({"a": (3, 1)}, [("a", (2, 5)), ("b", (1,))], {"b": (4,)}) == {"a": (2, 5), "b": (1,)}


def test_relay_and_campaign_databases_round_trip(tmp_path):
    messages = []
    relay = RelayDatabase(emit=messages.append)
    relay.save(b"k", b"v1")
    relay.save(b"k", b"v1")  # already there: no message
    relay.save(b"k", b"v2")
    relay.move(b"k", b"k.secondary", b"v2")
    relay.delete(b"k", b"v9")  # absent: no message
    assert [m["op"] for m in messages] == ["save", "save", "move"]
    store = CampaignDatabase(tmp_path)
    for m in messages:
        store.apply_change(m)
    again = CampaignDatabase(tmp_path)  # the keys file lists both keys
    assert again.snapshot() == {b"k": [b"v1"], b"k.secondary": [b"v2"]}
    assert sorted(RelayDatabase(again.snapshot()).fetch(b"k")) == [b"v1"]


# ---------------------------------------------------------------------------------------------- campaign


def _fuzz(*args) -> int:
    return cli.main(["fuzz", *args])


STRICT_TOLERANCES = """schema_version = 1
dt = 0.001
[engines.reference.max_linear_momentum_drift_rel]
tol = 1e-10
reason = "DOP853 at rtol 1e-12"
[engines.pinocchio.attitude_error_deg]
tol = 1e-300
reason = "far below RK4's error: every moving case is a finding"
"""


@pytest.fixture(scope="module")
def campaign_dir(tmp_path_factory):
    """A two-case campaign in this process whose tolerance makes every moving case a finding."""
    root = tmp_path_factory.mktemp("fuzz")
    (root / "strict.toml").write_text(STRICT_TOLERANCES)
    out = root / "campaign"
    rc = _fuzz("--workers", "0", "--cases", "2", "--engines", "pinocchio", "--max-modules", "2", "--max-stages", "1",
               "--shrink-cases", "1", "--seed", "3", "--tolerances", str(root / "strict.toml"), "--out", str(out))
    return out, rc


def test_campaign_writes_csv_findings_and_a_self_contained_page(campaign_dir):
    out, rc = campaign_dir
    with open(out / "fuzz.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    from harness.ops.fuzz.campaign import CSV_COLUMNS

    assert list(rows[0]) == CSV_COLUMNS
    search = [r for r in rows if r["phase"] == "search"]
    assert len({r["case"] for r in search}) == 2
    assert {r["engine"] for r in search} == {"reference", "pinocchio"}
    assert all(r["status"] == "ok" and float(r["wall_time_s"]) > 0 for r in search)
    registry = json.loads((out / "findings.json").read_text())
    assert rc == 1 and list(registry) == ["tolerance:pinocchio"]
    assert registry["tolerance:pinocchio"]["line"].startswith("pinocchio stage 1: attitude_error_deg = ")
    for rec in registry.values():
        text = (out / rec["file"]).read_text()
        assert text.startswith(f"# msr-harness fuzz finding: {rec['kind']} ")
        assert f"# {rec['line']}" in text and "# reference " in text and "# pinocchio " in text
        assert cli.main(["validate", str(out / rec["file"])]) == 0  # a finding is a scenario file
    info = json.loads((out / "fuzz.json").read_text())
    assert info["runs"][-1]["counts"]["cases"] == 2 and info["generator"]["max_modules"] == 2
    assert info["runs"][-1]["status"] == "ok" and not any(r["status"] == "campaign failed" for r in rows)
    page = (out / "index.html").read_text()
    assert "<script src" not in page, "plotly.js must be embedded, not loaded from a CDN"
    assert len(page) > 1_000_000 and "Plotly.newPlot" in page  # the library itself and the figure
    assert "Classifications" in page and "Errors against case size" in page
    assert (out / "hypothesis").is_dir() and (out / "hypothesis.keys").read_text().strip()


def test_campaign_resumes_by_replaying_its_findings(campaign_dir):
    out, _ = campaign_dir
    before = json.loads((out / "findings.json").read_text())
    assert set(before) == {"tolerance:pinocchio"}
    _fuzz("--workers", "0", "--cases", "1", "--engines", "pinocchio", "--max-modules", "2", "--max-stages", "1",
          "--shrink-cases", "1", "--seed", "4", "--tolerances", str(out.parent / "strict.toml"), "--out", str(out))
    after = json.loads((out / "findings.json").read_text())
    assert set(before) <= set(after)
    assert any(r["status"].startswith("still fails (replayed)") for r in after.values())
    info = json.loads((out / "fuzz.json").read_text())
    assert len(info["runs"]) == 2 and info["runs"][1]["stored_examples"] > 0


def test_campaign_refuses_other_generator_settings_on_resume(campaign_dir, capsys):
    out, _ = campaign_dir
    capsys.readouterr()
    rc = _fuzz("--workers", "0", "--cases", "1", "--engines", "pinocchio", "--max-modules", "3", "--out", str(out))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "other generator settings" in err[0]


def assert_campaign_failed(out: Path, line: str) -> None:
    """fuzz.csv, fuzz.json and index.html say that the campaign failed, with ``line``."""
    with open(out / "fuzz.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    failed = [r for r in rows if r["status"] == "campaign failed"]
    assert [(r["phase"], r["message"]) for r in failed] == [("campaign", line)]
    run = json.loads((out / "fuzz.json").read_text())["runs"][-1]
    assert run["status"] == "failed" and run["failure"] == line
    page = (out / "index.html").read_text()
    assert "Campaign failed" in page and html.escape(line) in page
    assert "None: every case ran" not in page


def _in_process_cluster(n_workers):
    from dask.distributed import LocalCluster

    return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=False, dashboard_address=None,
                        silence_logs=40)


@pytest.mark.parametrize("workers", ["0", "1"])
def test_a_failing_generator_fails_the_campaign(tmp_path, capsys, monkeypatch, workers):
    """The mission generator raising: exit 1, one error line, the outputs say the campaign failed
    (in this process, and on a Dask cluster whose worker is a thread of this process)."""
    import harness.ops.fuzz.campaign as campaign
    import harness.ops.fuzz.strategies as strategies

    def broken(*args, **kwargs):
        raise TypeError("the stages cannot be drawn")

    monkeypatch.setattr(strategies, "_draw_stages", broken)
    monkeypatch.setattr(campaign, "_local_cluster", _in_process_cluster)
    out = tmp_path / "f"
    capsys.readouterr()
    rc = _fuzz("--workers", workers, "--cases", "2", "--seed", "7", "--engines", "rw", "--out", str(out))
    cap = capsys.readouterr()
    line = "fuzz: the mission generator failed: TypeError: the stages cannot be drawn"
    assert rc == 1 and cap.err.splitlines() == [f"error: {line}"], cap.err
    assert "findings this run" not in cap.out and "note: lane" not in cap.out
    assert_campaign_failed(out, line)


@pytest.mark.parametrize("how", ["rejected", "budget"])
def test_a_campaign_without_a_generated_case_is_an_error(tmp_path, capsys, monkeypatch, how):
    import harness.ops.fuzz.search as search

    if how == "rejected":  # the harness refuses every draw
        def refuse(case, specs, tolerances, timeout_s=None, jobs=1):
            return CaseOutcome(case, [s.label for s in specs], rejected=f"{case.case_id}.toml: stages: never feasible")

        monkeypatch.setattr(search, "run_case", refuse)
        monkeypatch.setattr(search, "MAX_IDLE_ROUNDS", 1)  # one round of rejected draws ends the search
        args = ["--cases", "2", "--max-modules", "1", "--max-stages", "1"]
    else:
        args = ["--budget", "1e-9"]
    out = tmp_path / "f"
    capsys.readouterr()
    rc = _fuzz("--workers", "0", *args, "--engines", "rw", "--out", str(out))
    err = capsys.readouterr().err.splitlines()
    assert rc == 1 and len(err) == 1 and err[0].startswith("error: fuzz: the campaign generated no case ("), err
    assert ("rejected, most often: stages: never feasible)" if how == "rejected" else "budget ended before the first case)") in err[0]
    assert_campaign_failed(out, err[0].removeprefix("error: "))


def test_a_failing_report_fails_the_campaign(tmp_path, capsys, monkeypatch):
    import harness.ops.fuzz.search as search
    import reports.fuzz_html as fuzz_html

    def broken(*args, **kwargs):
        raise ValueError("no page")

    monkeypatch.setattr(search, "run_case", _fake_run_case)
    monkeypatch.setattr(fuzz_html, "render_fuzz", broken)
    out = tmp_path / "f"
    capsys.readouterr()
    rc = _fuzz("--workers", "0", "--cases", "1", "--engines", "reference", "--max-modules", "2", "--out", str(out))
    err = capsys.readouterr().err.splitlines()
    line = "fuzz: the report failed: ValueError: no page"
    assert rc == 1 and err == [f"error: {line}"]
    assert_campaign_failed(out, line)
    with open(out / "fuzz.csv", newline="") as f:
        assert {r["engine"] for r in csv.DictReader(f) if r["phase"] == "search"} == {"reference"}  # the case ran


def test_campaign_of_four_cases_on_a_local_dask_cluster(tmp_path, capsys):
    """``fuzz --cases 4 --seed 7 --engines reference,rw,pinocchio``, one lane on a local Dask cluster."""
    out = tmp_path / "f4"
    capsys.readouterr()
    rc = _fuzz("--workers", "1", "--cases", "4", "--seed", "7", "--engines", "reference,rw,pinocchio", "--out", str(out))
    cap = capsys.readouterr()
    assert rc == 0 and cap.err == "", cap.err
    assert "fuzz: 4 generated case(s)" in cap.out and "findings this run: 0" in cap.out
    with open(out / "fuzz.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["phase"] for r in rows} == {"search"} and len({r["case"] for r in rows}) == 4
    for case in {r["case"] for r in rows}:
        assert sorted(r["engine"] for r in rows if r["case"] == case) == ["pinocchio", "reference", "rw"]
    assert all(r["status"] == "ok" and not r["findings"] for r in rows) and {r["lane"] for r in rows} == {"0"}
    run = json.loads((out / "fuzz.json").read_text())["runs"][-1]
    assert run["status"] == "ok" and "failure" not in run
    assert run["counts"]["cases"] == 4 and run["counts"]["engine_runs"] == 12
    assert run["scheduler"] == "local" and run["lanes"][0]["cases"] == 4
    page = (out / "index.html").read_text()
    assert "None: every case ran" in page and "Campaign failed" not in page


@pytest.mark.parametrize("args, message", [
    (["--budget", "-5"], "--budget: must be a positive number"),
    (["--budget", "10", "--cases", "2"], "--budget and --cases"),
    (["--cases", "0"], "--cases: must be at least 1"),
    (["--shrink-cases", "0"], "--shrink-cases: must be at least 1"),
    (["--workers", "-1"], "--workers: must be at least 0"),
    (["--workers", "0", "--scheduler", "tcp://127.0.0.1:1"], "--workers 0"),
    (["--engines", "pinochio"], "did you mean 'pinocchio'"),
    (["--max-joint-accel", "nan"], "--max-joint-accel: must be a positive number"),
])
def test_bad_fuzz_options_give_one_error_line(tmp_path, capsys, args, message):
    capsys.readouterr()
    rc = _fuzz(*args, "--out", str(tmp_path / "out"))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert not (tmp_path / "out").exists()


def test_out_must_not_be_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    capsys.readouterr()
    assert _fuzz("--cases", "1", "--out", str(f)) == 2
    assert "exists and is not a directory" in capsys.readouterr().err


def test_finding_page_lists_findings_and_counts():
    import pandas as pd

    from harness.ops.fuzz.classify import DESCRIPTIONS
    from reports.fuzz_html import render_fuzz

    table = pd.DataFrame([dict(case="a", phase="search", modules=2, bodies=3, engine=e, status="ok",
                               attitude_error_deg=v, torque_error_rel=v, momentum_drift_rel=v, event_momentum_jump_rel=math.nan,
                               wall_time_s=1.0, findings=k) for e, v, k in (("reference", 0.0, ""), ("dart", 0.06, "tolerance"))])
    findings = [{"kind": "tolerance", "engine": "dart", "who": "dart", "line": "dart stage 1: attitude_error_deg = 0.06 deg > tolerance 0.05 deg",
                 "file": "findings/tolerance-dart.toml", "modules": 2, "bodies": 3, "stages": 1, "events": 0,
                 "status": "new", "found": "2026-01-01T00:00:00Z"}]
    page = render_fuzz(table, findings, {"runs": [{"id": "r", "counts": {"cases": 1}}], "generator": {}}, DESCRIPTIONS)
    assert "findings/tolerance-dart.toml" in page and "attitude_error_deg = 0.06" in page
    assert '<tr class="hit"><td>tolerance</td>' in page


def test_round_seeds_differ_by_lane_round_and_resumed_run():
    from harness.ops.fuzz.search import round_seed

    seeds = {round_seed(s, lane, r, run) for s in (0, 1) for lane in (0, 1) for r in (0, 1) for run in (0, 1)}
    assert len(seeds) == 16
    assert round_seed(0, 1, 2) == round_seed(0, 1, 2, 0)  # a fresh directory repeats its seed's draws


ZERO_JOINTS = """[scenario]
name = "zero_joints"
[module]
edge = 0.15
sphere_radius = 0.0975
mass = 1.5
[modules]
count = 1
[platform]
mass = 800.0
size = [1.2, 1.2, 1.2]
centre = [0.525, 0.525, -0.675]
[platform.ports]
p1 = { face = "+z", cell = [0, 0, 0] }
[initial]
stowed = [1]
docks = [{ a = "platform.p1", b = "m1.active.+x" }]
[[stages]]
duration = 0.2
accel_time = 0.05
motion = {}
"""


def test_a_mission_without_free_joints_runs_on_the_reference(tmp_path):
    from harness.sim.runner import run_engine

    (tmp_path / "zero.toml").write_text(ZERO_JOINTS)
    plan = compile_mission(tmp_path / "zero.toml")
    assert plan.tree.n_joints == 0
    assert run_engine(plan, "reference").status == "ok"


def test_a_mission_without_free_joints_runs_on_pybullet(tmp_path):
    from harness.sim.runner import run_engine

    (tmp_path / "zero.toml").write_text(ZERO_JOINTS)
    run = run_engine(compile_mission(tmp_path / "zero.toml"), "pybullet")
    assert run.status == "ok", run.message


# Findings of the fuzz campaigns, as Hypothesis shrank them (tests/fuzz_cases/, each file's header
# has the numbers at the time):
#   translating_stow: one module stowed at t = 0 on a platform that only translates: the angular
#       momentum scale was rounding noise, so the reference's relative drift was 1.0 and five engines'
#       event jumps 1.41 (fixed: the scale's floor, harness/model/metrics.py);
#   motionless_stage_torque_noise: a stage without joint motion whose reference torques are 3e-36 N m
#       of rounding: every engine's relative torque error was 1 (fixed: the torque scale's floors,
#       harness/results/summary.py);
#   first_order_long_chain: a 37-module chain, initial base spin: DART's and PyBullet's first-order
#       final base rate 0.012 deg/s is over the shipped 0.01 deg/s, inside the fuzz tolerances.
FUZZ_CASES = Path(__file__).parent / "fuzz_cases"


@pytest.mark.parametrize("name", ["translating_stow", "motionless_stage_torque_noise"])
def test_fixed_fuzz_findings_have_no_findings(name):
    from harness.results.assemble import assemble_result
    from harness.sim.runner import run_engine

    plan = compile_mission(FUZZ_CASES / f"{name}.toml")
    runs = [run_engine(plan, e) for e in ("reference", "rw", "pinocchio", "dart")]
    result = assemble_result(plan, runs, plan.dt)
    assert classify(result, runs, load_tolerances()) == []
    assert (result.summary["torque_error_rel"].fillna(0.0) < 1e-6).all()  # NaN: no free joint
    for run in runs:
        assert np.max(run.columns["angular_momentum_drift_rel"]) < (1e-12 if run.engine != "dart" else 5e-3), run.engine
        for jump in event_momentum_jumps(run):
            assert jump["angular"] < 1e-12 and jump["linear"] < 1e-12, (run.engine, jump)


def test_a_first_order_finding_is_inside_the_fuzz_tolerances_only():
    from harness.resources import FUZZ_TOLERANCES, shipped
    from harness.results.assemble import assemble_result
    from harness.results.compare import check
    from harness.sim.runner import run_engine

    plan = compile_mission(FUZZ_CASES / "first_order_long_chain.toml")
    runs = [run_engine(plan, e) for e in ("reference", "dart")]
    result = assemble_result(plan, runs, plan.dt)
    breaches = check(result, load_tolerances())
    assert [(v.engine, v.metric) for v in breaches] == [("dart", "final_base_rate_deg_s")]
    assert 0.01 < breaches[0].value < 0.02
    assert check(result, load_tolerances(shipped(FUZZ_TOLERANCES))) == []


def test_fuzz_tolerances_differ_from_the_shipped_ones_only_for_first_order_engines():
    from harness.resources import FUZZ_TOLERANCES, TOLERANCES, shipped

    shipped_tol, fuzz_tol = load_tolerances(shipped(TOLERANCES)), load_tolerances(shipped(FUZZ_TOLERANCES))
    assert set(fuzz_tol.engines) == set(shipped_tol.engines) and fuzz_tol.dt == shipped_tol.dt
    for engine in shipped_tol.engines:
        a = {m: t.tol for m, t in shipped_tol.engines[engine].items()}
        b = {m: t.tol for m, t in fuzz_tol.engines[engine].items()}
        assert set(a) == set(b), engine
        if engine in ("dart", "pybullet"):  # first order: the generator's envelope, never tighter
            assert all(b[m] >= a[m] for m in a) and any(b[m] > a[m] for m in a), engine
        else:
            assert a == b, engine


def test_fuzz_uses_the_fuzz_tolerances_by_default(monkeypatch, tmp_path):
    import harness.ops.fuzz.campaign as campaign

    seen = {}

    def fake_run_campaign(config, log=print):
        seen["path"] = config.tolerances.path
        raise SystemExit(0)

    monkeypatch.setattr(campaign, "run_campaign", fake_run_campaign)
    with pytest.raises(SystemExit):
        cli.main(["fuzz", "--engines", "rw", "--cases", "1", "--workers", "0", "--out", str(tmp_path / "f")])
    assert Path(seen["path"]).name == "fuzz_tolerances.toml"
