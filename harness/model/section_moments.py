"""Exact area moments of a convex polygon intersected with a disk centred at the origin.

The region is bounded by straight segments (parts of the polygon's edges inside the disk) and
circular arcs (parts of the circle inside the polygon).  Its moments of order 0, 1 and 2 follow
from the divergence theorem in the plane: for a homogeneous polynomial f of degree k,
``integral_Omega f dA = 1/(k+2) * contour_integral f (p . n) ds``.  On a segment from P0 to P1
``(p . n) ds = (P0 x P1) dt`` and on an arc of radius rho ``(p . n) ds = rho^2 dtheta``, so every
boundary piece contributes a closed-form term; no quadrature is involved.

Moments are returned as the array ``[A, Iu, Iv, Iuu, Iuv, Ivv]`` of the integrals of
1, u, v, u^2, u v, v^2 over the region, for points (u, v) of the plane.
"""
from __future__ import annotations

import math

import numpy as np

Point = tuple[float, float]


def clip_halfplane(polygon: list[Point], a: float, b: float, c: float) -> list[Point]:
    """The part of a convex counter-clockwise polygon where a*u + b*v + c >= 0 (Sutherland-Hodgman)."""
    out: list[Point] = []
    n = len(polygon)
    for i in range(n):
        p, q = polygon[i], polygon[(i + 1) % n]
        gp = a * p[0] + b * p[1] + c
        gq = a * q[0] + b * q[1] + c
        if gp >= 0:
            out.append(p)
        if (gp >= 0) != (gq >= 0):
            s = gp / (gp - gq)
            out.append((p[0] + s * (q[0] - p[0]), p[1] + s * (q[1] - p[1])))
    return out


def _segment_terms(p: Point, q: Point, acc: list[float]) -> None:
    """Add the contribution of the directed boundary segment p -> q."""
    (u0, v0), (u1, v1) = p, q
    cross = u0 * v1 - v0 * u1
    acc[0] += cross / 2.0
    acc[1] += cross * (u0 + u1) / 6.0
    acc[2] += cross * (v0 + v1) / 6.0
    acc[3] += cross * (u0 * u0 + u0 * u1 + u1 * u1) / 12.0
    acc[4] += cross * (2.0 * u0 * v0 + u0 * v1 + u1 * v0 + 2.0 * u1 * v1) / 24.0
    acc[5] += cross * (v0 * v0 + v0 * v1 + v1 * v1) / 12.0


def _arc_terms(rho: float, t0: float, dt: float, acc: list[float]) -> None:
    """Add the contribution of the counter-clockwise arc of radius rho from angle t0 through dt."""
    t1 = t0 + dt
    c0, s0, c1, s1 = math.cos(t0), math.sin(t0), math.cos(t1), math.sin(t1)
    r2 = rho * rho
    r3 = r2 * rho
    r4 = r2 * r2
    # integrals over [t0, t1] of cos^2, sin cos, sin^2
    sin2 = (s1 * c1 - s0 * c0) / 2.0  # (sin 2t1 - sin 2t0) / 4
    acc[0] += r2 * dt / 2.0
    acc[1] += r3 * (s1 - s0) / 3.0
    acc[2] += r3 * (c0 - c1) / 3.0
    acc[3] += r4 * (dt / 2.0 + sin2) / 4.0
    acc[4] += r4 * (s1 * s1 - s0 * s0) / 8.0
    acc[5] += r4 * (dt / 2.0 - sin2) / 4.0


def _roots(p: Point, q: Point, rho: float) -> tuple[float, float] | None:
    """Parameters t1 <= t2 where the line p + t (q - p) meets the circle of radius rho, or None."""
    du, dv = q[0] - p[0], q[1] - p[1]
    a = du * du + dv * dv
    b = 2.0 * (p[0] * du + p[1] * dv)
    c = p[0] * p[0] + p[1] * p[1] - rho * rho
    disc = b * b - 4.0 * a * c
    if a == 0.0 or disc < 0.0:
        return None
    k = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    if k == 0.0:
        return 0.0, 0.0
    t1, t2 = k / a, c / k
    return (t1, t2) if t1 <= t2 else (t2, t1)


def _lerp(p: Point, q: Point, t: float) -> Point:
    t = min(max(t, 0.0), 1.0)
    return (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]))


def _turn(p: Point, q: Point) -> float:
    """Signed angle from direction p to direction q, seen from the origin, in (-pi, pi]."""
    return math.atan2(p[0] * q[1] - p[1] * q[0], p[0] * q[0] + p[1] * q[1])


def polygon_disk_moments(polygon: list[Point], rho: float) -> np.ndarray:
    """Moments [A, Iu, Iv, Iuu, Iuv, Ivv] of (convex counter-clockwise polygon) ∩ (disk of radius rho at 0).

    Each vertex is classified once as inside or outside the disk, so the crossings found along the
    edges alternate between leaving and entering the disk even for nearly degenerate sections.  The arc
    from a point where the boundary leaves the disk to the next point where it enters has the angle
    swept, seen from the centre, by the polygon's boundary between them (that path and the arc bound a
    piece of polygon outside the disk, which does not wind around the centre), a sum of angles of
    straight steps: no 2 pi ambiguity when the two points nearly coincide.
    """
    acc = [0.0] * 6
    n = len(polygon)
    if n < 3 or rho <= 0.0:
        return np.zeros(6)
    r2 = rho * rho
    inside = [p[0] * p[0] + p[1] * p[1] <= r2 for p in polygon]
    events: list[tuple[str, Point, int]] = []  # (leaves 'out' / enters 'in', point, edge index) in order
    for i in range(n):
        p, q = polygon[i], polygon[(i + 1) % n]
        if inside[i] and inside[(i + 1) % n]:
            _segment_terms(p, q, acc)
            continue
        roots = _roots(p, q, rho)
        if inside[i]:  # leaves the disk on this edge
            x = _lerp(p, q, roots[1]) if roots else q
            _segment_terms(p, x, acc)
            events.append(("out", x, i))
        elif inside[(i + 1) % n]:  # enters the disk on this edge
            x = _lerp(p, q, roots[0]) if roots else p
            events.append(("in", x, i))
            _segment_terms(x, q, acc)
        elif roots and max(roots[0], 0.0) < min(roots[1], 1.0):  # a chord through the disk
            # (clipped to the edge: a vertex on the circle may be classified outside by rounding)
            a, b = _lerp(p, q, roots[0]), _lerp(p, q, roots[1])
            events.append(("in", a, i))
            _segment_terms(a, b, acc)
            events.append(("out", b, i))
    if not events:
        if not any(inside) and _contains_origin(polygon):
            _arc_terms(rho, 0.0, 2.0 * math.pi, acc)  # the whole disk lies inside the polygon
        return np.array(acc)
    for k, (kind, x, i) in enumerate(events):
        if kind != "out":
            continue
        _, y, j = events[(k + 1) % len(events)]
        steps = (j - i) % n or n  # vertices i+1 .. j along the boundary outside the disk
        path = [x] + [polygon[(i + s) % n] for s in range(1, steps + 1)] + [y]
        dt = sum(_turn(path[s], path[s + 1]) for s in range(len(path) - 1))
        _arc_terms(rho, math.atan2(x[1], x[0]), dt, acc)
    return np.array(acc)


def _contains_origin(polygon: list[Point]) -> bool:
    n = len(polygon)
    for i in range(n):
        p, q = polygon[i], polygon[(i + 1) % n]
        if p[0] * q[1] - p[1] * q[0] < 0.0:
            return False
    return True
