"""``msr-harness nightly``, ``history`` and ``sweep``: scheduled runs into a history database, the
trend report, and parameter sweeps on Dask.

Nightly config (TOML; input paths -- scenarios, tolerances -- relative to the config file's directory,
output paths -- output_root, history -- relative to the working directory)::

    [nightly]
    scenarios = ["paper_mission.toml"]     # scenario files
    engines = "core"                       # 'core', 'all' or a list of engine specs (adapters.registry grammar)
    dt = 0.001                             # optional; default: each scenario's own dt
    output_root = "out/nightly"            # each run writes <output_root>/<run_id>/<scenario>/
    history = "out/nightly/history.sqlite" # file path, sqlite:///FILE or postgresql://...
    timeout_s = 3600                       # wall-time limit per engine run (s)
    label = "nightly"                      # free text stored with the run
    tolerances = "tolerances.toml"         # optional; default: beside each scenario, else the shipped file
    report = true                          # write each scenario's index.html (false: data files only)
    [nightly.timeouts]                     # optional per-engine limits (s)
    rw = 7200
    [nightly.engine_options.pinocchio]     # optional options passed to an engine's constructor

Each engine runs in its own child process (:mod:`harness.ops.isolation`); a crash, hang or NaN is that
engine's status and message, the others' rows are kept.  The run's report directory is written
under a hidden staging name and renamed into place when complete; its rows go into the history in
one transaction (all or nothing); then ``<output_root>/history.html`` is rebuilt.  The environment
variable ``MSR_HISTORY_URL`` overrides the config's history URL (``--history`` overrides both).
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from adapters.registry import parse_engine_list, with_options
from harness.errors import ScenarioError, UsageError, is_file
from harness.outputs import check_output_dir, check_output_file
from harness.resources import NIGHTLY_CONFIG, scenario_path, shipped


def default_config() -> Path:
    """scenarios/nightly.toml of the source tree, else of the current directory (non-editable installs)."""
    return shipped(NIGHTLY_CONFIG)

STAGING_PREFIX = ".staging-"
#: a nightly exits 1 when an engine did not finish or one of its steps is failing
#: (:attr:`harness.ops.history.StepGroup.failing`: beyond tolerance, beyond noise except timing, status
#: change, non-determinism; a checksum change that comes with a changed input is reported only)


class ConfigError(ScenarioError):
    """A bad nightly config: ``FILE: field: what is wrong`` (exit code 2)."""


@dataclass
class NightlyConfig:
    path: Path
    scenarios: list[Path]
    engines: list  # adapters.registry.EngineSpec
    dt: float | None
    output_root: Path
    history: str
    timeouts: dict = field(default_factory=dict)  # engine or "default" -> s
    engine_options: dict = field(default_factory=dict)
    label: str = ""
    tolerances: Path | None = None
    report: bool = True

    def as_dict(self) -> dict:
        return {"path": str(self.path), "scenarios": [str(p) for p in self.scenarios], "engines": [str(s) for s in self.engines],
                "dt": self.dt, "output_root": str(self.output_root), "timeouts_s": self.timeouts,
                "engine_options": self.engine_options, "label": self.label,
                "tolerances": str(self.tolerances) if self.tolerances else None, "report": self.report}


def _resolve(base: Path, p: str, where=None, field_name: str = "") -> Path:
    try:
        q = Path(p).expanduser()
    except RuntimeError:  # ~user with no such user
        raise ConfigError(where, field_name, f"{p}: no such home directory") from None
    return q if q.is_absolute() else (base / q)


def _history_location(base: Path, s: str, where=None) -> str:
    return s if "://" in s or s.startswith("sqlite:") else str(_resolve(base, s, where, "nightly.history").resolve())


def load_config(path) -> NightlyConfig:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(path, "file", f"cannot read: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(path, "toml", f"malformed TOML: {exc}") from None
    if set(data) - {"nightly"}:
        raise ConfigError(path, sorted(set(data) - {"nightly"})[0], "unknown table (expected [nightly])")
    n = data.get("nightly")
    if not isinstance(n, dict):
        raise ConfigError(path, "nightly", "missing [nightly] table")
    known = {"scenarios", "engines", "dt", "output_root", "history", "timeout_s", "timeouts", "engine_options",
             "label", "tolerances", "report"}
    for k in n:
        if k not in known:
            raise ConfigError(path, f"nightly.{k}", "unknown field")
    base = path.resolve().parent

    def fail(k, msg):
        raise ConfigError(path, f"nightly.{k}", msg)

    scen = n.get("scenarios")
    if not isinstance(scen, list) or not scen or not all(isinstance(s, str) for s in scen):
        fail("scenarios", "expected a non-empty list of scenario file paths")
    # a path relative to the config file, or else a shipped scenario by name ("paper_mission")
    scenarios = [_resolve(base, s, path, f"nightly.scenarios[{i}]") for i, s in enumerate(scen)]
    scenarios = [p if is_file(p) else scenario_path(s) for p, s in zip(scenarios, scen)]
    for i, s in enumerate(scenarios):
        if not is_file(s):
            fail(f"scenarios[{i}]", f"{s}: no such file, nor a shipped scenario of that name")
    engines = n.get("engines", "core")
    if isinstance(engines, list) and not all(isinstance(e, str) for e in engines):
        fail("engines", "expected 'core', 'all' or a list of engine specs")
    if not isinstance(engines, (str, list)):
        fail("engines", "expected 'core', 'all' or a list of engine specs")
    specs, _ = parse_engine_list(engines, where=path, field="nightly.engines")
    names = [s.label for s in specs]
    dt = n.get("dt")
    if dt is not None and (isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0):
        fail("dt", f"must be a positive number, got {dt!r}")
    out = n.get("output_root", "out/nightly")
    if not isinstance(out, str):
        fail("output_root", "expected a path")
    hist = n.get("history", str(Path(out) / "history.sqlite"))
    if not isinstance(hist, str):
        fail("history", "expected a file path or a postgresql:// URL")
    timeouts = {}
    t = n.get("timeout_s")
    if t is not None:
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not t > 0:
            fail("timeout_s", f"must be a positive number of seconds, got {t!r}")
        timeouts["default"] = float(t)
    per = n.get("timeouts", {})
    if not isinstance(per, dict):
        fail("timeouts", "expected a table engine -> seconds")
    for k, v in per.items():
        if k not in names:
            fail(f"timeouts.{k}", "not one of the configured engines")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            fail(f"timeouts.{k}", f"must be a positive number of seconds, got {v!r}")
        timeouts[k] = float(v)
    opts = n.get("engine_options", {})
    if not isinstance(opts, dict) or not all(isinstance(v, dict) for v in opts.values()):
        fail("engine_options", "expected tables [nightly.engine_options.<engine>]")
    for k in opts:
        if k not in names:
            fail(f"engine_options.{k}", "not one of the configured engines")
    with_options(specs, opts, where=path, field="nightly.engine_options")  # unknown options end here
    label = n.get("label", "")
    if not isinstance(label, str):
        fail("label", "expected a string")
    tol = n.get("tolerances")
    if tol is not None and not isinstance(tol, str):
        fail("tolerances", "expected a path")
    tol_path = _resolve(base, tol, path, "nightly.tolerances") if tol else None
    report = n.get("report", True)
    if not isinstance(report, bool):
        fail("report", f"expected true or false, got {report!r}")
    if tol_path is not None and not is_file(tol_path):
        fail("tolerances", f"{tol_path}: no such file")
    return NightlyConfig(path=path.resolve(), scenarios=scenarios, engines=specs, dt=float(dt) if dt else None,
                         output_root=_resolve(Path.cwd(), out, path, "nightly.output_root"),
                         history=_history_location(Path.cwd(), hist, path),
                         timeouts=timeouts,
                         engine_options=opts, label=label, tolerances=tol_path,
                         report=report)


# ----------------------------------------------------------------------------------------------


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_staging(root: Path) -> list[Path]:
    """Remove staging directories left by nightlies that were killed (their pid is gone)."""
    removed = []
    if not root.is_dir():
        return removed
    for d in root.glob(STAGING_PREFIX + "*"):
        try:
            pid = int((d / "pid").read_text().strip())
        except (OSError, ValueError):
            pid = None
        if pid is None or not _pid_alive(pid):
            shutil.rmtree(d, ignore_errors=True)
            removed.append(d)
    return removed


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _update_latest(root: Path, run_id: str) -> None:
    link = root / "latest"
    tmp = root / f".latest.{os.getpid()}"
    try:
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        os.symlink(run_id, tmp)
        os.replace(tmp, link)
    except OSError:
        pass


@dataclass
class NightlyResult:
    run_id: str
    report_dir: Path
    results: dict  # scenario name -> RunResult
    steps: list  # history steps detected in this run
    history_html: Path | None
    exit_code: int


def run_nightly(config: NightlyConfig, history_url: str | None = None, log=print) -> NightlyResult:
    """Run every scenario on every engine (isolated), write the report dir and append the history."""
    from harness.mission.plan import compile_mission
    from harness.ops.history import History, ScenarioRecord, new_run_id, timeseries_checksum
    from harness.results.steps import find_steps, group_steps
    from harness.ops.isolation import run_plan_isolated
    from harness.ops.run_engines import engine_steps
    from harness.ops.rundir import run_files
    from harness.results.assemble import assemble_result
    from harness.results.provenance import git_revision, machine, package_versions

    url = history_url or os.environ.get("MSR_HISTORY_URL") or config.history
    # validate everything before the long part: scenarios, names, the database
    plans = [compile_mission(p) for p in config.scenarios]
    names = [p.name for p in plans]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ConfigError(config.path, "nightly.scenarios", f"two scenarios named {sorted(dup)[0]!r}")
    root = config.output_root
    check_output_dir(root, "nightly.output_root")
    if not str(url).startswith(("postgresql", "postgres")):
        local = str(url)[len("sqlite:///"):] if str(url).startswith("sqlite:///") else str(url)
        check_output_file(local, "nightly.history")
    history = History(url)
    root.mkdir(parents=True, exist_ok=True)
    for d in clean_stale_staging(root):
        log(f"note: removed {d} left by a nightly that did not finish")
    started = _dt.datetime.now(_dt.timezone.utc)
    started_iso = started.isoformat(timespec="seconds")
    run_id = new_run_id(started)
    staging = root / f"{STAGING_PREFIX}{run_id}"
    staging.mkdir()
    (staging / "pid").write_text(str(os.getpid()))
    final = root / run_id
    log(f"nightly {run_id}: {len(plans)} scenario(s) x {len(config.engines)} engine(s) -> {final}")
    packages = package_versions()
    log(f"packages: {packages_line(packages, history.runs())}")
    results, records = {}, []
    try:
        for plan in plans:
            def done(run, _name=plan.name):
                status = run.status if run.status == "ok" else f"{run.status}: {run.message}"
                log(f"  {_name} / {run.engine:<10s} {status} ({run.wall_time_s:.1f} s)")

            specs = _with_config_options(config)
            dt, own = engine_steps(plan, specs, config.dt)
            runs = run_plan_isolated(plan, specs, dt=config.dt, timeouts=config.timeouts, on_engine_done=done)
            settings = {"isolation": "one child process per engine", "timeouts_s": config.timeouts}
            if own:
                settings["engine_dt"] = own
            result = assemble_result(plan, runs, dt, None, (), settings)
            checksums = {r.engine: timeseries_checksum(r.frame()) for r in runs}
            result.info["nightly"] = {"run_id": run_id, "label": config.label, "checksums": checksums,
                                      "config": config.as_dict(), "history": _redacted(url)}
            out_dir = final / plan.name
            result.out_dir = out_dir
            notes: list = []
            if config.tolerances is None:
                from reports.cli import warn_unreadable_tolerances

                warn_unreadable_tolerances(result)
            files = run_files(result, report=config.report, tolerances=config.tolerances, notes=notes)
            for note in notes:
                log(f"note: {plan.name}: {note}")
            sdir = staging / plan.name
            sdir.mkdir()
            for fname, data in files.items():
                (sdir / fname).write_bytes(data)
            summary, info = result.summary, result.info
            results[plan.name] = result
            records.append(ScenarioRecord(
                scenario=plan.name, scenario_hash=plan.checksum, scenario_path=str(plan.path),
                dt=float(info["settings"]["dt"]), summary=summary, report_dir=str(out_dir),
                engines=[dict(engine=r.engine, status=r.status, message=r.message, versions=r.versions,
                              options=r.options, checksum=checksums[r.engine],
                              n_rows=r.n_rows, wall_time_s=r.wall_time_s) for r in runs]))
        (staging / "pid").unlink()
        manifest = {"run_id": run_id, "started_at": started_iso, "scenarios": list(results), "config": config.as_dict(),
                    "git_revision": git_revision()}
        (staging / "nightly.json").write_text(json.dumps(manifest, indent=2, default=str))
        os.rename(staging, final)  # the report directory appears complete or not at all
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    _update_latest(root, run_id)
    history.append_run(run_id, started_iso, git_revision(), packages, machine(), config.as_dict(), records,
                       label=config.label)
    tolerances = "default"
    if config.tolerances:
        from harness.results.compare import load_tolerances

        tolerances = load_tolerances(config.tolerances)
    frames = history.frames()
    steps = find_steps(frames=frames, tolerances=tolerances)
    html_path = root / "history.html"
    try:
        from reports.history_html import render_history

        _atomic_write(html_path, render_history(*frames[:3], steps, title=f"msr-harness history ({_redacted(url)})").encode())
    except Exception as exc:
        log(f"note: history page not written: {type(exc).__name__}: {exc}".splitlines()[0])
        html_path = None
    history.close()
    mine = [s for s in steps if s.run_id == run_id]
    code = 0
    for name, r in results.items():
        bad = r.summary[(r.summary["stage"] == "all") & (r.summary["status"] != "ok")]
        if len(bad):
            code = 1
        if r.info.get("report_errors"):
            log(f"error: {name}: report: {'; '.join(r.info['report_errors'])}")
            code = 1
    for g in group_steps(mine):
        log(f"{'REGRESSION' if g.failing else 'accepted' if g.accepted else 'change'}: {g.scenario} / {g.engine} since run {g.prev_run_id} "
            f"[{'; '.join(g.changes) or 'no recorded input changed'}]")
        for line in g.headline()[:8]:
            log(f"    {line}")
        if g.failing:
            code = 1
    log(f"wrote {final} and {len(records)} scenario(s) to the history {_redacted(url)}"
        + (f"; trend report {html_path}" if html_path else ""))
    return NightlyResult(run_id, final, results, mine, html_path, code)


def packages_line(packages: dict, runs) -> str:
    """The packages that differ from the lock and those that changed since the history's last run
    (``runs``: :meth:`History.runs`, oldest first)."""
    from harness.results.lockfile import changed_packages, compare_with_lock
    from harness.results.provenance import PACKAGES

    text = compare_with_lock().line()
    if len(runs) == 0:
        return text + "; no previous run in the history"
    last = runs.iloc[-1]
    changed = changed_packages(last["packages"] or {}, packages, always=PACKAGES)
    since = ", ".join(f"{p} {a or 'absent'} -> {b or 'absent'}" for p, (a, b) in changed.items()) or "none changed"
    return f"{text}; since run {last['run_id']}: {since}"


def _with_config_options(config) -> list:
    """The config's engine specs with its ``engine_options`` added."""
    return with_options(config.engines, config.engine_options)


def _redacted(url: str) -> str:
    from harness.ops.history import redact

    return redact(url)


# ---------------------------------------------------------------------------------------------- CLI


def cmd_nightly(args) -> int:
    from harness.ops.history import HistoryError

    config = load_config(args.config or default_config())
    if args.engines:
        config.engines = parse_engine_list(args.engines)[0]
    if args.out:
        config.output_root = Path(args.out)
    check_output_dir(config.output_root, "--out" if args.out else "nightly.output_root")
    try:
        res = run_nightly(config, history_url=args.history)
    except HistoryError as exc:
        raise UsageError(str(exc)) from None
    return res.exit_code


def _history_url(args) -> str:
    url = args.db or os.environ.get("MSR_HISTORY_URL")
    if url is None:
        url = load_config(args.config or default_config()).history
    if not str(url).startswith(("postgresql", "postgres", "sqlite:")) and not is_file(url):
        raise UsageError(f"{url}: no history database here (run msr-harness nightly first, or pass --db)")
    return url


def cmd_accept(args) -> int:
    from harness.ops.history import History, HistoryError

    url = _history_url(args)
    try:
        with History(url, create=True) as h:
            h.accept(args.run_id, args.scenario or "", args.engine or "", args.note or "")
    except HistoryError as exc:
        raise UsageError(str(exc)) from None
    what = " / ".join(x for x in (args.scenario, args.engine) if x) or "every scenario and engine"
    print(f"accepted run {args.run_id} ({what}) as the new baseline in {_redacted(url)}")
    return 0


def cmd_history(args) -> int:
    from harness.ops.history import History, HistoryError
    from harness.results.steps import find_steps, group_steps

    if args.action == "accept":
        if not args.run_id:
            raise UsageError("history accept: give the RUN_ID to accept (see the run ids in history.html)")
        return cmd_accept(args)
    if args.run_id:
        raise UsageError(f"history: unexpected argument {args.run_id!r} (did you mean 'history accept RUN_ID'?)")
    url = args.db or os.environ.get("MSR_HISTORY_URL")
    out = Path(args.out) if args.out else None
    if url is None or out is None:
        cfg = load_config(args.config or default_config())
        url = url or cfg.history
        out = out or cfg.output_root / "history.html"
    since = None
    if args.since:
        try:
            since = _dt.date.fromisoformat(args.since).isoformat()
        except ValueError:
            raise UsageError(f"--since: expected a date YYYY-MM-DD, got {args.since!r}") from None
    if not str(url).startswith(("postgresql", "postgres", "sqlite:")) and not is_file(url):
        raise UsageError(f"{url}: no history database here (run msr-harness nightly first, or pass --db)")
    check_output_file(out, "--out")
    try:
        with History(url, create=False) as h:
            frames = h.frames(since)
    except HistoryError as exc:
        raise UsageError(str(exc)) from None
    except Exception as exc:
        raise UsageError(f"{_redacted(url)}: cannot read the history: {type(exc).__name__}: {exc}".splitlines()[0]) from None
    steps = find_steps(frames=frames)
    from reports.history_html import render_history

    _atomic_write(out, render_history(*frames[:3], steps, title=f"msr-harness history ({_redacted(url)})").encode())
    runs = frames[0]
    print(f"wrote {out}: {len(runs)} run(s)" + (f" since {since}" if since else "") + f", {len(steps)} step(s)")
    for g in group_steps(steps):
        print(f"  {g.started_at[:19]} {g.scenario} / {g.engine} ({', '.join(g.kinds)}) in run {g.run_id} "
              f"[{'; '.join(g.changes) or 'no recorded input changed'}]")
        for line in g.headline()[:8]:
            print(f"      {line}")
    return 0


def register(subparsers) -> None:
    n = subparsers.add_parser("nightly", help="run the configured scenarios and engines (each engine isolated), "
                                              "write the day's report and append the history database")
    n.add_argument("--config", default=None, help="nightly TOML config (default: scenarios/nightly.toml)")
    n.add_argument("--engines", default=None, help="override the config's engines (comma list, 'core' or 'all')")
    n.add_argument("--out", default=None, help="override the config's output_root")
    n.add_argument("--history", default=None, help="override the history database (file path or postgresql:// URL)")
    n.set_defaults(func=cmd_nightly)
    h = subparsers.add_parser("history", help="trend report of the history database (HTML, engines overlaid, "
                                              "regressions marked); 'history accept RUN_ID' records an intended "
                                              "change as the new baseline")
    h.add_argument("action", nargs="?", choices=["accept"], help="accept: record RUN_ID as the new baseline")
    h.add_argument("run_id", nargs="?", help="the run to accept (its id in history.html or the nightly's output)")
    h.add_argument("--scenario", default=None, help="accept: only this scenario of the run (default: all)")
    h.add_argument("--engine", default=None, help="accept: only this engine (default: all)")
    h.add_argument("--note", default=None, help="accept: why the change is intended (stored with it)")
    h.add_argument("--since", default=None, help="first date YYYY-MM-DD")
    h.add_argument("--db", default=None, help="history database (file path or postgresql:// URL; default: "
                                              "MSR_HISTORY_URL or the nightly config's)")
    h.add_argument("--out", default=None, help="HTML file to write (default: <output_root>/history.html)")
    h.add_argument("--config", default=None, help="nightly config giving the defaults")
    h.set_defaults(func=cmd_history)
