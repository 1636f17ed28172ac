"""The ``[robot]`` table of a robot scenario: a URDF robot instead of lattice modules.

``urdf`` is a file path relative to the scenario file, or ``example-robot-data:<path>`` for a robot of
the example-robot-data package (the optional extra ``robots``), e.g.
``example-robot-data:ur_description/urdf/ur5_robot.urdf``.  ``package_dirs`` (relative to the
scenario file) resolve ``package://`` mesh URIs; meshes are not needed for the dynamics, so an
unresolved mesh is a warning.  Without ``platform`` the URDF root link floats freely; with
``platform = { mass, size, mount, mount_rpy }`` it is fixed to a uniform box (kg, m, the root link's
frame in the box's centre frame; rad) that becomes part of the base body.
"""
from __future__ import annotations

import importlib.metadata
from dataclasses import dataclass, field
from pathlib import Path

from harness.mission.limits import LENGTH_M, MASS_KG
from harness.mission.toml_reader import TomlReader, show
from harness.mission.urdf_robot import UrdfError, UrdfRobotInfo, load_urdf_robot
from harness.model.tree import MultibodyTree

ROBOT_FIELDS = ("urdf", "package_dirs", "platform")
MOUNT_FIELDS = ("mass", "size", "mount", "mount_rpy")
ROBOT_DATA = "example-robot-data:"


def robot_data_dir() -> Path | None:
    """The ``robots`` directory of the installed example-robot-data package (None when absent)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    d = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    return d if d.is_dir() else None


@dataclass(frozen=True, eq=False)
class RobotSpec:
    urdf: Path  # the resolved URDF file
    given: str  # as written in the scenario
    package_dirs: tuple[Path, ...]
    platform: dict | None  # the mount, as load_urdf_robot takes it
    tree: MultibodyTree
    info: UrdfRobotInfo
    warnings: tuple[str, ...] = field(default_factory=tuple)


def _urdf_path(r: TomlReader, base_dir: Path) -> tuple[Path, tuple[Path, ...]]:
    text = r.string("urdf", required=True)
    if not text.strip() or any(not ch.isprintable() for ch in text):
        r.fail("urdf", f"expected a URDF file name, got {show(text)}")
    if text.startswith(ROBOT_DATA):
        root = robot_data_dir()
        if root is None:
            r.fail("urdf", f"{text}: the example-robot-data package is not installed "
                           "(pip install 'msr-harness[robots]')")
        rel = text[len(ROBOT_DATA):]
        path = (root / rel).resolve()
        if root.resolve() not in path.parents:
            r.fail("urdf", f"{text}: not inside the example-robot-data robots directory")
        return path, (root.parent, root.parent.parent)
    return (base_dir / text).resolve(), ()


def _mount(r: TomlReader) -> dict | None:
    if not r.has("platform"):
        return None
    p = r.sub("platform")
    p.check_keys(MOUNT_FIELDS)
    mass = p.number("mass", required=True, bounds=MASS_KG, unit="kg")
    size = p.vector("size", required=True, unit="m")
    for i, s in enumerate(size):
        if not LENGTH_M[0] <= s <= LENGTH_M[1]:
            p.fail(f"size[{i}]", f"must lie in {LENGTH_M[0]:g} .. {LENGTH_M[1]:g} m, got {s:g}")
    mount = p.vector("mount", [0.0, 0.0, 0.0], bound=LENGTH_M[1], unit="m")
    rpy = p.vector("mount_rpy", [0.0, 0.0, 0.0], bound=10.0, unit="rad")
    return {"mass": mass, "size": [float(v) for v in size], "mount": [float(v) for v in mount],
            "mount_rpy": [float(v) for v in rpy]}


def read_robot(top: TomlReader, base_dir: Path) -> RobotSpec:
    r = top.sub("robot", required=True, what="the [robot] table")
    r.check_keys(ROBOT_FIELDS)
    urdf, default_dirs = _urdf_path(r, base_dir)
    dirs = r.get("package_dirs", [])
    if not isinstance(dirs, list) or not all(isinstance(d, str) for d in dirs):
        r.fail("package_dirs", f"expected a list of directory names, got {show(dirs)}")
    package_dirs = tuple((base_dir / d).resolve() for d in dirs) + default_dirs
    mount = _mount(r)
    if not urdf.is_file():
        r.fail("urdf", f"{urdf}: no such file")

    def fail(message: str):
        r.fail("urdf", message)

    try:
        tree, info = load_urdf_robot(urdf, package_dirs, mount, fail=fail)
    except UrdfError as exc:
        r.fail("urdf", str(exc))
    return RobotSpec(urdf, r.table["urdf"], package_dirs, mount, tree, info, tuple(info.warnings))
