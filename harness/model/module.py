"""Module geometry and mass properties of its two halves.

A module is the cube [-a/2, a/2]^3 intersected with the ball of radius ``sphere_radius`` about its
centre (the paper's truncated sphere), cut by the plane through the centre perpendicular to the body
diagonal (1,1,1).  The *active* half (x + y + z > 0) carries the faces +x, +y, +z; the *passive* half
carries -x, -y, -z and is the point reflection of the active half.  Both frames share the module
centre as origin; the joint axis is the diagonal through it.

Mass properties (volume, first and second moments of each half) are exact to rounding.  The half
is sliced perpendicular to x: each section is a convex polygon (the square |y|, |z| <= a/2 clipped
by the cut line y + z = -x) intersected with a disk, whose area moments are closed-form sums over
its straight edges and circular arcs (``section_moments``).  The x-integral of those moments is
analytic between the slice positions where the section changes shape, which are known in closed
form (``_slice_breakpoints``); each piece is integrated by Gauss-Legendre in a variable that turns
the square-root behaviour at tangencies into an analytic one, so the rule converges geometrically.
The order is doubled until two successive orders agree to 1e-14 of the moment scale
(``_SLICE_RTOL``), otherwise ArithmeticError.  tests/test_module.py checks the whole module's
volume and second moment, and the active half's volume, centre of mass and second moments, against
closed forms (ball minus caps) to 1e-12 relative, the cut and limiting cases, and the point
reflection between the halves.  Uniform density unless the scenario overrides mass, CoM or inertia.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from harness.model.lattice import JOINT_STEP
from harness.model.section_moments import clip_halfplane, polygon_disk_moments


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


_SLICE_ORDERS = (8, 16, 32, 64, 128)  # Gauss-Legendre points per half-piece, tried in turn
_SLICE_RTOL = 1e-14  # two successive orders must agree to this, relative to the moment scale


def _slice_breakpoints(h: float, R: float) -> list[float]:
    """Slice positions x where the section (square ∩ disk ∩ half-plane) changes shape.

    The section at x is the square |y|, |z| <= h, the disk y^2 + z^2 <= R^2 - x^2 and the half-plane
    y + z >= -x (active) or <= -x (passive).  Its moments are analytic in x except where three of
    these boundaries meet in a point or the circle touches a line: the circle touches a side
    (R^2 - x^2 = h^2) or the cut line (R^2 - x^2 = x^2 / 2), passes a corner (R^2 - x^2 = 2 h^2),
    the cut line passes a corner (x = 0, +-2h), or the cut line, a side and the circle meet
    (2 x^2 +- 2 h x + 2 h^2 - R^2 = 0).  Extra points are harmless; every true kink is included.
    """
    end = min(h, R)
    cand = [-end, end, 0.0, 2 * h, -2 * h, R * math.sqrt(2.0 / 3.0), -R * math.sqrt(2.0 / 3.0)]
    for s2 in (R * R - h * h, R * R - 2 * h * h):
        if s2 > 0:
            cand += [math.sqrt(s2), -math.sqrt(s2)]
    disc = 2 * R * R - 3 * h * h
    if disc >= 0:
        root = math.sqrt(disc)
        cand += [(-h + root) / 2, (-h - root) / 2, (h + root) / 2, (h - root) / 2]
    # Where the circle touches a line at x0 a distance d beyond the slab (d < end / 2), the moments
    # near its face behave like (x0 - x)^(k/2), analytic but steep there: grade the end pieces
    # geometrically (at d, 4d, 16d, ... from the face), each piece about three times as long as its
    # distance from x0, so Gauss-Legendre converges at a fixed geometric rate on each.
    for x0 in (math.sqrt(max(R * R - h * h, 0.0)), R * math.sqrt(2.0 / 3.0)):
        d = x0 - end
        while 0.0 < d < 0.5 * end:
            cand += [end - d, d - end]
            d *= 4.0
    inside = sorted({x for x in cand if -end <= x <= end})
    out = [inside[0]]
    for x in inside[1:]:
        if x - out[-1] > 1e-14 * end:
            out.append(x)
    return out


def _section_moments(x: float, h: float, R: float, half: str) -> np.ndarray:
    """[A, Iy, Iz, Iyy, Iyz, Izz] of the section of one half at x (exact, see section_moments)."""
    square = [(-h, -h), (h, -h), (h, h), (-h, h)]
    sign = 1.0 if half == "active" else -1.0
    polygon = clip_halfplane(square, sign, sign, sign * x)
    return polygon_disk_moments(polygon, math.sqrt(max(R * R - x * x, 0.0)))


def _slice_quadrature(breaks: list[float], order: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights for integrating over x between consecutive breakpoints.

    Each piece is split at its midpoint and each half mapped by x = end -+ L t^2 (t in [0, 1]) onto
    Gauss-Legendre: a term (x - end)^(k/2), which the section moments have where the circle touches a
    line, becomes analytic in t, so the rule converges geometrically on every half-piece.
    """
    g, w = np.polynomial.legendre.leggauss(order)
    t, wt = 0.5 * (g + 1.0), 0.5 * w
    nodes, weights = [], []
    for a, b in zip(breaks[:-1], breaks[1:]):
        m = 0.5 * (a + b)
        for end, length in ((a, m - a), (b, b - m)):
            direction = 1.0 if end == a else -1.0
            nodes.append(end + direction * length * t * t)
            weights.append(wt * 2.0 * length * t)
    return np.concatenate(nodes), np.concatenate(weights)


def _slice_integral(h: float, R: float, half: str, order: int) -> np.ndarray:
    """Integrals over x of x^j times the section moments: [V, Mx, My, Mz, Mxx, Mxy, Mxz, Myy, Myz, Mzz]."""
    xs, ws = _slice_quadrature(_slice_breakpoints(h, R), order)
    S = np.array([_section_moments(float(x), h, R, half) for x in xs])  # columns A, Iy, Iz, Iyy, Iyz, Izz
    A, Iy, Iz, Iyy, Iyz, Izz = S.T
    cols = np.stack([A, xs * A, Iy, Iz, xs * xs * A, xs * Iy, xs * Iz, Iyy, Iyz, Izz])
    return cols @ ws


@lru_cache(maxsize=32)
def _unit_moments(radius_ratio: float, half: str):
    """Volume moments of a half of the unit-edge module (a = 1): V, first moments, second moments.

    Raises ArithmeticError if two successive quadrature orders do not agree to _SLICE_RTOL.
    """
    if half not in ("active", "passive"):
        raise ValueError(f"half must be 'active' or 'passive', not {half!r}")
    if not radius_ratio > 0:
        raise ValueError(f"sphere radius / edge must be positive, got {radius_ratio!r}")
    h, R = 0.5, float(radius_ratio)
    previous = None
    for order in _SLICE_ORDERS:
        m = _slice_integral(h, R, half, order)
        scale = np.array([m[0]] + [m[0] * h] * 3 + [m[0] * h * h] * 6)
        if previous is not None and np.all(np.abs(m - previous) <= _SLICE_RTOL * scale):
            break
        previous = m
    else:
        raise ArithmeticError(f"module moments did not converge for radius ratio {radius_ratio!r} ({half} half)")
    V, Mx, My, Mz, Mxx, Mxy, Mxz, Myy, Myz, Mzz = m
    first = np.array([Mx, My, Mz])
    second = np.array([[Mxx, Mxy, Mxz], [Mxy, Myy, Myz], [Mxz, Myz, Mzz]])
    return V, first, second


def solid_half_properties(edge: float, sphere_radius: float, mass: float, half: str) -> MassProperties:
    """Uniform-density properties of one half; ``mass`` is the mass of that half."""
    if half not in ("active", "passive"):
        raise ValueError(f"half must be 'active' or 'passive', not {half!r}")
    V, first, second = _unit_moments(round(sphere_radius / edge, 15), half)
    # The solid is invariant under the 120-deg turn about the diagonal: make that exact to the last bit.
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
