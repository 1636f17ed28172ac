"""``msr-harness bench``: the quick smoke run through the CLI, and the bench's error and fit helpers.

No timing assertions: times depend on the machine.  Accuracy assertions use real engine runs.
"""
import json

import numpy as np
import pandas as pd
import pytest

from harness.ops.bench import (
    CSV_COLUMNS,
    EngineSpec,
    Sim,
    agreement,
    engine_specs,
    errors,
    generated_case,
    observed_order,
    reference_solution,
    scaling_exponent,
    simulate,
)
from harness.model.conventions import axis_angle_matrix, matrix_to_quat, quat_multiply

ENGINES = "reference,pinocchio,dart,mujoco:integrator=bogus"


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    from harness.cli import main

    out = tmp_path_factory.mktemp("bench")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["bench", "--quick", "--engines", ENGINES, "--out", str(out)])
    return rc, out, buf.getvalue()


def test_quick_writes_csv_summary_json_html(quick):
    rc, out, stdout = quick
    assert rc == 0
    for name in ("bench.csv", "bench_summary.csv", "bench.json", "bench.html"):
        assert (out / name).is_file(), name
    df = pd.read_csv(out / "bench.csv", keep_default_na=False, na_values=[""])
    assert list(df.columns) == CSV_COLUMNS
    assert set(df["measure"]) == {"mission", "mission_stepping", "scaling", "accuracy"}
    labels = ["reference", "pinocchio", "dart", "mujoco:integrator=bogus"]
    assert list(dict.fromkeys(df["label"])) == labels
    for label in labels:
        sc = df[(df["label"] == label) & (df["measure"] == "scaling")]
        assert sorted(sc["case"]) == ["chain10", "chain50", "tree10", "tree50"], label
    # generated trees: N modules -> N + 1 bodies
    sc = df[df["measure"] == "scaling"]
    assert (sc["n_bodies"] == sc["n_modules"] + 1).all()
    acc = df[df["measure"] == "accuracy"]
    for label in ("pinocchio", "dart"):
        assert sorted(acc[acc["label"] == label]["dt"]) == pytest.approx([1e-3, 2e-3, 4e-3]), label
    # the bogus option fails on every measurement, with a one-line message, and the bench goes on
    bad = df[df["label"] == "mujoco:integrator=bogus"]
    assert (bad["status"] == "failed").all() and bad["message"].str.len().gt(0).all()
    assert not bad["message"].str.contains("\n").any()
    good = df[df["label"].isin(["reference", "pinocchio", "dart"])]
    assert (good["status"] == "ok").all(), good[good["status"] != "ok"][["label", "measure", "message"]]
    assert (good["steps"] > 0).all() and (good["wall_s"] > 0).all()
    # ratios to Pinocchio: exactly 1 on its own rows
    pin = good[good["label"] == "pinocchio"]
    np.testing.assert_allclose(pin["ratio_to_pinocchio"], 1.0)
    # errors versus the reference on every non-reference run
    others = good[(good["label"] != "reference") & good["measure"].isin(["mission", "scaling", "accuracy"])]
    assert np.isfinite(others["attitude_error_deg"]).all() and np.isfinite(others["torque_error_rel"]).all()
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
    _, out, stdout = quick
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
    assert "flagged runs:" in stdout and "mujoco:integrator=bogus" in stdout
    info = json.loads((out / "bench.json").read_text())
    assert info["settings"]["quick"] is True and len(info["load_average_start"]) == 3


def test_quick_html_is_self_contained(quick):
    _, out, _ = quick
    page = (out / "bench.html").read_text()
    assert "<script src" not in page, "plotly.js must be embedded, not loaded from a CDN"
    assert "Plotly.newPlot" in page and len(page) > 1_000_000  # plotly.js itself is ~4 MB
    for title in ("Mission", "Scaling with module count", "Accuracy per cost", "Convergence", "Flagged runs"):
        assert f"<h2>{title}</h2>" in page
    for label in ("pinocchio", "dart", "mujoco:integrator=bogus"):
        assert label in page


def test_errors_and_agreement_flag_a_perturbed_run():
    """errors() measures a 1 deg turn of the final base attitude; agreement() flags it."""
    case = generated_case("chain", 10, horizon=0.05)
    ref_sim = simulate(EngineSpec("reference"), case, 1e-3, 0.01)
    assert ref_sim.status == "ok" and ref_sim.completed
    ref = reference_solution(ref_sim)
    assert ref.attitude_scale_deg > 0 and ref.torque_scale > 0
    same = errors(ref_sim, ref)
    assert same["attitude_error_deg"] == 0.0 and same["torque_error_rel"] == 0.0
    samples = dict(ref_sim.samples)
    last = max(samples)
    quat, tau = samples[last]
    turn = matrix_to_quat(axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.radians(1.0)))
    samples[last] = (quat_multiply(turn, quat), tau * 1.1)
    bad = Sim(samples=samples, completed=True, steps=ref_sim.steps)
    err = errors(bad, ref)
    assert err["attitude_error_deg"] == pytest.approx(1.0, rel=1e-9)
    assert err["torque_error_rel"] == pytest.approx(0.1 * np.max(np.abs(tau)) / ref.torque_scale, rel=1e-9)
    reason = agreement(err, ref.attitude_scale_deg)
    assert "base attitude" in reason
    assert agreement(same, ref.attitude_scale_deg) == ""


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
                                  ["--engines", "mujoco:integrator"], ["--measures", "speed"], ["--budget", "-1"]])
def test_bad_arguments_one_line_exit_2_no_output(tmp_path, capsys, args):
    from harness.cli import main

    out = tmp_path / "bench"
    assert main(["bench", "--quick", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert not out.exists()
