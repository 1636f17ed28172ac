import numpy as np
import pytest

from harness.mission.feasibility import check_feasibility
from harness.mission.plan import initial_tree, stage_trees
from harness.model.topology import (
    Assembly,
    Port,
    TopologyError,
    incidence_matrix,
    path_matrix,
    structure,
)

PAPER_L = {
    1: (0, 1, 2, 3, 4, 5, 6, 7, 8, 9),  # paper: initial topology
    2: (0, 1, 2, 3, 4, 5, 1, 7, 8, 9),  # paper: after module 6 docks to module 1
    3: (0, 1, 2, 3, 4, 5, 1, 7, 8, 9, 10),  # one more module and hinge (module 10 at the arm's end)
}


def test_paper_example_tree_matrices():
    # the 6-body example of the paper's Section 3: L = (0 1 1 3 1 1)
    L = (0, 1, 1, 3, 1, 1)
    T = path_matrix(L)
    expected_T_transposed = np.array(
        [
            [-1, 0, 0, 0, 0, 0],
            [-1, -1, 0, 0, 0, 0],
            [-1, 0, -1, 0, 0, 0],
            [-1, 0, -1, -1, 0, 0],
            [-1, 0, 0, 0, -1, 0],
            [-1, 0, 0, 0, 0, -1],
        ]
    )
    assert np.array_equal(T.T, expected_T_transposed)
    S = incidence_matrix(L)
    # body 1 is the inboard body of hinges 2, 3, 5, 6 and the outboard body of hinge 1 (paper's C matrix)
    assert list(S[0]) == [-1, 1, 1, 0, 1, 1]
    assert np.array_equal(S @ T, np.eye(6, dtype=int))
    assert np.array_equal(T @ S, np.eye(6, dtype=int))


@pytest.mark.parametrize("stage", [1, 2, 3])
def test_paper_stage_inboard_lists_and_matrices(paper, stage):
    plans = check_feasibility(paper)
    assert plans[stage - 1].inboard_list == PAPER_L[stage]
    tree = stage_trees(paper)[stage - 1]
    L = tuple(int(v) for v in tree.parents)
    assert L == PAPER_L[stage]
    S, T = incidence_matrix(L), path_matrix(L)
    N = len(L)
    assert np.array_equal(S @ T, np.eye(N, dtype=int))
    # T[j, i] = -1 iff hinge j is on body i's path to inertial space
    for i in range(N):
        b, path = i + 1, set()
        while b:
            path.add(b - 1)
            b = L[b - 1]
        assert {j for j in range(N) if T[j, i] == -1} == path
    assert tree.joint_names == [f"m{k}" for k in range(1, N)]


def test_bodies_merge_and_split_at_stage_two(paper):
    t1, t2, t3 = stage_trees(paper)
    m = paper.modules[1]
    # stage 1: B1 = platform + active half of module 1 (+ module 10 stowed in the cabin)
    assert t1.bodies[0].mass == pytest.approx(800 + m.active.mass + paper.modules[10].mass)
    assert t1.bodies[5].mass == pytest.approx(m.passive.mass + m.active.mass)  # B6 = passive 5 + active 6
    # stage 2: module 6's active half joins B1; B6 keeps only module 5's passive half (paper: "the
    # masses of B1 and B6 change")
    assert t2.bodies[0].mass == pytest.approx(t1.bodies[0].mass + m.active.mass)
    assert t2.bodies[5].mass == pytest.approx(m.passive.mass)
    assert {p.name for p in t2.bodies[0].parts} == {"platform", "m1.active", "m6.active", "m10.active", "m10.passive"}
    # stage 3: module 10 leaves the cabin (B1) and becomes the arm's end: B10 = passive 9 + active 10, B11 = passive 10
    assert t3.bodies[0].mass == pytest.approx(800 + 2 * m.active.mass)
    assert {p.name for p in t3.bodies[9].parts} == {"m9.passive", "m10.active"}
    assert {p.name for p in t3.bodies[10].parts} == {"m10.passive"}
    for t in (t1, t2, t3):
        assert t.total_mass == pytest.approx(paper.total_mass, rel=1e-14)


def test_initial_tree_is_the_stage_one_tree(paper):
    tree, state = initial_tree(paper)
    t1 = stage_trees(paper)[0]
    assert tree.parents.tolist() == t1.parents.tolist()
    for a, b in zip(tree.joints, t1.joints):
        assert np.allclose(a.axis, b.axis) and np.allclose(a.origin, b.origin)
    assert np.allclose(state.base_quat, [1, 0, 0, 0])


def test_loops_and_disconnected_parts_are_rejected():
    a = Assembly((1, 2), ())
    with pytest.raises(TopologyError, match="not connected"):
        structure(a.dock(Port("platform", "arm"), Port("m1.active", "+y")))
    a = Assembly((1,), ()).dock(Port("platform", "arm"), Port("m1.active", "+y")).dock(Port("m1.passive", "-z"), Port("platform", "cabin"))
    with pytest.raises(TopologyError, match="closed kinematic loop"):
        structure(a)
    with pytest.raises(TopologyError, match="already in use"):
        Assembly((1, 2), ()).dock(Port("platform", "arm"), Port("m1.active", "+y")).dock(Port("m1.active", "+y"), Port("m2.active", "+x"))


# --- the lattice check's sweep and docking hints ------------------------------------------------------
def _brute_force_centres(scenario, assembly, poses, turned_deg):
    """Module centres with each moving hinge turned, root first, by rotating every part outboard of
    it about its current axis and pivot (the definition the composed transforms must reproduce)."""
    from harness.model.conventions import DIAGONAL, axis_angle_matrix
    from harness.model.topology import PLATFORM, half_name

    R = {p: pose.R.astype(float) for p, pose in poses.items() if p != PLATFORM}
    c = {p: pose.cell.astype(float) for p, pose in poses.items() if p != PLATFORM}
    st = structure(assembly)
    parent_of = {child: parent for _, parent, child, _ in st.hinges}
    for m, parent, child, parent_active in st.hinges:
        side = half_name(m, "active" if parent_active else "passive")
        Q = axis_angle_matrix(R[side] @ DIAGONAL * (1.0 if parent_active else -1.0), np.radians(turned_deg.get(m, 0.0)))
        pivot = c[side].copy()
        for b in range(len(st.clusters)):
            x = b
            while x in parent_of and x != child:
                x = parent_of[x]
            if x == child:
                for part in st.clusters[b]:
                    if part != PLATFORM:
                        R[part] = Q @ R[part]
                        c[part] = pivot + Q @ (c[part] - pivot)
    return np.array([c[half_name(m, "active")] for m in scenario.module_ids])


@pytest.mark.parametrize("stage", [1, 2, 3])
def test_sweep_centres_compose_the_hinge_turns(paper, stage):
    from harness.mission.feasibility import _Sweep
    from harness.model.topology import lattice_poses

    lat = check_feasibility(paper)[stage - 1]
    poses = lattice_poses(lat.assembly, lat.steps_start, paper.platform.ports)
    rng = np.random.default_rng(stage)
    turned = {m: float(rng.uniform(-240, 240)) for m in paper.module_ids}
    sweep = _Sweep(paper, structure(lat.assembly), poses)
    np.testing.assert_allclose(sweep.centres(turned), _brute_force_centres(paper, lat.assembly, poses, turned),
                               rtol=0, atol=1e-12)
    # no turn: the lattice cells
    cells = np.array([poses[f"m{m}.active"].cell for m in paper.module_ids], dtype=float)
    np.testing.assert_array_equal(sweep.centres({}), cells)


def test_integer_axis_angle_of_every_cube_rotation():
    from harness.mission.facts import integer_axis_angle, rotation_text
    from harness.model.conventions import axis_angle_matrix
    from harness.model.lattice import rotations

    seen = set()
    for R in rotations():
        angle, axis = integer_axis_angle(R)
        seen.add((angle, axis))
        if angle == 0:
            assert np.array_equal(R, np.eye(3)) and rotation_text(R) == "identity"
            continue
        assert axis[next(i for i, v in enumerate(axis) if v)] > 0
        np.testing.assert_allclose(axis_angle_matrix(np.array(axis) / np.linalg.norm(axis), np.radians(angle)), R, atol=1e-12)
    assert len(seen) == 24
    assert rotation_text([[1, 0, 0], [0, 0, 1], [0, -1, 0]]) == "-90 about (1,0,0)"


def test_dock_hint_names_the_faces_that_fit(paper):
    from harness.mission.feasibility import dock_hint
    from harness.model.topology import lattice_poses

    lat = check_feasibility(paper)[0]  # the lattice at the end of stage 1, where stage 2 docks m6 to m1
    poses = lattice_poses(lat.assembly, lat.steps_end, paper.platform.ports)
    a = Port("m1.active", "+x")
    assert dock_hint(poses, lat.assembly, a, Port("m6.active", "+y"), paper.platform.ports) == (
        "; faces of m6 adjacent to and opposite m1.active.+x: m6.active.+x")
    # the other side is named when b's face is the one that points at a
    assert dock_hint(poses, lat.assembly, Port("m1.active", "+z"), Port("m6.active", "+x"), paper.platform.ports) == (
        "; faces of m1 adjacent to and opposite m6.active.+x: m1.active.+x")
    assert dock_hint(poses, lat.assembly, a, Port("m8.active", "+y"), paper.platform.ports) == (
        "; no face of m8 is adjacent to m1.active.+x (m8 is in cell (2, 1, 0), m1.active.+x points to cell (1, 0, 0), "
        "which holds m6, whose face m6.active.+x is opposite)")
    # a face already docked is marked: m5.passive.-y holds m6.active.+y at the end of stage 1
    assert dock_hint(poses, lat.assembly, Port("m5.passive", "-y"), Port("m6.active", "+x"), paper.platform.ports) == (
        "; faces of m6 adjacent to and opposite m5.passive.-y: m6.active.+y (in use)")
