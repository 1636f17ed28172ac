"""Joint paths of a planned stage: quintic Hermite segments on one knot grid shared by the joints.

A :class:`KnotPath` holds, for every planned joint, its displacement from the stage start (rad), its
rate (rad/s) and its acceleration (rad/s^2) at common knot times (s from the stage start); between
two knots each joint follows the quintic with those six end values (the segments of
:class:`harness.model.profiles.QuinticSegments`, which the scenario's ``[stages.polynomial.m<k>]``
tables give: the same polynomials).  The first knot is 0 and the last the stage duration; every
joint starts at rest (zero rate and acceleration) and ends at rest.

The coefficients are formed here in closed form (no scipy object per evaluation), in the local power
basis ``u = t - knots[i]`` of :class:`harness.model.profiles.PiecewisePolynomial`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from harness.model.profiles import PiecewisePolynomial


def quintic_coefficients(h, p0, v0, a0, p1, v1, a1) -> np.ndarray:
    """Ascending power coefficients (..., 6) of the quintic on [0, h] with value, first and second
    derivative (p0, v0, a0) at 0 and (p1, v1, a1) at h (arrays broadcast)."""
    h = np.asarray(h, dtype=float)
    dp = np.asarray(p1, dtype=float) - p0
    c3 = (20.0 * dp - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h ** 2) / (2.0 * h ** 3)
    c4 = (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h ** 2) / (2.0 * h ** 4)
    c5 = (12.0 * dp - 6.0 * (v1 + v0) * h - (a0 - a1) * h ** 2) / (2.0 * h ** 5)
    zero = np.zeros(np.broadcast(dp, v0, a0).shape)
    return np.stack([zero + p0, zero + v0, zero + 0.5 * np.asarray(a0, dtype=float), c3, c4, c5], axis=-1)


@dataclass(frozen=True, eq=False)
class KnotPath:
    """Planned joints of one stage on shared knots.

    ``joints``: joint names; ``knots`` (K,): s from the stage start, strictly increasing, from 0 to the
    stage duration; ``positions``, ``velocities``, ``accelerations`` (J, K): each joint's displacement
    from its stage-start value (rad), rate (rad/s) and acceleration (rad/s^2) at the knots."""

    joints: tuple[str, ...]
    knots: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray

    def __post_init__(self):
        k = np.asarray(self.knots, dtype=float)
        shape = (len(self.joints), k.size)
        for name in ("positions", "velocities", "accelerations"):
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
            object.__setattr__(self, name, a)
        if k.size < 2 or k[0] != 0.0 or np.any(np.diff(k) <= 0):
            raise ValueError("knots must start at 0 and increase strictly")
        object.__setattr__(self, "knots", k)

    @property
    def duration(self) -> float:
        return float(self.knots[-1])

    @property
    def displacements(self) -> dict[str, float]:
        """Joint -> displacement over the stage (rad)."""
        return {j: float(p[-1]) for j, p in zip(self.joints, self.positions)}

    def coefficients(self) -> np.ndarray:
        """(J, K - 1, 6): each joint's quintic per knot interval (ascending powers of t - knots[i])."""
        return self._coefficients

    @cached_property
    def _coefficients(self) -> np.ndarray:
        h = np.diff(self.knots)[None, :]
        p, v, a = self.positions, self.velocities, self.accelerations
        return quintic_coefficients(h, p[:, :-1], v[:, :-1], a[:, :-1], p[:, 1:], v[:, 1:], a[:, 1:])

    def profiles(self, start: float) -> dict:
        """Joint -> :class:`PiecewisePolynomial` displacement profile at absolute times ``start + knots``."""
        c = self.coefficients()
        t = tuple(float(start + x) for x in self.knots)
        out = {}
        for i, j in enumerate(self.joints):
            prof = PiecewisePolynomial(t, c[i], 0.0)
            object.__setattr__(prof, "_final", float(self.positions[i, -1]))
            out[j] = prof
        return out

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q', q'') (J, S) displacement, rate and acceleration at times ``t`` (s from the stage start)."""
        t = np.asarray(t, dtype=float)
        i, B = _basis(self.knots.tobytes(), t.tobytes())
        c = self.coefficients()[:, i, :]  # (J, S, 6)
        out = np.einsum("jsc,dsc->djs", c, B)
        return out[0], out[1], out[2]

    def polynomial_tables(self, start_angles: dict) -> dict:
        """Joint -> a ``[stages.polynomial.<joint>]`` table in degrees with ABSOLUTE positions
        (``start_angles``: joint -> absolute angle at the stage start, rad)."""
        out = {}
        for i, j in enumerate(self.joints):
            out[j] = {
                "knots_s": [float(x) for x in self.knots],
                "positions_deg": [math.degrees(start_angles[j] + p) for p in self.positions[i]],
                "velocities_deg_s": [math.degrees(v) for v in self.velocities[i]],
                "accelerations_deg_s2": [math.degrees(a) for a in self.accelerations[i]],
            }
        return out


@lru_cache(maxsize=64)
def _basis(knots_bytes: bytes, t_bytes: bytes):
    """(interval index (S,), (3, S, 6) power bases of q, q', q'') at times t on the knots."""
    knots = np.frombuffer(knots_bytes)
    t = np.clip(np.frombuffer(t_bytes), 0.0, knots[-1])
    i = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, knots.size - 2)
    u = t - knots[i]
    P = u[:, None] ** np.arange(6)
    B = np.zeros((3, t.size, 6))
    B[0] = P
    B[1, :, 1:] = P[:, :5] * np.arange(1, 6)
    B[2, :, 2:] = P[:, :4] * np.array([2.0, 6.0, 12.0, 20.0])
    return i, B
