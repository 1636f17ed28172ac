"""Variants of a scenario: the parsed TOML rewritten (a parameter changed, stages shortened) and
parsed again, so a variant is validated like any scenario and keeps the original's path (its
relative files and its name in errors).  Used by sweeps, the bench and the tests.

Parameters (names as ``msr-harness sweep --param`` takes them):

* ``modules.mass``: every module's mass (kg); ``modules.m<k>.mass``: one module's mass;
* ``platform.mass``; ``platform.inertia_scale``: the platform inertia (explicit or box) times a factor;
* ``stages.duration`` / ``stages.accel_time``: every stage's duration / acceleration time;
* ``dt``: the engine time step (returned beside the data, not written into it);
* any other numeric field by its dotted TOML path (``module.sphere_radius``, ``stages[0].duration``).
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from harness.errors import ScenarioError
from harness.resources import NOT_FOUND, scenario_path
from harness.mission.scenario import Scenario, parse_scenario_bytes
from harness.mission.toml_reader import load_toml

SPECIAL = ("modules.mass", "platform.mass", "platform.inertia_scale", "stages.duration", "stages.accel_time", "dt")


class VariantError(ScenarioError):
    """A bad parameter: ``SCENARIO: --param NAME: what is wrong``."""


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k, ensure_ascii=False)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(data: dict) -> str:
    """TOML text of a parsed document: top-level tables as [headers], everything below inline."""
    lines = [f"{_key(k)} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_key(k)}]")
            lines += [f"{_key(kk)} = {_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _path_get(data, path: str, scenario_path):
    """Parent container and key of a dotted path with optional [i] indices, e.g. stages[0].duration."""
    node = data
    tokens = re.findall(r"[^.\[\]]+|\[\d+\]", path)
    if not tokens:
        raise VariantError(scenario_path, f"--param {path}", "empty path")
    for i, tok in enumerate(tokens):
        last = i == len(tokens) - 1
        if tok.startswith("["):
            idx = int(tok[1:-1])
            if not isinstance(node, list) or idx >= len(node):
                raise VariantError(scenario_path, f"--param {path}", f"no element {idx}")
            if last:
                return node, idx
            node = node[idx]
        else:
            if not isinstance(node, dict) or tok not in node:
                raise VariantError(scenario_path, f"--param {path}", f"no field {tok!r} in the scenario "
                                 f"(special parameters: {', '.join(SPECIAL)})")
            if last:
                return node, tok
            node = node[tok]
    raise AssertionError


def apply_params(data: dict, params: dict, scenario_path) -> tuple[dict, float | None]:
    """A copy of the parsed scenario with ``params`` (name -> value) applied; returns (data, dt)."""
    import copy

    from harness.model.module import box_properties

    d = copy.deepcopy(data)
    dt = None
    order = sorted(params, key=lambda n: n == "platform.inertia_scale")  # scale the inertia after the mass

    def fail(name, msg):
        raise VariantError(scenario_path, f"--param {name}", msg)

    for name in order:
        v = float(params[name])
        if name == "dt":
            dt = v
            if not v > 0:
                fail(name, f"must be positive, got {v:g}")
        elif name == "modules.mass":
            d.setdefault("module", {})["mass"] = v
            for k, t in d.get("modules", {}).items():
                if isinstance(t, dict):
                    for half in ("active", "passive"):
                        if isinstance(t.get(half), dict) and "mass" in t[half]:
                            fail(name, f"modules.{k}.{half}.mass is set explicitly; sweep it by its path instead")
                    if "mass" in t:
                        t["mass"] = v
            for half in ("active", "passive"):
                if isinstance(d.get("module", {}).get(half), dict) and "mass" in d["module"][half]:
                    fail(name, f"module.{half}.mass is set explicitly; sweep it by its path instead")
        elif re.fullmatch(r"modules\.m\d+\.mass", name):
            k = name.split(".")[1]
            count = d.get("modules", {}).get("count", 0)
            if not 1 <= int(k[1:]) <= count:
                fail(name, f"unknown module {k[1:]} (modules are 1..{count})")
            d["modules"].setdefault(k, {})["mass"] = v
        elif name == "platform.mass":
            d.setdefault("platform", {})["mass"] = v
        elif name == "platform.inertia_scale":
            p = d.get("platform", {})
            if not v > 0:
                fail(name, f"must be positive, got {v:g}")
            if "inertia" in p:
                inertia = np.asarray(p["inertia"], dtype=float)
            else:
                try:
                    inertia = box_properties(float(p.get("mass", 800.0)), np.asarray(p["size"], dtype=float)).inertia
                except (KeyError, TypeError, ValueError):
                    fail(name, "the platform needs a size or an inertia to scale")
            p["inertia"] = (inertia * v).tolist()
        elif name in ("stages.duration", "stages.accel_time"):
            key = name.split(".")[1]
            stages = d.get("stages")
            if not isinstance(stages, list):
                fail(name, "the scenario has no [[stages]]")
            for s in stages:
                s[key] = v
        else:
            parent, key = _path_get(d, name, scenario_path)
            old = parent[key]
            if isinstance(old, bool) or not isinstance(old, (int, float)):
                fail(name, f"{name} is not a number in the scenario (it is {old!r})")
            parent[key] = int(v) if isinstance(old, int) and float(v).is_integer() else v
    return d, dt




def read_toml(path) -> dict:
    """The parsed TOML of a scenario file (the scenario reader's size, nesting and encoding checks);
    a path that does not exist may name a shipped scenario."""
    path = scenario_path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(path, "file", NOT_FOUND if isinstance(exc, FileNotFoundError)
                            else f"cannot read: {exc.strerror}") from None
    return load_toml(raw, path)


def variant(path, params: dict) -> tuple[Scenario, float | None]:
    """The scenario of ``path`` with ``params`` applied, parsed and validated; (scenario, dt)."""
    data, dt = apply_params(read_toml(path), params, path)
    return parse_scenario_bytes(dumps_toml(data).encode(), path), dt


def with_stage_timing(path, duration: float, accel_time: float) -> Scenario:
    """The scenario of ``path`` with every stage lasting ``duration`` s with ``accel_time`` s ramps."""
    return variant(path, {"stages.duration": duration, "stages.accel_time": accel_time})[0]
