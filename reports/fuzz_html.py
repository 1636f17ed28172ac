"""The page of a fuzz campaign (``msr-harness fuzz --out DIR`` -> ``DIR/index.html``).

Counts per classification, the shrunk findings with their one-line classification and file, each
engine's errors against the reference versus case size (bodies), rejected draws and the runs of the
campaign.  A latest run that failed (``fuzz.json``'s ``status`` and ``failure``: the campaign's own
code failed, or it generated no case) heads the page with its failure line, and the page then never
reads as an all-clear.  Self-contained: plotly.js is embedded once (``plotly.offline.get_plotlyjs``),
no CDN.
"""
from __future__ import annotations

import html
import math

import numpy as np
import pandas as pd

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"]
PLOT_CONFIG = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"format": "svg"}}
#: (column of fuzz.csv, panel title, axis title)
PANELS = (("attitude_error_deg", "base attitude error vs reference", "deg"),
          ("torque_error_rel", "joint torque error vs reference (relative)", ""),
          ("momentum_drift_rel", "momentum drift (relative)", ""),
          ("event_momentum_jump_rel", "momentum jump at events (relative)", ""))
CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5em auto; max-width: 1300px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 3px 6px; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.hit td { background: #fde8e8; } code { font-size: 0.95em; }
p.failed { background: #fde8e8; border: 1px solid #d62728; padding: 0.6em; }
"""
#: fuzz.csv's row of a failed campaign (harness.ops.fuzz.campaign.FAILED_PHASE)
FAILED_PHASE = "campaign"


def _esc(x) -> str:
    return html.escape("" if x is None else str(x))


def _num(v) -> str:
    if isinstance(v, (float, np.floating)):
        return "—" if not math.isfinite(v) else f"{float(v):.4g}"
    return _esc(v)


def _cases_with(table: pd.DataFrame, kind: str) -> tuple[int, int]:
    if table.empty or "findings" not in table:
        return 0, 0
    hit = table["findings"].astype(object).fillna("").astype(str).str.split(";").apply(lambda ks: kind in ks)
    return int(table.loc[hit, "case"].nunique()), int(hit.sum())


def error_figure(table: pd.DataFrame):
    """Each engine's errors and drifts against the case's number of bodies (log scale)."""
    import plotly.graph_objects as go
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=2, cols=2, subplot_titles=[p[1] for p in PANELS], horizontal_spacing=0.08,
                        vertical_spacing=0.14)
    engines = list(dict.fromkeys(table["engine"])) if len(table) else []
    ok = table[table["status"] == "ok"] if len(table) else table
    for i, engine in enumerate(engines):
        g = ok[ok["engine"] == engine]
        colour = PALETTE[i % len(PALETTE)]
        for k, (col, _, unit) in enumerate(PANELS):
            if col not in g:
                continue
            y = pd.to_numeric(g[col], errors="coerce").to_numpy(float)
            keep = np.isfinite(y) & (y > 0)
            if not keep.any():
                continue
            fig.add_trace(go.Scatter(
                x=g["bodies"].to_numpy()[keep], y=y[keep], mode="markers", name=engine, legendgroup=engine,
                showlegend=not any(t.legendgroup == engine for t in fig.data), marker=dict(color=colour, size=6, opacity=0.75),
                text=[f"case {c}, {m} modules, {p}" for c, m, p in zip(g["case"].to_numpy()[keep],
                                                                     g["modules"].to_numpy()[keep],
                                                                     g["phase"].to_numpy()[keep])],
                hovertemplate=f"%{{text}}<br>bodies %{{x}}<br>{col} %{{y:.4g}} {unit}<extra>{_esc(engine)}</extra>"),
                row=k // 2 + 1, col=k % 2 + 1)
    for k, (_, _, unit) in enumerate(PANELS):
        fig.update_yaxes(type="log", title_text=unit or "relative", row=k // 2 + 1, col=k % 2 + 1, exponentformat="e")
        fig.update_xaxes(title_text="bodies", row=k // 2 + 1, col=k % 2 + 1)
    fig.update_layout(height=760, template="plotly_white", margin=dict(l=70, r=20, t=60, b=50),
                      title=dict(text="Errors against case size (engines that completed)", x=0.01))
    return fig


def render_fuzz(table: pd.DataFrame, findings: list[dict], info: dict, descriptions: dict) -> str:
    """The campaign page from ``fuzz.csv`` (``table``), the findings registry and ``fuzz.json``."""
    from plotly.offline import get_plotlyjs

    runs = info.get("runs", [])
    last = runs[-1] if runs else {}
    counts = last.get("counts", {})
    failure = last.get("failure") or ("" if last.get("status", "ok") != "failed" else "the campaign failed")
    if len(table) and "phase" in table:
        table = table[table["phase"].astype(str) != FAILED_PHASE]  # failure rows: the runs' status below
    n_cases = int(table["case"].nunique()) if len(table) else 0
    parts = ["<h1>Fuzz campaign" + (": failed" if failure else "") + "</h1>"]
    if failure:
        parts.append(f'<p class="failed"><strong>Campaign failed</strong> (the latest run): {_esc(failure)}.  The '
                     "campaign's own code failed (not an engine under test), or it generated no case: its counts and cases "
                     "below are what ran before, and they are no all-clear.</p>")
    parts.append(f"<p>{n_cases} distinct case(s) and {len(table)} engine run(s) in <code>fuzz.csv</code> over "
                 f"{len(runs)} run(s). Latest run {_esc(last.get('id'))}: {counts.get('cases', 0)} generated case(s), "
                 f"{counts.get('engine_runs', 0)} engine run(s) ({counts.get('shrink_cases', 0)} shrink, "
                 f"{counts.get('confirm_cases', 0)} confirmation, {counts.get('replay_cases', 0)} replay case(s)), "
                 f"{counts.get('rejected', 0)} rejected draw(s), {_num(float(last.get('wall_time_s', math.nan)))} s; "
                 f"engines {_esc(', '.join(last.get('engines', [])))}; seed {_esc(last.get('seed'))}; "
                 f"{_esc(last.get('workers'))} lane worker(s) ({_esc(last.get('scheduler'))}); "
                 f"tolerances <code>{_esc(last.get('tolerances'))}</code>.</p>")
    parts.append("<h2>Classifications</h2><table><tr><th>classification</th><th>what</th><th>cases</th>"
                 "<th>engine runs</th><th>shrunk findings</th></tr>")
    for kind, what in descriptions.items():
        cases, rows = _cases_with(table, kind)
        shrunk = sum(1 for f in findings if f.get("kind") == kind)
        parts.append(f'<tr class="{"hit" if cases or shrunk else ""}"><td>{_esc(kind)}</td><td>{_esc(what)}</td>'
                     f'<td class="num">{cases}</td><td class="num">{rows}</td><td class="num">{shrunk}</td></tr>')
    parts.append("</table>")
    parts.append("<h2>Findings</h2>")
    if findings:
        parts.append("<p>Each file is a scenario: <code>msr-harness run FILE --out OUT</code> runs it again; its comment "
                     "header has every engine's numbers.</p><table><tr><th>classification</th><th>engine</th>"
                     "<th>finding</th><th>size</th><th>file</th><th>status</th><th>found</th></tr>")
        for f in sorted(findings, key=lambda f: (f.get("kind", ""), f.get("who", ""))):
            size = f"{f.get('modules')} modules, {f.get('bodies')} bodies, {f.get('stages')} stage(s), {f.get('events')} event(s)"
            parts.append(f"<tr><td>{_esc(f.get('kind'))}</td><td>{_esc(f.get('who') or f.get('engine'))}</td>"
                         f"<td>{_esc(f.get('line'))}</td><td>{_esc(size)}</td>"
                         f"<td><a href=\"{_esc(f.get('file'))}\">{_esc(f.get('file'))}</a></td>"
                         f"<td>{_esc(f.get('status'))}</td><td>{_esc(f.get('found'))}</td></tr>")
        parts.append("</table>")
    elif failure:
        parts.append("<p>None found before the latest run failed; a failed run says nothing about the engines.</p>")
    elif last.get("status") in ("running", "interrupted"):
        parts.append(f"<p>None so far (the latest run is {_esc(last.get('status'))}).</p>")
    elif not n_cases:
        parts.append("<p>None, and no case ran.</p>")
    else:
        parts.append("<p>None: every case ran on every engine within its tolerances of the reference.</p>")
    if len(table):
        parts.append("<h2>Errors against case size</h2>")
        parts.append(error_figure(table).to_html(full_html=False, include_plotlyjs=False, div_id="fuzz-errors",
                                                 config=PLOT_CONFIG, default_height="760px", default_width="100%"))
        parts.append("<h2>Engines</h2><table><tr><th>engine</th><th>runs</th><th>not ok</th><th>max attitude error (deg)</th>"
                     "<th>max torque error (rel)</th><th>max momentum drift (rel)</th><th>mean wall time (s)</th></tr>")
        def mx(g, c):
            v = pd.to_numeric(g[c], errors="coerce")
            return float(v.max()) if v.notna().any() else math.nan

        for engine, g in table.groupby("engine", sort=False):
            parts.append(f"<tr><td>{_esc(engine)}</td><td class=\"num\">{len(g)}</td>"
                         f"<td class=\"num\">{int((g['status'] != 'ok').sum())}</td><td class=\"num\">{_num(mx(g, 'attitude_error_deg'))}</td>"
                         f"<td class=\"num\">{_num(mx(g, 'torque_error_rel'))}</td><td class=\"num\">{_num(mx(g, 'momentum_drift_rel'))}</td>"
                         f"<td class=\"num\">{_num(float(pd.to_numeric(g['wall_time_s'], errors='coerce').mean()))}</td></tr>")
        parts.append("</table>")
    rejections = last.get("rejections", {})
    if rejections:
        parts.append("<h2>Rejected draws (latest run)</h2><p>Generated scenarios the harness refused; the generator's "
                     "own checks should leave few.</p><table><tr><th>reason</th><th>draws</th></tr>")
        parts += [f"<tr><td>{_esc(r)}</td><td class=\"num\">{n}</td></tr>" for r, n in sorted(rejections.items(), key=lambda kv: -kv[1])]
        parts.append("</table>")
    if last.get("notes"):
        parts.append("<h2>Notes (latest run)</h2><ul>" + "".join(f"<li>{_esc(n)}</li>" for n in last["notes"]) + "</ul>")
    parts.append("<h2>Runs</h2><table><tr><th>run</th><th>started</th><th>wall (s)</th><th>cases</th><th>engine runs</th>"
                 "<th>findings</th><th>seed</th><th>budget (s)</th><th>lanes</th><th>status</th></tr>")
    for r in runs:
        c = r.get("counts", {})
        status = r.get("status", "")
        if r.get("failure"):
            status = f"{status}: {r['failure']}"
        parts.append(f"<tr class=\"{'hit' if r.get('status') == 'failed' else ''}\"><td>{_esc(r.get('id'))}</td>"
                     f"<td>{_esc(r.get('started'))}</td>"
                     f"<td class=\"num\">{_num(float(r.get('wall_time_s', math.nan)))}</td><td class=\"num\">{c.get('cases', 0)}</td>"
                     f"<td class=\"num\">{c.get('engine_runs', 0)}</td><td class=\"num\">{c.get('findings', 0)}</td>"
                     f"<td>{_esc(r.get('seed'))}</td><td>{_esc(r.get('budget_s'))}</td><td>{_esc(r.get('workers'))}</td>"
                     f"<td>{_esc(status)}</td></tr>")
    parts.append("</table>")
    gen = info.get("generator", {})
    parts.append("<h2>Generator</h2><p>" + ", ".join(f"{_esc(k)} = {_esc(v)}" for k, v in gen.items()) + "</p>")
    body = "\n".join(parts)
    title = "fuzz campaign (failed)" if failure else "fuzz campaign"
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>"
            f"<style>{CSS}</style><script type=\"text/javascript\">{get_plotlyjs()}</script></head><body>\n{body}\n"
            "</body></html>\n")
