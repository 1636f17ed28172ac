"""The compiled paths of the R-W and Pinocchio adapters: the motion's array form against
JointMotion.evaluate, advance against step by step and against the Python paths, the native-step
callables, and the Numba cache (its place when the package is read-only, its freshness when a
function calls into another file)."""
from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import adapters.jit as jit
from adapters.compiled_motion import motion_arrays
from adapters.rw.adapter import RWEngine
from harness.model.motion import CubicSplineProfile, JointMotion, QuinticSegments, Trapezoid
from harness.model.tree import TreeState
from prismatic_tree import mixed_tree

ROOT = Path(__file__).resolve().parents[1]


def mixed_motion(tree, start=0.0):
    """Every profile kind on the mixed tree: two trapezoid timings, quintic segments, a cubic spline."""
    rng = np.random.default_rng(5)
    t = start + np.linspace(0.0, 1.0, 11)
    profiles = {
        "slide": Trapezoid(start, 1.0, 0.25, 0.2),
        "elbow": QuinticSegments(start + np.array([0.0, 0.3, 0.7, 1.0]), [0.0, 0.5, -0.2, 0.1], [0.0, 1.0, 0.5, 0.0]),
        "extend": CubicSplineProfile(t, 0.05 * rng.normal(size=t.size)),
        "shoulder": Trapezoid(start + 0.2, 0.6, 0.1, -0.7),
    }
    return JointMotion(tuple(tree.joint_names), rng.normal(size=tree.n_joints) * 0.1, profiles, start, start + 1.0)


class CustomProfile:
    """A profile kind the array form does not know (a sine), through the Profile protocol."""

    start, end, breakpoints = 0.0, 1.0, (0.0, 1.0)

    def piece(self, t):
        return int(t >= 0.0) + int(t >= 1.0)

    def evaluate(self, t, piece_time=None):
        return 0.1 * np.sin(3.0 * t), 0.3 * np.cos(3.0 * t), -0.9 * np.sin(3.0 * t)


def test_array_form_evaluates_like_the_motion():
    tree = mixed_tree()
    motion = mixed_motion(tree)
    arrays = motion_arrays(motion)
    rng = np.random.default_rng(6)
    times = np.concatenate([rng.uniform(-0.1, 1.1, 400), np.array(motion.knots)])
    worst = np.zeros((3, tree.n_joints))
    scale = np.zeros((3, tree.n_joints))
    for t in times:
        for pt in (t, t - 1e-3, t + 1e-3, motion.side_time(t, "left"), motion.side_time(t, "right")):
            ref = np.array(motion.evaluate(t, piece_time=pt))
            got = arrays.evaluate(t, pt)
            assert np.array_equal(got[:, [0, 3]], ref[:, [0, 3]])  # trapezoids: the same operations
            worst = np.maximum(worst, np.abs(got - ref))
            scale = np.maximum(scale, np.abs(ref))
    # polynomials: the power sums round differently from numpy's matrix product (measured <= 7e-15)
    assert np.all(worst <= 2e-14 * scale), worst / scale
    ends = np.array([0.1, 0.25, 0.3, 0.7])
    steps = arrays.evaluate_steps(0.0, ends)
    t0 = 0.0
    for s, t1 in enumerate(ends):
        pt = motion.piece_time(t0, t1)
        for k, t in enumerate((t0, t0 + 0.5 * (t1 - t0), t1)):
            assert np.all(np.abs(steps[s, k] - np.array(motion.evaluate(t, piece_time=pt))) <= 2e-14 * scale)
        t0 = t1


def test_no_array_form_for_unknown_profiles_or_motion_subclasses():
    tree = mixed_tree()
    custom = JointMotion(tuple(tree.joint_names), np.zeros(4), {"elbow": CustomProfile()}, 0.0, 1.0)
    assert motion_arrays(custom) is None

    class Midpointless(JointMotion):
        def piece_time(self, t0, t1):
            return t0

    plain = mixed_motion(tree)
    assert motion_arrays(Midpointless(plain.joint_names, plain.q0, plain.profiles, 0.0, 1.0)) is None
    assert motion_arrays(plain) is not None


def _run(engine, tree, state, motion, ends, chunk):
    engine.load(tree, state.copy(), 0.0)
    t0 = 0.0
    for i in range(0, len(ends), chunk):
        engine.advance(t0, ends[i:i + chunk], motion)
        t0 = float(ends[i + chunk - 1])
    return engine.state()


def _engines():
    out = [("rw", RWEngine)]
    if importlib.util.find_spec("pinocchio") is not None:
        from adapters.pinocchio import PinocchioEngine

        out.append(("pinocchio", PinocchioEngine))
    return out


@pytest.mark.parametrize("name,cls", _engines(), ids=[n for n, _ in _engines()])
def test_advance_is_step_by_step(name, cls):
    """One advance over many steps == the same steps one call each, bit for bit; a spinning base,
    gravity, every profile kind (knots and breakpoints on the grid)."""
    tree = mixed_tree((0.2, -1.0, 0.5))
    motion = mixed_motion(tree)
    state = TreeState.at_rest(tree.n_joints, position=[0.1, 0.2, 0.3])
    state.base_angular_velocity = np.array([0.3, -0.2, 0.1])
    ends = np.round(np.arange(1, 101) * 0.01, 12)
    a = _run(cls(), tree, state, motion, ends, 10)
    b = _run(cls(), tree, state, motion, ends, 1)
    for field in ("base_position", "base_quat", "base_linear_velocity", "base_angular_velocity", "q", "qd"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert np.linalg.norm(a.base_angular_velocity - state.base_angular_velocity) > 1e-3


@pytest.mark.parametrize("name,cls", _engines(), ids=[n for n, _ in _engines()])
def test_motions_without_array_form_take_the_python_path(name, cls):
    """A profile the compiled evaluation does not know is evaluated in Python: same trajectory as
    the same motion written as a spline-free trapezoid set plus that profile's values."""
    tree = mixed_tree()
    profiles = {"slide": Trapezoid(0.0, 1.0, 0.25, 0.2), "elbow": CustomProfile()}
    custom = JointMotion(tuple(tree.joint_names), np.zeros(4), profiles, 0.0, 1.0)
    # the same sine as a quintic table fine enough that it agrees to 1e-9
    t = np.linspace(0.0, 1.0, 201)
    sine = QuinticSegments(t, 0.1 * np.sin(3 * t), 0.3 * np.cos(3 * t), -0.9 * np.sin(3 * t))
    tabled = JointMotion(tuple(tree.joint_names), np.zeros(4), {"slide": profiles["slide"], "elbow": sine}, 0.0, 1.0)
    state = TreeState.at_rest(tree.n_joints)
    ends = np.round(np.arange(1, 51) * 0.01, 12)
    a = _run(cls(), tree, state, custom, ends, 10)
    b = _run(cls(), tree, state, tabled, ends, 10)
    assert np.abs(a.base_quat - b.base_quat).max() < 1e-9
    assert np.abs(a.base_angular_velocity - b.base_angular_velocity).max() < 1e-8
    assert np.abs(a.base_angular_velocity).max() > 1e-3


def test_rw_compiled_and_numpy_kernels_agree_on_the_mixed_tree():
    tree = mixed_tree((0.2, -1.0, 0.5))
    motion = mixed_motion(tree)
    state = TreeState.at_rest(tree.n_joints)
    state.base_angular_velocity = np.array([0.3, -0.2, 0.1])
    ends = np.round(np.arange(1, 101) * 0.01, 12)
    a = _run(RWEngine(kernel="compiled"), tree, state, motion, ends, 10)
    b = _run(RWEngine(kernel="numpy"), tree, state, motion, ends, 10)
    for field in ("base_position", "base_quat", "base_linear_velocity", "base_angular_velocity"):
        assert np.allclose(getattr(a, field), getattr(b, field), rtol=0, atol=1e-13), field


def test_rw_native_step_is_the_engines_step():
    """The native step does exactly the kernel work of the engine's step (same end state) and does
    not move the engine."""
    tree = mixed_tree()
    motion = mixed_motion(tree)
    eng = RWEngine()
    state = TreeState.at_rest(tree.n_joints)
    state.base_angular_velocity = np.array([0.3, -0.2, 0.1])
    eng.load(tree, state, 0.0)
    eng.advance(0.0, np.array([0.01, 0.02]), motion)
    before = eng.state()
    run = eng.native_step(0.02, 0.03, motion)
    y = run()
    assert np.array_equal(eng.state().base_quat, before.base_quat)
    eng.step(0.02, 0.03, motion)
    after = eng.state()
    assert np.array_equal(y[3:7], after.base_quat) and np.array_equal(y[10:13], after.base_angular_velocity)


def test_pinocchio_native_step_makes_pinocchios_calls_only():
    pin = pytest.importorskip("pinocchio")
    from adapters.pinocchio import PinocchioEngine

    tree = mixed_tree()
    motion = mixed_motion(tree)
    eng = PinocchioEngine()
    eng.load(tree, TreeState.at_rest(tree.n_joints), 0.0)
    before = eng.pinocchio_state()
    run = eng.native_step(0.0, 0.01, motion)
    calls = []
    names = ("rnea", "forwardKinematics", "computeSupportedInertiaByFrame", "exp6", "Jlog6", "SE3ToXYZQUAT", "XYZQUATToSE3")
    originals = {n: getattr(pin, n) for n in names}
    try:
        for n in names:
            setattr(pin, n, (lambda f, n: lambda *a: (calls.append(n), f(*a))[1])(originals[n], n))
        run = eng.native_step(0.0, 0.01, motion)  # binds the counting wrappers
        run()
    finally:
        for n, f in originals.items():
            setattr(pin, n, f)
    assert {n: calls.count(n) for n in names} == {"rnea": 4, "forwardKinematics": 4, "computeSupportedInertiaByFrame": 4,
                                                   "exp6": 4, "Jlog6": 3, "SE3ToXYZQUAT": 4, "XYZQUATToSE3": 1}
    for a, b in zip(before, eng.pinocchio_state()):
        assert np.array_equal(a, b)


# ------------------------------------------------------------------------------------------------
# The Numba cache


def test_cache_goes_to_a_user_directory_when_the_package_is_read_only(tmp_path, monkeypatch):
    module_dir = tmp_path / "pkg"
    module_dir.mkdir()
    (module_dir / "kern.py").write_text(textwrap.dedent("""
        from adapters.jit import njit

        @njit
        def twice(x):
            return 2.0 * x
    """))
    real = jit._writable
    monkeypatch.setattr(jit, "_writable", lambda d: False if module_dir in Path(d).parents or Path(d) == module_dir else real(d))
    monkeypatch.setattr(jit, "_chosen", {})
    monkeypatch.setattr(jit.numba.config, "CACHE_DIR", "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    spec = importlib.util.spec_from_file_location("kern_readonly", module_dir / "kern.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.twice(1.5) == 3.0
    user_dir = tmp_path / "xdg" / "msr-harness" / "numba"
    assert Path(mod.twice._cache.cache_path).is_relative_to(user_dir)
    assert any(user_dir.rglob("kern.twice-*.nbi")) and not any(module_dir.rglob("*.nbi"))
    assert jit.numba.config.CACHE_DIR == ""  # the process setting is restored
    # nothing writable at all: compiled without a cache, never an import error
    monkeypatch.setattr(jit, "_writable", lambda d: False)
    monkeypatch.setattr(jit, "_chosen", {})
    assert jit.cache_directory(str(module_dir / "kern.py")) is False
    assert jit.njit(lambda x: x + 1.0)(1.0) == 2.0


def test_a_change_in_a_called_file_recompiles_the_caller(tmp_path):
    """Numba keys a cached function by its own file; ``depends`` adds the files it calls into."""
    (tmp_path / "dep.py").write_text("from adapters.jit import njit\n\n@njit\ndef value():\n    return 1.0\n")
    (tmp_path / "user.py").write_text(textwrap.dedent("""
        import dep
        from adapters.jit import njit

        @njit(depends=(dep,))
        def through():
            return dep.value() + 10.0
    """))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(ROOT)]), NUMBA_CACHE_DIR=str(tmp_path / "cache"))

    def result():
        out = subprocess.run([sys.executable, "-c", "import user; print(user.through())"], env=env, cwd=tmp_path,
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        return float(out.stdout)

    assert result() == 11.0
    assert any((tmp_path / "cache").rglob("user.through-*.nbi"))  # cached
    (tmp_path / "dep.py").write_text("from adapters.jit import njit\n\n@njit\ndef value():\n    return 2.0\n")
    assert result() == 12.0


def test_a_compiled_c_callback_is_cached_per_closure_value_and_recompiled_on_a_change(tmp_path):
    """``cfunc``: a closure compiled for two values gives two C functions (Numba keys the cache by
    the closure's values), both loaded from the cache by a second process; a change in a file it
    calls into (``depends``) recompiles it."""
    (tmp_path / "dep.py").write_text("from adapters.jit import njit\n\n@njit\ndef value():\n    return 1.0\n")
    (tmp_path / "user.py").write_text(textwrap.dedent("""
        import ctypes
        import dep
        from numba import types
        from adapters.jit import cfunc

        def make(k):
            def f(x):
                return dep.value() + x * k
            return cfunc(f, types.float64(types.float64), depends=(dep,))

        def results():
            out = []
            for k in (2.0, 3.0):
                c = make(k)
                out.append(ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_double)(c.address)(10.0))
                out.append(c.cache_hits)
            return out
    """))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), str(ROOT)]), NUMBA_CACHE_DIR=str(tmp_path / "cache"))

    def results():
        out = subprocess.run([sys.executable, "-c", "import user; print(*user.results())"], env=env, cwd=tmp_path,
                             capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        return [float(v) for v in out.stdout.split()]

    assert results() == [21.0, 0.0, 31.0, 0.0]  # compiled
    assert results() == [21.0, 1.0, 31.0, 1.0]  # both from the cache
    (tmp_path / "dep.py").write_text("from adapters.jit import njit\n\n@njit\ndef value():\n    return 2.0\n")
    assert results() == [22.0, 0.0, 32.0, 0.0]


def test_precompile_groups_run_the_engines_calls():
    from adapters.precompile import GROUPS, compile_group, main

    for group in GROUPS:
        assert compile_group(group) >= 0.0
    with pytest.raises(ValueError, match="unknown kernel group"):
        compile_group("fortran")
    with pytest.raises(SystemExit):
        main(["fortran"])


@pytest.mark.parametrize("name,cls", _engines(), ids=[n for n, _ in _engines()])
def test_a_subclass_step_is_called_for_every_step(name, cls):
    """An engine subclass that wraps ``step`` (fault injection, timing) sees every step of the run
    loop's ``advance`` calls, and its ``super().step`` still steps."""

    class Counting(cls):
        steps = 0

        def step(self, t0, t1, motion):
            type(self).steps += 1
            super().step(t0, t1, motion)

    tree = mixed_tree()
    motion = mixed_motion(tree)
    ends = np.round(np.arange(1, 21) * 0.01, 12)
    a = _run(Counting(), tree, TreeState.at_rest(tree.n_joints), motion, ends, 10)
    b = _run(cls(), tree, TreeState.at_rest(tree.n_joints), motion, ends, 10)
    assert Counting.steps == 20
    assert np.array_equal(a.base_quat, b.base_quat)


def test_rw_record_block_matches_its_per_sample_calls():
    """``record_block`` on a tree with turning and sliding joints and every profile kind (breakpoints
    inside the block, two torque rows at a breakpoint sample, a first sample before any step) gives
    what advance, body_states, state and joint_torques give sample by sample; a motion with no array
    form is not recorded in blocks."""
    from adapters.base import SampleBlock

    tree = mixed_tree()
    motion = mixed_motion(tree)
    state = TreeState.at_rest(tree.n_joints)
    state.base_angular_velocity[:] = (0.1, -0.2, 0.05)
    ends = np.round(np.arange(1, 101) * 0.01, 12)
    sample_steps = np.array([0, 5, 10, 20, 25, 30, 60, 100], dtype=np.int64)
    sample_t = np.array([0.0] + [float(ends[k - 1]) for k in sample_steps[1:]])
    # two rows at t = 0.3 (a breakpoint of 'slide' / 'elbow'): left and right pieces
    rows_per_sample = [1, 1, 1, 1, 1, 2, 1, 1]
    row_bounds = np.concatenate([[0], np.cumsum(rows_per_sample)]).astype(np.int64)
    piece_times = []
    for t, k in zip(sample_t, rows_per_sample):
        piece_times += [motion.side_time(t, "left"), motion.side_time(t, "right")] if k == 2 else [t]
    piece_times = np.array(piece_times)
    S, N, n, rows = len(sample_t), tree.n_bodies, tree.n_joints, int(row_bounds[-1])
    block = SampleBlock(ends, sample_steps, sample_t, row_bounds, piece_times, np.empty((S, N, 3, 3)),
                        *(np.empty((S, N, 3)) for _ in range(4)), np.empty((S, n)), np.empty((S, n)),
                        np.empty((rows, n)))
    eng = RWEngine()
    eng.load(tree, state.copy(), 0.0)
    assert eng.records_blocks(motion)
    eng.record_block(0.0, block, motion)
    assert block.filled == S and block.steps == 100

    ref = RWEngine()
    ref.load(tree, state.copy(), 0.0)
    done, t0 = 0, 0.0
    for s, k in enumerate(sample_steps):
        if k > done:
            ref.advance(t0, ends[done:k], motion)
            done, t0 = k, float(ends[k - 1])
        bs, st = ref.body_states(), ref.state()
        for name in ("R", "origin", "com", "v", "w"):
            np.testing.assert_array_equal(getattr(block, name)[s], getattr(bs, name), err_msg=f"{name} at {s}")
        np.testing.assert_array_equal(block.q[s], st.q)
        np.testing.assert_array_equal(block.qd[s], st.qd)
        for r in range(row_bounds[s], row_bounds[s + 1]):
            np.testing.assert_array_equal(block.tau[r], ref.joint_torques(sample_t[s], motion, piece_times[r]))
    assert np.array_equal(eng.state().base_quat, ref.state().base_quat)
    custom = JointMotion(tuple(tree.joint_names), np.zeros(4), {"elbow": CustomProfile()}, 0.0, 1.0)
    assert not eng.records_blocks(custom)
