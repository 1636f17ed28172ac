"""The numbers of a plan's report: one table over variants, engines and stages (``plan.csv``) and the
facts of the planning (``plan.json``: its settings and results, and the wall and CPU times measured,
the only entries that differ between two runs of the same plan)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from harness.ops.planner.scenario_writer import degrees_table

PLAN_COLUMNS = ["variant", "engine", "stage", "status", "max_base_attitude_deg", "final_base_attitude_deg",
                "final_base_rate_deg_s", "peak_joint_rate_deg_s", "peak_abs_torque_Nm", "peak_joint_power_W",
                "rate_limit_deg_s", "torque_limit_Nm", "power_limit_W", "attitude_limit_deg", "attitude_ok",
                "rate_ok", "torque_ok", "power_ok", "attitude_error_deg", "model_max_attitude_deg",
                "model_final_attitude_deg"]


def plan_table(result, runs: dict) -> pd.DataFrame:
    """Rows of every variant (``runs``: variant -> RunResult), engine and stage (and ``all``)."""
    lim = result.limits
    model = {}
    for o in result.stages:
        model[("planned", str(o.index + 1))] = (o.optimum.max_attitude_deg, o.optimum.measures["final_deg"])
        model[("sequential", str(o.index + 1))] = (o.sequential.max_attitude_deg, o.sequential.measures["final_deg"])
    rows = []
    for variant, res in runs.items():
        for r in res.summary.to_dict("records"):
            stage = str(r["stage"])
            row = {k: r.get(k) for k in PLAN_COLUMNS if k in r}
            row.update(variant=variant, stage=stage, rate_limit_deg_s=math.degrees(lim.rate), torque_limit_Nm=lim.torque,
                       power_limit_W=lim.power, attitude_limit_deg=result.settings.limit_deg)
            row["attitude_ok"] = bool(r["max_base_attitude_deg"] <= result.settings.limit_deg)
            row["rate_ok"] = bool(r["peak_joint_rate_deg_s"] <= math.degrees(lim.rate))
            row["torque_ok"] = bool(r["peak_abs_torque_Nm"] <= lim.torque)
            row["power_ok"] = bool(r["peak_joint_power_W"] <= lim.power)
            mm = model.get((variant, stage), (np.nan, np.nan))
            row["model_max_attitude_deg"], row["model_final_attitude_deg"] = mm
            rows.append(row)
    df = pd.DataFrame(rows)
    for c in PLAN_COLUMNS:
        if c not in df.columns:
            df[c] = np.nan
    return df[PLAN_COLUMNS]


def stage_facts(o) -> dict:
    opt, seq = o.optimum, o.sequential
    m = opt.measures
    return {
        "stage": o.index + 1, "name": o.name,
        "moving_deg": {j: math.degrees(v) for j, v in o.moving.items()},
        "planned_joints": list(opt.path.joints),
        "straight_line_model_max_attitude_deg": float(np.max(opt.start_measures["attitude_deg"])),
        "planned_model_max_attitude_deg": opt.max_attitude_deg,
        "planned_model_final_attitude_deg": float(m["final_deg"]),
        "planned_model_final_rotation_vector_deg": [float(v) for v in m["rotvec_deg"]],
        "planned_constraints_met": opt.feasible,
        "planned_peak_ratio_to_limit": {k: float(np.max(m[k])) for k in ("rate", "accel", "torque", "power")},
        "planned_min_deck_clearance_cells": float(np.min(m["deck_cells"])),
        "planned_closest_approach_cells": float(np.min(m["closest_cells"])),
        "closest_approach_bound_cells": o.clearance_cells,
        "planned_effort_N2m2s": float(m["effort"]),
        "optimiser": {"objective": opt.objective, "iterations": opt.iterations, "model_runs": opt.evaluations,
                      "search_model_runs": opt.search_evaluations, "model_run_share": opt.evaluation_budget,
                      "stop": opt.stop, "message": opt.message,
                      "cpu_s": opt.cpu_s, "wall_s": opt.wall_s},
        "planned_knots_s": [float(t) for t in opt.path.knots],
        "planned_positions_deg": degrees_table(opt.path),
        "sequential_order": list(seq.order), "sequential_model_max_attitude_deg": seq.max_attitude_deg,
        "sequential_sweep_ok": seq.sweep_ok, "sequential_orders_tried": seq.orders_tried,
    }


def plan_info(result, runs: dict, claims: dict, tradeoff: list, tradeoff_cpu_s: float, engines: list) -> dict:
    s = result.settings
    return {
        "scenario": str(result.source), "name": result.plan.name,
        "settings": {"objective": s.objective, "limit_deg": s.limit_deg, "knots": s.knots, "iterations": s.iterations,
                     "evaluations": s.evaluations, "max_wall_s": s.max_wall_s, "moving_only": s.moving_only,
                     "stages": s.stages},
        "limits": result.limits.describe(),
        "planning": {"model_runs": result.evaluations, "cpu_s": result.cpu_s, "wall_s": result.wall_s},
        "stages": [stage_facts(o) for o in result.stages],
        "engines": engines,
        "claims": {v: rows for v, rows in claims.items()},
        "tradeoff": tradeoff, "tradeoff_cpu_s": tradeoff_cpu_s,
        "notes": result.notes,
    }
