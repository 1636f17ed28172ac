"""The trend page of the history database (``msr-harness history``, ``<output_root>/history.html``).

:func:`render_history` takes the three frames read by :class:`harness.ops.history.History` (runs,
engine runs, summary values) and the steps of :func:`harness.ops.history.find_steps`, and returns one
self-contained HTML page (plotly.js embedded once): the detected regressions with what changed
between the two runs around each, the engines' statuses run by run, and every summary metric per
engine over time (engines overlaid, a menu to choose the stage), with each step marked on its curve.
"""
from __future__ import annotations

import html
import math

import numpy as np
import pandas as pd

from harness.results.summary import SUMMARY_COLUMNS
from reports import plotlyjs
from reports.plotlyjs import figure_div as plotly_figure_div
from reports.plotlyjs import plotly_script

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"]
PLOT_CONFIG = plotlyjs.PLOT_CONFIG
KIND_STYLE = {
    "tolerance": dict(symbol="x", color="#c00000", size=13, label="beyond tolerance"),
    "noise": dict(symbol="triangle-up", color="#e08000", size=12, label="beyond the usual noise"),
}
STATUS_STYLE = {"ok": ("circle", "#2ca02c"), "failed": ("square", "#d62728"), "diverged": ("diamond", "#9467bd"),
                "crashed": ("x", "#000000"), "timeout": ("hourglass", "#ff7f0e")}
#: metrics drawn (every metric is still checked for steps); peak torques per joint are in the tables
PLOTTED = [c for c in SUMMARY_COLUMNS if c not in ("engine", "stage", "status", "message", "dt", "steps")]

CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1300px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 3px 6px; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.tolerance td, tr.status td, tr.nondeterminism td { background: #fde8e8; }
tr.noise td { background: #fff4e0; } tr.checksum td { background: #eef3fb; }
.muted { color: #777; } code { font-size: 0.95em; }
"""


def _esc(x) -> str:
    return html.escape("" if x is None else str(x))


def _fmt(v, digits=6) -> str:
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "—" if math.isnan(v) else str(v)
        return f"{float(v):.{digits}g}"
    return _esc(v)


def _styles(engines) -> dict:
    return {e: PALETTE[i % len(PALETTE)] for i, e in enumerate(engines)}


def _clean(v):
    """JSON-safe values: NaN/inf -> null (a gap), numpy -> Python."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray, pd.Series, pd.Index)):
        return [_clean(x) for x in list(v)]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def figure_div(fig: dict, div_id: str) -> str:
    """A figure given as a plain dict {data, layout} as a div and its Plotly.newPlot call
    (:func:`reports.plotlyjs.figure_div`).  Plain dicts instead of graph_objects: the page has dozens of
    figures and graph_objects' validation would dominate the nightly's reporting time."""
    height = fig.get("layout", {}).get("height", 420)
    return str(plotly_figure_div(_clean(fig), div_id, PLOT_CONFIG, height=height))


LAYOUT = dict(plot_bgcolor="white", paper_bgcolor="white", hovermode="closest",
              xaxis=dict(gridcolor="#e5e5e5", zeroline=False, title=dict(text="run start (UTC)"), type="date"),
              yaxis=dict(gridcolor="#e5e5e5", zerolinecolor="#bbb"))


def metric_figure(values: pd.DataFrame, runs: pd.DataFrame, scenario: str, metric: str, steps, colours: dict):
    """One metric of one scenario over time: a trace per engine and stage (stage 'all' shown; a
    menu picks another stage), steps marked on their curve.  None when there is nothing finite."""
    v = values[(values["scenario"] == scenario) & (values["metric"] == metric)]
    if v.empty or not np.isfinite(v["value"].to_numpy(dtype=float)).any():
        return None
    rev = dict(zip(runs["run_id"], runs["git_revision"]))
    stages = sorted(v["stage"].unique(), key=lambda s: (s == "all", s))
    stages = ["all"] + [s for s in stages if s != "all"] if "all" in stages else stages
    data, owner = [], []  # owner: stage of each trace
    for stage in stages:
        for engine in sorted(v["engine"].unique(), key=lambda e: (e != "reference", e)):
            g = v[(v["stage"] == stage) & (v["engine"] == engine)].sort_values("started_at")
            if g.empty:
                continue
            text = [f"run {r}<br>revision {str(rev.get(r, '?'))[:12]}<br>status {s}" for r, s in zip(g["run_id"], g["status"])]
            y = np.where(g["status"] == "ok", g["value"].to_numpy(dtype=float), np.nan)
            data.append(dict(type="scatter", x=list(g["started_at"]), y=y, mode="lines+markers", name=engine,
                             legendgroup=engine, line=dict(color=colours.get(engine)), text=text,
                             hovertemplate="%{x}<br>%{y:.9g}<br>%{text}<extra>" + _esc(engine) + "</extra>",
                             visible=stage == stages[0]))
            owner.append(stage)
        for kind, st in KIND_STYLE.items():
            mine = [s for s in steps if s.scenario == scenario and s.metric == metric and s.stage == stage and s.kind == kind]
            if not mine:
                continue
            data.append(dict(type="scatter", x=[s.started_at for s in mine], y=[s.after for s in mine], mode="markers",
                             name=st["label"], legendgroup=kind,
                             marker=dict(symbol=st["symbol"], color=st["color"], size=st["size"],
                                         line=dict(width=2, color=st["color"])),
                             text=[_esc(s.describe()) for s in mine], hovertemplate="%{text}<extra></extra>",
                             visible=stage == stages[0]))
            owner.append(stage)
    finite = v["value"].to_numpy(dtype=float)
    finite = finite[np.isfinite(finite)]
    log = bool(len(finite) and finite.min() > 0 and finite.max() / finite.min() > 1e3)
    buttons = [dict(label=f"stage {s}", method="update",
                    args=[{"visible": [o == s for o in owner]}, {"title.text": f"{metric} (stage {s})"}]) for s in stages]
    layout = dict(LAYOUT, title=dict(text=f"{metric} (stage {stages[0]})", x=0.01), height=400,
                  margin=dict(l=70, r=20, t=60, b=50),
                  yaxis=dict(LAYOUT["yaxis"], type="log" if log else "linear", exponentformat="e"))
    if len(stages) > 1:
        layout["updatemenus"] = [dict(buttons=buttons, direction="down", x=0.72, xanchor="right", y=1.2, yanchor="top")]
    return dict(data=data, layout=layout)


def status_figure(engines: pd.DataFrame, scenario: str, steps):
    """Engine status per run (marker per status) with checksum changes circled."""
    e = engines[engines["scenario"] == scenario]
    if e.empty:
        return None
    data = []
    for status, (symbol, colour) in STATUS_STYLE.items():
        g = e[e["status"] == status]
        if g.empty:
            continue
        data.append(dict(type="scatter", x=list(g["started_at"]), y=list(g["engine"]), mode="markers", name=status,
                         marker=dict(symbol=symbol, color=colour, size=11),
                         text=[_esc(f"{r.run_id}: {r.message}" if r.message else r.run_id) for r in g.itertuples()],
                         hovertemplate="%{y} %{x}<br>%{text}<extra>" + status + "</extra>"))
    other = e[~e["status"].isin(list(STATUS_STYLE))]
    if len(other):
        data.append(dict(type="scatter", x=list(other["started_at"]), y=list(other["engine"]), mode="markers",
                         name="other", marker=dict(symbol="star", color="#555", size=11)))
    ck = [s for s in steps if s.scenario == scenario and s.kind in ("checksum", "nondeterminism")]
    if ck:
        data.append(dict(type="scatter", x=[s.started_at for s in ck], y=[s.engine for s in ck], mode="markers",
                         name="checksum changed",
                         marker=dict(symbol="circle-open", size=20, color="#1f4fbf", line=dict(width=2)),
                         text=[_esc(s.describe()) for s in ck], hovertemplate="%{text}<extra></extra>"))
    n = e["engine"].nunique()
    layout = dict(LAYOUT, title=dict(text="engine status per run", x=0.01), height=160 + 35 * n,
                  margin=dict(l=110, r=20, t=50, b=40), yaxis=dict(LAYOUT["yaxis"], type="category"))
    return dict(data=data, layout=layout)


def _folded(lines, keep: int = 6) -> str:
    head = "<br>".join(_esc(x) for x in lines[:keep])
    if len(lines) <= keep:
        return head
    return head + f"<details><summary>{len(lines) - keep} more</summary>" + "<br>".join(_esc(x) for x in lines[keep:]) + "</details>"


def _steps_table(steps) -> str:
    """One row per engine, scenario and run with steps: what moved (whole-mission first, per-stage
    ones folded) and what changed between the two runs; then every step in a folded table."""
    from harness.results.steps import group_steps

    if not steps:
        return "<p>No steps detected: every metric stayed within its tolerance and its usual noise, and every " \
               "deterministic engine reproduced its timeseries checksum.</p>"
    head = ("<tr><th>run start</th><th>run</th><th>scenario</th><th>engine</th><th>kind</th><th>what moved</th>"
            "<th>what changed between the two runs</th></tr>")
    rows = []
    for g in group_steps(steps):
        changes = "<br>".join(_esc(c) for c in g.changes) if g.changes else '<span class="muted">no recorded input changed</span>'
        cls = "tolerance" if g.failing else ("checksum" if set(g.kinds) <= {"checksum"} else "noise")
        rows.append(f'<tr class="{cls}"><td>{_esc(g.started_at)}</td><td><code>{_esc(g.run_id)}</code><br>'
                    f'<span class="muted">after {_esc(g.prev_run_id)}</span></td><td>{_esc(g.scenario)}</td>'
                    f"<td>{_esc(g.engine)}</td><td>{_esc(', '.join(g.kinds))}</td>"
                    f"<td>{_folded(g.headline())}</td><td>{changes}</td></tr>")
    detail_head = ("<tr><th>run</th><th>scenario</th><th>engine</th><th>stage</th><th>metric</th><th>kind</th>"
                   "<th>previous</th><th>new</th><th>change from usual</th><th>threshold</th><th>why</th></tr>")
    detail = []
    for s in steps:
        detail.append(f'<tr class="{_esc(s.kind)}"><td><code>{_esc(s.run_id)}</code></td><td>{_esc(s.scenario)}</td>'
                      f"<td>{_esc(s.engine)}</td><td>{_esc(s.stage)}</td><td>{_esc(s.metric)}</td><td>{_esc(s.kind)}</td>"
                      f'<td class="num">{_fmt(s.before, 9)}</td><td class="num">{_fmt(s.after, 9)}</td>'
                      f'<td class="num">{_fmt(s.delta, 3)}</td><td class="num">{_fmt(s.threshold, 3)}</td>'
                      f"<td>{_esc(s.reason)}</td></tr>")
    return (f"<table>{head}{''.join(rows)}</table>"
            f"<details><summary>every step ({len(steps)})</summary><table>{detail_head}{''.join(detail)}</table></details>")


def _runs_table(runs: pd.DataFrame, engines: pd.DataFrame) -> str:
    head = "<tr><th>run</th><th>started (UTC)</th><th>revision</th><th>label</th><th>scenarios</th><th>engines ok</th></tr>"
    rows = []
    for r in runs.itertuples(index=False):
        e = engines[engines["run_id"] == r.run_id]
        bad = [f"{x.engine}: {x.status}" for x in e.itertuples() if x.status != "ok"]
        ok = f"{int((e['status'] == 'ok').sum())}/{len(e)}" + (f" ({_esc(', '.join(bad))})" if bad else "")
        rows.append(f"<tr><td><code>{_esc(r.run_id)}</code></td><td>{_esc(r.started_at)}</td>"
                    f"<td><code>{_esc(str(r.git_revision)[:12])}</code></td><td>{_esc(r.label)}</td>"
                    f"<td>{_esc(', '.join(sorted(e['scenario'].unique())))}</td><td>{ok}</td></tr>")
    return f"<table>{head}{''.join(rows)}</table>"


def render_history(runs: pd.DataFrame, engines: pd.DataFrame, values: pd.DataFrame, steps, title: str = "msr-harness history") -> str:
    """The whole trend page as an HTML string."""
    parts = [f"<h1>{_esc(title)}</h1>"]
    if runs.empty:
        parts.append("<p>The history holds no runs yet.</p>")
    else:
        parts.append(f"<p>{len(runs)} run(s) from {_esc(runs['started_at'].iloc[0])} to {_esc(runs['started_at'].iloc[-1])}; "
                     f"{len(steps)} step(s) detected. A step is a value beyond its tolerance "
                     "(<code>scenarios/tolerances.toml</code>) or beyond 5&times; the usual noise of its series (and the "
                     "metric's floor), a change of status, or a changed timeseries checksum.</p>")
    parts.append("<h2>Regressions and changes</h2>")
    parts.append(_steps_table(steps))
    parts.append("<h2>Runs</h2>")
    parts.append(_runs_table(runs, engines) if not runs.empty else "")
    colours = _styles(sorted(engines["engine"].unique(), key=lambda e: (e != "reference", e)) if len(engines) else [])
    n = 0
    for scenario in sorted(engines["scenario"].unique()) if len(engines) else []:
        parts.append(f"<h2>Scenario {_esc(scenario)}</h2>")
        fig = status_figure(engines, scenario, steps)
        if fig is not None:
            parts.append(figure_div(fig, f"status-{n}"))
            n += 1
        present = set(values.loc[values["scenario"] == scenario, "metric"])
        for metric in [m for m in PLOTTED if m in present]:
            fig = metric_figure(values, runs, scenario, metric, steps, colours)
            if fig is not None:
                parts.append(figure_div(fig, f"metric-{n}"))
                n += 1
    body = "\n".join(parts)
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{_esc(title)}</title>"
            f"<style>{CSS}</style>{plotly_script()}</head>"
            f"<body>\n{body}\n</body></html>\n")
