"""The page of a parameter sweep (``msr-harness sweep --out DIR`` -> ``DIR/index.html``).

One plot per swept parameter: the max base attitude and the largest end-of-stage base rate against
the parameter (a curve per engine and setting of the other parameters), the paper's limits as
dashed lines and the interpolated boundaries where a claim stops holding; then the boundary table
and the whole grid.  Self-contained (plotly.js embedded once).
"""
from __future__ import annotations

import html
import math

import numpy as np
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from reports.history_html import PALETTE, PLOT_CONFIG
from reports.page_css import BASE_CSS
from reports.plotlyjs import figure_div, plotly_script

CSS = BASE_CSS + """tr.fail td { background: #fde8e8; }
"""


def _esc(x) -> str:
    return html.escape("" if x is None else str(x))


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return "—" if not math.isfinite(v) else f"{float(v):.6g}"
    return _esc(v)


def param_figure(table, limits, param, params, claims: dict):
    """``claims``: metric -> {"claim": text, "limit": upper bound} (sweep.json's ``claims``)."""
    CLAIMS = {m: (c["claim"], c["limit"]) for m, c in claims.items()}
    col = f"param:{param.name}"
    others = [f"param:{q.name}" for q in params if q.name != param.name]
    ok = table[table["status"] == "ok"]
    metrics = [m for m in CLAIMS if m in table.columns]
    fig = make_subplots(rows=1, cols=len(metrics) or 1, subplot_titles=[CLAIMS[m][0] for m in metrics],
                        horizontal_spacing=0.09)
    groups = list(ok.groupby(["engine"] + others, sort=True)) if len(ok) else []
    for gi, (key, g) in enumerate(groups):
        key = key if isinstance(key, tuple) else (key,)
        label = key[0] + "".join(f", {c[6:]}={v:g}" for c, v in zip(others, key[1:]))
        g = g.sort_values(col)
        for ci, m in enumerate(metrics, start=1):
            fig.add_trace(go.Scatter(x=g[col], y=g[m], mode="lines+markers", name=label, legendgroup=label,
                                     showlegend=ci == 1, line=dict(color=PALETTE[gi % len(PALETTE)]),
                                     hovertemplate=f"{_esc(param.name)} = %{{x:.6g}}<br>{m} = %{{y:.6g}}<extra>{_esc(label)}</extra>"),
                          row=1, col=ci)
    for ci, m in enumerate(metrics, start=1):
        limit = CLAIMS[m][1]
        fig.add_hline(y=limit, line=dict(color="#c00000", dash="dash", width=1), row=1, col=ci,
                      annotation_text=f"claim: {limit:g}", annotation_position="top left")
        lim = limits[(limits["parameter"] == param.name) & (limits["metric"] == m) & limits["boundary"].notna()]
        if len(lim):
            fig.add_trace(go.Scatter(x=lim["boundary"], y=[limit] * len(lim), mode="markers", name="claim boundary",
                                     legendgroup="boundary", showlegend=ci == 1,
                                     marker=dict(symbol="x", size=13, color="#c00000"), text=[_esc(t) for t in lim["text"]],
                                     hovertemplate="%{text}<extra></extra>"), row=1, col=ci)
        fig.update_xaxes(title_text=param.name, row=1, col=ci)
    fig.update_yaxes(title_text="deg", row=1, col=1)
    if len(metrics) > 1:
        fig.update_yaxes(title_text="deg/s", row=1, col=2)
    fig.update_layout(title=dict(text=f"Claims versus {param.name}", x=0.01), height=460, template="plotly_white",
                      margin=dict(l=70, r=20, t=80, b=50))
    return fig


def render_sweep(table, limits, params, info) -> str:
    parts = [f"<h1>Sweep of {_esc(info.get('scenario'))}</h1>",
             f"<p>{info.get('points')} grid point(s) &times; engines {_esc(', '.join(info.get('engines', [])))}; "
             f"stages: {_esc(info.get('stages') or 'all, as written')}; Dask: {_esc(info.get('scheduler'))}; "
             f"{_fmt(float(info.get('wall_time_s', math.nan)))} s wall time.</p>"]
    parts.append("<h2>Where the claims hold</h2><ul>")
    parts += [f"<li>{_esc(t)}</li>" for t in limits["text"]]
    parts.append("</ul>")
    for i, p in enumerate(params):
        fig = param_figure(table, limits, p, params, info.get("claims", {}))
        parts.append(str(figure_div(fig, f"sweep-{i}", PLOT_CONFIG, height=460)))
    shown = [c for c in table.columns if c.startswith("param:")] + [c for c in (
        "engine", "status", "message", "max_base_attitude_deg", "max_final_base_rate_deg_s", "holds:max_base_attitude_deg",
        "holds:max_final_base_rate_deg_s", "max_momentum_drift_rel", "peak_abs_torque_Nm", "wall_time_s") if c in table.columns]
    parts.append("<h2>Grid</h2><table><tr>" + "".join(f"<th>{_esc(c.replace('param:', ''))}</th>" for c in shown) + "</tr>")
    for r in table.to_dict("records"):
        fail = r.get("status") != "ok" or not all(r.get(c, True) for c in shown if c.startswith("holds:"))
        parts.append(f'<tr class="{"fail" if fail else ""}">' + "".join(
            f'<td class="num">{_fmt(r.get(c))}</td>' if isinstance(r.get(c), (float, np.floating)) else f"<td>{_fmt(r.get(c))}</td>"
            for c in shown) + "</tr>")
    parts.append("</table>")
    body = "\n".join(parts)
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>sweep</title><style>{CSS}</style>"
            f"{plotly_script()}</head><body>\n{body}\n</body></html>\n")
