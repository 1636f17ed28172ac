"""The robot as a Plotly 3D scene: part meshes, docking faces, joint axes, labels, ports.

Shared by the view page (:mod:`reports.view`, configurations of the mission plan) and the run
report's animation (:mod:`reports.animation`, recorded body poses).  Every part is drawn in its true
geometry, the solids of :mod:`harness.model.mesh` at :data:`DISPLAY_SEGMENTS` segments per great
circle (:func:`mesh_arrays` builds the same manifold3d solid as plain arrays: the report does not
import trimesh, which would cost it half a second): the platform box in grey, module halves in the
paper's colours (active green, passive white).  The parts
of one colour form one ``mesh3d`` trace (:class:`MeshGroup`), their vertices in part order, so a new
configuration only changes the traces' ``x``, ``y``, ``z``.

World frame: the platform frame at t = 0 (the lattice frame of the scenario), metres.  Poses are
(R, p): orientation part -> world and the part frame's origin (module or platform centre).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from harness.model.lattice import face_normal
from reports.typed_arrays import typed_array

#: segments per great circle of the displayed spheres (165 vertices per module half)
DISPLAY_SEGMENTS = 32
ACTIVE_COLOUR = "#2e9e44"  # the paper's green active half
PASSIVE_COLOUR = "#f7f7f2"  # and white passive half
PLATFORM_COLOUR = "#9aa5b4"
DOCK_COLOUR = "#ff8c00"
UNDOCK_COLOUR = "#d62728"
CLOSEST_COLOUR = "#8e24aa"
AXIS_COLOUR = "#202020"
PORT_COLOUR = "#1f4e99"
BACKGROUND = "#dde4ec"
#: how far a highlighted face is drawn outside its part (m), so that it is not hidden by the part
FACE_LIFT = 0.002
GROUPS = ("platform", "active", "passive")
GROUP_COLOURS = {"platform": PLATFORM_COLOUR, "active": ACTIVE_COLOUR, "passive": PASSIVE_COLOUR}
LIGHTING = dict(ambient=0.55, diffuse=0.75, specular=0.15, roughness=0.6, fresnel=0.1)


def f32(v) -> dict | list:
    """A float array as a single-precision typed-array spec (what the page's figure data holds); an
    empty array as an empty list."""
    a = np.ascontiguousarray(np.asarray(v, dtype=np.float32))
    return typed_array(a, np.float32) if a.size else []


def i32(v) -> dict | list:
    a = np.ascontiguousarray(np.asarray(v, dtype=np.int32))
    return typed_array(a, np.int32) if a.size else []


@dataclass(frozen=True)
class Half:
    """A module half's geometry (as :class:`harness.model.mesh.HalfShape`): edge and sphere radius (m),
    ``half`` 'active' or 'passive'."""

    edge: float
    sphere_radius: float
    half: str


@dataclass(frozen=True)
class Box:
    """The platform's geometry (as :class:`harness.model.mesh.BoxShape`): edge lengths (m)."""

    size: tuple


def shapes_from_geometry(geometry: dict) -> dict:
    """Part shapes from run.json's ``geometry.parts``."""
    out = {}
    for name, g in geometry["parts"].items():
        if g["shape"] == "box":
            out[name] = Box(tuple(float(s) for s in g["size_m"]))
        elif g["shape"] == "half":
            out[name] = Half(float(g["edge_m"]), float(g["sphere_radius_m"]), g["half"])
        else:
            raise ValueError(f"run.json: geometry.parts.{name}: unknown shape {g['shape']!r}")
    return out


_BOX_FACES = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                       [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], dtype=np.int64)


@lru_cache(maxsize=64)
def _mesh_arrays(kind: str, params: tuple, segments: int) -> tuple[np.ndarray, np.ndarray]:
    if kind == "box":
        h = np.asarray(params, dtype=float) / 2
        corners = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                            [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=float) * h
        return corners, _BOX_FACES
    import manifold3d

    edge, radius, half = params
    solid = manifold3d.Manifold.sphere(radius, segments) ^ manifold3d.Manifold.cube([edge] * 3, True)
    sign = 1.0 if half == "active" else -1.0
    mesh = solid.trim_by_plane(sign * np.ones(3) / np.sqrt(3.0), 0.0).to_mesh64()
    return np.asarray(mesh.vert_properties, dtype=float)[:, :3], np.asarray(mesh.tri_verts, dtype=np.int64)


def mesh_arrays(shape, segments: int = DISPLAY_SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (n, 3), outward triangles (m, 3)) of a part in its own frame: a module half (any
    object with ``edge``, ``sphere_radius``, ``half``: the cube of edge ``edge`` intersected with the
    ball of ``sphere_radius``, on its side of the plane x + y + z = 0, as harness.model.mesh builds
    it) or the platform box (``size``)."""
    if hasattr(shape, "size"):
        V, F = _mesh_arrays("box", tuple(float(s) for s in shape.size), 0)
    else:
        V, F = _mesh_arrays("half", (float(shape.edge), float(shape.sphere_radius), str(shape.half)), int(segments))
    return V.copy(), F.copy()


def group_of(part: str) -> str:
    """'platform', 'active' or 'passive'."""
    return "platform" if "." not in part else part.split(".")[1]


@dataclass
class MeshGroup:
    """The parts of one colour as one mesh: vertices in each part's own frame, faces indexing the
    concatenation (in part order)."""

    group: str
    parts: list  # part names
    local: list  # per part (n_i, 3) vertices in the part frame
    faces: np.ndarray  # (F, 3) into the concatenated vertices

    @property
    def n_vertices(self) -> int:
        return int(sum(len(v) for v in self.local))

    def world(self, part_poses: dict) -> np.ndarray:
        """(n_vertices, 3) world vertices for part poses ``part -> (R, p)``."""
        return np.concatenate([v @ np.asarray(part_poses[name][0]).T + part_poses[name][1]
                               for name, v in zip(self.parts, self.local)]) if self.parts else np.zeros((0, 3))

    def trace(self, vertices: np.ndarray, name: str | None = None, colour: str | None = None,
              opacity: float = 1.0) -> dict:
        return dict(type="mesh3d", name=name or self.group, x=f32(vertices[:, 0]), y=f32(vertices[:, 1]),
                    z=f32(vertices[:, 2]), i=i32(self.faces[:, 0]), j=i32(self.faces[:, 1]), k=i32(self.faces[:, 2]),
                    color=colour or GROUP_COLOURS[self.group], opacity=opacity, flatshading=True, lighting=LIGHTING,
                    lightposition=dict(x=2000, y=1000, z=3000), hoverinfo="name", showlegend=False)


def mesh_groups(shapes: dict, parts=None, segments: int = DISPLAY_SEGMENTS) -> dict[str, MeshGroup]:
    """The :class:`MeshGroup` of each colour for ``parts`` (default: every part of ``shapes``, sorted
    platform first, then by module)."""
    names = list(parts) if parts is not None else sorted(shapes, key=part_order)
    out = {}
    for group in GROUPS:
        members = [n for n in names if group_of(n) == group]
        local, faces, offset = [], [], 0
        for n in members:
            V, F = mesh_arrays(shapes[n], segments)
            local.append(V)
            faces.append(F + offset)
            offset += len(V)
        out[group] = MeshGroup(group, members, local, np.concatenate(faces) if faces else np.zeros((0, 3), np.int64))
    return out


def part_order(name: str):
    if "." not in name:
        return (0, 0, name)
    mod, half = name.split(".")
    return (1, int(mod[1:]) if mod[1:].isdigit() else 0, half)


def face_patch(shape, part_pose, face: str) -> tuple[np.ndarray, np.ndarray]:
    """The flat docking face ``face`` ('+x', ...) of a module half: its triangles of the half's mesh
    (those in the cube face's plane), lifted by :data:`FACE_LIFT`, in the world; (vertices, faces)."""
    V, F = mesh_arrays(shape)
    n = face_normal(face).astype(float)
    corners = V[F]  # (m, 3, 3)
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    on_plane = np.abs(corners.mean(axis=1) @ n - shape.edge / 2) < 1e-9
    facing = normals @ n > 1.0 - 1e-9
    used, inverse = np.unique(F[on_plane & facing].ravel(), return_inverse=True)
    local = V[used] + n * FACE_LIFT
    R, p = part_pose
    return local @ np.asarray(R).T + p, inverse.reshape(-1, 3)


def patches_trace(patches: list, name: str, colour: str) -> dict:
    """Several face patches (vertices, faces) as one mesh3d trace (empty arrays when there are none)."""
    verts, faces, offset = [], [], 0
    for v, f in patches:
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    V = np.concatenate(verts) if verts else np.zeros((0, 3))
    F = np.concatenate(faces) if faces else np.zeros((0, 3), dtype=np.int64)
    return dict(type="mesh3d", name=name, x=f32(V[:, 0]), y=f32(V[:, 1]), z=f32(V[:, 2]), i=i32(F[:, 0]),
                j=i32(F[:, 1]), k=i32(F[:, 2]), color=colour, opacity=1.0, flatshading=True, hoverinfo="name",
                showlegend=False)


def segments_xyz(segments) -> tuple[list, list, list]:
    """Line segments ((a, b) point pairs) as scatter3d x, y, z lists with None between segments."""
    xs, ys, zs = [], [], []
    for a, b in segments:
        xs += [float(a[0]), float(b[0]), None]
        ys += [float(a[1]), float(b[1]), None]
        zs += [float(a[2]), float(b[2]), None]
    return xs, ys, zs


def lines_trace(segments, name: str, colour: str, width: float = 4, dash: str = "solid") -> dict:
    x, y, z = segments_xyz(segments)
    return dict(type="scatter3d", mode="lines", name=name, x=x, y=y, z=z, line=dict(color=colour, width=width, dash=dash),
                hoverinfo="name", showlegend=False)


def text_trace(points, texts, name: str, colour: str = "#000000", size: int = 15) -> dict:
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    return dict(type="scatter3d", mode="text", name=name, x=P[:, 0].tolist(), y=P[:, 1].tolist(), z=P[:, 2].tolist(),
                text=list(texts), textfont=dict(color=colour, size=size), hoverinfo="text", showlegend=False)


def label_points(centres: np.ndarray, platform_centre, edge: float) -> np.ndarray:
    """Where module labels go: 0.75 edge outside each module centre, away from the platform centre
    and upwards (so the number sits beside the module, not inside it)."""
    centres = np.asarray(centres, dtype=float).reshape(-1, 3)
    away = centres - np.asarray(platform_centre, dtype=float)
    away[:, 2] = np.maximum(away[:, 2], 0.0) + 1.0
    away /= np.linalg.norm(away, axis=1, keepdims=True)
    return centres + 0.75 * edge * away


def port_square(centre, face: str, edge: float) -> list:
    """The outline of a platform port (a module face, edge x edge) as four segments."""
    n = face_normal(face).astype(float)
    u = np.roll(n, 1) if abs(n[0]) < 1 else np.array([0.0, 1.0, 0.0])
    u = u - n * (u @ n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    c = np.asarray(centre, dtype=float) + n * FACE_LIFT
    h = edge / 2
    corners = [c + h * (su * u + sv * v) for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    return [(corners[k], corners[(k + 1) % 4]) for k in range(4)]


def triad_segments(R, origin, length: float) -> list:
    """A body-fixed triad: three segments from ``origin`` along the body's x, y, z axes."""
    R = np.asarray(R, dtype=float)
    return [(np.asarray(origin, float), np.asarray(origin, float) + length * R[:, k]) for k in range(3)]


#: camera presets of the scene (name -> plotly scene.camera)
CAMERAS = {
    "oblique": dict(eye=dict(x=0.95, y=-0.55, z=0.6), center=dict(x=0.0, y=0.0, z=-0.15), up=dict(x=0, y=0, z=1)),
    "top": dict(eye=dict(x=0.0, y=0.15, z=0.9), center=dict(x=0.0, y=0.15, z=-0.1), up=dict(x=0, y=1, z=0)),
    "side": dict(eye=dict(x=1.2, y=0.0, z=0.15), center=dict(x=0.0, y=0.0, z=-0.1), up=dict(x=0, y=0, z=1)),
}


def camera_menu(x: float = 0.0, y: float = 1.0) -> dict:
    """Buttons that set the camera to each of :data:`CAMERAS`."""
    return dict(type="buttons", direction="right", x=x, y=y, xanchor="left", yanchor="top", showactive=False,
                pad=dict(l=4, t=4), buttons=[dict(label=f"{name} view", method="relayout", args=[{"scene.camera": cam}])
                                             for name, cam in CAMERAS.items()])


def view_box(points, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned box (lo, hi) of ``points`` grown by ``margin`` on every side."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    return P.min(axis=0) - margin, P.max(axis=0) + margin


def scene_layout(height: int = 720, title: str = "", box=None) -> dict:
    """A 3D scene: ``box`` (lo, hi) the axis ranges shown (true proportions; what lies outside is
    clipped: the platform shows as the slab under the modules), None for the whole data."""
    axis = dict(backgroundcolor=BACKGROUND, gridcolor="#ffffff", zerolinecolor="#ffffff", showbackground=True)
    layout = dict(
        title=dict(text=title, x=0.01, xanchor="left"), height=height, margin=dict(l=0, r=0, t=40, b=0),
        paper_bgcolor="#ffffff", showlegend=False, uirevision="scene",
        scene=dict(aspectmode="data", xaxis=dict(title=dict(text="x (m)"), **axis),
                   yaxis=dict(title=dict(text="y (m)"), **axis), zaxis=dict(title=dict(text="z (m)"), **axis),
                   camera=CAMERAS["oblique"]), updatemenus=[camera_menu()])
    if box is not None:
        lo, hi = (np.asarray(b, dtype=float) for b in box)
        span = hi - lo
        sc = layout["scene"]
        sc["aspectmode"] = "manual"
        sc["aspectratio"] = {a: float(v) for a, v in zip("xyz", span / span.max())}
        for a, l, h in zip("xyz", lo, hi):
            sc[f"{a}axis"]["range"] = [float(l), float(h)]
    return layout
