"""Generated lattice assemblies (harness/mission/generate.py): real modules docked face to face on the lattice."""
import numpy as np
import pytest

from harness.model.conventions import DIAGONAL
from harness.mission.generate import (
    DECK,
    EDGE,
    MODULE_MASS,
    PLATFORM_MASS,
    chain_layout,
    generate,
    platform_centre,
    tree_layout,
)
from harness.model.kinematics import body_poses, body_states
from harness.model.lattice import is_lattice_rotation
from harness.model.topology import half_name, lattice_poses, structure

SIZES = (1, 10, 64, 65, 130)


@pytest.fixture(scope="module", params=[(k, n) for k in ("chain", "tree") for n in SIZES], ids=lambda p: f"{p[0]}{p[1]}")
def case(request):
    kind, n = request.param
    return generate(kind, n)


def test_bodies_joints_mass(case):
    n = case.n_modules
    assert case.tree.n_bodies == n + 1
    assert case.tree.n_joints == n
    assert case.tree.joint_names == [f"m{k}" for k in range(1, n + 1)]
    assert case.tree.total_mass == pytest.approx(PLATFORM_MASS + n * MODULE_MASS, rel=1e-12)
    # the module's halves carry its whole mass, split by volume
    assert case.module.active.mass + case.module.passive.mass == pytest.approx(MODULE_MASS, rel=1e-12)


def test_cells_distinct_adjacent_and_above_the_deck(case):
    cells = case.layout.cells
    assert len(set(cells)) == len(cells)
    for k, (cell, parent) in enumerate(zip(cells, case.layout.parents), start=1):
        assert cell[2] >= 0 and 0 <= cell[0] < DECK and 0 <= cell[1] < DECK, f"module {k} off the deck column: {cell}"
        if parent:
            step = np.subtract(cell, cells[parent - 1])
            assert np.abs(step).sum() == 1, f"module {k} not face to face with its parent {parent}"
        else:
            assert cell[2] == 0, f"root module {k} is not on the deck"
            assert any(tuple(c) == cell and f == "+z" for f, c in case.layout.ports.values())


def test_L_is_regular_and_matches_the_layout(case):
    L = case.tree.parents
    assert L[0] == 0
    assert all(0 < L[i] <= i for i in range(1, len(L))), "a regular L has every inboard body numbered lower"
    assert list(L[1:]) == [p + 1 for p in case.layout.parents]
    assert structure(case.assembly).inboard_list == tuple(int(v) for v in L)


def test_lattice_poses_and_tree_geometry(case):
    """The dockings put every module in its cell; the tree's frames sit at the module centres at q = 0."""
    poses = lattice_poses(case.assembly, {}, case.layout.ports)
    R, p = body_poses(case.tree, case.state.base_rotation, case.state.base_position, np.zeros(case.n_modules))
    for k in range(1, case.n_modules + 1):
        pa, pp = poses[half_name(k, "active")], poses[half_name(k, "passive")]
        assert tuple(pa.cell) == case.layout.cells[k - 1] == tuple(pp.cell)
        assert is_lattice_rotation(pa.R) and np.array_equal(pa.R, pp.R)
        np.testing.assert_allclose(p[k], np.array(case.layout.cells[k - 1]) * EDGE, atol=1e-12)
        # joint axis: the module diagonal of its active half (a lattice diagonal in world)
        axis_world = R[case.tree.joints[k - 1].parent] @ case.tree.joints[k - 1].axis
        np.testing.assert_allclose(axis_world, pa.R @ DIAGONAL, atol=1e-12)
    # the base is the platform with the active halves docked to it; its frame origin is their CoM
    roots = [k for k, p in enumerate(case.layout.parents, start=1) if p == 0]
    a = case.module.active
    base_mass = PLATFORM_MASS + len(roots) * a.mass
    base_com = (PLATFORM_MASS * platform_centre() + sum(
        a.mass * (np.array(case.layout.cells[k - 1]) * EDGE + poses[half_name(k, "active")].R @ a.com) for k in roots)) / base_mass
    assert case.tree.bodies[0].mass == pytest.approx(base_mass, rel=1e-12)
    np.testing.assert_allclose(case.state.base_position, base_com, atol=1e-12)
    np.testing.assert_allclose(case.tree.bodies[0].com, 0.0, atol=1e-12)
    # the system CoM from the bodies equals platform + module centres of mass
    bs = body_states(case.tree, case.state)
    m = np.array([b.mass for b in case.tree.bodies])
    com = m @ bs.com / m.sum()
    parts = [PLATFORM_MASS * platform_centre()]
    for k in range(1, case.n_modules + 1):
        c = np.array(case.layout.cells[k - 1]) * EDGE
        for half in (case.module.active, case.module.passive):
            parts.append(half.mass * (c + poses[half_name(k, "active")].R @ half.com))
    np.testing.assert_allclose(com, np.sum(parts, axis=0) / case.tree.total_mass, atol=1e-12)


def test_motion_every_joint_120_deg():
    c = generate("chain", 10, motion_deg=120.0, duration=1.0, accel_time=0.25)
    q0, _, _ = c.motion.evaluate(0.0)
    q1, qd1, _ = c.motion.evaluate(1.0)
    np.testing.assert_allclose(q0, 0.0)
    np.testing.assert_allclose(q1, np.radians(120.0), rtol=1e-14)
    np.testing.assert_allclose(qd1, 0.0, atol=1e-14)
    assert c.motion.breakpoints == (0.0, 0.25, 0.75, 1.0)


def test_chain_is_serial_and_folds_over_the_deck():
    c = generate("chain", 70)
    assert list(c.tree.parents) == list(range(71))
    cells = c.layout.cells
    assert cells[0] == (0, 0, 0)
    assert cells[63][2] == 0 and cells[64] == (cells[63][0], cells[63][1], 1), "the second layer starts above the first's end"
    assert sum(1 for cell in cells if cell[2] == 0) == DECK * DECK


def test_tree_has_arms_from_the_platform_and_branches_at_modules():
    c = generate("tree", 50)
    L = c.tree.parents
    counts = np.bincount(L[1:], minlength=c.tree.n_bodies + 1)
    assert counts[1] == 4, "four arms from the platform"
    assert np.sum(counts[2:] >= 2) >= 5, "modules carrying two children"
    # a child of a module goes straight on or sideways, never back: passive faces of one module
    for k, p in enumerate(c.layout.parents, start=1):
        if p:
            siblings = [j for j, q in enumerate(c.layout.parents, start=1) if q == p]
            dirs = [np.subtract(c.layout.cells[j - 1], c.layout.cells[p - 1]) for j in siblings]
            for a in dirs:
                for b in dirs:
                    assert not np.array_equal(a, -b)


def test_layout_invariants_and_bad_input():
    assert len(chain_layout(200).cells) == 200
    assert len(set(tree_layout(200).cells)) == 200
    with pytest.raises(ValueError):
        generate("ring", 10)
    with pytest.raises(ValueError):
        generate("chain", 0)
