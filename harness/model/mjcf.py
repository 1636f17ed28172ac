"""Export a :class:`MultibodyTree` as MuJoCo MJCF text.

* one body ``B<i>`` per tree body, nested as in the tree: ``B1`` in the world body at the origin with
  the identity orientation and a free joint ``base``; every child at ``joint.origin`` in its parent
  with the identity orientation, so every MJCF body frame is the canonical body frame, and a hinge
  ``m<k>`` at the body origin (``pos = 0``, the anchor) about ``joint.axis`` (the same vector in the
  parent and child frames at the tree's zero); no range (unlimited), no damping, armature, friction
  loss or stiffness;
* an explicit ``<inertial>`` per body: its mass, ``pos`` = its CoM and ``fullinertia`` = its inertia
  about the CoM in the body frame (``ixx iyy izz ixy ixz iyz``); ``inertiafromgeom="false"``, so
  geoms never add mass;
* ``<option gravity>`` = ``tree.gravity`` (MuJoCo's own default is Earth gravity); MuJoCo's default
  options otherwise (the harness's adapter sets its integrator and step in code);
* with a mesh directory: one ``<mesh>`` asset per part (the files of :mod:`harness.model.mesh`,
  vertices in the body frame) and one mesh geom per part in its body, visual only (``contype = 0``,
  ``conaffinity = 0``, ``group = 2``).

MuJoCo's free joint coordinates: ``qpos = [x y z, qw qx qy qz]`` (body frame origin in the world, the
orientation body -> world), ``qvel = [v (world, of the body frame origin), w (body frame)]``.

Every float is written with ``repr`` (full double precision), as in :mod:`harness.model.urdf`.
"""
from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np

from harness.model.tree import MultibodyTree
from harness.model.urdf import float_text, vector_text

#: name of the free joint of the base body
BASE_JOINT = "base"
#: MuJoCo geom group of the part meshes (the usual group of visual geoms)
VISUAL_GROUP = 2


def _inertial(body) -> str:
    I = np.asarray(body.inertia, dtype=float)
    if not np.allclose(I, I.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(I).max())):
        raise ValueError(f"body {body.name}: inertia is not symmetric")
    full = [I[0, 0], I[1, 1], I[2, 2], 0.5 * (I[0, 1] + I[1, 0]), 0.5 * (I[0, 2] + I[2, 0]), 0.5 * (I[1, 2] + I[2, 1])]
    return (f'<inertial pos="{vector_text(body.com)}" mass="{float_text(body.mass)}" '
            f'fullinertia="{" ".join(float_text(x) for x in full)}"/>')


def tree_to_mjcf(tree: MultibodyTree, name: str = "msr", mesh_dir: str | None = None,
                 mesh_file_type: str = "stl") -> str:
    """MJCF text of ``tree`` (free base B1, hinges m<k>, explicit inertials).

    ``mesh_dir``: the directory of the part meshes as MuJoCo should find it (``<compiler meshdir>``:
    relative to the XML file's directory, or absolute; see :func:`write_mjcf`); every part then gets
    a visual mesh geom of file ``<part>.<mesh_file_type>``.  Without it the model has no geoms.
    """
    if mesh_dir is not None:
        from harness.model.mesh import mesh_file_name
    children: dict[int, list[int]] = {}
    for joint in tree.joints:
        children.setdefault(joint.parent, []).append(joint.child)
    compiler = 'angle="radian" inertiafromgeom="false" autolimits="true"'
    if mesh_dir is not None:
        compiler += f" meshdir={quoteattr(str(mesh_dir))}"
    lines = [f"<mujoco model={quoteattr(name)}>", f"  <compiler {compiler}/>",
             f'  <option gravity="{vector_text(tree.gravity)}"/>']
    if mesh_dir is not None:
        lines.append("  <asset>")
        for body in tree.bodies:
            for part in body.parts:
                lines.append(f"    <mesh name={quoteattr(part.name)} file={quoteattr(mesh_file_name(part.name, mesh_file_type))}/>")
        lines.append("  </asset>")
    lines.append("  <worldbody>")

    # depth-first, children in tree order; a negative entry closes body -entry - 1 (no recursion:
    # a chain of thousands of modules nests as deep)
    stack: list[tuple[int, int]] = [(0, 2)]
    while stack:
        i, depth = stack.pop()
        pad = "  " * depth
        if i < 0:
            lines.append(f"{pad}</body>")
            continue
        body = tree.bodies[i]
        pos = np.zeros(3) if i == 0 else tree.joints[i - 1].origin
        lines.append(f'{pad}<body name={quoteattr(body.name)} pos="{vector_text(pos)}">')
        if i == 0:
            lines.append(f"{pad}  <freejoint name={quoteattr(BASE_JOINT)}/>")
        else:
            joint = tree.joints[i - 1]
            lines.append(f'{pad}  <joint name={quoteattr(joint.name)} type="hinge" pos="0 0 0" axis="{vector_text(joint.axis)}" '
                         'damping="0" armature="0" frictionloss="0" stiffness="0"/>')
        lines.append(f"{pad}  {_inertial(body)}")
        if mesh_dir is not None:
            for part in body.parts:
                lines.append(f'{pad}  <geom name={quoteattr(part.name)} type="mesh" mesh={quoteattr(part.name)} '
                             f'contype="0" conaffinity="0" group="{VISUAL_GROUP}"/>')
        stack.append((-i - 1, depth))
        stack.extend((child, depth + 1) for child in reversed(children.get(i, [])))
    lines += ["  </worldbody>", "</mujoco>"]
    return "\n".join(lines) + "\n"


def write_mjcf(tree: MultibodyTree, path, name: str = "msr", mesh_dir=None, shapes=None,
               segments: int | None = None, mesh_file_type: str = "stl") -> str:
    """Write the MJCF of ``tree`` to ``path``; returns the path as a string.

    With ``mesh_dir`` (a directory, created if missing) and ``shapes`` (part name -> shape, see
    :func:`harness.model.mesh.part_shapes`), also writes one mesh file per part there, at
    ``segments`` per great circle (default :data:`harness.model.mesh.DEFAULT_SEGMENTS`), and refers
    to the directory relative to the XML file's directory.
    """
    mesh_ref = None
    if mesh_dir is not None:
        from harness.model.mesh import DEFAULT_SEGMENTS, relative_mesh_dir, write_mesh_files

        if shapes is None:
            raise ValueError("write_mjcf: mesh_dir needs the part shapes (shapes=part_shapes(...))")
        mesh_ref = relative_mesh_dir(mesh_dir, path)
    text = tree_to_mjcf(tree, name, mesh_ref, mesh_file_type)  # raises before any file is written
    if mesh_dir is not None:
        write_mesh_files(tree, shapes, mesh_dir, DEFAULT_SEGMENTS if segments is None else segments, mesh_file_type)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return str(path)
