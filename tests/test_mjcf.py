"""MJCF export: the paper stage trees and a generated tree load in MuJoCo with the canonical mass,
body frames, mass matrix and kinetic energy (to 1e-9 relative); with meshes, the part meshes are
massless visual geoms placed where the tree's bodies are."""
from __future__ import annotations

import dataclasses
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from harness.mission.generate import PLATFORM_SIZE, generate
from harness.mission.plan import stage_trees
from harness.mission.plan import load_scenario
from harness.model.kinematics import body_poses, mass_matrix
from harness.model.mesh import body_meshes, part_shapes
from harness.model.mjcf import BASE_JOINT, tree_to_mjcf, write_mjcf
from harness.model.tree import TreeState

mujoco = pytest.importorskip("mujoco")

SCENARIO = str(Path(__file__).resolve().parents[1] / "scenarios" / "paper_mission.toml")
RTOL = 1e-9


def _cases():
    sc = load_scenario(SCENARIO)
    cases = [(tree, part_shapes(sc.modules, sc.platform.size)) for tree in stage_trees(sc)]
    case = generate("tree", 10)
    cases.append((case.tree, part_shapes({k: case.module for k in range(1, 11)}, PLATFORM_SIZE)))
    return cases


CASES = _cases()
IDS = [tree.label for tree, _ in CASES]


class _Mapped:
    """A compiled model with the harness <-> MuJoCo coordinate maps of a tree."""

    def __init__(self, model, tree):
        self.model, self.tree = model, tree
        self.data = mujoco.MjData(model)
        free = model.joint(BASE_JOINT).id
        self.base_q, self.base_v = int(model.jnt_qposadr[free]), int(model.jnt_dofadr[free])
        self.qadr = np.array([model.jnt_qposadr[model.joint(j.name).id] for j in tree.joints], dtype=int)
        self.dof = np.array([model.jnt_dofadr[model.joint(j.name).id] for j in tree.joints], dtype=int)
        self.body_ids = [model.body(b.name).id for b in tree.bodies]

    def set_configuration(self, st: TreeState) -> None:
        d = self.data
        d.qpos[self.base_q:self.base_q + 3] = st.base_position
        d.qpos[self.base_q + 3:self.base_q + 7] = st.base_quat
        d.qpos[self.qadr] = st.q
        mujoco.mj_forward(self.model, d)

    def velocity_map(self, st: TreeState) -> np.ndarray:
        """T with u_mujoco = T u_harness: [v, w_world, qd] -> [v, R^T w_world, qd in dof order]."""
        nv = self.tree.nv
        T = np.zeros((nv, nv))
        b = self.base_v
        T[b:b + 3, 0:3] = np.eye(3)
        T[b + 3:b + 6, 3:6] = st.base_rotation.T
        T[self.dof, 6 + np.arange(self.tree.n_joints)] = 1.0
        return T

    def mass_matrix(self) -> np.ndarray:
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        return M


def _random_state(tree, seed):
    rng = np.random.default_rng(seed)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    st = TreeState(rng.uniform(-1, 1, 3), quat * np.sign(quat[0]), rng.normal(size=3), rng.normal(size=3),
                   rng.uniform(-3, 3, tree.n_joints), rng.normal(size=tree.n_joints))
    return st


@pytest.mark.parametrize("index", range(len(CASES)), ids=IDS)
def test_mjcf_loads_canonical_model(index):
    tree, _ = CASES[index]
    model = mujoco.MjModel.from_xml_string(tree_to_mjcf(tree, "msr"))
    assert model.nbody == tree.n_bodies + 1 and model.njnt == tree.n_joints + 1
    assert model.nq == 7 + tree.n_joints and model.nv == tree.nv
    assert model.ngeom == 0
    assert np.array_equal(model.opt.gravity, tree.gravity)
    for name, values in (("damping", model.dof_damping), ("armature", model.dof_armature),
                         ("frictionloss", model.dof_frictionloss), ("stiffness", model.jnt_stiffness)):
        assert not np.any(values), name
    assert not np.any(model.jnt_limited)
    m = _Mapped(model, tree)
    assert abs(model.body_mass[m.body_ids].sum() - tree.total_mass) <= RTOL * tree.total_mass
    assert abs(model.body_subtreemass[0] - tree.total_mass) <= RTOL * tree.total_mass
    for k, j in enumerate(tree.joints):
        jid = model.joint(j.name).id
        assert model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
        assert model.jnt_bodyid[jid] == m.body_ids[j.child] and model.body_parentid[m.body_ids[j.child]] == m.body_ids[j.parent]
        assert np.abs(model.jnt_axis[jid] - j.axis).max() <= 1e-15
        assert not np.any(model.jnt_pos[jid])


@pytest.mark.parametrize("index", range(len(CASES)), ids=IDS)
def test_mjcf_mass_matrix_is_canonical(index):
    """At the stage's zero configuration (base at the origin, identity attitude, q = 0) and at random
    configurations: M_harness = T^T M_mujoco T, T the velocity map; MuJoCo's kinetic energy of random
    velocities equals the canonical 1/2 u^T M u; body frames equal the canonical ones."""
    tree, _ = CASES[index]
    m = _Mapped(mujoco.MjModel.from_xml_string(tree_to_mjcf(tree, "msr")), tree)
    m.model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    zero = _random_state(tree, 0)  # random velocities at the zero configuration
    zero.base_position, zero.base_quat, zero.q = np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(tree.n_joints)
    states = [zero] + [_random_state(tree, seed) for seed in range(1, 4)]
    for st in states:
        m.set_configuration(st)
        T = m.velocity_map(st)
        M = T.T @ m.mass_matrix() @ T
        Mc = mass_matrix(tree, st)
        scale = np.abs(Mc).max()
        assert np.abs(M - Mc).max() <= RTOL * scale, np.abs(M - Mc).max() / scale
        assert M[0, 0] == pytest.approx(tree.total_mass, rel=RTOL)
        # kinetic energy: the velocity set through the map, energy from MuJoCo itself
        u = st.velocity_vector()
        m.data.qvel[:] = T @ u
        mujoco.mj_forward(m.model, m.data)
        energy = 0.5 * u @ Mc @ u
        assert energy > 0 and abs(m.data.energy[1] - energy) <= RTOL * energy
        R, p = body_poses(tree, st.base_rotation, st.base_position, st.q)
        ids = m.body_ids
        assert np.abs(m.data.xpos[ids] - p).max() <= 1e-12
        assert np.abs(m.data.xmat[ids].reshape(-1, 3, 3) - R).max() <= 1e-12


def test_mjcf_gravity_and_text():
    tree, _ = CASES[0]
    heavy = dataclasses.replace(tree, gravity=np.array([0.0, -1.25, -9.80665]))
    model = mujoco.MjModel.from_xml_string(tree_to_mjcf(heavy, "g"))
    assert np.array_equal(model.opt.gravity, heavy.gravity)
    root = ET.fromstring(tree_to_mjcf(tree, "paper"))
    assert root.get("model") == "paper"
    assert root.find("compiler").get("inertiafromgeom") == "false"
    bodies = {b.get("name"): b for b in root.iter("body")}
    for body in tree.bodies:  # full precision: the text parses back to the exact doubles
        inertial = bodies[body.name].find("inertial")
        assert float(inertial.get("mass")) == body.mass
        assert np.array_equal(np.array(inertial.get("pos").split(), float), body.com)
        full = np.array(inertial.get("fullinertia").split(), float)
        I = body.inertia
        assert np.abs(full - [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]).max() <= 1e-16 * np.abs(I).max()
    for joint in tree.joints:
        element = bodies[tree.bodies[joint.child].name]
        assert np.array_equal(np.array(element.get("pos").split(), float), joint.origin)
        assert np.array_equal(np.array(element.find("joint").get("axis").split(), float), joint.axis)


@pytest.mark.parametrize("index", [0, len(CASES) - 1], ids=[IDS[0], IDS[-1]])
@pytest.mark.parametrize("file_type", ["stl", "obj"])
def test_mjcf_with_meshes(index, file_type, tmp_path):
    """The pair (XML, mesh directory) moved elsewhere still loads; every part is a massless,
    contact-free mesh geom whose vertices in the world are the part's mesh placed by its body's pose."""
    tree, shapes = CASES[index]
    (tmp_path / "export").mkdir()
    write_mjcf(tree, tmp_path / "export" / "robot.xml", "msr", mesh_dir=tmp_path / "export" / "meshes",
               shapes=shapes, segments=16, mesh_file_type=file_type)
    shutil.move(tmp_path / "export", tmp_path / "moved")
    path = tmp_path / "moved" / "robot.xml"
    assert ET.parse(path).getroot().find("compiler").get("meshdir") == "meshes"
    model = mujoco.MjModel.from_xml_path(str(path))
    plain = mujoco.MjModel.from_xml_string(tree_to_mjcf(tree, "msr"))
    parts = [part for b in tree.bodies for part in b.parts]
    assert model.ngeom == len(parts) and model.nmesh == len(parts)
    assert not np.any(model.geom_contype) and not np.any(model.geom_conaffinity)
    # the geoms add no mass: the body inertias are those of the model without meshes
    for attr in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        assert np.array_equal(getattr(model, attr), getattr(plain, attr)), attr
    m = _Mapped(model, tree)
    st = _random_state(tree, 7)
    m.set_configuration(st)
    T = m.velocity_map(st)
    Mc = mass_matrix(tree, st)
    assert np.abs(T.T @ m.mass_matrix() @ T - Mc).max() <= RTOL * np.abs(Mc).max()
    R, p = body_poses(tree, st.base_rotation, st.base_position, st.q)
    d = m.data
    for k, placed in enumerate(body_meshes(tree, shapes, 16)):
        for name, mesh in placed:
            g = model.geom(name).id
            assert model.geom_bodyid[g] == m.body_ids[k]
            mesh_id = model.geom_dataid[g]
            start, count = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
            local = np.asarray(model.mesh_vert[start:start + count], dtype=float)
            world = local @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g]
            expected = mesh.vertices @ R[k].T + p[k]
            assert count == len(mesh.vertices)
            distance, _ = cKDTree(expected).query(world)
            assert distance.max() <= 1e-6, (name, distance.max())  # float32 vertices in MuJoCo


def test_mjcf_missing_shapes_write_nothing(tmp_path):
    tree, shapes = CASES[0]
    with pytest.raises(ValueError, match="needs the part shapes"):
        write_mjcf(tree, tmp_path / "r.xml", mesh_dir=tmp_path / "meshes")
    partial = {name: shape for name, shape in shapes.items() if name != "platform"}
    with pytest.raises(ValueError, match="no shape given for part 'platform'"):
        write_mjcf(tree, tmp_path / "r.xml", mesh_dir=tmp_path / "meshes", shapes=partial)
    assert not (tmp_path / "r.xml").exists() and not (tmp_path / "meshes").exists()
