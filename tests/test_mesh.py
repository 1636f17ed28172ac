"""Part meshes: closed oriented volumes whose volume, centroid and inertia converge (as segments^-2) to
the analytic mass properties of harness.model.module; the two halves make the whole module; the
platform box is exact; body meshes place every part where the tree's mass properties say."""
from __future__ import annotations

from pathlib import Path

import manifold3d
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from harness.mission.generate import PLATFORM_MASS, PLATFORM_SIZE, generate
from harness.mission.plan import stage_trees
from harness.mission.plan import load_scenario
from harness.model.kinematics import body_poses
from harness.model.mesh import (
    BoxShape,
    HalfShape,
    body_meshes,
    box_mesh,
    half_mesh,
    mesh_bytes,
    mesh_files,
    module_mesh,
    part_shapes,
    write_mesh_files,
)
from harness.model.module import MassProperties, box_properties, combine, make_module_spec, unit_volume
from harness.model.topology import PLATFORM, half_name

SCENARIO = str(Path(__file__).resolve().parents[1] / "scenarios" / "paper_mission.toml")
#: (edge, sphere radius): the paper mission's module, a rounder and a squarer one
GEOMETRIES = [(0.15, 0.0975), (0.2, 0.11), (1.0, 0.8)]


def _analytic(edge, radius, half):
    """Volume and mass properties of a half at uniform density (1 kg module)."""
    spec = make_module_spec(edge, radius, 1.0)
    props = getattr(spec, half)
    volume = props.mass / spec.mass * unit_volume(radius / edge) * edge**3
    return volume, props


def _errors(edge, radius, half, segments):
    mesh = half_mesh(edge, radius, half, segments)
    volume, props = _analytic(edge, radius, half)
    inertia = mesh.moment_inertia * props.mass / mesh.volume  # about the mesh centroid, same mass
    return (mesh, volume - mesh.volume, np.linalg.norm(mesh.center_mass - props.com),
            np.abs(inertia - props.inertia).max() / np.abs(props.inertia).max())


def _gap(radius, segments):
    """Largest distance between the geodesic sphere's triangles and the sphere: at most the sagitta
    of an arc of one segment, 2 pi / segments."""
    return radius * (1.0 - np.cos(2.0 * np.pi / segments))


@pytest.mark.parametrize("edge, radius", GEOMETRIES)
@pytest.mark.parametrize("half", ["active", "passive"])
def test_half_mesh_is_a_closed_oriented_volume(edge, radius, half):
    mesh = half_mesh(edge, radius, half, 32)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_volume
    assert mesh.volume > 0  # outward normals
    assert len(mesh.split(only_watertight=False)) == 1
    # every vertex on the solid: inside the cube, the ball and its half-space
    v = mesh.vertices
    assert np.abs(v).max() <= edge / 2 * (1 + 1e-15)
    assert np.linalg.norm(v, axis=1).max() <= radius * (1 + 1e-14)
    side = v.sum(axis=1) * (1.0 if half == "active" else -1.0)
    assert side.min() >= -1e-15 * edge
    # the half carries its three faces (+x, +y, +z for the active half) but for the segment beyond
    # the cut plane, which it has of the opposite faces instead (the passive half is its reflection)
    whole = module_mesh(edge, radius, 32)
    sign = 1.0 if half == "active" else -1.0
    for k in range(3):
        full = _face_area(whole, k, sign * edge / 2)
        own, opposite = _face_area(mesh, k, sign * edge / 2), _face_area(mesh, k, -sign * edge / 2)
        assert full > 0 and own + opposite == pytest.approx(full, rel=1e-12)
        assert opposite < 0.25 * full


def _face_area(mesh, axis, value):
    """Area of the triangles lying on the plane x[axis] = value."""
    on = np.all(np.abs(mesh.vertices[mesh.faces][:, :, axis] - value) <= 1e-15, axis=1)
    return float(mesh.area_faces[on].sum())


@pytest.mark.parametrize("edge, radius", GEOMETRIES)
@pytest.mark.parametrize("half", ["active", "passive"])
def test_half_mesh_converges_to_analytic_mass_properties(edge, radius, half):
    """The mesh is inscribed in the convex solid: it misses a shell no thicker than the sphere gap,
    over at most half the sphere's area, so the volume error is below 2 pi r^2 gap and the centroid
    error below |dV| (r + |c|) / V_mesh.  Quadrupling the segments cuts every error about 16-fold."""
    results = {n: _errors(edge, radius, half, n) for n in (32, 128)}
    volume, props = _analytic(edge, radius, half)
    for n, (mesh, dV, dc, dI) in results.items():
        assert 0 < dV <= 2 * np.pi * radius**2 * _gap(radius, n), (n, dV / volume)
        assert dc <= dV * (radius + np.linalg.norm(props.com)) / mesh.volume, (n, dc)
    (_, dV1, dc1, dI1), (_, dV2, dc2, dI2) = results[32], results[128]
    for coarse, fine in ((dV1, dV2), (dc1, dc2), (dI1, dI2)):
        assert fine < coarse / 12.0, (coarse, fine)  # second order: 16 expected
    assert dV2 / volume < 2e-3 and dI2 < 1e-3


def test_paper_module_mesh_accuracy_at_default_resolution():
    """At the default 64 segments the paper's module halves are within 0.3 % in volume and inertia."""
    for half in ("active", "passive"):
        mesh = HalfShape(0.15, 0.0975, half).mesh()
        volume, props = _analytic(0.15, 0.0975, half)
        assert 0 < (volume - mesh.volume) / volume < 3e-3
        assert np.linalg.norm(mesh.center_mass - props.com) < 1e-4  # m, |com| = 9.8 mm
        assert np.abs(mesh.moment_inertia * props.mass / mesh.volume - props.inertia).max() < 3e-3 * np.abs(props.inertia).max()


def _manifold(mesh):
    return manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.asarray(mesh.vertices, float),
                                                 tri_verts=np.asarray(mesh.faces, np.uint64)))


@pytest.mark.parametrize("edge, radius", GEOMETRIES)
def test_halves_make_the_whole_module(edge, radius):
    active, passive = (_manifold(half_mesh(edge, radius, h, 32)) for h in ("active", "passive"))
    whole_mesh = module_mesh(edge, radius, 32)
    whole = _manifold(whole_mesh)
    assert whole_mesh.is_volume
    assert (active ^ passive).volume() <= 1e-15 * whole.volume()  # they touch on the cut only
    union = active + passive
    assert (union - whole).volume() <= 1e-15 * whole.volume() and (whole - union).volume() <= 1e-15 * whole.volume()
    assert abs(active.volume() + passive.volume() - whole.volume()) <= 1e-14 * whole.volume()
    # the passive half is the point reflection of the active half
    a, p = half_mesh(edge, radius, "active", 32), half_mesh(edge, radius, "passive", 32)
    nearest, _ = cKDTree(p.vertices).query(-a.vertices)
    assert len(a.vertices) == len(p.vertices) and nearest.max() <= 1e-14 * edge  # rounding of the booleans
    assert abs(whole_mesh.volume - unit_volume(radius / edge) * edge**3) <= 4 * np.pi * radius**2 * _gap(radius, 32)


def test_box_mesh_is_exact():
    size = (1.2, 0.7, 0.3)
    mesh = box_mesh(size)
    assert mesh.is_volume and len(mesh.faces) == 12
    assert mesh.volume == pytest.approx(np.prod(size), rel=1e-15, abs=0)
    assert np.abs(mesh.center_mass).max() <= 1e-16
    props = box_properties(800.0, size)
    assert np.abs(mesh.moment_inertia * 800.0 / mesh.volume - props.inertia).max() <= 1e-13 * np.abs(props.inertia).max()
    assert np.array_equal(BoxShape(size).mesh(16).vertices, mesh.vertices)


def test_bad_geometry_is_refused():
    with pytest.raises(ValueError, match="half must be"):
        half_mesh(0.15, 0.0975, "left")
    with pytest.raises(ValueError, match="segments"):
        half_mesh(0.15, 0.0975, "active", 30)
    with pytest.raises(ValueError, match="edge"):
        half_mesh(-0.15, 0.0975, "active")
    with pytest.raises(ValueError, match="box size"):
        box_mesh((1.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="mesh file type"):
        mesh_bytes(box_mesh((1, 1, 1)), "ply")


def _scenario_cases():
    """(tree, shape lookup, part masses) of the paper mission's stage trees and a generated tree."""
    sc = load_scenario(SCENARIO)
    masses = {name: props.mass for name, props in sc.library().props.items()}
    cases = [(tree, part_shapes(sc.modules, sc.platform.size), masses) for tree in stage_trees(sc)]
    case = generate("tree", 10)
    masses = {PLATFORM: PLATFORM_MASS}
    for k in range(1, 11):
        masses.update({half_name(k, "active"): case.module.active.mass, half_name(k, "passive"): case.module.passive.mass})
    cases.append((case.tree, part_shapes({k: case.module for k in range(1, 11)}, PLATFORM_SIZE), masses))
    return cases


@pytest.fixture(scope="module")
def cases():
    return _scenario_cases()


def test_body_meshes_carry_the_bodies_mass_properties(cases):
    """Each body's part meshes, each part's mass spread uniformly over its mesh, lumped: the body's
    mass, CoM and inertia (body frame) to the mesh resolution (64 segments)."""
    for tree, shapes, masses in cases:
        meshes = body_meshes(tree, shapes)
        assert [[name for name, _ in placed] for placed in meshes] == [[p.name for p in b.parts] for b in tree.bodies]
        for body, placed in zip(tree.bodies, meshes):
            lumped = []
            for part, (name, mesh) in zip(body.parts, placed):
                assert mesh.is_volume
                local = np.abs(mesh.vertices - part.p).max(axis=0)  # extent about the part centre
                if name == PLATFORM:
                    assert np.allclose(mesh.bounds.mean(axis=0), part.p, rtol=0, atol=1e-12)
                else:
                    assert local.max() <= shapes[name].edge / 2 * (1 + 1e-12)
                m = masses[name]
                lumped.append(MassProperties(m, mesh.center_mass, mesh.moment_inertia * m / mesh.volume))
            total = combine(lumped)
            assert abs(total.mass - body.mass) <= 1e-12 * body.mass
            assert np.linalg.norm(total.com - body.com) <= 1e-4, (tree.label, body.name)
            assert np.abs(total.inertia - body.inertia).max() <= 3e-3 * np.abs(body.inertia).max(), (tree.label, body.name)


def test_parts_do_not_overlap(cases):
    """At the tree's zero, every part mesh placed in the world through its body frame: the parts
    only touch (union volume = sum of volumes)."""
    for tree, shapes, _ in cases:
        R, p = body_poses(tree, np.eye(3), np.zeros(3), np.zeros(tree.n_joints))
        solids, total = [], 0.0
        for k, placed in enumerate(body_meshes(tree, shapes, 16)):
            for name, mesh in placed:
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = R[k], p[k]
                solids.append(_manifold(mesh.copy().apply_transform(T)))
                total += solids[-1].volume()
        union = manifold3d.Manifold.batch_boolean(solids, manifold3d.OpType.Add)
        assert abs(union.volume() - total) <= 1e-9 * total, tree.label


def test_mesh_files_round_trip(cases, tmp_path):
    tree, shapes, _ = cases[0]
    paths = write_mesh_files(tree, shapes, tmp_path / "meshes", 16, "obj")
    names = sorted(p.name for p in paths)
    assert names == sorted(f"{part.name}.obj" for b in tree.bodies for part in b.parts)
    placed = {name: mesh for body in body_meshes(tree, shapes, 16) for name, mesh in body}
    for path in paths:
        back = trimesh.load_mesh(path, process=False)
        ref = placed[path.name[: -len(".obj")]]
        assert back.is_volume
        assert abs(back.volume - ref.volume) <= 1e-13 * ref.volume
    stl = mesh_files(tree, shapes, 16, "stl")
    assert set(stl) == {n.replace(".obj", ".stl") for n in names}
    back = trimesh.load_mesh(trimesh.util.wrap_as_stream(stl["m1.active.stl"]), file_type="stl")
    assert abs(back.volume - placed["m1.active"].volume) <= 1e-6 * placed["m1.active"].volume  # float32 STL


def test_missing_shapes_are_refused(cases, tmp_path):
    from harness.model.urdf import write_urdf

    tree, shapes, _ = cases[0]
    partial = {name: shape for name, shape in shapes.items() if name != "m3.passive"}
    with pytest.raises(ValueError, match=r"body B\d+: no shape given for part 'm3.passive'"):
        body_meshes(tree, partial)
    with pytest.raises(ValueError, match="needs the part shapes"):
        write_urdf(tree, tmp_path / "r.urdf", mesh_dir=tmp_path / "meshes")
    with pytest.raises(ValueError, match="no shape given"):
        write_urdf(tree, tmp_path / "r.urdf", mesh_dir=tmp_path / "meshes", shapes=partial)
    assert not (tmp_path / "r.urdf").exists() and not (tmp_path / "meshes").exists()
