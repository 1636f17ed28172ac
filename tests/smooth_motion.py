"""A smooth (non-trapezoid) prescribed motion, for adapters that evaluate every integrator stage."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.model.motion import JointMotion


@dataclass(frozen=True)
class SineMotion(JointMotion):
    """q = q0 + a (1 - cos(w t)) per joint: a smooth motion whose acceleration varies within its piece."""

    amp: np.ndarray = None
    omega: np.ndarray = None

    def evaluate(self, t, piece_time=None):
        a, w = self.amp, self.omega
        return self.q0 + a * (1 - np.cos(w * t)), a * w * np.sin(w * t), a * w * w * np.cos(w * t)


def sine_motion(tree):
    amp, omega = np.zeros(tree.n_joints), np.ones(tree.n_joints)
    amp[tree.joint_index("m3")], omega[tree.joint_index("m3")] = 1.0, 10.0
    amp[tree.joint_index("m7")], omega[tree.joint_index("m7")] = -0.5, 7.0
    return SineMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), {}, 0.0, 0.2, amp, omega)
