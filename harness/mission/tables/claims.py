"""The ``[claims]`` table (see :mod:`harness.mission.claims`); the default claims without one."""
from __future__ import annotations

from harness.mission.claims import DEFAULT_MOMENTUM_DRIFT_REL, Claims, ColumnBound
from harness.mission.limits import MAX_LABEL_CHARS
from harness.mission.toml_reader import TomlReader

CLAIMS_FIELDS = ("source", "max_base_attitude_deg", "final_base_rate_deg_s", "momentum_drift_rel", "max_joint_power_W",
                 "max_joint_rate_deg_s", "columns")
COLUMN_BOUND_FIELDS = ("min", "max")


def read_claims(top: TomlReader) -> Claims:
    if not top.has("claims"):
        return Claims()
    c = top.sub("claims")
    c.check_keys(CLAIMS_FIELDS)
    source = c.string("source", "scenario")
    att = c.number("max_base_attitude_deg", nonnegative=True)
    rate = c.number("final_base_rate_deg_s", nonnegative=True)
    drift = c.number("momentum_drift_rel", DEFAULT_MOMENTUM_DRIFT_REL, positive=True)
    power = c.number("max_joint_power_W", positive=True, unit="W")
    speed = c.number("max_joint_rate_deg_s", positive=True, unit="deg/s")
    cols = c.sub("columns")
    bounds = []
    for name, value in cols.table.items():
        if len(name) > MAX_LABEL_CHARS or any(not ch.isprintable() for ch in name):
            cols.fail(name, f"a column name is printable text of at most {MAX_LABEL_CHARS} characters")
        if isinstance(value, dict):
            b = cols.sub(name)
            b.check_keys(COLUMN_BOUND_FIELDS)
            lo, hi = b.number("min"), b.number("max")
            if lo is None and hi is None:
                cols.fail(name, "expected max and/or min")
            if lo is not None and hi is not None and lo > hi:
                cols.fail(name, f"min {lo:g} is above max {hi:g}")
        else:
            lo, hi = None, cols.as_number(name, value)
        bounds.append(ColumnBound(name, lo, hi))
    return Claims(att, rate, drift, tuple(bounds), source, power, speed)
