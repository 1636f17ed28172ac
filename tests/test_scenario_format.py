"""docs/scenario-format.md against the parser: the same tables and fields, the same limits; every
documented field accepted, every other key refused with its dotted name."""
import copy
import math
import re
from pathlib import Path

import pytest
from conftest import PAPER, ROOT

from harness.errors import ScenarioError
from harness.mission import limits
from harness.mission.plan import compile_mission
from harness.mission.scenario import parse_scenario_bytes
from harness.mission.tables import ROBOT_TABLE_FIELDS, TABLE_FIELDS
from harness.mission.tables.motions import POLYNOMIAL_FIELDS
from harness.mission.trajectory import _QUINTIC_KEYS
from harness.mission.variants import dumps_toml, read_toml

DOC = ROOT / "docs" / "scenario-format.md"


def doc_sections() -> dict:
    """Heading (### `...`) -> the fields of its table (first column, in backticks)."""
    out, current = {}, None
    for line in DOC.read_text().splitlines():
        m = re.match(r"^### `(.+)`\s*$", line)
        if m:
            current = m.group(1)
            out[current] = []
            continue
        if line.startswith("## "):
            current = None
        m = re.match(r"^\| `([^`]+)` \|", line)
        if current is not None and m:
            out[current].append(m.group(1))
    return out


def doc_limits() -> dict:
    text = DOC.read_text()
    section = text.split("\n## Limits\n", 1)[1].split("\n## ", 1)[0]
    return {m.group(1): m.group(2).strip() for m in re.finditer(r"^\| `([A-Z_0-9]+)` \| ([^|]+) \|", section, re.MULTILINE)}


def test_the_document_lists_exactly_the_parsers_tables_and_fields():
    sections = doc_sections()
    tables = {**TABLE_FIELDS, **ROBOT_TABLE_FIELDS}
    assert set(sections) == set(tables), set(sections) ^ set(tables)
    for table, fields in tables.items():
        documented = sections[table]
        assert len(documented) == len(set(documented)), (table, documented)
        assert set(documented) == set(fields), (table, set(documented) ^ set(fields))


def test_the_documented_limits_are_the_limits():
    documented = doc_limits()
    constants = {n for n in dir(limits) if n.isupper() and not n.endswith("PATTERN")}
    assert set(documented) == constants, set(documented) ^ constants
    for name, text in documented.items():
        value = getattr(limits, name)
        if isinstance(value, tuple):
            lo, hi = (float(v) for v in text.split(".."))
            assert (lo, hi) == value, name
        else:
            assert float(text) == value, name


def test_polynomial_fields_are_the_quintic_readers_keys():
    assert set(POLYNOMIAL_FIELDS) == {"knots_s"} | {k for pair in _QUINTIC_KEYS.values() for k in pair}


# --- a scenario using every documented field --------------------------------------------------------
def every_field_scenario(tmp_path: Path) -> dict:
    """The paper mission with every optional field of the format set (parsed TOML)."""
    d = read_toml(PAPER)
    d["scenario"]["gravity"] = [0.0, 0.0, 0.0]
    d["scenario"]["engine_dt"] = {"dart": 1e-4}
    d["module"]["active"] = {"mass": 0.8, "com": [0.01, 0.01, 0.01], "inertia": [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]]}
    d["module"]["passive"] = {"mass": 0.7}
    d["modules"]["m10"] = {"edge": 0.15, "sphere_radius": 0.0975, "mass": 2.0, "active": {"mass": 1.0},
                           "passive": {"com": [-0.01, -0.01, -0.01]}}
    d["platform"]["inertia"] = [[192.0, 0, 0], [0, 192.0, 0], [0, 0, 192.0]]
    d["initial"]["angles_deg"] = {"m2": 0}
    d["initial"]["base_velocity"] = [0.0, 0.0, 0.0]
    d["initial"]["base_angular_velocity"] = [0.0, 0.0, 0.0]
    s2 = d["stages"][1]
    del s2["motion"]
    s2["polynomial"] = {
        "m6": {"knots_s": [0, 5, 10], "positions_deg": [-120, -60, 0], "velocities_deg_s": [0, 18, 0],
               "accelerations_deg_s2": [0, 0, 0]},
        "m7": {"knots_s": [0, 5, 10], "positions": [math.radians(120), math.radians(60), 0.0],
               "velocities": [0, -math.radians(18), 0], "accelerations": [0, 0, 0]},
    }
    s3 = d["stages"][2]
    del s3["motion"]["m10"]
    (tmp_path / "m10.csv").write_text("t,m10_deg\n0,0\n5,60\n10,120\n")
    s3["trajectory"] = "m10.csv"
    d["claims"]["columns"] = {"peak_abs_torque_Nm": 0.6, "max_com_drift_m": {"min": 0.0, "max": 1e-9}}
    return d


def present_fields(d: dict) -> dict:
    """Table (as TABLE_FIELDS names it) -> the fields a parsed scenario sets in it."""
    def union(tables):
        return {k for t in tables for k in t}

    stages = d["stages"]
    return {
        "top level": set(d),
        "[scenario]": set(d["scenario"]),
        "[module]": set(d["module"]),
        "[module.active], [module.passive]": union([d["module"]["active"], d["module"]["passive"]]),
        "[modules]": {k for k in d["modules"] if not k.startswith("m")},
        "[modules.m<k>]": union(v for k, v in d["modules"].items() if k.startswith("m")),
        "[platform]": set(d["platform"]),
        "[platform.ports.<name>]": union(d["platform"]["ports"].values()),
        "[initial]": set(d["initial"]),
        "initial.docks[i]": union(d["initial"]["docks"]),
        "[[stages]]": union(stages),
        "stages[k].events[i]": union(e for s in stages for e in s.get("events", [])),
        "[stages.polynomial.m<k>]": union(t for s in stages for t in s.get("polynomial", {}).values()),
        "[claims]": set(d["claims"]),
        "[claims.columns.<column>]": union(v for v in d["claims"]["columns"].values() if isinstance(v, dict)),
    }


def test_a_scenario_with_every_documented_field_compiles(tmp_path):
    d = every_field_scenario(tmp_path)
    present = present_fields(d)
    for table, fields in TABLE_FIELDS.items():
        assert present[table] == set(fields), (table, set(fields) - present[table])
    plan = compile_mission(parse_scenario_bytes(dumps_toml(d).encode(), tmp_path / "every_field.toml"))
    sc = plan.source
    assert sc.modules[10].mass == pytest.approx(2.0) and sc.modules[10].active.mass == pytest.approx(1.0)
    assert sc.modules[3].active.mass == 0.8 and sc.modules[3].passive.mass == 0.7  # [module] halves
    assert sc.stages[1].form(6) == sc.stages[1].form(7) == "polynomial" and sc.stages[2].form(10) == "trajectory"
    assert [s.lattice.steps_end for s in plan.stages] == [s.lattice.steps_end for s in compile_mission(PAPER).stages]
    assert sc.claims.columns[1].min == 0.0 and sc.claims.columns[1].max == 1e-9
    assert plan.engine_dt == {"dart": 1e-4} and plan.step_for("dart") == 1e-4 and plan.step_for("rw") == plan.dt


# where each table sits in the every-field scenario, and its dotted name in messages
LOCATIONS = {
    "top level": ((), ""),
    "[scenario]": (("scenario",), "scenario."),
    "[module]": (("module",), "module."),
    "[module.active], [module.passive]": (("module", "active"), "module.active."),
    "[modules]": (("modules",), "modules."),
    "[modules.m<k>]": (("modules", "m10"), "modules.m10."),
    "[platform]": (("platform",), "platform."),
    "[platform.ports.<name>]": (("platform", "ports", "arm"), "platform.ports.arm."),
    "[initial]": (("initial",), "initial."),
    "initial.docks[i]": (("initial", "docks", 2), r"initial.docks[2]."),
    "[[stages]]": (("stages", 0), "stages[0]."),
    "stages[k].events[i]": (("stages", 2, "events", 1), "stages[2].events[1]."),
    "[stages.polynomial.m<k>]": (("stages", 1, "polynomial", "m7"), "stages[1].polynomial.m7."),
    "[claims]": (("claims",), "claims."),
    "[claims.columns.<column>]": (("claims", "columns", "max_com_drift_m"), "claims.columns.max_com_drift_m."),
}


@pytest.mark.parametrize("table", list(TABLE_FIELDS))
def test_every_table_refuses_a_field_it_does_not_know(tmp_path, table):
    assert set(LOCATIONS) == set(TABLE_FIELDS)
    d = copy.deepcopy(every_field_scenario(tmp_path))
    keys, prefix = LOCATIONS[table]
    node = d
    for k in keys:
        node = node[k]
    field = sorted(TABLE_FIELDS[table])[-1]
    node[field + "x"] = 1  # one letter off a known field
    path = tmp_path / "every_field.toml"
    with pytest.raises(ScenarioError) as info:
        compile_mission(parse_scenario_bytes(dumps_toml(d).encode(), path))
    assert str(info.value) == f"{path}: {prefix}{field}x: unknown field (did you mean {field!r}?)"
