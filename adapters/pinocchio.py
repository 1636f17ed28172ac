"""Pinocchio adapter: the reference-grade engine and the cost yardstick.

The model is built in code from the canonical tree (:func:`build_model`): a free-flyer root whose joint
frame is the base frame (origin at the base CoM), one ``JointModelRevoluteUnaligned`` per module joint
with placement ``SE3(I, joint.origin)``, the body inertias appended to their joints, and a body frame
``B<i>`` per body.  Because every joint placement has the identity rotation, Pinocchio's joint frames
*are* the canonical body frames.

Mixed dynamics (joints prescribed, base free): the six unactuated rows of ``M v' + h = [0; tau]`` give

    M_bb a_base = -RNEA(q, v, [0; q''])[:6]

with ``M_bb`` the composite inertia of the whole tree in the base frame (base inertia plus
``computeSupportedInertiaByFrame`` of the base frame, O(n); the CRBA would be O(n^2) on a chain).
Joint torques are RNEA on the full acceleration ``[a_base; q'']``.

Integration: classical RK4 written as a Runge-Kutta-Munthe-Kaas method on SE(3) for the base
(``q_k = q_0 exp(Theta_k)``, stage slopes ``K = dexp^-1_Theta(nu)`` via ``Jlog6``), with the base
twist (Pinocchio's local-frame free-flyer velocity) a plain vector.  Dropping the ``dexp^-1``
correction (adding local twists of different stages directly, the naive "RK4 with pin.integrate")
makes the scheme only second order on a rotating base: halving the step divides the attitude error by
4.0 instead of 16.0 (tests/test_pinocchio.py measures both).
The module joints are not integrated: every stage takes q, q', q'' from the prescribed motion at the
stage time, using the piece selected by ``motion.piece_time(t0, t1)``.

Pitfalls handled here (each one tested):

* ``Model.gravity`` defaults to (0, 0, -9.81): it is set from ``tree.gravity``;
* the free-flyer ``q`` stores the quaternion as (x, y, z, w), while ``pin.Quaternion(w, x, y, z)``
  takes w first and the harness uses (w, x, y, z): conversions go through
  :func:`harness.model.conventions.quat_xyzw` / ``quat_wxyz`` only;
* the free-flyer velocity is the base twist in the *base's local frame*, the harness's is world;
* ``JointModelRevoluteUnaligned`` keeps a non-unit axis as given (silently scaling the joint): the
  axis is normalised and checked on the built model;
* the model is never modified after it is built (``load`` rebuilds it).
"""
from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from adapters.base import Engine, EngineError, one_line
from harness.model.conventions import quat_to_matrix, quat_wxyz, quat_xyzw
from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState

try:
    import pinocchio as pin
except ImportError as exc:  # pragma: no cover - reported through the registry
    raise ImportError(f"pinocchio is not installed ({exc})") from None

BASE_JOINT = "root"


def build_model(tree: MultibodyTree) -> "pin.Model":
    """Pinocchio model of a canonical tree (joint ids: base 1, joint j -> j + 2)."""
    model = pin.Model()
    model.name = tree.label or "tree"
    base = tree.bodies[0]
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), BASE_JOINT)
    model.appendBodyToJoint(jid, _inertia(base), pin.SE3.Identity())
    frame_of_joint = {jid: model.addBodyFrame(base.name, jid, pin.SE3.Identity(), 0)}
    for j, joint in enumerate(tree.joints):
        axis = np.asarray(joint.axis, dtype=float)
        norm = float(np.linalg.norm(axis))
        if not abs(norm - 1.0) < 1e-9:
            raise EngineError(f"joint {joint.name}: axis {axis} is not a unit vector")
        axis = axis / norm
        parent = joint.parent + 1
        jid = model.addJoint(
            parent, pin.JointModelRevoluteUnaligned(axis), pin.SE3(np.eye(3), np.asarray(joint.origin, float)), joint.name
        )
        if jid != j + 2:
            raise EngineError(f"joint {joint.name}: unexpected Pinocchio joint id {jid}")
        # RevoluteUnaligned keeps whatever vector it is given: a scaled axis scales the joint.
        if abs(np.linalg.norm(model.joints[jid].extract().axis) - 1.0) > 1e-14:
            raise EngineError(f"joint {joint.name}: Pinocchio joint axis is not unit")
        child = tree.bodies[joint.child]
        model.appendBodyToJoint(jid, _inertia(child), pin.SE3.Identity())
        frame_of_joint[jid] = model.addBodyFrame(child.name, jid, pin.SE3.Identity(), frame_of_joint[parent])
    g = np.asarray(tree.gravity, dtype=float)
    model.gravity = pin.Motion(g, np.zeros(3))  # Pinocchio's default is (0, 0, -9.81)
    return model


def _inertia(body) -> "pin.Inertia":
    return pin.Inertia(float(body.mass), np.asarray(body.com, float), np.asarray(body.inertia, float))


def to_pinocchio(tree: MultibodyTree, state: TreeState) -> tuple[np.ndarray, np.ndarray]:
    """Harness state -> Pinocchio (q, v): quaternion (x, y, z, w), base twist in the base frame."""
    qt = np.asarray(state.base_quat, dtype=float)
    n = np.linalg.norm(qt)
    if not np.isfinite(n) or abs(n - 1.0) > 1e-6:
        raise EngineError(f"base quaternion {qt} is not a unit quaternion")
    if abs(n - 1.0) > 1e-14:
        qt = qt / n
    R = quat_to_matrix(qt)
    q = np.concatenate([np.asarray(state.base_position, float), quat_xyzw(qt), np.asarray(state.q, float)])
    v = np.concatenate(
        [R.T @ np.asarray(state.base_linear_velocity, float), R.T @ np.asarray(state.base_angular_velocity, float),
         np.asarray(state.qd, float)]
    )
    if q.size != 7 + tree.n_joints or v.size != 6 + tree.n_joints:
        raise EngineError(f"state has {len(state.q)} joints, the tree {tree.n_joints}")
    return q, v


def from_pinocchio(q: np.ndarray, v: np.ndarray) -> TreeState:
    """Pinocchio (q, v) -> harness state (world frame, quaternion (w, x, y, z))."""
    qt = quat_wxyz(q[3:7])
    R = quat_to_matrix(qt)
    return TreeState(
        np.array(q[0:3], dtype=float), qt, R @ v[0:3], R @ v[3:6], np.array(q[7:], dtype=float), np.array(v[6:], dtype=float)
    )


def velocity_map(R: np.ndarray, n_joints: int) -> np.ndarray:
    """T with v_pinocchio = T @ [v_base world, w_base world, qd] (so M_harness = T^T M_pin T)."""
    T = np.eye(6 + n_joints)
    T[0:3, 0:3] = R.T
    T[3:6, 3:6] = R.T
    return T


class PinocchioEngine(Engine):
    name: ClassVar[str] = "pinocchio"
    nominal_order: ClassVar[int] = 4

    def __init__(self, dt: float = 1e-3, **options):
        super().__init__(dt, **options)
        self.model = None
        self.data = None

    # -- model and state ------------------------------------------------------------------------
    def load(self, tree: MultibodyTree, state: TreeState, t: float = 0.0) -> None:
        try:
            model = build_model(tree)
            q, v = to_pinocchio(tree, state)
        except EngineError:
            raise
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError from C++
            raise EngineError(f"pinocchio: cannot build the model of {tree.label or 'the tree'}: {one_line(exc)}") from None
        self.tree = tree
        self.model = model
        self.data = model.createData()
        self._base_frame = model.getFrameId(tree.bodies[0].name)
        self._base_inertia = model.inertias[1]
        self._q = q
        self._v = v
        self._a = np.zeros(model.nv)
        self._qw = np.zeros(model.nq)  # work arrays of the integrator stages
        self._vw = np.zeros(model.nv)
        self._t = float(t)

    def state(self) -> TreeState:
        self._require()
        return from_pinocchio(self._q, self._v)

    def pinocchio_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of Pinocchio's (q, v)."""
        self._require()
        return self._q.copy(), self._v.copy()

    def body_states(self) -> BodyStates:
        """Body states from Pinocchio's own forward kinematics (joint frames = canonical body frames)."""
        self._require()
        model, data = self.model, self.data
        try:
            pin.forwardKinematics(model, data, self._q, self._v)
        except Exception as exc:
            raise EngineError(f"pinocchio: forward kinematics failed: {one_line(exc)}") from None
        N = self.tree.n_bodies
        R = np.empty((N, 3, 3))
        origin = np.empty((N, 3))
        v_origin = np.empty((N, 3))
        w = np.empty((N, 3))
        for i in range(N):
            jid = i + 1
            M = data.oMi[jid]
            R[i] = M.rotation
            origin[i] = M.translation
            nu = pin.getVelocity(model, data, jid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            v_origin[i] = nu.linear
            w[i] = nu.angular
        com = origin + np.einsum("nij,nj->ni", R, np.array([b.com for b in self.tree.bodies], dtype=float))
        v = v_origin + np.cross(w, com - origin)
        return BodyStates(R=R, origin=origin, com=com, v=v, w=w)

    # -- dynamics -------------------------------------------------------------------------------
    def _base_acceleration(self, q: np.ndarray, v: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Base acceleration (Pinocchio local coordinates) for prescribed joint accelerations."""
        model, data, a = self.model, self.data, self._a
        a[0:6] = 0.0
        a[6:] = qdd
        f = pin.rnea(model, data, q, v, a)[0:6]
        pin.forwardKinematics(model, data, q)
        Y = pin.computeSupportedInertiaByFrame(model, data, self._base_frame, True) + self._base_inertia
        return -(Y.inverse() @ f)

    def _stage(self, Mb: "pin.SE3", nu: np.ndarray, joints) -> np.ndarray:
        """Base acceleration at base pose ``Mb``, base twist ``nu`` and joint values ``joints``."""
        q, v = self._qw, self._vw
        q[0:7] = pin.SE3ToXYZQUAT(Mb)
        q[7:] = joints[0]
        v[0:6] = nu
        v[6:] = joints[1]
        return self._base_acceleration(q, v, joints[2])

    def step(self, t0: float, t1: float, motion: JointMotion) -> None:
        self._require()
        t0, t1 = float(t0), float(t1)
        h = t1 - t0
        if not h > 0:
            raise EngineError(f"pinocchio: step [{t0}, {t1}] is empty")
        pt = motion.piece_time(t0, t1)
        try:
            # joint values at the stage times, all on the step's own profile pieces
            J0 = motion.evaluate(t0, piece_time=pt)
            Jm = motion.evaluate(t0 + 0.5 * h, piece_time=pt)
            J1 = motion.evaluate(t1, piece_time=pt)
            M0 = pin.XYZQUATToSE3(self._q[0:7])
            nu0 = self._v[0:6].copy()
            # RKMK4 on SE(3): stage poses M0 exp(Theta_k), slopes K_k = dexp^-1_{Theta_k}(nu_k) = Jlog6(exp Theta_k) nu_k
            K1 = nu0
            A1 = self._stage(M0, nu0, J0)
            E = pin.exp6(0.5 * h * K1)
            nu = nu0 + 0.5 * h * A1
            K2 = pin.Jlog6(E) @ nu
            A2 = self._stage(M0 * E, nu, Jm)
            E = pin.exp6(0.5 * h * K2)
            nu = nu0 + 0.5 * h * A2
            K3 = pin.Jlog6(E) @ nu
            A3 = self._stage(M0 * E, nu, Jm)
            E = pin.exp6(h * K3)
            nu = nu0 + h * A3
            K4 = pin.Jlog6(E) @ nu
            A4 = self._stage(M0 * E, nu, J1)
            M1 = M0 * pin.exp6((h / 6.0) * (K1 + 2.0 * K2 + 2.0 * K3 + K4))
            nu1 = nu0 + (h / 6.0) * (A1 + 2.0 * A2 + 2.0 * A3 + A4)
        except Exception as exc:
            raise EngineError(f"pinocchio: step at t = {t0:.6g} s failed: {one_line(exc)}") from None
        qb = pin.SE3ToXYZQUAT(M1)
        qb[3:7] /= np.linalg.norm(qb[3:7])
        q = np.concatenate([qb, J1[0]])
        v = np.concatenate([nu1, J1[1]])
        if not math.isfinite(float(q @ q + v @ v)):
            raise EngineError(f"pinocchio: non-finite state after the step to t = {t1:.6g} s")
        self._q, self._v, self._t = q, v, t1

    def accelerations(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        """Pinocchio acceleration [a_base (local); q''] at the current state and time ``t``."""
        self._require()
        qdd = motion.evaluate(t, piece_time=piece_time)[2]
        a_b = self._base_acceleration(self._q, self._v, qdd)
        return np.concatenate([a_b, qdd])

    def joint_torques(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        try:
            a = self.accelerations(t, motion, piece_time)
            tau = pin.rnea(self.model, self.data, self._q, self._v, a)
        except EngineError:
            raise
        except Exception as exc:
            raise EngineError(f"pinocchio: inverse dynamics at t = {t:.6g} s failed: {one_line(exc)}") from None
        return np.array(tau[6:], dtype=float)

    def _require(self):
        if self.model is None:
            raise EngineError("pinocchio: no model loaded (call load first)")

    @classmethod
    def versions(cls) -> dict:
        return {"pinocchio": pin.__version__}


