"""Docking events of a lattice mission as the run loop applies them to one engine's actual state.

At a stage's events the run loop hands over the engine's body states; :class:`LatticeEvents` checks
that every docking joins faces whose *actual* poses are adjacent and opposed (no teleporting), builds
the new tree from the parts' actual poses (the lattice plan fixes which parts join, with their twists)
and transfers the state conserving momentum (:func:`harness.model.transfer.transfer_state`).  This is
the per-engine part of an event; what is the same for every engine is in the mission plan.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.model.conventions import module_of_joint
from harness.model.lattice import face_normal
from harness.model.topology import PLATFORM, Assembly, PartLibrary, TopologyError, part_world_poses
from harness.model.transfer import transfer_state
from harness.model.tree import BodyStates, MultibodyTree

DOCK_POSITION_TOL = 1e-3  # m
DOCK_ANGLE_TOL = np.radians(0.5)


@dataclass(frozen=True, eq=False)
class LatticeEvents:
    """The events of one stage and what applying them needs."""

    events: tuple  # harness.mission.scenario.Event
    assembly: Assembly  # the docking graph after the events (lattice plan, with the docking twists)
    library: PartLibrary
    gravity: np.ndarray
    edge: float
    platform_centre: np.ndarray
    platform_ports: dict  # port name -> (face label, integer cell)
    label: str

    def check_docking(self, tree: MultibodyTree, bs: BodyStates) -> None:
        """Every dock event joins faces whose actual poses are adjacent and opposed."""
        poses = part_world_poses(tree, bs.R, bs.origin)
        e = self.edge

        def face(port):
            if port.part == PLATFORM:
                face_label, cell = self.platform_ports[port.face]
                R, c = poses[PLATFORM]
                n = R @ face_normal(face_label)
                # the docked module's centre sits edge/2 outside the face
                centre = c + R @ (np.asarray(cell, dtype=float) * e - self.platform_centre)
                return centre - n * e / 2, n
            R, c = poses[port.part]
            n = R @ face_normal(port.face)
            return c + n * e / 2, n

        for event in self.events:
            if event.action != "dock":
                continue
            pa, na = face(event.a)
            pb, nb = face(event.b)
            gap = float(np.linalg.norm(pa - pb))
            ang = float(np.arccos(np.clip(-na @ nb, -1.0, 1.0)))
            if gap > DOCK_POSITION_TOL or ang > DOCK_ANGLE_TOL:
                raise TopologyError(f"cannot {event.action} {event.a} and {event.b}: faces are {gap * 1e3:.3f} mm apart "
                                    f"and {np.degrees(ang):.3f} deg from opposed")

    def apply(self, tree: MultibodyTree, bs: BodyStates, angles: dict[str, float]):
        """(new tree, state, transfer report as a dict) from one engine's body states ``bs`` and the
        joints' current absolute angles ``angles`` (joint name -> rad, used to unwrap measured angles)."""
        self.check_docking(tree, bs)
        expected = {module_of_joint(j): a for j, a in angles.items()}
        new_tree, state, report = transfer_state(tree, bs, self.assembly, self.library, self.gravity, expected,
                                                 label=self.label)
        return new_tree, state, report.as_dict()
