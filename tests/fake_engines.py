"""Test-only engines for the isolation, nightly, history and bench tests: a real engine (Pinocchio)
that segfaults, hangs, produces NaN, or runs a slightly different model, from a given simulated time
on, or refuses every model; Pinocchio with or without a ``native_step`` (the bench's native measure); and the R-W engine
recording blocks of samples that turn NaN.

Used through engine specs such as ``crash=fake_engines:CrashEngine`` (see harness.ops.isolation); the
child process imports this module through the parent's ``sys.path``.
"""
from __future__ import annotations

import ctypes
import dataclasses
import os
import signal
import time

import numpy as np

from adapters.base import EngineError
from adapters.pinocchio import PinocchioEngine
from adapters.rw.adapter import RWEngine


class CrashEngine(PinocchioEngine):
    """Dies inside native code once the simulated time reaches ``at`` (s): ``how`` = 'segv' reads
    address 0 through ctypes (a real segmentation fault), 'kill' sends itself SIGSEGV, 'exit' calls
    os._exit(3) (an engine library that calls exit())."""

    name = "crash"

    def __init__(self, dt: float = 1e-3, at: float = 0.3, how: str = "segv", **options):
        super().__init__(dt, **options)
        self.at, self.how = float(at), how

    def step(self, t0, t1, motion):
        if t1 >= self.at:
            if self.how == "segv":
                ctypes.string_at(0)
            elif self.how == "kill":
                os.kill(os.getpid(), signal.SIGSEGV)
            else:
                os._exit(3)
        super().step(t0, t1, motion)


class BrokenEngine(PinocchioEngine):
    """Refuses every model at ``load``, as an engine whose library fails to build it: one engine whose
    every measurement fails (the bench goes on)."""

    name = "broken"

    def load(self, tree, state, t=0.0):
        raise EngineError("broken: the engine library refused the model")


class HangEngine(PinocchioEngine):
    """Stops making progress (sleeps) once the simulated time reaches ``at``; writes its pid to
    ``pidfile`` first when given (so a test can check that the process is gone afterwards)."""

    name = "hang"

    def __init__(self, dt: float = 1e-3, at: float = 0.3, pidfile: str | None = None, **options):
        super().__init__(dt, **options)
        self.at = float(at)
        self.pidfile = pidfile

    def step(self, t0, t1, motion):
        if t1 >= self.at:
            if self.pidfile:
                with open(self.pidfile + ".tmp", "w") as f:
                    f.write(str(os.getpid()))
                os.replace(self.pidfile + ".tmp", self.pidfile)
            time.sleep(3600)
        super().step(t0, t1, motion)


class NaNEngine(PinocchioEngine):
    """Its base angular velocity becomes NaN once the simulated time reaches ``at``."""

    name = "nan"

    def __init__(self, dt: float = 1e-3, at: float = 0.3, **options):
        super().__init__(dt, **options)
        self.at = float(at)
        self._t1 = 0.0

    def step(self, t0, t1, motion):
        super().step(t0, t1, motion)
        self._t1 = t1

    def body_states(self):
        bs = super().body_states()
        if self._t1 >= self.at:
            bs.w[0] = np.nan
        return bs


class ScaledPlatformEngine(PinocchioEngine):
    """Pinocchio on a model whose base body inertia is scaled by ``inertia_scale``: a stand-in for an
    engine release that changed the result (the base attitude grows as the base inertia shrinks)."""

    name = "scaled"

    def __init__(self, dt: float = 1e-3, inertia_scale: float = 1.0, **options):
        super().__init__(dt, **options)
        self.inertia_scale = float(inertia_scale)

    def load(self, tree, state, t=0.0):
        base = tree.bodies[0]
        base = dataclasses.replace(base, inertia=base.inertia * self.inertia_scale)
        super().load(dataclasses.replace(tree, bodies=(base,) + tuple(tree.bodies[1:])), state, t)

    @classmethod
    def versions(cls):
        return {**PinocchioEngine.versions(), "fake-scaled": "1"}


class NativeStepEngine(PinocchioEngine):
    """Pinocchio whose native step is its adapter's own ``step`` (for the bench's native measure)."""

    name = "native"

    def native_step(self, t0, t1, motion):
        return lambda: PinocchioEngine.step(self, t0, t1, motion)


class NoNativeStepEngine(PinocchioEngine):
    """Pinocchio declaring that it has no native step (``native_step`` gives None)."""

    name = "no-native"

    def native_step(self, t0, t1, motion):
        return None


class NativeNotImplementedEngine(PinocchioEngine):
    """Pinocchio whose ``native_step`` raises NotImplementedError."""

    name = "native-not-implemented"

    def native_step(self, t0, t1, motion):
        raise NotImplementedError("no native step for this engine")


class BlockNaNEngine(RWEngine):
    """The R-W engine recording blocks of samples (``record_block``), with every sample at or after
    ``at`` given a NaN base angular velocity."""

    name = "block-nan"

    def __init__(self, dt: float = 1e-3, at: float = 0.3, **options):
        super().__init__(dt, **options)
        self.at = float(at)

    def record_block(self, t0, block, motion):
        super().record_block(t0, block, motion)
        late = block.sample_t[:block.filled] >= self.at - 1e-12
        block.w[:block.filled][late, 0] = np.nan
