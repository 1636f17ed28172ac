import subprocess
import sys

import numpy as np
import pytest

from conftest import PAPER


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize("stage", [1, 2, 3])
def test_export_urdf_of_each_stage_loads_with_the_canonical_mass(tmp_path, paper, stage):
    import pinocchio as pin

    from harness.mission.plan import stage_trees

    out = tmp_path / f"stage{stage}.urdf"
    r = run_cli("export", str(PAPER), "--stage", str(stage), "--format", "urdf", "-o", str(out))
    assert r.returncode == 0, r.stderr
    model = pin.buildModelFromXML(out.read_text(), pin.JointModelFreeFlyer())
    tree = stage_trees(paper)[stage - 1]
    assert model.nq == 7 + tree.n_joints
    assert [model.names[i] for i in range(2, model.njoints)] == tree.joint_names
    data = model.createData()
    assert pin.computeTotalMass(model) == pytest.approx(tree.total_mass, rel=1e-14)
    # joint zero is the stage's start configuration: CoM of the model at q0 equals the tree's
    q = pin.neutral(model)
    com = pin.centerOfMass(model, data, q)
    from harness.model.kinematics import body_states
    from harness.model.tree import TreeState

    bs = body_states(tree, TreeState.at_rest(tree.n_joints))
    m = np.array([b.mass for b in tree.bodies])
    assert np.allclose(com, (m[:, None] * bs.com).sum(0) / m.sum(), atol=1e-12)


def test_export_rejects_a_bad_stage_and_format(tmp_path):
    r = run_cli("export", str(PAPER), "--stage", "4", "-o", str(tmp_path / "x.urdf"))
    assert r.returncode == 2 and "--stage" in r.stderr and not (tmp_path / "x.urdf").exists()
    r = run_cli("export", str(PAPER), "--format", "sdf", "-o", str(tmp_path / "x.sdf"))
    assert r.returncode == 2 and "unsupported format" in r.stderr and not (tmp_path / "x.sdf").exists()
