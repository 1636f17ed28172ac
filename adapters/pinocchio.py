"""Pinocchio adapter: the reference-grade engine and the cost yardstick.

The model is built in code from the canonical tree (:func:`build_model`): a free-flyer root whose joint
frame is the base frame (origin at the base CoM), one ``JointModelRevoluteUnaligned`` per revolute
joint and one ``JointModelPrismaticUnaligned`` per prismatic joint (the child frame slides to
``origin + axis q``), with placement ``SE3(I, joint.origin)``, the body inertias appended to their
joints, and a body frame ``B<i>`` per body (the base's carries the base inertia).  Because every joint
placement has the identity rotation, Pinocchio's joint frames *are* the canonical body frames.  A
joint kind without a Pinocchio model is an :class:`EngineError`.

Mixed dynamics (joints prescribed, base free): the six unactuated rows of ``M v' + h = [0; tau]`` give

    M_bb a_base = -RNEA(q, v, [0; q''])[:6]

with ``M_bb`` the composite inertia of the whole tree in the base frame
(``computeSupportedInertiaByFrame`` of the base frame with its subtree, O(n); the CRBA would be O(n^2)
on a chain).  Joint torques are RNEA on the full acceleration ``[a_base; q'']``.

Integration: classical RK4 written as a Runge-Kutta-Munthe-Kaas method on SE(3) for the base
(``q_k = q_0 exp(Theta_k)``, stage slopes ``K = dexp^-1_Theta(nu)`` via ``Jlog6``), with the base
twist (Pinocchio's local-frame free-flyer velocity) a plain vector.  Dropping the ``dexp^-1``
correction (adding local twists of different stages directly, the naive "RK4 with pin.integrate")
makes the scheme only second order on a rotating base: halving the step divides the attitude error by
4.0 instead of 16.0 (tests/test_pinocchio.py measures both).
The joints are not integrated: every stage takes q, q', q'' from the prescribed motion at the stage
time, using the piece selected by ``motion.piece_time(t0, t1)``.

Cost.  ``advance`` evaluates the joint values of all stages of its steps in one compiled call
(:mod:`adapters.compiled_motion`), keeps q, v, a in place, and does the few 6-vector operations
between Pinocchio's calls in one compiled call per stage, so a step costs little more than
Pinocchio's own calls (:meth:`PinocchioEngine.native_step` makes exactly those, for the bench).

Pitfalls handled here (each one tested):

* ``Model.gravity`` defaults to (0, 0, -9.81): it is set from ``tree.gravity``;
* the free-flyer ``q`` stores the quaternion as (x, y, z, w), while ``pin.Quaternion(w, x, y, z)``
  takes w first and the harness uses (w, x, y, z): conversions go through
  :func:`harness.model.conventions.quat_xyzw` / ``quat_wxyz`` only;
* the free-flyer velocity is the base twist in the *base's local frame*, the harness's is world;
* the ``Unaligned`` joint models keep a non-unit axis as given (silently scaling the joint): the
  axis is normalised and checked on the built model;
* ``computeSupportedInertiaByFrame`` reads the placements of ``forwardKinematics``, not those RNEA
  computes: each stage calls both;
* the model is never modified after it is built (``load`` rebuilds it).
"""
from __future__ import annotations

import math
from typing import ClassVar

import numpy as np

from adapters.base import Engine, EngineError, one_line
from adapters.compiled_motion import motion_arrays
from adapters.jit import njit
from harness.model.conventions import quat_to_matrix, quat_wxyz, quat_xyzw, skew
from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState

try:
    import pinocchio as pin
except ImportError as exc:  # pragma: no cover - reported through the registry
    raise ImportError(f"pinocchio is not installed ({exc})") from None

BASE_JOINT = "root"

#: Pinocchio joint model of each tree joint kind (an axis unit vector in the parent frame)
JOINT_MODELS = {
    "revolute": pin.JointModelRevoluteUnaligned,
    "prismatic": pin.JointModelPrismaticUnaligned,
}


def build_model(tree: MultibodyTree) -> "pin.Model":
    """Pinocchio model of a canonical tree (joint ids: base 1, joint j -> j + 2; configuration and
    velocity index of joint j: 7 + j and 6 + j)."""
    model = pin.Model()
    model.name = tree.label or "tree"
    base = tree.bodies[0]
    jid = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), BASE_JOINT)
    # the base body's inertia sits on its frame (and, appended, on the free-flyer joint), so that
    # computeSupportedInertiaByFrame(base frame, with_subtree) is the whole tree's locked inertia
    base_frame = pin.Frame(base.name, jid, 0, pin.SE3.Identity(), pin.FrameType.BODY, _inertia(base))
    frame_of_joint = {jid: model.addFrame(base_frame, True)}
    for j, joint in enumerate(tree.joints):
        kind = JOINT_MODELS.get(joint.kind)
        if kind is None:
            raise EngineError(f"joint {joint.name}: pinocchio adapter has no joint model for kind {joint.kind!r}")
        axis = np.asarray(joint.axis, dtype=float)
        norm = float(np.linalg.norm(axis))
        if not abs(norm - 1.0) < 1e-9:
            raise EngineError(f"joint {joint.name}: axis {axis} is not a unit vector")
        axis = axis / norm
        parent = joint.parent + 1
        jid = model.addJoint(parent, kind(axis), pin.SE3(np.eye(3), np.asarray(joint.origin, float)), joint.name)
        if jid != j + 2 or model.joints[jid].idx_q != 7 + j or model.joints[jid].idx_v != 6 + j:
            raise EngineError(f"joint {joint.name}: unexpected Pinocchio joint id {jid} or indices")
        # the Unaligned joints keep whatever vector they are given: a scaled axis scales the joint.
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


# -- the vector arithmetic between Pinocchio's calls in one RK4 step (compiled) ----------------------


@njit(error_model="numpy")
def _set_joints(stages, s, k, q, v, a):
    """Joint parts of q, v, a from stage k (0: start, 1: midpoint, 2: end) of step s."""
    n = stages.shape[3]
    for j in range(n):
        q[7 + j] = stages[s, k, 0, j]
        v[6 + j] = stages[s, k, 1, j]
        a[6 + j] = stages[s, k, 2, j]


@njit(error_model="numpy")
def _start(stages, s, q, v, a, half, nu0, K, twist):
    """Stage 1 of step s: the joints at the step start, nu0 = the base twist, K_1 = nu0 and the next
    stage's Theta_2 = (h / 2) K_1 (into ``twist``); the base rows of a zero."""
    _set_joints(stages, s, 0, q, v, a)
    for i in range(6):
        nu0[i] = v[i]
        K[0, i] = v[i]
        twist[i] = half * v[i]
        a[i] = 0.0


@njit(error_model="numpy")
def _stage(Yi, f, nu0, c, Jl, c_next, pose, stages, s, k, q, v, a, B, K, twist):
    """After a stage's RNEA (``f``) and locked inertia inverse (``Yi``): B = Yi f[:6] (minus the base
    acceleration), the next stage's twist nu = nu0 - c B and slope K = Jl nu (Jl = Jlog6(exp Theta)),
    ``twist`` = c_next K (the Theta after it), and the next stage's q, v (pose, nu, joints of stage k)."""
    for i in range(6):
        x = 0.0
        for j in range(6):
            x += Yi[i, j] * f[j]
        B[i] = x
    for i in range(6):
        v[i] = nu0[i] - c * B[i]
    for i in range(6):
        x = 0.0
        for j in range(6):
            x += Jl[i, j] * v[j]
        K[i] = x
        twist[i] = c_next * x
    for i in range(7):
        q[i] = pose[i]
    _set_joints(stages, s, k, q, v, a)


@njit(error_model="numpy")
def _final_slopes(Yi, f, nu0, h, K, B, twist):
    """B_4, then the step's increments: ``twist`` = (h / 6)(K1 + 2 K2 + 2 K3 + K4) and ``nu0`` becomes
    nu0 - (h / 6)(B1 + 2 B2 + 2 B3 + B4), the base twist at the step end."""
    for i in range(6):
        x = 0.0
        for j in range(6):
            x += Yi[i, j] * f[j]
        B[3, i] = x
    c = h / 6.0
    for i in range(6):
        twist[i] = c * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
        nu0[i] = nu0[i] - c * (B[0, i] + 2.0 * B[1, i] + 2.0 * B[2, i] + B[3, i])


@njit(error_model="numpy")
def _finish(qb, nu, q, v):
    """The step-end state: base pose ``qb`` (quaternion renormalised) and twist ``nu`` into q, v (the
    joint parts are the last stage's); False when it is not finite."""
    norm = math.sqrt(qb[3] * qb[3] + qb[4] * qb[4] + qb[5] * qb[5] + qb[6] * qb[6])
    total = 0.0
    for i in range(7):
        q[i] = qb[i] / norm if i >= 3 else qb[i]
        total += q[i] * q[i]
    for i in range(6):
        v[i] = nu[i]
        total += nu[i] * nu[i]
    return math.isfinite(total)


class PinocchioEngine(Engine):
    name: ClassVar[str] = "pinocchio"
    nominal_order: ClassVar[int] = 4

    def __init__(self, dt: float = 1e-3, **options):
        super().__init__(dt, **options)
        self.model = None
        self.data = None
        self._motion = None  # the motion whose array form is in _arrays
        self._arrays = None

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
        self._q = q
        self._v = v
        self._a = np.zeros(model.nv)
        self._stages = np.zeros((0, 3, 3, tree.n_joints))  # joint values of the RK4 stages of an advance
        coms = np.array([b.com for b in tree.bodies], dtype=float)
        self._com_map = np.concatenate([np.broadcast_to(np.eye(3), (tree.n_bodies, 3, 3)), -skew(coms)], axis=2)
        self._body_columns = np.empty((tree.n_bodies, 3, 3))  # [CoM velocity, angular velocity, CoM] per body
        self._body_columns[:, :, 2] = coms
        self._t = float(t)

    def state(self) -> TreeState:
        self._require()
        return from_pinocchio(self._q, self._v)

    def pinocchio_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of Pinocchio's (q, v)."""
        self._require()
        return self._q.copy(), self._v.copy()

    def body_states(self) -> BodyStates:
        """Body states from Pinocchio's own forward kinematics (joint frames = canonical body frames):
        placements ``oMi`` and the joint frames' local twists ``v``, moved to the CoMs
        (``v_c = v + w x c`` in the body frame) and turned to world axes in one batched product."""
        self._require()
        model, data = self.model, self.data
        try:
            pin.forwardKinematics(model, data, self._q, self._v)
            N = self.tree.n_bodies
            H = np.array([data.oMi[i].homogeneous for i in range(1, N + 1)])
            local = np.array([data.v[i].vector for i in range(1, N + 1)])
        except Exception as exc:
            raise EngineError(f"pinocchio: forward kinematics failed: {one_line(exc)}") from None
        R = np.ascontiguousarray(H[:, :3, :3])
        X = self._body_columns
        X[:, :, 0] = (self._com_map @ local[:, :, None])[:, :, 0]  # CoM velocity, body frame
        X[:, :, 1] = local[:, 3:]
        Y = R @ X
        return BodyStates(R=R, origin=H[:, :3, 3].copy(), com=H[:, :3, 3] + Y[:, :, 2], v=Y[:, :, 0].copy(),
                          w=Y[:, :, 1].copy())

    # -- dynamics -------------------------------------------------------------------------------
    def _base_acceleration(self, q: np.ndarray, v: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Base acceleration (Pinocchio local coordinates) for prescribed joint accelerations."""
        a = self._a
        a[0:6] = 0.0
        a[6:] = qdd
        return -self._locked_solve(q, v, a)

    def _locked_solve(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """M_bb^-1 f with f the base rows of RNEA(q, v, a) (a's base part zero) and M_bb the whole
        tree's inertia in the base frame: minus the base acceleration."""
        model, data = self.model, self.data
        f = pin.rnea(model, data, q, v, a)[0:6]
        pin.forwardKinematics(model, data, q)
        return pin.computeSupportedInertiaByFrame(model, data, self._base_frame, True).inverse() @ f

    def _motion_arrays(self, motion: JointMotion):
        if motion is not self._motion:
            self._motion = motion
            self._arrays = motion_arrays(motion)
        return self._arrays

    def _stage_joints(self, t0: float, ends: np.ndarray, motion: JointMotion) -> np.ndarray:
        """(S, 3, 3, n): q, q', q'' at every step's start, midpoint and end, on the step's piece."""
        arrays = self._motion_arrays(motion)
        S = ends.size
        if self._stages.shape[0] < S:
            self._stages = np.empty((S, 3, 3, self.tree.n_joints))
        out = self._stages[:S]
        if arrays is not None:
            return arrays.evaluate_steps(t0, ends, out)
        for s, t1 in enumerate(ends):
            t1 = float(t1)
            pt = motion.piece_time(t0, t1)
            for k, t in enumerate((t0, t0 + 0.5 * (t1 - t0), t1)):
                out[s, k] = motion.evaluate(t, piece_time=pt)
            t0 = t1
        return out

    def step(self, t0: float, t1: float, motion: JointMotion) -> None:
        self._advance(t0, (t1,), motion)

    def advance(self, t0: float, ends, motion: JointMotion) -> None:
        """RK4 steps from ``t0`` through ``ends`` in one call (:meth:`_advance`); one ``step`` call per
        step for a subclass that has its own ``step``."""
        if type(self).step is not PinocchioEngine.step:
            return super().advance(t0, ends, motion)
        self._advance(t0, ends, motion)

    def _advance(self, t0: float, ends, motion: JointMotion) -> None:
        """RK4 steps (RKMK on SE(3), module docstring) from ``t0`` through ``ends``: the joint values of
        all their stages evaluated in one call, Pinocchio's calls in sequence, and the vector
        arithmetic between them in one compiled call per stage (:func:`_stage`)."""
        self._require()
        t0 = float(t0)
        ends = np.ascontiguousarray(ends, dtype=float).reshape(-1)
        if ends.size == 0:
            return
        if not (ends[0] > t0 and (ends.size == 1 or np.all(ends[1:] > ends[:-1]))):
            raise EngineError(f"pinocchio: step [{t0}, {ends[0]}] is empty or the step ends are not increasing")
        stages = self._stage_joints(t0, ends, motion)
        model, data, frame = self.model, self.data, self._base_frame
        rnea, kinematics, supported = pin.rnea, pin.forwardKinematics, pin.computeSupportedInertiaByFrame
        exp6, Jlog6, to_xyzquat, to_se3 = pin.exp6, pin.Jlog6, pin.SE3ToXYZQUAT, pin.XYZQUATToSE3
        q, v, a = self._q, self._v, self._a
        nu0, twist, K, B = np.empty(6), np.empty(6), np.empty((4, 6)), np.empty((4, 6))
        for s in range(ends.size):
            t1 = float(ends[s])
            h = t1 - t0
            half = 0.5 * h
            try:
                # RKMK4 on SE(3): stage poses M0 exp(Theta_k), slopes K_k = dexp^-1_{Theta_k}(nu_k) =
                # Jlog6(exp Theta_k) nu_k; B_k = M_bb^-1 f_k = -(base acceleration of stage k)
                M0 = to_se3(q[0:7])
                _start(stages, s, q, v, a, half, nu0, K, twist)
                f = rnea(model, data, q, v, a)
                kinematics(model, data, q)
                Yi = supported(model, data, frame, True).inverse()
                E = exp6(twist)
                _stage(Yi, f, nu0, half, Jlog6(E), half, to_xyzquat(M0 * E), stages, s, 1, q, v, a, B[0], K[1], twist)
                f = rnea(model, data, q, v, a)
                kinematics(model, data, q)
                Yi = supported(model, data, frame, True).inverse()
                E = exp6(twist)
                _stage(Yi, f, nu0, half, Jlog6(E), h, to_xyzquat(M0 * E), stages, s, 1, q, v, a, B[1], K[2], twist)
                f = rnea(model, data, q, v, a)
                kinematics(model, data, q)
                Yi = supported(model, data, frame, True).inverse()
                E = exp6(twist)
                _stage(Yi, f, nu0, h, Jlog6(E), 0.0, to_xyzquat(M0 * E), stages, s, 2, q, v, a, B[2], K[3], twist)
                f = rnea(model, data, q, v, a)
                kinematics(model, data, q)
                Yi = supported(model, data, frame, True).inverse()
                _final_slopes(Yi, f, nu0, h, K, B, twist)
                finite = _finish(to_xyzquat(M0 * exp6(twist)), nu0, q, v)
            except Exception as exc:
                raise EngineError(f"pinocchio: step at t = {t0:.6g} s failed: {one_line(exc)}") from None
            if not finite:
                raise EngineError(f"pinocchio: non-finite state after the step to t = {t1:.6g} s")
            self._t = t0 = t1

    def native_step(self, t0: float, t1: float, motion: JointMotion):
        """A callable that makes Pinocchio's own calls of one RK4 step [t0, t1] from the loaded state
        (four RNEA + forward kinematics + supported inertia + its inverse, the exp6 / Jlog6 / SE(3)
        products and conversions of the RKMK stages) on inputs prepared here, with no other work;
        repeatable (it does not advance the engine)."""
        self._require()
        model, data, frame = self.model, self.data, self._base_frame
        stages = self._stage_joints(float(t0), np.array([float(t1)]), motion)[0].copy()
        h = float(t1) - float(t0)
        qs, vs, as_ = (np.empty((4, n)) for n in (model.nq, model.nv, model.nv))
        for k, (q, qd, qdd) in enumerate((stages[0], stages[1], stages[1], stages[2])):
            qs[k, :7], qs[k, 7:] = self._q[:7], q
            vs[k, :6], vs[k, 6:] = self._v[:6], qd
            as_[k, :6], as_[k, 6:] = 0.0, qdd
        qb = self._q[0:7].copy()
        twists = [(c * h) * self._v[0:6] for c in (0.5, 0.5, 1.0, 1.0 / 6.0)]
        rnea, kinematics, supported = pin.rnea, pin.forwardKinematics, pin.computeSupportedInertiaByFrame
        exp6, Jlog6, to_xyzquat, to_se3 = pin.exp6, pin.Jlog6, pin.SE3ToXYZQUAT, pin.XYZQUATToSE3

        def run():
            M0 = to_se3(qb)
            for k in range(4):
                rnea(model, data, qs[k], vs[k], as_[k])
                kinematics(model, data, qs[k])
                supported(model, data, frame, True).inverse()
            for k in range(3):
                E = exp6(twists[k])
                Jlog6(E)
                to_xyzquat(M0 * E)
            to_xyzquat(M0 * exp6(twists[3]))

        return run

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
