"""Topology matrices and body-joint / path vectors of the R-W formulation (paper, Section 3.3).

Paper numbering mapped to 0-based arrays: body ``i`` is the paper's B(i+1), hinge ``j`` is H(j+1).
Hinge 0 is the virtual 6-DoF hinge of the base (paper's H1), placed at the base frame origin (the
base CoM in the harness convention); hinge ``j >= 1`` is ``tree.joints[j - 1]`` and its outboard body
is body ``j`` (regular labelling: every body's inboard hinge has the body's own number).

* ``S`` (incidence): ``S[i, j] = +1`` if body i is hinge j's inboard body, ``-1`` if its outboard body.
* ``T`` (path): ``T[j, i] = -1`` if hinge j lies on the path from body i to inertial space.  ``S T = I``.
* ``c[i, j]``: body-joint vector from body i's CoM to hinge j (zero when hinge j is not on body i),
  ``C[i, j] = S[i, j] c[i, j]`` (eq. 11).
* ``d = -C T``: ``d[k, i]`` is the path vector in body k from its inboard hinge H_k to the next hinge
  on the path towards body i (``k != i``) or to its CoM (``k == i``); zero when body k is not on body
  i's path.  Then ``r_i = r_0 - sum_k T[k, i] d[k, i]`` (eq. 12-14), ``r_0`` being hinge H1's position.

All vectors are stored in the body-fixed coordinates of the body they are fixed to (constant), and
rotated to world coordinates with the bodies' direction cosine matrices when needed.

Sliding hinges (prismatic joints): the paper's joint model (Section 3.1) gives a hinge a relative
displacement ``h`` of its moving base point P from the local base point Q; for a sliding hinge j
with unit direction p'_j (fixed in its inboard body L(j)) ``h = p'_j q_j`` and the bodies keep their
relative orientation (``A^{L(j) j} = I``, ``omega_rj = 0``).  Hinge j's point on the outboard body
then sits at ``origin_j + p'_j q_j`` in body L(j)'s frame, so the body-joint vector ``c[L(j), j]``
and with it every path vector ``d[L(j), i]`` through hinge j (i outboard of j) gain ``p'_j q_j``:
these vectors are constant for revolute hinges and linear in q for sliding ones
(:func:`configuration_vectors`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.model.conventions import skew
from harness.model.topology import incidence_matrix, path_matrix
from harness.model.tree import MultibodyTree


#: the joint kinds the formulation models: a turning hinge and a sliding hinge
HINGE_KINDS = ("revolute", "prismatic")


@dataclass(frozen=True)
class RWModel:
    """Constant data of one tree in the R-W formulation (built once per topology)."""

    tree: MultibodyTree
    L: np.ndarray  # (N,) paper's inboard list, 1-based, 0 = inertial space
    parent: np.ndarray  # (N,) 0-based inboard body, -1 for the base
    S: np.ndarray  # (N, N) int incidence matrix
    T: np.ndarray  # (N, N) int path matrix
    path: np.ndarray  # (N, N) float, = -T: path[k, i] = 1 if hinge k is on body i's path
    c: np.ndarray  # (N, N, 3) body-joint vectors c[i, j] in body i's frame
    C: np.ndarray  # (N, N, 3) weighted body-joint vectors S[i, j] c[i, j]
    d: np.ndarray  # (N, N, 3) path vectors d[k, i] in body k's frame
    d_flat: np.ndarray  # (3N, N): d_flat[3k + b, i] = d[k, i, b] (for one BLAS call per rotation)
    axes: np.ndarray  # (N, 3) hinge axis in its inboard body's frame (row 0 unused: zeros)
    rodrigues_basis: np.ndarray  # (n, 2, 9): [K_j; K_j^2] flattened (A_j = I + sin q K + (1 - cos q) K^2)
    own_vectors: np.ndarray  # (N, 3, 2): columns c[i, i] (CoM -> inboard hinge) and axes[i] (both constant in body i's frame)
    parent_idx: np.ndarray  # (N,) parent with the base mapped to itself (for gathers; row 0 is masked)
    jump_rounds: tuple  # pointer-jumping rounds ((bodies, ancestors), ...) composing eq. (1) in log2(depth) products
    joint_origin: np.ndarray  # (N, 3): hinge j's position in its inboard body's frame (row 0: H1 = base origin)
    mass_moments: np.ndarray  # (N, 3): e'_k = sum_i path[k, i] m_i d'_ki, body k's frame (constant)
    mass_path_vectors: np.ndarray  # (N, 3N): [i, 3k + b] = m_i d'[k, i, b] (one BLAS call for sum_i m_i rho_i d_ki^T)
    total_mass: float
    mass: np.ndarray  # (N,)
    inertia: np.ndarray  # (N, 3, 3) about the CoM, body frame
    com: np.ndarray  # (N, 3) CoM in the body frame
    prismatic: np.ndarray  # (N,) bool: hinge i slides (row 0, the virtual H1, False)
    subtree_mass: np.ndarray  # (N,) mass of body i and every body outboard of it
    has_prismatic: bool  # any hinge slides

    @property
    def n_bodies(self) -> int:
        return len(self.L)

    @property
    def n_joints(self) -> int:
        return len(self.L) - 1

    @property
    def nv(self) -> int:
        return 6 + self.n_joints

    def pad(self, x: np.ndarray) -> np.ndarray:
        """Per-joint values -> per-hinge values (hinge 0, the virtual H1, gets 0)."""
        out = np.zeros(self.n_bodies)
        out[1:] = x
        return out


def body_joint_vectors(tree: MultibodyTree) -> np.ndarray:
    """c[i, j]: from body i's CoM to hinge j, in body i's frame (zero if hinge j is not on body i)."""
    N = tree.n_bodies
    c = np.zeros((N, N, 3))
    # each body's inboard hinge sits at its frame origin (H1: the base frame origin)
    for i, body in enumerate(tree.bodies):
        c[i, i] = -np.asarray(body.com, dtype=float)
    # an outboard hinge j of body i = L(j) sits at joint.origin in body i's frame
    for j, joint in enumerate(tree.joints, start=1):
        P = joint.parent
        c[P, j] = np.asarray(joint.origin, dtype=float) - np.asarray(tree.bodies[P].com, dtype=float)
    return c


def weighted_body_joint_vectors(S: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Eq. (11): C_ij = S_ij c_ij."""
    return S[:, :, None] * c


def path_vectors(C: np.ndarray, T: np.ndarray) -> np.ndarray:
    """d = -C T (vector matrix times integer matrix): d[k, i] = -sum_j C[k, j] T[j, i]."""
    return -np.einsum("kja,ji->kia", C, T)


def jump_rounds(parent: np.ndarray) -> tuple:
    """Pointer-jumping schedule for products along the paths (eq. 1): in round r every body whose
    current ancestor is not yet inertial space takes X_i <- X_anc(i) X_i, anc(i) <- anc(anc(i)); after
    ceil(log2(depth)) rounds every X_i is the product over its whole path.  Returns the rounds'
    (bodies, ancestors) index arrays (the updates of a round are simultaneous)."""
    anc = np.asarray(parent, dtype=int).copy()
    rounds = []
    while np.any(anc >= 0):
        idx = np.flatnonzero(anc >= 0)
        rounds.append((idx, anc[idx].copy()))
        nxt = anc.copy()
        nxt[idx] = anc[anc[idx]]
        anc = nxt
    return tuple(rounds)


def build_model(tree: MultibodyTree) -> RWModel:
    L = np.asarray(tree.parents, dtype=int)
    N = len(L)
    S = incidence_matrix(L)
    T = path_matrix(L)
    c = body_joint_vectors(tree)
    C = weighted_body_joint_vectors(S, c)
    d = path_vectors(C, T)
    axes = np.zeros((N, 3))
    origin = np.zeros((N, 3))
    prismatic = np.zeros(N, dtype=bool)
    for j, joint in enumerate(tree.joints, start=1):
        if joint.kind not in HINGE_KINDS:
            raise ValueError(f"joint {joint.name}: no R-W hinge model for kind {joint.kind!r} ({', '.join(HINGE_KINDS)})")
        axes[j] = joint.axis
        origin[j] = joint.origin
        prismatic[j] = joint.is_prismatic
    mass = np.array([b.mass for b in tree.bodies], dtype=float)
    subtree_mass = mass.copy()
    for i in range(N - 1, 0, -1):
        subtree_mass[L[i] - 1] += subtree_mass[i]
    # a sliding hinge does not turn its outboard body: zero Rodrigues basis (A = I for every q)
    K = skew(axes[1:]) * ~prismatic[1:, None, None]
    return RWModel(
        tree=tree,
        L=L,
        parent=L - 1,
        S=S,
        T=T,
        path=(-T).astype(float),
        c=c,
        C=C,
        d=d,
        d_flat=np.ascontiguousarray(d.transpose(0, 2, 1).reshape(3 * N, N)),
        axes=axes,
        rodrigues_basis=np.stack([K, K @ K], axis=1).reshape(N - 1, 2, 9),
        own_vectors=np.ascontiguousarray(np.stack([c[np.arange(N), np.arange(N)], axes], axis=2)),
        parent_idx=np.maximum(L - 1, 0),
        jump_rounds=jump_rounds(L - 1),
        joint_origin=origin,
        mass_moments=np.einsum("kib,i->kb", d, mass),
        mass_path_vectors=np.ascontiguousarray((mass[None, :, None] * d).transpose(1, 0, 2).reshape(N, 3 * N)),
        total_mass=float(sum(b.mass for b in tree.bodies)),
        mass=mass,
        inertia=np.array([b.inertia for b in tree.bodies], dtype=float),
        com=np.array([b.com for b in tree.bodies], dtype=float),
        prismatic=prismatic,
        subtree_mass=subtree_mass,
        has_prismatic=bool(prismatic.any()),
    )


@dataclass(frozen=True)
class ConfigurationVectors:
    """The hinge and path vectors of one joint configuration (body frames): the model's constants
    for revolute hinges, with every sliding hinge's displacement ``p'_j q_j`` added."""

    joint_origin: np.ndarray  # (N, 3) hinge j's point in body L(j)'s frame, origin_j + p'_j q_j
    d: np.ndarray  # (N, N, 3) path vectors
    d_flat: np.ndarray  # (3N, N) d in the layout of RWModel.d_flat
    mass_moments: np.ndarray  # (N, 3) e'_k
    mass_path_vectors: np.ndarray  # (N, 3N) m_i d'[k, i]


def configuration_vectors(model: RWModel, q) -> ConfigurationVectors:
    """Hinge and path vectors at joint positions ``q`` (the constants when no hinge slides): for a
    sliding hinge j, ``c[L(j), j]`` and every ``d[L(j), i]`` with hinge j on body i's path gain
    ``p'_j q_j`` (d = -C T: C[L(j), j] = c[L(j), j] and -T[j, i] = path[j, i])."""
    if not model.has_prismatic:
        return ConfigurationVectors(model.joint_origin, model.d, model.d_flat, model.mass_moments, model.mass_path_vectors)
    N = model.n_bodies
    slides = np.flatnonzero(model.prismatic)
    shift = model.axes[slides] * np.asarray(q, dtype=float)[slides - 1][:, None]  # p'_j q_j
    origin = model.joint_origin.copy()
    origin[slides] += shift
    d = model.d.copy()
    np.add.at(d, model.parent[slides], model.path[slides][:, :, None] * shift[:, None, :])
    return ConfigurationVectors(
        joint_origin=origin,
        d=d,
        d_flat=np.ascontiguousarray(d.transpose(0, 2, 1).reshape(3 * N, N)),
        mass_moments=np.einsum("kib,i->kb", d, model.mass),
        mass_path_vectors=np.ascontiguousarray((model.mass[None, :, None] * d).transpose(1, 0, 2).reshape(N, 3 * N)),
    )


def rotate_blocks(model: RWModel, X: np.ndarray, d_flat: np.ndarray | None = None) -> np.ndarray:
    """sum_k X[k] d[k, i] for per-body 3x3 matrices X (N,3,3) -> (N, 3), as one matrix product.

    With X = A (the direction cosine matrices) this is sum_k path[k, i] d_world[k, i] (the mask is in
    d itself: d[k, i] = 0 off body i's path); with X = W A it applies a per-body linear map to the world
    path vectors.  ``d_flat``: the path vectors of a configuration (default: the model's constants).
    """
    N = model.n_bodies
    if d_flat is None:
        d_flat = _constant(model, model.d_flat)
    return (X.transpose(1, 0, 2).reshape(3, 3 * N) @ d_flat).T


def _constant(model: RWModel, value):
    """A path-vector constant of the model, refused when a hinge slides (then it depends on q)."""
    if model.has_prismatic:
        raise ValueError("the path vectors of a tree with sliding hinges depend on q: pass the configuration's")
    return value


def world_path_vectors(model: RWModel, R: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
    """d[k, i] in world coordinates (N, N, 3): A^k d'_ki (eq. 13); ``d``: a configuration's path
    vectors (default: the model's constants)."""
    return np.einsum("kab,kib->kia", R, _constant(model, model.d) if d is None else d)


def com_positions(model: RWModel, r0: np.ndarray, R: np.ndarray, q=None) -> np.ndarray:
    """Eq. (14): r_i = r_0 - sum_k T[k, i] d[k, i] (world), r_0 = position of hinge H1 (``q``: the
    joint positions, needed when a hinge slides)."""
    d_flat = None if q is None else configuration_vectors(model, q).d_flat
    return np.asarray(r0, dtype=float)[None, :] + rotate_blocks(model, R, d_flat)
