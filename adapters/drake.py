"""Drake (pydrake) adapter: the canonical tree as a ``MultibodyPlant`` built programmatically, prescribed
joint motion by a ``LeafSystem`` that feeds the plant's applied generalized force from the mixed
dynamics at every evaluation, base free.

Model
-----
* one ``RigidBody`` per tree body with ``SpatialInertia.MakeFromCentralInertia(mass, com, I_com)``
  (about the body origin, body frame); one ``RevoluteJoint`` (a revolute tree joint) or
  ``PrismaticJoint`` (a prismatic one) per tree joint from a ``FixedOffsetFrame`` at ``joint.origin``
  in the parent body frame to the child's body frame, about / along ``joint.axis``, zero damping,
  infinite limits (names: see :func:`build_plant`); the base ``B1`` is left unjoined, so ``Finalize`` gives it Drake's
  quaternion floating joint; no geometry (no SceneGraph), so nothing can collide;
* ``plant.mutable_gravity_field().set_gravity_vector(tree.gravity)`` (Drake's default is Earth gravity).

Coordinates (measured on drake 1.51, see tests/test_drake.py)
------------------------------------------------------------
Floating base: ``q = [qw qx qy qz, x y z]`` (quaternion body -> world, the harness's order; world
position of the body origin), ``v = [w (world), v (world, of the body origin)]``; hinge coordinates
are addressed by ``position_start`` / ``velocity_start`` (Drake numbers mobilizers by tree level,
which need not be the tree's joint order).

Modes
-----
* ``plant="continuous"`` (default, ``nominal_order = 3``, ``stepping = "adaptive"``): a continuous
  plant integrated by Drake's error-controlled ``RungeKutta3Integrator`` at target accuracy
  ``accuracy`` (default 1e-10; Drake's simulator default is RK3 at 1e-4).  ``step(t0, t1)`` advances
  to ``t1`` with ``AdvanceTo`` and stops at every profile breakpoint inside the interval, so no
  integrator step straddles an acceleration jump;
* ``plant="discrete"`` (first order, ``stepping = "step"``): a discrete plant with ``time_step = t1 - t0``
  (rebuilt if a step of another length comes), advanced by exactly one discrete update per ``step``
  (``EvalUniquePeriodicDiscreteUpdate``; semi-implicit Euler ``v1 = v0 + h a(q0, v0)``,
  ``q1 = q0 + h N(q0) v1``).  It does not renormalise the base quaternion (a probe: norm
  1.00000014 after 12 s), so ``state()`` and ``body_states()`` normalise it.

Prescribed motion
-----------------
The ``_MixedDynamics`` system, with ``qdd`` the profile's acceleration at the context's time (on the
step's piece), solves ``M vdot + C(q, v) v - tau_g = [0; tau]`` for the base acceleration from the six
unactuated rows and
``tau`` from the joint rows (``CalcMassMatrix``, ``CalcBiasTerm``, ``CalcGravityGeneralizedForces``);
its output ``[0; tau]`` is the plant's applied generalized force.  The piece time and a motion serial
number are numeric parameters of that system, so Drake's caches see every change of the motion; the
piece time changes only when the piece does (any time inside a piece selects it), since every change
costs a derivative evaluation.  The system evaluates Drake's mass matrix and bias on the simulated
plant's own context (the integrator's stage state; the kinematics cache is shared with the plant's
dynamics) and solves the mixed dynamics with :func:`adapters.mixed_dynamics.mixed_torques`.

Cost (continuous plant, paper mission at dt = 1 ms on a shared 2-core machine): 190-330 us per 10 ms
sample (1-1.6 RK3 steps, 3 derivative evaluations each) against 474-693 us with the controller on a
scratch context and the piece parameter set at every call; per derivative evaluation 57-64 us
against 23-25 us for Drake alone with the controller returning fixed forces
(:meth:`DrakeEngine.native_step`).  Discrete plant, UR5 on its platform: about 90 us per step against
30 us for the discrete update with the controller's output held; the difference is the controller's
``CalcMassMatrix``, ``CalcBiasTerm`` and kernel calls, through Python at every update (Drake has no
system that solves the mixed dynamics in C++).
"""
from __future__ import annotations

import bisect

import numpy as np

from adapters.base import Engine, EngineError
from adapters.stepping import piecewise_constant
from adapters.mixed_dynamics import mixed_torques
from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState

try:  # the adapter module imports without drake; the engine then reports it
    import pydrake
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import FixedOffsetFrame, PrismaticJoint, RevoluteJoint, RotationalInertia, SpatialInertia
    from pydrake.math import RigidTransform
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
    from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
except ImportError:  # pragma: no cover - depends on the environment
    pydrake = None
    LeafSystem = object

_MODES = {"continuous": 3, "discrete": 1}


#: tree joint kind -> the Drake joint class (a RevoluteJoint turns about ``axis``, a PrismaticJoint
#: translates along it; both with infinite limits and zero damping)
JOINT_CLASSES = {"revolute": "RevoluteJoint", "prismatic": "PrismaticJoint"}


def build_plant(tree: MultibodyTree, time_step: float = 0.0):
    """A finalized MultibodyPlant of a canonical tree: (plant, bodies, joints) in tree order.

    Names are the tree's, prefixed by kind (``body:<name>``, ``joint:<name>``, ``anchor:<joint name>``
    for the joint's frame on the parent), so no tree name can clash with another kind's, with the
    world body or with the floating joint Drake names after the base body."""
    if pydrake is None:
        raise EngineError("drake is not installed")
    plant = MultibodyPlant(time_step)
    bodies = []
    for body in tree.bodies:
        I = np.asarray(body.inertia, float)
        rot = RotationalInertia(I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
        bodies.append(plant.AddRigidBody(f"body:{body.name}", SpatialInertia.MakeFromCentralInertia(
            float(body.mass), np.asarray(body.com, float), rot)))
    joints = []
    for joint in tree.joints:
        if joint.kind not in JOINT_CLASSES:
            raise EngineError(f"drake: joint {joint.name}: kind {joint.kind!r} is not supported ({', '.join(JOINT_CLASSES)})")
        F = plant.AddFrame(FixedOffsetFrame(f"anchor:{joint.name}", bodies[joint.parent].body_frame(),
                                            RigidTransform(np.asarray(joint.origin, float))))
        cls = RevoluteJoint if joint.kind == "revolute" else PrismaticJoint
        joints.append(plant.AddJoint(cls(f"joint:{joint.name}", F, bodies[joint.child].body_frame(),
                                         np.asarray(joint.axis, float), damping=0.0)))
    plant.mutable_gravity_field().set_gravity_vector(np.asarray(tree.gravity, float))
    if time_step > 0:
        # without sampled output ports the discrete plant's step is one plain periodic discrete update
        # (EvalUniquePeriodicDiscreteUpdate); with them (Drake's default) it is an unrestricted update
        plant.SetUseSampledOutputPorts(False)
    plant.Finalize()
    return plant, bodies, joints



class _Layout:
    """Index maps between the harness's (q, [v, w, qd]) and Drake's (q, v)."""

    def __init__(self, plant, bodies, joints):
        base = bodies[0]
        if not base.is_floating_base_body():
            raise EngineError("drake: the base body did not get a floating joint")
        self.nq, self.nv = plant.num_positions(), plant.num_velocities()
        self.bq = base.floating_positions_start()
        self.bv = base.floating_velocities_start_in_v()
        self.jq = np.array([j.position_start() for j in joints], dtype=int)
        self.jv = np.array([j.velocity_start() for j in joints], dtype=int)
        perm = np.concatenate([np.arange(self.bv, self.bv + 6), self.jv])
        self.perm = None if np.array_equal(perm, np.arange(self.nv)) else perm

    def to_drake(self, state: TreeState):
        q, v = np.zeros(self.nq), np.zeros(self.nv)
        qt = np.asarray(state.base_quat, float)
        q[self.bq:self.bq + 4] = qt / np.linalg.norm(qt)
        q[self.bq + 4:self.bq + 7] = state.base_position
        q[self.jq] = state.q
        v[self.bv:self.bv + 3] = state.base_angular_velocity
        v[self.bv + 3:self.bv + 6] = state.base_linear_velocity
        v[self.jv] = state.qd
        return q, v

    def to_harness(self, q, v) -> TreeState:
        qt = np.array(q[self.bq:self.bq + 4])
        qt /= np.linalg.norm(qt)  # the discrete plant lets the norm drift
        return TreeState(np.array(q[self.bq + 4:self.bq + 7]), qt if qt[0] >= 0 else -qt,
                         np.array(v[self.bv + 3:self.bv + 6]), np.array(v[self.bv:self.bv + 3]),
                         np.array(q[self.jq]), np.array(v[self.jv]))


class _MixedDynamics(LeafSystem):
    """Applied generalized force [0; tau] that makes the plant's joints follow the prescribed motion."""

    def __init__(self, plant, layout: _Layout):
        LeafSystem.__init__(self)
        self.plant, self.layout = plant, layout
        self.ctx = plant.CreateDefaultContext()  # a scratch context of the simulated plant
        self.gravity = bool(np.any(plant.gravity_field().gravity_vector() != 0.0))
        self.motion: JointMotion | None = None
        self._qdd_motion, self._qdd_piece, self._qdd = None, None, None
        self.calls = 0
        self._zeros = np.zeros(layout.nv)
        self._order = (np.arange(layout.nv) if layout.perm is None else layout.perm).astype(np.int64)
        self._joint_rows = layout.jv.astype(np.int64)
        self._tree_index = np.arange(len(layout.jv), dtype=np.int64)
        #: the last output (generalized forces, Drake's order); held fixed while ``held`` is not None
        self.last = self._zeros
        self.held: np.ndarray | None = None
        #: the simulated plant's context (set by DrakeEngine once the diagram is built), else the state
        #: input port is read
        self.plant_context = None
        # [piece time, motion serial]: changing them invalidates the output's cache entry
        self.params_index = self.DeclareNumericParameter(BasicVector([0.0, 0.0]))
        self.DeclareVectorInputPort("plant_state", layout.nq + layout.nv)
        self.DeclareVectorOutputPort("generalized_force", layout.nv, self._calc)

    def torques(self, x: np.ndarray | None, t: float, piece_time: float, out: np.ndarray | None = None,
                out_index: np.ndarray | None = None, plant_context=None) -> np.ndarray:
        """Joint torques (tree order) at the plant state x (set on the scratch context), or at the state
        of ``plant_context`` (x None); written into ``out[out_index]`` when given."""
        L, plant, ctx = self.layout, self.plant, self.ctx
        if plant_context is None:
            plant.SetPositionsAndVelocities(ctx, x)
        else:
            ctx = plant_context
        M = plant.CalcMassMatrix(ctx)
        bias = plant.CalcBiasTerm(ctx)
        # tau_g is identically zero in zero gravity
        tau_g = plant.CalcGravityGeneralizedForces(ctx) if self.gravity else self._zeros
        if self._qdd_motion is self.motion and self._qdd_piece == piece_time:
            qdd = self._qdd  # constant on this piece (trapezoid profiles)
        else:
            qdd = self.motion.evaluate(t, piece_time=piece_time)[2]
            if piecewise_constant(self.motion):
                self._qdd_motion, self._qdd_piece, self._qdd = self.motion, piece_time, qdd
        if out is None:
            out, out_index = np.empty(len(L.jv)), self._tree_index
        info = mixed_torques(M, bias, tau_g, qdd, self._order, out, out_index)
        if info != 0:
            raise RuntimeError(f"base block of the mass matrix is not positive definite (leading minor {info})")
        return out

    def _calc(self, context, output) -> None:
        self.calls += 1
        if self.held is not None:  # DrakeEngine.native_step: the last output, no computation
            output.SetFromVector(self.held)
            return
        out = np.zeros(self.layout.nv)
        if self.motion is not None:
            piece_time = context.get_numeric_parameter(self.params_index).GetAtIndex(0)
            if self.plant_context is not None:
                # the simulated plant's own context holds the state being evaluated (the integrator's
                # stage state; its kinematics cache is shared with the plant's dynamics)
                self.torques(None, context.get_time(), piece_time, out, self._joint_rows, self.plant_context)
            else:
                self.torques(self.get_input_port(0).Eval(context), context.get_time(), piece_time, out,
                             self._joint_rows)
        self.last = out
        output.SetFromVector(out)


class DrakeEngine(Engine):
    name = "drake"
    nominal_order = 3
    stepping = "adaptive"
    torque_semantics = (
        "inverse dynamics at the current state (mixed dynamics from Drake's mass matrix and bias term: "
        "free base, joint accelerations prescribed)"
    )

    #: time offset that selects the left/right profile piece at a breakpoint in joint_torques

    @classmethod
    def available(cls) -> bool:
        return pydrake is not None

    def __init__(self, dt: float = 1e-3, plant: str = "continuous", accuracy: float = 1e-10,
                 max_step: float = 0.1, **options):
        super().__init__(dt, **options)
        plant = str(plant).lower()
        if plant not in _MODES:
            raise EngineError(f"drake: unknown plant mode {plant!r} (continuous, discrete)")
        self.mode = plant
        self.nominal_order = _MODES[plant]
        self.stepping = "adaptive" if plant == "continuous" else "step"
        self.accuracy = float(accuracy)
        self.max_step = float(max_step)
        self.simulator = None
        self._serial = 0
        self._piece_key = None
        self._breakpoints_of, self._breakpoint_list = None, []

    # ------------------------------------------------------------------ model and state
    def load(self, tree: MultibodyTree, state: TreeState, t: float = 0.0) -> None:
        if pydrake is None:
            raise EngineError("drake: drake is not installed")
        self._build(tree, self.dt if self.mode == "discrete" else 0.0)
        self.set_state(state, t)

    def _build(self, tree: MultibodyTree, time_step: float) -> None:
        try:
            builder = DiagramBuilder()
            plant, bodies, joints = build_plant(tree, time_step)
            builder.AddSystem(plant)
            layout = _Layout(plant, bodies, joints)
            ctrl = builder.AddSystem(_MixedDynamics(plant, layout))
            builder.Connect(plant.get_state_output_port(), ctrl.get_input_port(0))
            builder.Connect(ctrl.get_output_port(0), plant.get_applied_generalized_force_input_port())
            diagram = builder.Build()
            simulator = Simulator(diagram)
            if self.mode == "continuous":
                integ = ResetIntegratorFromFlags(simulator, "runge_kutta3", self.max_step)
                integ.set_fixed_step_mode(False)
                integ.set_target_accuracy(self.accuracy)
        except EngineError:
            raise
        except Exception as exc:
            raise EngineError(f"drake: building the plant failed: {exc}".splitlines()[0]) from None
        if np.any(plant.gravity_field().gravity_vector() != np.asarray(tree.gravity, float)):
            raise EngineError("drake: the plant did not take the tree's gravity")
        self.tree, self.plant, self.bodies, self.joints = tree, plant, bodies, joints
        self.layout, self.ctrl, self.diagram, self.simulator = layout, ctrl, diagram, simulator
        self.context = simulator.get_mutable_context()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        ctrl.plant_context = self.plant_context
        self.ctrl_context = ctrl.GetMyMutableContextFromRoot(self.context)
        self._time_step = time_step

    def set_state(self, state: TreeState, t: float) -> None:
        q, v = self.layout.to_drake(state)
        self.context.SetTime(float(t))
        self.plant.SetPositions(self.plant_context, q)
        self.plant.SetVelocities(self.plant_context, v)
        self.ctrl.motion = None
        try:
            self.simulator.Initialize()
        except Exception as exc:
            raise EngineError(f"drake: initializing the simulator failed: {exc}".splitlines()[0]) from None

    def _qv(self):
        return self.plant.GetPositions(self.plant_context), self.plant.GetVelocities(self.plant_context)

    def raw_positions(self) -> np.ndarray:
        """Drake's own generalized positions (quaternion not renormalised)."""
        return np.array(self.plant.GetPositions(self.plant_context))

    def state(self) -> TreeState:
        return self.layout.to_harness(*self._qv())

    def body_states(self) -> BodyStates:
        """World-frame states from Drake's body poses and spatial velocities (normalised quaternion)."""
        # on the controller's own plant context, so the simulated context is never touched
        ctx = self.ctrl.ctx
        self.plant.SetPositionsAndVelocities(ctx, np.concatenate(self.layout.to_drake(self.state())))
        N = len(self.bodies)
        R, origin, com, v, w = (np.empty((N, 3, 3)), np.empty((N, 3)), np.empty((N, 3)), np.empty((N, 3)),
                                np.empty((N, 3)))
        for i, body in enumerate(self.bodies):
            X = body.EvalPoseInWorld(ctx)
            V = body.EvalSpatialVelocityInWorld(ctx)
            R[i] = X.rotation().matrix()
            origin[i] = X.translation()
            c = R[i] @ body.CalcCenterOfMassInBodyFrame(ctx)
            com[i] = origin[i] + c
            w[i] = V.rotational()
            v[i] = V.translational() + np.cross(w[i], c)
        return BodyStates(R=R, origin=origin, com=com, v=v, w=w)

    # ------------------------------------------------------------------ dynamics
    def _set_motion(self, motion: JointMotion, piece_time: float) -> None:
        """Hand the motion and the piece to the controller.  A piece time selects a piece only (any
        time inside it selects the same), so the parameter is left as it is while the piece stays:
        changing it would invalidate Drake's caches and cost the integrator a derivative evaluation."""
        if motion is not self.ctrl.motion:
            self._serial += 1
            self.ctrl.motion = motion
            self._piece_key = None
        key = (self._serial, bisect.bisect_right(self._breakpoints(motion), piece_time))
        if key != self._piece_key:
            p = self.ctrl_context.get_mutable_numeric_parameter(self.ctrl.params_index)
            p.SetFromVector([piece_time, float(self._serial)])
            self._piece_key = key

    def _breakpoints(self, motion: JointMotion) -> list:
        if self._breakpoints_of is not motion:
            self._breakpoints_of, self._breakpoint_list = motion, list(motion.breakpoints)
        return self._breakpoint_list

    def step(self, t0: float, t1: float, motion: JointMotion) -> None:
        t0, t1 = float(t0), float(t1)
        h = t1 - t0
        if not h > 0:
            raise EngineError(f"drake: non-positive step [{t0}, {t1}]")
        try:
            if self.mode == "discrete":
                self._step_discrete(t0, t1, motion)
            else:
                self._step_continuous(t0, t1, motion)
        except EngineError:
            raise
        except Exception as exc:
            raise EngineError(f"drake: step at t={t0:g} failed: {exc}".splitlines()[0]) from None
        q, v = self._qv()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise EngineError(f"drake: non-finite state after the step at t={t0:g}")

    def _step_continuous(self, t0: float, t1: float, motion: JointMotion) -> None:
        if self.context.get_time() != t0:  # time from the arguments
            self.context.SetTime(t0)
            self.simulator.Initialize()
        eps = 1e-12 * max(1.0, abs(t1))
        cuts = [b for b in motion.breakpoints if t0 + eps < b < t1 - eps] + [t1]
        a = t0
        for b in cuts:
            self._set_motion(motion, motion.piece_time(a, b))
            self.simulator.AdvanceTo(b)
            a = b
        if self.context.get_time() != t1:  # AdvanceTo stops at t1 exactly; setting it would clear caches
            self.context.SetTime(t1)

    def _step_discrete(self, t0: float, t1: float, motion: JointMotion) -> None:
        h = t1 - t0
        # a discrete plant has one fixed period; t1 - t0 of equal steps differs by round-off (~1e-12 h
        # at t ~ 10 s), which must not rebuild the plant
        if abs(h - self._time_step) > 1e-9 * h:
            state = self.state()
            self._build(self.tree, h)
            self.set_state(state, t0)
        self.context.SetTime(t0)
        self._set_motion(motion, motion.piece_time(t0, t1))
        update = self.plant.EvalUniquePeriodicDiscreteUpdate(self.plant_context)
        self.plant_context.SetDiscreteState(update.value())
        self.context.SetTime(t1)

    def native_step(self, t0: float, t1: float, motion: JointMotion):
        """The engine's own call(s) of one step [t0, t1] as a callable (see :meth:`_native_call`)."""
        return lambda: self._native_call(t0, t1, motion)

    def _native_call(self, t0: float, t1: float, motion: JointMotion) -> None:
        """One step by Drake's own call alone, the controller's output held at its last value (Drake
        still calls it, into Python, at every evaluation; no mass matrix, no motion evaluation):
        ``Simulator.AdvanceTo(t1)`` for the continuous plant (error-controlled RK3, as many internal
        steps as it takes), one ``EvalUniquePeriodicDiscreteUpdate`` for the discrete plant.  The
        state then leaves the prescribed motion: for timing the engine's cost of one step."""
        self.ctrl.held = self.ctrl.last
        try:
            if self.mode == "discrete":
                self.context.SetTime(float(t0))
                self.plant_context.SetDiscreteState(self.plant.EvalUniquePeriodicDiscreteUpdate(self.plant_context).value())
                self.context.SetTime(float(t1))
            else:
                self.simulator.AdvanceTo(float(t1))
        finally:
            self.ctrl.held = None

    def joint_torques(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        q, v = self.layout.to_drake(self.state())
        previous = self.ctrl.motion
        try:
            self.ctrl.motion = motion
            tau = self.ctrl.torques(np.concatenate([q, v]), t, piece_time)
        except Exception as exc:
            raise EngineError(f"drake: inverse dynamics at t={t:g} failed: {exc}".splitlines()[0]) from None
        finally:
            self.ctrl.motion = previous
        if not np.all(np.isfinite(tau)):
            raise EngineError(f"drake: non-finite joint torques at t={t:g}")
        return tau

    def mass_matrix(self) -> np.ndarray:
        """Drake's mass matrix at the current state, in Drake's own velocity coordinates."""
        return np.array(self.plant.CalcMassMatrix(self.plant_context))

    def velocity_map(self) -> np.ndarray:
        """P with Drake's v = P @ [v, w_world, qd] (harness order)."""
        L = self.layout
        P = np.zeros((L.nv, L.nv))
        P[L.bv:L.bv + 3, 3:6] = np.eye(3)
        P[L.bv + 3:L.bv + 6, 0:3] = np.eye(3)
        P[L.jv, 6 + np.arange(len(L.jv))] = 1.0
        return P

    def integrator_statistics(self) -> dict:
        if self.simulator is None or self.mode != "continuous":
            return {}
        integ = self.simulator.get_integrator()
        return {"steps": integ.get_num_steps_taken(), "derivative_evaluations": integ.get_num_derivative_evaluations(),
                "largest_step": integ.get_largest_step_size_taken()}

    def close(self) -> None:
        self.simulator = None
        self.diagram = None
        self.context = None
        self.plant_context = None

    @classmethod
    def versions(cls) -> dict:
        if pydrake is None:
            return {}
        from importlib.metadata import PackageNotFoundError, version

        try:
            return {"drake": version("drake")}
        except PackageNotFoundError:
            return {"drake": "unknown"}
