"""Display thinning of plotted traces (reports/thinning.py): what a thinned trace keeps.

Random traces (seeded) of many shapes: smooth curves, noise, steps, spikes, runs of NaN, repeated
times (both sides of a breakpoint); each must keep the extremes of every bucket, the global
extremes exactly, the first and last samples and the samples asked for.
"""
from __future__ import annotations

import numpy as np
import pytest

from reports.thinning import MAX_POINTS, bucket_ids, thin_indices


def random_trace(rng, n: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.sort(rng.uniform(0.0, 30.0, n))
    t[rng.integers(1, n, 5)] = t[rng.integers(1, n, 5)]  # some repeated times
    t.sort()
    kind = rng.integers(4)
    if kind == 0:
        y = np.sin(t * rng.uniform(0.1, 5.0)) + 1e-3 * rng.standard_normal(n)
    elif kind == 1:
        y = rng.standard_normal(n)
    elif kind == 2:
        y = np.cumsum(rng.standard_normal(n)) * (t > 10.0)
    else:
        y = np.exp(rng.uniform(-40, 0, n))
    if rng.integers(2):
        start = rng.integers(n - 20)
        y[start:start + rng.integers(1, 20)] = np.nan
        y[rng.integers(n, size=3)] = np.nan
    spike = rng.choice(np.flatnonzero(np.isfinite(y)))
    y[spike] = 2.0 * np.nanmax(np.abs(y)) + 1.0  # one spike, one sample wide: the global maximum
    return t, y


@pytest.mark.parametrize("seed", range(40))
def test_thinned_trace_keeps_every_bucket_extreme_and_the_forced_samples(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1500, 40000))
    max_points = int(rng.choice([100, 400, MAX_POINTS]))
    t, y = random_trace(rng, n)
    keep = rng.choice(n, size=int(rng.integers(0, 30)), replace=False)
    index, n_buckets = thin_indices(t, y, max_points, keep)
    assert n_buckets > 0 and len(index) <= max_points
    assert np.all(np.diff(index) > 0)  # sorted, no repeats: the drawn trace keeps time order
    assert index[0] == 0 and index[-1] == n - 1
    assert set(keep) <= set(index)
    finite = np.isfinite(y)
    # the global extremes exactly (the one-sample spike is the maximum)
    assert np.nanmax(y[index]) == np.nanmax(y) > 2.0 * np.nanmax(np.abs(np.delete(y, np.nanargmax(y))))
    assert np.nanmin(y[index]) == np.nanmin(y)
    # every bucket: the drawn samples have the bucket's max and min, and a gap where it has one
    b = bucket_ids(t, n_buckets)
    drawn = np.zeros(n, dtype=bool)
    drawn[index] = True
    for k in np.unique(b):
        sel = b == k
        if (sel & finite).any():
            assert np.max(y[sel & finite & drawn]) == np.max(y[sel & finite])
            assert np.min(y[sel & finite & drawn]) == np.min(y[sel & finite])
        assert (sel & ~finite & drawn).any() == (sel & ~finite).any()


def test_bucket_extremes_are_first_occurrences_and_time_order_is_kept():
    t = np.linspace(0.0, 1.0, 10_001)
    y = np.zeros_like(t)
    y[[3000, 3001]] = 1.0  # a plateau at the maximum: its first sample is drawn
    index, n_buckets = thin_indices(t, y, 100)
    assert 3000 in index and 3001 not in index
    assert n_buckets == (100 - 2) // 2  # two points per bucket besides the first and last samples
    assert len(np.unique(bucket_ids(t, n_buckets))) == n_buckets


def test_short_traces_are_drawn_whole():
    t = np.arange(MAX_POINTS) * 0.01
    index, n_buckets = thin_indices(t, np.cos(t))
    assert n_buckets == 0 and np.array_equal(index, np.arange(MAX_POINTS))
    index, n_buckets = thin_indices(np.append(t, 10.0), np.append(np.cos(t), 0.0))
    assert n_buckets > 0 and len(index) <= MAX_POINTS


def test_too_many_forced_samples_fall_back_to_first_and_last():
    t = np.linspace(0.0, 1.0, 5000)
    y = np.sin(40 * t)
    index, _ = thin_indices(t, y, 100, keep=np.arange(0, 5000, 5))
    assert len(index) <= 100
    assert np.max(y[index]) == np.max(y) and np.min(y[index]) == np.min(y)


def test_constant_time_and_bad_arguments():
    y = np.arange(3000.0)
    index, n_buckets = thin_indices(np.zeros(3000), y, 200)  # all at one time: buckets by sample count
    assert len(index) <= 200 and 0 in index and 2999 in index and n_buckets > 0
    with pytest.raises(ValueError, match="x has 2 samples, y has 3"):
        thin_indices([0.0, 1.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="max_points must be at least 4"):
        thin_indices(np.arange(10.0), np.arange(10.0), 3)
