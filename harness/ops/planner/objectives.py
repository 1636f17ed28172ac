"""The objectives ``msr-harness plan --objective`` accepts (:mod:`harness.ops.planner.optimise`)."""

OBJECTIVES = ("max-attitude", "final-attitude", "effort")
