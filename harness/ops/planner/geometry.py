"""Where the modules are along a planned path: the optimiser's collision constraints.

The same quantities the lattice feasibility check (:mod:`harness.mission.feasibility`) looks at,
computed from the stage's tree (body poses relative to the base, which holds the platform) for many
joint configurations at once:

* deck clearance: distance of every module centre from the platform box, minus edge/2 (the check
  refuses a module centre closer than edge/2 to the box, or inside it); modules fixed to the base are
  left out (they do not move relative to the platform);
* closest approach: the smallest distance between two module centres, in module edges (the check
  reports it; it is not a collision check of the modules' shapes).

Both come per sample (the smallest over the modules) and per module or module pair
(:meth:`ModuleGeometry.module_clearances`, :meth:`ModuleGeometry.pair_distances`), which the optimiser
constrains: a smallest-over-modules value switches between modules and is not smooth.
"""
from __future__ import annotations

import numpy as np

from harness.model.topology import PLATFORM


def _skew(axis: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])


class ModuleGeometry:
    """Module centres of a lattice stage's tree for batches of joint configurations."""

    def __init__(self, tree, platform_size, edge: float):
        self.tree = tree
        self.edge = float(edge)
        self.half = np.asarray(platform_size, dtype=float) / 2.0
        base = tree.bodies[0]
        plat = next(p for p in base.parts if p.name == PLATFORM)
        self.platform_R, self.platform_p = np.asarray(plat.R, dtype=float), np.asarray(plat.p, dtype=float)
        self.modules, self.body, self.local = [], [], []
        for b, body in enumerate(tree.bodies):
            for part in body.parts:
                if part.name.endswith(".active"):
                    self.modules.append(int(part.name.split(".")[0][1:]))
                    self.body.append(b)
                    self.local.append(np.asarray(part.p, dtype=float))
        order = np.argsort(self.modules)
        self.modules = [self.modules[i] for i in order]
        self.body = np.array([self.body[i] for i in order], dtype=int)
        self.local = np.array([self.local[i] for i in order]).reshape(-1, 3)
        self.moving = self.body != 0
        self.pairs = np.triu_indices(len(self.modules), 1)
        apart = self.body[self.pairs[0]] != self.body[self.pairs[1]]
        self.free_pairs = (self.pairs[0][apart], self.pairs[1][apart])  # pairs whose distance can change
        self._K = [_skew(np.asarray(j.axis, dtype=float)) for j in tree.joints]
        self._K2 = [K @ K for K in self._K]
        self._origin = [np.asarray(j.origin, dtype=float) for j in tree.joints]

    def centres(self, q: np.ndarray) -> np.ndarray:
        """(S, M, 3) module centres (base frame, m) for tree coordinates q (S, n)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        S = q.shape[0]
        N = self.tree.n_bodies
        R = np.empty((S, N, 3, 3))
        p = np.empty((S, N, 3))
        R[:, 0], p[:, 0] = np.eye(3), 0.0
        sq, cq = np.sin(q)[:, :, None, None], 1.0 - np.cos(q)[:, :, None, None]
        for j, joint in enumerate(self.tree.joints):
            a, c = joint.parent, joint.child
            p[:, c] = p[:, a] + R[:, a] @ self._origin[j]
            R[:, c] = R[:, a] @ (np.eye(3) + sq[:, j] * self._K[j] + cq[:, j] * self._K2[j])
        return np.einsum("smab,mb->sma", R[:, self.body], self.local) + p[:, self.body]

    def module_clearances(self, centres: np.ndarray) -> np.ndarray:
        """(S, M') clearance (m) of every moving module centre from the platform box, minus edge/2
        (negative: through the deck)."""
        local = np.einsum("ba,smb->sma", self.platform_R, centres[:, self.moving] - self.platform_p)
        gap = np.abs(local) - self.half
        outside = np.linalg.norm(np.maximum(gap, 0.0), axis=-1)
        inside = np.all(gap < 0, axis=-1)
        return np.where(inside, np.max(gap, axis=-1), outside) - self.edge / 2.0

    def deck_clearance(self, centres: np.ndarray) -> np.ndarray:
        """(S,) smallest clearance (m) of a moving module centre from the platform box, minus edge/2."""
        dist = self.module_clearances(centres)
        return np.min(dist, axis=1) if dist.shape[1] else np.full(centres.shape[0], np.inf)

    def pair_distances(self, centres: np.ndarray) -> np.ndarray:
        """(S, P) distance between the centres of every two modules on different bodies (module edges)."""
        i, j = self.free_pairs
        return np.linalg.norm(centres[:, i] - centres[:, j], axis=-1) / self.edge

    def closest_approach(self, centres: np.ndarray) -> np.ndarray:
        """(S,) smallest distance between two module centres, in module edges."""
        i, j = self.pairs
        if i.size == 0:
            return np.full(centres.shape[0], np.inf)
        d = np.linalg.norm(centres[:, i] - centres[:, j], axis=-1)
        return np.min(d, axis=1) / self.edge
