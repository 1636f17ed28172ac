"""The page of ``msr-harness plan`` (``DIR/index.html``): the planned motion against the paper's
simultaneous trapezoids and the sequential schedule, on every engine.

Sections: the settings and limits; the mission's max base attitude per variant and engine; per stage
the max and final attitude (engines and the planner's model); the base attitude over time and the
planned joint angles (reference engine); joint rate, torque and power against their limits; the
claims of each variant; the trade-off of max attitude against stage duration (when planned); what
the sweep constraints check.  Self-contained (plotly.js embedded once).
"""
from __future__ import annotations

import html
import math

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from reports.page_css import BASE_CSS
from reports.plotlyjs import PLOT_CONFIG, figure_div, plotly_script

CSS = BASE_CSS + """td.fail { background: #fde8e8; } td.pass { background: #e8f6e8; }
p.note { color: #555; font-size: 0.9em; }
"""
COLOURS = {"trapezoid": "#d62728", "sequential": "#ff7f0e", "planned": "#2ca02c"}


def _esc(x) -> str:
    return html.escape("" if x is None else str(x))


def _num(v, digits: int = 4) -> str:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return _esc(v)
    return "—" if not math.isfinite(f) else f"{f:.{digits}f}" if abs(f) < 1e4 else f"{f:.4g}"


def _cell(v, ok=None, digits: int = 4) -> str:
    cls = "num" + ("" if ok is None else (" pass" if ok else " fail"))
    return f'<td class="{cls}">{_num(v, digits)}</td>'


def _table(header, rows) -> str:
    return ("<table><tr>" + "".join(f"<th>{_esc(h)}</th>" for h in header) + "</tr>"
            + "".join("<tr>" + "".join(r) + "</tr>" for r in rows) + "</table>")


def attitude_figure(runs: dict, limit: float, engine: str = "reference"):
    fig = go.Figure()
    for variant, res in runs.items():
        ts = res.timeseries
        ts = ts[ts["engine"] == engine] if engine in set(ts["engine"]) else ts[ts["engine"] == ts["engine"].iloc[0]]
        fig.add_trace(go.Scatter(x=ts["t"], y=ts["base_attitude_deg"], mode="lines", name=variant,
                                 line={"color": COLOURS.get(variant)}))
    fig.add_hline(y=limit, line={"color": "#444", "dash": "dash", "width": 1}, annotation_text=f"claim {limit:g} deg")
    fig.update_layout(title=f"Base attitude from t = 0 ({engine})", xaxis_title="t (s)", yaxis_title="deg",
                      yaxis_type="log", template="plotly_white", height=420, margin={"l": 60, "r": 20, "t": 60, "b": 50})
    return fig


def joints_figure(res, engine: str = "reference"):
    ts = res.timeseries
    ts = ts[ts["engine"] == engine] if engine in set(ts["engine"]) else ts[ts["engine"] == ts["engine"].iloc[0]]
    cols = [c for c in ts.columns if c.startswith("q_") and c.endswith("_deg")]
    fig = go.Figure()
    for c in cols:
        if np.ptp(ts[c].to_numpy(dtype=float)) > 1e-9:
            fig.add_trace(go.Scatter(x=ts["t"], y=ts[c], mode="lines", name=c[2:-4]))
    fig.update_layout(title=f"Planned joint angles ({engine})", xaxis_title="t (s)", yaxis_title="absolute angle (deg)",
                      template="plotly_white", height=420, margin={"l": 60, "r": 20, "t": 60, "b": 50})
    return fig


def limits_figure(table, limits: dict):
    whole = table[table["stage"] != "all"]
    fig = make_subplots(rows=1, cols=3, subplot_titles=["peak joint rate (deg/s)", "peak joint torque (N m)",
                                                        "peak joint power (W)"])
    for variant in ("trapezoid", "sequential", "planned"):
        rows = whole[whole["variant"] == variant]
        if rows.empty:
            continue
        worst = rows.groupby("stage")[["peak_joint_rate_deg_s", "peak_abs_torque_Nm", "peak_joint_power_W"]].max()
        for k, col in enumerate(worst.columns, start=1):
            fig.add_trace(go.Bar(x=[f"stage {s}" for s in worst.index], y=worst[col], name=variant,
                                 marker_color=COLOURS[variant], legendgroup=variant, showlegend=k == 1), row=1, col=k)
    for k, lim in enumerate((limits["rate_deg_s"], limits["torque_Nm"], limits["power_W"]), start=1):
        fig.add_hline(y=lim, line={"color": "#444", "dash": "dash", "width": 1}, row=1, col=k,
                      annotation_text=f"limit {lim:.4g}")
    fig.update_layout(barmode="group", template="plotly_white", height=400, margin={"l": 60, "r": 20, "t": 60, "b": 50},
                      title="Worst engine's peak per stage against the motor limits")
    return fig


def tradeoff_figure(tradeoff: list, limit: float):
    d = [r["duration_s"] for r in tradeoff]
    fig = go.Figure()
    fig.add_trace(go.Scatter(x=d, y=[r["planned_max_attitude_deg"] for r in tradeoff], mode="lines+markers",
                             name="planned", line={"color": COLOURS["planned"]}))
    fig.add_trace(go.Scatter(x=d, y=[r["trapezoid_max_attitude_deg"] for r in tradeoff], mode="lines+markers",
                             name="trapezoids", line={"color": COLOURS["trapezoid"]}))
    fig.add_hline(y=limit, line={"color": "#444", "dash": "dash", "width": 1}, annotation_text=f"claim {limit:g} deg")
    fig.update_layout(title="Max base attitude over the mission against the stage duration (R-W engine)",
                      xaxis_title="stage duration (s)", yaxis_title="deg", yaxis_type="log", template="plotly_white",
                      height=400, margin={"l": 60, "r": 20, "t": 60, "b": 50})
    return fig


def render_plan(result, runs: dict, table, info: dict, tradeoff: list) -> str:
    s = info["settings"]
    lim = info["limits"]
    limit = s["limit_deg"]
    parts = [f"<h1>Planned joint paths: {_esc(info['name'])}</h1>",
             (f"<p>Source {_esc(info['scenario'])}; objective <b>{_esc(s['objective'])}</b>, attitude limit {limit:g} deg, "
             f"{s['knots']} interior quintic knots per joint, up to {s['iterations']} SLSQP iterations per stage, "
             f"{'moving joints only' if s['moving_only'] else 'every free joint planned (the others return to their angle)'}. "
             f"Planning took {info['planning']['cpu_s']:.1f} s CPU ({info['planning']['wall_s']:.1f} s wall).</p>"),
             (f"<p>Joint limits ({_esc(lim['source'])}): rate {lim['rate_deg_s']:.4g} deg/s, acceleration "
             f"{lim['accel_deg_s2']:.4g} deg/s&sup2; ({_esc(lim['accel_rule'])}), torque {lim['torque_Nm']:.4g} N m "
             f"({_esc(lim['torque_rule'])}), power {lim['power_W']:.4g} W.</p>")]
    whole = table[table["stage"] == "all"]
    engines = list(dict.fromkeys(whole["engine"]))
    parts.append("<h2>Max base attitude over the mission (deg)</h2>")
    rows = []
    for variant in ("trapezoid", "sequential", "planned"):
        r = whole[whole["variant"] == variant].set_index("engine")
        rows.append([f"<td>{variant}</td>"] + [_cell(r.loc[e, "max_base_attitude_deg"] if e in r.index else np.nan,
                                                     bool(r.loc[e, "max_base_attitude_deg"] <= limit) if e in r.index else None)
                                               for e in engines])
    parts.append(_table(["variant"] + engines, rows))
    parts.append("<h2>Per stage</h2>")
    rows = []
    stages = sorted({x for x in table["stage"] if x != "all"}, key=int)
    for st in stages:
        for variant in ("trapezoid", "sequential", "planned"):
            r = table[(table["variant"] == variant) & (table["stage"] == st)].set_index("engine")
            if r.empty:
                continue
            row = [f"<td>{st}</td>", f"<td>{variant}</td>"]
            for e in ("reference", "rw"):
                row += [_cell(r.loc[e, "max_base_attitude_deg"] if e in r.index else np.nan),
                        _cell(r.loc[e, "final_base_attitude_deg"] if e in r.index else np.nan)]
            row += [_cell(r["model_max_attitude_deg"].iloc[0]), _cell(r["peak_joint_rate_deg_s"].max(), bool(r["rate_ok"].all()), 1),
                    _cell(r["peak_abs_torque_Nm"].max(), bool(r["torque_ok"].all()), 3),
                    _cell(r["peak_joint_power_W"].max(), bool(r["power_ok"].all()), 3)]
            rows.append(row)
    parts.append(_table(["stage", "variant", "max att. reference", "final att. reference", "max att. rw", "final att. rw",
                         "max att. planner model", "peak rate (deg/s)", "peak torque (N m)", "peak power (W)"], rows))
    parts.append("<p class=\"note\">Attitudes in deg from the base's attitude at t = 0 (so a stage's numbers include what "
                 "the earlier stages left); the planner's model measures each stage from its own start. Rate, torque and "
                 "power: the largest over the joints and engines.</p>")
    parts.append(str(figure_div(attitude_figure(runs, limit), "plan-attitude", PLOT_CONFIG, height=420)))
    if "planned" in runs:
        parts.append(str(figure_div(joints_figure(runs["planned"]), "plan-joints", PLOT_CONFIG, height=420)))
    parts.append(str(figure_div(limits_figure(table, lim), "plan-limits", PLOT_CONFIG, height=400)))
    parts.append("<h2>Stages as planned</h2>")
    rows = []
    for st in info["stages"]:
        rows.append([f"<td>{st['stage']}</td>", f"<td>{_esc(', '.join(f'{j} {v:+.0f}' for j, v in st['moving_deg'].items()))}</td>",
                     _cell(st["straight_line_model_max_attitude_deg"]), _cell(st["sequential_model_max_attitude_deg"]),
                     f"<td>{_esc(' '.join(st['sequential_order']))}</td>", _cell(st["planned_model_max_attitude_deg"]),
                     _cell(st["planned_model_final_attitude_deg"]), _cell(st["planned_closest_approach_cells"], None, 3),
                     _cell(st["closest_approach_bound_cells"], None, 3), f"<td>{'yes' if st['planned_constraints_met'] else 'no'}</td>",
                     (f"<td>{st['optimiser']['iterations']} it, {st['optimiser']['model_runs']} runs, "
                     f"{st['optimiser']['cpu_s']:.1f} s CPU</td>")])
    parts.append(_table(["stage", "moves (deg)", "straight line", "sequential", "order", "planned", "planned final",
                         "closest approach (edges)", "bound (edges)", "constraints met", "optimiser"], rows))
    parts.append("<h2>Claims</h2>")
    for variant, claim_rows in info["claims"].items():
        bad = [c for c in claim_rows if not c["passed"]]
        parts.append(f"<h3>{variant}: {len(claim_rows) - len(bad)} of {len(claim_rows)} hold</h3>")
        parts.append(_table(["claim", "bound", "engine", "stage", "value"], [
            [f"<td>{_esc(c['claim'])}</td>", f"<td>{_esc(c['bound'])}</td>", f"<td>{_esc(c['engine'])}</td>",
             f"<td>{_esc(c['stage'])}</td>", _cell(c["value"], bool(c["passed"]), 6)] for c in bad] or
            [["<td colspan=5>every claim holds on every engine</td>"]]))
    if tradeoff:
        parts.append("<h2>Max attitude against stage duration</h2>")
        keys = [k for k in tradeoff[0] if k.startswith("stage")]
        parts.append(_table(["duration (s)", "planned (deg)", "trapezoids (deg)"] + keys + ["constraints met", "meets limit",
                                                                                           "paths time-scaled: shortest "
                                                                                           "duration (s)",
                                                                                           "planning CPU (s)"],
                            [[_cell(r["duration_s"], None, 2), _cell(r["planned_max_attitude_deg"]),
                              _cell(r["trapezoid_max_attitude_deg"])] + [_cell(r.get(k)) for k in keys]
                             + [f"<td>{'yes' if r['constraints_met'] else 'no'}</td>",
                                f"<td>{'yes' if r['meets_limit'] else 'no'}</td>",
                                _cell(r.get("path_min_duration_s"), None, 2), _cell(r["planning_cpu_s"], None, 1)]
                             for r in tradeoff]))
        parts.append("<p class=\"note\">Time-scaled: with zero momentum the base attitude depends only on the joint "
                     "path, so each row's paths run uniformly faster or slower keep their attitude; the shortest "
                     "duration is the one at which the binding motor limit (rate, acceleration, torque, power) is "
                     "reached.</p>")
        ok = [r["duration_s"] for r in tradeoff if r["meets_limit"] and r["constraints_met"]]
        parts.append(f"<p>Shortest stage duration tried that meets {limit:g} deg: "
                     f"{(f'{min(ok):g} s' if ok else 'none of those tried')}.</p>")
        parts.append(str(figure_div(tradeoff_figure(tradeoff, limit), "plan-tradeoff", PLOT_CONFIG, height=400)))
    parts.append("<h2>What the sweep constraints check</h2><p class=\"note\">Along each planned path (sampled at many "
                 "instants) no moving module centre comes closer than half an edge to the platform box (the lattice "
                 "check's rule, which the compiled planned scenario passes again on its own samples), and no two module "
                 "centres come closer than the paper's own motion brings them in that stage (or one edge, whichever is "
                 "smaller). Module centres only: the shapes of the modules (cube and sphere) are not checked against "
                 "each other, so two modules passing at about one edge may touch.</p>")
    body = "\n".join(parts)
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>plan {_esc(info['name'])}</title>"
            f"<style>{CSS}</style>{plotly_script()}</head><body>\n{body}\n</body></html>\n")
