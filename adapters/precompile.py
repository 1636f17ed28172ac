"""Compile the adapters' Numba kernels ahead of the first run and cache them: ``python -m adapters.precompile``.

The first process that runs an engine with compiled kernels compiles them (seconds of CPU, mostly
Numba's typing of the R-W kernel); every later process loads them from the on-disk cache
(:mod:`adapters.jit`).  This module makes that first compilation a separate, parallel step (after an
install, in an image build, before a benchmark): each group of kernels is compiled in its own worker
process by running the engines' own calls on a small tree with a turning and a sliding joint, so the
cached signatures are exactly the ones the engines use.  The groups share a few small functions (the
motion evaluation), which each worker compiles for itself.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np

#: kernel groups -> what they compile
GROUPS = {
    "rw-steps": "R-W stepping: adapters.rw.kernel.advance (configurations, RK4, motion evaluation)",
    "rw-samples": "R-W samples: adapters.rw.kernel.forward_kinematics, mixed_dynamics, the motion at a sample",
    "pinocchio": "Pinocchio adapter: the stage arithmetic and the batched stage joint values",
    "reference": "reference: the compiled recursions of harness.model.compiled_recursions (momentum map, body "
                 "states, Newton-Euler torques) and the motion's array form",
    "mujoco": "MuJoCo adapter: the compiled control callback (adapters.mujoco_control) and its mixed-dynamics kernel",
}


def _small_case():
    """A base, a turning joint and a sliding joint, and a trapezoid motion of both."""
    from harness.model.motion import JointMotion, Trapezoid
    from harness.model.tree import Body, Joint, MultibodyTree, TreeState

    inertia = np.diag([1.0, 1.2, 0.9])
    bodies = (Body("base", 10.0, np.zeros(3), inertia), Body("arm", 1.0, np.array([0.1, 0.0, 0.0]), 0.01 * inertia),
              Body("slider", 0.5, np.array([0.0, 0.05, 0.0]), 0.005 * inertia))
    joints = (Joint("turn", None, 0, 1, np.array([0.0, 0.0, 1.0]), np.array([0.5, 0.0, 0.0])),
              Joint("slide", None, 1, 2, np.array([1.0, 0.0, 0.0]), np.array([0.2, 0.0, 0.0]), kind="prismatic"))
    tree = MultibodyTree(bodies, joints, np.zeros(3), "precompile")
    motion = JointMotion(tuple(tree.joint_names), np.zeros(2),
                         {"turn": Trapezoid(0.0, 1.0, 0.25, 0.5), "slide": Trapezoid(0.0, 1.0, 0.25, 0.05)}, 0.0, 1.0)
    return tree, TreeState.at_rest(2), motion


def compile_group(name: str) -> float:
    """Compile (or load from the cache) one group of kernels in this process; its CPU seconds."""
    if name not in GROUPS:
        raise ValueError(f"unknown kernel group {name!r} ({', '.join(GROUPS)})")
    start = time.process_time()
    tree, state, motion = _small_case()
    ends = np.array([0.01, 0.02])
    N, n = tree.n_bodies, tree.n_joints

    def block():
        from adapters.base import SampleBlock

        return SampleBlock(ends, np.array([0, 2]), np.array([0.0, 0.02]), np.array([0, 1, 2]), np.array([0.0, 0.015]),
                           np.empty((2, N, 3, 3)), *(np.empty((2, N, 3)) for _ in range(4)), np.empty((2, n)),
                           np.empty((2, n)), np.empty((2, n)))

    if name == "rw-steps":
        from adapters.rw.adapter import RWEngine

        eng = RWEngine(dt=0.01)
        eng.load(tree, state)
        eng.advance(0.0, ends, motion)
    elif name == "rw-samples":
        from adapters.rw.adapter import RWEngine

        eng = RWEngine(dt=0.01)
        eng.load(tree, state)
        eng.body_states()
        eng.joint_torques(0.0, motion, 0.005)
        eng.record_block(0.0, block(), motion)
    elif name == "reference":
        from adapters.reference import ReferenceEngine

        eng = ReferenceEngine(dt=0.01)
        eng.load(tree, state)
        eng.record_block(0.0, block(), motion)
    elif name == "mujoco":
        import mujoco  # noqa: F401 - ImportError: the group is skipped
        from adapters.mujoco import MujocoEngine

        eng = MujocoEngine(dt=0.01)
        eng.load(tree, state)
        eng.advance(0.0, ends, motion)
        eng.joint_torques(0.0, motion, 0.005)
        if eng._compiled is None:
            raise RuntimeError(f"mujoco: the compiled control callback was not built: {eng.control_note}")
    else:
        from adapters.pinocchio import PinocchioEngine

        eng = PinocchioEngine(dt=0.01)
        eng.load(tree, state)
        eng.advance(0.0, ends, motion)
    return time.process_time() - start


def precompile(groups=tuple(GROUPS), jobs: int | None = None) -> dict[str, float]:
    """Compile ``groups`` in ``jobs`` worker processes (default: one per group, at most the CPU
    count); CPU seconds per group.  A group whose engine library is missing is skipped (NaN)."""
    groups = tuple(groups)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(groups)))
    with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn")) as pool:
        futures = {g: pool.submit(_compile_or_skip, g) for g in groups}
        return {g: f.result() for g, f in futures.items()}


def _compile_or_skip(name: str) -> float:
    try:
        return compile_group(name)
    except ImportError:
        return float("nan")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m adapters.precompile", description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per group, at most the CPU count)")
    parser.add_argument("groups", nargs="*", help=f"kernel groups: {', '.join(GROUPS)} (default: all)")
    args = parser.parse_args(argv)
    unknown = [g for g in args.groups if g not in GROUPS]
    if unknown:
        parser.error(f"unknown kernel group {unknown[0]!r} (groups: {', '.join(GROUPS)})")
    start = time.perf_counter()
    seconds = precompile(args.groups or tuple(GROUPS), args.jobs)
    for g, s in seconds.items():
        print(f"{g:12s} {'skipped (library not installed)' if s != s else f'{s:6.2f} s CPU'}  {GROUPS[g]}")
    print(f"done in {time.perf_counter() - start:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
