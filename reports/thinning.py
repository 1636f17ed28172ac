"""Display thinning of a plotted trace: the samples a plot draws, at most a given number per trace.

Only the report's figures are thinned; the CSV files and every table keep every sample.  The x
range of a trace is cut into equal-width buckets (about one per pixel of a report panel); each
bucket keeps the sample of its smallest and of its largest finite y (the first one on ties) and its
first non-finite sample (so a gap in the line, e.g. an exact zero on a log axis, stays a gap).  The
first and last samples and the indices a caller asks to keep (stage boundaries, both sides of a
motion breakpoint) are always drawn.  Every bucket's extremes, hence the trace's maximum and
minimum, are drawn exactly: thinning never lowers a peak.
"""
from __future__ import annotations

import numpy as np

MAX_POINTS = 1000  # points drawn per trace at most: two per bucket, ~500 buckets for a ~600 px wide panel


def bucket_ids(x, n_buckets: int) -> np.ndarray:
    """The bucket (0 .. n_buckets - 1) of each sample: equal-width buckets of [min x, max x].

    With all x equal, buckets of equal sample counts instead.
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    lo, hi = (float(np.min(x)), float(np.max(x))) if n else (0.0, 0.0)
    if hi > lo:
        b = np.floor((x - lo) / (hi - lo) * n_buckets).astype(np.int64)
    else:
        b = np.arange(n, dtype=np.int64) * n_buckets // max(n, 1)
    return np.clip(b, 0, n_buckets - 1)


def _first_per_bucket(index: np.ndarray, order_keys: tuple, buckets: np.ndarray) -> np.ndarray:
    """Of ``index`` sorted by bucket then ``order_keys`` (last key most significant among them), the
    first entry of each bucket."""
    order = np.lexsort((index, *order_keys, buckets))
    b = buckets[order]
    first = np.ones(len(b), dtype=bool)
    first[1:] = b[1:] != b[:-1]
    return index[order[first]]


def thin_indices(x, y, max_points: int = MAX_POINTS, keep=()) -> tuple[np.ndarray, int]:
    """The sorted indices of the samples of (x, y) to draw, and the number of buckets used (0: the
    trace has at most ``max_points`` samples and is drawn whole).

    ``x`` is the sample coordinate (time), ``keep`` indices always drawn besides the first and last
    samples.  At most ``max_points`` indices are returned; when ``keep`` alone would take more than
    half of them, only the first and last samples are forced (the buckets still keep every extreme).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = len(y)
    if len(x) != n:
        raise ValueError(f"thin_indices: x has {len(x)} samples, y has {n}")
    if max_points < 4:
        raise ValueError(f"thin_indices: max_points must be at least 4, got {max_points}")
    if n <= max_points:
        return np.arange(n), 0
    forced = np.unique(np.concatenate([[0, n - 1], np.asarray(keep, dtype=np.int64).ravel()]))
    forced = forced[(forced >= 0) & (forced < n)]
    if len(forced) > max_points // 2:
        forced = np.array([0, n - 1])
    finite = np.isfinite(y)
    per_bucket = 2 if finite.all() else 3
    n_buckets = (max_points - len(forced)) // per_bucket
    buckets = bucket_ids(x, n_buckets)
    fi = np.flatnonzero(finite)
    parts = [forced]
    if len(fi):
        yf, bf = y[fi], buckets[fi]
        parts += [_first_per_bucket(fi, (yf,), bf), _first_per_bucket(fi, (-yf,), bf)]
    gaps = np.flatnonzero(~finite)
    if len(gaps):
        _, first = np.unique(buckets[gaps], return_index=True)
        parts.append(gaps[first])
    return np.unique(np.concatenate(parts)), n_buckets
