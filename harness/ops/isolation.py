"""Per-engine process isolation: each engine run in its own ``python -m harness.ops.isolation`` child.

A segfault inside an engine's C++ code, an engine that hangs, or one that eats the memory of the
process only costs that engine's result: the parent gets an :class:`harness.sim.runner.EngineRun` with
status ``crashed`` (killed by a signal or exited without a result) or ``timeout`` (killed after the
wall-time limit), with a one-line message naming the signal and the last progress the child
reported; the other engines' results are kept.  Ordinary failures inside the child keep the
runner's statuses (``failed``, ``diverged`` for non-finite states).

The child receives the compiled mission plan, pickled: it never reads or checks the scenario again.
Engine specs follow :mod:`adapters.registry` (``name``, ``name:key=value``, ``label=module:Class``);
the child inherits the parent's ``sys.path``, so a test helper module (``tests/fake_engines.py``) can
provide engines that only exist for the test.

Protocol with the child (all files in private temporary directories):

* ``plan.pkl``: the pickled :class:`harness.mission.plan.MissionPlan`, written once by the parent;
* ``header.json``: written first by the child, versions / torque semantics / nominal order of the
  engine class, so a crashed engine's row still says which version crashed;
* ``result.pkl``: the pickled ``EngineRun``, written to a temporary name then renamed;
* ``log.txt``: the child's stdout and stderr (engines print to both), with ``MSR-PROGRESS`` lines.
"""
from __future__ import annotations

import argparse
import dataclasses
import faulthandler
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from adapters.registry import EngineSpec, parse_spec
from harness.sim.grid import prepare_grids
from harness.sim.runner import EngineRun, run_engine

PROGRESS_TAG = "MSR-PROGRESS"
CRASHED = "crashed"
TIMEOUT = "timeout"


def _child_env() -> dict:
    env = dict(os.environ)
    paths = [p for p in sys.path if p]
    cwd_root = str(Path(__file__).resolve().parents[2])
    if cwd_root not in paths:
        paths.insert(0, cwd_root)
    old = env.get("PYTHONPATH")
    env["PYTHONPATH"] = os.pathsep.join(paths + ([old] if old else []))
    env["PYTHONFAULTHANDLER"] = "1"
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _last_progress(log: str) -> str:
    for line in reversed(log.splitlines()):
        if line.startswith(PROGRESS_TAG):
            _, stage, frac = line.split()[:3]
            return f"stage {stage}, {float(frac) * 100:.0f}%"
    return "before the first stage"


def _last_error_line(log: str) -> str:
    """The most telling line of a dead child's output (a fatal error beats a traceback's last line)."""
    lines = [ln.strip() for ln in log.splitlines() if ln.strip() and not ln.startswith(PROGRESS_TAG)]
    for ln in lines:
        if ln.startswith("Fatal Python error"):
            return ln
    return lines[-1] if lines else ""


def _signal_name(num: int) -> str:
    try:
        return signal.Signals(num).name
    except ValueError:
        return f"signal {num}"


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        try:
            proc.kill()
        except ProcessLookupError:
            pass


def _dead_child_run(spec: EngineSpec, dt: float, work: Path, wall: float, rc: int, timed_out: bool,
                    timeout: float | None) -> EngineRun:
    """The EngineRun of a child that left no result: crashed or timed out, with what it said last."""
    log_text = (work / "log.txt").read_text(errors="replace")
    run = EngineRun(engine=spec.label, dt=float(dt), options=spec.kwargs)
    header = work / "header.json"
    if header.is_file():
        h = json.loads(header.read_text())
        run.versions = h.get("versions", {})
        run.torque_semantics = h.get("torque_semantics", "")
        run.nominal_order = h.get("nominal_order")
    run.wall_time_s = wall
    where = _last_progress(log_text)
    detail = _last_error_line(log_text)
    if timed_out:
        run.status = TIMEOUT
        run.message = f"no result after the {timeout:g} s wall-time limit; engine process killed ({where})"
    elif rc < 0:
        run.status = CRASHED
        run.message = f"engine process killed by {_signal_name(-rc)} ({where})" + (f": {detail}" if detail else "")
    else:
        run.status = CRASHED
        run.message = f"engine process exited with code {rc} without a result ({where})" + (f": {detail}" if detail else "")
    run.message = run.message.splitlines()[0][:500]
    return run


def _progress_lines(log_path: Path, offset: int):
    """New ``MSR-PROGRESS stage/n fraction`` lines of a child's log since ``offset``: ((stage, n, f), ...), offset."""
    try:
        with open(log_path, "rb") as f:
            f.seek(offset)
            data = f.read()
    except OSError:
        return [], offset
    end = data.rfind(b"\n") + 1
    out = []
    for line in data[:end].decode(errors="replace").splitlines():
        if line.startswith(PROGRESS_TAG):
            try:
                stage, n = line.split()[1].split("/")
                out.append((int(stage), int(n), float(line.split()[2])))
            except (IndexError, ValueError):
                pass
    return out, offset + end


def run_isolated(plan_file, spec, dt: float, timeout: float | None = None, output_rate_hz: float | None = None,
                 progress=None) -> EngineRun:
    """Run one engine (an :class:`~adapters.registry.EngineSpec` or its text) on the pickled plan in
    ``plan_file`` in a child process; never raises for engine trouble.  ``timeout``: the child's
    wall-time limit in seconds (None: no limit).  ``progress(engine, stage, n_stages, fraction)`` is
    called with the child's progress as it runs (polled from its log)."""
    spec = spec if isinstance(spec, EngineSpec) else parse_spec(str(spec))
    work = Path(tempfile.mkdtemp(prefix="msr-iso-"))
    cmd = [sys.executable, "-m", "harness.ops.isolation", "--plan", str(Path(plan_file).resolve()),
           "--engine", str(spec), "--label", spec.label, "--workdir", str(work), "--parent-pid", str(os.getpid()),
           "--dt", repr(float(dt))]
    if output_rate_hz is not None:
        cmd += ["--output-rate", repr(float(output_rate_hz))]
    t0 = time.perf_counter()
    timed_out = False
    try:
        with open(work / "log.txt", "wb") as log:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    env=_child_env(), cwd=work, start_new_session=True)
            offset, rc = 0, None
            try:
                while rc is None:
                    left = None if timeout is None else timeout - (time.perf_counter() - t0)
                    try:
                        rc = proc.wait(timeout=0.5 if left is None else max(0.0, min(0.5, left)))
                    except subprocess.TimeoutExpired:
                        if left is not None and left <= 0.5:
                            timed_out = True
                            _kill_group(proc)
                            rc = proc.wait()
                    if progress is not None:
                        lines, offset = _progress_lines(work / "log.txt", offset)
                        for stage, n, frac in lines:
                            progress(spec.label, stage, n, frac)
            except BaseException:  # KeyboardInterrupt in the parent: do not leave the child behind
                _kill_group(proc)
                proc.wait()
                raise
        wall = time.perf_counter() - t0
        result_file = work / "result.pkl"
        if not timed_out and rc == 0 and result_file.is_file():
            with open(result_file, "rb") as f:
                run = pickle.load(f)
            run.engine = spec.label
            return run
        return _dead_child_run(spec, dt, work, wall, rc, timed_out, timeout)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def run_plan_isolated(plan, specs, dt: float | None = None, timeouts: dict | None = None,
                      output_rate_hz: float | None = None, jobs: int = 1, on_engine_done=None,
                      progress=None) -> list[EngineRun]:
    """Every engine of ``specs`` (EngineSpec objects) on ``plan``, each in its own child process,
    ``jobs`` at a time, the slowest first (:attr:`~adapters.registry.EngineSpec.cost_hint`); the runs
    come back in the order given.  ``timeouts`` maps an engine's label, its name or
    ``"default"`` to seconds.  ``dt`` given: every engine steps at it, else each at the plan's step
    for it (:meth:`~harness.mission.plan.MissionPlan.step_for`).  The plan is pickled once for all
    children."""
    timeouts = dict(timeouts or {})
    prepare_grids(plan, {plan.step_for(s.name, dt) for s in specs}, output_rate_hz)  # once, pickled with the plan
    work = Path(tempfile.mkdtemp(prefix="msr-plan-"))
    try:
        plan_file = work / "plan.pkl"
        plan_file.write_bytes(pickle.dumps(plan, protocol=pickle.HIGHEST_PROTOCOL))

        def one(spec):
            limit = timeouts.get(spec.label, timeouts.get(spec.name, timeouts.get("default")))
            run = run_isolated(plan_file, spec, plan.step_for(spec.name, dt), timeout=limit, output_rate_hz=output_rate_hz,
                               progress=progress)
            if on_engine_done is not None:
                on_engine_done(run)
            return run

        specs = list(specs)
        with ThreadPoolExecutor(max_workers=max(1, int(jobs))) as pool:
            # the slowest engines start first (shortest total wall time); results in the order given
            order = sorted(range(len(specs)), key=lambda i: -getattr(specs[i], "cost_hint", 1.0))
            futures = {i: pool.submit(one, specs[i]) for i in order}
            return [futures[i].result() for i in range(len(specs))]
    finally:
        shutil.rmtree(work, ignore_errors=True)


# ---------------------------------------------------------------------------------------------- child


def _die_with_parent(parent_pid: int) -> None:
    """SIGKILL this child when its parent dies (a nightly killed mid-run leaves no engine behind)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def child_main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m harness.ops.isolation", description="run one engine (child process)")
    p.add_argument("--plan", required=True, help="pickled mission plan")
    p.add_argument("--engine", required=True, help="engine spec (adapters.registry grammar)")
    p.add_argument("--label", default=None, help="the engine's name in the results (default: the spec's label)")
    p.add_argument("--workdir", required=True)
    p.add_argument("--dt", type=float, required=True)
    p.add_argument("--output-rate", type=float, default=None)
    p.add_argument("--parent-pid", type=int, default=None, help="die with this process (Linux)")
    args = p.parse_args(argv)
    faulthandler.enable()
    if args.parent_pid is not None:
        _die_with_parent(args.parent_pid)
    work = Path(args.workdir)
    run = EngineRun(engine=args.engine, dt=args.dt)
    try:
        spec = dataclasses.replace(parse_spec(args.engine), alias=args.label)
        run = EngineRun(engine=spec.label, dt=args.dt, options=spec.kwargs)
        with open(args.plan, "rb") as f:
            plan = pickle.load(f)
        try:
            cls = spec.engine_class()
            header = {"versions": cls.versions(), "torque_semantics": cls.torque_semantics,
                      "nominal_order": cls.nominal_order, "dt": args.dt}
            _write_atomic(work / "header.json", json.dumps(header, default=str).encode())
        except Exception:
            pass  # run_engine reports the same failure as the engine's status

        def progress(engine, stage, n_stages, fraction):
            print(f"{PROGRESS_TAG} {stage}/{n_stages} {fraction:.6f}", file=sys.stderr, flush=True)

        run = run_engine(plan, spec, dt=args.dt, output_rate_hz=args.output_rate, progress=progress)
    except Exception as exc:
        run.status, run.message = "failed", f"{type(exc).__name__}: {exc}".splitlines()[0]
    _write_atomic(work / "result.pkl", pickle.dumps(run, protocol=pickle.HIGHEST_PROTOCOL))
    return 0


if __name__ == "__main__":
    raise SystemExit(child_main())
