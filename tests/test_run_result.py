"""Run files (harness/results/run_result.py): what write_result writes, read_result reads back bit for bit."""
from __future__ import annotations

import numpy as np
import pandas as pd

from harness.results.run_result import RunResult, csv_bytes, read_result, write_result, timeseries_csv_bytes

SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, -1.7976931348623157e308,
           0.1, 1.0 / 3.0, 2.0 ** -1074 * 3, np.nextafter(1.0, 2.0), np.nextafter(1.0, 0.0), np.inf, -np.inf, np.nan]


def random_doubles(rng, n: int) -> np.ndarray:
    """Doubles of every magnitude: random bit patterns (subnormals too), scaled normals, the special values."""
    bits = np.frombuffer(rng.bytes(8 * n), dtype=np.float64)
    scaled = rng.standard_normal(n) * 10.0 ** rng.integers(-320, 300, n)
    return np.concatenate([np.where(np.isfinite(bits), bits, 1.5), scaled, SPECIAL])


def test_written_floats_are_read_back_bit_for_bit(tmp_path):
    rng = np.random.default_rng(7)
    n = 20_000
    values = {c: random_doubles(rng, n) for c in ("t", "base_attitude_deg", "tau_shoulder_pan_joint")}
    m = len(values["t"])
    ts = pd.DataFrame(dict(engine=np.where(np.arange(m) % 2, "dart", "reference"), stage=1 + np.arange(m) % 3,
                           side=np.array(["", "left", "right"])[np.arange(m) % 3], **values))
    summary = pd.DataFrame(dict(engine=["reference", "dart"], stage="all", status="ok", message="",
                                max_base_attitude_deg=values["base_attitude_deg"][:2]))
    write_result(RunResult(summary, ts, tmp_path, {"created": "now"}))
    back = read_result(tmp_path)
    for c in values:
        written, read = ts[c].to_numpy(), back.timeseries[c].to_numpy(dtype=np.float64)
        nan = np.isnan(written)
        assert np.array_equal(np.isnan(read), nan), c
        assert np.array_equal(written[~nan].view(np.int64), read[~nan].view(np.int64)), c  # -0.0 and subnormals too
    assert np.array_equal(back.summary["max_base_attitude_deg"].to_numpy().view(np.int64),
                          values["base_attitude_deg"][:2].view(np.int64))
    assert list(back.timeseries["side"]) == list(ts["side"]) and list(back.timeseries["engine"]) == list(ts["engine"])
    # reading and writing again gives the same bytes
    assert timeseries_csv_bytes(back.timeseries) == (tmp_path / "timeseries.csv").read_bytes()


def test_integral_floats_come_back_as_floats_and_text_needing_quotes_falls_back(tmp_path):
    """timeseries.csv writes an integral float without '.0'; read_result gives float64 columns again.
    An engine label that would need quotes is written by pandas' writer instead, quoted."""
    ts = pd.DataFrame(dict(engine=["reference", "reference"], stage=[1, 1], t=[0.0, 1.0], side=["", "left"],
                           q_m1_deg=[120.0, 120.0], tau_m1=[np.nan, -0.0]))
    summary = pd.DataFrame(dict(engine=["reference"], stage="all", status="ok", message=""))
    write_result(RunResult(summary, ts, tmp_path / "a", {"created": "now"}))
    text = (tmp_path / "a" / "timeseries.csv").read_text()
    assert text.splitlines()[1] == "reference,1,0,,120,"
    back = read_result(tmp_path / "a").timeseries
    assert back["q_m1_deg"].dtype == np.float64 and back["t"].dtype == np.float64 and back["stage"].dtype.kind == "i"
    assert np.signbit(back["tau_m1"].to_numpy()[1]) and np.isnan(back["tau_m1"].to_numpy()[0])
    odd = ts.assign(engine=["a,b", "a,b"])
    assert timeseries_csv_bytes(odd) == csv_bytes(odd) and '"a,b"' in csv_bytes(odd).decode()
