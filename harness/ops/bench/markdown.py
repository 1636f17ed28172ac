"""The bench's results as Markdown tables (``msr-harness bench --markdown``), for docs/benchmarks.md.

One dated section: a ``##`` heading (date, quick or full run), the settings, then ``###`` tables: the
mission's time split per engine; per scaling kind the cost per step and ratio to Pinocchio per case,
and the native cost and the adapter's ratio to it; the observed orders; the scaling exponents.  Every
table is headed by the line of :func:`provenance_line`: date, git commit, machine (cores, CPU
model) and the load average at the start and end of the bench.  Every number comes from the bench's
own DataFrames (``bench.csv``, ``bench_summary.csv``), printed to 4 significant digits (ratios to 2
decimals).
"""
from __future__ import annotations

import datetime as _dt
import platform

import numpy as np
import pandas as pd

from harness.ops.bench.analysis import OK, summary_value
from harness.ops.bench.settings import MEASURES


def cpu_model() -> str:
    """The CPU model from /proc/cpuinfo (``model name``), else what :mod:`platform` knows."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Model", "Processor") and value.strip():
                    return " ".join(value.split())
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def _date(info: dict) -> str:
    started = info.get("started")
    try:
        t = _dt.datetime.fromisoformat(started)
    except (TypeError, ValueError):
        return "unknown date"
    return t.astimezone(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def commit(info: dict) -> str:
    rev = str(info.get("git_revision", "unknown"))
    sha, dirty = rev.removesuffix("-dirty"), rev.endswith("-dirty")
    return (sha[:12] if sha != "unknown" else sha) + (" (uncommitted changes)" if dirty else "")


def provenance_line(info: dict) -> str:
    """Date, commit, machine and load averages of a bench (one Markdown line)."""
    la0 = info.get("load_average_start", [np.nan])[0]
    la1 = info.get("load_average_end", [np.nan])[0]
    run = "quick run" if info.get("settings", {}).get("quick") else "full run"
    return (f"*{_date(info)} · commit `{commit(info)}` · {info.get('cpu_count', '?')} cores, "
            f"{info.get('cpu_model') or cpu_model()} · load average {_num(la0, 3)} at start, {_num(la1, 3)} at end · "
            f"{run}*")


def _num(v, digits: int = 4) -> str:
    """A number to ``digits`` significant digits (whole numbers of that many digits or more as
    integers); '–' for NaN."""
    try:
        v = float(v)
    except (TypeError, ValueError):
        return "–"
    if not np.isfinite(v):
        return "–"
    if abs(v) >= 10 ** digits:
        return f"{v:.0f}"
    return f"{v:.{digits}g}"


def _ratio(v) -> str:
    return f"{float(v):.2f}" if v is not None and np.isfinite(v) else "–"


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _table(headers, rows) -> list[str]:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]
    return lines


def _status(g: pd.DataFrame) -> str:
    bad = sorted(set(g["status"]) - {"ok"})
    return "ok" if not bad else ", ".join(bad)


def mission_table(df: pd.DataFrame, info: dict) -> list[str]:
    mi = df[df["measure"] == "mission"]
    if mi.empty:
        return []
    m = info.get("mission", {})
    rows = [[r["label"], r["status"], _num(r["wall_s"]), _ratio(r["ratio_to_pinocchio"]), _num(r["load_s"]),
             _num(r["step_s"]), _num(r["engine_sampling_s"]), _num(r["harness_s"]),
             _num(100 * r["harness_share"], 3) + ("%" if np.isfinite(r["harness_share"]) else ""), _num(r["steps"], 9)]
            for _, r in mi.iterrows()]
    return ["### Mission: time split per engine", "", provenance_line(info), "",
            f"`{m.get('name', mi['case'].iloc[0])}`: {_num(m.get('duration_s'))} s simulated at dt "
            f"{_num(1e3 * m.get('dt', np.nan))} ms through `run_engine` (100 Hz samples, metrics, torques, docking "
            f"events), the engine's calls timed inside it. Seconds: wall = load + step + engine sampling (state, body "
            f"states, torques at the samples) + harness (the rest); harness share = harness / wall. The plan was "
            f"compiled once in {_num(m.get('compile_s'))} s and its time grids made once in "
            f"{_num(m.get('grids_s'))} s before the engines ran (in no engine's time; `run` does the same once "
            f"for all its engines).", "",
            *_table(["engine", "status", "wall s", "x pinocchio", "load s", "step s", "engine sampling s", "harness s",
                     "harness share", "steps"], rows), ""]


def _engines(df: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(df["label"]))


def _not_measured(rows: pd.DataFrame) -> list[str]:
    """One line per engine and reason of the rows that gave no number."""
    bad = rows[~rows["status"].isin(OK)].fillna({"message": ""})
    out = []
    for (label, status, message), g in bad.groupby(["label", "status", "message"], sort=False):
        cases = list(dict.fromkeys(g["case"]))
        every = len(cases) == rows["case"].nunique() and len(cases) > 1
        out.append(f"- `{label}` ({'every case' if every else ', '.join(cases)}): {status}: {message}")
    return (["Not measured:", "", *out, ""]) if out else []


def _kinds(rows: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(rows["kind"]))


def cost_table(df: pd.DataFrame, summary: pd.DataFrame, info: dict) -> list[str]:
    """Per scaling kind: engines by rows, per case the minimum cost per step and the median ratio to
    Pinocchio."""
    sc = df[df["measure"] == "scaling"]
    if sc.empty:
        return []
    dt = sc["dt"].iloc[0]
    lines = []
    for kind in _kinds(sc):
        part = sc[sc["kind"] == kind]
        cases = list(dict.fromkeys(part["case"]))
        headers = ["engine"]
        for c in cases:
            headers += [f"{c} us/step", f"{c} x pin"]
        rows = []
        for label in _engines(part):
            row = [label]
            for c in cases:
                row += [_num(summary_value(summary, label, "us_per_step_min", case=c)),
                        _ratio(summary_value(summary, label, "ratio_to_pinocchio_median", case=c))]
            rows.append(row)
        bodies = ", ".join(f"{c} {int(part[part['case'] == c]['n_bodies'].iloc[0])}" for c in cases)
        lines += [f"### Cost per step and ratio to Pinocchio: {kind}", "", provenance_line(info), "",
                  f"Timed stepping (the engine's `step`/`advance` calls inside `run_engine`) at dt {_num(dt * 1e3)} ms, "
                  f"microseconds per step, minimum over the repeats; x pin: median over the repeats of the wall "
                  f"per simulated second over Pinocchio's in the same case. Bodies: {bodies}.", "",
                  *_table(headers, rows), "", *_not_measured(part)]
    return lines


NATIVE_NOTE = ("Native: the engine's own calls of one step (`native_step`) with no harness around them, timed over "
               "consecutive steps after a few steps through the adapter, minimum over repeats (microseconds per step). "
               "Adapter / native: the adapter's cost per step inside `run_engine` (minimum over repeats) over the "
               "native cost.")


def native_table(df: pd.DataFrame, info: dict) -> list[str]:
    """Per scaling kind with a native measurement: engines by rows, per case the native cost per step
    and the adapter's ratio; then the engines that gave none (once, with their reasons)."""
    nat = df[df["measure"] == "native"]
    if nat.empty:
        return []
    title = "### Native cost per step and the adapter's ratio to it"
    lines = []
    for kind in _kinds(nat):
        part = nat[nat["kind"] == kind]
        if not (part["status"] == "ok").any():
            continue
        cases = list(dict.fromkeys(part["case"]))
        headers = ["engine"]
        for c in cases:
            headers += [f"{c} native us/step", f"{c} adapter/native"]
        rows = []
        for label in _engines(part):
            row = [label]
            for c in cases:
                r = part[(part["label"] == label) & (part["case"] == c)]
                if not len(r):
                    row += ["–", "–"]
                elif r["status"].iloc[0] != "ok":
                    row += [r["status"].iloc[0], "–"]
                else:
                    row += [_num(r["native_us_per_step"].iloc[0]), _ratio(r["adapter_to_native"].iloc[0])]
            rows.append(row)
        lines += [f"{title}: {kind}", "", provenance_line(info), "", NATIVE_NOTE, "", *_table(headers, rows), ""]
    if not lines:
        lines = [title, "", provenance_line(info), "", NATIVE_NOTE, "", "No engine of this run measured a native step.", ""]
    return lines + _not_measured(nat)


def order_table(summary: pd.DataFrame, info: dict) -> list[str]:
    s = summary[summary["quantity"].isin(["observed_order_attitude", "observed_order_torque", "nominal_order"])]
    if s.empty:
        return []
    rows = []
    for label in dict.fromkeys(s["label"]):
        g = s[s["label"] == label].set_index("quantity")
        get = lambda q: (g.loc[q, "value"], g.loc[q, "detail"]) if q in g.index else (np.nan, "")  # noqa: E731
        (pa, da), (pt, dq), (nom, _) = get("observed_order_attitude"), get("observed_order_torque"), get("nominal_order")
        rows.append([label, _ratio(pa), da, _ratio(pt), dq, _num(nom)])
    case = s["case"].iloc[0]
    return ["### Observed orders", "", provenance_line(info), "",
            f"`{case}`: log-log slope of the final base attitude error (and of the torque error) against the time "
            "step, over the steps whose error is above the reference's noise floor.", "",
            *_table(["engine", "order (attitude)", "points used", "order (torque)", "points used", "nominal order"], rows),
            ""]


def exponent_table(summary: pd.DataFrame, info: dict) -> list[str]:
    s = summary[summary["quantity"] == "scaling_exponent"]
    if s.empty:
        return []
    kinds = list(dict.fromkeys(s["kind"]))
    headers = ["engine"]
    for kind in kinds:
        headers += [f"{kind} exponent", f"{kind} last pair"]
    rows = []
    for label in dict.fromkeys(s["label"]):
        row = [label]
        for kind in kinds:
            row += [_ratio(summary_value(summary, label, "scaling_exponent", kind=kind)),
                    _ratio(summary_value(summary, label, "scaling_exponent_last_pair", kind=kind))]
        rows.append(row)
    fit = s["detail"].iloc[0].split(";")[0]
    return ["### Scaling exponents", "", provenance_line(info), "",
            f"Log-log slope of the minimum cost per step against the module count N ({fit}); last pair: between the "
            "two largest N (the asymptotic growth; needs three N or more).", "", *_table(headers, rows), ""]


def bench_markdown(df: pd.DataFrame, summary: pd.DataFrame, info: dict) -> str:
    """One dated Markdown section of a bench's results (see the module docstring)."""
    s = info.get("settings", {})
    quick = bool(s.get("quick"))
    measures = tuple(s.get("measures", MEASURES))
    subset = set(measures) != set(MEASURES)
    title = f"## {_date(info)}: {'quick' if quick else 'full'} bench" + (f" ({', '.join(measures)})" if subset else "")
    what = ("A quick run (`msr-harness bench --quick`, the CI smoke test): short horizons and one repeat, so the "
            "times are indicative only; the full bench measures longer horizons, more N and repeats."
            if quick else "A full run (`msr-harness bench`).")
    if subset:
        what += f" Measures: {', '.join(measures)} only (`--measures {','.join(measures)}`)."
    ns = ", ".join(str(n) for n in s.get("ns", ()))
    cases = (f" Scaling cases: {', '.join(s.get('kinds', ()))} (N = {ns}; robots {', '.join(s.get('robots', ()))}), "
             f"{_num(s.get('scaling_horizon'))} s at dt {_num(1e3 * s.get('scaling_dt', np.nan))} ms, "
             f"{s.get('repeats', '?')} repeat(s);") if set(measures) & {"scaling", "native"} else ""
    lines = [title, "", what, "",
             f"Engines: {', '.join(f'`{e}`' for e in info.get('engines', []))}.{cases} bench wall time "
             f"{_num(info.get('bench_wall_s'), 3)} s.", ""]
    lines += mission_table(df, info)
    lines += cost_table(df, summary, info)
    lines += native_table(df, info)
    lines += order_table(summary, info)
    lines += exponent_table(summary, info)
    return "\n".join(lines).rstrip() + "\n"
