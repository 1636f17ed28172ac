import math

import numpy as np
import pytest

from harness.model.section_moments import clip_halfplane, polygon_disk_moments


def square(h, centre=(0.0, 0.0)):
    cu, cv = centre
    return [(cu - h, cv - h), (cu + h, cv - h), (cu + h, cv + h), (cu - h, cv + h)]


def disk_moments(rho):
    return np.array([np.pi * rho**2, 0, 0, np.pi * rho**4 / 4, 0, np.pi * rho**4 / 4])


def triangle_moments(p0, p1, p2):
    """Standard closed forms: area, area times centroid, int u^2 = A/6 (sum ui^2 + sum_{i<j} ui uj), ..."""
    (u0, v0), (u1, v1), (u2, v2) = p0, p1, p2
    A = 0.5 * ((u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0))
    uu = A / 6 * (u0 * u0 + u1 * u1 + u2 * u2 + u0 * u1 + u1 * u2 + u2 * u0)
    vv = A / 6 * (v0 * v0 + v1 * v1 + v2 * v2 + v0 * v1 + v1 * v2 + v2 * v0)
    uv = A / 12 * (2 * (u0 * v0 + u1 * v1 + u2 * v2) + u0 * v1 + u1 * v0 + u1 * v2 + u2 * v1 + u2 * v0 + u0 * v2)
    return np.array([A, A * (u0 + u1 + u2) / 3, A * (v0 + v1 + v2) / 3, uu, uv, vv])


def test_disk_inside_polygon_and_polygon_inside_disk():
    assert np.allclose(polygon_disk_moments(square(2.0), 1.3), disk_moments(1.3), rtol=1e-15, atol=1e-15)
    tri = [(0.1, 0.2), (0.6, -0.1), (0.3, 0.5)]
    assert np.allclose(polygon_disk_moments(tri, 1.0), triangle_moments(*tri), rtol=1e-14, atol=1e-16)
    assert np.all(polygon_disk_moments(square(0.1, (3.0, 0.0)), 1.0) == 0.0)


@pytest.mark.parametrize("d", [-0.7, -0.2, 0.0, 0.35, 0.9])
@pytest.mark.parametrize("phi", [0.0, 0.4, 2.0])
def test_circular_segment_closed_form(d, phi):
    # the part of the disk beyond the line n.p = d, n = (cos phi, sin phi)
    rho = 1.1
    n = np.array([math.cos(phi), math.sin(phi)])
    poly = clip_halfplane(square(3.0), n[0], n[1], -d)
    got = polygon_disk_moments(poly, rho)
    alpha = math.acos(d / rho)
    c = math.sqrt(rho * rho - d * d)
    # in coordinates s = n.p and t along the line, the chord at s has length 2 sqrt(rho^2 - s^2):
    area = rho * rho * alpha - d * c
    first = 2 / 3 * c**3  # int s
    ss = rho**4 * alpha / 4 - d * c * (2 * d * d - rho * rho) / 4  # int_d^rho s^2 2 sqrt(rho^2 - s^2) ds
    tt = 2 / 3 * (3 * rho**4 * alpha / 8 - d * c * (5 * rho * rho - 2 * d * d) / 8)  # int (2/3)(rho^2 - s^2)^(3/2)
    assert got[0] == pytest.approx(area, rel=1e-14)
    assert np.allclose(got[1:3], first * n, rtol=1e-13, atol=1e-15)
    t = np.array([-n[1], n[0]])
    S = np.array([[got[3], got[4]], [got[4], got[5]]])
    expected = ss * np.outer(n, n) + tt * np.outer(t, t)
    assert np.allclose(S, expected, rtol=0, atol=1e-14 * rho**4)


def test_corner_region_off_the_centre():
    # {u >= a, v >= a} ∩ disk: int_a^c (sqrt(rho^2 - u^2) - a) du with c = sqrt(rho^2 - a^2)
    a, rho = 0.3, 0.9
    c = math.sqrt(rho * rho - a * a)
    area = rho * rho / 2 * (math.asin(c / rho) - math.asin(a / rho)) - a * c + a * a
    got = polygon_disk_moments([(a, a), (2.0, a), (2.0, 2.0), (a, 2.0)], rho)
    assert got[0] == pytest.approx(area, rel=1e-14)
    assert got[1] == pytest.approx(got[2], rel=1e-14)
    assert got[3] == pytest.approx(got[5], rel=1e-14)


def test_random_splits_add_up():
    # a convex polygon cut by a line: the two parts' moments add up to the whole, also where the
    # line, the polygon's edges and the circle cross in every combination
    rng = np.random.default_rng(7)
    for _ in range(300):
        pts = rng.uniform(-1.2, 1.2, size=(8, 2))
        angles = np.arctan2(*(pts - pts.mean(axis=0)).T[::-1])
        hull = [tuple(p) for p in pts[np.argsort(angles)]]
        poly = hull
        for k in range(len(hull)):  # keep it convex: intersect the half-planes of the sorted fan
            p, q = hull[k], hull[(k + 1) % len(hull)]
            poly = clip_halfplane(poly, -(q[1] - p[1]), q[0] - p[0], (q[1] - p[1]) * p[0] - (q[0] - p[0]) * p[1])
        if len(poly) < 3:
            continue
        rho = rng.uniform(0.2, 1.5)
        a, b, c = rng.normal(size=3)
        whole = polygon_disk_moments(poly, rho)
        parts = polygon_disk_moments(clip_halfplane(poly, a, b, c), rho) + polygon_disk_moments(
            clip_halfplane(poly, -a, -b, -c), rho
        )
        assert np.allclose(parts, whole, rtol=0, atol=1e-14)


@pytest.mark.parametrize("eps", [0.0, 1e-15, -1e-15, 1e-13, -1e-13, 1e-10, -1e-10])
def test_vertex_on_the_circle_is_continuous(eps):
    # a triangle whose vertex (0.5, -0.25) lies on the circle while both its edges there run inside:
    # rounding may classify that vertex either way; the moments must not jump
    rho0 = math.hypot(0.5, 0.25)
    tri = [(0.5, -0.25), (0.5, 0.5), (-0.25, 0.5)]
    ref = polygon_disk_moments(tri, rho0)
    got = polygon_disk_moments(tri, rho0 * (1 + eps))
    assert np.allclose(got, ref, rtol=0, atol=1e-12 + 4 * abs(eps))


@pytest.mark.parametrize("eps", [1e-14, 1e-10, 1e-6])
def test_nearly_tangent_edge(eps):
    # square of half-width 1 - eps: the circle of radius 1 barely crosses each side; the four
    # segments have area (4 sqrt(2)/3) eps^(3/2) each to leading order
    h = 1 - eps
    got = polygon_disk_moments(square(h), 1.0)
    alpha = math.acos(h)
    segment = alpha - h * math.sqrt(1 - h * h)
    assert got[0] == pytest.approx(np.pi - 4 * segment, rel=1e-15)
