"""From a scenario to trees: the initial tree, and the tree after a stage's events.

Both are built from the parts' *current world poses* (at t = 0: the ideal lattice poses), so a tree's
zero configuration is always the configuration it starts in.
"""
from __future__ import annotations

import numpy as np

from harness.mission.feasibility import check_feasibility
from harness.model.lattice import angle_to_steps
from harness.model.topology import PLATFORM, Assembly, build_tree, lattice_poses
from harness.model.tree import MultibodyTree, TreeState


def lattice_world_poses(scenario, assembly: Assembly, steps: dict) -> dict:
    """Float world poses (R, centre) of every part for an ideal lattice state."""
    poses = lattice_poses(assembly, steps, scenario.platform.ports)
    out = {PLATFORM: (np.eye(3), np.asarray(scenario.platform.centre, dtype=float))}
    for name, pose in poses.items():
        if name != PLATFORM:
            out[name] = (pose.R.astype(float), pose.cell.astype(float) * scenario.edge)
    return out


def initial_tree(scenario) -> tuple[MultibodyTree, TreeState]:
    """Stage-1 tree at t = 0 and its initial state (scenario's initial base velocity)."""
    steps = {m: angle_to_steps(scenario.initial_angles_deg.get(m, 0.0)) for m in scenario.module_ids}
    parts = lattice_world_poses(scenario, scenario.initial, steps)
    angles = {m: np.radians(scenario.initial_angles_deg.get(m, 0.0)) for m in scenario.module_ids}
    tree, state = build_tree(scenario.initial, parts, scenario.library(), angles, scenario.gravity, label="initial")
    state.base_linear_velocity = np.array(scenario.initial_base_velocity, dtype=float)
    state.base_angular_velocity = np.array(scenario.initial_base_angular_velocity, dtype=float)
    return tree, state


def stage_trees(scenario) -> list[MultibodyTree]:
    """The ideal tree in which each stage's motion runs (after its events), built on the lattice."""
    plans = check_feasibility(scenario)
    trees = []
    for plan in plans:
        parts = lattice_world_poses(scenario, plan.assembly, plan.steps_start)
        angles = {m: np.radians(120.0 * s) for m, s in plan.steps_start.items()}
        tree, _ = build_tree(plan.assembly, parts, scenario.library(), angles, scenario.gravity, label=f"stage {plan.index + 1}")
        trees.append(tree)
    return trees


def stage_motion_profiles(scenario, k: int, tree: MultibodyTree, t_start: float):
    """JointMotion of stage k in the tree's joint order (q0 = 0: the tree starts at its zero)."""
    from harness.model.motion import JointMotion, Trapezoid

    stage = scenario.stages[k]
    profiles = {}
    for m, deg in stage.motion_deg.items():
        profiles[f"m{m}"] = Trapezoid(t_start, stage.duration, stage.accel_time, float(np.radians(deg)))
    return JointMotion(tuple(tree.joint_names), np.zeros(tree.n_joints), profiles, t_start, t_start + stage.duration)
