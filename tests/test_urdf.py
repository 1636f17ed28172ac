"""URDF export: the three paper stage trees load in Pinocchio, PyBullet and DART with the canonical
mass properties (total mass, CoM, locked composite inertia about the CoM) and the canonical mass
matrix, to 1e-9 relative."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from harness.model.conventions import quat_to_matrix, quat_wxyz, skew
from harness.model.kinematics import body_states, mass_matrix
from harness.mission.plan import stage_trees
from harness.mission.plan import load_scenario
from harness.model.tree import TreeState
from harness.model.urdf import principal_frame, tree_to_urdf

SCENARIO = str(Path(__file__).resolve().parents[1] / "scenarios" / "paper_mission.toml")
RTOL = 1e-9


@pytest.fixture(scope="module")
def trees():
    return stage_trees(load_scenario(SCENARIO))


def _state(tree, seed=0):
    """Base at the origin with the identity attitude (so local base coordinates are world ones)."""
    st = TreeState.at_rest(tree.n_joints)
    st.q = np.random.default_rng(seed).uniform(-2.0, 2.0, tree.n_joints)
    return st


def _locked(M):
    """(mass, CoM relative to the base origin, 3x3 inertia about the CoM) from the base 6x6 block of
    a mass matrix in the harness velocity [v_base world, w_base world, ...]."""
    m = M[0, 0]
    c = np.array([M[5, 1], M[3, 2], M[4, 0]]) / m  # M[3:6, 0:3] = m [c]x
    I_com = M[3:6, 3:6] + m * skew(c) @ skew(c)  # I_o = I_com - m [c]x [c]x
    return m, c, I_com


def _canonical(tree, st):
    M = mass_matrix(tree, st)
    bs = body_states(tree, st)
    masses = np.array([b.mass for b in tree.bodies])
    com = masses @ bs.com / masses.sum()
    return M, com


def _check(tree, st, M, com, what):
    Mc, comc = _canonical(tree, st)
    scale = np.abs(Mc).max()
    assert np.abs(M - Mc).max() <= RTOL * scale, f"{what}: mass matrix differs by {np.abs(M - Mc).max() / scale:.2e}"
    m, c, I = _locked(M)
    mc, cc, Ic = _locked(Mc)
    assert abs(m - tree.total_mass) <= RTOL * tree.total_mass
    assert abs(mc - tree.total_mass) <= 1e-14 * tree.total_mass
    assert np.allclose(cc, comc, rtol=0, atol=1e-14)  # the canonical helper itself is consistent
    assert np.abs(com - comc).max() <= RTOL * max(1.0, np.abs(comc).max()), f"{what}: CoM"
    assert np.abs(c - cc).max() <= RTOL * max(1.0, np.abs(cc).max()), f"{what}: CoM from M"
    assert np.abs(I - Ic).max() <= RTOL * np.abs(Ic).max(), f"{what}: locked inertia about the CoM"


def test_urdf_text_structure(trees):
    tree = trees[2]
    root = ET.fromstring(tree_to_urdf(tree))
    links = [link.get("name") for link in root.findall("link")]
    joints = root.findall("joint")
    assert links == tree.body_names
    assert [j.get("name") for j in joints] == tree.joint_names
    assert all(j.get("type") == "revolute" for j in joints)
    assert not root.findall(".//visual") and not root.findall(".//collision")
    for j, joint in zip(joints, tree.joints):
        assert j.find("parent").get("link") == tree.bodies[joint.parent].name
        assert j.find("child").get("link") == tree.bodies[joint.child].name
        # full precision: the text parses back to the exact doubles
        assert np.array_equal(np.array(j.find("axis").get("xyz").split(), float), joint.axis)
        assert np.array_equal(np.array(j.find("origin").get("xyz").split(), float), joint.origin)
        assert j.find("origin").get("rpy") == "0 0 0"
        lim = j.find("limit")
        assert float(lim.get("lower")) == -1e4 and float(lim.get("upper")) == 1e4
        assert float(j.find("dynamics").get("damping")) == 0.0
    for link, body in zip(root.findall("link"), tree.bodies):
        inertial = link.find("inertial")
        assert float(inertial.find("mass").get("value")) == body.mass
        assert np.array_equal(np.array(inertial.find("origin").get("xyz").split(), float), body.com)
        i = inertial.find("inertia")
        I = np.array([[i.get("ixx"), i.get("ixy"), i.get("ixz")],
                      [i.get("ixy"), i.get("iyy"), i.get("iyz")],
                      [i.get("ixz"), i.get("iyz"), i.get("izz")]], float)
        assert np.abs(I - body.inertia).max() <= 1e-16 * np.abs(body.inertia).max()


def test_principal_frame_reproduces_inertia(trees):
    from scipy.spatial.transform import Rotation

    for tree in trees:
        root = ET.fromstring(tree_to_urdf(tree, principal_axes=True))
        for link, body in zip(root.findall("link"), tree.bodies):
            inertial = link.find("inertial")
            i = inertial.find("inertia")
            assert float(i.get("ixy")) == float(i.get("ixz")) == float(i.get("iyz")) == 0.0
            rpy = np.array(inertial.find("origin").get("rpy").split(), float)
            R = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF: R = Rz(yaw) Ry(pitch) Rx(roll)
            I = R @ np.diag([float(i.get(k)) for k in ("ixx", "iyy", "izz")]) @ R.T
            assert np.abs(I - body.inertia).max() <= 1e-14 * np.abs(body.inertia).max(), body.name
    moments, R = principal_frame(np.diag([3.0, 2.0, 1.0]))
    assert np.array_equal(R, np.eye(3)) and np.array_equal(moments, [3.0, 2.0, 1.0])


@pytest.mark.parametrize("principal_axes", [False, True])
def test_pinocchio_loads_canonical_model(trees, principal_axes):
    pin = pytest.importorskip("pinocchio")
    for tree in trees:
        model = pin.buildModelFromXML(tree_to_urdf(tree, principal_axes=principal_axes), pin.JointModelFreeFlyer())
        assert model.nq == 7 + tree.n_joints and model.nv == 6 + tree.n_joints  # revolute, not continuous
        data = model.createData()
        st = _state(tree)
        q = pin.neutral(model)
        idx_v = [model.joints[model.getJointId(j.name)].idx_v for j in tree.joints]
        for j, qj in zip(tree.joints, st.q):
            q[model.joints[model.getJointId(j.name)].idx_q] = qj
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        perm = list(range(6)) + idx_v  # free flyer [v local, w local] = world at the identity attitude
        com = pin.centerOfMass(model, data, q)
        _check(tree, st, M[np.ix_(perm, perm)], com, f"pinocchio {tree.label}")


@pytest.mark.parametrize("principal_axes", [False, True])
def test_dart_loads_canonical_model(trees, principal_axes):
    dart = pytest.importorskip("dartpy")
    for tree in trees:
        loader = dart.utils.DartLoader()
        sk = loader.parseSkeletonString(tree_to_urdf(tree, principal_axes=principal_axes), dart.common.Uri(""))
        assert sk is not None
        assert sk.getRootJoint().getType() == "FreeJoint"
        assert sk.getNumDofs() == 6 + tree.n_joints
        st = _state(tree)
        for j, qj in zip(tree.joints, st.q):
            sk.getDof(j.name).setPosition(qj)
        names = [sk.getDof(i).getName() for i in range(sk.getNumDofs())]
        # FreeJoint velocity: [w, v] of the root body frame, in body coordinates (= world here)
        perm = [3, 4, 5, 0, 1, 2] + [names.index(j.name) for j in tree.joints]
        M = np.asarray(sk.getMassMatrix())
        assert abs(sk.getMass() - tree.total_mass) <= RTOL * tree.total_mass
        _check(tree, st, M[np.ix_(perm, perm)], np.asarray(sk.getCOM()), f"dart {tree.label}")


def _pybullet_model(tmp_path, tree, principal_axes):
    p = pytest.importorskip("pybullet")
    path = tmp_path / f"{tree.label.replace(' ', '_')}.urdf"
    path.write_text(tree_to_urdf(tree, principal_axes=principal_axes))
    cid = p.connect(p.DIRECT)
    body = p.loadURDF(str(path), flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
    return p, cid, body


def _pybullet_check(p, cid, body, tree, st):
    """Mass properties from PyBullet's own link data (getDynamicsInfo + getLinkState) and its mass
    matrix (calculateMassMatrix), converted to the harness conventions."""
    n = p.getNumJoints(body, physicsClientId=cid)
    assert n == tree.n_joints
    link_of = {p.getJointInfo(body, i, physicsClientId=cid)[1].decode(): i for i in range(n)}
    assert all(p.getJointInfo(body, link_of[j.name], physicsClientId=cid)[2] == p.JOINT_REVOLUTE for j in tree.joints)
    for j, qj in zip(tree.joints, st.q):
        p.resetJointState(body, link_of[j.name], qj, 0.0, physicsClientId=cid)
    base = p.getDynamicsInfo(body, -1, physicsClientId=cid)
    R_inertial = quat_to_matrix(quat_wxyz(base[4]))  # base inertial frame in the base (link) frame
    # the base link frame is at the world origin with the identity attitude
    p.resetBasePositionAndOrientation(body, tree.bodies[0].com, base[4], physicsClientId=cid)
    masses, coms, inertias = [], [], []
    for k in range(tree.n_bodies):
        link = -1 if k == 0 else link_of[tree.joints[k - 1].name]
        info = p.getDynamicsInfo(body, link, physicsClientId=cid)
        if link == -1:
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        else:
            pos, orn = p.getLinkState(body, link, computeForwardKinematics=1, physicsClientId=cid)[:2]
        R = quat_to_matrix(quat_wxyz(orn))  # world orientation of the link's inertial frame
        masses.append(info[0])
        coms.append(np.array(pos))
        inertias.append(R @ np.diag(info[2]) @ R.T)
    masses, coms = np.array(masses), np.array(coms)
    m = masses.sum()
    com = masses @ coms / m
    I_com = sum(I + mk * (skew(ck - com).T @ skew(ck - com)) for I, mk, ck in zip(inertias, masses, coms))
    Mc, comc = _canonical(tree, st)
    mc, cc, Ic = _locked(Mc)
    assert abs(m - tree.total_mass) <= RTOL * tree.total_mass
    assert np.abs(com - comc).max() <= RTOL
    assert np.abs(I_com - Ic).max() <= RTOL * np.abs(Ic).max(), np.abs(I_com - Ic).max() / np.abs(Ic).max()
    # calculateMassMatrix with a floating base: pass the joint positions only (PyBullet order); the
    # result is in [w, v] of the base *inertial* frame, in its coordinates, then the joints.
    qpb = np.zeros(n)
    for j, qj in zip(tree.joints, st.q):
        qpb[link_of[j.name]] = qj
    Mpb = np.array(p.calculateMassMatrix(body, list(qpb), physicsClientId=cid))
    nv = tree.nv
    T = np.zeros((nv, nv))  # u_harness = T u_pybullet
    T[0:3, 3:6] = R_inertial
    T[3:6, 0:3] = R_inertial
    for jj, j in enumerate(tree.joints):
        T[6 + jj, 6 + link_of[j.name]] = 1.0
    # the base inertial frame's origin is the base CoM = the base frame origin: no lever arm
    assert np.abs(np.array(base[3]) - tree.bodies[0].com).max() == 0.0
    Tinv = np.linalg.inv(T)
    M = Tinv.T @ Mpb @ Tinv
    return M, com, I_com, Ic


def test_pybullet_loads_canonical_model(trees, tmp_path):
    """PyBullet needs principal_axes=True (see the next test) and URDF_USE_INERTIA_FROM_FILE."""
    for tree in trees:
        p, cid, body = _pybullet_model(tmp_path, tree, principal_axes=True)
        try:
            st = _state(tree)
            M, com, _, _ = _pybullet_check(p, cid, body, tree, st)
            _check(tree, st, M, com, f"pybullet {tree.label}")
        finally:
            p.disconnect(cid)


def test_pybullet_own_diagonalisation_is_inaccurate(trees, tmp_path):
    """With the body-frame tensors (rpy = 0), Bullet's URDF importer diagonalises them with an absolute
    1e-6 kg m^2 threshold and drops the rest: the 800 kg platform body's inertia comes out about 4e-9
    relative off, which is why the adapter exports principal axes.  If this starts failing, Bullet
    diagonalises exactly and principal_axes is no longer needed."""
    p = pytest.importorskip("pybullet")
    tree = trees[0]
    pp, cid, body = _pybullet_model(tmp_path, tree, principal_axes=False)
    try:
        info = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        R = quat_to_matrix(quat_wxyz(info[4]))
        err = np.abs(R @ np.diag(info[2]) @ R.T - tree.bodies[0].inertia).max() / np.abs(tree.bodies[0].inertia).max()
        assert 1e-10 < err < 1e-7
    finally:
        p.disconnect(cid)


# ---------------------------------------------------------------------------------------------- meshes


def _export_with_meshes(tmp_path, tree, file_type="stl"):
    """URDF and meshes written to tmp/export, then the pair moved to tmp/moved (relative references)."""
    import shutil

    from harness.model.mesh import part_shapes
    from harness.model.urdf import write_urdf

    sc = load_scenario(SCENARIO)
    (tmp_path / "export").mkdir()
    write_urdf(tree, tmp_path / "export" / "robot.urdf", principal_axes=True, mesh_dir=tmp_path / "export" / "meshes",
               shapes=part_shapes(sc.modules, sc.platform.size), segments=32, mesh_file_type=file_type)
    shutil.move(tmp_path / "export", tmp_path / "moved")
    return tmp_path / "moved" / "robot.urdf"


def test_urdf_mesh_elements(trees, tmp_path):
    tree = trees[0]
    path = _export_with_meshes(tmp_path, tree, "obj")
    root = ET.parse(path).getroot()
    for link, body in zip(root.findall("link"), tree.bodies):
        for element in ("visual", "collision"):
            found = link.findall(element)
            assert [e.get("name") for e in found] == [p.name for p in body.parts]
            for e, part in zip(found, body.parts):
                assert e.find("origin").get("xyz") == "0 0 0" and e.find("origin").get("rpy") == "0 0 0"
                filename = e.find("geometry/mesh").get("filename")
                assert filename == f"meshes/{part.name}.obj"
                assert (path.parent / filename).is_file()
    # the inertials are those of the export without meshes
    plain = ET.fromstring(tree_to_urdf(tree, principal_axes=True))
    def inertials(r):
        return [[(e.tag, e.attrib) for e in i] for i in r.iter("inertial")]

    assert inertials(plain) == inertials(root) and len(inertials(root)) == tree.n_bodies


def test_pybullet_loads_urdf_with_meshes(trees, tmp_path):
    """Stage 1 with meshes: every link shows its parts' mesh files, and the model keeps the canonical
    mass properties and mass matrix (PyBullet ignores the collision meshes' inertia under
    URDF_USE_INERTIA_FROM_FILE)."""
    p = pytest.importorskip("pybullet")
    tree = trees[0]
    path = _export_with_meshes(tmp_path, tree)
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(path), useFixedBase=False, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        link_of = {p.getJointInfo(body, i, physicsClientId=cid)[12].decode(): i
                   for i in range(p.getNumJoints(body, physicsClientId=cid))}
        link_of[p.getBodyInfo(body, physicsClientId=cid)[0].decode()] = -1
        shown: dict[int, list[str]] = {}
        for shape in p.getVisualShapeData(body, physicsClientId=cid):
            assert shape[2] == p.GEOM_MESH
            filename = Path(shape[4].decode())
            assert filename.is_file() and filename.parent == path.parent / "meshes"
            shown.setdefault(shape[1], []).append(filename.stem)
        for b in tree.bodies:
            assert shown[link_of[b.name]] == [part.name for part in b.parts], b.name
        st = _state(tree)
        M, com, _, _ = _pybullet_check(p, cid, body, tree, st)
        _check(tree, st, M, com, "pybullet with meshes")
    finally:
        p.disconnect(cid)


def test_pinocchio_loads_urdf_with_meshes(trees, tmp_path):
    pin = pytest.importorskip("pinocchio")
    import trimesh

    tree = trees[0]
    path = _export_with_meshes(tmp_path, tree)
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    for kind in (pin.GeometryType.VISUAL, pin.GeometryType.COLLISION):
        geom = pin.buildGeomFromUrdf(model, str(path), kind, package_dirs=[str(path.parent)])
        assert geom.ngeoms == sum(len(b.parts) for b in tree.bodies)
        objects = iter(geom.geometryObjects)
        for k, b in enumerate(tree.bodies):
            joint_id = 1 if k == 0 else model.getJointId(tree.joints[k - 1].name)  # 1: the free flyer
            for part in b.parts:
                obj = next(objects)
                mesh_path = Path(obj.meshPath)
                assert mesh_path.is_file() and mesh_path.name == f"{part.name}.stl"
                assert obj.parentJoint == joint_id
                assert np.array_equal(obj.placement.homogeneous, np.eye(4))
                assert obj.geometry.num_tris == len(trimesh.load_mesh(mesh_path).faces)
    st = _state(tree)
    data = model.createData()
    q = pin.neutral(model)
    for j, qj in zip(tree.joints, st.q):
        q[model.joints[model.getJointId(j.name)].idx_q] = qj
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    perm = list(range(6)) + [model.joints[model.getJointId(j.name)].idx_v for j in tree.joints]
    _check(tree, st, M[np.ix_(perm, perm)], pin.centerOfMass(model, data, q), "pinocchio with meshes")
