"""The cubic lattice: the cube's 24 proper rotations as exact integer matrices, faces, cells.

Lattice bookkeeping (which face points where, which cell a module occupies) is done with these
integer matrices only; floating point appears only in the dynamics.
"""
from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np

# Face labels of a cube in its own frame: outward unit normals.
FACE_NORMALS: dict[str, tuple[int, int, int]] = {
    "+x": (1, 0, 0),
    "-x": (-1, 0, 0),
    "+y": (0, 1, 0),
    "-y": (0, -1, 0),
    "+z": (0, 0, 1),
    "-z": (0, 0, -1),
}
ACTIVE_FACES = ("+x", "+y", "+z")
PASSIVE_FACES = ("-x", "-y", "-z")

# Reference tangent per face, used to define the docking twist: for a face whose normal is along
# axis i, the tangent is +e_{(i+1) mod 3}.
FACE_TANGENTS: dict[str, tuple[int, int, int]] = {
    "+x": (0, 1, 0),
    "-x": (0, 1, 0),
    "+y": (0, 0, 1),
    "-y": (0, 0, 1),
    "+z": (1, 0, 0),
    "-z": (1, 0, 0),
}

# +120 deg right-handed about (1,1,1): maps e_x -> e_y -> e_z -> e_x.
JOINT_STEP = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=int)


@lru_cache(maxsize=1)
def rotations() -> tuple[np.ndarray, ...]:
    """The 24 proper rotations of the cube (signed permutation matrices with det +1)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            M = np.zeros((3, 3), dtype=int)
            for row, (col, s) in enumerate(zip(perm, signs)):
                M[row, col] = s
            if round(np.linalg.det(M)) == 1:
                M.setflags(write=False)
                out.append(M)
    return tuple(out)


def is_lattice_rotation(M: np.ndarray) -> bool:
    M = np.asarray(M)
    return M.shape == (3, 3) and any(np.array_equal(M, R) for R in rotations())


def joint_rotation(steps: int) -> np.ndarray:
    """Integer matrix of a joint turned by ``steps`` * 120 deg about the diagonal."""
    return np.linalg.matrix_power(JOINT_STEP, steps % 3)


def angle_to_steps(angle_deg: float) -> int:
    """Joint angle (deg) that must be a multiple of 120 -> number of 120-deg steps."""
    steps = angle_deg / 120.0
    if abs(steps - round(steps)) > 1e-9:
        raise ValueError(f"{angle_deg} deg is not a multiple of 120 deg")
    return int(round(steps))


def face_normal(face: str) -> np.ndarray:
    return np.array(FACE_NORMALS[face], dtype=int)


def face_of_normal(n: np.ndarray) -> str:
    n = tuple(int(v) for v in np.asarray(n))
    for name, normal in FACE_NORMALS.items():
        if normal == n:
            return name
    raise ValueError(f"not a face normal: {n}")


def docked_orientation(R_host: np.ndarray, host_face: str, guest_face: str, twist: int) -> np.ndarray:
    """Orientation of a guest half whose ``guest_face`` docks onto ``host_face`` of a host frame.

    The faces oppose (guest normal = -host normal in the world); ``twist`` (0..3) turns the guest by
    twist * 90 deg about the host face normal, measured between the faces' reference tangents.
    """
    R_host = np.asarray(R_host, dtype=int)
    n_world = R_host @ face_normal(host_face)
    t_world = R_host @ np.array(FACE_TANGENTS[host_face], dtype=int)
    for _ in range(twist % 4):
        t_world = np.cross(n_world, t_world)
    gn = face_normal(guest_face)
    gt = np.array(FACE_TANGENTS[guest_face], dtype=int)
    target = np.column_stack([-n_world, t_world, np.cross(-n_world, t_world)])
    source = np.column_stack([gn, gt, np.cross(gn, gt)])
    R = target @ source.T
    assert is_lattice_rotation(R)
    return R
