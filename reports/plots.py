"""Plotly figures of a run, every engine overlaid: the paper's Figs. 25-27, momentum drift and the
differences from the reference; stage boundaries and docking events marked on every panel.

Each ``fig_*`` function takes a :class:`harness.results.run_result.RunResult` (and optionally its
:class:`Series`, to share one split of the time series by engine between figures) and returns a
plotly figure as a plain dict (``{"data": [...], "layout": {...}, "thinning": {...}}``, arrays as
typed-array specs) or None when the run has no data for it; :func:`figure_div` turns it into an
HTML ``<div>`` that needs plotly.js loaded once in the page.  Figures are built as dicts rather than
``go.Figure`` objects because plotly.py's per-property validation made a report with eight engines
take half a minute; the layout of each subplot grid still comes from
:func:`plotly.subplots.make_subplots`.

Every trace is thinned for display by :func:`reports.thinning.thin_indices` (at most
:data:`reports.thinning.MAX_POINTS` points, every bucket's extremes, stage boundaries and both
sides of each breakpoint kept); a figure's ``"thinning"`` entry counts the samples and the points
drawn.  The run's data (``result.timeseries`` and the CSV files) is never changed.

Joints are named by the time-series columns ``tau_<joint>`` (any name: ``m3``, ``shoulder_pan_joint``)
in the order of :func:`joint_names`.
"""
from __future__ import annotations

import copy
import math
import re
from functools import lru_cache

import numpy as np
import pandas as pd
import plotly.graph_objects as go
import plotly.io as pio
from plotly.subplots import make_subplots

from harness.model.metrics import orientation_difference_deg
from reports.typed_arrays import typed_array
from reports import plotlyjs
from reports.thinning import MAX_POINTS, thin_indices

PALETTE = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"]
DASHES = ["solid", "dash", "dot", "dashdot", "longdash", "longdashdot"]
PLOT_CONFIG = plotlyjs.PLOT_CONFIG
STAGE_LINE = dict(color="#888888", width=1, dash="dash")
EVENT_LINE = dict(color="#e08000", width=1.5, dash="dot")
TAU_PREFIX = "tau_"
MODULE_JOINT = re.compile(r"m(\d+)")


def engine_styles(engines: list[str]) -> dict:
    """Colour and dash per engine (dashes vary so overlaid identical curves stay distinguishable)."""
    return {e: dict(color=PALETTE[i % len(PALETTE)], dash=DASHES[i % len(DASHES)]) for i, e in enumerate(engines)}


def _array(v) -> dict:
    """A typed-array spec in single precision: halves the page (plots need no more than 7 digits;
    the tables and CSV files keep full precision)."""
    return typed_array(v, np.float32)


# ---------------------------------------------------------------------------------------- joints


def joint_names(result, frame: pd.DataFrame | None = None) -> list[str]:
    """The joints with a torque column ``tau_<joint>`` in the time series, in display order: the
    order of run.json's ``scenario.joints`` for the joints it lists, then the others in the column
    order of the time series.  Any joint name works (``m3``, ``shoulder_pan_joint``)."""
    frame = result.timeseries if frame is None else frame
    if frame is None:
        return []
    in_frame = [c[len(TAU_PREFIX):] for c in frame.columns if isinstance(c, str) and c.startswith(TAU_PREFIX)]
    listed = (result.info.get("scenario") or {}).get("joints")
    if listed is None:
        return in_frame
    if not isinstance(listed, list) or not all(isinstance(j, str) for j in listed):
        raise ValueError(f"run.json: scenario.joints: expected a list of joint names, got {listed!r}")
    present = set(in_frame)
    first = [j for j in dict.fromkeys(listed) if j in present]
    return first + [j for j in in_frame if j not in set(first)]


def joint_title(joint: str) -> str:
    """Panel title of a joint: 'module k (joint mk)' for the modular robot's joints, else 'joint NAME'."""
    m = MODULE_JOINT.fullmatch(joint)
    return f"module {m.group(1)} (joint {joint})" if m else f"joint {joint}"


# ---------------------------------------------------------------------------------------- series


def boundary_indices(stage, side) -> np.ndarray:
    """Indices of the samples at stage edges (the last of a stage and the first of the next) and at
    motion breakpoints (``side`` 'left' or 'right'), which display thinning always keeps."""
    parts = [np.zeros(0, dtype=np.int64)]
    if stage is not None and len(stage) > 1:
        s = np.asarray(stage)
        change = np.flatnonzero(s[1:] != s[:-1])
        parts += [change, change + 1]
    if side is not None and len(side):
        sides = pd.Series(np.asarray(side, dtype=object)).fillna("").astype(str).to_numpy()
        parts.append(np.flatnonzero(sides != ""))
    return np.unique(np.concatenate(parts))


class Series:
    """A run's time series split by engine once, shared by the figures of one page: the columns of
    each engine as numpy arrays, and the samples that display thinning always keeps."""

    def __init__(self, result):
        ts = result.timeseries
        self.frame = ts if ts is not None else pd.DataFrame()
        self._rows: dict[str, np.ndarray] = {}
        if not self.frame.empty and "engine" in self.frame.columns:
            codes, names = pd.factorize(self.frame["engine"])
            position = {name: k for k, name in enumerate(names)}
            for e in result.engines:
                if e in position:
                    self._rows[e] = np.flatnonzero(codes == position[e])
        self._columns: dict[str, np.ndarray] = {}
        self._keep: dict[str, np.ndarray] = {}

    @property
    def engines(self) -> list[str]:
        """Engines with samples, in the run's engine order."""
        return list(self._rows)

    def has(self, col: str) -> bool:
        return col in self.frame.columns

    def values(self, engine: str, col: str) -> np.ndarray:
        """The engine's samples of column ``col`` (dtype as stored)."""
        if col not in self._columns:
            self._columns[col] = self.frame[col].to_numpy()
        return self._columns[col][self._rows[engine]]

    def column(self, engine: str, col: str) -> np.ndarray:
        """The engine's samples of column ``col`` as floats."""
        return np.asarray(self.values(engine, col), dtype=float)

    def keep(self, engine: str) -> np.ndarray:
        """:func:`boundary_indices` of the engine's samples."""
        if engine not in self._keep:
            stage = self.values(engine, "stage") if self.has("stage") else None
            side = self.values(engine, "side") if self.has("side") else None
            self._keep[engine] = boundary_indices(stage, side)
        return self._keep[engine]


# ------------------------------------------------------------------------------------------ grid


@lru_cache(maxsize=1)
def _template() -> dict:
    """plotly_white as plain JSON with the scatter defaults only (the figures draw nothing else)."""
    t = pio.templates["plotly_white"].to_plotly_json()
    return {"layout": t["layout"], "data": {"scatter": t["data"].get("scatter", [])}}


@lru_cache(maxsize=32)
def _subplot_layout(rows: int, cols: int, n_titles: int, shared_x: bool, span_last: bool) -> tuple[dict, tuple]:
    """:func:`make_subplots`' layout (axis domains, one title annotation per panel with placeholder
    text) and the axis names of each panel ((row, col), (xaxis name, yaxis name)); with ``span_last``
    the last row is one panel as wide as the grid."""
    specs = None
    if span_last:
        specs = [[{} for _ in range(cols)] for _ in range(rows)]
        specs[-1] = [{"colspan": cols}] + [None] * (cols - 1)
    fig = make_subplots(rows=rows, cols=cols, specs=specs, subplot_titles=[f"panel {k}" for k in range(n_titles)],
                        shared_xaxes=shared_x, vertical_spacing=min(0.12, 0.35 / rows), horizontal_spacing=0.08,
                        figure=go.Figure(layout=dict(template={})))
    axes = []
    for r in range(1, rows + 1):
        for c in range(1, cols + 1):
            sp = fig.get_subplot(r, c)
            if sp is not None:
                axes.append(((r, c), (sp.xaxis.plotly_name, sp.yaxis.plotly_name)))
    layout = fig.layout.to_plotly_json()
    layout.pop("template", None)
    return layout, tuple(axes)


class Grid:
    """A subplot grid as a plotly figure dict: traces (thinned for display to at most ``max_points``
    points each), axis settings, stage and event markers.  ``span_last``: the last row is a single
    panel as wide as the grid (a grid of panels with none left empty)."""

    def __init__(self, rows: int, cols: int, titles, title: str, height: int, shared_x: bool = True,
                 span_last: bool = False, max_points: int = MAX_POINTS):
        titles = list(titles)
        base, axes = _subplot_layout(rows, cols, len(titles), shared_x, span_last)
        self.layout = copy.deepcopy(base)
        for annotation, text in zip(self.layout.get("annotations", []), titles):
            annotation["text"] = text
        self.layout.update(template=copy.deepcopy(_template()), title=dict(text=title, x=0.0, xanchor="left"), height=height,
                           margin=dict(l=70, r=20, t=80, b=50), hovermode="closest",
                           legend=dict(orientation="h", yanchor="bottom", y=1.04, xanchor="right", x=1.0))
        self.rows, self.cols = rows, cols
        self.layout.setdefault("annotations", [])
        self.layout.setdefault("shapes", [])
        self.axes = dict(axes)
        if span_last and shared_x and rows > 1:  # the wide panel zooms with the first column
            self.xaxis(rows, 1, matches=self.ref(self.axes[(rows - 1, 1)][0]))
        self.max_points = max_points
        self.data: list[dict] = []
        self._legend: set[str] = set()
        self.thinning = dict(max_points=max_points, traces=0, thinned=0, samples=0, drawn=0)

    @staticmethod
    def ref(axis_name: str) -> str:
        return axis_name[0] + axis_name[5:]  # "xaxis3" -> "x3"

    def line(self, r: int, c: int, x, y, engine: str, style: dict, label: str, keep=()) -> None:
        """One engine's curve in panel (r, c), thinned for display (``keep``: indices always drawn)."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        index, buckets = thin_indices(x, y, self.max_points, keep)
        n = self.thinning
        n["traces"] += 1
        n["thinned"] += int(buckets > 0)
        n["samples"] += len(y)
        n["drawn"] += len(index)
        if buckets:
            x, y = x[index], y[index]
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

    def bottom(self, c: int) -> int:
        """The lowest row with a panel in column ``c`` (the row that shows the time axis)."""
        return max(r for r, cc in self.axes if cc == c)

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
        return {"data": self.data, "layout": self.layout, "thinning": dict(self.thinning)}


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


# --------------------------------------------------------------------------------------- figures


def _panels_figure(result, title, panels, rows, cols, titles, height, log=False, relative=(), series=None,
                   span_last=False):
    """panels: list of (row, col, timeseries column, y-axis title); every engine overlaid.

    Columns in ``relative`` are drawn as the change from their first sample (a constant of motion
    such as the system CoM would otherwise drown its 1e-9 m drift in the single-precision plot data).
    """
    series = series if series is not None else Series(result)
    if not series.engines:
        return None
    styles = engine_styles(result.engines)
    grid = Grid(rows, cols, titles, title, height, span_last=span_last)
    for engine in series.engines:
        t = series.column(engine, "t")
        keep = series.keep(engine)
        for r, c, col, _ in panels:
            if not series.has(col):
                continue
            y = series.column(engine, col)
            if np.isnan(y).all():
                continue
            if col in relative:
                y = y - y[0]
            grid.line(r, c, t, _positive(y) if log else y, engine, styles[engine], col, keep)
    if not grid.data:
        return None
    for r, c, _, ytitle in panels:
        grid.yaxis(r, c, title=dict(text=ytitle), **({"type": "log", "exponentformat": "e"} if log else {}))
    for c in range(1, cols + 1):
        grid.xaxis(grid.bottom(c), c, title=dict(text="t (s)"))
    grid.mark(result)
    return grid.figure()


def fig_attitude(result, series=None):
    """Paper Fig. 25 (left): base attitude angle, and its roll/pitch/yaw, relative to t = 0."""
    panels = [(1, 1, "base_attitude_deg", "angle (deg)"), (1, 2, "base_roll_deg", "roll (deg)"),
              (2, 1, "base_pitch_deg", "pitch (deg)"), (2, 2, "base_yaw_deg", "yaw (deg)")]
    return _panels_figure(result, "Base attitude (paper Fig. 25)", panels, 2, 2,
                          ["rotation angle from the initial attitude", "roll", "pitch", "yaw"], 640, series=series)


def fig_rate(result, series=None):
    """Paper Fig. 25 (right): base angular velocity (world frame)."""
    panels = [(1, 1, "base_rate_deg_s", "|w| (deg/s)"), (1, 2, "base_wx_deg_s", "w_x (deg/s)"),
              (2, 1, "base_wy_deg_s", "w_y (deg/s)"), (2, 2, "base_wz_deg_s", "w_z (deg/s)")]
    return _panels_figure(result, "Base angular velocity (paper Fig. 25)", panels, 2, 2,
                          ["magnitude", "w_x (world)", "w_y (world)", "w_z (world)"], 640, series=series)


def com_columns(ts: pd.DataFrame) -> tuple[str, list[str], list[str]]:
    """The base CoM columns if the time series has them, else the system CoM ones (with a label)."""
    base_p, base_v = [f"base_{a}_m" for a in "xyz"], [f"base_v{a}_m_s" for a in "xyz"]
    if ts is not None and all(c in ts.columns for c in base_p + base_v):
        return "base centre of mass", base_p, base_v
    return "system centre of mass", [f"com_{a}_m" for a in "xyz"], [f"com_v{a}_m_s" for a in "xyz"]


def fig_com(result, series=None):
    """Paper Fig. 26: centre-of-mass position and velocity (world frame)."""
    label, pos, vel = com_columns(result.timeseries)
    system = label.startswith("system")
    panels = [(1, k + 1, c, f"{a} - {a}(0) (m)" if system else f"{a} (m)") for k, (a, c) in enumerate(zip("xyz", pos))]
    panels += [(2, k + 1, c, f"v_{a} (m/s)") for k, (a, c) in enumerate(zip("xyz", vel))]
    titles = [f"{a} {'displacement from t = 0' if system else 'position'}" for a in "xyz"] + [f"{a} velocity" for a in "xyz"]
    return _panels_figure(result, f"{label[0].upper() + label[1:]}: position and velocity (paper Fig. 26)", panels,
                          2, 3, titles, 620, relative=pos if system else (), series=series)


def torque_grid(n_joints: int) -> tuple[int, int, bool]:
    """(rows, cols, span_last) of the torque figure: two columns, and with an odd number of joints
    the last panel as wide as both, so the grid has exactly one panel per joint."""
    cols = 1 if n_joints <= 1 else 2
    return math.ceil(n_joints / cols), cols, n_joints % cols == 1


def fig_torques(result, series=None):
    """Paper Fig. 27: the torque of every joint (one panel each, in :func:`joint_names` order)."""
    series = series if series is not None else Series(result)
    joints = joint_names(result, series.frame)
    if not joints:
        return None
    rows, cols, span_last = torque_grid(len(joints))
    panels = [(i // cols + 1, i % cols + 1, TAU_PREFIX + j, "N m") for i, j in enumerate(joints)]
    return _panels_figure(result, "Joint torques per module (paper Fig. 27)", panels, rows, cols,
                          [joint_title(j) for j in joints], 230 * rows + 130, series=series, span_last=span_last)


def fig_momentum(result, series=None):
    """Drift of linear and angular momentum from t = 0 (absolute and relative to the run's peak scale)."""
    panels = [(1, 1, "linear_momentum_drift", "|P - P0| (N s)"), (1, 2, "angular_momentum_drift", "|L - L0| (N m s)"),
              (2, 1, "linear_momentum_drift_rel", "relative"), (2, 2, "angular_momentum_drift_rel", "relative")]
    return _panels_figure(result, "Momentum drift (log scale; exact zeros are not drawn)", panels, 2, 2,
                          ["linear momentum drift", "angular momentum drift (about the system CoM)",
                           "linear, relative to the peak momentum scale", "angular, relative to the peak momentum scale"],
                          640, log=True, series=series)


def difference_frames(result, series=None) -> dict[str, pd.DataFrame]:
    """Per engine (not the reference): t, stage, side, attitude difference (deg) and max |torque
    difference| (N m) from the reference at the common sample times (stage, t, side)."""
    series = series if series is not None else Series(result)
    if "reference" not in series.engines:
        return {}
    key = ["stage", "t_key", "side"]
    quat = ["base_qw", "base_qx", "base_qy", "base_qz"]
    taus = [TAU_PREFIX + j for j in joint_names(result, series.frame)]

    def frame(engine):
        cols = {c: series.values(engine, c) for c in ["stage", "t", "side"] + quat + taus}
        return pd.DataFrame(cols).assign(t_key=lambda d: d["t"].round(9))

    b = frame("reference").drop(columns="t")
    out = {}
    for engine in series.engines:
        if engine == "reference":
            continue
        m = frame(engine).merge(b, on=key, suffixes=("", "_ref"), sort=False)
        if m.empty:
            continue
        att = orientation_difference_deg(m[quat].to_numpy(dtype=float), m[[c + "_ref" for c in quat]].to_numpy(dtype=float))
        if taus:
            d = np.abs(m[taus].to_numpy(dtype=float) - m[[c + "_ref" for c in taus]].to_numpy(dtype=float))
            d = np.where(np.isfinite(d), d, -np.inf).max(axis=1)
            tau = np.where(np.isfinite(d), d, np.nan)
        else:
            tau = np.full(len(m), np.nan)
        out[engine] = pd.DataFrame({"t": m["t"].to_numpy(dtype=float), "stage": m["stage"].to_numpy(),
                                    "side": m["side"].to_numpy(), "attitude_diff_deg": att, "torque_diff_Nm": tau})
    return out


def fig_differences(result, series=None):
    """Each engine's difference from the reference over time: base attitude and joint torques."""
    diffs = difference_frames(result, series)
    if not diffs:
        return None
    styles = engine_styles(result.engines)
    grid = Grid(1, 2, ["base attitude difference from reference (deg)",
                       "max |joint torque difference| from reference (N m)"],
                "Difference from the reference (log scale; exact zeros are not drawn)", 440, shared_x=False)
    for engine, df in diffs.items():
        keep = boundary_indices(df["stage"].to_numpy(), df["side"].to_numpy())
        grid.line(1, 1, df["t"], _positive(df["attitude_diff_deg"]), engine, styles[engine], "attitude difference (deg)",
                  keep)
        grid.line(1, 2, df["t"], _positive(df["torque_diff_Nm"]), engine, styles[engine], "torque difference (N m)",
                  keep)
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
    """The figure as an HTML div plus its script (:func:`reports.plotlyjs.figure_div`)."""
    return str(plotlyjs.figure_div({"data": fig.get("data", []), "layout": fig.get("layout", {})}, div_id, PLOT_CONFIG))
