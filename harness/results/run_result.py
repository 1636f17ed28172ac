"""Run results: the :class:`RunResult` object and atomic writing of summary.csv, timeseries.csv, run.json."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd


@dataclass
class RunResult:
    """A run of a mission on several engines: ``summary`` (summary.csv), ``timeseries``
    (timeseries.csv), ``info`` (run.json), ``out_dir`` once written (None while in memory), and
    ``runs``, the engines' :class:`~harness.sim.runner.EngineRun` objects (with their body poses)
    when the run was made in this process."""

    summary: pd.DataFrame
    timeseries: pd.DataFrame
    out_dir: Path | None
    info: dict = field(default_factory=dict)
    runs: list = field(default_factory=list, repr=False)

    @property
    def engines(self) -> list[str]:
        return list(dict.fromkeys(self.summary["engine"]))

    def stage_row(self, engine: str, stage) -> pd.Series:
        df = self.summary
        sel = df[(df["engine"] == engine) & (df["stage"].astype(str) == str(stage))]
        if sel.empty:
            raise KeyError(f"no summary row for engine {engine!r}, stage {stage!r}")
        return sel.iloc[0]


def timeseries_frame(runs, columns=None) -> pd.DataFrame:
    """Every engine's timeseries in one frame: the plan's column order (``columns``, e.g.
    ``plan.columns``), one block of rows per engine."""
    frames = [pd.DataFrame(r.columns) for r in runs if r.n_rows]
    if not frames:
        return pd.DataFrame(columns=list(columns or ["engine", "stage", "t", "side"]))
    df = pd.concat(frames, ignore_index=True)
    if columns is not None:
        df = df[[c for c in columns if c in df.columns]]
    return df


def write_files_atomically(out_dir: Path, files: dict[str, bytes]) -> None:
    """Write all files to a temporary directory beside out_dir, then move each into place.

    Nothing is written into ``out_dir`` unless every file was produced.
    """
    out_dir = Path(out_dir)
    parent = out_dir.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".msr-tmp-", dir=parent))
    try:
        for name, data in files.items():
            (tmp / name).write_bytes(data)
        out_dir.mkdir(parents=True, exist_ok=True)
        for name in files:
            os.replace(tmp / name, out_dir / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def csv_bytes(df: pd.DataFrame) -> bytes:
    """CSV with every float in its shortest round-trip form (read back bit for bit; 29.99, not
    29.989999999999998)."""
    return df.to_csv(index=False).encode()


def write_result(result: RunResult, extra_files: dict[str, bytes] | None = None) -> None:
    files = {
        "summary.csv": csv_bytes(result.summary),
        "timeseries.csv": csv_bytes(result.timeseries),
        "run.json": json.dumps(result.info, indent=2, default=str).encode(),
    }
    files.update(extra_files or {})
    write_files_atomically(result.out_dir, files)


def read_result(out_dir) -> RunResult:
    out_dir = Path(out_dir)
    for name in ("summary.csv", "timeseries.csv", "run.json"):
        if not (out_dir / name).is_file():
            raise FileNotFoundError(f"{out_dir / name}: missing (not a run directory)")
    summary = pd.read_csv(out_dir / "summary.csv", dtype={"stage": str, "message": str, "side": str}, keep_default_na=True)
    summary["message"] = summary["message"].fillna("")
    ts = pd.read_csv(out_dir / "timeseries.csv", dtype={"side": str})
    ts["side"] = ts["side"].fillna("")
    info = json.loads((out_dir / "run.json").read_text())
    return RunResult(summary, ts, out_dir, info)
