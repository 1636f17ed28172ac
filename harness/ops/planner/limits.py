"""The joint limits a planned motion must respect: the module motor's, through its gear.

From the mission's claims (``[claims]``: ``max_joint_power_W``, ``max_joint_rate_deg_s``; the paper
mission's: the FAULHABER 2642CR's 23.2 W maximum output power and 6400 rpm no-load speed through an
assumed 100:1 gear, 384 deg/s), and two values derived from them:

* torque: a DC motor's torque falls linearly with its speed, from the stall torque at rest to zero at
  the no-load speed, and its output power peaks at a quarter of stall torque times no-load speed; so
  the stall torque at the joint is ``4 P_max / rate_max`` (13.85 N m for the paper's motor), the
  largest torque the motor gives at any speed;
* acceleration: the rate limit reached in ``ACCEL_RAMP_S`` (the paper's 0.5 s uniform acceleration):
  768 deg/s^2 for the paper's motor.

Either can be given explicitly instead (:class:`JointLimits` fields).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: the paper's uniform acceleration time (s): the acceleration limit reaches the rate limit in it
ACCEL_RAMP_S = 0.5
#: limits used when a mission states no motor claims: the paper's motor (W, deg/s)
DEFAULT_POWER_W = 23.2
DEFAULT_RATE_DEG_S = 384.0


@dataclass(frozen=True)
class JointLimits:
    """Per-joint bounds (SI): rate (rad/s), acceleration (rad/s^2), torque (N m), power (W)."""

    rate: float
    accel: float
    torque: float
    power: float
    source: str = ""

    @classmethod
    def from_claims(cls, claims) -> JointLimits:
        power = claims.max_joint_power_W if claims.max_joint_power_W is not None else DEFAULT_POWER_W
        rate_deg = claims.max_joint_rate_deg_s if claims.max_joint_rate_deg_s is not None else DEFAULT_RATE_DEG_S
        source = ("the mission's motor claims" if claims.max_joint_power_W is not None
                  and claims.max_joint_rate_deg_s is not None else "the paper's motor (the mission states no motor claims)")
        rate = math.radians(rate_deg)
        return cls(rate=rate, accel=rate / ACCEL_RAMP_S, torque=4.0 * power / rate, power=power, source=source)

    def describe(self) -> dict:
        return {"rate_deg_s": math.degrees(self.rate), "accel_deg_s2": math.degrees(self.accel),
                "torque_Nm": self.torque, "power_W": self.power, "source": self.source,
                "torque_rule": "stall torque of a DC motor whose peak output power is power_W at half the no-load "
                               "speed: 4 power_W / rate",
                "accel_rule": f"the rate limit reached in {ACCEL_RAMP_S:g} s"}
