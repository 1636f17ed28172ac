"""Triangle meshes of the parts (module halves, platform box) and of every body of a tree.

A module half is the solid of :mod:`harness.model.module`: the cube [-a/2, a/2]^3 intersected with the
ball of radius ``sphere_radius`` about its centre, on one side of the plane x + y + z = 0 (active:
x + y + z >= 0, passive: <= 0).  It is built with manifold3d's exact booleans: a geodesic sphere
(an octahedron refined to ``segments`` segments per great circle) intersected with the cube, then
trimmed by the plane.  Every vertex lies on the true surface, and the solid is convex, so the mesh is
inscribed in it: its volume is slightly smaller, by a relative error of order (2 pi / segments)^2.
The flat faces (cube faces, cut plane) are exact.

Meshes are closed, watertight, consistently oriented (outward normals) ``trimesh.Trimesh`` objects,
in metres.  :func:`half_mesh`, :func:`module_mesh` and :func:`box_mesh` give a part in its own frame
(origin at the module or platform centre); :func:`body_meshes` places every part of a tree in its
body frame through ``Part.R`` and ``Part.p`` (the frames the URDF links and MJCF bodies use).

The tree does not hold part geometry: a *shape lookup* maps each part name to a :class:`HalfShape`
or :class:`BoxShape`; :func:`part_shapes` builds it from module specs and the platform size.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Mapping, Union

import manifold3d
import numpy as np
import trimesh

from harness.model.module import ModuleSpec
from harness.model.tree import MultibodyTree

#: segments per great circle of the sphere used when no resolution is given
DEFAULT_SEGMENTS = 64
#: mesh file formats written by :func:`mesh_files` (STL: binary, float32 vertices; OBJ: text, 17 decimals)
MESH_FILE_TYPES = ("stl", "obj")

_DIAGONAL_UNIT = np.ones(3) / np.sqrt(3.0)


def _check_positive(what: str, value) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{what} must be a positive finite number, got {value!r}")
    return value


def _check_segments(segments) -> int:
    if isinstance(segments, bool) or not isinstance(segments, (int, np.integer)) or segments < 8 or segments % 4:
        raise ValueError(f"segments must be an integer multiple of 4, at least 8, got {segments!r}")
    return int(segments)


def _to_trimesh(solid: manifold3d.Manifold, what: str) -> trimesh.Trimesh:
    mesh = solid.to_mesh64()
    out = trimesh.Trimesh(vertices=np.asarray(mesh.vert_properties, dtype=float)[:, :3],
                          faces=np.asarray(mesh.tri_verts, dtype=np.int64), process=False)
    if not out.is_volume:
        raise RuntimeError(f"{what}: the mesh is not a closed, consistently oriented volume")
    return out


def _module_solid(edge: float, sphere_radius: float, segments: int) -> manifold3d.Manifold:
    return manifold3d.Manifold.sphere(sphere_radius, segments) ^ manifold3d.Manifold.cube([edge] * 3, True)


@lru_cache(maxsize=64)
def _half(edge: float, sphere_radius: float, half: str, segments: int) -> trimesh.Trimesh:
    sign = 1.0 if half == "active" else -1.0
    solid = _module_solid(edge, sphere_radius, segments).trim_by_plane(sign * _DIAGONAL_UNIT, 0.0)
    return _to_trimesh(solid, f"{half} half (edge {edge!r}, sphere radius {sphere_radius!r})")


def half_mesh(edge: float, sphere_radius: float, half: str, segments: int = DEFAULT_SEGMENTS) -> trimesh.Trimesh:
    """Mesh of one module half (``"active"`` or ``"passive"``) in its own frame (module centre origin).

    ``segments``: segments per great circle of the sphere (a multiple of 4): the resolution.
    """
    if half not in ("active", "passive"):
        raise ValueError(f"half must be 'active' or 'passive', not {half!r}")
    edge = _check_positive("edge", edge)
    sphere_radius = _check_positive("sphere_radius", sphere_radius)
    return _half(edge, sphere_radius, half, _check_segments(segments)).copy()


def module_mesh(edge: float, sphere_radius: float, segments: int = DEFAULT_SEGMENTS) -> trimesh.Trimesh:
    """Mesh of the whole module (both halves, no cut) in the module frame."""
    edge = _check_positive("edge", edge)
    sphere_radius = _check_positive("sphere_radius", sphere_radius)
    return _to_trimesh(_module_solid(edge, sphere_radius, _check_segments(segments)), "module")


def box_mesh(size) -> trimesh.Trimesh:
    """Mesh of a box of edge lengths ``size`` (m) centred on its frame origin (12 triangles, exact)."""
    size = [_check_positive("box size", s) for s in np.asarray(size, dtype=float).reshape(3)]
    return trimesh.creation.box(extents=size)


@dataclass(frozen=True)
class HalfShape:
    """Geometry of a module half: module edge and sphere radius (m), ``half`` 'active' or 'passive'."""

    edge: float
    sphere_radius: float
    half: str

    def mesh(self, segments: int = DEFAULT_SEGMENTS) -> trimesh.Trimesh:
        return half_mesh(self.edge, self.sphere_radius, self.half, segments)


@dataclass(frozen=True)
class BoxShape:
    """Geometry of the platform: a box of edge lengths ``size`` (m) about its centre."""

    size: tuple[float, float, float]

    def mesh(self, segments: int = DEFAULT_SEGMENTS) -> trimesh.Trimesh:
        """The box (exact at any resolution; ``segments`` is accepted for a uniform interface)."""
        return box_mesh(self.size)


PartShape = Union[HalfShape, BoxShape]


def part_shapes(modules: Mapping[int, ModuleSpec], platform_size) -> dict[str, PartShape]:
    """Shape lookup for the platform and both halves of every module (id -> spec).

    For a scenario: ``part_shapes(scenario.modules, scenario.platform.size)``; for a generated case:
    ``part_shapes({k: case.module for k in range(1, case.n_modules + 1)}, generate.PLATFORM_SIZE)``.
    """
    from harness.model.topology import PLATFORM, half_name

    shapes: dict[str, PartShape] = {PLATFORM: BoxShape(tuple(float(s) for s in np.asarray(platform_size, float).reshape(3)))}
    for k, spec in modules.items():
        for half in ("active", "passive"):
            shapes[half_name(k, half)] = HalfShape(float(spec.edge), float(spec.sphere_radius), half)
    return shapes


def _part_transform(name: str, R, p) -> np.ndarray:
    R = np.asarray(R, dtype=float)
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-12 or np.linalg.det(R) < 0:
        raise ValueError(f"part {name}: its orientation is not a rotation matrix")
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(p, dtype=float)
    return T


def body_meshes(tree: MultibodyTree, shapes: Mapping[str, PartShape],
                segments: int = DEFAULT_SEGMENTS) -> list[list[tuple[str, trimesh.Trimesh]]]:
    """For every body (tree order), its parts' meshes as (part name, mesh) in the BODY frame."""
    out = []
    for body in tree.bodies:
        placed = []
        for part in body.parts:
            if part.name not in shapes:
                raise ValueError(f"body {body.name}: no shape given for part {part.name!r}")
            mesh = shapes[part.name].mesh(segments)
            mesh.apply_transform(_part_transform(part.name, part.R, part.p))
            placed.append((part.name, mesh))
        out.append(placed)
    return out


def mesh_file_name(part_name: str, file_type: str = "stl") -> str:
    """File name of a part's mesh (``m3.active.stl``, ``platform.stl``)."""
    if file_type not in MESH_FILE_TYPES:
        raise ValueError(f"mesh file type must be one of {', '.join(MESH_FILE_TYPES)}, not {file_type!r}")
    return f"{part_name}.{file_type}"


def mesh_bytes(mesh: trimesh.Trimesh, file_type: str = "stl") -> bytes:
    """Contents of a mesh file: binary STL, or OBJ with 17 decimals and no vertex normals (which
    would smooth the shading across the sharp edges)."""
    if file_type == "stl":
        return trimesh.exchange.stl.export_stl(mesh)
    if file_type == "obj":
        return trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_color=False,
                                               include_texture=False, digits=17, header=None).encode()
    raise ValueError(f"mesh file type must be one of {', '.join(MESH_FILE_TYPES)}, not {file_type!r}")


def mesh_files(tree: MultibodyTree, shapes: Mapping[str, PartShape], segments: int = DEFAULT_SEGMENTS,
               file_type: str = "stl") -> dict[str, bytes]:
    """One mesh file per part of the tree, its vertices in the part's body frame: file name -> bytes."""
    files: dict[str, bytes] = {}
    for placed in body_meshes(tree, shapes, segments):
        for part_name, mesh in placed:
            name = mesh_file_name(part_name, file_type)
            if name in files:
                raise ValueError(f"part {part_name!r} appears twice in the tree")
            files[name] = mesh_bytes(mesh, file_type)
    return files


def write_mesh_files(tree: MultibodyTree, shapes: Mapping[str, PartShape], mesh_dir,
                     segments: int = DEFAULT_SEGMENTS, file_type: str = "stl") -> list[Path]:
    """Write :func:`mesh_files` into ``mesh_dir`` (created if missing); returns the paths written."""
    mesh_dir = Path(mesh_dir)
    files = mesh_files(tree, shapes, segments, file_type)
    mesh_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, data in files.items():
        (mesh_dir / name).write_bytes(data)
        paths.append(mesh_dir / name)
    return paths


def relative_mesh_dir(mesh_dir, model_path) -> str:
    """``mesh_dir`` as written in a model file at ``model_path``: relative to the file's directory
    (POSIX separators), so that the file and its meshes can be moved together."""
    model_dir = Path(model_path).resolve().parent
    return Path(os.path.relpath(Path(mesh_dir).resolve(), model_dir)).as_posix()
