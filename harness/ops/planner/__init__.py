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
* :mod:`.command` -- the command line (``register``); :mod:`.report_data` -- plan.csv / plan.json.

docs/planning.md describes the method and the measured results.
"""
from harness.ops.planner.limits import JointLimits  # noqa: F401
from harness.ops.planner.mission import PlanSettings, duration_tradeoff, plan_mission  # noqa: F401
from harness.ops.planner.optimise import OBJECTIVES, optimise_stage  # noqa: F401
from harness.ops.planner.paths import KnotPath  # noqa: F401
