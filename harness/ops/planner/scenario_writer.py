"""A scenario with planned joint paths: the source's TOML with each stage's motion replaced by
``[stages.polynomial.m<k>]`` tables (absolute joint angles in degrees, quintic segments).

Everything else (modules, platform, initial docking, events, claims, assumptions) is the source's,
parsed and written again (:func:`harness.mission.variants.dumps_toml` for the top-level tables; the
stages as ``[[stages]]`` blocks with their polynomial sub-tables, one table per planned joint).  The
result is parsed and compiled like any scenario (feasibility: the lattice end cells and the sweep along
the written paths).
"""
from __future__ import annotations

import math

from harness.mission.variants import _value, dumps_toml, read_toml
from harness.ops.planner.paths import KnotPath

STAGE_KEYS_KEPT = ("name", "duration", "events")


def start_angles(stage) -> dict:
    """Joint -> absolute angle (rad) at the stage start: the tree joint's offset plus its coordinate."""
    return {j.name: j.offset + float(q) for j, q in zip(stage.tree.joints, stage.motion.q0)}


def stage_block(source_stage: dict, path: KnotPath | None, angles: dict, comment: str = "") -> str:
    """One ``[[stages]]`` block: the source stage's name, duration and events, and the planned joints'
    polynomial tables (``path`` None: the source stage as written)."""
    lines = ["", "[[stages]]"]
    if comment:
        lines += [f"# {line}" for line in comment.splitlines()]
    keys = STAGE_KEYS_KEPT if path is not None else tuple(source_stage)
    lines += [f"{k} = {_value(source_stage[k])}" for k in keys if k in source_stage]
    if path is not None:
        for joint, table in path.polynomial_tables(angles).items():
            lines.append(f"\n[stages.polynomial.{joint}]")
            lines += [f"{k} = {_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def planned_toml(source_path, plan, paths: dict, name_suffix: str, note: str, stage_notes: dict | None = None,
                 n_stages: int | None = None, durations: dict | None = None, dt: float | None = None,
                 engine_dt: dict | None = None) -> str:
    """TOML text of the source scenario with stage k's motion replaced by ``paths[k]`` (KnotPath, joints
    by name; stages without a path keep their source motion); only the first ``n_stages`` stages;
    ``durations``: stage index -> duration (s) to write instead of the source's; ``dt``: the engine time
    step (s) to write instead of the source's; ``engine_dt``: engine name -> its own step (s), written
    as ``scenario.engine_dt`` over the source's entries."""
    data = read_toml(source_path)
    stages = data.pop("stages")
    n = len(stages) if n_stages is None else n_stages
    meta = data.setdefault("scenario", {})
    meta["name"] = f"{meta.get('name', plan.name)}{name_suffix}"
    if dt is not None:
        meta["dt"] = float(dt)
    if engine_dt:
        meta["engine_dt"] = {**meta.get("engine_dt", {}), **{k: float(v) for k, v in engine_dt.items()}}
    meta.setdefault("assumptions", {})["planned_motion"] = note
    text = [f"# {plan.name} with planned joint paths (msr-harness plan); {note}", dumps_toml(data)]
    for k in range(n):
        st = dict(stages[k])
        if durations and k in durations:
            st["duration"] = float(durations[k])
        path = paths.get(k)
        text.append(stage_block(st, path, start_angles(plan.stages[k]), (stage_notes or {}).get(k, "")))
    return "".join(text)


def shortened_toml(source_path, n_stages: int, duration: float | None = None) -> str:
    """TOML text of the source scenario with only its first ``n_stages`` stages (each lasting
    ``duration`` s with its ramps scaled, when given)."""
    data = read_toml(source_path)
    data["stages"] = data["stages"][:n_stages]
    if duration is not None:
        for st in data["stages"]:
            if "accel_time" in st:
                st["accel_time"] = float(st["accel_time"]) * duration / float(st["duration"])
            st["duration"] = float(duration)
    stages = data.pop("stages")
    return dumps_toml(data) + "".join(stage_block(st, None, {}) for st in stages)


def degrees_table(path: KnotPath) -> dict:
    return {j: [round(math.degrees(p), 3) for p in path.positions[i]] for i, j in enumerate(path.joints)}
