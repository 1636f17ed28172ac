"""Sub-commands ``msr-harness report DIR`` and ``msr-harness check DIR`` (registered by
:func:`harness.cli.build_parser` through :func:`register`).

* ``report DIR [--tolerances FILE]`` regenerates ``DIR/index.html`` from ``summary.csv``,
  ``timeseries.csv`` and ``run.json`` (atomically: the old page stays until the new one is complete).
* ``check DIR [--tolerances FILE]`` prints one line per violation (engine, stage, metric, measured
  value, tolerance) and exits 1, or prints one ``OK`` line and exits 0.  Engines that did not finish
  are violations too.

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
    html = render_report(result, tolerances=tol)
    write_files_atomically(Path(args.dir), {"index.html": html.encode()})
    print(f"wrote {Path(args.dir) / 'index.html'} ({len(html) / 1e6:.1f} MB, engines: {', '.join(result.engines)})")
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
    if violations:
        print(f"FAIL: {len(violations)} violation{'s' if len(violations) != 1 else ''} of {tol.path}")
        return EXIT_VIOLATIONS
    print(f"OK: {len(engines)} engine{'s' if len(engines) != 1 else ''} ({', '.join(engines)}), {len(stages)} stages "
          f"within the tolerances of {tol.path}")
    return EXIT_OK


def register(subparsers) -> None:
    r = subparsers.add_parser("report", help="regenerate DIR/index.html from a run directory's CSV and JSON files")
    r.add_argument("dir", help="run directory (written by msr-harness run)")
    r.add_argument("--tolerances", default=None, help="tolerance file (default: scenarios/tolerances.toml)")
    r.set_defaults(func=cmd_report)
    c = subparsers.add_parser("check", help="check a run against the tolerances; exit 1 and one line per violation")
    c.add_argument("dir", help="run directory (written by msr-harness run)")
    c.add_argument("--tolerances", default=None, help="tolerance file (default: scenarios/tolerances.toml)")
    c.set_defaults(func=cmd_check)
