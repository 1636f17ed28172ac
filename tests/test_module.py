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
