"""Export a :class:`MultibodyTree` as URDF text (for the engines that load URDF).

* one link per body, named as the body (``B<i>`` for an assembly), with its mass, its centre of
  mass (``<inertial><origin>``) and its inertia about the centre of mass in the body frame (so
  ``rpy = 0``); the link frame is the body frame.  By default no visual and no collision geometry
  (the harness simulates a free-floating tree without contacts); with a mesh directory, one
  ``<visual>`` and one ``<collision>`` per part of the body, both the part's mesh file
  (:mod:`harness.model.mesh`, vertices already in the body frame, so the geometry origin is zero).
  The meshes are for viewers and loaders of the whole robot: docked halves touch, so an engine that
  collides non-adjacent links would see contacts (the harness's adapters load the URDF without
  meshes);
* one joint per tree joint (``m<k>`` for a module hinge), of type ``revolute`` or ``prismatic``
  (``Joint.kind``) with very wide limits: ``continuous`` would give the joint two coordinates
  (cos, sin) in Pinocchio.  Its origin is ``joint.origin`` (the child frame origin in the parent
  frame at q = 0), ``rpy = 0`` (a child frame has its parent's orientation at the tree's zero) and
  its axis is ``joint.axis`` (rotation axis, or translation direction); no damping, no friction;
* the root link is the base body (B1 for an assembly).  URDF has no floating joint: every loader
  adds the free joint itself.

Every float is written with ``repr`` (shortest round-trip form, i.e. full double precision), so the
model that an engine reads is the canonical tree bit for bit.

PyBullet notes: ``loadURDF`` replaces the inertias of the file by values computed from the collision
shapes unless it is given the flag ``URDF_USE_INERTIA_FROM_FILE`` (see :mod:`adapters.pybullet`).  With
the flag, it diagonalises a non-diagonal inertia itself with a Jacobi iteration that stops when the
largest off-diagonal term is below an *absolute* 1e-6 kg m^2 (``btMatrix3x3::diagonalize(basis,
1e-6, 30)`` in its URDF importer), and keeps only the diagonal: for the 800 kg platform body that
changes the inertia by 4e-9 relative (7.7e-7 kg m^2), measured.  ``principal_axes=True`` therefore
writes every inertia already diagonalised (numpy ``eigh``, full precision) with the principal frame
as the inertial ``rpy``; the loaders then see zero off-diagonal terms and take the tensor as it is.
"""
from __future__ import annotations

import itertools
from xml.sax.saxutils import quoteattr

import numpy as np

from harness.model.conventions import roll_pitch_yaw
from harness.model.tree import MultibodyTree

#: joint limits written for every joint (rad, N m, rad/s; m, N, m/s for a prismatic joint): wide
#: enough never to act
JOINT_LOWER = -1.0e4
JOINT_UPPER = 1.0e4
JOINT_EFFORT = 1.0e10
JOINT_VELOCITY = 1.0e10


def float_text(x) -> str:
    """A finite float in its shortest round-trip form (``repr``)."""
    x = float(x)
    if not np.isfinite(x):
        raise ValueError(f"non-finite value {x!r} in the tree")
    return repr(x)


def vector_text(v) -> str:
    """A 3-vector as three :func:`float_text` numbers separated by spaces."""
    return " ".join(float_text(x) for x in np.asarray(v, dtype=float).reshape(3))


def principal_frame(inertia) -> tuple[np.ndarray, np.ndarray]:
    """(principal moments, rotation R with columns the principal axes, det R = +1) of an inertia.

    ``R @ diag(moments) @ R.T`` reproduces the symmetric tensor to rounding.  An already diagonal
    tensor gives R = I (so the URDF keeps ``rpy = 0``).
    """
    I = np.asarray(inertia, dtype=float)
    I = 0.5 * (I + I.T)
    if not np.any(I - np.diag(np.diag(I))):
        return np.diag(I).copy(), np.eye(3)
    moments, R = np.linalg.eigh(I)
    # order and sign the axes so that R is as close to the identity as possible: keeps the rpy
    # angles small (far from the pitch = +-90 deg singularity of the rpy conversion)
    best = max(itertools.permutations(range(3)), key=lambda perm: np.prod(np.abs(R[[0, 1, 2], list(perm)])))
    moments, R = moments[list(best)], R[:, list(best)]
    R = R * np.where(np.diag(R) < 0, -1.0, 1.0)
    if np.linalg.det(R) < 0:
        k = int(np.argmin(np.abs(np.diag(R))))
        R[:, k] = -R[:, k]
    return moments, R


def tree_to_urdf(tree: MultibodyTree, name: str = "msr", principal_axes: bool = False,
                 mesh_dir: str | None = None, mesh_file_type: str = "stl") -> str:
    """URDF text of ``tree`` (root link = the base body, revolute / prismatic joints, no geometry
    unless ``mesh_dir``).

    ``principal_axes=False`` (default): inertia about the CoM in the body frame, ``rpy = 0``.
    ``principal_axes=True``: the same tensor written as principal moments in a rotated inertial frame
    (for loaders that diagonalise inaccurately, PyBullet).
    ``mesh_dir``: the directory of the part meshes as written in the file (relative to the URDF's
    directory, see :func:`write_urdf`); every part gets a visual and a collision element referring to
    ``<mesh_dir>/<part>.<mesh_file_type>`` (the files :func:`harness.model.mesh.mesh_files` makes).
    """
    if mesh_dir is not None:
        from harness.model.mesh import mesh_file_name

        prefix = str(mesh_dir).rstrip("/")
    lines = ['<?xml version="1.0"?>', f"<robot name={quoteattr(name)}>"]
    for body in tree.bodies:
        I = np.asarray(body.inertia, dtype=float)
        if not np.allclose(I, I.T, rtol=0.0, atol=1e-12 * max(1.0, np.abs(I).max())):
            raise ValueError(f"body {body.name}: inertia is not symmetric")
        if principal_axes:
            moments, R = principal_frame(I)
            rpy = roll_pitch_yaw(R) if np.any(R != np.eye(3)) else np.zeros(3)
            I = np.diag(moments)
        else:
            rpy = np.zeros(3)
        # symmetrise exactly so that the off-diagonal terms written are the ones every loader reads
        ixy, ixz, iyz = 0.5 * (I[0, 1] + I[1, 0]), 0.5 * (I[0, 2] + I[2, 0]), 0.5 * (I[1, 2] + I[2, 1])
        rpy_text = "0 0 0" if not np.any(rpy) else vector_text(rpy)
        lines += [
            f"  <link name={quoteattr(body.name)}>",
            "    <inertial>",
            f'      <origin xyz="{vector_text(body.com)}" rpy="{rpy_text}"/>',
            f'      <mass value="{float_text(body.mass)}"/>',
            f'      <inertia ixx="{float_text(I[0, 0])}" ixy="{float_text(ixy)}" ixz="{float_text(ixz)}" '
            f'iyy="{float_text(I[1, 1])}" iyz="{float_text(iyz)}" izz="{float_text(I[2, 2])}"/>',
            "    </inertial>",
        ]
        if mesh_dir is not None:
            for part in body.parts:
                filename = quoteattr(f"{prefix}/{mesh_file_name(part.name, mesh_file_type)}" if prefix
                                     else mesh_file_name(part.name, mesh_file_type))
                for element in ("visual", "collision"):
                    lines += [
                        f"    <{element} name={quoteattr(part.name)}>",
                        '      <origin xyz="0 0 0" rpy="0 0 0"/>',
                        f"      <geometry><mesh filename={filename}/></geometry>",
                        f"    </{element}>",
                    ]
        lines.append("  </link>")
    for joint in tree.joints:
        parent = tree.bodies[joint.parent].name
        child = tree.bodies[joint.child].name
        lines += [
            f'  <joint name={quoteattr(joint.name)} type="{joint.kind}">',
            f"    <parent link={quoteattr(parent)}/>",
            f"    <child link={quoteattr(child)}/>",
            f'    <origin xyz="{vector_text(joint.origin)}" rpy="0 0 0"/>',
            f'    <axis xyz="{vector_text(joint.axis)}"/>',
            f'    <limit lower="{float_text(JOINT_LOWER)}" upper="{float_text(JOINT_UPPER)}" '
            f'effort="{float_text(JOINT_EFFORT)}" velocity="{float_text(JOINT_VELOCITY)}"/>',
            '    <dynamics damping="0" friction="0"/>',
            "  </joint>",
        ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def write_urdf(tree: MultibodyTree, path, name: str = "msr", principal_axes: bool = False,
               mesh_dir=None, shapes=None, segments: int | None = None, mesh_file_type: str = "stl") -> str:
    """Write the URDF of ``tree`` to ``path``; returns the path as a string.

    With ``mesh_dir`` (a directory, created if missing) and ``shapes`` (part name -> shape, see
    :func:`harness.model.mesh.part_shapes`), also writes one mesh file per part there, at
    ``segments`` per great circle (default :data:`harness.model.mesh.DEFAULT_SEGMENTS`), and refers
    to them relative to the URDF's directory.
    """
    mesh_ref = None
    if mesh_dir is not None:
        from harness.model.mesh import DEFAULT_SEGMENTS, relative_mesh_dir, write_mesh_files

        if shapes is None:
            raise ValueError("write_urdf: mesh_dir needs the part shapes (shapes=part_shapes(...))")
        mesh_ref = relative_mesh_dir(mesh_dir, path)
    text = tree_to_urdf(tree, name, principal_axes, mesh_ref, mesh_file_type)  # raises before any file is written
    if mesh_dir is not None:
        write_mesh_files(tree, shapes, mesh_dir, DEFAULT_SEGMENTS if segments is None else segments, mesh_file_type)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return str(path)
