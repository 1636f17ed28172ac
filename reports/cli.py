"""Sub-commands ``msr-harness report DIR`` and ``msr-harness check DIR`` (registered by
:func:`harness.cli.build_parser` through :func:`register`).

* ``report DIR [--tolerances FILE]`` regenerates ``DIR/index.html`` from ``summary.csv``,
  ``timeseries.csv`` and ``run.json`` (atomically: the old page stays until the new one is complete).
* ``check DIR [--tolerances FILE] [--claims]`` prints one line per violation (engine, stage, metric,
  measured value, tolerance) and exits 1, or prints one ``OK`` line and exits 0.  Engines that did not
  finish are violations too.  It then judges the run by its mission's claims (the scenario's
  ``[claims]``, recorded in run.json): one line per claim that fails; with ``--claims`` a failing
  claim fails the check too (without it, claims are reported: they are statements about the mission,
  tolerances about the engines).

A directory that is not a run directory, or a bad tolerance file, ends in one line
``error: ...`` on stderr and exit code 2.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

EXIT_OK, EXIT_VIOLATIONS, EXIT_BAD_INPUT = 0, 1, 2


class RunDirError(Exception):
    pass


def load_run(path):
    """:func:`harness.results.run_result.read_result` with every failure turned into one :class:`RunDirError` line."""
    from harness.results.run_result import read_result

    path = Path(path)
    if not path.exists():
        raise RunDirError(f"{path}: no such directory (not a run directory)")
    if not path.is_dir():
        raise RunDirError(f"{path}: not a directory (not a run directory)")
    run_json = path / "run.json"
    if run_json.is_file():
        try:
            json.loads(run_json.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            why = f"{exc.msg}, line {exc.lineno}" if isinstance(exc, json.JSONDecodeError) else "not UTF-8"
            raise RunDirError(f"{run_json}: not valid JSON ({why}) (not a run directory)") from None
    try:
        result = read_result(path)
    except FileNotFoundError as exc:
        raise RunDirError(str(exc)) from None
    except KeyError as exc:
        raise RunDirError(f"{path / 'summary.csv'}: missing column {exc} (not a run directory)") from None
    except Exception as exc:  # pandas parser errors, empty files, bad encodings
        raise RunDirError(f"{path}: unreadable run files: {type(exc).__name__}: {exc}".splitlines()[0]) from None
    missing = [c for c in ("engine", "stage", "status") if c not in result.summary.columns]
    if missing:
        raise RunDirError(f"{path / 'summary.csv'}: missing column {missing[0]!r} (not a run directory)")
    if not isinstance(result.info, dict):
        raise RunDirError(f"{path / 'run.json'}: expected a JSON object (not a run directory)")
    return result


def warn_unreadable_tolerances(result, stream=None) -> None:
    """A warning line on the terminal when the run's default tolerance file cannot be read (the
    report then says so too, and no tolerance is applied)."""
    from harness.results.compare import ToleranceError

    try:
        _tolerances(None, result)
    except ToleranceError as exc:
        print(f"warning: no tolerances applied: {exc}", file=stream or sys.stderr)


def _tolerances(arg, result=None):
    from harness.results.compare import load_tolerances

    return load_tolerances(arg, result=result)


def cmd_report(args) -> int:
    from harness.results.compare import ToleranceError
    from harness.results.run_result import write_files_atomically
    from reports.html import render_report

    try:
        result = load_run(args.dir)
        tol = _tolerances(args.tolerances, result) if args.tolerances else None
    except (RunDirError, ToleranceError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if tol is None:
        warn_unreadable_tolerances(result)
    problems: list[str] = []
    html = render_report(result, tolerances=tol, errors=problems)
    write_files_atomically(Path(args.dir), {"index.html": html.encode()})
    print(f"wrote {Path(args.dir) / 'index.html'} ({len(html) / 1e6:.1f} MB, engines: {', '.join(result.engines)})")
    if problems:  # the page shows them in place of the sections
        print(f"error: report: {'; '.join(problems)}", file=sys.stderr)
        return EXIT_VIOLATIONS
    return EXIT_OK


def cmd_check(args) -> int:
    from harness.results.compare import ToleranceError, check, dt_note

    try:
        result = load_run(args.dir)
        tol = _tolerances(args.tolerances, result)
    except (RunDirError, ToleranceError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    note = dt_note(result, tol)
    if note:
        print(note, file=sys.stderr)
    engines = result.engines
    if not engines:
        print(f"FAIL: {args.dir}: the run has no engines")
        return EXIT_VIOLATIONS
    violations = check(result, tol)
    for v in violations:
        print(v)
    stages = sorted({s for s in result.summary["stage"].astype(str) if s != "all"})
    claims_failed = _report_claims(result)
    if violations:
        print(f"FAIL: {len(violations)} violation{'s' if len(violations) != 1 else ''} of {tol.path}")
        return EXIT_VIOLATIONS
    if claims_failed and args.claims:
        print(f"FAIL: {claims_failed} claim{'s' if claims_failed != 1 else ''} of the mission do not hold")
        return EXIT_VIOLATIONS
    print(f"OK: {len(engines)} engine{'s' if len(engines) != 1 else ''} ({', '.join(engines)}), {len(stages)} stages "
          f"within the tolerances of {tol.path}")
    return EXIT_OK


def _report_claims(result) -> int:
    """Print the mission's claims that fail (one line each) and a count line; return the count."""
    from harness.results.claims import claims_of, evaluate_claims

    rows = evaluate_claims(result)
    bad = [c for c in rows if not c["passed"]]
    for c in bad:
        value = f"{c['value']:.6g}" if isinstance(c["value"], float) else str(c["value"])
        print(f"claim: {c['engine']} stage {c['stage']}: {c['claim']} = {value} (claimed {c['bound']}): does not hold")
    print(f"claims ({claims_of(result).source}): {len(rows) - len(bad)} of {len(rows)} hold")
    return len(bad)


def register(subparsers) -> None:
    r = subparsers.add_parser("report", help="regenerate DIR/index.html from a run directory's CSV and JSON files")
    r.add_argument("dir", help="run directory (written by msr-harness run)")
    r.add_argument("--tolerances", default=None,
                   help="tolerance file (default: tolerances.toml beside the run's scenario, else the shipped one)")
    r.set_defaults(func=cmd_report)
    c = subparsers.add_parser("check", help="check a run against the tolerances; exit 1 and one line per violation")
    c.add_argument("dir", help="run directory (written by msr-harness run)")
    c.add_argument("--tolerances", default=None,
                   help="tolerance file (default: tolerances.toml beside the run's scenario, else the shipped one)")
    c.add_argument("--claims", action="store_true", help="also fail (exit 1) when a claim of the mission does not hold")
    c.set_defaults(func=cmd_check)
