"""The engine interface every adapter implements, and the registry of engines by name.

Semantics (prescribed motion of a free-floating tree):

* ``load(tree, state, t)`` builds the engine's model of the canonical tree (zero gravity unless
  ``tree.gravity`` says otherwise) and sets the state (harness conventions: world frame, base
  quaternion (w, x, y, z), base velocity of the base frame origin = base CoM).
* ``step(t0, t1, motion)`` advances one integration step.  Module joints follow the prescribed
  ``motion`` (q, q', q'' from :class:`harness.model.motion.JointMotion`, choosing the profile piece with
  ``motion.piece_time(t0, t1)``); the base is free and unactuated; the engine computes the base's
  response and the joint torques that produce the motion.
* ``state()`` returns a :class:`TreeState`; ``body_states()`` the world-frame state of every body,
  read from the engine's own link states where it has them.
* ``joint_torques(t, motion, piece_time)`` the joint torques (N m, tree joint order) that produce
  the prescribed motion at the current state at time ``t``, with the motion's acceleration taken
  from the smooth piece that contains ``piece_time`` (at a profile breakpoint the run loop asks for
  both sides, ``motion.side_time(t, "left")`` and ``"right"``: the side is decided there, once).  An engine that can only report the torque it applied during
  the last step says so in ``torque_semantics``.

A topology event is handled by the harness: it reads ``body_states()``, builds the new tree, transfers
the state and calls ``load`` again.

Blocks of samples: an engine that can advance through many samples and record them in one call of
its own (a compiled loop) says so with ``records_blocks(motion)`` and implements
``record_block(t0, block, motion)``, which fills a :class:`SampleBlock` exactly as the run loop's
per-sample calls would (``advance`` to each sample, then ``body_states``, ``state`` and
``joint_torques`` at its output rows).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState


class EngineError(RuntimeError):
    """An engine failed (import error, crash, divergence); the message is one line."""


def one_line(exc: BaseException, limit: int | None = None) -> str:
    """An exception's text (an engine's C++ message may span lines) on one line, at most ``limit``
    characters; its type name when it has no text."""
    text = " ".join(str(exc).split())
    text = text[:limit] if limit is not None else text
    return text or type(exc).__name__


def failure_message(exc: BaseException) -> str:
    """The one-line message for an engine that raised: an EngineError's own text, anything else
    prefixed with its type (a bare ValueError from deep inside an engine says little alone)."""
    lines = f"{exc}".strip().splitlines()
    text = lines[0] if lines else type(exc).__name__
    return text if isinstance(exc, EngineError) else f"{type(exc).__name__}: {text}"


def close_quietly(engine: "Engine | None") -> None:
    """Release an engine after a run that may have failed; a failing close() hides nothing more."""
    if engine is not None:
        try:
            engine.close()
        except Exception:
            pass


@dataclass
class SampleBlock:
    """Consecutive samples of one stage for :meth:`Engine.record_block`: the steps to take, where the
    samples fall among them, and the run's record arrays (views) to fill.

    Sample ``s`` is recorded after the first ``sample_steps[s]`` of ``step_ends`` (0: before any
    step); its output rows are ``row_bounds[s]:row_bounds[s + 1]``, each with its piece time
    ``row_piece_time[row]`` for the torques at ``sample_t[s]``.  ``q`` gets the tree's joint values
    (without the joints' offsets).  The engine sets ``filled`` to the samples it recorded and
    ``steps`` to the steps it took (both as far as it got when it raises)."""

    step_ends: np.ndarray  # (steps,)
    sample_steps: np.ndarray  # (S,) int64, non-decreasing
    sample_t: np.ndarray  # (S,)
    row_bounds: np.ndarray  # (S + 1,) int64
    row_piece_time: np.ndarray  # (rows,)
    R: np.ndarray  # (S, N, 3, 3)
    origin: np.ndarray  # (S, N, 3)
    com: np.ndarray  # (S, N, 3)
    v: np.ndarray  # (S, N, 3)
    w: np.ndarray  # (S, N, 3)
    q: np.ndarray  # (S, n)
    qd: np.ndarray  # (S, n)
    tau: np.ndarray  # (rows, n)
    filled: int = 0
    steps: int = 0

    @property
    def n_samples(self) -> int:
        return len(self.sample_t)


#: the per-sample methods a block recording replaces (see :func:`keeps_methods`)
SAMPLE_METHODS = ("step", "state", "body_states", "joint_torques")


def keeps_methods(engine: "Engine", cls: type, names=SAMPLE_METHODS) -> bool:
    """Whether ``engine``'s class keeps ``cls``'s own ``names`` methods: a subclass that wraps one of
    them (fault injection, counting) must see every call, so it is not recorded in blocks."""
    own = type(engine)
    return all(getattr(own, m) is getattr(cls, m) for m in names)


class Engine(ABC):
    name: ClassVar[str] = "engine"
    #: nominal order of the integrator (for convergence checks and reports)
    nominal_order: ClassVar[int] = 1
    #: "step" engines integrate with the harness's fixed step; "adaptive" ones only need the output grid
    stepping: ClassVar[str] = "step"
    torque_semantics: ClassVar[str] = "inverse dynamics at the current state"

    def __init__(self, dt: float = 1e-3, **options):
        self.dt = float(dt)
        self.options = options
        self.tree: MultibodyTree | None = None

    @abstractmethod
    def load(self, tree: MultibodyTree, state: TreeState, t: float = 0.0) -> None: ...

    @abstractmethod
    def step(self, t0: float, t1: float, motion: JointMotion) -> None: ...

    def advance(self, t0: float, ends, motion: JointMotion) -> None:
        """Steps from ``t0`` through the end points ``ends`` (increasing) in turn: the run loop's call
        between two samples.  Engines that can advance several steps per call override it."""
        for t1 in ends:
            t1 = float(t1)
            self.step(t0, t1, motion)
            t0 = t1

    @abstractmethod
    def state(self) -> TreeState: ...

    def body_states(self) -> BodyStates:
        from harness.model.kinematics import body_states

        return body_states(self.tree, self.state())

    @abstractmethod
    def joint_torques(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray: ...

    def records_blocks(self, motion: JointMotion) -> bool:
        """Whether :meth:`record_block` can record blocks of samples of ``motion`` (default: no; the run
        loop then calls ``advance``, ``body_states``, ``state`` and ``joint_torques`` per sample)."""
        return False

    def record_block(self, t0: float, block: SampleBlock, motion: JointMotion) -> None:
        """Advance from ``t0`` through ``block.step_ends``, recording every sample of ``block`` (see
        :class:`SampleBlock`) in one call; only called when :meth:`records_blocks` is true."""
        raise NotImplementedError(f"{self.name}: no block recording")

    def native_step(self, t0: float, t1: float, motion: JointMotion):
        """A zero-argument callable that makes exactly the engine library's own calls of one
        integration step [t0, t1] of ``motion`` from the loaded state, with its inputs (joint values
        at the stage times, work arrays) prepared when it is made; it can be called repeatedly and
        need not advance the engine.  The bench times it as the engine's native cost per step.
        None (this default): the adapter provides no native measure."""
        return None

    def close(self) -> None:
        pass

    @classmethod
    def available(cls) -> bool:
        """Whether the engine's library is installed (adapters whose module imports without it say so)."""
        return True

    @classmethod
    def versions(cls) -> dict:
        return {}
