"""Derived quantities of the bench rows: ratios, scaling exponents, observed orders, the summary, the
stdout table.

* ``ratio_to_pinocchio``: a row's wall per simulated second over Pinocchio's median in the same
  (measure, case, dt);
* ``native_us_per_step`` / ``adapter_to_native`` on scaling rows: the engine's native cost on the same
  case and the row's cost per step over it (the cost of the adapter around the engine's own calls);
* scaling exponent: the log-log slope of the cost per step against N over the generated kinds
  (robots are not a family in N);
* observed order: the log-log slope of the error against the step above the reference's noise floor.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from harness.ops.bench.settings import GENERATED_KINDS, PIN

SUMMARY_COLUMNS = ["label", "engine", "options", "quantity", "case", "kind", "n_modules", "dt", "value", "detail"]
ORDER_FLOOR_REL = 1e-10  # errors below this fraction of the quantity's scale are at the reference's noise floor
OK = ("ok", "disagrees")


def add_ratios(df: pd.DataFrame) -> None:
    """ratio_to_pinocchio: wall per simulated second over Pinocchio's median in the same group."""
    if df.empty:
        return
    pin = df[(df["label"] == PIN) & (df["status"].isin(OK))]
    med = pin.groupby(["measure", "case", "dt"], dropna=False)["wall_per_sim_s"].median()
    vals = []
    for key, w in zip(zip(df["measure"], df["case"], df["dt"]), df["wall_per_sim_s"]):
        try:
            base = med.loc[key]
        except KeyError:
            base = np.nan
        vals.append(w / base if np.isfinite(base) and base > 0 else np.nan)
    df["ratio_to_pinocchio"] = vals


def add_native_ratios(df: pd.DataFrame) -> None:
    """Scaling rows get their case's native cost (``native_us_per_step``) and ``adapter_to_native``;
    native rows get the minimum over the scaling repeats of that ratio."""
    if df.empty:
        return
    nat = df[(df["measure"] == "native") & (df["status"] == "ok")].set_index(["label", "case"])["native_us_per_step"]
    sc = df["measure"] == "scaling"
    for i in df.index[sc]:
        base = nat.get((df.at[i, "label"], df.at[i, "case"]), np.nan)
        df.at[i, "native_us_per_step"] = base
        df.at[i, "adapter_to_native"] = df.at[i, "us_per_step"] / base if np.isfinite(base) and base > 0 else np.nan
    good = df[sc & df["status"].isin(OK)]
    best = good.groupby(["label", "case"])["us_per_step"].min()
    for i in df.index[(df["measure"] == "native") & (df["status"] == "ok")]:
        adapter = best.get((df.at[i, "label"], df.at[i, "case"]), np.nan)
        df.at[i, "adapter_to_native"] = adapter / df.at[i, "native_us_per_step"]


def scaling_exponent(ns, costs) -> float:
    ns, costs = np.asarray(ns, float), np.asarray(costs, float)
    ok = np.isfinite(costs) & (costs > 0)
    if ok.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(ns[ok]), np.log(costs[ok]), 1)[0])


def observed_order(dts, errs, scale: float) -> tuple[float, str]:
    """Least-squares log-log slope of error against step over the points above the noise floor.

    Points whose error is below ``ORDER_FLOOR_REL * scale`` are at the reference's accuracy (or
    round-off) and are left out; the slope uses the remaining points (at least two)."""
    dts, errs = np.asarray(dts, float), np.asarray(errs, float)
    floor = ORDER_FLOOR_REL * scale if np.isfinite(scale) and scale > 0 else 0.0
    ok = np.isfinite(errs) & (errs > floor) & (errs > 0)
    if ok.sum() < 2:
        return float("nan"), f"{int(ok.sum())} point(s) above the floor {floor:.2g}"
    used = ", ".join(f"{d * 1e3:g}" for d in sorted(dts[ok]))
    return float(np.polyfit(np.log(dts[ok]), np.log(errs[ok]), 1)[0]), f"steps {used} ms"


def summarize_bench(df: pd.DataFrame, refs: dict | None = None) -> pd.DataFrame:
    """Derived quantities: min/median costs, native costs, scaling exponents, convergence orders,
    mission split.  ``refs``: case -> (attitude excursion deg, peak torque) of the reference."""
    out = []
    if df.empty:
        return pd.DataFrame(columns=SUMMARY_COLUMNS)
    good = df[df["status"].isin(OK)]

    def add(label, quantity, value, case="", kind="", n=np.nan, dt=np.nan, detail=""):
        sub = df[df["label"] == label]
        eng = sub["engine"].iloc[0] if len(sub) else label
        opt = sub["options"].iloc[0] if len(sub) else ""
        out.append(dict(label=label, engine=eng, options=opt, quantity=quantity, case=case, kind=kind, n_modules=n,
                        dt=dt, value=value, detail=detail))

    sc = good[good["measure"] == "scaling"]
    for (label, kind, n, case), g in sc.groupby(["label", "kind", "n_modules", "case"], sort=False):
        add(label, "us_per_step_min", float(g["us_per_step"].min()), case, kind, n, detail=f"{len(g)} repeat(s)")
        add(label, "us_per_step_median", float(g["us_per_step"].median()), case, kind, n, detail=f"{len(g)} repeat(s)")
        add(label, "ratio_to_pinocchio_median", float(g["ratio_to_pinocchio"].median()), case, kind, n)
    nat = df[(df["measure"] == "native") & (df["status"] == "ok")]
    for _, r in nat.iterrows():
        add(r["label"], "native_us_per_step", float(r["native_us_per_step"]), r["case"], r["kind"], r["n_modules"],
            detail=f"minimum over repeats of {int(r['steps'])} native_step calls")
        add(r["label"], "adapter_to_native", float(r["adapter_to_native"]), r["case"], r["kind"], r["n_modules"],
            detail="us_per_step_min / native_us_per_step")
    for (label, kind), g in sc[sc["kind"].isin(GENERATED_KINDS)].groupby(["label", "kind"], sort=False):
        # the minimum over repeats: the cost least disturbed by other processes on a shared machine
        for quantity, cost in (("scaling_exponent", g.groupby("n_modules")["us_per_step"].min()),
                               ("scaling_exponent_median", g.groupby("n_modules")["us_per_step"].median())):
            if len(cost) < 2:
                continue
            p = scaling_exponent(cost.index, cost.values)
            detail = f"log-log fit over N = {', '.join(str(int(v)) for v in cost.index)}"
            if len(cost) >= 3:
                p_last = scaling_exponent(cost.index[-2:], cost.values[-2:])
                detail += f"; last pair N = {int(cost.index[-2])}->{int(cost.index[-1])}: {p_last:.2f}"
                add(label, quantity.replace("exponent", "exponent_last_pair"), p_last, kind=kind,
                    detail=f"N = {int(cost.index[-2])}->{int(cost.index[-1])}")
            add(label, quantity, p, kind=kind, detail=detail)
    acc = good[good["measure"] == "accuracy"]
    ref_scales = refs or {}
    for label, g in acc.groupby("label", sort=False):
        g = g[np.isfinite(g["dt"])]
        if len(g) < 2:
            continue
        case = g["case"].iloc[0]
        att_scale, _ = ref_scales.get(case, (np.nan, np.nan))
        p, detail = observed_order(g["dt"], g["attitude_error_deg"], att_scale)
        add(label, "observed_order_attitude", p, case, detail=detail)
        p, detail = observed_order(g["dt"], g["torque_error_rel"], 1.0)
        add(label, "observed_order_torque", p, case, detail=detail)
        add(label, "nominal_order", float(g["nominal_order"].iloc[0]), case)
    mi = df[df["measure"] == "mission"]
    for _, r in mi.iterrows():
        add(r["label"], "mission_wall_s", float(r["wall_s"]), r["case"], detail=r["status"])
        add(r["label"], "mission_load_s", float(r["load_s"]), r["case"])
        add(r["label"], "mission_harness_share", float(r["harness_share"]), r["case"])
    return pd.DataFrame(out, columns=SUMMARY_COLUMNS)


def summary_value(summary: pd.DataFrame, label: str, quantity: str, **kw) -> float:
    """One summary value (NaN when absent)."""
    s = summary[(summary["label"] == label) & (summary["quantity"] == quantity)]
    for k, v in kw.items():
        s = s[s[k] == v]
    return float(s["value"].iloc[0]) if len(s) else np.nan


def generated_ns(df: pd.DataFrame) -> list[int]:
    """Module counts of the generated scaling cases."""
    sc = df[(df["measure"] == "scaling") & df["kind"].isin(GENERATED_KINDS)]
    return sorted(int(n) for n in sc["n_modules"].unique())


def stdout_table(df: pd.DataFrame, summary: pd.DataFrame) -> str:
    """One line per engine: mission (wall, ratio, harness share), chain cost per step (minimum over
    repeats) and median ratio to Pinocchio at the smallest and largest N, the adapter-to-native
    ratio at the largest chain, scaling exponents (fit over all N / the last pair of N), observed and
    nominal order; then the robots' cost per step and ratio to Pinocchio, and the flagged runs."""
    labels = list(dict.fromkeys(df["label"]))
    ns = generated_ns(df)
    lo, hi = (ns[0], ns[-1]) if ns else (None, None)
    q = lambda label, quantity, **kw: summary_value(summary, label, quantity, **kw)  # noqa: E731

    lines = []
    if len(df[df["measure"] == "mission"]) or lo is not None or (df["measure"] == "accuracy").any():
        lines = _engine_lines(df, summary, labels, lo, hi)
    robots = list(dict.fromkeys(df[(df["measure"] == "scaling") & (df["kind"] == "robots")]["case"]))
    if robots:
        head = f"{'robots: us/step (x pin)':<24s}" + "".join(f" {c:>20s}" for c in robots)
        lines += (["", head] if lines else [head]) + ["-" * len(head)]
        for label in labels:
            cells = []
            for c in robots:
                us, ratio = q(label, "us_per_step_min", case=c), q(label, "ratio_to_pinocchio_median", case=c)
                cells.append(f" {_num(us, 12, '.0f')} ({_num(ratio, 5, '.2f')})")
            lines.append(f"{label:<24s}" + "".join(cells))
    flagged = df[~df["status"].isin(["ok"])]
    if len(flagged):
        lines.append("")
        lines.append("flagged runs:")
        keys = ["label", "measure", "status", "message"]
        for (label, measure, status, message), g in flagged.fillna({"message": ""}).groupby(keys, sort=False):
            cases = ", ".join(dict.fromkeys(g["case"]))
            lines.append(f"  {label} {measure} {cases}: {status}: {message}")
    return "\n".join(lines)


def _engine_lines(df: pd.DataFrame, summary: pd.DataFrame, labels: list, lo, hi) -> list[str]:
    q = lambda label, quantity, **kw: summary_value(summary, label, quantity, **kw)  # noqa: E731
    head = f"{'engine':<24s} {'mission s':>9s} {'x pin':>6s} {'harness':>7s}"
    if lo is not None:
        head += (f" {'chain' + str(lo) + ' us':>11s} {'x pin':>6s} {'chain' + str(hi) + ' us':>12s} {'x pin':>6s}"
                 f" {'x native':>8s} {'p chain/last':>12s} {'p tree/last':>12s}")
    head += f" {'order':>6s} {'nominal':>7s}"
    lines = [head, "-" * len(head)]
    mi = df[df["measure"] == "mission"]
    for label in labels:
        m = mi[mi["label"] == label]
        first = lambda col: m[col].iloc[0] if len(m) else np.nan  # noqa: E731
        line = (f"{label:<24s} {_num(first('wall_s'), 9, '.2f')} {_num(first('ratio_to_pinocchio'), 6, '.2f')} "
                f"{_num(100 * first('harness_share'), 6, '.0f')}%")
        if lo is not None:
            for n in (lo, hi):
                line += f" {_num(q(label, 'us_per_step_min', kind='chain', n_modules=n), 11 if n == lo else 12, '.0f')}"
                line += f" {_num(q(label, 'ratio_to_pinocchio_median', kind='chain', n_modules=n), 6, '.2f')}"
            line += f" {_num(q(label, 'adapter_to_native', kind='chain', n_modules=hi), 8, '.2f')}"
            for kind in GENERATED_KINDS:
                fit, last = q(label, "scaling_exponent", kind=kind), q(label, "scaling_exponent_last_pair", kind=kind)
                line += f" {_num(fit, 5, '.2f')}/{_num(last, 4, '.1f')}"
        line += f" {_num(q(label, 'observed_order_attitude'), 6, '.2f')} {_num(q(label, 'nominal_order'), 7, '.0f')}"
        lines.append(line)
    return lines


def _num(v, width, spec) -> str:
    return f"{v:>{width}{spec}}" if np.isfinite(v) else f"{'-':>{width}s}"
