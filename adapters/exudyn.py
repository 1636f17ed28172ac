"""Exudyn adapter: the tree as one minimal-coordinate ``ObjectKinematicTree``, explicit RK4 stepping.

Model (chosen after probes; their numbers are in "Probes" at the end of this docstring):

* One ``ObjectKinematicTree`` holds the whole system in minimal coordinates
  ``u = [x, y, z, a, b, c, q_1 .. q_n]``.  The free base is a chain of six virtual joints
  (prismatic X, Y, Z along the world axes from ``baseOffset`` = base position at load time, then
  revolute X, Y, Z; five massless virtual links) whose last link is the base body.  The first virtual
  revolute joint is pre-rotated by the base orientation ``R0`` at load time, so the base orientation is
  ``R0 Rx(a) Ry(b) Rz(c)`` and starts at a = b = c = 0, far from the Cardan singularity
  (b = +-90 deg).  If |b| grows past ``reanchor_angle`` (default 1 rad) the model is rebuilt from the
  current state (``R0`` <- current orientation), so any base attitude can be reached.
* Each tree joint is a ``RevoluteZ`` link (a revolute joint) or a ``PrismaticZ`` link (a prismatic
  one: the link frame slides along its z axis by q).  Exudyn's link frame is the joint frame, whose z
  axis is the canonical joint axis (rotation axis or translation direction): link frame = canonical body frame @ ``A_j`` with ``A_j[:, 2] = axis``; the
  joint transformation from the parent link is ``A_P^T A_j``, the offset ``A_P^T origin``, the CoM and
  inertia are rotated into the link frame.  At u = 0 (joint part) the tree is in its canonical zero.
* Prescribed motion: explicit integrators ignore the offsets of constraints (an ``ObjectConnectorCoordinate``
  with ``offsetUserFunction`` is simply eliminated as "coordinate fixed at 0" by RK44; probe: the joints
  stayed at 0 while the prescribed stage-1 motion moved them by 240 deg, no warning), so the joints are
  driven by inverse-dynamics torques computed at every Runge-Kutta stage inside the kinematic tree's
  ``forceUserFunction`` from Exudyn's *own* mass matrix and force vector at the stage state (the
  solver's mass matrix, which its stage computes before the right-hand side that calls the user
  function, read by ``solver.GetSystemMassMatrix()`` and checked once per load against
  ``mbs.ComputeItem(tree, MassMatrix)``; ``ComputeItem(tree, ODE2LHS)``; with ``M u'' + LHS = f_user``):

      a_base = M_bb^-1 (F_b - M_bj q''(t)),   tau = M_jb a_base + M_jj q''(t) - F_j,   F = -LHS

  (:func:`adapters.mixed_dynamics.mixed_torques`, compiled, with the bias ``LHS``).  The torques are
  the force user function of an ``ObjectGenericODE2`` on the tree's node (no mass, no stiffness: it
  only adds ``f_user`` to the node's equations), not the tree's own ``forceUserFunction``: so
  ``ComputeItem(tree, ODE2LHS)`` is the tree's bias alone and does not call back into Python (with
  the tree's own user function it did, and a guard had to make it return zero there; the numbers are
  the same bit for bit, measured on the UR5 case).

  So at every stage Exudyn's forward dynamics returns exactly q''(t) for the joints (RK4 then integrates
  the piecewise-quadratic q(t) exactly; the tracking error is round-off, ~1e-13 rad) and the base
  acceleration of the free-floating system.
* ``joint_torques`` evaluates the same inverse dynamics at the current state, with q'' of the requested
  side of a breakpoint: no constraint multipliers, hence no integrator-induced oscillation.
* Stepping: one ``exu.MainSolverExplicit`` initialised at ``load``; ``advance`` sets the solver's
  current time, end time and step size from the arguments and calls ``SolveSteps`` once for every run
  of equal steps on one profile piece (Exudyn's own RK44 loop over a sample interval: the same stage
  times, and the same numbers to 1e-22, as one call per step; measured), ``step`` once per step.
  UR5 on its platform at dt = 1 ms: about 96 us per step in ``advance`` against 53 us for one
  ``SolveSteps`` step with the user function returning fixed torques (:meth:`ExudynEngine.native_step`);
  with ``ComputeItem(MassMatrix)`` at every stage instead of the solver's matrix it was 130 us, and
  with the tree's own force user function (called again inside ``ComputeItem(ODE2LHS)``) 100 us.
  Most of the rest is ``ComputeItem(ODE2LHS)`` (about 5 us a stage), which repeats the bias forces
  Exudyn's own stage computes but does not expose.
* Linear solver (``linear_solver``): Exudyn's default dense solver (``EXUdense``) is the faster one for
  small trees, its sparse solver (``EigenSparse``) for large ones, although the kinematic tree's mass
  matrix is one dense block (measured, RK44 on generated chains, us per step dense / sparse:
  10 joints 167 / 217, 35: 628 / 666, 50: 1166 / 1073, 100: 5206 / 3253, 200: 32354 / 11859).
  ``"auto"`` (default) takes the sparse solver from :data:`SPARSE_FROM_JOINTS` joints up; ``"dense"``
  and ``"sparse"`` force one.

Output: no solution file, no sensors, no rendering; nothing is written to the working directory.

Pitfalls found in exudyn 1.13.6:

* RK44 (any explicit solver) silently ignores ``offsetUserFunction`` of ``ObjectConnectorCoordinate``
  (see above); only the implicit solvers honour it.
* ``timeIntegration.adaptiveStep = False`` breaks repeated ``MainSolverExplicit.SolveSteps`` calls: later
  calls re-integrate earlier intervals (stage times went 0.002, 0.0025, 0.003, 0.001, 0.0015 in the third
  step) and the joints drifted by 0.066 rad within 12 steps.  The default (True) is kept; a test checks
  that every step evaluates the motion at t0, t0 + h/2 and t1 only.
* Many settings were renamed; the old names emit ``DeprecationWarning`` (``solutionSettings.*`` ->
  ``solution.file.*``/``solution.sensors.*``, ``displayStatistics``/``displayComputationTime`` ->
  ``show.*``, ``linearSolverType`` -> ``linearSolver.solverType``, ``explicitIntegration`` ->
  ``timeIntegration.explicit``; ``ObjectRigidBody(physicsMass, physicsInertia)`` -> ``mass, inertia``;
  ``ObjectJointGeneric(rotationMarker0/1)`` -> marker ``localHT``; ``factorValue1`` -> ``factor1``).
  Only the new names are used here.  Under ``-W error`` a deprecation inside ``AddObject`` surfaces as
  ``RuntimeError: Error in AddObject(...)``.  The version is read with ``exu.config.Version()``.
* The default ``solution.file.write = True`` would create ``solution/coordinatesSolution.txt`` in the
  working directory.

Probes (stage-1 tree, 1 s stage-1 motion with 0.25 s ramps from rest, dt = 1 ms, against a DOP853
momentum-map solution at rtol 1e-12; CPU time per step on the shared 2-core machine):

* this adapter (kinematic tree, RK44, per-stage inverse dynamics): base attitude error 3.3e-13 rad,
  joints 7e-14 rad, 0.57-0.60 ms/step; errors 3.26e-9, 2.04e-10, 1.27e-11 rad at 10, 5, 2.5 ms (order 4.0);
* kinematic tree + coordinate constraints with offset user functions, generalized-alpha (index 3):
  attitude error 6.1e-8 (rho_inf 0.9), 8.3e-8 (0.5), 2.65e-7 (0.0) rad, 0.42 ms/step; the joint-torque
  multipliers ring after each acceleration jump: raw peak 88.1 / 75.6 / 67.8 N m for an exact peak of
  46.9 N m (11 ms moving average: 49.2 / 48.7 / 48.8 N m); 20 ms after a jump the raw error is still
  10 N m at rho_inf 0.9 (8e-3 at 0.5, 3e-5 at 0.0);
* redundant rigid bodies (NodeRigidBodyRotVecLG) + ObjectJointGeneric with rotation offsets,
  generalized-alpha: 60 ODE2 + 54 algebraic coordinates, attitude error 2.3e-7 rad, 0.85 ms/step dense,
  0.75 ms/step EigenSparse; Newton failed to converge at dt = 0.5 ms and on a 10-module chain at 1 ms;
  a 50-module chain took 18 ms/step dense vs 4.2 ms/step EigenSparse.
* Stepping by ``SolveSteps``: 0.57 ms/step vs 0.67 with ``exu.SolveDynamic`` per step and 0.51 for one
  ``SolveDynamic`` call over the whole motion (same result to 2e-16 rad), before the compiled mixed
  dynamics kernel and the multi-step ``SolveSteps`` calls.
"""
from __future__ import annotations

import numpy as np

import exudyn as exu
import exudyn.itemInterface as eii

from adapters.base import Engine, EngineError, one_line
from adapters.stepping import piecewise_constant, step_runs
from adapters.mixed_dynamics import mixed_torques
from harness.model.conventions import axis_angle_matrix, matrix_to_quat
from harness.model.motion import JointMotion
from harness.model.tree import BodyStates, MultibodyTree, TreeState

_NB = 6  # base coordinates: 3 translations + 3 Cardan angles
LINEAR_SOLVERS = ("auto", "dense", "sparse")
#: joints from which ``linear_solver="auto"`` takes Exudyn's sparse solver (measured crossover between
#: 35 and 50 joints, see the module docstring)
SPARSE_FROM_JOINTS = 40
_EX, _EY, _EZ = np.eye(3)
#: tree joint kind -> the kinematic tree's joint type (about / along the link frame's z = the joint axis)
_TREE_JOINT_TYPES = {"revolute": "RevoluteZ", "prismatic": "PrismaticZ"}


def _joint_frame(axis: np.ndarray) -> np.ndarray:
    """A rotation whose z column is ``axis`` (the Exudyn joint frame in the canonical body frame)."""
    a = np.asarray(axis, dtype=float)
    t = _EX if abs(a[0]) < 0.9 else _EY
    x = t - a * np.dot(t, a)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(a, x), a])


class ExudynEngine(Engine):
    name = "exudyn"
    nominal_order = 4  # exu.DynamicSolverType.RK44
    stepping = "step"

    def __init__(self, dt: float = 1e-3, reanchor_angle: float = 1.0, linear_solver: str = "auto", **options):
        super().__init__(dt, **options)
        if options:
            raise EngineError(f"exudyn: unknown option(s) {', '.join(sorted(options))} (known: reanchor_angle, linear_solver)")
        self.reanchor_angle = float(reanchor_angle)
        solver = linear_solver
        if solver not in LINEAR_SOLVERS:
            raise EngineError(f"exudyn: linear_solver must be one of {', '.join(LINEAR_SOLVERS)}, not {solver!r}")
        #: the option as given; :meth:`solver_type` is what a loaded tree uses
        self.linear_solver = solver
        self._SC = None
        self._mbs = None
        self._solver = None

    def solver_type(self, tree: MultibodyTree) -> str:
        """Exudyn's linear solver for ``tree`` under the ``linear_solver`` option: ``EXUdense`` or
        ``EigenSparse``."""
        sparse = self.linear_solver == "sparse" or (self.linear_solver == "auto" and tree.n_joints >= SPARSE_FROM_JOINTS)
        return "EigenSparse" if sparse else "EXUdense"

    # ------------------------------------------------------------------------------------------ build
    def load(self, tree: MultibodyTree, state: TreeState, t: float = 0.0) -> None:
        self.close()
        self.tree = tree
        n = tree.n_joints
        if len(state.q) != n or len(state.qd) != n:
            raise EngineError(f"exudyn: state has {len(state.q)} joint values, the tree {n} joints")
        if not all(np.all(np.isfinite(a)) for a in (state.base_position, state.base_quat, state.base_linear_velocity,
                                                     state.base_angular_velocity, state.q, state.qd)):
            raise EngineError("exudyn: non-finite state given to load")
        self._R0 = np.array(state.base_rotation, dtype=float)
        self._p0 = np.array(state.base_position, dtype=float)
        self._motion = None
        self._piece_time = None
        self._qdd = None
        self._calls = 0
        self._held = None
        self._uf_error = None
        self._stage_mass, self._stage_mass_checked = True, False
        try:
            self._build(tree, state, t)
        except EngineError:
            raise
        except Exception as exc:  # noqa: BLE001 - every engine failure becomes one EngineError line
            raise EngineError(f"exudyn: building the model failed: {one_line(exc, 300)}") from None

    def _build(self, tree: MultibodyTree, state: TreeState, t: float) -> None:
        JT = exu.JointType
        types = [JT.PrismaticX, JT.PrismaticY, JT.PrismaticZ, JT.RevoluteX, JT.RevoluteY, JT.RevoluteZ]
        parents = [-1, 0, 1, 2, 3, 4]
        transforms = [np.eye(3)] * 3 + [self._R0, np.eye(3), np.eye(3)]
        offsets = [np.zeros(3)] * 6
        b0 = tree.bodies[0]
        masses = [0.0] * 5 + [float(b0.mass)]
        coms = [np.zeros(3)] * 5 + [np.asarray(b0.com, dtype=float)]
        inertias = [np.zeros((3, 3))] * 5 + [np.asarray(b0.inertia, dtype=float)]
        A = [np.eye(3)]  # Exudyn link frame in the canonical body frame, per body
        for joint in tree.joints:
            if joint.kind not in _TREE_JOINT_TYPES:
                raise EngineError(f"exudyn: joint {joint.name}: kind {joint.kind!r} is not supported "
                                  f"({', '.join(_TREE_JOINT_TYPES)})")
            Aj = _joint_frame(joint.axis)
            Ap = A[joint.parent]
            body = tree.bodies[joint.child]
            A.append(Aj)
            types.append(getattr(JT, _TREE_JOINT_TYPES[joint.kind]))
            parents.append(_NB - 1 + joint.parent)
            transforms.append(Ap.T @ Aj)
            offsets.append(Ap.T @ np.asarray(joint.origin, dtype=float))
            masses.append(float(body.mass))
            coms.append(Aj.T @ np.asarray(body.com, dtype=float))
            inertias.append(Aj.T @ np.asarray(body.inertia, dtype=float) @ Aj)
        self._A = A
        nu = len(types)
        self._nu = nu
        self._zeros = np.zeros(nu)
        self._last = self._zeros
        self._order = np.arange(nu, dtype=np.int64)  # Exudyn's coordinates are [base (6), tree joints]
        self._joint_rows = np.arange(_NB, nu, dtype=np.int64)
        self._tree_index = np.arange(nu - _NB, dtype=np.int64)
        u0 = np.zeros(nu)
        u0[_NB:] = state.q
        ud0 = np.zeros(nu)
        ud0[0:3] = state.base_linear_velocity
        ud0[3:6] = self._R0.T @ np.asarray(state.base_angular_velocity, dtype=float)  # E = R0 at a=b=c=0
        ud0[_NB:] = state.qd

        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        node = mbs.AddNode(eii.NodeGenericODE2(referenceCoordinates=[0.0] * nu, initialCoordinates=u0.tolist(),
                                               initialCoordinates_t=ud0.tolist(), numberOfODE2Coordinates=nu))
        self._oKT = mbs.AddObject(eii.ObjectKinematicTree(
            nodeNumber=node, jointTypes=types, linkParents=parents,
            jointTransformations=exu.Matrix3DList(transforms), jointOffsets=exu.Vector3DList(offsets),
            linkInertiasCOM=exu.Matrix3DList(inertias), linkCOMs=exu.Vector3DList(coms), linkMasses=masses,
            baseOffset=self._p0.tolist(), gravity=np.asarray(tree.gravity, dtype=float).tolist(),
            visualization=eii.VObjectKinematicTree(show=False)))
        mbs.AddObject(eii.ObjectGenericODE2(
            nodeNumbers=[node], forceUserFunction=self._force_user_function,
            visualization=eii.VObjectGenericODE2(show=False)))
        # one rigid marker per body at its canonical frame (rotation A^T turns the link frame back)
        self._markers = []
        for i, Ai in enumerate(A):
            H = np.eye(4)
            H[:3, :3] = Ai.T
            self._markers.append(mbs.AddMarker(eii.MarkerKinematicTreeRigid(
                objectNumber=self._oKT, linkNumber=_NB - 1 + i, localHT=H,
                visualization=eii.VMarkerKinematicTreeRigid(show=False))))
        mbs.Assemble()

        ss = exu.SimulationSettings()
        ss.solution.file.write = False
        ss.solution.sensors.active = False
        ss.solution.restart.write = False
        ss.solution.recordImagesInterval = -1
        ss.timeIntegration.verboseMode = 0
        ss.timeIntegration.verboseModeFile = 0
        ss.show.computationTime = False
        ss.show.statistics = False
        ss.timeIntegration.solverType = exu.DynamicSolverType.RK44
        ss.timeIntegration.automaticStepSize = False
        ss.timeIntegration.reuseConstantMassMatrix = False  # the tree's mass matrix depends on q
        ss.timeIntegration.explicit.computeEndOfStepAccelerations = False  # one RHS evaluation less per step
        ss.timeIntegration.explicit.eliminateConstraints = False  # there are none
        ss.linearSolver.solverType = getattr(exu.LinearSolverType, self.solver_type(tree))
        ss.timeIntegration.startTime = float(t)
        ss.timeIntegration.endTime = float(t) + self.dt
        ss.timeIntegration.numberOfSteps = 1
        solver = exu.MainSolverExplicit()
        if not solver.InitializeSolver(mbs, ss):
            raise EngineError(f"exudyn: InitializeSolver failed: {one_line(solver.GetErrorString(), 300)}")
        self._SC, self._mbs, self._ss, self._solver = SC, mbs, ss, solver
        self._raise_user_function_error()

    # ------------------------------------------------------------------------------- inverse dynamics
    def _inverse_dynamics(self, qdd: np.ndarray, out: np.ndarray | None = None, stage: bool = False) -> np.ndarray:
        """Joint torques giving joint accelerations ``qdd`` with a free base, at Exudyn's current state
        (``M u'' + LHS = f``, so the bias of the mixed dynamics is LHS); written into ``out[6:]`` when
        given (the force user function's output), else returned.  Inside a Runge-Kutta stage
        (``stage``) the mass matrix is the solver's own, which Exudyn computes at the stage state
        before the right-hand side that calls the force user function (``GetSystemMassMatrix``, a
        copy); the first stage after ``load`` checks that it equals ``ComputeItem(MassMatrix)`` bit
        for bit, and a mismatch makes every stage compute it again."""
        mbs = self._mbs
        CI = exu.ComputeItemType
        if stage and self._stage_mass:
            M = self._solver.GetSystemMassMatrix()
            if self._stage_mass_checked is False:
                self._stage_mass = bool(np.array_equal(M, mbs.ComputeItem(self._oKT, CI.MassMatrix)))
                self._stage_mass_checked = True
                if not self._stage_mass:
                    M = mbs.ComputeItem(self._oKT, CI.MassMatrix)
        else:
            M = mbs.ComputeItem(self._oKT, CI.MassMatrix)
        lhs = mbs.ComputeItem(self._oKT, CI.ODE2LHS)  # the tree's own: the torques are another object's
        target, index = (out, self._joint_rows) if out is not None else (np.empty(self.tree.n_joints), self._tree_index)
        info = mixed_torques(M, lhs, self._zeros, qdd, self._order, target, index)
        if info != 0:
            raise EngineError(f"exudyn: the base block of the mass matrix is not positive definite (leading minor {info})")
        return target

    def _force_user_function(self, mbs, t, itemNumber, q, q_t):
        if self._motion is None:
            return self._zeros
        self._calls += 1
        if self._held is not None:  # native_step: the last torques, no computation
            return self._held
        try:
            qdd = self._qdd
            if qdd is None:  # a profile whose acceleration varies on a piece: evaluate at the stage time
                qdd = self._motion.evaluate(t, self._piece_time)[2]
            out = np.zeros(self._nu)
            self._inverse_dynamics(qdd, out, stage=True)
            self._last = out
            return out
        except Exception as exc:  # noqa: BLE001 - re-raised as EngineError after the step
            self._uf_error = exc
            return self._zeros

    def _raise_user_function_error(self):
        if self._uf_error is not None:
            exc, self._uf_error = self._uf_error, None
            raise EngineError(f"exudyn: joint torque user function failed: {one_line(exc, 300)}")

    # ----------------------------------------------------------------------------------------- steps
    def step(self, t0: float, t1: float, motion: JointMotion) -> None:
        self.advance(t0, (t1,), motion)

    def advance(self, t0: float, ends, motion: JointMotion) -> None:
        """Steps through ``ends``: consecutive steps of one length (to :data:`adapters.stepping.SAME_STEP_RTOL`: the grid's
        steps differ by rounding) on one profile piece go to one ``SolveSteps`` call (Exudyn's own
        RK44 loop, current time and step size set from the arguments; 4 force user function calls
        per step, checked).  The base is re-anchored before a run whose Cardan angle b is past
        ``reanchor_angle``."""
        if self._mbs is None:
            raise EngineError("exudyn: step() before load()")
        if len(motion.joint_names) != self.tree.n_joints:
            raise EngineError(f"exudyn: motion has {len(motion.joint_names)} joints, the tree {self.tree.n_joints}")
        constant = piecewise_constant(motion)
        for a, b, h, steps, piece_time in step_runs("exudyn", t0, ends, motion):
            self._solve(a, b, h, steps, motion, piece_time, constant)

    def _solve(self, t0: float, t1: float, h: float, steps: int, motion: JointMotion, piece_time: float,
               constant: bool) -> None:
        """``steps`` RK44 steps of length h from t0 to t1 by one ``SolveSteps`` call."""
        u = self._mbs.systemData.GetODE2Coordinates()
        if abs(u[4]) > self.reanchor_angle:  # Cardan angle b approaching +-90 deg: re-anchor the base
            self.load(self.tree, self.state(), t0)
        self._motion = motion
        self._piece_time = piece_time
        self._qdd = motion.evaluate(piece_time, piece_time)[2] if constant else None
        it = self._solver.it
        it.currentTime = t0
        it.endTime = t1
        it.currentStepSize = h
        it.maxStepSize = h
        self._calls = 0
        try:
            ok = self._solver.SolveSteps(self._mbs, self._ss)
        except Exception as exc:  # noqa: BLE001
            raise EngineError(f"exudyn: RK44 steps [{t0}, {t1}] failed: {one_line(exc, 300)}") from None
        self._raise_user_function_error()
        if not ok:
            raise EngineError(f"exudyn: RK44 steps [{t0}, {t1}] failed: {one_line(self._solver.GetErrorString(), 300)}")
        if self._calls != 4 * steps:
            raise EngineError(f"exudyn: the force user function ran {self._calls} times in {steps} RK44 step(s) "
                              f"from {t0} to {t1} (expected {4 * steps})")
        if not np.all(np.isfinite(self._mbs.systemData.GetODE2Coordinates_t())):
            raise EngineError(f"exudyn: non-finite state after the step to t = {t1}")

    def native_step(self, t0: float, t1: float, motion: JointMotion):
        """The engine's own call(s) of one step [t0, t1] as a callable (see :meth:`_native_call`)."""
        return lambda: self._native_call(t0, t1, motion)

    def _native_call(self, t0: float, t1: float, motion: JointMotion) -> None:
        """One RK44 step by Exudyn's own call alone: ``SolveSteps`` for [t0, t1] with the force user
        function returning the torques of the last stage it computed (Exudyn still calls it, from
        C++ into Python, 4 times; no mass matrix, no motion evaluation, no checks).  The state then
        leaves the prescribed motion: for timing the engine's cost of one step."""
        it = self._solver.it
        it.currentTime, it.endTime = float(t0), float(t1)
        it.currentStepSize = it.maxStepSize = float(t1) - float(t0)
        self._motion = motion
        self._held = self._last
        try:
            self._solver.SolveSteps(self._mbs, self._ss)
        finally:
            self._held = None

    # ---------------------------------------------------------------------------------------- output
    def _base_kinematics(self, u, ud):
        Rx = axis_angle_matrix(_EX, u[3])
        Ry = axis_angle_matrix(_EY, u[4])
        Rz = axis_angle_matrix(_EZ, u[5])
        R = self._R0 @ Rx @ Ry @ Rz
        E = self._R0 @ np.column_stack([_EX, Rx @ _EY, Rx @ Ry @ _EZ])  # Cardan rates -> world omega
        return R, E

    def state(self) -> TreeState:
        if self._mbs is None:
            raise EngineError("exudyn: state() before load()")
        u = np.asarray(self._mbs.systemData.GetODE2Coordinates())
        ud = np.asarray(self._mbs.systemData.GetODE2Coordinates_t())
        R, E = self._base_kinematics(u, ud)
        return TreeState(self._p0 + u[0:3], matrix_to_quat(R), ud[0:3].copy(), E @ ud[3:6],
                         u[_NB:].copy(), ud[_NB:].copy())

    def body_states(self) -> BodyStates:
        """World states of every body from Exudyn's own link kinematics (rigid markers on the links)."""
        if self._mbs is None:
            raise EngineError("exudyn: body_states() before load()")
        N = self.tree.n_bodies
        R = np.empty((N, 3, 3))
        origin = np.empty((N, 3))
        v_origin = np.empty((N, 3))
        w = np.empty((N, 3))
        for i, marker in enumerate(self._markers):
            k = self._mbs.ComputeItem(marker, exu.ComputeItemType.Kinematics)
            R[i] = np.asarray(k["rotationMatrix"], dtype=float).reshape(3, 3)
            origin[i] = k["position"]
            v_origin[i] = k["velocity"]
            w[i] = R[i] @ np.asarray(k["angularVelocityLocal"], dtype=float)
        c = np.einsum("iab,ib->ia", R, np.array([b.com for b in self.tree.bodies], dtype=float))
        return BodyStates(R=R, origin=origin, com=origin + c, v=v_origin + np.cross(w, c), w=w)

    def joint_torques(self, t: float, motion: JointMotion, piece_time: float) -> np.ndarray:
        if self._mbs is None:
            raise EngineError("exudyn: joint_torques() before load()")
        qdd = motion.evaluate(t, piece_time)[2]
        try:
            return self._inverse_dynamics(qdd)
        except Exception as exc:  # noqa: BLE001
            raise EngineError(f"exudyn: inverse dynamics failed: {one_line(exc, 300)}") from None

    def mass_matrix_minimal(self) -> np.ndarray:
        """Exudyn's mass matrix in its own coordinates [x, y, z, a, b, c, q] at the current state."""
        return np.asarray(self._mbs.ComputeItem(self._oKT, exu.ComputeItemType.MassMatrix))

    def velocity_map(self) -> np.ndarray:
        """J with [v_base, w_base, qd] (harness) = J u_t (Exudyn coordinates) at the current state."""
        u = np.asarray(self._mbs.systemData.GetODE2Coordinates())
        _, E = self._base_kinematics(u, None)
        J = np.eye(self._nu)
        J[3:6, 3:6] = E
        return J

    def close(self) -> None:
        if self._SC is not None:
            self._SC.Reset()
        self._SC = self._mbs = self._solver = None

    @classmethod
    def versions(cls) -> dict:
        return {"exudyn": exu.config.Version()}
