"""A scenario's own [claims] judge its runs: in the report, `check`, harness.testing and sweeps."""
import pytest

from harness.api import run_scenario
from harness.cli import main
from harness.mission.claims import PAPER_CLAIMS, Claims
from harness.mission.plan import compile_mission
from harness.mission.variants import apply_params, dumps_toml, read_toml
from harness.ops.sweep import sweep_claims
from harness.testing import assert_claims, mission_claims

from conftest import PAPER


def mission_with_claims(tmp_path, claims: dict):
    data, _ = apply_params(read_toml(PAPER), {"stages.duration": 0.4, "stages.accel_time": 0.1}, PAPER)
    data["claims"] = claims
    p = tmp_path / "mine.toml"
    p.write_text(dumps_toml(data))
    return p


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("claims")
    (d / "a").mkdir()
    (d / "b").mkdir()
    # 0.4 s stages: peak torques of about 300 N m
    loose = mission_with_claims(d / "a", {
        "source": "my loose bounds", "max_base_attitude_deg": 5.0, "final_base_rate_deg_s": 1e-6,
        "columns": {"peak_abs_torque_Nm": 1000.0}})
    tight = mission_with_claims(d / "b", {"source": "my tight bound", "max_base_attitude_deg": 0.01})
    out = {}
    for name, p in (("loose", loose), ("tight", tight)):
        out[name] = run_scenario(p, engines="reference,rw", out_dir=d / f"run_{name}")
    return out


def test_claims_parsed_from_the_scenario(runs):
    loose = runs["loose"]
    c = Claims.from_dict(loose.info["claims"])
    assert c.max_base_attitude_deg == 5.0 and c.final_base_rate_deg_s == 1e-6 and c.source == "my loose bounds"
    assert [b.column for b in c.columns] == ["peak_abs_torque_Nm"]
    paper = compile_mission(PAPER).claims
    assert (paper.max_base_attitude_deg, paper.final_base_rate_deg_s, paper.momentum_drift_rel) == (
        PAPER_CLAIMS.max_base_attitude_deg, PAPER_CLAIMS.final_base_rate_deg_s, PAPER_CLAIMS.momentum_drift_rel)
    assert (paper.max_joint_power_W, paper.max_joint_rate_deg_s) == (23.2, 384.0)  # the motor, 100:1 assumed
    assert Claims.from_dict(paper.as_dict()) == paper


def test_motor_claims_are_evaluated_from_joint_power_and_rate(runs):
    """Peak |tau * qd| and |qd| per joint in summary.csv, judged by the motor claims."""
    from harness.results.claims import evaluate_claims

    s = runs["loose"].summary
    rw = s[(s["engine"] == "rw") & (s["stage"] == "1")].iloc[0]
    ts = runs["loose"].timeseries
    part = ts[(ts["engine"] == "rw") & (ts["stage"] == 1)]
    import numpy as np
    p3 = np.abs(part["tau_m3"] * np.radians(part["qd_m3_deg_s"])).max()
    assert rw["peak_abs_power_m3_W"] == p3 > 0
    assert rw["peak_abs_rate_m3_deg_s"] == pytest.approx(240.0 / (0.4 - 0.1), rel=1e-9)  # cruise rate of 240 deg
    rows = evaluate_claims(runs["loose"], Claims(max_joint_power_W=1e-3, max_joint_rate_deg_s=1e4))
    power = [r for r in rows if r["claim"] == "peak joint power (W)"]
    assert power and not any(r["passed"] for r in power)
    assert all(r["passed"] for r in rows if r["claim"] == "peak joint rate (deg/s)")


def test_testing_helpers_use_the_scenarios_claims(runs):
    assert_claims(runs["loose"])
    rows = mission_claims(runs["loose"])
    assert {r["claim"] for r in rows} >= {"max base attitude (deg)", "peak_abs_torque_Nm in stage 1"}
    with pytest.raises(AssertionError, match=r"max base attitude \(deg\) = .* \(claimed <= 0.01\)"):
        assert_claims(runs["tight"])


def test_check_reports_claims_and_fails_on_them_with_claims_flag(runs, capsys):
    assert main(["check", str(runs["loose"].out_dir), "--claims"]) == 0
    out = capsys.readouterr().out
    assert "claims (my loose bounds):" in out and "does not hold" not in out
    assert main(["check", str(runs["tight"].out_dir)]) == 0  # engines agree: tolerances hold
    out = capsys.readouterr().out
    assert "does not hold" in out and "(claimed <= 0.01)" in out
    assert main(["check", str(runs["tight"].out_dir), "--claims"]) == 1


def test_report_shows_the_scenarios_claims(runs):
    page = (runs["tight"].out_dir / "index.html").read_text()
    assert "my tight bound" in page and "&lt;= 0.01" in page


def test_sweep_uses_the_scenarios_claims(tmp_path):
    p = mission_with_claims(tmp_path, {"max_base_attitude_deg": 2.0, "columns": {"max_com_drift_m": {"max": 1e-9}}})
    claims = sweep_claims(compile_mission(p).claims)
    assert claims["max_base_attitude_deg"][1] == 2.0 and "max_final_base_rate_deg_s" not in claims
    assert claims["max_max_com_drift_m"][1] == 1e-9
