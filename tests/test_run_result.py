"""Run files (harness/results/run_result.py): what write_result writes, read_result reads back bit for bit."""
from __future__ import annotations

import numpy as np
import pandas as pd

from harness.results.run_result import RunResult, csv_bytes, read_result, write_result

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
    assert csv_bytes(back.timeseries) == (tmp_path / "timeseries.csv").read_bytes()
