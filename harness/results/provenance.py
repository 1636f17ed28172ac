"""Run provenance: package and engine versions, git revision, machine."""
from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from pathlib import Path

from harness.results.geometry import plan_geometry
from harness.results.lockfile import compare_with_lock, installed_version, locked_versions

PACKAGES = ("msr-harness", "numpy", "scipy", "pandas", "pin", "dartpy", "pybullet", "exudyn", "mujoco", "drake", "plotly", "jinja2")


def package_versions() -> dict:
    """Installed versions of the harness, its engines and every other package of the lock."""
    names = (*PACKAGES, *sorted(set(locked_versions()) - set(PACKAGES)))
    return {p: v for p in names if (v := installed_version(p)) is not None}


def git_revision(path: Path | None = None) -> str:
    """The git revision of the checkout the running code comes from (``-dirty`` with uncommitted
    changes), or "unknown": an installed copy (site-packages, even inside a clone's virtual
    environment) is not part of a checkout, since git does not track this file there."""
    path = Path(path or Path(__file__).resolve().parents[2])
    try:
        tracked = subprocess.run(["git", "-C", str(path), "ls-files", "--error-unmatch", "harness/results/provenance.py"],
                                 capture_output=True, text=True, timeout=10)
        if tracked.returncode != 0:
            return "unknown"
        rev = subprocess.run(["git", "-C", str(path), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(path), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
        return rev.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine() -> dict:
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.machine(),
        "cpu_count": os.cpu_count(),
    }


def run_info(plan, runs, dt: float, output_rate_hz: float | None = None, notes=(), settings: dict | None = None) -> dict:
    """The run.json of a run: the mission (plan description, claims, part geometry), settings,
    versions, machine, and per engine its status, versions, options and events."""
    return {
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "scenario": dict(plan.description),
        "claims": plan.claims.as_dict(),
        "joints": list(plan.joints),
        "geometry": plan_geometry(plan),
        "settings": {"engines": [r.engine for r in runs], "dt": dt,
                     "output_rate_hz": output_rate_hz or plan.output_rate_hz, **(settings or {})},
        "notes": list(notes),
        "git_revision": git_revision(),
        "packages": package_versions(),
        "lock": compare_with_lock().as_dict(),
        "machine": machine(),
        "engines": {
            r.engine: {"status": r.status, "message": r.message, "versions": r.versions, "options": r.options,
                       "wall_time_s": r.wall_time_s, "steps": r.steps, "nominal_order": r.nominal_order,
                       "torque_semantics": r.torque_semantics, "events": r.events}
            for r in runs
        },
    }
