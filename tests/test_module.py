import numpy as np
import pytest

from harness.model.module import combine, make_module_spec, unit_volume


def test_halves_recombine_to_the_whole_module():
    spec = make_module_spec(0.15, 0.0975, 1.5)
    whole = combine([spec.active, spec.passive])
    assert whole.mass == pytest.approx(1.5, rel=1e-14)
    assert np.allclose(whole.com, 0.0, atol=1e-15)
    # the cube's symmetry makes the whole module's inertia isotropic
    assert np.allclose(whole.inertia, whole.inertia[0, 0] * np.eye(3), rtol=0, atol=1e-12 * whole.inertia[0, 0])
    # halves: point reflections of each other, CoM on the diagonal, inertia symmetric about it
    assert np.allclose(spec.passive.com, -spec.active.com)
    assert np.allclose(spec.active.com, spec.active.com[0])
    assert spec.active.com[0] > 0
    assert np.allclose(spec.active.inertia, spec.passive.inertia)
    w = np.linalg.eigvalsh(spec.active.inertia)
    diag = np.ones(3) / np.sqrt(3)
    Iu = diag @ spec.active.inertia @ diag
    # the diagonal is a principal axis; the two eigenvalues perpendicular to it are equal
    assert np.allclose(spec.active.inertia @ diag, Iu * diag, atol=1e-15)
    others = sorted(w, key=lambda v: abs(v - Iu))[1:]
    assert others[0] == pytest.approx(others[1], rel=1e-12)


def test_limits_cube_and_sphere():
    # sphere outside the cube corners: a full cube, I = m a^2 / 6
    c = make_module_spec(1.0, 0.9, 2.0)
    cube = combine([c.active, c.passive])
    assert cube.inertia[0, 0] == pytest.approx(2.0 / 6, rel=1e-12)
    assert unit_volume(0.9) == pytest.approx(1.0, rel=1e-12)
    # sphere inside the cube: I = 2/5 m r^2 (quadrature over the sphere's circular rim)
    sph = make_module_spec(1.0, 0.5000001, 1.0)
    s = combine([sph.active, sph.passive])
    assert s.inertia[0, 0] == pytest.approx(0.4 * 0.5000001**2, rel=1e-5)
    assert unit_volume(0.5000001) == pytest.approx(4 / 3 * np.pi * 0.5000001**3, rel=1e-5)


def test_truncated_sphere_volume_matches_inclusion_exclusion():
    # exact volume of ball(r) minus the six caps beyond |x|=1/2 (caps do not overlap for r < 1/sqrt(2))
    r = 0.65
    h = r - 0.5
    cap = np.pi * h * h * (3 * r - h) / 3
    exact = 4 / 3 * np.pi * r**3 - 6 * cap
    assert unit_volume(r) == pytest.approx(exact, rel=1e-6)


def test_overrides_replace_mass_properties():
    spec = make_module_spec(0.15, 0.0975, 1.5, active_override={"mass": 2.0})
    assert spec.active.mass == 2.0
    assert spec.mass == pytest.approx(2.75)


# ---- closed forms (unit edge a = 1, h = a/2, ball radius r) -------------------------------------------
#
# Cap of the ball beyond the face x = h (h < r), with rho(t)^2 = r^2 - t^2 its section at x = t:
#   volume           pi int_h^r rho^2 dt          = pi (r - h)^2 (2r + h) / 3
#   int x dV         pi int_h^r t rho^2 dt        = pi (r^2 - h^2)^2 / 4
#   int x^2 dV       pi int_h^r t^2 rho^2 dt      = pi [r^2 (r^3 - h^3) / 3 - (r^5 - h^5) / 5]
#   int y^2 dV       pi/4 int_h^r rho^4 dt        = pi/4 [r^4 (r - h) - 2 r^2 (r^3 - h^3) / 3 + (r^5 - h^5) / 5]
# Ball: volume 4 pi r^3 / 3, int x^2 dV = 4 pi r^5 / 15; the half ball n.p > 0 (n the unit diagonal)
# has int p dV = (pi r^4 / 4) n.
# Two caps x > h and y > h meet only if r^2 > 2 h^2, so for h < r <= h sqrt(2) the module is the ball
# minus six disjoint caps.  The cap x > h lies in x + y + z >= h - sqrt(2 (r^2 - h^2)) >= 0 when
# r <= h sqrt(3/2); then the active half is the half ball minus the caps +x, +y, +z.
H = 0.5


def cap_moments(r, h=H):
    """(volume, int x, int x^2, int y^2) of the cap beyond x = h; zeros if the ball stays inside."""
    if r <= h:
        return 0.0, 0.0, 0.0, 0.0
    vol = np.pi * (r - h) ** 2 * (2 * r + h) / 3
    first = np.pi * (r * r - h * h) ** 2 / 4
    axial = np.pi * (r * r * (r**3 - h**3) / 3 - (r**5 - h**5) / 5)
    transverse = np.pi / 4 * (r**4 * (r - h) - 2 * r * r * (r**3 - h**3) / 3 + (r**5 - h**5) / 5)
    return vol, first, axial, transverse


def whole_module_closed_form(r):
    """(volume, int x^2 dV) of the unit cube ∩ ball(r), for r <= sqrt(2)/2 or r >= sqrt(3)/2."""
    if r >= np.sqrt(3) / 2:
        return 1.0, 1.0 / 12
    assert r <= np.sqrt(2) / 2, "caps overlap: no closed form stated here"
    vol, _, axial, transverse = cap_moments(r)
    return 4 * np.pi * r**3 / 3 - 6 * vol, 4 * np.pi * r**5 / 15 - 2 * axial - 4 * transverse


def active_half_closed_form(r):
    """(volume, int x dV, int x^2 dV) of the active half, for r <= sqrt(3/8) or r >= sqrt(3)/2.

    Its second moments about the centre are isotropic (int xy dV = 0) in both ranges.
    """
    if r >= np.sqrt(3) / 2:
        # half cube: u = x + y + z is a sum of three uniforms on [-1/2, 1/2] with density 3/4 - u^2 on
        # |u| <= 1/2 and (3/2 - |u|)^2 / 2 beyond; int_{u>0} u = 5/64 + 1/8 = 13/64, a third of it per axis
        return 0.5, 13 / 192, 1 / 24
    assert r <= np.sqrt(3 / 8), "the cut plane crosses the caps: no closed form stated here"
    vol, first, axial, transverse = cap_moments(r)
    return (
        2 * np.pi * r**3 / 3 - 3 * vol,
        np.pi * r**4 / (4 * np.sqrt(3)) - first,
        2 * np.pi * r**5 / 15 - axial - 2 * transverse,
    )


def whole_module_by_z_sections(r, h=H):
    """(volume, int x^2 dV) of cube ∩ ball by sections z = const, valid for every r.

    The section is the square |x|, |y| <= h ∩ the disk of radius rho = sqrt(r^2 - z^2): the disk for
    rho <= h, the square for rho >= h sqrt(2), and in between the disk minus four disjoint segments
    beyond |x| = h or |y| = h.  A segment of half-angle alpha = arccos(h / rho) has area
    rho^2 alpha - h sqrt(rho^2 - h^2) and polar moment rho^4 alpha / 2 - h^4 (tan alpha + tan^3 alpha / 3) / 2.
    The z-integral is adaptive quadrature (scipy) split where the section changes form.
    """
    from scipy.integrate import quad

    def section(z):
        rho2 = r * r - z * z
        rho = np.sqrt(rho2)
        if rho <= h:
            return np.pi * rho2, np.pi * rho2 * rho2 / 4
        if rho >= h * np.sqrt(2):
            return 4 * h * h, 4 * h**4 / 3
        alpha = np.arccos(h / rho)
        tan = np.sqrt(rho2 - h * h) / h
        area = np.pi * rho2 - 4 * (rho2 * alpha - h * np.sqrt(rho2 - h * h))
        polar = np.pi * rho2 * rho2 / 2 - 4 * (rho2 * rho2 * alpha / 2 - h**4 * (tan + tan**3 / 3) / 2)
        return area, polar / 2  # int x^2 over the section = half its polar moment

    end = min(h, r)
    points = [z for z in (np.sqrt(max(r * r - h * h, 0)), np.sqrt(max(r * r - 2 * h * h, 0))) if 0 < z < end]
    out = []
    for k in range(2):
        value, err = quad(lambda z: section(z)[k], 0.0, end, points=points or None, epsabs=0, epsrel=2e-14, limit=200)
        assert err < 1e-13 * abs(value)
        out.append(2 * value)
    return tuple(out)


def cap_abs_cut_moment(r, h=H):
    """int |x + y + z| dV over the cap beyond x = h, by sections x = const and adaptive quadrature.

    In the section (a disk of radius rho) with w = (y + z)/sqrt(2), the integrand is |x + sqrt(2) w|
    with chord weight 2 sqrt(rho^2 - w^2).  With F(w) = w sqrt(rho^2 - w^2) + rho^2 asin(w/rho) + pi rho^2/2
    and G(w) = -2/3 (rho^2 - w^2)^(3/2) (integrals of the weight and of w times it from -rho), the
    section integral is x pi rho^2 - 2 (x F(w0) + sqrt(2) G(w0)) with w0 = -x/sqrt(2) where the plane
    crosses the section, and x pi rho^2 where it misses it (x >= sqrt(2) rho).
    """
    from scipy.integrate import quad

    def section(x):
        rho2 = r * r - x * x
        rho = np.sqrt(rho2)
        w0 = -x / np.sqrt(2)
        if w0 <= -rho:
            return x * np.pi * rho2
        F = w0 * np.sqrt(rho2 - w0 * w0) + rho2 * np.arcsin(w0 / rho) + np.pi * rho2 / 2
        G = -2 / 3 * (rho2 - w0 * w0) ** 1.5
        return x * np.pi * rho2 - 2 * (x * F + np.sqrt(2) * G)

    kink = r * np.sqrt(2 / 3)  # x = sqrt(2) rho: the plane touches the section
    points = [kink] if h < kink < r else None
    value, err = quad(section, h, r, points=points, epsabs=0, epsrel=2e-14, limit=200)
    assert err < 1e-13 * value
    return value


def raw_unit_moments(r, half):
    from harness.model.module import _unit_moments

    return _unit_moments(r, half)


PAPER_RATIO = 0.0975 / 0.15


@pytest.mark.parametrize("r", [0.52, 0.6, PAPER_RATIO, 0.7, np.sqrt(2) / 2, 0.9])
def test_whole_module_volume_and_inertia_match_closed_forms(r):
    vol, second = whole_module_closed_form(r)
    assert unit_volume(r) == pytest.approx(vol, rel=1e-12)
    edge, mass = 0.15, 1.5
    spec = make_module_spec(edge, r * edge, mass)
    whole = combine([spec.active, spec.passive])
    # I_xx = rho int (y^2 + z^2) dV = 2 (mass / vol) int x^2 dV, scaled by edge^2; isotropic
    expected = 2 * mass * second / vol * edge**2
    assert np.max(np.abs(whole.inertia - expected * np.eye(3))) <= 1e-12 * expected


@pytest.mark.parametrize("r", [0.52, 0.6, PAPER_RATIO, 0.7, 0.72, 0.78, 0.85])
def test_whole_module_matches_integration_by_z_sections(r):
    # covers the range sqrt(2)/2 < r < sqrt(3)/2 where the caps overlap along the edges
    vol, second = whole_module_by_z_sections(r)
    Va, _, Sa = raw_unit_moments(r, "active")
    Vp, _, Sp = raw_unit_moments(r, "passive")
    assert Va + Vp == pytest.approx(vol, rel=1e-12)
    S = Sa + Sp
    assert np.max(np.abs(S - second * np.eye(3))) <= 1e-12 * second


@pytest.mark.parametrize("r", [0.3, 0.5, 0.55, 0.6, np.sqrt(3 / 8), 0.87, 1.2])
def test_active_half_matches_closed_forms(r):
    vol, first, second = active_half_closed_form(r)
    V, M1, S = raw_unit_moments(r, "active")
    assert V == pytest.approx(vol, rel=1e-12)
    assert np.allclose(M1, first, rtol=1e-12, atol=0)
    assert np.max(np.abs(S - second * np.eye(3))) <= 1e-12 * second
    # through the public API: CoM on the diagonal at first / vol, inertia about it
    edge, mass = 0.2, 0.8
    spec = make_module_spec(edge, r * edge, 2 * mass)
    half = spec.active
    com = np.full(3, first / vol * edge)
    assert half.mass == pytest.approx(mass, rel=1e-14)
    assert np.allclose(half.com, com, rtol=1e-12, atol=0)
    about_centre = 2 * mass * second / vol * edge**2 * np.eye(3)
    expected = about_centre - mass * (com @ com * np.eye(3) - np.outer(com, com))
    assert np.max(np.abs(half.inertia - expected)) <= 1e-12 * np.max(np.abs(expected))


@pytest.mark.parametrize("r", [PAPER_RATIO, 0.62, 0.68, np.sqrt(2) / 2])
def test_active_half_where_the_cut_crosses_the_caps(r):
    # The active half is the half ball minus, for each axis, the part of the cap +x with u > 0 and
    # the part of the cap -x with u > 0 (u = x + y + z); the second is the reflection of the part of
    # the cap +x with u < 0, so together they remove int_cap |u| dV from int u dV = sqrt(3) pi r^4 / 4.
    # Volume and second moments about the centre are half the whole module's (point reflection).
    vol, second = whole_module_closed_form(r)
    first = np.pi * r**4 / (4 * np.sqrt(3)) - cap_abs_cut_moment(r)
    V, M1, S = raw_unit_moments(r, "active")
    assert V == pytest.approx(vol / 2, rel=1e-12)
    assert np.allclose(M1, first, rtol=1e-12, atol=0)
    assert np.max(np.abs(S - second / 2 * np.eye(3))) <= 1e-12 * second
    edge = 0.15
    spec = make_module_spec(edge, r * edge, 1.5)
    assert np.allclose(spec.active.com, first / V * edge, rtol=1e-12, atol=0)


@pytest.mark.parametrize("r", [0.45, 0.52, PAPER_RATIO, 0.7, 0.75, 0.8, 0.86])
def test_halves_are_point_reflections_and_turn_symmetric(r):
    # computed independently for each half (different sections), so these relations test the integration
    Va, Ma, Sa = raw_unit_moments(r, "active")
    Vp, Mp, Sp = raw_unit_moments(r, "passive")
    scale = Va * 0.25
    assert Vp == pytest.approx(Va, rel=1e-13)
    assert np.allclose(Mp, -Ma, rtol=0, atol=1e-13 * Va)
    assert np.max(np.abs(Sp - Sa)) <= 1e-13 * scale
    # invariance under x -> y -> z: first moments equal, diagonal and off-diagonal second moments equal
    for M, S in ((Ma, Sa), (Mp, Sp)):
        assert np.ptp(M) <= 1e-13 * Va
        assert np.ptp(np.diag(S)) <= 1e-13 * scale
        assert np.ptp([S[0, 1], S[1, 2], S[0, 2]]) <= 1e-13 * scale


@pytest.mark.parametrize("r", [np.sqrt(3 / 8), np.sqrt(3 / 8) + 1e-12, np.sqrt(0.5) - 1e-9, np.sqrt(0.5) + 1e-12, 0.5 + 1e-12, np.sqrt(0.75) - 1e-12])
def test_radii_where_section_events_coincide_converge(r):
    # radii where the section's shape changes at coincident or nearly coincident slices are integrated
    # to the same accuracy as their neighbours: the moments are continuous in r
    for dr in (1e-7, -1e-7):
        V0, M0, S0 = raw_unit_moments(r, "active")
        V1, M1, S1 = raw_unit_moments(r + dr, "active")
        # first-order change in r, bounded by the sphere's surface area times dr (and its moments)
        assert abs(V1 - V0) <= 4 * np.pi * r * r * abs(dr)
        assert np.max(np.abs(M1 - M0)) <= 4 * np.pi * r**3 * abs(dr)
        assert np.max(np.abs(S1 - S0)) <= 4 * np.pi * r**4 * abs(dr)


def test_paper_module_half_properties():
    # r / a = 0.65: closed forms for the whole module, cap integral for the active half's CoM
    edge, radius, mass = 0.15, 0.0975, 1.5
    spec = make_module_spec(edge, radius, mass)
    r = radius / edge
    vol, second = whole_module_closed_form(r)
    first = np.pi * r**4 / (4 * np.sqrt(3)) - cap_abs_cut_moment(r)
    com = np.full(3, first / (vol / 2) * edge)
    about_centre = mass * second / vol * edge**2 * 2 * np.eye(3) / 2  # half the mass, same per-mass moment
    for half, sign in ((spec.active, 1), (spec.passive, -1)):
        assert half.mass == pytest.approx(mass / 2, rel=1e-14)
        assert np.allclose(half.com, sign * com, rtol=1e-12, atol=0)
        expected = about_centre - half.mass * (com @ com * np.eye(3) - np.outer(com, com))
        assert np.max(np.abs(half.inertia - expected)) <= 1e-12 * np.max(np.abs(expected))
