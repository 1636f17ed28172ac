"""PyBullet adapter (Bullet's Featherstone ``btMultiBody``, first-order semi-implicit Euler).

Model: the canonical tree exported by :func:`harness.model.urdf.tree_to_urdf` with ``principal_axes=True``,
written to a private temporary directory and loaded with ``URDF_USE_INERTIA_FROM_FILE`` in a private
``p.DIRECT`` physics client (one per engine instance; every call passes ``physicsClientId``).

Frames.  Bullet keeps every link's pose as its *inertial* frame (origin at the CoM, axes the principal
axes of its inertia); ``getBasePositionAndOrientation`` / ``resetBasePositionAndOrientation`` and
``getBaseVelocity`` / ``resetBaseVelocity`` use the base's inertial frame and its CoM velocity, while
``loadURDF``'s position places the link frame.  The canonical base frame has its origin at the base
CoM but not principal axes, so the adapter converts with the local inertial frame
(``getDynamicsInfo``[3:5]) at every boundary.  ``getLinkStates`` gives the URDF link frames
(``worldLinkFramePosition/Orientation``, which are the canonical body frames) but only to about 2e-7
(measured; single-precision somewhere on the way), so the adapter rebuilds the link frames from the
exact CoM frames (``linkWorldPosition/Orientation``) and the local inertial frames.  Link states are
requested with ``computeForwardKinematics=1`` and ``computeLinkVelocity=1`` (stale after a reset
otherwise).  PyBullet quaternions are (x, y, z, w).

Defaults of Bullet/PyBullet that break a free-floating momentum-conserving simulation, all switched
off at load time (each one is tested in tests/test_pybullet.py):

* inertias replaced by collision-shape values without ``URDF_USE_INERTIA_FROM_FILE``;
* a non-diagonal URDF inertia diagonalised to an absolute 1e-6 kg m^2 only (see harness.model.urdf): the
  URDF is written in principal axes;
* linear and angular damping 0.04 on every multibody (not reported by ``getDynamicsInfo``): it damps
  absolute velocities, so it breaks momentum conservation -> ``changeDynamics(linearDamping=0,
  angularDamping=0, jointDamping=0)`` for the base and every link;
* a velocity motor on every joint that brakes it (and keeps braking after a switch to torque
  control) -> ``VELOCITY_CONTROL`` with zero force, unless the motor drives the prescribed motion;
* a 100 rad/s joint speed clamp -> ``changeDynamics(maxJointVelocity=...)``;
* the 1/240 s default step -> ``setPhysicsEngineParameter(fixedTimeStep=t1 - t0, numSubSteps=0)``;
* Earth gravity is *not* PyBullet's default (it starts at 0), but ``tree.gravity`` is set explicitly.

Prescribed motion (never ``resetJointState`` during a run: a kinematic reset changes the joint
velocities without the reaction on the base and breaks momentum):

Which velocity the motors aim at (``tracking``).  Bullet's step is semi-implicit Euler: the velocity
update ``v1 = v0 + h a`` (motors, constraints) comes first, then ``q1 = q0 + h v1`` with that same
``v1``.  So the velocity Bullet holds at the end of a step is also the one that moved the joint over
the step, and no command puts both q(t1) and q'(t1) on the profile (unless the profile's velocity is
constant over the step):

* ``tracking="velocity"`` (default): the target is the profile's velocity at the step end,
  ``q'_ref(t1)``: the joints end every step at the profile's velocity (exactly, with the Dantzig
  solver below), and their positions run ahead of the profile by ``(h/2)(q'_ref(t) - q'_ref(t_load))``
  for piecewise-constant accelerations on equal steps (the right Riemann sum of a piecewise-linear
  velocity), which is zero again once a profile has stopped.  At a stage end where the joints stop,
  the joints are at rest and on the profile's end position, and the base rate is only what the
  first-order momentum drift of the step leaves (DART's adapter does the same);
* ``tracking="position"``: the target ``(q_ref(t1) - q) / h`` lands q on ``q_ref(t1)`` at every step
  end; the velocity Bullet then holds is the secant ``(q_ref(t1) - q_ref(t0)) / h``, the mean of the
  profile's velocity over the step.  On the step where a profile stops with deceleration ``a`` that
  is ``a h / 2``, not 0, so the reported joint velocity, and the base rate that balances it, lag one
  half step: at a stage end the base rate is ``h / (2 t_accel)`` of its peak (on a one-module case
  exactly 1/1000 at 1 ms with 0.5 s ramps, measured; 2.9e-4 deg/s at the paper mission's stage-1
  end against 1.2e-4 deg/s with ``tracking="velocity"``).

How the motors are driven (``control``):

* ``control="velocity"`` (default): the joint velocity motors, with a force limit (1e9 N m) far above
  any needed torque, drive each joint to the target velocity.  The motor is an internal constraint
  impulse between parent and child, so momentum is conserved by the velocity update.  The motor rows
  of a chain are strongly coupled (an 800 kg base, 1.5 kg links): Bullet's default sequential-impulse
  solver leaves them unconverged (joint velocity 12 % off after 100 iterations, q 3.4e-5 rad off at
  1 ms on the stage-1 tree, measured), so the MLCP Dantzig solver
  (``constraintSolverType=CONSTRAINT_SOLVER_LCP_DANTZIG``) solves them directly: the joints end on the
  target to 1e-15.  The tracked quantity is checked (``tracking_tolerance``) after every ``step``
  call, after the last step of every ``advance`` call (each sample of a run) and, with
  ``tracking="position"``, after every step;
* ``control="torque"``: joint torques from PyBullet's own floating-base inverse dynamics
  (``calculateMassMatrix`` + ``calculateInverseDynamics``) for the joint acceleration
  ``(target - q') / h``; the base acceleration comes from the six unactuated rows.  Same discrete
  dynamics (its torques equal the velocity motors' to 1e-13), but about 3 times the cost per step on
  the stage-1 tree (a mass matrix and an inverse dynamics call from Python every step).

Either way ``state().qd`` is Bullet's own joint velocity at the end of the step, and the base motion
is first-order accurate.

Cost (``advance``, paper mission at dt = 1 ms on a shared 2-core machine): 40-74 us per step in the
run loop against 28-52 us for ``stepSimulation`` alone (:meth:`PyBulletEngine.native_step`; the MLCP
solve is most of it), 172 us with a joint state read, a motor command and a profile evaluation
every step.  UR5 on its platform: 24 us per step against 15 us; the rest is mostly the motor
command of every accelerating step (``setJointMotorControlArray``, about 3 us).

Floating-base ``calculateMassMatrix`` / ``calculateInverseDynamics`` conventions (undocumented; both
silently return wrong numbers for wrongly sized inputs, so the sizes are checked here and the
orderings are pinned by tests against harness.model.kinematics.mass_matrix and Pinocchio):

* ``calculateMassMatrix(body, q_joints)``: joint positions only (n values, PyBullet joint order);
  the matrix is in the velocity [w, v, qd] with w, v the base's angular velocity and CoM velocity in
  base *inertial-frame* coordinates;
* ``calculateInverseDynamics(body, [p, quat, q], [w, v, qd], [dw, a, qdd])``: positions 7 + n,
  velocities and accelerations 6 + n in the same [w, v, qd] order (n alone raises); the base linear
  acceleration is the *classical* one, a = R_in^T (d/dt) v_com_world (not the spatial acceleration);
  the result is [force (3), moment (3), tau (n)], i.e. the base rows in the *other* order.  The base
  quaternion is decoded inconsistently (ZYX Euler angles recomposed as XYZ), which only matters for
  gravity: see :func:`_id_orientation`.

Torques: ``joint_torques`` is PyBullet's own inverse dynamics at the current state (as above).
``applied_torques`` returns what acted during the last step: the motors' ``appliedJointMotorTorque``
(``getJointState``[3]) under velocity control; under torque control Bullet reports 0 there, so the
commanded torques are returned.
"""
from __future__ import annotations

import bisect
import contextlib
import ctypes
import math
import os
import sys
import tempfile
from typing import ClassVar

import numpy as np

from adapters.base import Engine, EngineError, one_line
from adapters.stepping import piecewise_constant, SAME_STEP_RTOL, step_pieces
from harness.model.conventions import cross3, quat_multiply, quat_to_matrix, quat_wxyz, quat_xyzw, quats_to_matrices, skew
from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState
from harness.model.urdf import tree_to_urdf

def _import_pybullet_quietly():
    """Import pybullet with its C-level 'pybullet build time' banner sent to /dev/null.

    The banner is printed with C stdio, which is fully buffered on a pipe (and flushed at exit, after
    any redirection is undone), so C's stdout is made unbuffered first (Python's own sys.stdout does
    not use it) and fd 1 points to /dev/null during the import.
    """
    try:
        libc = ctypes.CDLL(None)
        libc.setvbuf(ctypes.c_void_p.in_dll(libc, "stdout"), None, 2, 0)  # _IONBF
    except (OSError, ValueError):  # pragma: no cover - no C runtime: the banner may show
        pass
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        import pybullet

        return pybullet
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


try:
    p = _import_pybullet_quietly()
except ImportError as exc:  # pragma: no cover - reported through the registry
    raise ImportError(f"pybullet is not installed ({exc})") from None

#: steps of a time grid whose lengths differ by less than this (relative) are one step length: the
#: grid's times t0 + i dt carry the rounding of t (ulp(30 s) = 3.6e-15 s, 3.6e-12 of a 1 ms step)
CONTROLS = ("velocity", "torque")
TRACKING = ("velocity", "position")
#: tree joint kind -> the PyBullet joint type its URDF joint must load as
JOINT_TYPES = {"revolute": p.JOINT_REVOLUTE, "prismatic": p.JOINT_PRISMATIC}
MAX_LINKS = 121  # PyBullet keeps 128 positions per multibody, 7 of them for a free base (see load)



def _conj(q_wxyz) -> np.ndarray:
    return np.array([q_wxyz[0], -q_wxyz[1], -q_wxyz[2], -q_wxyz[3]])


def _id_orientation(R_in: np.ndarray) -> np.ndarray:
    """Base orientation input (x, y, z, w) for ``calculateInverseDynamics`` that makes its tree see R_in.

    PyBullet converts the quaternion it is given to Z-Y-X Euler angles (``getEulerZYX``: roll, pitch,
    yaw) and hands them to Bullet's inverse-dynamics tree, whose floating base composes them the
    other way round, R = Rx(roll) Ry(pitch) Rz(yaw).  So R_in is decomposed as Rx(a) Ry(b) Rz(c) and
    the quaternion of Rz(c) Ry(b) Rx(a) is passed (measured: gravity forces then agree with
    Pinocchio to 2e-16 relative, and are 76 % off with the plain quaternion).  Loses accuracy near
    b = +-90 deg (Euler singularity); only matters with gravity.
    """
    from scipy.spatial.transform import Rotation

    a, b, c = Rotation.from_matrix(R_in).as_euler("XYZ")
    return Rotation.from_euler("ZYX", [c, b, a]).as_quat()  # scipy quaternions are (x, y, z, w)


@contextlib.contextmanager
def _quiet_c_stdout():
    """Silence file descriptor 1 (Bullet's printf) for the duration of the block."""
    try:
        libc = ctypes.CDLL(None)
    except OSError:  # pragma: no cover - no C runtime to flush: leave stdout alone
        yield
        return
    sys.stdout.flush()
    libc.fflush(None)
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


class PyBulletEngine(Engine):
    name: ClassVar[str] = "pybullet"
    nominal_order: ClassVar[int] = 1
    torque_semantics: ClassVar[str] = (
        "PyBullet floating-base inverse dynamics (calculateMassMatrix + calculateInverseDynamics) at the current state"
    )

    def __init__(
        self,
        dt: float = 1e-3,
        control: str = "velocity",
        tracking: str = "velocity",
        motor_force: float = 1.0e9,
        solver_iterations: int = 100,
        max_joint_velocity: float = 1.0e6,
        tracking_tolerance: float = 1e-9,
        **options,
    ):
        super().__init__(dt, **options)
        if control not in CONTROLS:
            raise EngineError(f"pybullet: control must be one of {', '.join(CONTROLS)}, not {control!r}")
        if tracking not in TRACKING:
            raise EngineError(f"pybullet: tracking must be one of {', '.join(TRACKING)}, not {tracking!r}")
        self.control = control
        self.tracking = tracking
        self.motor_force = float(motor_force)
        self.solver_iterations = int(solver_iterations)
        self.max_joint_velocity = float(max_joint_velocity)
        #: largest miss of the tracked quantity at a step end that is accepted (|q' - q'_ref(t1)| in
        #: rad/s or m/s with tracking="velocity", |q - q_ref(t1)| in rad or m with "position");
        #: larger raises EngineError
        self.tracking_tolerance = float(tracking_tolerance)
        #: largest miss of the tracked quantity seen at a checked step end since load (see advance)
        self.tracking_error = 0.0
        self._cid: int | None = None
        self._body = None
        self._h = None
        self._last_tau = None

    # -- model ----------------------------------------------------------------------------------
    def load(self, tree: MultibodyTree, state: TreeState, t: float = 0.0) -> None:
        self.close()
        if tree.n_joints > MAX_LINKS:
            # measured: PyBullet's state holds 128 positions per multibody, 7 for the free base; with
            # 122..127 joints the extra joint states read 0, from 128 every state query fails
            raise EngineError(f"pybullet: a multibody holds at most {MAX_LINKS} joints in this build; the tree has {tree.n_joints}")
        try:
            cid = p.connect(p.DIRECT)
        except Exception as exc:
            raise EngineError(f"pybullet: cannot start a DIRECT physics client: {one_line(exc)}") from None
        if cid < 0:
            raise EngineError("pybullet: cannot start a DIRECT physics client")
        self._cid = cid
        try:
            self._build(tree)
            self._set_state(state)
        except EngineError:
            self.close()
            raise
        except Exception as exc:  # pybullet.error from the C API
            self.close()
            raise EngineError(f"pybullet: cannot load {tree.label or 'the tree'}: {one_line(exc)}") from None
        self._t = float(t)
        self._last_tau = np.zeros(tree.n_joints)
        self.tracking_error = 0.0

    def _build(self, tree: MultibodyTree) -> None:
        cid = self._cid
        with tempfile.TemporaryDirectory(prefix="msr_pybullet_") as d:
            path = os.path.join(d, "tree.urdf")
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(tree_to_urdf(tree, name=tree.label or "msr", principal_axes=True))
            body = p.loadURDF(
                path, flags=p.URDF_USE_INERTIA_FROM_FILE | p.URDF_MAINTAIN_LINK_ORDER, physicsClientId=cid
            )
        if body < 0:
            raise EngineError("pybullet: loadURDF failed")
        n = p.getNumJoints(body, physicsClientId=cid)
        if n != tree.n_joints:
            raise EngineError(f"pybullet: loaded {n} joints, the tree has {tree.n_joints}")
        link_of = {}
        for i in range(n):
            info = p.getJointInfo(body, i, physicsClientId=cid)
            link_of[info[1].decode()] = i
        idx = []
        for joint in tree.joints:
            if joint.name not in link_of:
                raise EngineError(f"pybullet: joint {joint.name} missing from the loaded model")
            i = link_of[joint.name]
            info = p.getJointInfo(body, i, physicsClientId=cid)
            if info[2] != JOINT_TYPES[joint.kind]:
                raise EngineError(f"pybullet: joint {joint.name} loaded with PyBullet joint type {info[2]}, not {joint.kind}")
            if info[16] != (-1 if joint.parent == 0 else link_of[tree.joints[joint.parent - 1].name]):
                raise EngineError(f"pybullet: joint {joint.name} has the wrong parent link")
            idx.append(i)
        self._body, self._n = body, n
        self._idx = idx  # PyBullet joint index of tree joint j (a list, for PyBullet's calls)
        self._order = np.asarray(idx, dtype=int)  # the same, for indexing arrays (integer even when empty)
        self._perm = np.empty(n, dtype=int)  # tree joint of PyBullet joint i
        self._perm[idx] = np.arange(n)
        self.tree = tree
        # local inertial frames (CoM position, principal axes) of every body, in the body frame
        links = [-1] + idx
        self._links = links
        self._loc_p = np.empty((tree.n_bodies, 3))
        self._loc_q = np.empty((tree.n_bodies, 4))  # (w, x, y, z)
        for k, link in enumerate(links):
            info = p.getDynamicsInfo(body, link, physicsClientId=cid)
            body_k = tree.bodies[k]
            if abs(info[0] - body_k.mass) > 1e-12 * body_k.mass:
                raise EngineError(f"pybullet: body {body_k.name} mass {info[0]} differs from {body_k.mass}")
            self._loc_p[k] = info[3]
            self._loc_q[k] = quat_wxyz(info[4])
            R = quat_to_matrix(self._loc_q[k])
            I = R @ np.diag(info[2]) @ R.T
            if np.abs(I - body_k.inertia).max() > 1e-12 * np.abs(body_k.inertia).max():
                raise EngineError(f"pybullet: body {body_k.name} inertia was not taken from the URDF")
            if k > 0:
                # getJointInfo's axis is in the child's *inertial* frame
                axis = R @ np.array(p.getJointInfo(body, link, physicsClientId=cid)[13])
                if np.abs(axis - tree.joints[k - 1].axis).max() > 1e-14:
                    raise EngineError(f"pybullet: joint {tree.joints[k - 1].name} axis {axis} differs from the tree's")
        self._R_loc0 = quat_to_matrix(self._loc_q[0])
        self._loc_R_T = np.swapaxes(quats_to_matrices(self._loc_q), -1, -2)  # body frame -> inertial frame
        # switch off damping, joint damping and the speed clamp; disable the default motors
        for link in links:
            p.changeDynamics(
                body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                maxJointVelocity=self.max_joint_velocity, physicsClientId=cid,
            )
        if n:
            p.setJointMotorControlArray(
                body, list(range(n)), p.VELOCITY_CONTROL, targetVelocities=[0.0] * n, forces=[0.0] * n,
                physicsClientId=cid,
            )
        g = np.asarray(tree.gravity, dtype=float)
        p.setGravity(float(g[0]), float(g[1]), float(g[2]), physicsClientId=cid)
        self._set_step(self.dt)
        self._forces = [self.motor_force] * n
        p.setPhysicsEngineParameter(
            numSolverIterations=self.solver_iterations, solverResidualThreshold=0.0, physicsClientId=cid
        )
        if self.control == "velocity":
            # the default sequential-impulse solver leaves the coupled motor rows far from converged
            # (joint velocity 12 % off after 100 iterations on the stage-1 tree, measured); the MLCP
            # Dantzig solver solves them directly.  It prints two lines on the C stdout: silenced.
            with _quiet_c_stdout():
                p.setPhysicsEngineParameter(constraintSolverType=p.CONSTRAINT_SOLVER_LCP_DANTZIG, physicsClientId=cid)

    def _set_step(self, h: float) -> None:
        p.setPhysicsEngineParameter(fixedTimeStep=float(h), numSubSteps=0, physicsClientId=self._cid)
        self._h = float(h)

    # -- state ----------------------------------------------------------------------------------
    def _set_state(self, state: TreeState) -> None:
        tree, cid, body = self.tree, self._cid, self._body
        q = np.asarray(state.q, dtype=float)
        qd = np.asarray(state.qd, dtype=float)
        if q.shape != (tree.n_joints,) or qd.shape != (tree.n_joints,):
            raise EngineError(f"pybullet: state has {q.size} joints, the tree {tree.n_joints}")
        qt = np.asarray(state.base_quat, dtype=float)
        nq = np.linalg.norm(qt)
        if not np.isfinite(nq) or abs(nq - 1.0) > 1e-6:
            raise EngineError(f"pybullet: base quaternion {qt} is not a unit quaternion")
        qt = qt / nq
        R = quat_to_matrix(qt)
        r = R @ self._loc_p[0]
        pos = np.asarray(state.base_position, dtype=float) + r
        orn = quat_multiply(qt, self._loc_q[0])
        w = np.asarray(state.base_angular_velocity, dtype=float)
        v = np.asarray(state.base_linear_velocity, dtype=float) + np.cross(w, r)
        p.resetBasePositionAndOrientation(body, pos.tolist(), quat_xyzw(orn).tolist(), physicsClientId=cid)
        p.resetBaseVelocity(body, v.tolist(), w.tolist(), physicsClientId=cid)
        for j, i in enumerate(self._idx):
            p.resetJointState(body, i, float(q[j]), float(qd[j]), physicsClientId=cid)

    def _raw(self):
        """PyBullet state: base inertial pose and velocity, joint q, qd (tree order)."""
        cid, body = self._cid, self._body
        try:
            pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
            v, w = p.getBaseVelocity(body, physicsClientId=cid)
            js = p.getJointStates(body, list(range(self._n)), physicsClientId=cid) if self._n else []
        except Exception as exc:
            raise EngineError(f"pybullet: cannot read the state: {one_line(exc)}") from None
        q = np.array([s[0] for s in js])[self._order]
        qd = np.array([s[1] for s in js])[self._order]
        return np.array(pos), np.array(orn), np.array(v), np.array(w), q, qd, js

    def state(self) -> TreeState:
        self._require()
        pos, orn, v, w, q, qd, _ = self._raw()
        qt = quat_multiply(quat_wxyz(orn), _conj(self._loc_q[0]))
        qt /= np.linalg.norm(qt)
        if qt[0] < 0:
            qt = -qt
        R = quat_to_matrix(qt)
        r = R @ self._loc_p[0]
        return TreeState(pos - r, qt, v - cross3(w, r), w, q, qd)

    def body_states(self) -> BodyStates:
        """World body states from PyBullet's own link states (URDF link frames = canonical body frames)."""
        self._require()
        cid, body, tree = self._cid, self._body, self.tree
        st = self.state()
        N = tree.n_bodies
        R = np.empty((N, 3, 3))
        origin = np.empty((N, 3))
        com = np.empty((N, 3))
        v = np.empty((N, 3))
        w = np.empty((N, 3))
        try:
            pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=cid)
            vb, wb = p.getBaseVelocity(body, physicsClientId=cid)
            # computeForwardKinematics=1: otherwise the link states are stale after a reset
            ls = p.getLinkStates(
                body, self._idx, computeLinkVelocity=1, computeForwardKinematics=1, physicsClientId=cid
            ) if self._n else []
        except Exception as exc:
            raise EngineError(f"pybullet: cannot read the link states: {one_line(exc)}") from None
        R[0] = st.base_rotation
        origin[0] = st.base_position
        com[0], v[0], w[0] = pos, vb, wb
        if ls:
            # the link frame from the CoM frame [0], [1] and the local inertial frame: PyBullet's own
            # worldLinkFramePosition/Orientation [4], [5] are only accurate to about 2e-7 (measured)
            q_com = np.array([s[1] for s in ls])[:, [3, 0, 1, 2]]  # (x, y, z, w) -> (w, x, y, z)
            R[1:] = quats_to_matrices(q_com) @ self._loc_R_T[1:]
            com[1:] = [s[0] for s in ls]
            origin[1:] = com[1:] - np.einsum("kab,kb->ka", R[1:], self._loc_p[1:])
            v[1:] = [s[6] for s in ls]
            w[1:] = [s[7] for s in ls]
        return BodyStates(R=R, origin=origin, com=com, v=v, w=w)

    # -- PyBullet's own dynamics ----------------------------------------------------------------
    def velocity_map(self, state: TreeState | None = None) -> np.ndarray:
        """T with u_pybullet = T @ [v_base world, w_base world, qd] (u_pybullet = [w, v_com in the
        base inertial frame, qd in PyBullet joint order]); M_harness = T^T M_pybullet T."""
        st = self.state() if state is None else state
        R = st.base_rotation
        Rin_T = (R @ self._R_loc0).T
        r = R @ self._loc_p[0]
        n = self.tree.n_joints
        T = np.zeros((6 + n, 6 + n))
        T[0:3, 3:6] = Rin_T
        T[3:6, 0:3] = Rin_T
        T[3:6, 3:6] = -Rin_T @ skew(r)
        T[6 + self._order, 6 + np.arange(n)] = 1.0
        return T

    def mass_matrix(self, q_tree=None) -> np.ndarray:
        """PyBullet's ``calculateMassMatrix`` at joint angles q (tree order), PyBullet ordering."""
        self._require()
        q = self._raw()[4] if q_tree is None else np.asarray(q_tree, dtype=float)
        if q.shape != (self._n,):
            raise EngineError(f"pybullet: mass matrix needs {self._n} joint positions, got {q.size}")
        M = np.array(p.calculateMassMatrix(self._body, q[self._perm].tolist(), physicsClientId=self._cid))
        if M.shape != (6 + self._n, 6 + self._n):
            raise EngineError(f"pybullet: calculateMassMatrix returned shape {M.shape}")
        return M

    def generalized_forces(self, u_pb, a_pb) -> np.ndarray:
        """``calculateInverseDynamics`` at the current pose (PyBullet ordering, see the module notes),
        rows reordered to [moment, force, tau] so that they match the [w, v, qd] columns of the mass
        matrix: M a_pb + h = generalized_forces(u_pb, a_pb), with a_pb = [dw, R_in^T a_com, qdd]."""
        pos, orn, _, _, q, _, _ = self._raw()
        n = self._n
        u_pb = np.asarray(u_pb, dtype=float)
        a_pb = np.asarray(a_pb, dtype=float)
        if u_pb.shape != (6 + n,) or a_pb.shape != (6 + n,):
            raise EngineError("pybullet: inverse dynamics needs 6 + n velocities and accelerations")
        if np.any(np.asarray(self.tree.gravity, dtype=float)):
            # only gravity depends on the base attitude; see _id_orientation for the encoding
            orn = _id_orientation(quat_to_matrix(quat_wxyz(orn)))
        x = np.concatenate([pos, orn, q[self._perm]])
        out = np.array(p.calculateInverseDynamics(self._body, x.tolist(), u_pb.tolist(), a_pb.tolist(), physicsClientId=self._cid))
        if out.shape != (6 + n,):
            raise EngineError(f"pybullet: calculateInverseDynamics returned {out.size} values, expected {6 + n}")
        return np.concatenate([out[3:6], out[0:3], out[6:]])

    def _mixed(self, qdd_tree: np.ndarray):
        """Base acceleration and joint torques (tree order) for joint accelerations qdd at the current
        state, from PyBullet's own M and inverse dynamics: [M_bb M_bq; M_qb M_qq] [a_b; qdd] + h = [0; tau]."""
        st = self.state()
        T = self.velocity_map(st)
        u_pb = T @ st.velocity_vector()
        M = self.mass_matrix(st.q)
        qdd_pb = np.asarray(qdd_tree, dtype=float)[self._perm]
        h = self.generalized_forces(u_pb, np.zeros(6 + self._n))
        a_b = -np.linalg.solve(M[:6, :6], M[:6, 6:] @ qdd_pb + h[:6])
        tau_pb = M[6:, :6] @ a_b + M[6:, 6:] @ qdd_pb + h[6:]
        return a_b, tau_pb[self._order]

    # -- stepping -------------------------------------------------------------------------------
    def _drive(self, h: float, q_ref: np.ndarray, qd_ref: np.ndarray) -> np.ndarray:
        """Set the joint drive of a step of length h that should end on the profile's (q_ref, qd_ref)
        (tree order); returns the tracked reference the step must end on (qd_ref or q_ref)."""
        cid, body = self._cid, self._body
        js = None
        if self.tracking == "velocity":
            target = reference = qd_ref
        else:
            js = p.getJointStates(body, self._idx, physicsClientId=cid)
            target = (q_ref - np.array([s[0] for s in js])) / h  # joint velocity that lands on q_ref(t1)
            reference = q_ref
        if self.control == "velocity":
            p.setJointMotorControlArray(body, self._idx, p.VELOCITY_CONTROL, targetVelocities=target.tolist(),
                                        forces=self._forces, physicsClientId=cid)
        else:
            if js is None:
                js = p.getJointStates(body, self._idx, physicsClientId=cid)
            _, tau = self._mixed((target - np.array([s[1] for s in js])) / h)
            p.setJointMotorControlArray(body, self._idx, p.TORQUE_CONTROL, forces=tau.tolist(), physicsClientId=cid)
            self._last_tau = tau
        return reference

    def _check(self, t1: float, reference) -> None:
        """After a step to t1: the state is finite and the joints ended on ``reference`` (an array or
        a list); keeps the motor torques of that step for :meth:`applied_torques`.  Plain Python on
        the few numbers PyBullet returns as tuples (a call per sample)."""
        cid, body = self._cid, self._body
        pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        if not math.isfinite(pos[0] + pos[1] + pos[2]):
            raise EngineError(f"pybullet: non-finite state after the step to t = {t1:.6g} s")
        if not self._n:
            return
        js = p.getJointStates(body, self._idx, physicsClientId=cid)
        k = 1 if self.tracking == "velocity" else 0
        reference = reference.tolist() if isinstance(reference, np.ndarray) else reference
        err = max(abs(s[k] - r) for s, r in zip(js, reference))  # nan if either is nan
        self.tracking_error = max(self.tracking_error, err)
        if not err <= self.tracking_tolerance:
            unit = "rad/s or m/s" if k else "rad or m"
            raise EngineError(f"pybullet: joints missed the prescribed motion by {err:.3g} {unit} ({self.tracking} "
                              f"tracking) at t = {t1:.6g} s (constraint solver not converged?)")
        if self.control == "velocity":
            self._last_tau = np.array([s[3] for s in js])

    def step(self, t0: float, t1: float, motion: JointMotion) -> None:
        self.advance(t0, (t1,), motion)

    def advance(self, t0: float, ends, motion: JointMotion) -> None:
        """Steps through ``ends``: per step the joint drive and ``stepSimulation``.  The check (finite
        state, joints on the tracked reference) and the motor torques follow the last step of the
        call (the run loop's sample), and every step with ``tracking="position"``, which reads the
        joints anyway.  With constant accelerations on each profile piece (trapezoids) the profile is
        evaluated once per piece and continued as the polynomial it is (q' linear, q quadratic in t),
        the same values to round-off; with the velocity motors tracking the velocity, a piece without
        acceleration (cruise, rest) sets the motors' target once: a step is then ``stepSimulation``
        alone."""
        self._require()
        if self.tracking == "velocity" and self.control == "velocity" and piecewise_constant(motion) and self._n:
            return self._advance_velocity_pieces(float(t0), ends, motion)
        cid = self._cid
        fast = piecewise_constant(motion)
        breakpoints = list(motion.breakpoints)
        piece, base, t_base = None, None, 0.0
        every_step = self.tracking == "position"
        t0 = float(t0)
        last = len(ends) - 1
        for i, t1 in enumerate(ends):
            t1 = float(t1)
            h = t1 - t0
            if not h > 0:
                raise EngineError(f"pybullet: step [{t0}, {t1}] is empty")
            try:
                if abs(h - self._h) > SAME_STEP_RTOL * h:  # grid steps differ from dt by rounding only
                    self._set_step(h)
                pt = motion.piece_time(t0, t1)
                if fast:
                    k = bisect.bisect_right(breakpoints, pt)
                    if k != piece:
                        piece, base, t_base = k, motion.evaluate(pt, piece_time=pt), pt
                    u = t1 - t_base
                    q_ref = base[0] + u * (base[1] + 0.5 * u * base[2])
                    qd_ref = base[1] + u * base[2]
                else:
                    q_ref, qd_ref, _ = motion.evaluate(t1, piece_time=pt)
                reference = self._drive(h, q_ref, qd_ref)
                p.stepSimulation(physicsClientId=cid)
                if every_step or i == last:
                    self._check(t1, reference)
            except EngineError:
                raise
            except Exception as exc:
                raise EngineError(f"pybullet: step at t = {t0:.6g} s failed: {one_line(exc)}") from None
            t0 = t1
        self._t = t0

    def _advance_velocity_pieces(self, t0: float, ends, motion: JointMotion) -> None:
        """:meth:`advance` for velocity motors tracking the velocity of trapezoid profiles: the target
        q'_ref(t1) = q'(piece) + q''(piece) (t1 - t_piece), with t_piece the piece time of the call's
        first step on that piece; computed for a whole run of steps on one piece at once (the same
        floating-point operations), and set only when it changes (every step of an accelerating
        piece, once on a piece without acceleration)."""
        cid, body, idx, forces = self._cid, self._body, self._idx, self._forces
        hs, times, pieces = step_pieces("pybullet", t0, ends, motion)
        if not hs:
            self._t = float(t0)
            return
        ends = [float(t) for t in ends]
        set_motors, step_simulation, velocity = p.setJointMotorControlArray, p.stepSimulation, p.VELOCITY_CONTROL
        target, i, n = None, 0, len(hs)
        try:
            while i < n:
                j = i + 1
                while j < n and pieces[j] == pieces[i]:
                    j += 1
                t_p = times[i]
                _, qd_p, qdd_p = motion.evaluate(t_p, piece_time=t_p)
                accelerating = bool(np.any(qdd_p))
                stop = j if accelerating else i + 1
                targets = (qd_p + np.multiply.outer(np.array(ends[i:stop]) - t_p, qdd_p)).tolist()
                for s in range(i, j):
                    h = hs[s]
                    if abs(h - self._h) > SAME_STEP_RTOL * h:  # grid steps differ from dt by rounding only
                        self._set_step(h)
                    if accelerating or s == i:
                        target = targets[s - i]
                        set_motors(body, idx, velocity, targetVelocities=target, forces=forces, physicsClientId=cid)
                    step_simulation(physicsClientId=cid)
                i = j
            if target is not None:
                self._check(ends[-1], target)
        except EngineError:
            raise
        except Exception as exc:
            t = ends[i - 1] if i else float(t0)
            raise EngineError(f"pybullet: step at t = {t:.6g} s failed: {one_line(exc)}") from None
        self._t = ends[-1]

    def native_step(self, t0: float, t1: float, motion: JointMotion):
        """The engine's own call(s) of one step [t0, t1] as a callable (see :meth:`_native_call`)."""
        return lambda: self._native_call(t0, t1, motion)

    def _native_call(self, t0: float, t1: float, motion: JointMotion) -> None:
        """One step by PyBullet's own calls alone: ``stepSimulation`` with the joint motors as the last
        step set them (no motion evaluation, no check): the engine's cost of one step."""
        p.stepSimulation(physicsClientId=self._cid)

    def joint_torques(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        self._require()
        qdd = motion.evaluate(t, piece_time=piece_time)[2]
        try:
            return self._mixed(qdd)[1]
        except EngineError:
            raise
        except Exception as exc:
            raise EngineError(f"pybullet: inverse dynamics at t = {t:.6g} s failed: {one_line(exc)}") from None

    def applied_torques(self) -> np.ndarray:
        """Joint torques (tree order) that acted during the last step (motor torques or commanded)."""
        self._require()
        return np.array(self._last_tau, dtype=float)

    # -- housekeeping ---------------------------------------------------------------------------
    def _require(self):
        if self._cid is None:
            raise EngineError("pybullet: no model loaded (call load first)")

    def close(self) -> None:
        if self._cid is not None:
            try:
                p.disconnect(physicsClientId=self._cid)
            except Exception:
                pass
            self._cid = None
            self._body = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    @classmethod
    def versions(cls) -> dict:
        from importlib.metadata import PackageNotFoundError, version

        try:
            v = version("pybullet")
        except PackageNotFoundError:  # pragma: no cover
            v = "unknown"
        return {"pybullet": v, "pybullet_api": str(p.getAPIVersion())}
