"""MuJoCo (4.x) adapter: the canonical tree built with ``mujoco.MjSpec``, prescribed joint motion by
mixed dynamics inside MuJoCo's control callback, base free.

Model
-----
* one body per tree body, nested as in the tree: the base under the world body at the state's base
  pose with a free joint, every child at ``joint.origin`` in its parent with identity orientation and
  at its origin a hinge about ``joint.axis`` (a revolute tree joint) or a slide along it (a
  prismatic one); element names are the tree's, prefixed (see :func:`build_spec`); every MuJoCo body frame *is*
  the canonical body frame (checked against :func:`harness.model.kinematics.body_states` in the tests);
* explicit inertials (``mass``, ``ipos = body.com``, ``fullinertia`` = the inertia about the CoM in the
  body frame; ``inertiafromgeom`` off), no geoms at all (nothing can collide), contacts disabled, zero
  damping, armature, friction loss and stiffness (checked on the compiled model);
* ``opt.gravity = tree.gravity`` (MuJoCo's default is Earth gravity), ``opt.integrator`` RK4 (default,
  ``nominal_order = 4``) or Euler (option ``integrator="euler"``, MuJoCo's semi-implicit Euler, first
  order; MuJoCo's own default is Euler with a 2 ms step); ``opt.timestep`` is set to ``t1 - t0`` at every
  step; MuJoCo's auto-reset on a bad state is disabled so a divergence surfaces as an
  :class:`EngineError` instead of a silent reset.

Coordinates (measured on mujoco 4.0.1 and 4.1.0, see tests/test_mujoco.py)
-------------------------------------------------------------
Free joint: ``qpos = [x y z, qw qx qy qz]`` (world position of the body frame origin, quaternion
body -> world, the harness's order), ``qvel = [v (world, of the body frame origin), w (body frame)]``.
So the harness's ``[v, w_world, qd]`` maps to MuJoCo's velocity by ``w_body = R^T w_world``.  Hinge and slide
coordinates are addressed through ``jnt_qposadr`` / ``jnt_dofadr`` of the joints' ids (MuJoCo orders dofs
depth-first over the body tree, which need not be the tree's joint order).

Prescribed motion
-----------------
MuJoCo has no "kinematic joint" for a free-floating tree, and position servos track badly (a
probe: 0.07 deg at gain 1e5, wrong torques).  Instead ``mujoco.set_mjcb_control`` installs a callback
that MuJoCo calls inside ``mj_forward`` at *every* integrator stage (4 per RK4 step, at the stage's
time and state, after the position and velocity stages: the mass matrix ``M`` and the bias forces
``qfrc_bias`` are those of the stage).  With ``qdd`` the profile's acceleration (on the step's piece),
the mixed dynamics of ``M qacc + qfrc_bias - qfrc_passive = [0; tau]`` give

    a_base = -M_bb^-1 (M_bj qdd + h_b),     tau = M_jb a_base + M_jj qdd + h_j,

and ``qfrc_applied = [0; tau]`` makes MuJoCo's own forward dynamics return exactly ``qdd`` on the joints
and the free-floating response on the base (computed by the compiled kernel
:func:`adapters.mixed_dynamics.mixed_torques` from ``mj_fullM`` and MjData's force arrays).  The
callback is global to the process: it is installed at the start of each ``step``/``advance`` call and
removed (``set_mjcb_control(None)``) when the call ends, also on an error, and again in ``close``.

Stepping: ``advance`` hands runs of equal steps on one profile piece to one ``mj_step(model, data,
nstep)`` call, so between two samples of a run MuJoCo steps in C.  The callback is compiled
(:mod:`adapters.mujoco_control`, option ``control="compiled"``, the default) for every motion with an
array form (:mod:`adapters.compiled_motion`: trapezoids, cubic splines, quintic segments): no Python
runs inside the step.  For trapezoids its numbers are the Python callback's bit for bit; a spline is
evaluated at each stage's time by the compiled power sums, equal to the Python callback's to
round-off (1.6e-11 at most over every column of the planned 30 s-stage paper mission).  A motion with
no array form (a ``JointMotion`` subclass with its own ``evaluate``), or a MuJoCo build where the
compiled callback cannot find its data (``control_note`` says why), uses the Python callback, which
costs about 3 us a stage before it does any work.  UR5 on its platform at dt = 1 ms: 17 us per step
in ``advance`` against 12.6 us for MuJoCo's bare ``mj_step`` (:meth:`MujocoEngine.native_step`),
30 us with the Python callback; with cubic splines on every joint 18 us against 61 us.
"""
from __future__ import annotations

import bisect
import math

import numpy as np

from adapters.base import Engine, EngineError
from adapters.stepping import piecewise_constant, step_runs
from adapters.compiled_motion import motion_arrays
from adapters.mixed_dynamics import mixed_torques
from adapters.mujoco_control import compiled_control
from harness.model.conventions import quat_to_matrix
from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState

try:  # the adapter module imports without mujoco; the engine then reports it
    import mujoco as _mj
except ImportError:  # pragma: no cover - depends on the environment
    _mj = None

#: MuJoCo's warnings of a bad state (name, index)
_BAD_STATE_WARNINGS = tuple((w, int(getattr(_mj.mjtWarning, w))) for w in ("mjWARN_BADQACC", "mjWARN_BADQVEL", "mjWARN_BADQPOS")) \
    if _mj is not None else ()
_INTEGRATORS = {"rk4": ("mjINT_RK4", 4), "euler": ("mjINT_EULER", 1)}
#: control callbacks: compiled (adapters.mujoco_control; the Python one where it cannot be used) or Python
CONTROLS = ("compiled", "python")


#: tree joint kind -> MuJoCo joint type (a hinge turns about ``axis``, a slide translates along it)
JOINT_TYPES = {"revolute": "mjJNT_HINGE", "prismatic": "mjJNT_SLIDE"}


def build_spec(tree: MultibodyTree, state: TreeState | None = None, dt: float = 1e-3, integrator: str = "rk4"):
    """The MjSpec of a canonical tree (base placed at ``state``'s pose, or at the origin):
    ``(spec, bodies, free joint, tree joints)``, the spec's elements in tree order (their ``id`` is the
    compiled model's index).  Element names are ``body:<name>``, ``joint:<name>`` and ``free:<base name>``
    (the tree's names, prefixed: a URDF base link named ``world`` or a joint named like the free
    joint cannot clash with MuJoCo's world body or with each other); the adapter addresses
    everything by id."""
    if _mj is None:
        raise EngineError("mujoco is not installed")
    spec = _mj.MjSpec()
    spec.modelname = "msr"
    spec.compiler.inertiafromgeom = _mj.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.autolimits = False
    spec.option.gravity = np.asarray(tree.gravity, dtype=float)
    spec.option.timestep = float(dt)
    spec.option.integrator = getattr(_mj.mjtIntegrator, _INTEGRATORS[integrator][0])
    spec.option.disableflags = int(_mj.mjtDisableBit.mjDSBL_CONTACT) | int(_mj.mjtDisableBit.mjDSBL_AUTORESET)
    spec.option.enableflags = 0  # in particular no sleeping
    spec.nuserdata = 1  # d->userdata[0]: the compiled control callback's context (adapters.mujoco_control)
    bodies, joints, free = [], [], None
    for i, body in enumerate(tree.bodies):
        if i == 0:
            parent = spec.worldbody
            pos = np.zeros(3) if state is None else np.asarray(state.base_position, float)
            quat = np.array([1.0, 0, 0, 0]) if state is None else np.asarray(state.base_quat, float)
        else:
            joint = tree.joints[i - 1]
            if joint.kind not in JOINT_TYPES:
                raise EngineError(f"mujoco: joint {joint.name}: kind {joint.kind!r} is not supported ({', '.join(JOINT_TYPES)})")
            parent = bodies[joint.parent]
            pos, quat = np.asarray(joint.origin, float), np.array([1.0, 0, 0, 0])
        b = parent.add_body(name=f"body:{body.name}", pos=pos, quat=quat)
        b.explicitinertial = True
        b.mass = float(body.mass)
        b.ipos = np.asarray(body.com, float)
        I = np.asarray(body.inertia, float)
        b.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        if i == 0:
            free = b.add_freejoint(name=f"free:{body.name}")
        else:
            # the child frame has its parent's orientation, so the axis in the child frame (MuJoCo's)
            # is the tree's axis in the parent frame
            joints.append(b.add_joint(name=f"joint:{joint.name}", type=getattr(_mj.mjtJoint, JOINT_TYPES[joint.kind]),
                                      axis=np.asarray(joint.axis, float), pos=[0.0, 0.0, 0.0], damping=0.0,
                                      armature=0.0, frictionloss=0.0, stiffness=0.0))
        bodies.append(b)
    return spec, bodies, free, joints


class MujocoEngine(Engine):
    name = "mujoco"
    nominal_order = 4
    stepping = "step"
    torque_semantics = (
        "inverse dynamics at the current state (mixed dynamics from MuJoCo's mass matrix and bias forces: "
        "free base, joint accelerations prescribed); last_step_torques holds the torques applied at the "
        "last integrator stage of the last step"
    )

    #: time offset that selects the left/right profile piece at a breakpoint in joint_torques

    @classmethod
    def available(cls) -> bool:
        return _mj is not None

    def __init__(self, dt: float = 1e-3, integrator: str = "rk4", control: str = "compiled", **options):
        super().__init__(dt, **options)
        integrator = str(integrator).lower()
        if integrator not in _INTEGRATORS:
            raise EngineError(f"mujoco: unknown integrator {integrator!r} (rk4, euler)")
        if control not in CONTROLS:
            raise EngineError(f"mujoco: unknown control callback {control!r} ({', '.join(CONTROLS)})")
        self.integrator = integrator
        self._stages_per_step = 4 if integrator == "rk4" else 1  # control callback calls per step
        self.control = control
        #: why the compiled callback is not used (empty when it is; set by load)
        self.control_note = ""
        self._compiled = None
        # (motion, piecewise_constant(motion), its array form when not constant) of the last advance
        self._constant = (None, False, None)
        self._warnings_seen: list[str] = []  # MuJoCo's warning messages since load (the last few)
        self._previous_warning = None  # the warning handler before load installed this engine's
        self._warning_installed = False
        self.nominal_order = _INTEGRATORS[integrator][1]
        self.model = None
        self.data = None
        self.last_step_torques: np.ndarray | None = None
        self._motion: JointMotion | None = None
        self._piece_time = 0.0
        self._stages = 0
        self._qdd: np.ndarray | None = None

    # ------------------------------------------------------------------ model and state
    def load(self, tree: MultibodyTree, state: TreeState, t: float = 0.0) -> None:
        if _mj is None:
            raise EngineError("mujoco: mujoco is not installed")
        try:
            spec, bodies, free, joints = build_spec(tree, state, self.dt, self.integrator)
            model = spec.compile()
            data = _mj.MjData(model)
        except EngineError:
            raise
        except Exception as exc:
            raise EngineError(f"mujoco: building the model failed: {exc}".splitlines()[0]) from None
        self._check_model(model, tree, joints)
        self._install_warning_handler()
        self.tree, self.model, self.data = tree, model, data
        self._base_q = int(model.jnt_qposadr[free.id])
        self._base_v = int(model.jnt_dofadr[free.id])
        self._qadr = np.array([model.jnt_qposadr[j.id] for j in joints], dtype=int)
        self._dof = np.array([model.jnt_dofadr[j.id] for j in joints], dtype=np.int64)
        perm = np.concatenate([np.arange(self._base_v, self._base_v + 6), self._dof])
        self._body_ids = np.array([b.id for b in bodies], dtype=int)
        self._M = np.zeros((model.nv, model.nv))
        # MjData's arrays are views of its buffers: fetched once for the control callback
        self._bias, self._passive, self._applied = data.qfrc_bias, data.qfrc_passive, data.qfrc_applied
        self._order = perm.astype(np.int64)  # MuJoCo's dof of each coordinate [base, tree joints]
        self._tree_index = np.arange(tree.n_joints, dtype=np.int64)
        self._control = self._make_control()
        # views of MjData's arrays and structs, fetched once for the checks after each run
        self._opt = model.opt
        self._timestep = float(model.opt.timestep)  # what advance last wrote into opt.timestep
        self._qpos, self._qvel = data.qpos, data.qvel
        self._ones_q, self._ones_v = np.ones(model.nq), np.ones(model.nv)
        self._warnings = [(name, data.warning[i]) for name, i in _BAD_STATE_WARNINGS]
        self._held_qdd = (None, None)
        self._compiled, self.control_note = None, "python callback chosen (control=\"python\")"
        if self.control == "compiled":
            self._compiled, self.control_note = compiled_control(data, self._M, self._bias, self._passive, self._applied,
                                                                 np.zeros(tree.n_joints), self._order, self._dof)
        self.last_step_torques = None
        self.set_state(state, t)

    @staticmethod
    def _check_model(model, tree: MultibodyTree, joints) -> None:
        if model.nv != tree.nv or model.nq != tree.nv + 1:
            raise EngineError(f"mujoco: compiled model has nq={model.nq}, nv={model.nv} for a tree with nv={tree.nv}")
        for joint, element in zip(tree.joints, joints):
            if int(model.jnt_type[element.id]) != int(getattr(_mj.mjtJoint, JOINT_TYPES[joint.kind])):
                raise EngineError(f"mujoco: joint {joint.name} compiled as type {int(model.jnt_type[element.id])}, not {joint.kind}")
        if model.ngeom != 0 or model.nu != 0 or model.neq != 0:
            raise EngineError("mujoco: the model must have no geoms, actuators or equality constraints")
        for name, arr in (("damping", model.dof_damping), ("armature", model.dof_armature),
                          ("frictionloss", model.dof_frictionloss), ("stiffness", model.jnt_stiffness)):
            if np.any(np.asarray(arr) != 0.0):
                raise EngineError(f"mujoco: compiled model has non-zero joint {name}")
        if np.any(np.asarray(model.opt.gravity) != np.asarray(tree.gravity, float)):
            raise EngineError("mujoco: the model did not take the tree's gravity")
        if model.opt.enableflags & int(_mj.mjtEnableBit.mjENBL_SLEEP):
            raise EngineError("mujoco: sleeping is enabled")

    def set_state(self, state: TreeState, t: float | None = None) -> None:
        m, d = self.model, self.data
        R = state.base_rotation
        b, v = self._base_q, self._base_v
        d.qpos[b:b + 3] = state.base_position
        qt = np.asarray(state.base_quat, float)
        d.qpos[b + 3:b + 7] = qt / np.linalg.norm(qt)
        d.qpos[self._qadr] = state.q
        d.qvel[v:v + 3] = state.base_linear_velocity
        d.qvel[v + 3:v + 6] = R.T @ np.asarray(state.base_angular_velocity, float)
        d.qvel[self._dof] = state.qd
        d.qfrc_applied[:] = 0.0
        if t is not None:
            d.time = float(t)
        _mj.mj_kinematics(m, d)

    def state(self) -> TreeState:
        d = self.data
        b, v = self._base_q, self._base_v
        qt = np.array(d.qpos[b + 3:b + 7])
        qt /= np.linalg.norm(qt)
        R = quat_to_matrix(qt)
        return TreeState(
            np.array(d.qpos[b:b + 3]),
            qt if qt[0] >= 0 else -qt,
            np.array(d.qvel[v:v + 3]),
            R @ d.qvel[v + 3:v + 6],
            np.array(d.qpos[self._qadr]),
            np.array(d.qvel[self._dof]),
        )

    def body_states(self) -> BodyStates:
        """World-frame states read from MuJoCo's own bodies (xmat, xpos, xipos, object velocities)."""
        m, d = self.model, self.data
        _mj.mj_kinematics(m, d)
        _mj.mj_comPos(m, d)
        _mj.mj_comVel(m, d)
        ids = self._body_ids
        N = len(ids)
        v = np.empty((N, 3))
        w = np.empty((N, 3))
        res = np.zeros(6)
        for k, i in enumerate(ids):
            # [angular; linear] velocity of the body's inertial frame (its CoM), world frame
            _mj.mj_objectVelocity(m, d, _mj.mjtObj.mjOBJ_BODY, int(i), res, 0)
            w[k], v[k] = res[:3], res[3:]
        return BodyStates(R=np.array(d.xmat[ids]).reshape(N, 3, 3), origin=np.array(d.xpos[ids]),
                          com=np.array(d.xipos[ids]), v=v, w=w)

    # ------------------------------------------------------------------ dynamics
    def _mixed(self, qdd: np.ndarray) -> np.ndarray:
        """Joint torques of the mixed dynamics at the data's current M, bias and passive forces."""
        tau = np.empty(len(self._dof))
        self._mixed_into(qdd, tau, self._tree_index)
        return tau

    def _mixed_into(self, qdd: np.ndarray, out: np.ndarray, out_index: np.ndarray) -> None:
        _mj.mj_fullM(self.model, self.data, self._M)
        info = mixed_torques(self._M, self._bias, self._passive, qdd, self._order, out, out_index)
        if info != 0:
            raise EngineError(f"mujoco: base block of the mass matrix is not positive definite (leading minor {info})")

    def _make_control(self):
        """The control callback (MuJoCo calls it at every integrator stage): the mixed-dynamics torques
        into ``qfrc_applied``, with everything it needs bound locally (a stage costs a few us, so the
        attribute lookups of a method would count)."""
        full_m, kernel = _mj.mj_fullM, mixed_torques
        M, bias, passive, order, applied, dof = self._M, self._bias, self._passive, self._order, self._applied, self._dof
        engine = self

        def control(m, d) -> None:
            qdd = engine._qdd
            if qdd is None:  # a profile whose acceleration varies on a piece: evaluate at the stage time
                qdd = engine._motion.evaluate(d.time, piece_time=engine._piece_time)[2]
            full_m(m, d, M)
            info = kernel(M, bias, passive, qdd, order, applied, dof)
            engine._stages += 1
            if info != 0:
                raise EngineError(f"mujoco: base block of the mass matrix is not positive definite (leading minor {info})")

        return control

    def step(self, t0: float, t1: float, motion: JointMotion) -> None:
        self.advance(t0, (t1,), motion)

    def advance(self, t0: float, ends, motion: JointMotion) -> None:
        """Steps through ``ends`` with the control callback installed once: consecutive steps of one
        length (to :data:`adapters.stepping.SAME_STEP_RTOL`: the grid's steps differ by rounding) on one profile piece go to
        one ``mj_step(model, data, nstep)`` call; the time is set from the arguments at the start of
        each such run (MuJoCo adds ``timestep`` to ``data.time`` inside it) and at the end.  The
        callback is the compiled one (:mod:`adapters.mujoco_control`, see :meth:`_runs_compiled`)
        for motions with a constant acceleration on each piece, when it could be built, else the
        Python one.  The stage count, MuJoCo's warnings and finiteness are checked after each run."""
        if motion is not self._constant[0]:
            constant = piecewise_constant(motion)
            self._constant = (motion, constant, None if constant else motion_arrays(motion))
        _, constant, arrays = self._constant
        compiled = self._compiled
        if compiled is not None and not constant and (arrays is None or not compiled.evaluates):
            compiled = None  # no array form of the motion (or no mjData time to evaluate it at): Python
        self._run_start = float(t0)
        self._applied[:] = 0.0
        try:
            if compiled is not None:
                compiled.install(_mj.set_mjcb_control)
                t_end = self._runs_compiled(compiled, float(t0), ends, motion)
            else:
                self._motion = motion
                _mj.set_mjcb_control(self._control)
                t_end = self._runs_python(float(t0), ends, motion)
        except EngineError:
            raise
        except Exception as exc:
            raise EngineError(f"mujoco: step at t={self._run_start:g} failed: {exc}".splitlines()[0]) from None
        finally:
            _mj.set_mjcb_control(None)
            self._motion = None
        self.data.time = t_end
        # the callback's last write is the last step's last stage; the first stage's torques of the
        # last step are those of its start state
        self.last_step_torques = self._applied[self._dof]  # fancy indexing: a copy

    def _runs_python(self, t0: float, ends, motion: JointMotion) -> float:
        """The runs of :meth:`advance` with the Python callback; the end time."""
        m, d = self.model, self.data
        constant = self._constant[1]
        for t0, t1, h, steps, piece_time in step_runs("mujoco", t0, ends, motion):
            self._run_start = t0
            m.opt.timestep = self._timestep = h
            d.time = t0  # time from the arguments, never MuJoCo's accumulated d.time
            self._piece_time = piece_time
            # trapezoid pieces have constant accelerations: evaluate them once, not per stage
            self._qdd = motion.evaluate(piece_time, piece_time=piece_time)[2] if constant else None
            self._stages = 0
            _mj.mj_step(m, d, steps)
            self._check_run(t0, self._stages, steps, 0)
            t0 = t1
        return t0

    def _runs_compiled(self, compiled, t0: float, ends, motion: JointMotion) -> float:
        """The runs of :meth:`advance` with the compiled callback: the same runs, times and checks.
        A motion with constant accelerations on its pieces: the acceleration is written into the
        callback's buffer when the piece changes (kept from one call to the next for the same
        motion).  Any other motion with an array form (:mod:`adapters.compiled_motion`: splines,
        quintic segments, mixed with trapezoids): the callback evaluates it at every stage's time on
        the run's piece, as the Python callback does with ``JointMotion.evaluate`` (the same
        formulas; a polynomial's power sum may round differently).  The end time."""
        m, d = self.model, self.data
        opt, step = self._opt, _mj.mj_step
        breakpoints = motion.breakpoints
        _, constant, arrays = self._constant
        compiled.use_motion(None if constant else arrays)
        held_motion, held_piece = self._held_qdd
        self._held_qdd = (None, None)
        for t0, t1, h, steps, piece_time in step_runs("mujoco", t0, ends, motion):
            self._run_start = t0
            if h != self._timestep:  # a property write costs about 0.6 us: only when it changes
                opt.timestep = self._timestep = h
            d.time = t0  # time from the arguments, never MuJoCo's accumulated d.time
            if not constant:  # evaluated by the callback at every stage's time, on this run's piece
                compiled.piece_time[0] = piece_time
            else:
                piece = bisect.bisect_right(breakpoints, piece_time)
                if piece != held_piece or motion is not held_motion:
                    compiled.qdd[:] = motion.evaluate(piece_time, piece_time=piece_time)[2]
                    held_motion, held_piece = motion, piece
            before = compiled.stages
            step(m, d, steps)
            self._check_run(t0, compiled.stages - before, steps, compiled.status)
            t0 = t1
        self._held_qdd = (held_motion, held_piece)
        return t0

    def _check_run(self, t0: float, stages: int, steps: int, status: int) -> None:
        """After one ``mj_step`` run of ``steps`` steps: the callback's status and stage count (one
        call per integrator stage), MuJoCo's bad-state warnings, finite positions and velocities
        (their sums with ones, as dot products)."""
        if status:
            raise EngineError(f"mujoco: base block of the mass matrix is not positive definite (leading minor {status})")
        if stages != self._stages_per_step * steps:
            raise EngineError(f"mujoco: control callback ran {stages} times in {steps} step(s) "
                              f"(expected {self._stages_per_step * steps})")
        self._check_state(t0)

    def _check_state(self, t0: float) -> None:
        bad = [name for name, w in self._warnings if w.number > 0]
        # the sum of finite numbers of a state's size is finite
        if bad or not math.isfinite(self._qpos.dot(self._ones_q) + self._qvel.dot(self._ones_v)):
            said = f"; MuJoCo: {self._warnings_seen[-1].splitlines()[0]}" if self._warnings_seen else ""
            raise EngineError(f"mujoco: unstable state after the step at t={t0:g} ({', '.join(bad) or 'non-finite'}){said}")

    def native_step(self, t0: float, t1: float, motion: JointMotion):
        """The engine's own call(s) of one step [t0, t1] as a callable (see :meth:`_native_call`)."""
        return lambda: self._native_call(t0, t1, motion)

    def _native_call(self, t0: float, t1: float, motion: JointMotion) -> None:
        """One step by MuJoCo's own call alone: ``mj_step`` without the control callback, with
        ``qfrc_applied`` as the last step left it (no Python runs inside the step, so the state leaves
        the prescribed motion): the engine's cost of one step on this model."""
        _mj.mj_step(self.model, self.data)

    def joint_torques(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        qdd = motion.evaluate(t, piece_time=piece_time)[2]
        m, d = self.model, self.data
        try:
            _mj.mj_fwdPosition(m, d)
            _mj.mj_fwdVelocity(m, d)
            tau = self._mixed(qdd)
        except Exception as exc:
            raise EngineError(f"mujoco: inverse dynamics at t={t:g} failed: {exc}".splitlines()[0]) from None
        if not np.all(np.isfinite(tau)):
            raise EngineError(f"mujoco: non-finite joint torques at t={t:g}")
        return tau

    def mass_matrix(self) -> np.ndarray:
        """MuJoCo's dense mass matrix at the current state, in MuJoCo's own velocity coordinates."""
        _mj.mj_fwdPosition(self.model, self.data)
        M = np.zeros((self.model.nv, self.model.nv))
        _mj.mj_fullM(self.model, self.data, M)
        return M

    def velocity_map(self) -> np.ndarray:
        """T with MuJoCo's qvel = T @ [v, w_world, qd] (harness order) at the current state."""
        nv = self.model.nv
        T = np.zeros((nv, nv))
        v = self._base_v
        T[v:v + 3, 0:3] = np.eye(3)
        T[v + 3:v + 6, 3:6] = self.state().base_rotation.T
        T[self._dof, 6 + np.arange(len(self._dof))] = 1.0
        return T

    def _install_warning_handler(self) -> None:
        """MuJoCo's warnings (an unstable state, a singular inertia) go to this engine, which names
        the last one in its error, instead of MuJoCo's default handler, which prints them and
        appends them to ``MUJOCO_LOG.TXT`` in the working directory.  Installed by ``load`` until
        ``close``, which puts the previous handler back."""
        self._warnings_seen.clear()
        if not self._warning_installed:
            self._previous_warning = _mj.get_mju_user_warning()
            _mj.set_mju_user_warning(self._record_warning)
            self._warning_installed = True

    def _record_warning(self, message: str) -> None:
        self._warnings_seen.append(str(message).strip())
        del self._warnings_seen[:-5]  # the last few

    def close(self) -> None:
        if _mj is not None:
            _mj.set_mjcb_control(None)
            if self._warning_installed:
                _mj.set_mju_user_warning(self._previous_warning)
                self._warning_installed, self._previous_warning = False, None
        self._motion = None
        self.model = None
        self.data = None

    @classmethod
    def versions(cls) -> dict:
        if _mj is None:
            return {}
        return {"mujoco": _mj.__version__}
