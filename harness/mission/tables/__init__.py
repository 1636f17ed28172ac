"""Readers of a scenario file's tables, one module per table, each declaring the fields it knows.

:data:`TABLE_FIELDS` lists every table's fields under the name docs/scenario-format.md gives the
table; tests/test_scenario_format.py checks the document against it, and the readers use the same
constants for their unknown-field checks.
"""
from harness.mission.tables.claims import CLAIMS_FIELDS, COLUMN_BOUND_FIELDS
from harness.mission.tables.events import EVENT_FIELDS
from harness.mission.tables.initial import DOCK_FIELDS, INITIAL_FIELDS
from harness.mission.tables.meta import SCENARIO_FIELDS
from harness.mission.tables.modules import HALF_FIELDS, MODULE_FIELDS, MODULES_FIELDS
from harness.mission.tables.motions import POLYNOMIAL_FIELDS
from harness.mission.tables.platform import PLATFORM_FIELDS, PORT_FIELDS
from harness.mission.tables.robot import MOUNT_FIELDS, ROBOT_FIELDS
from harness.mission.tables.robot_stages import ROBOT_INITIAL_FIELDS, ROBOT_STAGE_FIELDS
from harness.mission.tables.stages import STAGE_FIELDS

#: the top-level tables of a scenario file
TOP_FIELDS = ("scenario", "module", "modules", "platform", "initial", "stages", "claims")

#: table (as docs/scenario-format.md names it) -> its fixed fields
TABLE_FIELDS = {
    "top level": TOP_FIELDS,
    "[scenario]": SCENARIO_FIELDS,
    "[module]": MODULE_FIELDS,
    "[module.active], [module.passive]": HALF_FIELDS,
    "[modules]": MODULES_FIELDS,
    "[modules.m<k>]": MODULE_FIELDS,
    "[platform]": PLATFORM_FIELDS,
    "[platform.ports.<name>]": PORT_FIELDS,
    "[initial]": INITIAL_FIELDS,
    "initial.docks[i]": DOCK_FIELDS,
    "[[stages]]": STAGE_FIELDS,
    "stages[k].events[i]": EVENT_FIELDS,
    "[stages.polynomial.m<k>]": POLYNOMIAL_FIELDS,
    "[claims]": CLAIMS_FIELDS,
    "[claims.columns.<column>]": COLUMN_BOUND_FIELDS,
}

#: the top-level tables of a robot scenario (a ``[robot]`` table instead of modules)
ROBOT_TOP_FIELDS = ("scenario", "robot", "initial", "stages", "claims")

#: the tables of a robot scenario that differ from a lattice scenario's ([scenario], [claims] and the
#: polynomial tables are shared), under the names docs/scenario-format.md gives them
ROBOT_TABLE_FIELDS = {
    "robot: top level": ROBOT_TOP_FIELDS,
    "robot: [robot]": ROBOT_FIELDS,
    "robot: robot.platform": MOUNT_FIELDS,
    "robot: [initial]": ROBOT_INITIAL_FIELDS,
    "robot: [[stages]]": ROBOT_STAGE_FIELDS,
}
