"""Claims a mission is judged by: bounds on the run's results, stated in the scenario's ``[claims]``
table (the paper mission states the paper's: max base attitude <= 0.32 deg, base rate <= 0.05 deg/s at
each stage end).  Here they are data; :mod:`harness.results.claims` evaluates them on a run.

``[claims]`` fields (all optional; an absent field is no claim)::

    max_base_attitude_deg = 0.32     # the base's largest attitude excursion over the mission (deg)
    final_base_rate_deg_s = 0.05     # the base's angular rate at the end of every stage (deg/s)
    momentum_drift_rel = 1e-6        # largest relative linear or angular momentum drift (conservation)
    max_joint_power_W = 23.2         # peak mechanical power |tau * qd| at any joint (a motor's rating)
    max_joint_rate_deg_s = 384.0     # peak rate of any revolute joint (a motor's no-load speed / gear ratio)
    source = "paper, Sec. 5"         # where the numbers come from (shown in the report)
    [claims.columns]                 # any summary.csv column, checked on every stage:
    peak_abs_torque_Nm = 0.6         #   an upper bound, or
    max_com_drift_m = { max = 1e-9 } #   a table with max and/or min

A scenario without ``[claims]`` is judged by momentum conservation alone (``momentum_drift_rel = 1e-6``,
the physics every free-floating run must keep), labelled as the harness's default.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

PAPER_MAX_ATTITUDE_DEG = 0.32
PAPER_FINAL_RATE_DEG_S = 0.05
DEFAULT_MOMENTUM_DRIFT_REL = 1e-6


@dataclass(frozen=True)
class ColumnBound:
    column: str  # a summary.csv column
    min: float | None = None
    max: float | None = None

    def holds(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        return (self.min is None or value >= self.min) and (self.max is None or value <= self.max)

    @property
    def text(self) -> str:
        if self.min is not None and self.max is not None:
            return f"{self.min:g} .. {self.max:g}"
        return f"<= {self.max:g}" if self.max is not None else f">= {self.min:g}"


@dataclass(frozen=True)
class Claims:
    max_base_attitude_deg: float | None = None
    final_base_rate_deg_s: float | None = None
    momentum_drift_rel: float | None = DEFAULT_MOMENTUM_DRIFT_REL
    columns: tuple[ColumnBound, ...] = ()
    source: str = "harness default: momentum conservation"
    max_joint_power_W: float | None = None
    max_joint_rate_deg_s: float | None = None

    def as_dict(self) -> dict:
        return {"max_base_attitude_deg": self.max_base_attitude_deg, "final_base_rate_deg_s": self.final_base_rate_deg_s,
                "momentum_drift_rel": self.momentum_drift_rel, "source": self.source,
                "max_joint_power_W": self.max_joint_power_W, "max_joint_rate_deg_s": self.max_joint_rate_deg_s,
                "columns": [{"column": c.column, "min": c.min, "max": c.max} for c in self.columns]}

    @classmethod
    def from_dict(cls, d: dict | None) -> "Claims":
        """The inverse of :meth:`as_dict` (run.json); None or {} gives the default claims."""
        if not d:
            return cls()
        cols = tuple(ColumnBound(c["column"], c.get("min"), c.get("max")) for c in d.get("columns", ()))
        return cls(d.get("max_base_attitude_deg"), d.get("final_base_rate_deg_s"), d.get("momentum_drift_rel"), cols,
                   d.get("source", ""), d.get("max_joint_power_W"), d.get("max_joint_rate_deg_s"))


PAPER_CLAIMS = Claims(PAPER_MAX_ATTITUDE_DEG, PAPER_FINAL_RATE_DEG_S, DEFAULT_MOMENTUM_DRIFT_REL, (),
                      "paper: attitude <= 0.32 deg, rate within 0.05 deg/s")
