"""The motion planner (harness.ops.planner, ``msr-harness plan``): paths, model, constraints, the
planned scenario, the command line.

Fast cases: the paper mission's first stage shortened to 5 s, planned on its moving joints with one
interior knot and a few SLSQP iterations.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.mission.plan import compile_mission, single_stage_plan
from harness.mission.scenario import parse_scenario_bytes
from harness.model.profiles import QuinticSegments
from harness.model.tree import TreeState
from harness.ops.planner.baselines import best_sequential, sequential_path
from harness.ops.planner.limits import JointLimits
from harness.ops.planner.mission import PlanSettings, plan_mission
from harness.ops.planner.optimise import optimise_stage
from harness.ops.planner.paths import KnotPath, quintic_coefficients
from harness.ops.planner.problem import StageProblem
from harness.ops.planner.scenario_writer import shortened_toml
from harness.sim.runner import run_engine

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_mission.toml"
FAST = PlanSettings(knots=1, iterations=10, moving_only=True, stages=1)


@pytest.fixture(scope="module")
def stage1_file(tmp_path_factory) -> Path:
    """The paper mission's first stage, lasting 5 s (ramps scaled alike)."""
    p = tmp_path_factory.mktemp("planner") / "stage1_5s.toml"
    p.write_text(shortened_toml(PAPER, 1, 5.0))
    return p


@pytest.fixture(scope="module")
def planned(stage1_file):
    return plan_mission(stage1_file, FAST)


def _stage_run(stage, motion, engine):
    n = stage.tree.n_joints
    state = TreeState(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3),
                      np.array(stage.motion.q0, dtype=float), np.zeros(n))
    run = run_engine(single_stage_plan("planner-test", stage.tree, state, motion, stage.end), engine)
    assert run.status == "ok", run.message
    return run.frame()


def test_quintic_segments_are_the_scenario_tables_polynomials():
    rng = np.random.default_rng(3)
    knots = np.array([0.0, 0.7, 1.9, 3.0])
    p, v, a = rng.normal(size=(3, 4))
    ours = KnotPath(("m1",), knots, p[None] - p[0], v[None], a[None])
    ref = QuinticSegments(knots, p, v, a)
    t = np.linspace(0, 3, 301)[:-1]  # (the profile holds from the last knot on)
    q, qd, qdd = ours.sample(t)
    want = np.array([ref.evaluate(x) for x in t]).T
    assert np.allclose(q[0], want[0], atol=1e-12) and np.allclose(qd[0], want[1], atol=1e-11)
    assert np.allclose(qdd[0], want[2], atol=1e-10)
    c = quintic_coefficients(2.0, 1.0, 0.5, -0.25, 3.0, -1.0, 0.5)
    h = 2.0
    assert np.isclose(np.polyval(c[::-1], h), 3.0) and np.isclose(np.polyval(np.polyder(c[::-1]), h), -1.0)


def test_limits_from_the_motor_claims():
    plan = compile_mission(PAPER)
    lim = JointLimits.from_claims(plan.claims)
    assert math.isclose(math.degrees(lim.rate), 384.0) and lim.power == 23.2
    assert math.isclose(lim.torque, 4 * 23.2 / math.radians(384.0))  # 13.85 N m: the DC motor's stall torque
    assert math.isclose(math.degrees(lim.accel), 768.0)


def test_model_attitude_matches_the_rw_engine_and_the_reference(stage1_file):
    plan = compile_mission(stage1_file)
    st = plan.stages[0]
    pr = StageProblem(plan, st, JointLimits.from_claims(plan.claims), knots=2)
    x = np.random.default_rng(0).normal(scale=0.3, size=pr.param.size)
    path = pr.param.path(x)
    trace = pr.model.trace(path)
    df = _stage_run(st, pr.model.motion(path), "reference")
    ref_final = df["base_attitude_deg"].iloc[-1]
    assert abs(math.degrees(trace.final_attitude) - ref_final) < 1e-3 * max(ref_final, 1e-3) + 1e-6
    assert math.degrees(trace.max_attitude) <= df["base_attitude_deg"].max() + 1e-6
    assert math.degrees(trace.max_attitude) > 0.9 * df["base_attitude_deg"].max()


def test_geometry_puts_the_modules_in_their_lattice_cells():
    plan = compile_mission(PAPER)
    for st in plan.stages:
        pr = StageProblem(plan, st, JointLimits.from_claims(plan.claims), knots=1, moving_only=True)
        g = pr.geometry
        c = g.centres(np.array([st.motion.evaluate(st.end)[0]]))[0]
        cells = np.array([st.lattice.cells_end[m] for m in g.modules])
        assert np.allclose((c - c[0]) / plan.source.edge, cells - cells[0], atol=1e-9)
        # the paper's own motion rests on the deck (clearance 0) and never goes through it
        m = pr.measures(pr.param.path(np.zeros(pr.param.size)))
        assert m["deck_cells"].min() > -1e-9
        assert m["closest_cells"].min() >= pr.clearance_cells


def test_planned_motion_reaches_the_end_angles_exactly(planned):
    src, out = planned.plan.stages[0], planned.planned_plan.stages[0]
    q_src, q_out = src.motion.evaluate(src.end)[0], out.motion.evaluate(out.end)[0]
    assert np.max(np.abs(q_src - q_out)) < 1e-9
    path = planned.stages[0].optimum.path
    assert path.displacements == pytest.approx(src.moving, abs=1e-15)
    assert np.all(path.velocities[:, [0, -1]] == 0) and np.all(path.accelerations[:, [0, -1]] == 0)


@pytest.mark.parametrize("engine", ["rw", "reference"])
def test_planned_attitude_is_lower_than_the_trapezoids(planned, engine):
    """On the planner's own model (the R-W engine) and on the momentum-map reference."""
    trap = run_engine(planned.plan, engine).frame()["base_attitude_deg"].max()
    ours = run_engine(planned.planned_plan, engine).frame()["base_attitude_deg"].max()
    assert ours < 0.8 * trap
    assert planned.stages[0].optimum.feasible and not planned.stages[0].fallback


def test_planned_scenario_compiles_and_round_trips(planned, stage1_file, tmp_path):
    f = tmp_path / "planned.toml"
    f.write_text(planned.planned_text)
    plan = compile_mission(f)  # the lattice check on the written paths
    assert plan.name.endswith("_planned")
    path = planned.stages[0].optimum.path
    st = plan.stages[0]
    motion = StageProblem(plan, st, planned.limits, knots=1).model.motion(path)
    for t in np.linspace(st.start, st.end, 41):
        a, b = st.motion.evaluate(t), motion.evaluate(t)
        assert all(np.allclose(x, y, atol=1e-9) for x, y in zip(a, b))
    # written again from the parsed file: the same text
    from harness.ops.planner.scenario_writer import planned_toml
    again = planned_toml(stage1_file, plan, {0: path}, "_planned", plan.source.assumptions["planned_motion"],
                         {0: "planned: max base attitude on the planner's model "
                             f"{planned.stages[0].optimum.max_attitude_deg:.4f} deg, final "
                             f"{planned.stages[0].optimum.measures['final_deg']:.4f} deg"}, 1)
    assert compile_mission(parse_scenario_bytes(again.encode(), stage1_file)).checksum


def test_collision_sweep_rejects_a_path_through_the_platform(stage1_file):
    """Swinging the whole arm about module 1's joint and back (the end angles unchanged) puts modules
    through the deck in one direction: the optimiser's sweep constraints and the lattice check of the
    written scenario both refuse it; the straight line between the end angles passes."""
    from harness.errors import ScenarioError
    from harness.ops.planner.baselines import sweep_ok
    from harness.ops.planner.scenario_writer import planned_toml

    plan = compile_mission(stage1_file)
    pr = StageProblem(plan, plan.stages[0], JointLimits.from_claims(plan.claims), knots=1)
    x = np.zeros(pr.param.size).reshape(len(pr.param.joints), 1, 2)
    straight = pr.measures(pr.param.path(x.ravel()))
    assert np.all(pr.constraint_vector(straight)[-straight["module_deck_cells"].size - straight["pair_cells"].size:]
                  >= -1e-9)
    clearances = []
    for swing in (-1.0, 1.0):
        x[pr.param.joints.index("m1"), 0, 0] = swing
        m = pr.measures(pr.param.path(x.ravel()))
        clearances.append((m["deck_cells"].min(), swing, m))
    low, swing, m = min(clearances, key=lambda c: c[0])
    assert low < -0.1  # a module centre a tenth of a cell inside the deck's keep-out
    assert not sweep_ok(pr, m) and pr.constraint_vector(m).min() < 0
    x[pr.param.joints.index("m1"), 0, 0] = swing
    text = planned_toml(stage1_file, plan, {0: pr.param.path(x.ravel())}, "_through", "a path through the deck", None, 1)
    with pytest.raises(ScenarioError):
        compile_mission(parse_scenario_bytes(text.encode(), stage1_file))


def test_sequential_schedule_moves_one_joint_at_a_time(stage1_file):
    plan = compile_mission(stage1_file)
    pr = StageProblem(plan, plan.stages[0], JointLimits.from_claims(plan.claims), knots=1, moving_only=True)
    seq = best_sequential(pr)
    assert seq.orders_tried == 24
    _q, qd, _ = seq.path.sample(np.linspace(0, 5, 501))
    assert np.all(np.sum(np.abs(qd) > 1e-12, axis=0) <= 1)
    assert seq.path.displacements == pytest.approx(plan.stages[0].moving, abs=1e-15)
    p = sequential_path(seq.order, plan.stages[0].moving, 5.0)
    assert np.isclose(pr.measures(p)["attitude_deg"].max(), seq.max_attitude_deg)


def test_optimiser_improves_the_model_and_keeps_the_constraints(stage1_file):
    plan = compile_mission(stage1_file)
    pr = StageProblem(plan, plan.stages[0], JointLimits.from_claims(plan.claims), knots=1, moving_only=True)
    r = optimise_stage(pr, "max-attitude", 0.32, 10)
    assert r.feasible and r.max_attitude_deg < 0.8 * np.max(r.start_measures["attitude_deg"])
    assert np.all(pr.constraint_vector(r.measures) >= -1e-7)
    f = optimise_stage(pr, "final-attitude", 0.32, 10)
    assert f.measures["final_deg"] < r.start_measures["final_deg"]


def test_plan_command_writes_the_planned_scenario_and_the_report(stage1_file, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["plan", str(stage1_file), "--knots", "1", "--iterations", "6", "--moving-only", "--engines", "rw",
                 "--in-process", "--out", str(out)])
    assert code in (0, 1)
    for name in ("planned.toml", "sequential.toml", "trapezoid.toml", "plan.csv", "plan.json", "index.html"):
        assert (out / name).is_file()
    import pandas as pd

    table = pd.read_csv(out / "plan.csv")
    whole = table[table["stage"].astype(str) == "all"].set_index(["variant", "engine"])
    assert whole.loc[("planned", "rw"), "max_base_attitude_deg"] < whole.loc[("trapezoid", "rw"), "max_base_attitude_deg"]
    # the planned motion keeps the motor's rate, torque and power on the engine, not only on the model
    assert whole.loc[("planned", "rw"), ["rate_ok", "torque_ok", "power_ok"]].all()
    planned_plan = compile_mission(out / "planned.toml")
    assert planned_plan.stages[0].motion.profiles
    # the first-order engines get a tenth of the step in the written scenarios (scenario.engine_dt)
    assert planned_plan.engine_dt == {"dart": planned_plan.dt / 10, "pybullet": planned_plan.dt / 10}
    assert compile_mission(out / "sequential.toml").engine_dt == planned_plan.engine_dt
    assert compile_mission(out / "trapezoid.toml").engine_dt == {}
    assert main(["check", str(out / "runs" / "planned")]) in (0, 1)
    assert "Planned joint paths" in (out / "index.html").read_text()


@pytest.mark.parametrize("args, words", [
    (["--objective", "fastest"], "--objective"),
    (["--limit-deg", "-1"], "--limit-deg"),
    (["--stages", "4"], "--stages"),
    (["--knots", "0"], "--knots"),
    (["--evaluations", "0"], "--evaluations"),
    (["--max-wall-s", "0"], "--max-wall-s"),
    (["--dt", "-0.001"], "--dt"),
    (["--first-order-dt", "-0.0001"], "--first-order-dt"),
    (["--durations", "4,x"], "--durations"),
    (["--engines", "nosuch"], "nosuch"),
])
def test_bad_options_are_one_line_and_write_nothing(args, words, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["plan", str(PAPER), "--out", str(out)] + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and words in err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_output_under_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["plan", str(PAPER), "--out", str(f / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_a_spent_budget_keeps_the_best_point_visited(stage1_file):
    """With no model runs left the optimiser ends at its first iteration, and still returns a path
    meeting the constraints, no worse than its start (the straight line)."""
    plan = compile_mission(stage1_file)
    pr = StageProblem(plan, plan.stages[0], JointLimits.from_claims(plan.claims), knots=1, moving_only=True)
    r = optimise_stage(pr, "max-attitude", 0.32, 50, evaluations=0)
    assert r.iterations == 1 and r.stop == "evaluations" and r.feasible
    assert r.max_attitude_deg <= np.max(r.start_measures["attitude_deg"]) + 1e-12


def test_the_counts_end_the_iterations_and_say_so(stage1_file):
    """``iterations`` ends SLSQP at that many iterations; ``evaluations`` at the end of the first
    iteration whose model runs reach it (one Jacobian, 8 runs here, and a line search beyond it at
    most); each result says which ended it, and the same counts give the same point."""
    plan = compile_mission(stage1_file)
    pr = StageProblem(plan, plan.stages[0], JointLimits.from_claims(plan.claims), knots=1, moving_only=True)
    r = optimise_stage(pr, "max-attitude", 0.32, 3)
    assert r.iterations == 3 and r.stop == "iterations" and "iteration limit" in r.message
    e = optimise_stage(pr, "max-attitude", 0.32, 50, evaluations=30)
    assert e.stop == "evaluations" and "model-run budget" in e.message and e.evaluation_budget == 30
    assert 30 <= int(e.message.split(": ")[1].split()[0]) <= 30 + 2 * (pr.param.size + 1) + 10
    assert e.iterations < 50
    again = optimise_stage(pr, "max-attitude", 0.32, 50, evaluations=30)
    assert again.x.tobytes() == e.x.tobytes() and again.evaluations == e.evaluations


def test_the_result_does_not_depend_on_the_jacobian_threads(stage1_file):
    """The Jacobian's columns are whole model runs put in their places: one thread or three give the
    same Jacobian and the same optimum, bit for bit."""
    from harness.ops.planner.optimise import _Evaluator

    plan = compile_mission(stage1_file)
    pr = StageProblem(plan, plan.stages[0], JointLimits.from_claims(plan.claims), knots=2, moving_only=True)
    x = np.random.default_rng(5).normal(scale=0.2, size=pr.param.size)
    assert _Evaluator(pr, 1).jacobian(x).tobytes() == _Evaluator(pr, 3).jacobian(x).tobytes()
    a = optimise_stage(pr, "max-attitude", 0.32, 4, workers=1)
    b = optimise_stage(pr, "max-attitude", 0.32, 4, workers=3)
    assert a.x.tobytes() == b.x.tobytes() and a.history == b.history


def test_the_same_plan_twice_writes_the_same_scenarios(stage1_file, planned):
    """Planning is set by counts: a second plan of the same scenario and settings (here on other
    threads) gives the same planned, sequential and trapezoid texts, byte for byte; the wall and CPU
    times are the result's measurements only and appear in none of them."""
    import dataclasses

    again = plan_mission(stage1_file, dataclasses.replace(FAST, workers=3))
    assert again.planned_text == planned.planned_text
    assert again.sequential_text == planned.sequential_text and again.trapezoid_text == planned.trapezoid_text
    assert "wall" not in planned.planned_text and "cpu" not in planned.planned_text.lower()


def test_the_model_run_budget_is_shared_by_the_stages(stage1_file):
    """Each stage gets its share of what the earlier stages left, in proportion to its weight."""
    from harness.ops.planner.mission import stage_share

    assert stage_share(1000, [3.0, 1.0]) == 750 and stage_share(250, [1.0]) == 250
    assert stage_share(-5, [1.0, 1.0]) == 0 and stage_share(999, [1.0, 1.0, 1.0]) == 333
    res = plan_mission(stage1_file, PlanSettings(knots=1, iterations=50, moving_only=True, stages=1, evaluations=25))
    o = res.stages[0].optimum
    assert o.evaluation_budget == 25 and o.stop == "evaluations" and res.evaluations == o.evaluations


def test_the_wall_time_guard_ends_the_plan_with_an_error_and_no_output(stage1_file, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["plan", str(stage1_file), "--knots", "1", "--moving-only", "--engines", "rw", "--in-process",
                 "--max-wall-s", "0.001", "--out", str(out)])
    assert code == 1
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error: ")]
    assert len(err) == 1 and "--max-wall-s 0.001" in err[0] and "no output was written" in err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_command_line_defaults_are_the_planners():
    from harness.ops.planner import command, mission

    assert command.DEFAULT_ITERATIONS == mission.DEFAULT_ITERATIONS == mission.PlanSettings().iterations
    assert command.DEFAULT_EVALUATIONS == mission.DEFAULT_EVALUATIONS == mission.PlanSettings().evaluations


def test_a_time_scaled_path_keeps_its_attitude_and_scales_its_peaks(stage1_file):
    """Run twice as slowly, the same joint path turns the base the same (zero momentum: the attitude
    depends on the path only) with rates halved, accelerations and torques quartered and power an
    eighth; time_scaled_duration gives the duration that puts the binding peak at its limit."""
    from harness.ops.planner.mission import time_scaled_duration
    from harness.ops.planner.paths import KnotPath

    plan = compile_mission(stage1_file)
    limits = JointLimits.from_claims(plan.claims)
    fast = StageProblem(plan, plan.stages[0], limits, knots=2)
    rng = np.random.default_rng(3)
    x = rng.normal(scale=0.3, size=fast.param.size)
    p = fast.param.path(x)
    m1 = fast.measures(p)
    slow_plan = compile_mission(parse_scenario_bytes(shortened_toml(PAPER, 1, 10.0).encode(), stage1_file))
    slow = StageProblem(slow_plan, slow_plan.stages[0], limits, knots=2)
    assert slow.stage.duration == 2 * fast.stage.duration
    p2 = KnotPath(p.joints, 2 * p.knots, p.positions, p.velocities / 2, p.accelerations / 4)
    m2 = slow.measures(p2)
    np.testing.assert_allclose(m2["attitude_deg"].max(), m1["attitude_deg"].max(), rtol=2e-3)
    np.testing.assert_allclose(m2["rate"], m1["rate"] / 2, rtol=1e-9)
    np.testing.assert_allclose(m2["accel"], m1["accel"] / 4, rtol=1e-9)
    np.testing.assert_allclose(m2["torque"], m1["torque"] / 4, rtol=2e-3)
    np.testing.assert_allclose(m2["power"], m1["power"] / 8, rtol=2e-3)
    T = time_scaled_duration(m1, fast.stage.duration)
    k = fast.stage.duration / T
    peaks = [m1["rate"].max() * k, m1["accel"].max() * k ** 2, m1["torque"].max() * k ** 2, m1["power"].max() * k ** 3]
    assert max(peaks) == pytest.approx(1.0)


def test_tradeoff_rows_give_the_time_scaled_shortest_duration(stage1_file):
    from harness.ops.planner.mission import duration_tradeoff, time_scaled_duration

    rows = duration_tradeoff(stage1_file, [6.0], FAST)
    assert len(rows) == 1 and rows[0]["duration_s"] == 6.0
    res = plan_mission(stage1_file, FAST, stage_duration=6.0)
    expected = time_scaled_duration(res.stages[0].optimum.measures, 6.0)
    assert 0 < rows[0]["path_min_duration_s"] and np.isfinite(rows[0]["path_min_duration_s"])
    assert rows[0]["path_min_duration_s"] == pytest.approx(expected, rel=1e-9)  # the optimiser is deterministic


def test_the_projection_brings_a_point_just_through_the_deck_back_onto_the_constraints(stage1_file):
    """A swing of module 1's joint that puts modules a few millimetres through the deck: the projection
    (SLSQP on the per-sample constraints) ends at a point meeting every constraint, near the start."""
    from harness.ops.planner.optimise import _Evaluator, feasible, project

    plan = compile_mission(stage1_file)
    pr = StageProblem(plan, plan.stages[0], JointLimits.from_claims(plan.claims), knots=1)
    x = np.zeros(pr.param.size).reshape(len(pr.param.joints), 1, 2)
    x[pr.param.joints.index("m1"), 0, 0] = 0.005
    x = x.ravel()
    m = pr.measures(pr.param.path(x))
    assert -1.0 < pr.constraint_vector(m).min() < -0.1 and not feasible(pr, m)
    ev = _Evaluator(pr, 2)
    xp = project(ev, x, pr.param.bounds(pr.limits.rate))
    mp = pr.measures(pr.param.path(xp))
    assert feasible(pr, mp) and np.max(np.abs(xp - x)) < 0.05 and ev.count > 1
