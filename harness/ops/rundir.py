"""A run directory: the files of a run (summary.csv, timeseries.csv, run.json, poses.parquet,
index.html; docs/run-files.md) and their
atomic writing.  One place for ``msr-harness run`` (through :func:`harness.api.run_scenario`) and the
nightly, which stages several run directories before renaming them into place."""
from __future__ import annotations

import json
from pathlib import Path

from harness.results.run_result import (POSES_FILE, RunResult, csv_bytes, parquet_bytes, timeseries_csv_bytes,
                                       write_files_atomically)


def run_files(result: RunResult, report: bool = True, tolerances=None, notes: list | None = None) -> dict[str, bytes]:
    """The run directory's files as bytes.  A report that cannot be rendered never loses the data
    files: it is left out and a note says why (appended to ``notes`` and to run.json's notes)."""
    files = {"summary.csv": csv_bytes(result.summary), "timeseries.csv": timeseries_csv_bytes(result.timeseries)}
    poses = result.poses()
    if not poses.empty:  # runs made elsewhere (a run directory read back without poses) have none
        files[POSES_FILE] = parquet_bytes(poses)
    if report:
        problems: list[str] = []
        try:
            from reports.html import render_report

            files["index.html"] = render_report(result, tolerances, errors=problems).encode()
            problems = [f"index.html: {p}" for p in problems]
        except Exception as exc:  # the CSVs are the result: a broken report must not lose them
            problems = [f"index.html not written: {type(exc).__name__}: {exc}".splitlines()[0]]
        if problems:  # the commands exit nonzero on them (report_failure)
            result.info["report_errors"] = problems
            result.info.setdefault("notes", []).extend(problems)
            if notes is not None:
                notes.extend(problems)
    files["run.json"] = json.dumps(result.info, indent=2, default=str).encode()
    return files


def report_failure(result) -> str:
    """One line naming what of the report could not be built, or "" (run.json's ``report_errors``)."""
    problems = result.info.get("report_errors") or []
    return f"report: {'; '.join(problems)}" if problems else ""


def write_run_directory(result: RunResult, out_dir, report: bool = True, tolerances=None) -> RunResult:
    """Write the run directory atomically (all files or none) and set ``result.out_dir``."""
    out_dir = Path(out_dir)
    result.out_dir = out_dir
    write_files_atomically(out_dir, run_files(result, report, tolerances))
    return result
