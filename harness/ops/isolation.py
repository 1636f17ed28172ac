"""Per-engine process isolation: each engine run in its own ``python -m harness.ops.isolation`` child.

A segfault inside an engine's C++ code, an engine that hangs, or one that eats the memory of the
process only costs that engine's result: the parent gets an :class:`harness.sim.runner.EngineRun` with
status ``crashed`` (killed by a signal or exited without a result) or ``timeout`` (killed after the
wall-time limit), with a one-line message naming the signal and the last progress the child
reported; the other engines' results are kept.  Ordinary failures inside the child keep the
runner's statuses (``failed``, ``diverged`` for non-finite states).

Engine specs: a registered name (``pinocchio``) or ``name=module:Class`` (``module:Class`` alone
takes the class's ``name``).  The child adds such a spec to :data:`adapters.base.ENGINES` before
running, and inherits the parent's ``sys.path``, so a test helper module (``tests/fake_engines.py``)
can provide engines that only exist for the test.

Protocol with the child (all files in a private temporary directory):

* ``header.json``: written first, versions / torque semantics / nominal order of the engine class, so
  a crashed engine's row still says which version crashed;
* ``result.pkl``: the pickled ``EngineRun``, written to a temporary name then renamed;
* ``log.txt``: the child's stdout and stderr (engines print to both), with ``MSR-PROGRESS`` lines.
"""
from __future__ import annotations

import argparse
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
from pathlib import Path

from harness.sim.runner import EngineRun

PROGRESS_TAG = "MSR-PROGRESS"
CRASHED = "crashed"
TIMEOUT = "timeout"


def parse_engine_spec(spec: str) -> tuple[str, str | None]:
    """``name`` -> (name, None); ``name=module:Class`` -> (name, 'module:Class'); ``module:Class`` ->
    (Class's ``name`` attribute or the spec's class name lower-cased, 'module:Class')."""
    spec = spec.strip()
    if "=" in spec:
        name, target = (s.strip() for s in spec.split("=", 1))
        if not name or ":" not in target:
            raise ValueError(f"bad engine spec {spec!r} (expected name, name=module:Class or module:Class)")
        return name, target
    if ":" in spec:
        module, cls = spec.split(":", 1)
        if not module or not cls:
            raise ValueError(f"bad engine spec {spec!r} (expected name, name=module:Class or module:Class)")
        return cls.lower(), spec
    if not spec:
        raise ValueError("empty engine spec")
    return spec, None


def register_engine(name: str, target: str) -> None:
    """Make ``name`` resolvable by :func:`adapters.base.engine_class` in this process."""
    from adapters.base import ENGINES

    ENGINES[name] = target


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


def run_isolated(scenario_path, engine: str, dt: float | None = None, timeout: float | None = None,
                 engine_options: dict | None = None, output_rate_hz: float | None = None,
                 progress=None) -> EngineRun:
    """Run one engine on a scenario file in a child process; never raises for engine trouble.

    ``timeout`` is the child's wall-time limit in seconds (None: no limit).  ``progress(engine,
    stage, n_stages, fraction)`` is not called live (the child's progress is in its log); it is
    accepted for signature compatibility with :func:`harness.sim.runner.run_engine`.
    """
    name, target = parse_engine_spec(engine)
    work = Path(tempfile.mkdtemp(prefix="msr-iso-"))
    cmd = [sys.executable, "-m", "harness.ops.isolation", "--scenario", str(Path(scenario_path).resolve()),
           "--engine", name, "--workdir", str(work), "--parent-pid", str(os.getpid())]
    if target:
        cmd += ["--target", target]
    if dt is not None:
        cmd += ["--dt", repr(float(dt))]
    if output_rate_hz is not None:
        cmd += ["--output-rate", repr(float(output_rate_hz))]
    if engine_options:
        cmd += ["--options", json.dumps(engine_options)]
    t0 = time.perf_counter()
    timed_out = False
    try:
        with open(work / "log.txt", "wb") as log:
            proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                    env=_child_env(), cwd=work, start_new_session=True)
            try:
                rc = proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                timed_out = True
                _kill_group(proc)
                rc = proc.wait()
            except BaseException:  # KeyboardInterrupt in the parent: do not leave the child behind
                _kill_group(proc)
                proc.wait()
                raise
        wall = time.perf_counter() - t0
        log_text = (work / "log.txt").read_text(errors="replace")
        result_file = work / "result.pkl"
        if not timed_out and rc == 0 and result_file.is_file():
            with open(result_file, "rb") as f:
                run = pickle.load(f)
            run.engine = name
            return run
        run = EngineRun(engine=name, dt=float(dt) if dt is not None else float("nan"))
        header = work / "header.json"
        if header.is_file():
            h = json.loads(header.read_text())
            run.versions = h.get("versions", {})
            run.torque_semantics = h.get("torque_semantics", "")
            run.nominal_order = h.get("nominal_order")
            run.dt = h.get("dt", run.dt)
        run.wall_time_s = wall
        where = _last_progress(log_text)
        if timed_out:
            run.status = TIMEOUT
            run.message = f"no result after the {timeout:g} s wall-time limit; engine process killed ({where})"
        elif rc < 0:
            detail = _last_error_line(log_text)
            run.status = CRASHED
            run.message = f"engine process killed by {_signal_name(-rc)} ({where})" + (f": {detail}" if detail else "")
        else:
            detail = _last_error_line(log_text)
            run.status = CRASHED
            run.message = f"engine process exited with code {rc} without a result ({where})" + (f": {detail}" if detail else "")
        run.message = run.message.splitlines()[0][:500]
        return run
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        try:
            proc.kill()
        except ProcessLookupError:
            pass


def run_scenario_isolated(path, engines, dt=None, timeouts=None, engine_options=None, output_rate_hz=None,
                          on_engine_done=None, scenario=None):
    """Every engine of ``engines`` (specs, see :func:`parse_engine_spec`) in its own child process.

    Returns ``(scenario, runs, info)``: the loaded scenario (validated in the parent, so bad input
    fails once with its one-line message before any child starts), the ``EngineRun`` list (reference
    first when present) and the run.json ``info`` dict as :func:`harness.api.run_scenario` writes it.
    ``timeouts`` maps engine name (or ``"default"``) to seconds.  ``scenario``: the already loaded
    scenario of ``path`` (saves loading it again).
    """
    from harness.mission.scenario import load_scenario

    scenario = scenario if scenario is not None else load_scenario(path)
    dt = float(dt or scenario.dt)
    specs = list(engines)
    names = [parse_engine_spec(s)[0] for s in specs]
    if "reference" in names:  # errors vs reference need it first in the summary
        i = names.index("reference")
        specs.insert(0, specs.pop(i))
        names.insert(0, names.pop(i))
    timeouts = dict(timeouts or {})
    runs = []
    for spec, name in zip(specs, names):
        limit = timeouts.get(name, timeouts.get("default"))
        run = run_isolated(path, spec, dt=dt, timeout=limit, engine_options=(engine_options or {}).get(name),
                           output_rate_hz=output_rate_hz)
        runs.append(run)
        if on_engine_done is not None:
            on_engine_done(run)
    from harness.api import run_info

    settings = {"isolation": "one child process per engine", "timeouts_s": timeouts}
    info = run_info(scenario, runs, names, dt, output_rate_hz, (), settings)
    return scenario, runs, info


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
    p.add_argument("--scenario", required=True)
    p.add_argument("--engine", required=True)
    p.add_argument("--target", default=None, help="module:Class to register under --engine")
    p.add_argument("--workdir", required=True)
    p.add_argument("--dt", type=float, default=None)
    p.add_argument("--output-rate", type=float, default=None)
    p.add_argument("--options", default=None, help="engine options as JSON")
    p.add_argument("--parent-pid", type=int, default=None, help="die with this process (Linux)")
    args = p.parse_args(argv)
    faulthandler.enable()
    if args.parent_pid is not None:
        _die_with_parent(args.parent_pid)
    work = Path(args.workdir)
    from harness.sim.runner import run_engine

    run = EngineRun(engine=args.engine, dt=float(args.dt) if args.dt else float("nan"))
    try:
        if args.target:
            register_engine(args.engine, args.target)
        from adapters.base import engine_class
        from harness.mission.scenario import load_scenario

        scenario = load_scenario(args.scenario)
        dt = float(args.dt or scenario.dt)
        run.dt = dt
        try:
            cls = engine_class(args.engine)
            header = {"versions": cls.versions(), "torque_semantics": cls.torque_semantics,
                      "nominal_order": cls.nominal_order, "dt": dt}
            _write_atomic(work / "header.json", json.dumps(header, default=str).encode())
        except Exception:
            pass  # run_engine reports the same failure as the engine's status

        def progress(engine, stage, n_stages, fraction):
            print(f"{PROGRESS_TAG} {stage}/{n_stages} {fraction:.6f}", file=sys.stderr, flush=True)

        options = json.loads(args.options) if args.options else None
        run = run_engine(scenario, args.engine, dt=dt, output_rate_hz=args.output_rate, progress=progress,
                         engine_options=options)
    except Exception as exc:
        run.status, run.message = "failed", f"{type(exc).__name__}: {exc}".splitlines()[0]
    _write_atomic(work / "result.pkl", pickle.dumps(run, protocol=pickle.HIGHEST_PROTOCOL))
    return 0


if __name__ == "__main__":
    raise SystemExit(child_main())
