"""DART (dartpy 6.20) adapter: the canonical tree built programmatically, prescribed joint motion
through DART's ACCELERATION actuators, base free.

Model
-----
* one ``Skeleton`` with a ``FreeJoint`` (named ``base``) whose child body node ``B1`` *is* the canonical
  base frame (origin at the base CoM); one ``RevoluteJoint`` (a revolute tree joint) or
  ``PrismaticJoint`` (a prismatic one) per tree joint, named as the tree's joint, placed at
  ``joint.origin`` in the parent body node (identity rotation, identity child transform) with axis
  ``joint.axis``; each body node carries ``Inertia(mass, com, inertia about the CoM)``;
* no shape nodes, so the collision detector has nothing to collide; every joint keeps DART's defaults
  of zero damping, zero spring stiffness, zero Coulomb friction and no enforced limits (checked in
  ``load``); the world's gravity is ``tree.gravity`` and the world's *deactivation* (sleeping of
  slow skeletons, on by default in 6.20 with 0.01 m/s and 0.05 rad/s thresholds) is switched off.

Coordinates (measured on dartpy 6.20, see tests/test_dart.py)
----------------------------------------------------------------
The FreeJoint's generalized positions are (rotation vector, translation) of the base's world
transform, and its generalized *velocities* are ``[w_world; v_world]`` of the base frame origin (its
relative Jacobian is ``diag(R^T, R^T)``): world-aligned, not body-frame.  So DART's velocity vector is
the harness's ``[v, w, qd]`` with the two base triples swapped.

Stepping
--------
``World.step`` is semi-implicit (symplectic) Euler: ``computeForwardDynamics`` at (q0, v0), then
``v1 = v0 + h a0``, ``q1 = q0 (+) h v1`` (FreeJoint: ``R1 = exp(h w1) R0``, ``p1 = p0 + h v1``).  With the
ACCELERATION actuator the articulated-body recursion treats the joint as kinematic: its acceleration is
the command and its force is ``S^T F`` of the body wrench (DART's hybrid dynamics), so one forward
dynamics call gives both the free base's acceleration and the joint torques that produce the commanded
motion.

The joint command is the profile's acceleration on the step's piece (taken at the step midpoint).  For
the piecewise-constant accelerations of the trapezoid profiles, with steps that land on the breakpoints,
this makes the joint *velocities* exact at every step end, and the semi-implicit position update
``q1 = q0 + h qd1`` leaves the positions ahead of the profile by exactly ``(h/2)(qd_ref(t) - qd_ref(t_load))``
(first order; zero again once a profile has stopped).  No command can put both q and qd on the profile
with DART's integrator; the option ``tracking="position"`` instead commands the acceleration that lands
q exactly on ``q_ref(t1)`` (velocities then lag by ``(h/2) q''``, and the commanded acceleration at a
breakpoint is the mean of both sides).

``world.step(resetCommand=True)`` (dartpy's default) zeroes the joint forces and commands after the
step, so the torques could not be read back: this adapter calls ``world.step(False)``, which also
keeps the commands, and sets the command before every step (``step``) or once per profile piece
(``advance``: a tight loop of ``world.step(False)``, the same numbers bit for bit).  Paper mission at
dt = 1 ms on a shared 2-core machine: 15-25 us per step in the run loop against 8-16 us for
``world.step`` alone (:meth:`DartEngine.native_step`); 52-64 us with one ``step`` call per step.
"""
from __future__ import annotations

import math

import numpy as np

from adapters.base import Engine, EngineError
from adapters.stepping import piecewise_constant, step_pieces
from harness.model.conventions import matrix_to_quat
from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState

try:  # the adapter module imports without dartpy; the engine then reports it
    import dartpy as _dart
except ImportError:  # pragma: no cover - depends on the environment
    _dart = None



def _iso(R: np.ndarray, p: np.ndarray):
    T = _dart.math.Isometry3()
    T.set_rotation(np.asarray(R, dtype=float))
    T.set_translation(np.asarray(p, dtype=float))
    return T


#: tree joint kind -> the Skeleton method that creates that DART joint with its child body node
JOINT_PAIRS = {"revolute": "createRevoluteJointAndBodyNodePair", "prismatic": "createPrismaticJointAndBodyNodePair"}


def build_skeleton(tree: MultibodyTree):
    """DART skeleton of a canonical tree: (skeleton, free joint, body nodes, tree joints).

    A revolute tree joint becomes a ``RevoluteJoint`` (the child turns about ``axis``), a prismatic
    one a ``PrismaticJoint`` (the child's origin at ``origin + axis * q``, its orientation the
    parent's): both placed at ``joint.origin`` in the parent body node with identity rotations, so
    DART's joint positions are the tree's ``q``.  DART renames clashing names (a tree joint named
    ``base``) without failing; the adapter holds the joint objects, never looks them up by name."""
    if _dart is None:
        raise EngineError("dartpy is not installed")
    skel = _dart.dynamics.Skeleton("msr")
    free, base = skel.createFreeJointAndBodyNodePair()
    free.setName("base")
    base.setName(tree.bodies[0].name)
    nodes = [base]
    joints = []
    for joint in tree.joints:
        if joint.kind not in JOINT_PAIRS:
            raise EngineError(f"dart: joint {joint.name}: kind {joint.kind!r} is not supported ({', '.join(JOINT_PAIRS)})")
        rev, node = getattr(skel, JOINT_PAIRS[joint.kind])(nodes[joint.parent])
        rev.setName(joint.name)
        node.setName(tree.bodies[joint.child].name)
        rev.setTransformFromParentBodyNode(_iso(np.eye(3), joint.origin))
        rev.setTransformFromChildBodyNode(_dart.math.Isometry3.Identity())
        rev.setAxis(np.asarray(joint.axis, dtype=float))
        nodes.append(node)
        joints.append(rev)
    for body, node in zip(tree.bodies, nodes):
        node.setInertia(_dart.dynamics.Inertia(float(body.mass), np.asarray(body.com, float), np.asarray(body.inertia, float)))
    return skel, free, nodes, joints


def _check_passive_defaults(free, joints) -> None:
    """The free joint and the tree joints must carry no damping, springs, friction or enforced limits."""
    for j in [free, *joints]:
        for i in range(j.getNumDofs()):
            if j.getDampingCoefficient(i) != 0.0 or j.getSpringStiffness(i) != 0.0 or j.getCoulombFriction(i) != 0.0:
                raise EngineError(f"dart: joint {j.getName()} has damping, spring or friction")
        if j.areLimitsEnforced():
            raise EngineError(f"dart: joint {j.getName()} enforces limits")
        for lo, hi in ((j.getPositionLowerLimits(), j.getPositionUpperLimits()),
                       (j.getVelocityLowerLimits(), j.getVelocityUpperLimits()),
                       (j.getAccelerationLowerLimits(), j.getAccelerationUpperLimits()),
                       (j.getForceLowerLimits(), j.getForceUpperLimits())):
            if np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)):
                raise EngineError(f"dart: joint {j.getName()} has finite limits")


class DartEngine(Engine):
    name = "dart"
    nominal_order = 1
    stepping = "step"
    torque_semantics = (
        "inverse dynamics at the current state (DART forward dynamics with ACCELERATION actuators: "
        "free base, joint accelerations prescribed); last_step_torques holds the torques DART applied "
        "over the last step (the same computation at the step's start state)"
    )

    #: time offset that selects the left/right profile piece at a breakpoint in joint_torques

    def __init__(self, dt: float = 1e-3, tracking: str = "velocity", **options):
        super().__init__(dt, **options)
        if tracking not in ("velocity", "position"):
            raise EngineError(f"dart: unknown tracking scheme {tracking!r} (velocity, position)")
        self.tracking = tracking
        self.world = None
        self.skel = None
        self.last_step_torques: np.ndarray | None = None
        # (motion, piece) whose acceleration the skeleton's commands hold, kept from one advance call
        # to the next; None when another call has set the commands
        self._commanded = None

    # ------------------------------------------------------------------ model and state
    def load(self, tree: MultibodyTree, state: TreeState, t: float = 0.0) -> None:
        if _dart is None:
            raise EngineError("dart: dartpy is not installed")
        try:
            skel, free, nodes, joints = build_skeleton(tree)
            for rev in joints:
                rev.setActuatorType(_dart.dynamics.ActuatorType.ACCELERATION)
            _check_passive_defaults(free, joints)
            world = _dart.simulation.World("msr")
            world.setTimeStep(self.dt)
            opts = world.getDeactivationOptions()
            opts.mEnabled = False
            world.setDeactivationOptions(opts)
            world.addSkeleton(skel)
            world.setGravity(np.asarray(tree.gravity, dtype=float))
            world.setTime(float(t))
        except EngineError:
            raise
        except Exception as exc:  # dartpy raises RuntimeError/TypeError from its bindings
            raise EngineError(f"dart: building the skeleton failed: {exc}".splitlines()[0]) from None
        if np.max(np.abs(skel.getGravity() - np.asarray(tree.gravity, float))) > 0.0:
            raise EngineError("dart: the skeleton did not take the world's gravity")
        self.tree = tree
        self.world, self.skel, self.free, self.nodes, self.joints = world, skel, free, nodes, joints
        self.last_step_torques = None
        self._commanded = None
        self._ones = np.ones(skel.getNumDofs())
        self.set_state(state)

    def set_state(self, state: TreeState) -> None:
        if not all(np.all(np.isfinite(a)) for a in (state.base_position, state.base_quat, state.base_linear_velocity,
                                                     state.base_angular_velocity, state.q, state.qd)):
            raise EngineError("dart: non-finite state given to load/set_state")
        R = state.base_rotation
        pos = np.concatenate([self.free.convertToPositions(_iso(R, state.base_position)), np.asarray(state.q, float)])
        vel = np.concatenate([state.base_angular_velocity, state.base_linear_velocity, np.asarray(state.qd, float)])
        self.skel.setPositions(pos)
        self.skel.setVelocities(vel)

    def state(self) -> TreeState:
        base = self.nodes[0]
        T = base.getWorldTransform()
        vel = np.asarray(self.skel.getVelocities())
        return TreeState(
            np.array(T.translation()),
            matrix_to_quat(T.rotation()),
            np.array(base.getLinearVelocity()),
            np.array(base.getAngularVelocity()),
            np.array(self.skel.getPositions()[6:]),
            np.array(vel[6:]),
        )

    def body_states(self) -> BodyStates:
        """World-frame states read from DART's own body nodes."""
        N = len(self.nodes)
        R = np.empty((N, 3, 3))
        origin = np.empty((N, 3))
        com = np.empty((N, 3))
        v = np.empty((N, 3))
        w = np.empty((N, 3))
        for i, node in enumerate(self.nodes):
            T = node.getWorldTransform()
            R[i] = T.rotation()
            origin[i] = T.translation()
            com[i] = node.getCOM()
            v[i] = node.getCOMLinearVelocity()
            w[i] = node.getAngularVelocity()
        return BodyStates(R=R, origin=origin, com=com, v=v, w=w)

    # ------------------------------------------------------------------ dynamics
    def _command(self, t0: float, t1: float, motion: JointMotion) -> np.ndarray:
        pt = motion.piece_time(t0, t1)
        if self.tracking == "velocity":
            return motion.evaluate(pt, piece_time=pt)[2]
        h = t1 - t0
        q1 = motion.evaluate(t1, piece_time=pt)[0]
        q0 = np.asarray(self.skel.getPositions()[6:])
        qd0 = np.asarray(self.skel.getVelocities()[6:])
        return ((q1 - q0) / h - qd0) / h

    def step(self, t0: float, t1: float, motion: JointMotion) -> None:
        h = float(t1) - float(t0)
        if not h > 0:
            raise EngineError(f"dart: non-positive step [{t0}, {t1}]")
        cmd = self._command(t0, t1, motion)
        self._commanded = None
        try:
            if self.world.getTimeStep() != h:
                self.world.setTimeStep(h)
            self.skel.setCommands(np.concatenate([np.zeros(6), cmd]))
            # resetCommand=False: keep the joint forces DART computed for this step readable
            self.world.step(False)
            self.world.setTime(float(t1))
        except Exception as exc:
            raise EngineError(f"dart: step at t={t0:g} failed: {exc}".splitlines()[0]) from None
        forces = np.asarray(self.skel.getForces())
        # DART 6.20 replaces non-finite accelerations and transmitted forces by zero (with a console
        # warning) instead of failing, so a blow-up shows only in the state: check it (the sum of finite
        # numbers of this size is finite)
        if not np.isfinite(self.skel.getPositions().sum() + self.skel.getVelocities().sum() + forces.sum()):
            raise EngineError(f"dart: non-finite state after the step at t={t0:g}")
        self.last_step_torques = forces[6:].copy()

    def advance(self, t0: float, ends, motion: JointMotion) -> None:
        """Steps through ``ends`` in one tight loop: with ``tracking="velocity"`` and constant
        accelerations on each profile piece (trapezoids) the command is set once per piece and kept
        by ``world.step(False)``, so a step is ``world.step`` alone (plus a time-step check); the
        finiteness check and the torques of the last step follow the loop.  Same calls and values as
        :meth:`step` per step, so the same numbers bit for bit."""
        if self.tracking != "velocity" or not piecewise_constant(motion):
            return super().advance(t0, ends, motion)
        world, skel = self.world, self.skel
        hs, piece_times, pieces = step_pieces("dart", t0, ends, motion)
        step, set_step = world.step, world.setTimeStep
        zeros = np.zeros(6)
        commanded, piece = self._commanded or (None, None)
        if commanded is not motion:
            piece = None
        current = world.getTimeStep()
        self._commanded = None
        i = 0
        try:
            for i, (h, pt, k) in enumerate(zip(hs, piece_times, pieces)):
                if k != piece:
                    skel.setCommands(np.concatenate([zeros, motion.evaluate(pt, piece_time=pt)[2]]))
                    piece = k
                if h != current:
                    set_step(h)
                    current = h
                step(False)
            t0 = float(ends[-1])
            world.setTime(t0)
        except Exception as exc:
            t0 = float(ends[i - 1]) if i else float(t0)  # the failing step's start
            raise EngineError(f"dart: step at t={t0:g} failed: {exc}".splitlines()[0]) from None
        self._commanded = (motion, piece)
        forces = skel.getForces()
        # a blow-up stays non-finite once it appears (see step); the sums as dot products with ones
        # (one C call each, the same finiteness as the sums)
        ones = self._ones
        if not math.isfinite(skel.getPositions().dot(ones) + skel.getVelocities().dot(ones) + forces.dot(ones)):
            raise EngineError(f"dart: non-finite state after the steps to t={t0:g}")
        self.last_step_torques = forces[6:]  # getForces returns a new array

    def native_step(self, t0: float, t1: float, motion: JointMotion):
        """The engine's own call(s) of one step [t0, t1] as a callable (see :meth:`_native_call`)."""
        return lambda: self._native_call(t0, t1, motion)

    def _native_call(self, t0: float, t1: float, motion: JointMotion) -> None:
        """One step by DART's own call alone: ``world.step(False)`` with the joint commands and the
        time step as they are (no motion evaluation, no checks): the engine's cost of one step."""
        self.world.step(False)

    def joint_torques(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        qdd = motion.evaluate(t, piece_time=piece_time)[2]
        skel = self.skel
        try:
            commands = skel.getCommands()
            skel.setCommands(np.concatenate([np.zeros(6), qdd]))
            skel.computeForwardDynamics()
            tau = np.array(skel.getForces()[6:])
            skel.setCommands(commands)  # the steps' commands again (advance keeps them between calls)
        except Exception as exc:
            self._commanded = None
            raise EngineError(f"dart: inverse dynamics at t={t:g} failed: {exc}".splitlines()[0]) from None
        if not np.all(np.isfinite(tau)):
            raise EngineError(f"dart: non-finite joint torques at t={t:g}")
        return tau

    def base_acceleration(self) -> np.ndarray:
        """[a_origin, alpha] (world) of the base from DART's last forward dynamics."""
        acc = np.asarray(self.skel.getAccelerations())
        return np.concatenate([acc[3:6], acc[0:3]])

    def close(self) -> None:
        if self.world is not None:
            self.world.removeAllSkeletons()
        self.world = self.skel = None

    @classmethod
    def versions(cls) -> dict:
        if _dart is None:
            return {}
        return {"dartpy": getattr(_dart, "__version__", "unknown")}
