import itertools

import numpy as np
import pytest

from harness.model.conventions import DIAGONAL, axis_angle_matrix
from harness.model.lattice import (
    ACTIVE_FACES,
    FACE_NORMALS,
    JOINT_STEP,
    angle_to_steps,
    docked_orientation,
    face_normal,
    is_lattice_rotation,
    joint_rotation,
    rotations,
)


def test_cube_group_has_24_distinct_proper_rotations_closed_under_product():
    G = rotations()
    assert len(G) == 24
    keys = {M.tobytes() for M in G}
    assert len(keys) == 24
    for A, B in itertools.product(G, G):
        assert is_lattice_rotation(A @ B)
    for M in G:
        assert M.dtype.kind == "i"
        assert round(np.linalg.det(M)) == 1
        assert np.array_equal(M @ M.T, np.eye(3, dtype=int))


def test_joint_step_is_the_120_degree_turn_about_the_diagonal():
    R = axis_angle_matrix(DIAGONAL, 2 * np.pi / 3)
    assert np.allclose(R, JOINT_STEP, atol=1e-15)
    assert np.array_equal(JOINT_STEP @ np.array([1, 0, 0]), [0, 1, 0])
    assert np.array_equal(joint_rotation(3), np.eye(3, dtype=int))
    assert np.array_equal(joint_rotation(-1), JOINT_STEP.T)
    # the turn maps the active half's faces onto each other: the cube onto itself
    normals = {tuple(face_normal(f)) for f in ACTIVE_FACES}
    assert {tuple(JOINT_STEP @ np.array(n)) for n in normals} == normals


def test_angle_to_steps_rejects_off_lattice_angles():
    assert angle_to_steps(240) == 2
    assert angle_to_steps(-120) == -1
    with pytest.raises(ValueError):
        angle_to_steps(90)


@pytest.mark.parametrize("host_face", list(FACE_NORMALS))
@pytest.mark.parametrize("guest_face", list(FACE_NORMALS))
def test_docked_faces_oppose_and_twists_differ(host_face, guest_face):
    seen = set()
    for twist in range(4):
        R = docked_orientation(np.eye(3, dtype=int), host_face, guest_face, twist)
        assert is_lattice_rotation(R)
        assert np.array_equal(R @ face_normal(guest_face), -face_normal(host_face))
        seen.add(R.tobytes())
    assert len(seen) == 4
