"""Fixed-step classical RK4 for the free base under prescribed joint motion.

The integrated state is the base's: position r0 of hinge H1 (base frame origin), orientation as a
unit quaternion (w, x, y, z) (renormalised at the end of every step), world linear velocity v0 and
world angular velocity w0.  The joints are not integrated: at every RK4 stage time the prescribed
profile gives (q, q', q''), with the profile piece chosen by the step's ``piece_time`` (its midpoint),
so a stage at a step end that lands on a breakpoint uses the step's own (left-side) acceleration and
the integrand is smooth within each step.

:class:`Stepper` forms the joint-only terms once per distinct stage time (see
:class:`adapters.rw.dynamics.RWConfiguration`) -- compiled (:func:`adapters.rw.kernel.configuration`)
or in matrix form (:func:`adapters.rw.dynamics.configuration`) -- and runs the RK4 stages in
:func:`adapters.rw.kernel.rk4_step`; :meth:`Stepper.advance` runs every step between two samples in
one compiled call (:func:`adapters.rw.kernel.advance`, the motion evaluated inside from its arrays,
:mod:`adapters.compiled_motion`) when the form is compiled and the motion has an array form, and
step by step otherwise.  :func:`base_rates` is the same right-hand side from the world-frame
formulation, for checks.
"""
from __future__ import annotations

import bisect

import numpy as np

from adapters.compiled_motion import motion_arrays
from adapters.rw import kernel
from adapters.rw.dynamics import configuration, kinematics, mixed_dynamics
from adapters.rw.matrices import RWModel


def quat_to_rotation(qt: np.ndarray) -> np.ndarray:
    """Rotation matrix of a (not necessarily unit) quaternion, normalised first (Python floats)."""
    w, x, y, z = qt.tolist()
    s = 1.0 / (w * w + x * x + y * y + z * z)
    return np.array(
        [
            [1 - 2 * s * (y * y + z * z), 2 * s * (x * y - w * z), 2 * s * (x * z + w * y)],
            [2 * s * (x * y + w * z), 1 - 2 * s * (x * x + z * z), 2 * s * (y * z - w * x)],
            [2 * s * (x * z - w * y), 2 * s * (y * z + w * x), 1 - 2 * s * (x * x + y * y)],
        ]
    )


def quat_rate(qt: np.ndarray, w_world: np.ndarray) -> np.ndarray:
    """q' = 1/2 (0, w) (x) q for a world-frame angular velocity (q rotates body into world)."""
    qw, qx, qy, qz = qt.tolist()
    wx, wy, wz = w_world.tolist()
    return 0.5 * np.array(
        [
            -wx * qx - wy * qy - wz * qz,
            wx * qw + wy * qz - wz * qy,
            wy * qw + wz * qx - wx * qz,
            wz * qw + wx * qy - wy * qx,
        ]
    )


def base_rates(model: RWModel, y: np.ndarray, q, qd, qdd, gravity=None) -> np.ndarray:
    """dy/dt of the packed base state for the joint state (q, q', q'') (world-frame formulation)."""
    quat = y[3:7]
    v0 = y[7:10]
    w0 = y[10:13]
    kin = kinematics(model, y[0:3], quat_to_rotation(quat), v0, w0, q, qd)
    acc, _ = mixed_dynamics(model, kin, qdd, gravity, torques=False)
    return np.concatenate([v0, quat_rate(quat, w0), acc])


class Stepper:
    """RK4 steps of the base state for one tree.

    ``form``: "compiled" (the kernel's O(N) recursions) or "numpy" (the matrix form with the path
    matrix); both give the packed configuration of :mod:`adapters.rw.kernel`, and the stages are the
    kernel's either way.  Configurations are cached by (stage time, profile piece) for the motion in
    use: a configuration is a function of the prescribed motion at that time and piece only, and a
    step's t0 is the previous step's t1 (reused unless a breakpoint separates the two steps' pieces)."""

    FORMS = ("compiled", "numpy")

    def __init__(self, model: RWModel, gravity=None, form: str = "compiled"):
        if form not in self.FORMS:
            raise ValueError(f"unknown configuration form {form!r} ({', '.join(self.FORMS)})")
        self.form = form
        self.model = model
        self._args = (
            np.ascontiguousarray(model.parent, dtype=np.int64),
            np.ascontiguousarray(model.axes),
            np.ascontiguousarray(model.joint_origin),
            np.ascontiguousarray(model.com),
            np.ascontiguousarray(model.inertia),
            np.ascontiguousarray(model.mass),
            np.ascontiguousarray(model.mass_moments),
            np.ascontiguousarray(model.prismatic, dtype=np.bool_),
            np.ascontiguousarray(model.subtree_mass),
            float(model.total_mass),
        )
        g = np.zeros(3) if gravity is None else np.asarray(gravity, dtype=float)
        self._gravity = np.ascontiguousarray(g)
        self._has_gravity = bool(np.any(g != 0.0))
        self._motion = None
        self._breakpoints: tuple = ()
        self._items: dict = {}
        self.configurations = 0  # configurations computed by the Python path (cache misses)
        self._arrays_motion = None  # the motion whose arrays are in _arrays (None: none yet)
        self._arrays = None
        self._key = np.array([np.nan, -1.0])  # compiled path: [t, piece] of the configuration in _cache
        self._cache = np.empty(kernel.CFG_SIZE)
        self._joints = np.empty((3, model.n_joints))

    def motion_arrays(self, motion):
        """The array form of ``motion`` for the compiled path (None: the Python path steps it)."""
        if motion is not self._arrays_motion:
            self._arrays_motion = motion
            self._arrays = motion_arrays(motion) if self.form == "compiled" else None
            self._key[:] = (np.nan, -1.0)
        return self._arrays

    def advance(self, y: np.ndarray, t0: float, ends: np.ndarray, motion) -> tuple[int, np.ndarray | tuple]:
        """RK4 steps from ``t0`` through ``ends`` (increasing), ``y`` updated in place.  Returns the
        steps done (fewer than ``len(ends)`` when a step gives a non-finite state; ``y`` then holds the
        last finite one) and (q, q', q'') at the last end done."""
        arrays = self.motion_arrays(motion)
        if arrays is not None:
            done = kernel.advance(y, float(t0), ends, *arrays.args, arrays.breakpoints, *self._args, self._gravity,
                                  self._has_gravity, self._cache, self._key, self._joints)
            return done, self._joints
        joints = None
        for i, t1 in enumerate(ends):
            t1 = float(t1)
            y1, joints1 = self.step(y, t0, t1, motion)
            if not np.all(np.isfinite(y1)):
                return i, joints
            y[:] = y1
            joints, t0 = joints1, t1
        return len(ends), joints

    def _config(self, motion, t: float, pt: float) -> tuple[np.ndarray, tuple]:
        key = (t, bisect.bisect_right(self._breakpoints, pt))
        hit = self._items.get(key)
        if hit is not None:
            return hit
        joints = motion.evaluate(t, piece_time=pt)
        q, qd, qdd = (np.ascontiguousarray(x, dtype=float) for x in joints)
        if self.form == "compiled":
            cfg = np.empty(kernel.CFG_SIZE)
            kernel.configuration(*self._args, q, qd, qdd, cfg)
        else:
            cfg = configuration(self.model, q, qd, qdd).packed()
        self.configurations += 1
        if len(self._items) >= 4:
            self._items.pop(next(iter(self._items)))
        self._items[key] = (cfg, joints)
        return cfg, joints

    def step(self, y: np.ndarray, t0: float, t1: float, motion) -> tuple[np.ndarray, tuple]:
        """(base state at t1, the motion's (q, q', q'') at t1 on the step's piece)."""
        if motion is not self._motion:
            self._motion = motion
            self._breakpoints = tuple(motion.breakpoints)
            self._items = {}
        h = t1 - t0
        pt = motion.piece_time(t0, t1)
        c0, _ = self._config(motion, t0, pt)
        cm, _ = self._config(motion, t0 + 0.5 * h, pt)
        c1, joints1 = self._config(motion, t1, pt)
        y1 = kernel.rk4_step(y, h, c0, cm, c1, self._args[-1], self._gravity, self._has_gravity)
        return y1, joints1
