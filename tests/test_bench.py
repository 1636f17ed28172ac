"""``msr-harness bench``: the quick smoke run through the CLI, its Markdown tables, the native
measure, the robot cases, and the bench's error and fit helpers.

No timing assertions: times depend on the machine.  Accuracy assertions use real engine runs.
"""
import dataclasses
import json
import math
import re

import numpy as np
import pandas as pd
import pytest

from adapters.registry import EngineSpec, parse_spec
from harness.model.conventions import axis_angle_matrix, matrix_to_quat, quat_multiply
from harness.ops.bench.analysis import observed_order, scaling_exponent
from harness.ops.bench.cases import ROBOTS, generated_case, robot_case, robots_dir
from harness.ops.bench.command import CSV_COLUMNS, run_bench
from harness.ops.bench.errors import agreement, reference_scales, run_errors
from harness.ops.bench.measure import native_run, timed_run
from harness.ops.bench.settings import engine_specs

ENGINES = "reference,pinocchio,dart,broken=fake_engines:BrokenEngine"
GENERATED = ["chain10", "chain50", "tree10", "tree50"]
needs_robots = pytest.mark.skipif(robots_dir() is None, reason="example-robot-data is not installed")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from harness.cli import main

    out = tmp_path_factory.mktemp("bench")
    import contextlib
    import io

    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        rc = main(["bench", "--quick", "--engines", ENGINES, "--out", str(out), "--markdown"])
    return rc, out, buf.getvalue(), err.getvalue()


def test_quick_writes_csv_summary_json_html(quick):
    rc, out, stdout, stderr = quick
    # the broken engine measured nothing: the files are written, and the command says so and fails
    assert rc == 1
    assert stderr.splitlines()[-1].startswith("error: bench: no measurement of broken succeeded (first: ")
    for name in ("bench.csv", "bench_summary.csv", "bench.json", "bench.html"):
        assert (out / name).is_file(), name
    df = pd.read_csv(out / "bench.csv", keep_default_na=False, na_values=[""])
    assert list(df.columns) == CSV_COLUMNS
    assert set(df["measure"]) == {"mission", "mission_stepping", "scaling", "native", "accuracy"}
    labels = ["reference", "pinocchio", "dart", "broken"]
    assert list(dict.fromkeys(df["label"])) == labels
    robots = ["ur5_800kg"] if robots_dir() is not None else []
    for label in labels:
        for measure in ("scaling", "native"):
            sc = df[(df["label"] == label) & (df["measure"] == measure)]
            assert sorted(sc["case"]) == sorted(GENERATED + robots), (label, measure)
    # generated trees: N modules -> N + 1 bodies
    sc = df[(df["measure"] == "scaling") & df["kind"].isin(["chain", "tree"])]
    assert (sc["n_bodies"] == sc["n_modules"] + 1).all()
    acc = df[df["measure"] == "accuracy"]
    for label in ("pinocchio", "dart"):
        assert sorted(acc[acc["label"] == label]["dt"]) == pytest.approx([1e-3, 2e-3, 4e-3]), label
    # the broken engine fails on every measurement, with a one-line message, and the bench goes on
    bad = df[df["label"] == "broken"]
    assert (bad["status"] == "failed").all() and bad["message"].str.len().gt(0).all()
    assert not bad["message"].str.contains("\n").any()
    good = df[df["label"].isin(["reference", "pinocchio", "dart"]) & (df["measure"] != "native")]
    assert (good["status"] == "ok").all(), good[good["status"] != "ok"][["label", "measure", "message"]]
    assert (good["steps"] > 0).all() and (good["wall_s"] > 0).all()
    # ratios to Pinocchio: exactly 1 on its own rows
    pin = good[good["label"] == "pinocchio"]
    np.testing.assert_allclose(pin["ratio_to_pinocchio"], 1.0)
    # errors versus the reference on every non-reference run
    others = good[(good["label"] != "reference") & good["measure"].isin(["mission", "scaling", "accuracy"])]
    assert np.isfinite(others["attitude_error_deg"]).all() and np.isfinite(others["torque_error_rel"]).all()
    # native: measured (ratio = adapter cost over native cost) or unsupported with NaN and a message
    nat = df[df["label"].isin(["reference", "pinocchio", "dart"]) & (df["measure"] == "native")]
    assert nat["status"].isin(["ok", "unsupported"]).all(), nat[["label", "case", "status", "message"]]
    uns = nat[nat["status"] == "unsupported"]
    assert uns["native_us_per_step"].isna().all() and uns["message"].str.contains("native_step").all()
    for _, r in nat[nat["status"] == "ok"].iterrows():
        sc = good[(good["measure"] == "scaling") & (good["label"] == r["label"]) & (good["case"] == r["case"])]
        assert r["native_us_per_step"] > 0
        np.testing.assert_allclose(sc["adapter_to_native"], sc["us_per_step"] / r["native_us_per_step"], rtol=1e-8)
    # harness share of the mission: between 0 and 1
    mi = good[good["measure"] == "mission"]
    assert ((mi["harness_share"] > 0) & (mi["harness_share"] < 1)).all()
    # mission_stepping counts exactly the steps run_engine took; the timed parts add up to the total
    steps = good.pivot_table(index="label", columns="measure", values="steps", aggfunc="first")
    assert (steps["mission"] == steps["mission_stepping"]).all()
    parts = mi["step_s"] + mi["engine_sampling_s"] + mi["harness_s"] + mi["load_s"]
    np.testing.assert_allclose(parts, mi["wall_s"], rtol=1e-8)  # bench.csv writes 9 significant digits
    assert (mi["step_s"] > 0).all() and (mi["engine_sampling_s"] > 0).all()
    # the timed engine classes were registered for the runs only
    from adapters.registry import ENGINES

    assert not any(k.startswith("_bench_timed") for k in ENGINES)


def test_quick_summary_orders_and_exponents(quick):
    _, out, stdout, _ = quick
    s = pd.read_csv(out / "bench_summary.csv")

    def value(label, quantity, **kw):
        sel = s[(s["label"] == label) & (s["quantity"] == quantity)]
        for k, v in kw.items():
            sel = sel[sel[k] == v]
        assert len(sel) == 1, (label, quantity, kw)
        return float(sel["value"].iloc[0])

    # Pinocchio's RKMK4 is fourth order, DART's semi-implicit Euler first order (steps 4, 2, 1 ms)
    assert value("pinocchio", "observed_order_attitude") == pytest.approx(4.0, abs=0.3)
    assert value("dart", "observed_order_attitude") == pytest.approx(1.0, abs=0.2)
    assert value("pinocchio", "nominal_order") == 4 and value("dart", "nominal_order") == 1
    for label in ("reference", "pinocchio", "dart"):
        for kind in ("chain", "tree"):
            assert np.isfinite(value(label, "scaling_exponent", kind=kind))
    # stdout: the per-engine table with the ratios to Pinocchio
    assert "x pin" in stdout
    for label in ("reference", "pinocchio", "dart"):
        assert any(line.startswith(label) for line in stdout.splitlines())
    assert "flagged runs:" in stdout and "broken" in stdout
    info = json.loads((out / "bench.json").read_text())
    assert info["settings"]["quick"] is True and len(info["load_average_start"]) == 3
    assert info["lock"]["checked"] > 0 and info["lock"]["matches"] == (not info["lock"]["differs"])
    assert info["packages"]["numpy"] == np.__version__


def test_quick_html_is_self_contained(quick):
    _, out, _, _ = quick
    page = (out / "bench.html").read_text()
    assert "<script src" not in page, "plotly.js must be embedded, not loaded from a CDN"
    assert "Plotly.newPlot" in page and len(page) > 1_000_000  # plotly.js itself is ~4 MB
    for title in ("Mission", "Scaling with module count", "Native cost", "Accuracy per cost", "Convergence",
                  "Flagged runs") + (("Robots",) if robots_dir() is not None else ()):
        assert f"<h2>{title}</h2>" in page
    for label in ("pinocchio", "dart", "broken"):
        assert label in page


def test_errors_and_agreement_flag_a_perturbed_run():
    """run_errors() measures a 1 deg turn of the final base attitude from the runs' columns;
    agreement() flags it."""
    case = generated_case("chain", 10, horizon=0.05)
    ref = timed_run(case.plan, EngineSpec("reference"), 1e-3).run
    assert ref.status == "ok" and ref.completed
    scales = reference_scales(ref)
    assert scales.attitude_deg > 0 and scales.torque > 0
    same = run_errors(ref, ref)
    assert same["attitude_error_deg"] == 0.0 and same["torque_error_rel"] == 0.0
    cols = {k: np.array(v, copy=True) for k, v in ref.columns.items()}
    quat = np.array([cols[c][-1] for c in ("base_qw", "base_qx", "base_qy", "base_qz")])
    turn = matrix_to_quat(axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.radians(1.0)))
    for c, v in zip(("base_qw", "base_qx", "base_qy", "base_qz"), quat_multiply(turn, quat)):
        cols[c][-1] = v
    taus = [c for c in cols if c.startswith("tau_")]
    tau = np.array([cols[c][-1] for c in taus])
    for c in taus:
        cols[c][-1] *= 1.1
    bad = dataclasses.replace(ref, columns=cols)
    err = run_errors(bad, ref)
    assert err["attitude_error_deg"] == pytest.approx(1.0, rel=1e-9)
    assert err["torque_error_rel"] == pytest.approx(0.1 * np.max(np.abs(tau)) / scales.torque, rel=1e-9)
    reason = agreement(err, scales.attitude_deg)
    assert "base attitude" in reason
    assert agreement(same, scales.attitude_deg) == ""
    # an incomplete run has no errors (its last row is not the case's end)
    assert np.isnan(run_errors(dataclasses.replace(bad, completed=False), ref)["attitude_error_deg"])


def test_every_timed_measurement_is_one_run_engine_run(monkeypatch):
    """Scaling rows come from harness.sim.runner.run_engine on the timed engine (the reference's run
    is reused as its first repeat); native rows time native_step with no harness around it."""
    import harness.sim.runner as runner

    calls = []
    real = runner.run_engine

    def counting(plan, engine, *args, **kwargs):
        calls.append((plan.name, type(engine).__name__, kwargs.get("budget_s")))
        return real(plan, engine, *args, **kwargs)

    monkeypatch.setattr(runner, "run_engine", counting)
    engines = "pinocchio,native=fake_engines:NativeStepEngine,none=fake_engines:NoNativeStepEngine," \
              "nie=fake_engines:NativeNotImplementedEngine"
    df, summary, info = run_bench(engines, quick=True, log=lambda *a: None, measures=("scaling", "native"),
                                  kinds=("chain",), ns=(10,), repeats=2)
    sc = df[df["measure"] == "scaling"]
    assert len(sc) == 2 * 5 and (sc["status"] == "ok").all(), sc[["label", "status", "message"]]
    assert len(calls) == len(sc)  # the reference's first repeat is the reference run of the case
    assert {c[1] for c in calls} == {"TimedEngine"}
    budgets = [c[2] for c in calls]
    assert budgets.count(None) == 1 and budgets.count(20.0) == len(sc) - 1  # only the reference run is unbudgeted
    nat = df[df["measure"] == "native"].set_index("label")
    assert nat.loc["native", "status"] == "ok"
    assert nat.loc["native", "native_us_per_step"] > 0 and nat.loc["native", "steps"] == 3 * 15
    best = sc[sc["label"] == "native"]["us_per_step"].min()
    assert nat.loc["native", "adapter_to_native"] == pytest.approx(best / nat.loc["native", "native_us_per_step"])
    for label in ("none", "nie", "reference"):
        assert nat.loc[label, "status"] == "unsupported" and math.isnan(nat.loc[label, "native_us_per_step"])
    assert "no native step for this engine" in nat.loc["nie", "message"]
    q = summary[(summary["label"] == "native") & (summary["quantity"] == "adapter_to_native")]
    assert len(q) == 1 and q["value"].iloc[0] == pytest.approx(nat.loc["native", "adapter_to_native"])
    # the Markdown native table: the fake engine's row carries those numbers, the others say why not
    from harness.ops.bench.markdown import bench_markdown

    md = bench_markdown(df, summary, info)
    section = md[md.index("### Native cost per step and the adapter's ratio to it: chain"):]
    cells = next(line for line in section.splitlines() if line.startswith("| native |")).strip("|").split("|")
    assert float(cells[1]) == pytest.approx(nat.loc["native", "native_us_per_step"], rel=5e-4)
    assert float(cells[2]) == pytest.approx(nat.loc["native", "adapter_to_native"], abs=5e-3)
    assert "- `nie` (chain10): unsupported: NotImplementedError: no native step for this engine" in section


def test_native_run_times_consecutive_steps():
    """native_run: warm-up through advance, then blocks of consecutive native_step calls; the native
    cost is the minimum over the blocks; a finished native run leaves the engine's state at the end of
    the last block (checked through the simulated time covered)."""
    case = generated_case("chain", 10, horizon=0.05)
    spec = parse_spec("native=fake_engines:NativeStepEngine")
    nr = native_run(case.plan, spec, 1e-3, warmup_steps=5, steps=10, repeats=4)
    assert nr.status == "ok", nr.message
    assert len(nr.repeat_us) == 4 and nr.steps == 40
    assert nr.us_per_step == min(nr.repeat_us) > 0
    assert nr.sim_s == pytest.approx(40 * 1e-3, abs=1e-12)
    # blocks shrink to fit the case's 50 steps
    nr = native_run(case.plan, spec, 1e-3, warmup_steps=5, steps=100, repeats=3)
    assert nr.status == "ok" and nr.steps == 3 * 15
    bad = native_run(case.plan, parse_spec("broken=fake_engines:BrokenEngine"), 1e-3, 5, 10, 3)
    assert bad.status == "failed" and bad.message and math.isnan(bad.us_per_step)


@needs_robots
def test_robot_cases_move_every_joint_on_their_platform():
    """UR5 and Panda on an 800 kg platform, Z1 on a 50 kg one; every revolute joint turns 30 deg and
    every prismatic joint slides 2 cm over the 1 s trapezoid."""
    from harness.mission.urdf_robot import load_urdf_robot

    for name, mass in (("ur5", 800.0), ("panda", 800.0), ("z1", 50.0)):
        case = robot_case(name, horizon=1.0)
        assert case.kind == "robots" and case.name == f"{name}_{mass:g}kg"
        tree = case.plan.tree
        free, _ = load_urdf_robot(robots_dir() / ROBOTS[name].urdf)
        assert tree.total_mass == pytest.approx(free.total_mass + mass, rel=1e-12)
        assert case.n_modules == tree.n_joints == free.n_joints and case.sim_s == pytest.approx(1.0)
        moving = case.plan.stages[0].moving
        assert set(moving) == set(tree.joint_names)
        for j in tree.joints:
            want = 0.02 if j.kind == "prismatic" else math.radians(30.0)
            assert moving[j.name] == pytest.approx(want, rel=1e-12), (name, j.name)
    assert any(j.kind == "prismatic" for j in robot_case("panda", 0.1).plan.tree.joints)
    assert robot_case("z1", 0.1).sim_s == pytest.approx(0.1)


def test_markdown_tables_carry_provenance_and_the_csv_numbers(quick):
    """bench.md: a dated section stating the quick run; every table headed by date, commit, cores,
    CPU model and load averages; table cells equal the bench.csv values they came from."""
    from harness.ops.bench.markdown import cpu_model

    _, out, _, _ = quick
    md = (out / "bench.md").read_text()
    df = pd.read_csv(out / "bench.csv", keep_default_na=False, na_values=[""])
    info = json.loads((out / "bench.json").read_text())
    lines = md.splitlines()
    assert re.match(r"## \d{4}-\d{2}-\d{2} \d{2}:\d{2} UTC: quick bench$", lines[0])
    assert "quick run" in md
    tables = [i for i, line in enumerate(lines) if line.startswith("### ")]
    titles = [lines[i] for i in tables]
    for title in ("### Mission: time split per engine", "### Cost per step and ratio to Pinocchio: chain",
                  "### Cost per step and ratio to Pinocchio: tree", "### Observed orders", "### Scaling exponents"):
        assert title in titles, title
    assert any(t.startswith("### Native cost per step and the adapter's ratio to it") for t in titles)
    la = info["load_average_start"][0], info["load_average_end"][0]
    for i in tables:
        head = lines[i + 2]
        assert head.startswith("*" + lines[0][3:19]), head
        assert f"commit `{info['git_revision'][:12]}" in head
        assert f"{info['cpu_count']} cores, {cpu_model()}" in head
        assert f"load average {la[0]:.3g} at start, {la[1]:.3g} at end" in head

    def row(title, first):
        i = lines.index(title)
        header = next(line for line in lines[i:] if line.startswith("| "))
        cells = next(line for line in lines[i:] if line.startswith(f"| {first} |"))
        split = lambda line: [c.strip() for c in line.strip("|").split("|")]  # noqa: E731
        return dict(zip(split(header), split(cells)))

    mi = df[(df["measure"] == "mission") & (df["label"] == "pinocchio")].iloc[0]
    r = row("### Mission: time split per engine", "pinocchio")
    for col, key in (("wall s", "wall_s"), ("load s", "load_s"), ("step s", "step_s"),
                     ("engine sampling s", "engine_sampling_s"), ("harness s", "harness_s")):
        assert float(r[col]) == pytest.approx(mi[key], rel=5e-4), col
    assert float(r["harness share"].rstrip("%")) == pytest.approx(100 * mi["harness_share"], rel=5e-3)
    r = row("### Cost per step and ratio to Pinocchio: chain", "dart")
    for case in ("chain10", "chain50"):
        sc = df[(df["measure"] == "scaling") & (df["label"] == "dart") & (df["case"] == case)]
        assert float(r[f"{case} us/step"]) == pytest.approx(sc["us_per_step"].min(), rel=5e-4)
        assert float(r[f"{case} x pin"]) == pytest.approx(sc["ratio_to_pinocchio"].median(), abs=5e-3)
    r = row("### Cost per step and ratio to Pinocchio: chain", "broken")
    assert r["chain10 us/step"] == "–"


def test_fits():
    ns = np.array([10, 25, 50, 100, 200])
    assert scaling_exponent(ns, 3.0 * ns**1.5) == pytest.approx(1.5, abs=1e-12)
    dts = np.array([8e-3, 4e-3, 2e-3, 1e-3, 5e-4])
    errs = 2.0 * dts**4
    errs[-1] = 1e-16  # at the noise floor: left out
    p, detail = observed_order(dts, errs, 1.0)
    assert p == pytest.approx(4.0, abs=1e-9) and "0.5" not in detail
    assert np.isnan(observed_order(dts, np.full(5, 1e-14), 1.0)[0])


def test_engine_specs_parse_options():
    specs, notes = engine_specs("pinocchio,mujoco:integrator=euler,drake:plant=discrete,accuracy=1e-6", quick=True)
    assert [s.label for s in specs] == ["reference", "pinocchio", "mujoco:integrator=euler",
                                        "drake:plant=discrete,accuracy=1e-06"]
    assert specs[3].kwargs == {"plant": "discrete", "accuracy": 1e-6}
    assert any("reference" in n for n in notes)


@pytest.mark.parametrize("args", [["--kinds", "ring"], ["--repeats", "0"], ["--engines", "bogus"],
                                  ["--engines", "mujoco:integrator"], ["--engines", "rw:kernel=bogus"],
                                  ["--measures", "speed"], ["--budget", "-1"],
                                  ["--robots", "atlas"], ["--kinds", ""], ["--markdown", "."]])
def test_bad_arguments_one_line_exit_2_no_output(tmp_path, capsys, args):
    from harness.cli import main

    out = tmp_path / "bench"
    assert main(["bench", "--quick", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert not out.exists()
