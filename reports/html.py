"""The self-contained HTML report of a run (``DIR/index.html``).

:func:`render_report` builds one page from a :class:`harness.results.run_result.RunResult` (from
:func:`harness.api.run_scenario` or :func:`harness.results.run_result.read_result`): the engines' status, the
paper-claims table beside the scenario's assumptions, the agreement with the reference and between
every pair of engines against ``scenarios/tolerances.toml``, the paper's figures with every engine
overlaid, the docking events and the run's provenance.  Jinja2 templates in ``reports/templates/``
with autoescaping; plotly.js is embedded once, compressed (:mod:`reports.plotlyjs`; no network access
needed to view the page).  The mission's animation (:mod:`reports.animation`) draws the robot from
the engines' recorded body poses.  The figures' traces are thinned for
display (:mod:`reports.thinning`); the page says by how much.

A failed engine never hides the others: it is listed at the top, its completed stages are still
plotted, and a section whose construction fails shows its error instead of the whole page failing.
"""
from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import numpy as np
from jinja2 import Environment, FileSystemLoader, StrictUndefined
from markupsafe import Markup

from harness.results import compare
from harness.results.claims import claims_of, evaluate_claims
from reports import plots
from reports.plotlyjs import figure_div, plotly_script

TEMPLATES = Path(__file__).resolve().parent / "templates"


def fmt_number(v, digits: int = 6) -> str:
    """Numbers for tables: ``digits`` significant digits, '—' for missing/NaN, strings unchanged."""
    if v is None:
        return "—"
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v)).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "—" if math.isnan(v) else str(v)
        if float(v).is_integer() and abs(v) < 1e15:
            return str(int(v))
        return f"{float(v):.{digits}g}"
    return str(v)


@lru_cache(maxsize=1)
def _environment() -> Environment:
    env = Environment(loader=FileSystemLoader(str(TEMPLATES)), autoescape=True, undefined=StrictUndefined,
                      trim_blocks=True, lstrip_blocks=True)
    env.filters["num"] = fmt_number
    return env


def _harness_version() -> str:
    from importlib import metadata

    try:
        return metadata.version("msr-harness")
    except metadata.PackageNotFoundError:
        return "unknown"


# ----------------------------------------------------------------------------------------------


def _whole_rows(result) -> dict:
    df = result.summary
    rows = df[df["stage"].astype(str) == "all"]
    return {r["engine"]: r for _, r in rows.iterrows()}


def engines_context(result) -> tuple[list[dict], list[dict]]:
    whole = _whole_rows(result)
    info = result.info.get("engines", {})
    engines, failures = [], []
    for e in result.engines:
        r = whole.get(e)
        i = info.get(e, {})
        status, message = compare.engine_status(result, e)
        row = dict(engine=e, status=status, message=message, versions=i.get("versions") or {},
                   nominal_order=i.get("nominal_order"), torque_semantics=i.get("torque_semantics", ""),
                   wall_time_s=i.get("wall_time_s", r["wall_time_s"] if r is not None else None),
                   steps=i.get("steps", r["steps"] if r is not None else None))
        for col in ("max_base_attitude_deg", "final_base_rate_deg_s", "peak_abs_torque_Nm", "attitude_error_deg",
                    "torque_error_rel", "max_linear_momentum_drift_rel", "max_angular_momentum_drift_rel"):
            row[col] = float(r[col]) if r is not None and col in r.index else None
        engines.append(row)
        if status != "ok":
            df = result.summary
            done = df[(df["engine"] == e) & (df["stage"].astype(str) != "all") & (df["status"] == "ok")]["stage"]
            failures.append(dict(engine=e, status=status, message=message, stages_done=[str(s) for s in done]))
    return engines, failures


def claims_context(result) -> dict:
    claims = evaluate_claims(result)
    engines = list(dict.fromkeys(c["engine"] for c in claims))
    rows: dict[str, dict] = {}
    for c in claims:
        row = rows.setdefault(c["claim"], dict(claim=c["claim"], paper=c["bound"], cells={}))
        v = c["value"]
        row["cells"][c["engine"]] = dict(value=fmt_number(v, 4) if isinstance(v, (int, float)) else str(v),
                                         passed=bool(c["passed"]))
    out = []
    for row in rows.values():
        out.append(dict(claim=row["claim"], paper=row["paper"], cells=[row["cells"].get(e) for e in engines]))
    return dict(engines=engines, rows=out, source=claims_of(result).source)


def assumptions_context(result) -> dict:
    sc = result.info.get("scenario", {})
    masses = sc.get("module_mass_kg") or {}
    values = []
    if masses:
        distinct = sorted({round(float(m), 12) for m in masses.values()})
        mass = f"{fmt_number(distinct[0])} kg" if len(distinct) == 1 else ", ".join(f"m{k}: {fmt_number(v)} kg" for k, v in masses.items())
        values.append(("modules", f"{len(masses)} × {mass}"))
    if sc.get("module_edge_m") is not None:
        values.append(("module edge", f"{fmt_number(sc['module_edge_m'])} m"))
    if sc.get("platform_mass_kg") is not None:
        values.append(("platform mass", f"{fmt_number(sc['platform_mass_kg'])} kg"))
    if sc.get("platform_size_m") is not None:
        values.append(("platform size", " × ".join(fmt_number(x) for x in sc["platform_size_m"]) + " m"))
    if sc.get("platform_inertia_kg_m2") is not None:
        I = np.asarray(sc["platform_inertia_kg_m2"], dtype=float)
        if np.allclose(I, np.diag(np.diag(I))):
            values.append(("platform inertia", "diag(" + ", ".join(fmt_number(x) for x in np.diag(I)) + ") kg m²"))
        else:
            values.append(("platform inertia", "[" + "; ".join(" ".join(fmt_number(x) for x in r) for r in I) + "] kg m²"))
    if sc.get("duration_s") is not None:
        values.append(("mission duration", f"{fmt_number(sc['duration_s'])} s ({len(sc.get('stages', []))} stages)"))
    return dict(params=values, texts=sc.get("assumptions") or {})


def _load_tolerances(tolerances, result):
    if isinstance(tolerances, compare.Tolerances):
        return tolerances, None
    try:
        return compare.load_tolerances(tolerances, result=result), None
    except compare.ToleranceError as exc:
        return None, str(exc)


def tolerances_context(result, tol) -> dict:
    if tol is None:
        return {}
    return dict(path=str(tol.path), schema_version=tol.schema_version, dt=tol.dt, note=compare.dt_note(result, tol) or "",
                error=None)


def _cls(passed, has_tol=True) -> str:
    if not has_tol or passed is None:
        return "none"
    return "pass" if passed else "fail"


def reference_context(result, tol) -> dict:
    stages = sorted({str(s) for s in result.summary["stage"].astype(str) if s != "all"}, key=lambda s: (len(s), s))
    if tol is None:
        return dict(stages=stages, rows=[])
    table = compare.reference_comparison(result, tol)
    rows = []
    for (engine, metric), g in table.groupby(["engine", "metric"], sort=False):
        by_stage = {r.stage: r for r in g.itertuples(index=False)}
        cells = []
        for s in stages:
            r = by_stage.get(s)
            cells.append(None if r is None else dict(value=r.value, cls=_cls(r.passed), note=r.note))
        first = g.iloc[0]
        rows.append(dict(engine=engine, metric=metric, cells=cells, tol=float(first["tol"]), reason=first["reason"],
                         provisional=bool(first["provisional"])))
    return dict(stages=stages, rows=rows)


def matrix_context(result, tol) -> dict:
    m = compare.agreement_matrix(result, tol)
    metrics = list(dict.fromkeys(m["metric"]))
    pairs = list(dict.fromkeys(zip(m["engine_a"], m["engine_b"])))
    first = {}
    for r in m.itertuples(index=False):
        first.setdefault((r.engine_a, r.engine_b, r.metric), r)
    rows = []
    for a, b in pairs:
        cells = []
        for metric in metrics:
            r = first.get((a, b, metric))
            if r is None:
                cells.append(None)
                continue
            passed = r.passed
            cells.append(dict(diff=r.max_diff, stage=r.stage, tol=r.tol,
                              cls=_cls(None if passed is None or (isinstance(passed, float) and math.isnan(passed)) else bool(passed))))
        rows.append(dict(a=a, b=b, cells=cells))
    return dict(metrics=metrics, rows=rows)


def events_context(result) -> list[dict]:
    out = []
    for engine, info in result.info.get("engines", {}).items():
        for ev in info.get("events") or []:
            def jump(key):
                b, a = ev.get(f"{key}_before"), ev.get(f"{key}_after")
                if b is None or a is None:
                    return None
                return float(np.linalg.norm(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)))

            ke_b, ke_a = ev.get("kinetic_energy_before"), ev.get("kinetic_energy_after")
            out.append(dict(engine=engine, stage=ev.get("stage"), t=ev.get("t"),
                            text="; ".join(ev.get("events", [])), dP=jump("linear_momentum"), dL=jump("angular_momentum"),
                            dKE=(ke_a - ke_b) if ke_a is not None and ke_b is not None else None,
                            residual=ev.get("joint_rate_residual")))
    return out


def figures_context(result, errors: list) -> tuple[list[dict], dict]:
    """The figures' divs and their display thinning summed over the figures (see :func:`thinning_note`)."""
    out = []
    total = dict(max_points=plots.MAX_POINTS, traces=0, thinned=0, samples=0, drawn=0)
    try:
        series = plots.Series(result)
    except Exception as exc:
        errors.append(f"figures: {type(exc).__name__}: {exc}".splitlines()[0])
        return out, total
    for fid, make in plots.FIGURES:
        try:
            fig = make(result, series)
        except Exception as exc:  # one figure failing must not hide the others
            errors.append(f"figure {fid}: {type(exc).__name__}: {exc}".splitlines()[0])
            continue
        if fig is not None:
            for k in ("traces", "thinned", "samples", "drawn"):
                total[k] += fig.get("thinning", {}).get(k, 0)
            out.append(dict(id=fid, div=Markup(plots.figure_div(fig, f"plot-{fid}"))))
    return out, total


def thinning_note(total: dict) -> str:
    """One sentence for the page: how much the figures' traces were thinned for display."""
    if not total["traces"]:
        return ""
    if not total["thinned"]:
        return (f"Every trace is drawn with all its samples (a trace of more than {total['max_points']} samples "
                f"would be thinned for display; summary.csv and timeseries.csv always hold every sample).")
    share = 100.0 * total["drawn"] / total["samples"]
    return (f"Traces are thinned for display only: at most {total['max_points']} points per trace "
            f"({total['thinned']} of {total['traces']} traces thinned; {total['drawn']:,} of {total['samples']:,} "
            f"samples drawn, {share:.0f} %). Each time bucket keeps its minimum and maximum, so every peak is drawn "
            f"exactly, and stage boundaries and breakpoint samples are kept; summary.csv and timeseries.csv hold "
            f"every sample.")


def summary_context(result) -> dict:
    df = result.summary
    return dict(columns=list(df.columns), rows=[list(r) for r in df.itertuples(index=False)])


def animation_page_context(result) -> dict:
    """:func:`reports.animation.animation_context` with the figure's div (its script starts the animation)."""
    from reports.animation import animation_context

    ctx = animation_context(result)
    if ctx.get("available"):
        ctx["div"] = figure_div(ctx.pop("figure"), ctx["div_id"], plots.PLOT_CONFIG, height=640,
                                after="return window.msrAnimationStart(div);")
        ctx["data"] = Markup(ctx["data"])  # JSON with "</" escaped, read by the script as text
    return ctx


def render_report(result, tolerances=None, errors: list | None = None) -> str:
    """The report page of ``result`` as an HTML string.

    ``tolerances``: a :class:`harness.results.compare.Tolerances`, a path, or None for the project's
    ``scenarios/tolerances.toml``; a tolerance file that cannot be read is shown in the page.
    ``errors``: a list that receives one line per section or figure that could not be built (the
    page shows them in place of the section; the commands fail on them).
    """
    caller_errors, errors = errors, []

    def section(name, fn, default):
        try:
            return fn()
        except Exception as exc:  # a broken section is shown, never hides the rest of the page
            errors.append(f"{name}: {type(exc).__name__}: {exc}".splitlines()[0])
            return default

    info = result.info
    tol, tol_error = _load_tolerances(tolerances, result)
    engines, failures = section("engines", lambda: engines_context(result), ([], []))
    tol_ctx = section("tolerances", lambda: tolerances_context(result, tol), {}) if tol else {}
    if tol_error:
        tol_ctx = dict(error=tol_error)
    figures, thinning = figures_context(result, errors)
    ctx = dict(
        harness_version=_harness_version(),
        plotlyjs=plotly_script(),
        scenario=dict(name=info.get("scenario", {}).get("name", "run"), path=info.get("scenario", {}).get("path", ""),
                      hash=info.get("scenario", {}).get("hash", "")),
        created=info.get("created", ""),
        git_revision=info.get("git_revision", "unknown"),
        settings=info.get("settings", {}) | {"engines": info.get("settings", {}).get("engines", result.engines)},
        notes=info.get("notes", []),
        packages=info.get("packages", {}),
        machine=info.get("machine", {}),
        engines=engines,
        failures=failures,
        claims=section("paper claims", lambda: claims_context(result), dict(engines=[], rows=[])),
        assumptions=section("assumptions", lambda: assumptions_context(result), dict(params=[], texts={})),
        tolerances=dict(path="", schema_version="", dt=None, note="", error=None) | tol_ctx,
        ref_table=section("reference table", lambda: reference_context(result, tol), dict(stages=[], rows=[])),
        matrix=section("agreement matrix", lambda: matrix_context(result, tol), dict(metrics=[], rows=[])),
        figures=figures,
        animation=section("animation", lambda: animation_page_context(result),
                          dict(available=False, reason="the animation could not be built (see above)")),
        thinning_note=thinning_note(thinning),
        com_label=section("com", lambda: plots.com_columns(result.timeseries)[0], ""),
        events=section("events", lambda: events_context(result), []),
        summary=section("summary", lambda: summary_context(result), dict(columns=[], rows=[])),
    )
    ctx["section_errors"] = errors
    if caller_errors is not None:
        caller_errors.extend(errors)
    return _environment().get_template("report.html.j2").render(**ctx)
