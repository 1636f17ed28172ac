"""Plotly figures of a run, every engine overlaid: the paper's Figs. 25-27, momentum drift and the
differences from the reference; stage boundaries and docking events marked on every panel.

Each ``fig_*`` function takes a :class:`harness.results.run_result.RunResult` and returns a plotly figure as a
plain dict (``{"data": [...], "layout": {...}}``, arrays as typed-array specs) or None when the run
has no data for it; :func:`figure_div` turns it into an HTML ``<div>`` that needs plotly.js loaded
once in the page.  Figures are built as dicts rather than ``go.Figure`` objects because plotly.py's
per-property validation made a report with eight engines take half a minute; the layout of each
subplot grid still comes from :func:`plotly.subplots.make_subplots`.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import plotly.io as pio
from _plotly_utils.utils import to_typed_array_spec
from plotly.subplots import make_subplots

from harness.model.metrics import orientation_difference_deg
from harness.results.summary import tau_columns

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"]
DASHES = ["solid", "dash", "dot", "dashdot", "longdash", "longdashdot"]
PLOT_CONFIG = {"displaylogo": False, "responsive": True, "toImageButtonOptions": {"format": "svg"}}
STAGE_LINE = dict(color="#888888", width=1, dash="dash")
EVENT_LINE = dict(color="#e08000", width=1.5, dash="dot")


def engine_styles(engines: list[str]) -> dict:
    """Colour and dash per engine (dashes vary so overlaid identical curves stay distinguishable)."""
    return {e: dict(color=PALETTE[i % len(PALETTE)], dash=DASHES[i % len(DASHES)]) for i, e in enumerate(engines)}


def _array(v) -> dict:
    """A typed-array spec in single precision: halves the page (plots need no more than 7 digits;
    the tables and CSV files keep full precision)."""
    return to_typed_array_spec(np.ascontiguousarray(np.asarray(v, dtype=np.float32)))


class Grid:
    """A subplot grid as a plotly figure dict: traces, axis settings, stage and event markers."""

    def __init__(self, rows: int, cols: int, titles, title: str, height: int, shared_x: bool = True):
        fig = make_subplots(rows=rows, cols=cols, subplot_titles=list(titles), shared_xaxes=shared_x,
                            vertical_spacing=min(0.12, 0.35 / rows), horizontal_spacing=0.08)
        fig.update_layout(template="plotly_white", title=dict(text=title, x=0.0, xanchor="left"), height=height,
                          margin=dict(l=70, r=20, t=80, b=50), hovermode="closest",
                          legend=dict(orientation="h", yanchor="bottom", y=1.04, xanchor="right", x=1.0))
        self.rows, self.cols = rows, cols
        self.layout = fig.layout.to_plotly_json()
        self.layout.setdefault("annotations", [])
        self.layout.setdefault("shapes", [])
        self.axes = {}
        for r in range(1, rows + 1):
            for c in range(1, cols + 1):
                sp = fig.get_subplot(r, c)
                self.axes[(r, c)] = (sp.xaxis.plotly_name, sp.yaxis.plotly_name)
        self.data: list[dict] = []
        self._legend: set[str] = set()

    @staticmethod
    def ref(axis_name: str) -> str:
        return axis_name[0] + axis_name[5:]  # "xaxis3" -> "x3"

    def line(self, r: int, c: int, x, y, engine: str, style: dict, label: str) -> None:
        xa, ya = self.axes[(r, c)]
        self.data.append(dict(
            type="scatter", mode="lines", x=_array(x), y=_array(y), xaxis=self.ref(xa), yaxis=self.ref(ya),
            name=engine, legendgroup=engine, showlegend=engine not in self._legend,
            line=dict(color=style["color"], dash=style["dash"], width=1.6),
            hovertemplate=f"{engine}<br>t = %{{x:.3f}} s<br>{label} = %{{y:.6g}}<extra></extra>"))
        self._legend.add(engine)

    def yaxis(self, r: int, c: int, **props) -> None:
        self.layout.setdefault(self.axes[(r, c)][1], {}).update(props)

    def xaxis(self, r: int, c: int, **props) -> None:
        self.layout.setdefault(self.axes[(r, c)][0], {}).update(props)

    def mark(self, result) -> None:
        """Dashed lines at stage starts (labelled on the first panel), dotted orange lines at docking
        events with the events as hover text of the '⚓ docking' label."""
        starts = stage_starts(result)
        events = docking_events(result)
        for (r, c), (xa, ya) in self.axes.items():
            for k, t0 in enumerate(starts):
                if k > 0:
                    self.layout["shapes"].append(dict(type="line", xref=self.ref(xa), yref=self.ref(ya) + " domain",
                                                      x0=t0, x1=t0, y0=0, y1=1, line=STAGE_LINE))
            for ev in events:
                self.layout["shapes"].append(dict(type="line", xref=self.ref(xa), yref=self.ref(ya) + " domain",
                                                  x0=ev["t"], x1=ev["t"], y0=0, y1=1, line=EVENT_LINE))
        xa, ya = self.axes[(1, 1)]
        for k, t0 in enumerate(starts):
            self.layout["annotations"].append(dict(
                x=t0, y=0.98, xref=self.ref(xa), yref=self.ref(ya) + " domain", text=f"stage {k + 1}", showarrow=False,
                xanchor="left", yanchor="top", font=dict(size=10, color="#555555")))
        for ev in events:
            self.layout["annotations"].append(dict(
                x=ev["t"], y=0.0, xref=self.ref(xa), yref=self.ref(ya) + " domain", text="\u2693 docking",
                showarrow=False, xanchor="left", yanchor="bottom", font=dict(size=10, color="#e08000"),
                hovertext=f"t = {ev['t']:g} s, stage {ev['stage']}: {ev['text']}"))

    def figure(self) -> dict:
        return {"data": self.data, "layout": self.layout}


def _frames(result) -> dict[str, pd.DataFrame]:
    ts = result.timeseries
    if ts is None or ts.empty or "engine" not in ts.columns:
        return {}
    return {e: ts[ts["engine"] == e] for e in result.engines if (ts["engine"] == e).any()}


def docking_events(result) -> list[dict]:
    """Docking events (time, stage, text) from run.json, from the first engine that recorded them."""
    for info in result.info.get("engines", {}).values():
        evs = info.get("events") or []
        if evs:
            return [dict(t=float(e["t"]), stage=e.get("stage"), text="; ".join(e.get("events", [])).replace("<->", "\u2194"))
                    for e in evs]
    return []


def stage_starts(result) -> list[float]:
    return [float(t) for t in result.info.get("scenario", {}).get("stage_starts_s", [])]


def _positive(y) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    return np.where(y > 0, y, np.nan)


def _panels_figure(result, title, panels, rows, cols, titles, height, log=False, relative=()):
    """panels: list of (row, col, timeseries column, y-axis title); every engine overlaid.

    Columns in ``relative`` are drawn as the change from their first sample (a constant of motion
    such as the system CoM would otherwise drown its 1e-9 m drift in the single-precision plot data).
    """
    frames = _frames(result)
    if not frames:
        return None
    styles = engine_styles(result.engines)
    grid = Grid(rows, cols, titles, title, height)
    for engine, df in frames.items():
        t = df["t"].to_numpy(dtype=float)
        for r, c, col, _ in panels:
            if col not in df.columns or df[col].isna().all():
                continue
            y = df[col].to_numpy(dtype=float)
            if col in relative:
                y = y - y[0]
            grid.line(r, c, t, _positive(y) if log else y, engine, styles[engine], col)
    if not grid.data:
        return None
    for r, c, _, ytitle in panels:
        grid.yaxis(r, c, title=dict(text=ytitle), **({"type": "log", "exponentformat": "e"} if log else {}))
    for c in range(1, cols + 1):
        grid.xaxis(rows, c, title=dict(text="t (s)"))
    grid.mark(result)
    return grid.figure()


def fig_attitude(result):
    """Paper Fig. 25 (left): base attitude angle, and its roll/pitch/yaw, relative to t = 0."""
    panels = [(1, 1, "base_attitude_deg", "angle (deg)"), (1, 2, "base_roll_deg", "roll (deg)"),
              (2, 1, "base_pitch_deg", "pitch (deg)"), (2, 2, "base_yaw_deg", "yaw (deg)")]
    return _panels_figure(result, "Base attitude (paper Fig. 25)", panels, 2, 2,
                          ["rotation angle from the initial attitude", "roll", "pitch", "yaw"], 640)


def fig_rate(result):
    """Paper Fig. 25 (right): base angular velocity (world frame)."""
    panels = [(1, 1, "base_rate_deg_s", "|w| (deg/s)"), (1, 2, "base_wx_deg_s", "w_x (deg/s)"),
              (2, 1, "base_wy_deg_s", "w_y (deg/s)"), (2, 2, "base_wz_deg_s", "w_z (deg/s)")]
    return _panels_figure(result, "Base angular velocity (paper Fig. 25)", panels, 2, 2,
                          ["magnitude", "w_x (world)", "w_y (world)", "w_z (world)"], 640)


def com_columns(ts: pd.DataFrame) -> tuple[str, list[str], list[str]]:
    """The base CoM columns if the time series has them, else the system CoM ones (with a label)."""
    base_p, base_v = [f"base_{a}_m" for a in "xyz"], [f"base_v{a}_m_s" for a in "xyz"]
    if ts is not None and all(c in ts.columns for c in base_p + base_v):
        return "base centre of mass", base_p, base_v
    return "system centre of mass", [f"com_{a}_m" for a in "xyz"], [f"com_v{a}_m_s" for a in "xyz"]


def fig_com(result):
    """Paper Fig. 26: centre-of-mass position and velocity (world frame)."""
    label, pos, vel = com_columns(result.timeseries)
    system = label.startswith("system")
    panels = [(1, k + 1, c, f"{a} - {a}(0) (m)" if system else f"{a} (m)") for k, (a, c) in enumerate(zip("xyz", pos))]
    panels += [(2, k + 1, c, f"v_{a} (m/s)") for k, (a, c) in enumerate(zip("xyz", vel))]
    titles = [f"{a} {'displacement from t = 0' if system else 'position'}" for a in "xyz"] + [f"{a} velocity" for a in "xyz"]
    return _panels_figure(result, f"{label[0].upper() + label[1:]}: position and velocity (paper Fig. 26)", panels,
                          2, 3, titles, 620, relative=pos if system else ())


def fig_torques(result):
    """Paper Fig. 27: joint torque of every module."""
    taus = tau_columns(result.timeseries) if result.timeseries is not None else []
    if not taus:
        return None
    cols = 2
    rows = (len(taus) + cols - 1) // cols
    panels = [(i // cols + 1, i % cols + 1, c, "N m") for i, c in enumerate(taus)]
    titles = [f"module {c[5:]} (joint m{c[5:]})" for c in taus]
    return _panels_figure(result, "Joint torques per module (paper Fig. 27)", panels, rows, cols, titles,
                          230 * rows + 130)


def fig_momentum(result):
    """Drift of linear and angular momentum from t = 0 (absolute and relative to the run's peak scale)."""
    panels = [(1, 1, "linear_momentum_drift", "|P - P0| (N s)"), (1, 2, "angular_momentum_drift", "|L - L0| (N m s)"),
              (2, 1, "linear_momentum_drift_rel", "relative"), (2, 2, "angular_momentum_drift_rel", "relative")]
    return _panels_figure(result, "Momentum drift (log scale; exact zeros are not drawn)", panels, 2, 2,
                          ["linear momentum drift", "angular momentum drift (about the system CoM)",
                           "linear, relative to the peak momentum scale", "angular, relative to the peak momentum scale"],
                          640, log=True)


def difference_frames(result) -> dict[str, pd.DataFrame]:
    """Per engine (not the reference): t, attitude difference (deg) and max |torque difference| (N m)
    from the reference at the common sample times (stage, t, side)."""
    frames = _frames(result)
    ref = frames.get("reference")
    if ref is None:
        return {}
    out = {}
    key = ["stage", "t_key", "side"]
    quat = ["base_qw", "base_qx", "base_qy", "base_qz"]
    taus = tau_columns(result.timeseries)
    b = ref[["stage", "t", "side"] + quat + taus].assign(t_key=ref["t"].round(9)).drop(columns="t")
    for engine, df in frames.items():
        if engine == "reference":
            continue
        a = df[["stage", "t", "side"] + quat + taus].assign(t_key=df["t"].round(9))
        m = a.merge(b, on=key, suffixes=("", "_ref"), sort=False)
        if m.empty:
            continue
        att = orientation_difference_deg(m[quat].to_numpy(dtype=float), m[[c + "_ref" for c in quat]].to_numpy(dtype=float))
        if taus:
            d = np.abs(m[taus].to_numpy(dtype=float) - m[[c + "_ref" for c in taus]].to_numpy(dtype=float))
            d = np.where(np.isfinite(d), d, -np.inf).max(axis=1)
            tau = np.where(np.isfinite(d), d, np.nan)
        else:
            tau = np.full(len(m), np.nan)
        out[engine] = pd.DataFrame({"t": m["t"].to_numpy(dtype=float), "attitude_diff_deg": att, "torque_diff_Nm": tau})
    return out


def fig_differences(result):
    """Each engine's difference from the reference over time: base attitude and joint torques."""
    diffs = difference_frames(result)
    if not diffs:
        return None
    styles = engine_styles(result.engines)
    grid = Grid(1, 2, ["base attitude difference from reference (deg)",
                       "max |joint torque difference| from reference (N m)"],
                "Difference from the reference (log scale; exact zeros are not drawn)", 440, shared_x=False)
    for engine, df in diffs.items():
        grid.line(1, 1, df["t"], _positive(df["attitude_diff_deg"]), engine, styles[engine], "attitude difference (deg)")
        grid.line(1, 2, df["t"], _positive(df["torque_diff_Nm"]), engine, styles[engine], "torque difference (N m)")
    for c in (1, 2):
        grid.yaxis(1, c, type="log", exponentformat="e")
        grid.xaxis(1, c, title=dict(text="t (s)"))
    grid.mark(result)
    return grid.figure()


FIGURES = (
    ("attitude", fig_attitude),
    ("rate", fig_rate),
    ("com", fig_com),
    ("torques", fig_torques),
    ("momentum", fig_momentum),
    ("differences", fig_differences),
)


def figure_div(fig: dict, div_id: str) -> str:
    """The figure as an HTML div plus its script (plotly.js must already be loaded in the page)."""
    height = fig.get("layout", {}).get("height") or 500
    return pio.to_html(fig, validate=False, full_html=False, include_plotlyjs=False, div_id=div_id,
                       config=PLOT_CONFIG, default_height=f"{height}px", default_width="100%")
