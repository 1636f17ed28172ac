"""URDF robots as free-floating trees: real robots of example-robot-data and a small prismatic arm
loaded by :func:`harness.mission.urdf_robot.load_urdf_robot` have Pinocchio's own URDF model's total
mass, joints, mass matrix and Newton-Euler forces (to 1e-9 relative), free or on a platform; the info
maps the URDF links and limits; bad files fail with one line naming the file and the element."""
from __future__ import annotations

import dataclasses
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path

import numpy as np
import pytest

from harness.mission.urdf_robot import UrdfError, load_urdf_robot
from harness.model import inverse_dynamics as ID
from harness.model import kinematics as K
from harness.model.conventions import matrix_to_quat, quat_xyzw, rpy_matrix, skew
from harness.model.module import box_properties
from harness.model.tree import TreeState
from harness.model.urdf import tree_to_urdf
from prismatic_tree import mixed_tree

RTOL = 1e-9


def _robots_dir() -> Path | None:
    try:
        d = Path(distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data/robots"))
    except PackageNotFoundError:
        return None
    return d if d.is_dir() else None


ROBOTS = _robots_dir()
SHARE = ROBOTS.parents[1] if ROBOTS else None  # holds the package "example-robot-data" of the package:// URIs
needs_robots = pytest.mark.skipif(ROBOTS is None, reason="example-robot-data is not installed")

REAL = {
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "panda": "panda_description/urdf/panda.urdf",  # two prismatic finger joints
    "z1": "z1_description/urdf/z1.urdf",
    "borinot": "borinot_description/urdf/borinot_flying_arm_2.urdf",
    "hextilt": "hextilt_description/urdf/hextilt_flying_arm_5.urdf",
    "tiago_pro": "tiago_pro_description/robots/tiago_pro.urdf",  # a prismatic torso lift, 33 joints
}

#: a small arm: a prismatic carriage with a non-unit axis on a rotated joint frame, a revolute elbow
#: on a rotated frame, a prismatic rod after it, a tool fixed at an angle (and a massless flange on
#: it), a continuous wheel on the base; inertial frames rotated
SMALL = """<?xml version="1.0"?>
<robot name="slider_arm">
  <link name="base">
    <inertial><origin xyz="0.01 -0.02 0.03" rpy="0.1 0.2 0.3"/><mass value="20"/>
      <inertia ixx="1.0" ixy="0.01" ixz="-0.02" iyy="1.2" iyz="0.03" izz="0.9"/></inertial>
    <visual><geometry><mesh filename="meshes/base.stl"/></geometry></visual>
  </link>
  <link name="carriage">
    <inertial><origin xyz="0.05 0 0.02" rpy="0 0.4 0"/><mass value="4"/>
      <inertia ixx="0.04" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.03"/></inertial>
    <collision><origin xyz="0 0 0.1"/><geometry><mesh filename="package://slider_arm/meshes/carriage.stl" scale="0.001 0.001 0.001"/></geometry></collision>
  </link>
  <link name="arm">
    <inertial><origin xyz="0.2 0 0"/><mass value="2"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"/></inertial>
  </link>
  <link name="rod">
    <inertial><origin xyz="0.1 0.01 0" rpy="0.2 0 0.1"/><mass value="0.3"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
  </link>
  <link name="tool">
    <inertial><origin xyz="0 0 0.03" rpy="0 0 0.7"/><mass value="0.5"/>
      <inertia ixx="0.001" ixy="0.0001" ixz="0" iyy="0.0012" iyz="0" izz="0.0008"/></inertial>
  </link>
  <link name="flange"/>
  <link name="wheel">
    <inertial><mass value="1.5"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
  </link>
  <joint name="slide" type="prismatic">
    <parent link="base"/><child link="carriage"/>
    <origin xyz="0.2 0.1 0" rpy="0 0 1.5707963267948966"/><axis xyz="0 2 2"/>
    <limit lower="-0.1" upper="0.4" effort="100" velocity="0.5"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="carriage"/><child link="arm"/>
    <origin xyz="0 0 0.1" rpy="0.3 -0.4 0.2"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="50" velocity="3"/>
  </joint>
  <joint name="extend" type="prismatic">
    <parent link="arm"/><child link="rod"/>
    <origin xyz="0.2 0 0.05" rpy="0 0 0.5"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="0.3" effort="20" velocity="0.2"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <parent link="arm"/><child link="tool"/><origin xyz="0.4 0 0" rpy="0 1.2 0"/>
  </joint>
  <joint name="flange_mount" type="fixed">
    <parent link="tool"/><child link="flange"/><origin xyz="0 0 0.05"/>
  </joint>
  <joint name="wheel_spin" type="continuous">
    <parent link="base"/><child link="wheel"/><origin xyz="-0.3 0 0" rpy="1.0 0 0"/><axis xyz="1 0 0"/>
    <limit effort="5" velocity="10"/>
  </joint>
</robot>
"""

PLATFORM = {"mass": 300.0, "size": [1.0, 1.2, 0.8], "mount": [0.1, -0.2, 0.4]}
PLATFORM_TILTED = dict(PLATFORM, mount_rpy=[0.0, -1.5707963267948966, 0.3])  # the arm on a side face


@pytest.fixture
def small(tmp_path):
    path = tmp_path / "slider_arm.urdf"
    path.write_text(SMALL)
    return path


def _path(name, tmp_path):
    if name == "small":
        path = tmp_path / "slider_arm.urdf"
        path.write_text(SMALL)
        return path
    if ROBOTS is None:
        pytest.skip("example-robot-data is not installed")
    return ROBOTS / REAL[name]


# ------------------------------------------------------------------------------------------------
# comparison with Pinocchio's own URDF parser


def pinocchio_model(path, platform=None, gravity=(0.0, 0.0, 0.0)):
    """Pinocchio's URDF model with a free flyer at the root link frame (plus the platform box)."""
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    if platform:
        Rm = rpy_matrix(platform.get("mount_rpy", [0.0, 0.0, 0.0]))
        pm = np.asarray(platform["mount"], float)
        box = box_properties(platform["mass"], platform["size"])
        model.appendBodyToJoint(1, pin.Inertia(box.mass, np.zeros(3), box.inertia), pin.SE3(Rm.T, -Rm.T @ pm))
    model.gravity = pin.Motion(np.asarray(gravity, float), np.zeros(3))
    return model


def random_state(tree, rng):
    qt = rng.normal(size=4)
    return TreeState(rng.normal(size=3), qt / np.linalg.norm(qt), rng.normal(size=3), rng.normal(size=3),
                     rng.uniform(-1.5, 1.5, tree.n_joints), rng.normal(size=tree.n_joints))


def to_pinocchio(model, tree, info, st):
    """Pinocchio (q, T) for a tree state: q with the root link frame's pose and each joint by name
    (a continuous joint as (cos, sin)); T maps the harness velocity [v_base, w_base (world), qd] to
    Pinocchio's [v, w of the root link frame (local), joint rates].  The harness base frame origin is
    the base CoM; the root link frame sits at ``link_frames[base][root]`` in it."""
    Rm, pm = info.link_frames[tree.bodies[0].name][info.root_link]
    Rb = st.base_rotation
    R_root = Rb @ Rm
    q = np.zeros(model.nq)
    q[:3] = st.base_position + Rb @ pm
    q[3:7] = quat_xyzw(matrix_to_quat(R_root))
    T = np.zeros((model.nv, tree.nv))
    T[0:3, 0:3] = R_root.T
    T[0:3, 3:6] = -R_root.T @ skew(Rb @ pm)  # v_root = v_base + w x (R_b p_m)
    T[3:6, 3:6] = R_root.T
    for j, jt in enumerate(tree.joints):
        jm = model.joints[model.getJointId(jt.name)]
        if jm.nq == 2:
            q[jm.idx_q:jm.idx_q + 2] = np.cos(st.q[j]), np.sin(st.q[j])
        else:
            q[jm.idx_q] = st.q[j]
        T[jm.idx_v, 6 + j] = 1.0
    return q, T, R_root, Rb @ pm


def check_against_pinocchio(path, platform=None, seed=0, configurations=3):
    pin = pytest.importorskip("pinocchio")
    g = np.array([0.3, -0.2, -9.81])  # exercises the gravity terms of both
    tree, info = load_urdf_robot(path, [SHARE] if SHARE else [], platform)
    tree = dataclasses.replace(tree, gravity=g)
    model = pinocchio_model(path, platform, g)
    data = model.createData()
    assert model.nv == tree.nv and set(model.names[2:]) == set(tree.joint_names)
    assert abs(tree.total_mass - pin.computeTotalMass(model)) <= RTOL * tree.total_mass
    rng = np.random.default_rng(seed)
    idx_v = [model.joints[model.getJointId(j.name)].idx_v for j in tree.joints]
    for _ in range(configurations):
        st = random_state(tree, rng)
        q, T, R_root, lever = to_pinocchio(model, tree, info, st)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        Mref = K.mass_matrix(tree, st)
        assert np.abs(T.T @ M @ T - Mref).max() <= RTOL * np.abs(Mref).max()
        # RNEA: Pinocchio's free-flyer acceleration is d/dt of its local twist; the harness's is the
        # classical world acceleration of the base frame origin (the base CoM)
        v = T @ st.velocity_vector()
        a = rng.normal(size=model.nv)
        w = st.base_angular_velocity
        alpha = R_root @ a[3:6]
        a_root = R_root @ (a[:3] + np.cross(v[3:6], v[:3]))
        a_base = a_root + np.cross(alpha, -lever) + np.cross(w, np.cross(w, -lever))
        ref = pin.rnea(model, data, q, v, a)
        wrench, tau = ID.inverse_dynamics(tree, st, np.concatenate([a_base, alpha]), a[idx_v])
        scale = np.abs(ref).max()
        assert np.abs(tau - ref[idx_v]).max() <= RTOL * scale
        # base wrench: Pinocchio's in the root link frame about its origin
        assert np.abs(R_root.T @ wrench[:3] - ref[:3]).max() <= RTOL * scale
        assert np.abs(R_root.T @ (wrench[3:] + np.cross(-lever, wrench[:3])) - ref[3:6]).max() <= RTOL * scale
    return tree, info, model


@pytest.mark.parametrize("name", ["small", *REAL])
def test_free_floating_robot_equals_pinocchio(name, tmp_path):
    tree, info, model = check_against_pinocchio(_path(name, tmp_path))
    assert tree.bodies[0].name == info.root_link
    assert np.allclose(tree.bodies[0].com, 0.0, atol=1e-15)  # the base frame origin is the base CoM


@pytest.mark.parametrize("name", ["small", "ur5", "panda", "hextilt"])
@pytest.mark.parametrize("platform", [PLATFORM, PLATFORM_TILTED], ids=["mount", "tilted_mount"])
def test_robot_on_a_platform_equals_pinocchio(name, platform, tmp_path):
    path = _path(name, tmp_path)
    tree, info, _ = check_against_pinocchio(path, platform, seed=1)
    free, _ = load_urdf_robot(path, [SHARE] if SHARE else [])
    assert tree.total_mass == pytest.approx(free.total_mass + platform["mass"], rel=1e-14)
    assert info.platform is not None and info.platform.mass == platform["mass"]
    # the platform's centre in the base body frame, from the mount: x_body = R x_link + p of the root link
    Rm, pm = info.link_frames[tree.bodies[0].name][info.root_link]
    assert np.allclose(Rm, rpy_matrix(platform.get("mount_rpy", [0, 0, 0])), atol=1e-15)
    assert np.allclose(pm - info.platform.com, platform["mount"], atol=1e-14)


@pytest.mark.parametrize("name", ["small", "ur5", "panda"])
def test_link_frames_map_the_tree_to_the_urdf_links(name, tmp_path):
    """World pose of every URDF link, merged ones too, from the tree's body poses and info.link_frames,
    equals Pinocchio's frame placement of that link."""
    pin = pytest.importorskip("pinocchio")
    path = _path(name, tmp_path)
    tree, info = load_urdf_robot(path)
    model = pinocchio_model(path)
    data = model.createData()
    st = random_state(tree, np.random.default_rng(2))
    q, _, _, _ = to_pinocchio(model, tree, info, st)
    pin.framesForwardKinematics(model, data, q)
    R, p = K.body_poses(tree, st.base_rotation, st.base_position, st.q)
    seen = 0
    for i, body in enumerate(tree.bodies):
        assert info.links[body.name][0] == body.name
        for link, (Rl, pl) in info.link_frames[body.name].items():
            assert info.body_of_link(link) == body.name
            placement = data.oMf[model.getFrameId(link, pin.BODY)]
            assert np.abs(R[i] @ Rl - placement.rotation).max() < 1e-12
            assert np.abs(p[i] + R[i] @ pl - placement.translation).max() < 1e-12
            seen += 1
    assert seen == len([f for f in model.frames if f.type == pin.BODY])


def test_small_robot_structure_limits_and_frames(small):
    tree, info = load_urdf_robot(small)
    assert tree.label == info.robot_name == "slider_arm"
    assert tree.body_names == ["base", "carriage", "arm", "rod", "wheel"]
    assert tree.joint_names == ["slide", "elbow", "extend", "wheel_spin"]
    assert [j.kind for j in tree.joints] == ["prismatic", "revolute", "prismatic", "revolute"]
    assert all(j.module is None and j.offset == 0.0 for j in tree.joints)
    assert info.joint_types == {"slide": "prismatic", "elbow": "revolute", "extend": "prismatic", "wheel_spin": "continuous"}
    assert info.fixed_joints == ("tool_mount", "flange_mount")
    assert info.links["arm"] == ("arm", "tool", "flange")
    assert tree.bodies[2].mass == pytest.approx(2.5, rel=1e-15)
    assert info.limits["slide"].lower == -0.1 and info.limits["slide"].upper == 0.4
    assert info.limits["slide"].effort == 100.0 and info.limits["slide"].velocity == 0.5
    assert info.limits["wheel_spin"].lower is None and info.limits["wheel_spin"].velocity == 10.0
    # re-expression: the slide frame is turned 90 deg about z, so its URDF axis (0, 1, 1)/sqrt(2)
    # is (-1, 0, 1)/sqrt(2) in the tree (body frames parallel to the base at q = 0)
    assert np.allclose(tree.joints[0].axis, np.array([-1.0, 0.0, 1.0]) / np.sqrt(2.0), atol=1e-15)
    assert np.allclose(info.link_frames["carriage"]["carriage"][0], rpy_matrix([0, 0, np.pi / 2]), atol=1e-15)
    # anchors: joint frame origins relative to the parent body's origin (the base's is its CoM)
    base_com_in_root = -info.link_frames["base"]["base"][1]
    assert np.allclose(tree.joints[0].origin, np.array([0.2, 0.1, 0.0]) - base_com_in_root, atol=1e-15)
    assert np.allclose(base_com_in_root, [0.01, -0.02, 0.03], atol=1e-15)


def test_limits_equal_pinocchios(tmp_path):
    """The URDF limits Pinocchio reads (UR5 revolute joints, the panda's prismatic fingers)."""
    for name in ("ur5", "panda"):
        path = _path(name, tmp_path)
        tree, info = load_urdf_robot(path)
        model = pinocchio_model(path)
        for j in tree.joints:
            jm = model.joints[model.getJointId(j.name)]
            lim = info.limits[j.name]
            assert lim.lower == model.lowerPositionLimit[jm.idx_q] and lim.upper == model.upperPositionLimit[jm.idx_q]
            assert lim.velocity == model.velocityLimit[jm.idx_v] and lim.effort == model.effortLimit[jm.idx_v]
        if name == "panda":
            assert [j.name for j in tree.joints if j.is_prismatic] == ["panda_finger_joint1", "panda_finger_joint2"]
            assert any("mimic" in w and "panda_finger_joint2" in w for w in info.warnings)


def test_exported_tree_loads_back(tmp_path):
    """tree -> URDF (harness.model.urdf) -> tree: the same bodies and joints, revolute and prismatic."""
    tree = mixed_tree()
    path = tmp_path / "mixed.urdf"
    path.write_text(tree_to_urdf(tree, name="mixed"))
    back, info = load_urdf_robot(path)
    assert back.body_names == tree.body_names and back.joint_names == tree.joint_names
    for a, b in zip(back.bodies, tree.bodies):
        assert a.mass == b.mass
        assert np.abs(a.com - b.com).max() <= 1e-15
        assert np.abs(a.inertia - b.inertia).max() <= 1e-15 * np.abs(b.inertia).max()
    for a, b in zip(back.joints, tree.joints):
        assert (a.kind, a.parent, a.child) == (b.kind, b.parent, b.child)
        assert np.abs(a.axis - b.axis).max() <= 1e-15 and np.abs(a.origin - b.origin).max() <= 1e-15
    assert info.warnings == ()


def test_meshes_are_resolved_or_one_warning(small):
    tree, info = load_urdf_robot(small)
    assert len(info.meshes) == 2 and all(m.path is None for m in info.meshes)
    assert len(info.warnings) == 1
    w = info.warnings[0]
    assert str(small) in w and "2 of 2 mesh files not found" in w and "'meshes/base.stl'" in w and "\n" not in w
    (small.parent / "meshes").mkdir()
    (small.parent / "meshes" / "base.stl").write_text("solid x\nendsolid x\n")
    package = small.parent / "pkgs" / "slider_arm" / "meshes"
    package.mkdir(parents=True)
    (package / "carriage.stl").write_text("solid x\nendsolid x\n")
    for dirs in ([small.parent / "pkgs"], [small.parent / "pkgs" / "slider_arm"]):  # a package's parent, or the package
        _, info = load_urdf_robot(small, package_dirs=dirs)
        assert info.warnings == () and all(Path(m.path).is_file() for m in info.meshes)
    carriage = next(m for m in info.meshes if m.link == "carriage")
    assert carriage.role == "collision" and np.array_equal(carriage.scale, [0.001] * 3) and np.array_equal(carriage.p, [0, 0, 0.1])
    # a malformed <mesh> is skipped with a warning, never an error
    small.write_text(SMALL.replace('scale="0.001 0.001 0.001"', 'scale="0.001 0.001"'))
    tree, info = load_urdf_robot(small, package_dirs=[small.parent / "pkgs"])
    assert [m.link for m in info.meshes] == ["base"] and tree.n_joints == 4
    assert info.warnings == (f"{small}: 1 mesh elements skipped (first: link 'carriage' collision mesh "
                             "'package://slider_arm/meshes/carriage.stl': malformed filename, scale or origin)",)


@needs_robots
def test_real_robot_meshes_resolve_from_the_package_directory():
    path = ROBOTS / REAL["panda"]
    _, info = load_urdf_robot(path)
    mesh_warnings = [w for w in info.warnings if "mesh" in w]
    assert len(mesh_warnings) == 1 and str(path) in mesh_warnings[0]
    _, info = load_urdf_robot(path, package_dirs=[SHARE])
    assert info.meshes and all(m.path and Path(m.path).is_file() for m in info.meshes)
    assert not [w for w in info.warnings if "mesh" in w]


# ------------------------------------------------------------------------------------------------
# bad input: one line naming the file and the element


def _bad(tmp_path, old, new, count=1):
    assert SMALL.count(old) >= count, old
    path = tmp_path / "bad.urdf"
    path.write_text(SMALL.replace(old, new, count))
    return path


def _error(path, **kwargs) -> str:
    with pytest.raises(UrdfError) as exc:
        load_urdf_robot(path, **kwargs)
    text = str(exc.value)
    assert text.startswith(f"{path}: ") and "\n" not in text, text
    return text


def test_missing_file(tmp_path):
    assert _error(tmp_path / "nowhere.urdf").endswith("nowhere.urdf: no such file")


def test_malformed_xml(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text(SMALL[:-30])
    assert "malformed XML" in _error(path)
    path.write_text("<sdf/>")
    assert "<sdf>: the root element must be <robot>" in _error(path)


def test_unknown_link(tmp_path):
    text = _error(_bad(tmp_path, '<child link="arm"/>', '<child link="forearm"/>'))
    assert "joint 'elbow': child link 'forearm' is not a link of the robot" in text


def test_floating_joint_inside_the_tree(tmp_path):
    text = _error(_bad(tmp_path, 'name="elbow" type="revolute"', 'name="elbow" type="floating"'))
    assert "joint 'elbow': type 'floating' inside the tree is not supported" in text
    text = _error(_bad(tmp_path, 'name="elbow" type="revolute"', 'name="elbow" type="planar"'))
    assert "joint 'elbow': type 'planar' inside the tree is not supported" in text
    assert "unknown type 'screw'" in _error(_bad(tmp_path, 'name="elbow" type="revolute"', 'name="elbow" type="screw"'))


def test_closed_loops_and_roots(tmp_path):
    closing = '<joint name="closing" type="fixed"><parent link="rod"/><child link="carriage"/></joint>\n</robot>'
    text = _error(_bad(tmp_path, "</robot>", closing))
    assert "link 'carriage': has two parent joints ('slide' and 'closing'): closed loops are not supported" in text
    ring = ('<link name="a"/><link name="b"/>'
            '<joint name="ab" type="fixed"><parent link="a"/><child link="b"/></joint>'
            '<joint name="ba" type="fixed"><parent link="b"/><child link="a"/></joint>\n</robot>')
    assert "form a closed loop" in _error(_bad(tmp_path, "</robot>", ring))
    assert "2 root links ('base', 'loose')" in _error(_bad(tmp_path, "</robot>", '<link name="loose"/>\n</robot>'))


def test_zero_or_negative_mass(tmp_path):
    carriage_mass = '<mass value="4"/>'
    text = _error(_bad(tmp_path, carriage_mass, '<mass value="-4"/>'))
    assert "link 'carriage' mass: mass -4 kg must be positive" in text
    text = _error(_bad(tmp_path, carriage_mass, '<mass value="0"/>'))
    assert "link 'carriage' mass: mass 0 kg with a non-zero inertia" in text
    # a moving body without any mass (the rod without its <inertial>)
    rod = SMALL[SMALL.index('<link name="rod">'):SMALL.index('<link name="tool">')]
    text = _error(_bad(tmp_path, rod, '<link name="rod"/>\n  '))
    assert "link 'rod': the body moved by joint 'extend' (links 'rod') has no mass" in text
    # a massless link merged into a massive body is fine (the flange), a massless root body is not
    base = SMALL[SMALL.index('<link name="base">'):SMALL.index('<link name="carriage">')]
    assert "link 'base': the root body (links 'base') has no mass" in _error(_bad(tmp_path, base, '<link name="base"/>\n  '))
    tree, _ = load_urdf_robot(_bad(tmp_path, base, '<link name="base"/>\n  '), platform=PLATFORM)
    assert tree.bodies[0].mass == PLATFORM["mass"]


def test_inertia_not_positive_definite(tmp_path):
    text = _error(_bad(tmp_path, 'ixx="0.002" ixy="0"', 'ixx="-0.002" ixy="0"'))
    assert "link 'arm' inertia: inertia is not positive definite" in text
    # a point mass is a valid link, but not a whole moving body
    text = _error(_bad(tmp_path, 'ixx="0.0001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"',
                       'ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"'))
    assert "link 'rod': the body moved by joint 'extend' (links 'rod') has an inertia that is not positive definite" in text


def test_inertia_violating_the_triangle_inequality(tmp_path):
    text = _error(_bad(tmp_path, 'ixx="0.002" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.03"',
                       'ixx="0.002" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.04"'))
    assert "link 'arm' inertia: principal moments (0.002, 0.03, 0.04) kg m^2 violate the triangle inequality" in text


def test_zero_axis(tmp_path):
    text = _error(_bad(tmp_path, '<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'))
    assert "joint 'elbow' axis: the axis is zero" in text


def test_bad_numbers_and_platforms(tmp_path, small):
    text = _error(_bad(tmp_path, '<origin xyz="0 0 0.1" rpy="0.3 -0.4 0.2"/>', '<origin xyz="0 0.1" rpy="0.3 -0.4 0.2"/>'))
    assert "joint 'elbow' origin: xyz='0 0.1' is not 3 finite numbers" in text
    assert "link 'wheel' mass: value='nan' is not a finite number" in _error(_bad(tmp_path, '<mass value="1.5"/>', '<mass value="nan"/>'))
    assert "platform.mass: expected a positive mass (kg), got -1" in _error(small, platform=dict(PLATFORM, mass=-1))
    assert "platform.size: every side must be positive" in _error(small, platform=dict(PLATFORM, size=[1, 0, 1]))
    assert "platform.mount: expected a list of 3 finite numbers" in _error(small, platform=dict(PLATFORM, mount=[1, 2]))
    assert "platform.colour: unknown field" in _error(small, platform=dict(PLATFORM, colour="gold"))


def test_errors_go_through_fail(tmp_path):
    class Stop(Exception):
        pass

    seen = []

    def fail(message):
        seen.append(message)
        raise Stop

    with pytest.raises(Stop):
        load_urdf_robot(_bad(tmp_path, '<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'), fail=fail)
    assert seen == [f"{tmp_path / 'bad.urdf'}: joint 'elbow' axis: the axis is zero"]
    # a fail that returns does not let the load go on
    with pytest.raises(UrdfError, match="the axis is zero"):
        load_urdf_robot(tmp_path / "bad.urdf", fail=seen.append)
