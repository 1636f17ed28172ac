"""``msr-harness export``: URDF and MJCF of a stage's tree, with part meshes; atomic, one-line errors.

The MJCF written by the command loads in MuJoCo with the canonical mass and mass matrix (the
model-level checks of tests/test_mjcf.py, applied to the command's file); the URDF with meshes loads
in PyBullet with a visual mesh per part on every link.
"""
from __future__ import annotations

import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from conftest import PAPER
from harness.mission.plan import compile_mission, start_trees
from harness.model.kinematics import mass_matrix


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "harness", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.fixture(scope="module")
def trees():
    return start_trees(compile_mission(PAPER))


@pytest.mark.parametrize("stage", [1, 3])
def test_mjcf_export_loads_in_mujoco_with_the_canonical_mass_matrix(tmp_path, trees, stage):
    mujoco = pytest.importorskip("mujoco")
    from test_mjcf import RTOL, _Mapped, _random_state

    out = tmp_path / "model" / "robot.xml"
    r = run_cli("export", str(PAPER), "--stage", str(stage), "--format", "mjcf", "-o", str(out),
                "--meshes", str(tmp_path / "meshes"), "--segments", "16")
    assert r.returncode == 0, r.stderr
    tree = trees[stage - 1]
    parts = [p.name for b in tree.bodies for p in b.parts]
    assert r.stdout.startswith(f"wrote {out} (mjcf: {tree.n_bodies} bodies")
    assert sorted(p.name for p in (tmp_path / "meshes").iterdir()) == sorted(f"{p}.stl" for p in parts)
    assert ET.parse(out).getroot().find("compiler").get("meshdir") == "../meshes"  # relative to the model file
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.ngeom == len(parts) and model.nmesh == len(parts)
    m = _Mapped(model, tree)
    assert abs(model.body_mass[m.body_ids].sum() - tree.total_mass) <= RTOL * tree.total_mass
    for seed in (1, 2):
        st = _random_state(tree, seed)
        m.set_configuration(st)
        T = m.velocity_map(st)
        Mc = mass_matrix(tree, st)
        assert np.abs(T.T @ m.mass_matrix() @ T - Mc).max() <= RTOL * np.abs(Mc).max()


def test_urdf_export_with_meshes_loads_in_pybullet(tmp_path, trees):
    p = pytest.importorskip("pybullet")
    out = tmp_path / "robot.urdf"
    r = run_cli("export", str(PAPER), "--stage", "2", "--format", "urdf", "-o", str(out), "--meshes",
                str(tmp_path / "meshes"), "--mesh-format", "obj", "--segments", "16")
    assert r.returncode == 0, r.stderr
    tree = trees[1]
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(out), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        link_of = {p.getJointInfo(body, i, physicsClientId=cid)[12].decode(): i
                   for i in range(p.getNumJoints(body, physicsClientId=cid))}
        link_of[p.getBodyInfo(body, physicsClientId=cid)[0].decode()] = -1
        shown: dict[int, list[str]] = {}
        for shape in p.getVisualShapeData(body, physicsClientId=cid):
            assert shape[2] == p.GEOM_MESH
            filename = Path(shape[4].decode())
            assert filename.is_file() and filename.parent == tmp_path / "meshes" and filename.suffix == ".obj"
            shown.setdefault(shape[1], []).append(filename.stem)
        assert len(shown) == tree.n_bodies  # a visual shape on every link
        for b in tree.bodies:
            assert shown[link_of[b.name]] == [part.name for part in b.parts], b.name
        masses = [p.getDynamicsInfo(body, link_of[b.name], physicsClientId=cid)[0] for b in tree.bodies]
        assert sum(masses) == pytest.approx(tree.total_mass, rel=1e-12)
    finally:
        p.disconnect(cid)


def test_export_without_meshes_has_no_geometry(tmp_path):
    out = tmp_path / "robot.xml"
    r = run_cli("export", str(PAPER), "--format", "mjcf", "-o", str(out))
    assert r.returncode == 0, r.stderr
    root = ET.parse(out).getroot()
    assert root.find("asset") is None and not root.findall(".//geom")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.xml"]


@pytest.mark.parametrize("args, message", [
    (["--format", "sdf"], r"--format: unsupported format 'sdf' \(supported: urdf, mjcf\)"),
    (["--stage", "0"], r".*paper_mission\.toml: --stage: must be between 1 and 3, got 0"),
    (["--meshes", "MESHES", "--mesh-format", "ply"], r"--mesh-format: unsupported mesh format 'ply'"),
    (["--meshes", "MESHES", "--segments", "10"], r"--segments: must be a multiple of 4, at least 8, got 10"),
    (["--meshes", "FILE"], r".*file\.txt: --meshes: not a directory"),
])
def test_export_bad_options_write_nothing(tmp_path, args, message):
    (tmp_path / "file.txt").write_text("not a directory")
    args = [str(tmp_path / "meshes") if a == "MESHES" else str(tmp_path / "file.txt") if a == "FILE" else a for a in args]
    r = run_cli("export", str(PAPER), "-o", str(tmp_path / "out.urdf"), *args)
    assert r.returncode == 2, r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and re.match("error: " + message, lines[0]), lines
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]  # no model, no mesh directory


def test_export_bad_scenario_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(PAPER.read_text().replace("motion = { m3 = 240,", "motion = { m3 = 200,"))
    r = run_cli("export", str(bad), "--format", "mjcf", "-o", str(tmp_path / "out.xml"), "--meshes", str(tmp_path / "m"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "not a multiple of 120" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_export_help_describes_every_option():
    r = run_cli("export", "--help")
    assert r.returncode == 0
    for option in ("--stage", "--format", "-o", "--meshes", "--mesh-format", "--segments"):
        m = re.search(rf"^\s+{re.escape(option)}[ ,][^\n]*\n?(\s+\S[^\n]*)?", r.stdout, flags=re.M)
        assert m is not None and len(m.group(0).split()) > 3, option  # the option and words explaining it
    r = run_cli("view", "--help")
    assert r.returncode == 0 and "--stage" in r.stdout and "FILE.html" in r.stdout
