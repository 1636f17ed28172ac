"""Motion planning for little base motion: ``msr-harness plan``.

A free-floating robot's joint motion is non-holonomic: with zero momentum the base attitude at the end
of a stage depends on the joint path, not only on its end angles (Dubowsky and Torres 1991,
disturbance maps; Yoshida's reaction null space; Papadopoulos et al. 2005, paths that reach a chosen
base attitude).  The planner gives every stage joint paths with the stage's end angles and duration
that keep the base attitude excursion small and bring the base back near its start attitude, within
the module motor's rate, acceleration, torque and power, and sweeping clear of the platform.

* :mod:`.paths` -- quintic knot paths (:class:`KnotPath`) and their scenario tables;
* :mod:`.model` -- the optimiser's model: the R-W engine's compiled kernel on a coarse step;
* :mod:`.geometry` -- module centres along a path: deck clearance, closest approach;
* :mod:`.limits` -- the joint limits from the motor claims;
* :mod:`.problem` -- one stage's variables and measures; :mod:`.optimise` -- SLSQP on them;
* :mod:`.baselines` -- the sequential schedule; :mod:`.scenario_writer` -- the planned scenario text;
* :mod:`.mission` -- every stage of a mission, the trade-off against stage duration;
* :mod:`.command` -- the command line (``register``); :mod:`.report_data` -- plan.csv / plan.json;
* :mod:`.objectives` -- the objective names (light: the command line imports only it and :mod:`.command`).

docs/planning.md describes the method and the measured results.
"""
from __future__ import annotations

import importlib

#: public names -> their module (imported on first use: the command line registers ``plan`` without
#: loading the optimiser, the model kernels or scipy)
_PUBLIC = {"JointLimits": "limits", "PlanSettings": "mission", "duration_tradeoff": "mission",
           "plan_mission": "mission", "OBJECTIVES": "objectives", "optimise_stage": "optimise",
           "KnotPath": "paths"}


def __getattr__(name: str):
    if name in _PUBLIC:
        return getattr(importlib.import_module(f"harness.ops.planner.{_PUBLIC[name]}"), name)
    raise AttributeError(f"module 'harness.ops.planner' has no attribute {name!r}")
