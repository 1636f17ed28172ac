"""``msr-harness sweep``: parameters onto the scenario, the grid on Dask, where the claims fail."""
from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pandas as pd
import pytest

from harness.cli import main
from harness.mission.claims import PAPER_CLAIMS
from harness.mission.plan import compile_mission, load_scenario
from harness.mission.variants import apply_params, dumps_toml
from harness.ops.sweep import Param, SweepError, claim_limits, crossings, parse_param, run_sweep, sweep_claims
from harness.sim.runner import run_engine

from conftest import PAPER, shortened_mission_text


@pytest.fixture(scope="module")
def short1(tmp_path_factory):
    p = tmp_path_factory.mktemp("sweep") / "short1.toml"
    p.write_text(shortened_mission_text(1.0, 0.25))
    return p


@pytest.fixture(scope="module")
def paper_data():
    return tomllib.loads(PAPER.read_text())


def test_parse_param():
    p = parse_param("modules.mass=0.5:5:10")
    assert p.name == "modules.mass" and len(p.values) == 10 and p.values[0] == 0.5 and p.values[-1] == 5.0
    assert parse_param("dt=0.001,0.002").values == (0.001, 0.002)
    for bad in ("modules.mass", "modules.mass=1:2", "modules.mass=a:b:3", "x=1:2:1", "x=1,1", "x=nan,1", "=1,2"):
        with pytest.raises(SweepError):
            parse_param(bad)


def test_toml_writer_round_trips_the_paper_mission(paper_data, tmp_path):
    text = dumps_toml(paper_data)
    assert tomllib.loads(text) == paper_data
    p = tmp_path / "copy.toml"
    p.write_text(text)
    a, b = load_scenario(PAPER), load_scenario(p)
    assert a.total_mass == b.total_mass and [s.motion_deg for s in a.stages] == [s.motion_deg for s in b.stages]


def test_parameters_map_onto_the_scenario(paper_data, tmp_path):
    data = dict(paper_data, modules=dict(paper_data["modules"], m3={"mass": 2.0}))
    d, dt = apply_params(data, {"modules.mass": 0.3, "dt": 0.002}, "x")
    assert d["module"]["mass"] == 0.3 and d["modules"]["m3"]["mass"] == 0.3 and dt == 0.002
    assert paper_data["module"]["mass"] == 1.5  # the input is not modified
    p = tmp_path / "v.toml"
    p.write_text(dumps_toml(d))
    sc = load_scenario(p)
    assert sc.total_mass == pytest.approx(800 + 10 * 0.3, rel=1e-15)
    d, _ = apply_params(paper_data, {"modules.m4.mass": 0.7}, "x")
    assert d["modules"]["m4"] == {"mass": 0.7}
    # the box platform's inertia (192 kg m^2 per axis) follows its mass, then the scale applies
    d, _ = apply_params(paper_data, {"platform.inertia_scale": 2.0, "platform.mass": 400.0}, "x")
    np.testing.assert_allclose(d["platform"]["inertia"], np.diag([192.0, 192.0, 192.0]), rtol=1e-14)
    d, _ = apply_params(d, {"platform.inertia_scale": 0.5}, "x")  # explicit inertia scales as written
    np.testing.assert_allclose(d["platform"]["inertia"], np.diag([96.0, 96.0, 96.0]), rtol=1e-14)
    d, _ = apply_params(paper_data, {"stages.duration": 4.0, "stages[1].accel_time": 1.0, "scenario.output_rate_hz": 50}, "x")
    assert [s["duration"] for s in d["stages"]] == [4.0] * 3 and d["stages"][1]["accel_time"] == 1.0
    assert d["scenario"]["output_rate_hz"] == 50.0
    d, _ = apply_params(paper_data, {"initial.docks[0].twist": 3}, "x")  # integer fields stay integers
    assert d["initial"]["docks"][0]["twist"] == 3 and isinstance(d["initial"]["docks"][0]["twist"], int)
    with pytest.raises(SweepError, match="no field 'nosuch'"):
        apply_params(paper_data, {"platform.nosuch": 1.0}, "x")
    with pytest.raises(SweepError, match="not a number"):
        apply_params(paper_data, {"scenario.name": 1.0}, "x")
    with pytest.raises(SweepError, match="unknown module 11"):
        apply_params(paper_data, {"modules.m11.mass": 1.0}, "x")
    half = dict(paper_data, module=dict(paper_data["module"], active={"mass": 1.0}))
    with pytest.raises(SweepError, match="module.active.mass is set explicitly"):
        apply_params(half, {"modules.mass": 1.0}, "x")


def test_crossings_interpolate_and_know_the_direction():
    (c,) = crossings([0.1, 0.2, 0.3], [0.2, 0.4, 0.6], 0.32)
    assert c["holds"] == "below" and c["boundary"] == pytest.approx(0.16, rel=1e-12)
    assert c["x_below"] == 0.2 - 0.1 and c["x_above"] == 0.2
    (c,) = crossings([3.0, 1.0, 2.0], [0.1, 0.5, 0.3], 0.32)  # unsorted input, holds above
    assert c["holds"] == "above" and c["boundary"] == pytest.approx(1.9, rel=1e-12)
    assert crossings([1, 2], [0.1, 0.2], 0.32) == []
    table = pd.DataFrame({"point": [0, 1], "param:x": [1.0, 2.0], "engine": "e", "status": "ok",
                          "max_base_attitude_deg": [0.1, 0.2], "max_final_base_rate_deg_s": [0.0, 0.1]})
    lim = claim_limits(table, [Param("x", (1.0, 2.0))], sweep_claims(PAPER_CLAIMS)).set_index("metric")
    assert lim.loc["max_base_attitude_deg", "holds"] == "everywhere"
    assert lim.loc["max_final_base_rate_deg_s", "boundary"] == pytest.approx(1.5)


def test_module_mass_sweep_on_a_local_dask_cluster(short1, tmp_path, capsys):
    out = tmp_path / "sweep"
    res = run_sweep(short1, [Param("modules.mass", (0.1, 0.15, 1.5))], out_dir=out, log=print)
    assert "local Dask cluster (2 worker processes)" in capsys.readouterr().out
    t = res.table
    assert list(t["status"]) == ["ok"] * 3 and list(t["engine"]) == ["pinocchio"] * 3
    assert t["worker_pid"].nunique() >= 1
    att = t["max_base_attitude_deg"].to_numpy()
    assert np.all(np.diff(att) > 0)  # heavier modules turn the base further
    # the grid point at the scenario's own mass is the scenario itself: same numbers, bit for bit
    direct = run_engine(compile_mission(short1), "pinocchio")
    assert att[2] == direct.columns["base_attitude_deg"].max()
    # where the 0.32 deg claim stops holding: between 0.1 and 0.15 kg, linearly interpolated
    lim = res.limits[(res.limits["metric"] == "max_base_attitude_deg")].iloc[0]
    assert lim["holds"] == "below" and lim["x_below"] == 0.1 and lim["x_above"] == 0.15
    expected = 0.1 + (0.32 - att[0]) * 0.05 / (att[1] - att[0])
    assert lim["boundary"] == pytest.approx(expected, rel=1e-12) and 0.1 < lim["boundary"] < 0.15
    # the final-rate claim holds: the joints stop, the momentum is zero, the base stops with them
    assert (t["max_final_base_rate_deg_s"] < 1e-9).all() and t["holds:max_final_base_rate_deg_s"].all()
    csv = pd.read_csv(out / "sweep.csv")
    assert list(csv["param:modules.mass"]) == [0.1, 0.15, 1.5]
    assert csv["max_base_attitude_deg"].tolist() == att.tolist()
    assert pd.read_csv(out / "limits.csv")["text"].str.contains("holds for modules.mass <=").any()
    page = (out / "index.html").read_text()
    assert "Claims versus modules.mass" in page and "claim boundary" in page
    info = json.loads((out / "sweep.json").read_text())
    assert info["lock"]["checked"] > 0 and info["packages"]["numpy"] == np.__version__


def test_sweep_cli_on_an_existing_scheduler(short1, tmp_path, capsys):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, silence_logs=40) as cluster:
        code = main(["sweep", str(short1), "--param", "platform.inertia_scale=0.5,1", "--stages", "1",
                     "--scheduler", cluster.scheduler_address, "--out", str(tmp_path / "s")])
    text = capsys.readouterr().out
    assert code == 0, text
    assert f"scheduler {cluster.scheduler_address}" in text
    t = pd.read_csv(tmp_path / "s" / "sweep.csv")
    assert "stage1_max_base_attitude_deg" in t and "stage2_max_base_attitude_deg" not in t  # --stages 1
    a_half, a_one = t["max_base_attitude_deg"]
    assert a_half > a_one  # half the platform inertia: the base turns further
    assert "max base attitude <= 0.32 deg fails over the whole range platform.inertia_scale" in text


def test_sweep_cli_errors_are_one_line(short1, capsys):
    assert main(["sweep", str(short1), "--param", "platform.nosuch=1,2"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {short1}: --param platform.nosuch: no field 'nosuch'") and "\n" not in err
    assert main(["sweep", str(short1), "--param", "modules.mass=0.1:1"]) == 2
    assert main(["sweep", str(short1), "--param", "modules.mass=0.1,1", "--stages", "4"]) == 2
    assert "--stages: must be between 1 and 3" in capsys.readouterr().err
    assert main(["sweep", str(short1)]) == 2


def test_bad_variant_is_a_failed_point_not_a_crash():
    from harness.ops.sweep import run_point

    text = shortened_mission_text(1.0, 0.25).replace("accel_time = 0.25", "accel_time = 0.75", 1)
    (row,) = run_point({"index": 0, "params": {"stages.accel_time": 0.75}, "toml": text, "dt": None,
                        "engines": ["pinocchio"]})
    assert row["status"] == "failed" and "longer than half the motion" in row["message"]
    assert math.isnan(row.get("max_base_attitude_deg", math.nan))


def test_engine_that_kills_its_worker_is_a_crashed_point(short1):
    """A segfault takes the Dask worker down; the point is 'crashed' and the sweep still reports."""
    import dask

    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        res = run_sweep(short1, [Param("modules.mass", (0.1,))], engines=["crash=fake_engines:CrashEngine"],
                        n_workers=1, log=lambda *_: None)
    (row,) = res.table.to_dict("records")
    assert row["engine"] == "crash" and row["status"] == "crashed" and "KilledWorker" in row["message"]
    assert res.limits.empty
