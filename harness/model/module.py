"""Module geometry and mass properties of its two halves.

A module is the cube [-a/2, a/2]^3 intersected with the ball of radius ``sphere_radius`` about its
centre (the paper's truncated sphere), cut by the plane through the centre perpendicular to the body
diagonal (1,1,1).  The *active* half (x + y + z > 0) carries the faces +x, +y, +z; the *passive* half
carries -x, -y, -z and is the point reflection of the active half.  Both frames share the module
centre as origin; the joint axis is the diagonal through it.

Mass properties are integrated semi-analytically: for each (x, y) the z-extent of the solid is an
exact interval, its moments are integrated in closed form, and (x, y) is integrated with composite
Gauss-Legendre quadrature.  Uniform density unless the scenario overrides mass, CoM or inertia.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from harness.model.lattice import JOINT_STEP


@dataclass(frozen=True)
class MassProperties:
    """Mass (kg), centre of mass (m) and inertia about the CoM (kg m^2), in the half's own frame."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    def transformed(self, R: np.ndarray, p: np.ndarray) -> "MassProperties":
        """Properties expressed in a frame where this frame has orientation R and origin p."""
        return MassProperties(self.mass, R @ self.com + p, R @ self.inertia @ R.T)


def combine(parts: list[MassProperties]) -> MassProperties:
    """Lump rigidly attached parts (all expressed in one frame) into one body."""
    m = sum(p.mass for p in parts)
    if m <= 0:
        raise ValueError("combined mass must be positive")
    c = sum(p.mass * p.com for p in parts) / m
    inertia = np.zeros((3, 3))
    for p in parts:
        r = p.com - c
        inertia += p.inertia + p.mass * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
    return MassProperties(m, c, inertia)


def box_properties(mass: float, size) -> MassProperties:
    sx, sy, sz = size
    return MassProperties(
        mass,
        np.zeros(3),
        np.diag([mass * (sy**2 + sz**2) / 12, mass * (sx**2 + sz**2) / 12, mass * (sx**2 + sy**2) / 12]),
    )


def _z_moments(lo, hi):
    """Integrals over z in [lo, hi] of 1, z, z^2 (arrays)."""
    hi = np.maximum(hi, lo)
    return hi - lo, 0.5 * (hi**2 - lo**2), (hi**3 - lo**3) / 3.0


@lru_cache(maxsize=32)
def _unit_moments(radius_ratio: float, half: str, panels: int = 120, order: int = 8):
    """Volume moments of a half of the unit-edge module (a = 1): V, first moments, second moments."""
    h = 0.5
    R = radius_ratio
    g, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(-h, h, panels + 1)
    mid = 0.5 * (edges[:-1] + edges[1:])
    half_w = 0.5 * (edges[1] - edges[0])
    nodes = (mid[:, None] + half_w * g[None, :]).ravel()
    weights = np.tile(w * half_w, panels)
    X, Y = np.meshgrid(nodes, nodes, indexing="ij")
    W = np.outer(weights, weights)
    rho2 = R * R - X * X - Y * Y
    inside = rho2 > 0
    zs = np.sqrt(np.where(inside, rho2, 0.0))
    lo = np.maximum(-h, -zs)
    hi = np.minimum(h, zs)
    cut = -X - Y  # plane x + y + z = 0
    if half == "active":
        lo = np.maximum(lo, cut)
    else:
        hi = np.minimum(hi, cut)
    m0, m1, m2 = _z_moments(lo, hi)
    m0 = np.where(inside, m0, 0.0)
    m1 = np.where(inside, m1, 0.0)
    m2 = np.where(inside, m2, 0.0)
    V = np.sum(W * m0)
    first = np.array([np.sum(W * X * m0), np.sum(W * Y * m0), np.sum(W * m1)])
    second = np.array(
        [
            [np.sum(W * X * X * m0), np.sum(W * X * Y * m0), np.sum(W * X * m1)],
            [0.0, np.sum(W * Y * Y * m0), np.sum(W * Y * m1)],
            [0.0, 0.0, np.sum(W * m2)],
        ]
    )
    second = np.triu(second) + np.triu(second, 1).T
    return V, first, second


def solid_half_properties(edge: float, sphere_radius: float, mass: float, half: str) -> MassProperties:
    """Uniform-density properties of one half; ``mass`` is the mass of that half."""
    if half not in ("active", "passive"):
        raise ValueError(f"half must be 'active' or 'passive', not {half!r}")
    V, first, second = _unit_moments(round(sphere_radius / edge, 15), half)
    # The solid is invariant under the 120-deg turn about the diagonal: average out quadrature noise.
    P = JOINT_STEP.astype(float)
    first = np.full(3, first.mean())
    second = (second + P @ second @ P.T + P.T @ second @ P) / 3.0
    com = first / V * edge
    # second moments about the CoM, scaled to the real size, per unit volume -> times mass
    S = second / V * edge**2 - np.outer(com, com)
    inertia = mass * (np.trace(S) * np.eye(3) - S)
    return MassProperties(mass, com, 0.5 * (inertia + inertia.T))


def unit_volume(radius_ratio: float) -> float:
    """Volume of the whole unit-edge module (both halves)."""
    return _unit_moments(round(radius_ratio, 15), "active")[0] + _unit_moments(round(radius_ratio, 15), "passive")[0]


@dataclass(frozen=True)
class ModuleSpec:
    """Static description of one module type: geometry and the two halves' mass properties."""

    edge: float
    sphere_radius: float
    active: MassProperties
    passive: MassProperties

    @property
    def mass(self) -> float:
        return self.active.mass + self.passive.mass


def make_module_spec(edge: float, sphere_radius: float, mass: float, active_override=None, passive_override=None) -> ModuleSpec:
    """Build a module: uniform density by default, each half's (mass, com, inertia) overridable."""
    r = sphere_radius / edge
    Va = _unit_moments(round(r, 15), "active")[0]
    Vp = _unit_moments(round(r, 15), "passive")[0]
    ma, mp = mass * Va / (Va + Vp), mass * Vp / (Va + Vp)
    halves = {}
    for name, m, override in (("active", ma, active_override), ("passive", mp, passive_override)):
        props = solid_half_properties(edge, sphere_radius, m, name)
        if override:
            props = MassProperties(
                float(override.get("mass", props.mass)),
                np.asarray(override.get("com", props.com), dtype=float),
                np.asarray(override.get("inertia", props.inertia), dtype=float),
            )
        halves[name] = props
    return ModuleSpec(edge, sphere_radius, halves["active"], halves["passive"])
