"""``bench.html``: the benchmark as one self-contained page (plotly.js embedded, no CDN, no network).

Sections: machine and load; per-engine table (mission cost, harness share, cost per step at the
smallest and largest N, scaling exponents, observed and nominal orders, ratios to Pinocchio); mission
cost; cost per step against module count (chains and trees, log-log, N and N^2 guides); robots (cost
per step and ratio to Pinocchio per robot case); native cost (the engine's own step calls) and the
adapter's ratio to it; work-precision (final base attitude error and peak-torque error against wall
time, every engine on one figure); error against time step; flagged runs.  Input: the DataFrames written to ``bench.csv`` and
``bench_summary.csv`` and the ``bench.json`` info dict (see :mod:`harness.ops.bench`).
"""
from __future__ import annotations

import html
import math

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from reports.plotlyjs import figure_div, plotly_script

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f",
           "#bcbd22", "#393b79", "#637939"]
SYMBOLS = ["circle", "square", "diamond", "triangle-up", "x", "cross", "star", "triangle-down", "pentagon", "hexagon",
           "circle-open", "square-open"]
CONFIG = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"format": "svg"}}
OK = ("ok", "disagrees")
GENERATED_KINDS = ("chain", "tree")  # the scaling kinds that are families in N (robots are not)


def _styles(labels) -> dict:
    return {lab: dict(color=PALETTE[i % len(PALETTE)], symbol=SYMBOLS[i % len(SYMBOLS)]) for i, lab in enumerate(labels)}


def _div(fig: go.Figure, div_id: str) -> str:
    return str(figure_div(fig, div_id, CONFIG))


def _finite(v) -> bool:
    try:
        return v is not None and math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def _fmt(v, spec=".3g", unit="") -> str:
    return f"{float(v):{spec}}{unit}" if _finite(v) else "–"


def _q(summary: pd.DataFrame, label: str, quantity: str, **kw):
    s = summary[(summary["label"] == label) & (summary["quantity"] == quantity)]
    for k, v in kw.items():
        s = s[s[k] == v]
    return float(s["value"].iloc[0]) if len(s) else float("nan")


# ----------------------------------------------------------------------------------------------
# figures


def fig_mission(df: pd.DataFrame, styles: dict) -> go.Figure | None:
    mi = df[df["measure"].isin(["mission", "mission_stepping"]) & df["status"].isin(OK)]
    if mi.empty:
        return None
    labels = list(dict.fromkeys(mi["label"]))
    fig = go.Figure()
    for measure, name, colour in (("mission", "run_engine (whole harness)", "#1f77b4"),
                                  ("mission_stepping", "pure engine.step loop", "#ff7f0e")):
        part = mi[mi["measure"] == measure].set_index("label").reindex(labels)
        hover = [f"{lab}<br>{_fmt(r.wall_s, '.2f', ' s')} for {_fmt(r.sim_s, 'g', ' s')} simulated"
                 f"<br>{_fmt(r.us_per_step, '.0f', ' us/step')} ({_fmt(r.steps, '.0f')} steps)"
                 f"<br>x pinocchio: {_fmt(r.ratio_to_pinocchio, '.2f')}"
                 + (f"<br>harness share {_fmt(100 * r.harness_share, '.0f', '%')}" if measure == "mission" else "")
                 for lab, r in part.iterrows()]
        fig.add_trace(go.Bar(x=labels, y=part["wall_per_sim_s"], name=name, marker_color=colour, hovertext=hover,
                             hoverinfo="text"))
    case = mi["case"].iloc[0]
    fig.update_layout(barmode="group", title=f"Mission cost: wall time per simulated second ({case})",
                      yaxis=dict(title="wall s per simulated s", type="log"), height=430,
                      legend=dict(orientation="h", y=-0.2))
    return fig


def fig_scaling(df: pd.DataFrame, summary: pd.DataFrame, styles: dict) -> go.Figure | None:
    sc = df[(df["measure"] == "scaling") & df["status"].isin(OK) & df["kind"].isin(GENERATED_KINDS)]
    if sc.empty:
        return None
    kinds = [k for k in GENERATED_KINDS if (sc["kind"] == k).any()]
    fig = make_subplots(rows=1, cols=len(kinds), subplot_titles=[f"{k}s" for k in kinds], shared_yaxes=True)
    for c, kind in enumerate(kinds, start=1):
        part = sc[sc["kind"] == kind]
        for label in dict.fromkeys(part["label"]):
            g = part[part["label"] == label].groupby("n_modules")["us_per_step"]
            med, lo, hi = g.median(), g.min(), g.max()
            p = _q(summary, label, "scaling_exponent", kind=kind)
            st = styles[label]
            fig.add_trace(go.Scatter(
                x=lo.index, y=lo.values, mode="lines+markers", name=f"{label} (N^{_fmt(p, '.2f')})",
                legendgroup=label, showlegend=True, line=dict(color=st["color"]), marker=dict(symbol=st["symbol"], size=8),
                error_y=dict(type="data", symmetric=False, array=(hi - lo).values, arrayminus=np.zeros(len(lo)),
                             thickness=1),
                customdata=np.stack([med.values, hi.values], axis=1),
                hovertemplate=(f"{label}<br>N = %{{x}}<br>min %{{y:.0f}} us/step<br>median %{{customdata[0]:.0f}}, "
                               f"max %{{customdata[1]:.0f}}<extra>{kind}</extra>")), row=1, col=c)
        # guides: N and N^2 through Pinocchio's (or the first engine's) smallest-N point
        base = part[part["label"] == "pinocchio"]
        base = base if len(base) else part
        g = base.groupby("n_modules")["us_per_step"].min()
        if len(g):
            n0, y0 = float(g.index[0]), float(g.iloc[0])
            ns = np.array(sorted(part["n_modules"].unique()), dtype=float)
            for power, dash in ((1, "dot"), (2, "dash")):
                fig.add_trace(go.Scatter(x=ns, y=y0 * (ns / n0) ** power, mode="lines", name=f"~N^{power}",
                                         legendgroup=f"guide{power}", showlegend=(c == 1),
                                         line=dict(color="#999", dash=dash, width=1), hoverinfo="skip"), row=1, col=c)
        fig.update_xaxes(type="log", title_text="modules N", row=1, col=c)
    fig.update_yaxes(type="log", title_text="us per step (minimum over repeats; bar up to the maximum)", row=1, col=1)
    fig.update_yaxes(type="log", row=1, col=len(kinds))
    dt = sc["dt"].iloc[0]
    fig.update_layout(title=f"Cost per step against module count (dt {dt * 1e3:g} ms; exponent: log-log fit)",
                      height=520)
    return fig


def fig_work_precision(df: pd.DataFrame, styles: dict) -> go.Figure | None:
    acc = df[(df["measure"] == "accuracy") & df["status"].isin(OK)]
    if acc.empty:
        return None
    fig = make_subplots(rows=1, cols=2, subplot_titles=["final base attitude error (deg)",
                                                        "peak joint torque error (relative to the reference peak)"])
    for label in dict.fromkeys(acc["label"]):
        g = acc[acc["label"] == label].copy()
        adaptive = not np.isfinite(g["dt"]).any()
        g = g.sort_values("accuracy_option" if adaptive else "dt", ascending=False)
        text = [f"acc {a:g}" if adaptive else f"{d * 1e3:g} ms" for a, d in zip(g["accuracy_option"], g["dt"])]
        st = styles[label]
        for col, ycol in ((1, "attitude_error_deg"), (2, "peak_torque_error_rel")):
            y = g[ycol].where(g[ycol] > 0)
            fig.add_trace(go.Scatter(
                x=g["wall_s"], y=y, mode="lines+markers", name=label, legendgroup=label, showlegend=(col == 1),
                line=dict(color=st["color"]), marker=dict(symbol=st["symbol"], size=8), text=text,
                hovertemplate=f"{label} %{{text}}<br>wall %{{x:.3g}} s<br>error %{{y:.3g}}<extra></extra>"), row=1, col=col)
    for col in (1, 2):
        fig.update_xaxes(type="log", title_text="wall time of the stepping (s)", row=1, col=col)
        fig.update_yaxes(type="log", exponentformat="power", row=1, col=col)
    case = acc["case"].iloc[0]
    fig.update_layout(title=f"Accuracy per cost (work-precision), {case}: time steps swept; error-controlled engines swept "
                            f"over their accuracy", height=540)
    return fig


def fig_convergence(df: pd.DataFrame, summary: pd.DataFrame, styles: dict) -> go.Figure | None:
    acc = df[(df["measure"] == "accuracy") & df["status"].isin(OK) & np.isfinite(df["dt"])]
    if acc.empty:
        return None
    fig = go.Figure()
    for label in dict.fromkeys(acc["label"]):
        g = acc[acc["label"] == label].sort_values("dt")
        p = _q(summary, label, "observed_order_attitude")
        nom = _q(summary, label, "nominal_order")
        st = styles[label]
        fig.add_trace(go.Scatter(x=g["dt"] * 1e3, y=g["attitude_error_deg"].where(g["attitude_error_deg"] > 0),
                                 mode="lines+markers", name=f"{label}: order {_fmt(p, '.2f')} (nominal {_fmt(nom, '.0f')})",
                                 line=dict(color=st["color"]), marker=dict(symbol=st["symbol"], size=8),
                                 hovertemplate=f"{label}<br>dt %{{x:g}} ms<br>%{{y:.3g}} deg<extra></extra>"))
    fig.update_layout(title="Final base attitude error against time step (observed order: log-log slope above the "
                            "reference's noise floor)", height=480,
                      xaxis=dict(type="log", title="time step (ms)"),
                      yaxis=dict(type="log", title="attitude error (deg)", exponentformat="power"))
    return fig


# ----------------------------------------------------------------------------------------------
# tables


def _table(headers, rows, cls="") -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def engine_table(df: pd.DataFrame, summary: pd.DataFrame) -> str:
    labels = list(dict.fromkeys(df["label"]))
    sc = df[(df["measure"] == "scaling") & df["kind"].isin(GENERATED_KINDS)]
    ns = sorted(int(n) for n in sc["n_modules"].unique()) if len(sc) else []
    headers = ["engine", "mission wall (s)", "x pin", "harness share"]
    for n in (ns[:1] + ns[-1:] if len(ns) > 1 else ns):
        headers += [f"chain N={n} us/step", "x pin", f"tree N={n} us/step", "x pin"]
    headers += ["exponent chain (fit / last pair)", "exponent tree (fit / last pair)", "observed order", "nominal order",
                "status"]
    rows = []
    mi = df[df["measure"] == "mission"]
    for label in labels:
        m = mi[mi["label"] == label]
        row = [html.escape(label)]
        row += [_fmt(m["wall_s"].iloc[0] if len(m) else np.nan, ".2f"),
                _fmt(m["ratio_to_pinocchio"].iloc[0] if len(m) else np.nan, ".2f"),
                _fmt(100 * m["harness_share"].iloc[0] if len(m) else np.nan, ".0f", "%")]
        for n in (ns[:1] + ns[-1:] if len(ns) > 1 else ns):
            for kind in ("chain", "tree"):
                row += [_fmt(_q(summary, label, "us_per_step_min", kind=kind, n_modules=n), ".0f"),
                        _fmt(_q(summary, label, "ratio_to_pinocchio_median", kind=kind, n_modules=n), ".2f")]
        for kind in ("chain", "tree"):
            cells = []
            for quantity in ("scaling_exponent", "scaling_exponent_last_pair"):
                p = _q(summary, label, quantity, kind=kind)
                cells.append(f'<span class="warn">{_fmt(p, ".2f")}</span>' if _finite(p) and p > 2 else _fmt(p, ".2f"))
            row.append(" / ".join(cells))
        row += [_fmt(_q(summary, label, "observed_order_attitude"), ".2f"), _fmt(_q(summary, label, "nominal_order"), ".0f")]
        st = df[df["label"] == label]["status"]
        bad = st[st != "ok"]
        row.append("ok" if bad.empty else f'<span class="warn">{html.escape(", ".join(sorted(set(bad))))}</span>')
        rows.append(row)
    return _table(headers, rows, "num")


def flagged_table(df: pd.DataFrame) -> str:
    """Runs that failed, disagreed or are unsupported: one row per engine, measure, status and message
    (the cases listed together)."""
    bad = df[df["status"] != "ok"].fillna({"message": ""})
    if bad.empty:
        return "<p>No run failed or disagreed with the reference.</p>"
    rows = []
    for (label, measure, status, message), g in bad.groupby(["label", "measure", "status", "message"], sort=False):
        dts = ", ".join(_fmt(d * 1e3, "g") for d in dict.fromkeys(g["dt"]) if _finite(d))
        rows.append([html.escape(str(label)), measure, html.escape(", ".join(dict.fromkeys(g["case"]))), dts,
                     ", ".join(str(r) for r in dict.fromkeys(g["repeat"])), html.escape(str(status)),
                     html.escape(str(message))])
    return _table(["engine", "measure", "cases", "dt (ms)", "repeats", "status", "message"], rows)


def robots_table(df: pd.DataFrame, summary: pd.DataFrame) -> str:
    """Per engine and robot case: minimum cost per step, median ratio to Pinocchio, status."""
    sc = df[(df["measure"] == "scaling") & (df["kind"] == "robots")]
    if sc.empty:
        return ""
    cases = list(dict.fromkeys(sc["case"]))
    headers = ["engine"]
    for c in cases:
        n = int(sc[sc["case"] == c]["n_bodies"].iloc[0])
        headers += [f"{c} ({n} bodies) us/step", "x pin"]
    rows = []
    for label in dict.fromkeys(sc["label"]):
        row = [html.escape(label)]
        for c in cases:
            st = sc[(sc["label"] == label) & (sc["case"] == c)]["status"]
            if len(st) and not st.isin(OK).any():
                row += [f'<span class="warn">{html.escape(st.iloc[0])}</span>', "–"]
                continue
            row += [_fmt(_q(summary, label, "us_per_step_min", case=c), ".0f"),
                    _fmt(_q(summary, label, "ratio_to_pinocchio_median", case=c), ".2f")]
        rows.append(row)
    return _table(headers, rows, "num")


def native_table(df: pd.DataFrame) -> str:
    """Per engine and scaling case: native cost per step and the adapter's ratio to it."""
    nat = df[df["measure"] == "native"]
    if nat.empty:
        return ""
    cases = list(dict.fromkeys(nat["case"]))
    headers = ["engine"]
    for c in cases:
        headers += [f"{c} native us/step", "adapter / native"]
    rows = []
    for label in dict.fromkeys(nat["label"]):
        row = [html.escape(label)]
        for c in cases:
            r = nat[(nat["label"] == label) & (nat["case"] == c)]
            if not len(r):
                row += ["–", "–"]
            elif r["status"].iloc[0] != "ok":
                row += [f'<span class="warn">{html.escape(r["status"].iloc[0])}</span>', "–"]
            else:
                row += [_fmt(r["native_us_per_step"].iloc[0], ".3g"), _fmt(r["adapter_to_native"].iloc[0], ".2f")]
        rows.append(row)
    return _table(headers, rows, "num")


def order_table(summary: pd.DataFrame) -> str:
    s = summary[summary["quantity"].isin(["observed_order_attitude", "observed_order_torque", "nominal_order"])]
    if s.empty:
        return ""
    rows = []
    for label in dict.fromkeys(s["label"]):
        g = s[s["label"] == label].set_index("quantity")
        get = lambda q: (g.loc[q, "value"], g.loc[q, "detail"]) if q in g.index else (np.nan, "")  # noqa: E731
        pa, da = get("observed_order_attitude")
        pt, dtq = get("observed_order_torque")
        nom, _ = get("nominal_order")
        rows.append([html.escape(label), _fmt(pa, ".2f"), html.escape(str(da)), _fmt(pt, ".2f"), html.escape(str(dtq)),
                     _fmt(nom, ".0f")])
    return _table(["engine", "order (attitude)", "points used", "order (torque)", "points used", "nominal"], rows)


STYLE = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 1.5em auto; max-width: 1250px;
       color: #222; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.88em; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } table.num td { text-align: right; } table.num td:first-child { text-align: left; }
.warn { color: #b00; font-weight: 600; } .note { color: #555; font-size: 0.9em; }
code { background: #f5f5f5; padding: 0 3px; }
"""


def render_bench_html(df: pd.DataFrame, summary: pd.DataFrame, info: dict) -> str:
    labels = list(dict.fromkeys(df["label"])) if len(df) else []
    styles = _styles(labels)
    la0 = info.get("load_average_start", [np.nan])[0]
    la1 = info.get("load_average_end", [np.nan])[0]
    settings = info.get("settings", {})
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>msr-harness bench</title>",
        f"<style>{STYLE}</style>",
        str(plotly_script()),
        "</head><body>",
        "<h1>msr-harness bench" + (" (quick)" if settings.get("quick") else "") + "</h1>",
        f"<p class='note'>{info.get('cpu_count', '?')} cores; load average {_fmt(la0, '.2f')} at the start, "
        f"{_fmt(la1, '.2f')} at the end; bench wall {_fmt(info.get('bench_wall_s'), '.1f', ' s')}; git "
        f"{html.escape(str(info.get('git_revision', '?')))}. Absolute times depend on the machine and its load: "
        "compare the ratios to Pinocchio (<i>x pin</i>), measured in the same process run, engines interleaved.</p>",
        "<h2>Engines</h2>",
        engine_table(df, summary) if len(df) else "<p>No measurements.</p>",
        "<p class='note'>Harness share: the part of <code>run_engine</code>'s wall time spent in neither the engine's "
        "<code>load</code>, <code>step</code> nor its sampling calls (state, body states, torques): sampling logic, "
        "metrics, docking transfer. The mission's plan is compiled once before the engines run, in no engine's time. "
        "Cost per step: minimum over the repeats; <i>x pin</i>: median over the repeats of the ratio to Pinocchio "
        "measured in the same repeat. Exponent: log-log slope of the cost per step against N over all N, and between "
        "the two largest N (the asymptotic growth); above 2 in red.</p>",
    ]
    for title, fig in (("Mission", fig_mission(df, styles)),
                       ("Scaling with module count", fig_scaling(df, summary, styles))):
        if fig is not None:
            parts += [f"<h2>{title}</h2>", _div(fig, "bench-" + title.lower().replace(" ", "-"))]
    robots = robots_table(df, summary) if len(df) else ""
    if robots:
        parts += ["<h2>Robots</h2>", "<p class='note'>URDF robots on a platform, every joint moving 30 deg (a prismatic "
                  "joint 2 cm): cost per step (minimum over repeats) and median ratio to Pinocchio.</p>", robots]
    native = native_table(df) if len(df) else ""
    if native:
        parts += ["<h2>Native cost</h2>", "<p class='note'>The engine's own calls of one step "
                  "(<code>native_step</code>) with no harness around them, minimum over repeats; adapter / native: "
                  "the adapter's cost per step inside <code>run_engine</code> over it.</p>", native]
    for title, fig in (("Accuracy per cost", fig_work_precision(df, styles)),
                       ("Convergence", fig_convergence(df, summary, styles))):
        if fig is not None:
            parts += [f"<h2>{title}</h2>", _div(fig, "bench-" + title.lower().replace(" ", "-"))]
            if title == "Convergence":
                parts.append(order_table(summary))
    bounds = info.get("agreement_bounds", {})
    parts += [
        "<h2>Flagged runs</h2>",
        f"<p class='note'>A run disagrees when its base attitude differs from the reference by more than "
        f"{_fmt(bounds.get('attitude_rel'), 'g')} of the reference's attitude excursion (at least "
        f"{_fmt(bounds.get('attitude_abs_deg'), 'g')} deg) or its torques by more than {_fmt(bounds.get('torque_rel'), 'g')} "
        "of the peak torque.</p>",
        flagged_table(df) if len(df) else "",
        "<h2>Settings and versions</h2>",
        _table(["setting", "value"], [[html.escape(str(k)), html.escape(str(v))] for k, v in settings.items()]),
        _table(["package", "version"], [[html.escape(k), html.escape(str(v))] for k, v in info.get("packages", {}).items()]),
        "</body></html>",
    ]
    return "\n".join(parts)
