"""Run results: the :class:`RunResult` object and atomic writing of summary.csv, timeseries.csv,
run.json and poses.parquet (the body poses, docs/run-files.md)."""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

#: poses.parquet's columns: one row per (engine, stage, sample time, body); position of the body
#: frame origin (m, world) and orientation body -> world as a unit quaternion (w, x, y, z)
POSE_COLUMNS = ("engine", "stage", "t", "body", "px", "py", "pz", "qw", "qx", "qy", "qz")
POSES_FILE = "poses.parquet"


@dataclass
class RunResult:
    """A run of a mission on several engines: ``summary`` (summary.csv), ``timeseries``
    (timeseries.csv), ``info`` (run.json), ``out_dir`` once written (None while in memory), and
    ``runs``, the engines' :class:`~harness.sim.runner.EngineRun` objects (with their body poses)
    when the run was made in this process, and ``pose_table``, the body poses read from
    poses.parquet (None: built from ``runs`` on first use).  :meth:`poses` gives the poses as a
    frame of :data:`POSE_COLUMNS`, :meth:`body_poses` as arrays for one engine and stage."""

    summary: pd.DataFrame
    timeseries: pd.DataFrame
    out_dir: Path | None
    info: dict = field(default_factory=dict)
    runs: list = field(default_factory=list, repr=False)
    pose_table: pd.DataFrame | None = field(default=None, repr=False)

    def poses(self, engine: str | None = None, stage: int | None = None) -> pd.DataFrame:
        """Every engine's body poses at every sample (rows in engine, stage, time, body order),
        optionally of one engine and/or one stage (numbered from 1).  Empty when the run has none."""
        if self.pose_table is None:
            self.pose_table = poses_frame(self.runs)
        df = self.pose_table
        if engine is not None:
            df = df[df["engine"] == engine]
        if stage is not None:
            df = df[df["stage"] == int(stage)]
        return df

    def body_poses(self, engine: str, stage: int) -> dict:
        """One engine's poses in one stage as arrays, as :class:`~harness.sim.runner.EngineRun`
        records them: ``dict(stage, t (S,), bodies (N names), quat (S, N, 4) wxyz, origin (S, N, 3))``."""
        groups, arrays = self._pose_index()
        rows = groups.get((str(engine), int(stage)))
        if rows is None:
            raise KeyError(f"no body poses for engine {engine!r}, stage {stage!r}")
        names = arrays["body"][rows]
        bodies = list(dict.fromkeys(names))
        n = len(bodies)
        if len(rows) % n or list(names[:n]) * (len(rows) // n) != list(names):
            raise ValueError(f"poses of engine {engine!r}, stage {stage}: rows are not {n} bodies per sample in one order")
        S = len(rows) // n
        return {"stage": int(stage), "t": arrays["t"][rows].reshape(S, n)[:, 0],
                "bodies": bodies, "quat": arrays["quat"][rows].reshape(S, n, 4),
                "origin": arrays["origin"][rows].reshape(S, n, 3)}

    def _pose_index(self):
        """(engine, stage) -> row indices (in table order), and the table's columns as arrays (cached
        per pose table)."""
        table = self.poses()
        cache = getattr(self, "_pose_cache", None)
        if cache is not None and cache[0] is table:
            return cache[1], cache[2]
        engine_code, engines = pd.factorize(table["engine"].to_numpy(dtype=object))
        stage = table["stage"].to_numpy(dtype=np.int64)
        span = int(stage.max()) + 1 if len(stage) else 1
        codes = engine_code * span + stage
        order = np.argsort(codes, kind="stable")
        keys, starts = np.unique(codes[order], return_index=True)
        bounds = list(starts) + [len(order)]
        groups = {(str(engines[key // span]), int(key % span)): order[bounds[k]:bounds[k + 1]] for k, key in enumerate(keys)}
        arrays = {"t": table["t"].to_numpy(dtype=float), "body": table["body"].to_numpy(dtype=object),
                  "quat": table[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float),
                  "origin": table[["px", "py", "pz"]].to_numpy(dtype=float)}
        self._pose_cache = (table, groups, arrays)
        return groups, arrays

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


def poses_frame(runs) -> pd.DataFrame:
    """The body poses of engine runs (``EngineRun.poses``) as one frame of :data:`POSE_COLUMNS`:
    one row per (engine, stage, sample, body), in that order."""
    parts = []
    for run in runs:
        for rec in getattr(run, "poses", None) or []:
            t = np.asarray(rec["t"], dtype=float)
            bodies = list(rec["bodies"])
            S, N = len(t), len(bodies)
            if S == 0:
                continue
            origin = np.asarray(rec["origin"], dtype=float)[:S].reshape(S * N, 3)
            quat = np.asarray(rec["quat"], dtype=float)[:S].reshape(S * N, 4)
            parts.append(pd.DataFrame({
                "engine": np.full(S * N, run.engine, dtype=object), "stage": np.full(S * N, int(rec["stage"]), dtype=np.int32),
                "t": np.repeat(t, N), "body": np.tile(np.asarray(bodies, dtype=object), S),
                "px": origin[:, 0], "py": origin[:, 1], "pz": origin[:, 2],
                "qw": quat[:, 0], "qx": quat[:, 1], "qy": quat[:, 2], "qz": quat[:, 3]}))
    if not parts:
        return pd.DataFrame({c: pd.Series(dtype=object if c in ("engine", "body") else np.int32 if c == "stage" else float)
                             for c in POSE_COLUMNS})
    df = pd.concat(parts, ignore_index=True)
    for c in ("engine", "body"):
        df[c] = df[c].astype(str)
    return df


def parquet_bytes(df: pd.DataFrame) -> bytes:
    """poses.parquet's contents (pyarrow, zstd; engine and body names dictionary-encoded)."""
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df[list(POSE_COLUMNS)], preserve_index=False)
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd", use_dictionary=["engine", "body"])
    return buf.getvalue()


def read_poses(path) -> pd.DataFrame:
    """poses.parquet as a frame of :data:`POSE_COLUMNS` (engine and body as strings, stage int32:
    the dtypes of :func:`poses_frame`)."""
    import pyarrow.parquet as pq

    df = pq.read_table(path).to_pandas()
    missing = [c for c in POSE_COLUMNS if c not in df.columns]
    if missing:
        raise KeyError(missing[0])
    for c in ("engine", "body"):
        df[c] = df[c].astype(str)
    df["stage"] = df["stage"].astype(np.int32)
    return df[list(POSE_COLUMNS)]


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


#: timeseries.csv columns that are not floats
TIMESERIES_TEXT_COLUMNS = ("engine", "side")
TIMESERIES_INT_COLUMNS = ("stage",)


def timeseries_csv_bytes(df: pd.DataFrame) -> bytes:
    """timeseries.csv: every float in its shortest round-trip form, as :func:`csv_bytes`, written by
    Arrow's CSV writer (about a tenth of pandas' time for the paper mission's 10^6 values).  A float
    with an integral value is written without ``.0`` (``0``, ``120``); :func:`read_result` reads every
    column but the text and stage columns back as float64.  A text value that would need quotes
    falls back to :func:`csv_bytes`."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    if any(ch in str(c) for c in df.columns for ch in ',"\n\r'):
        return csv_bytes(df)
    try:
        buf = pa.BufferOutputStream()
        pacsv.write_csv(pa.Table.from_pandas(df, preserve_index=False), buf,
                        pacsv.WriteOptions(include_header=False, quoting_style="none"))
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError):
        return csv_bytes(df)
    return (",".join(map(str, df.columns)) + "\n").encode() + buf.getvalue().to_pybytes()


def write_result(result: RunResult, extra_files: dict[str, bytes] | None = None) -> None:
    files = {
        "summary.csv": csv_bytes(result.summary),
        "timeseries.csv": timeseries_csv_bytes(result.timeseries),
        "run.json": json.dumps(result.info, indent=2, default=str).encode(),
    }
    if not result.poses().empty:
        files[POSES_FILE] = parquet_bytes(result.poses())
    files.update(extra_files or {})
    write_files_atomically(result.out_dir, files)


def read_result(out_dir) -> RunResult:
    """A run directory read back: summary.csv, timeseries.csv, run.json and, when present,
    poses.parquet (a run directory without it has no poses: :meth:`RunResult.poses` is empty)."""
    out_dir = Path(out_dir)
    for name in ("summary.csv", "timeseries.csv", "run.json"):
        if not (out_dir / name).is_file():
            raise FileNotFoundError(f"{out_dir / name}: missing (not a run directory)")
    summary = pd.read_csv(out_dir / "summary.csv", dtype={"stage": str, "message": str, "side": str}, keep_default_na=True)
    summary["message"] = summary["message"].astype(object).fillna("")
    with open(out_dir / "timeseries.csv", newline="") as f:
        header = f.readline().rstrip("\r\n").split(",")
    # every column but the text and stage ones is float64 (integral floats are written without ".0")
    dtypes = {c: (str if c in TIMESERIES_TEXT_COLUMNS else "float64") for c in header if c not in TIMESERIES_INT_COLUMNS}
    ts = pd.read_csv(out_dir / "timeseries.csv", dtype=dtypes)
    ts["side"] = ts["side"].astype(object).fillna("")
    info = json.loads((out_dir / "run.json").read_text())
    poses = read_poses(out_dir / POSES_FILE) if (out_dir / POSES_FILE).is_file() else None
    return RunResult(summary, ts, out_dir, info, pose_table=poses)
