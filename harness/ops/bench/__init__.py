"""``msr-harness bench``: cost per step, scaling with module count, native cost, accuracy per cost, for
every engine.

Everything is measured in one process run, engines interleaved case by case (so a change of machine
load hits every engine alike), and every time is also given as a ratio to the Pinocchio adapter,
because absolute times vary between machines.  Every measurement with the harness around it is one
:func:`harness.sim.runner.run_engine` run on the engine wrapped in a timing wrapper
(:class:`~harness.ops.bench.measure.TimedEngine`); errors versus the reference come from the runs'
timeseries columns on their common (stage, t, side) rows (:mod:`harness.ops.bench.errors`).

Measurements (one row each in ``bench.csv``; ``measure`` says which):

* ``mission``: the paper mission (compiled once, before the engines run) through ``run_engine``
  (sampling at 100 Hz, metrics, torques, docking events with state transfer): ``load_s`` (every
  ``load``, the reloads at events too), ``step_s``, ``engine_sampling_s`` (the engine's state, body
  states and torques the harness asks for at every sample), ``harness_s`` (the rest: metrics,
  sampling logic, state transfer) and ``harness_share = harness_s / wall_s``.  An engine that records
  blocks of samples in one call (``record_block``: the R-W engine, the reference) does its steps and
  its samples' states and torques there: that time is in ``step_s``; the plan's compile
  time is in ``bench.json`` (``mission.compile_s``).  ``mission_stepping``: the step calls of that
  run alone (the engine's cost per step on the paper mission);
* ``scaling``: generated serial chains and branched trees of N modules (every joint turning 120 deg)
  and URDF robots on a platform (kind ``robots``, every joint moving 30 deg), several repeats (min and
  median in ``bench_summary.csv``); ``wall_s`` is the timed stepping (``step`` and ``advance`` calls)
  inside ``run_engine``; the scaling exponent per engine is the log-log slope of the minimum (over
  repeats) cost per step against N (``scaling_exponent_median`` uses the medians; ``*_last_pair`` the
  two largest N only, the asymptotic growth);
* ``native``: per scaling case, the engine's own calls of one step (the adapter's ``native_step``)
  with no harness around them, minimum over repeats of consecutive steps: ``native_us_per_step``;
  scaling rows get ``adapter_to_native = us_per_step / native_us_per_step``.  An engine without
  ``native_step`` has status ``unsupported``;
* ``accuracy``: a sweep of time steps on one short case (the paper mission's stage-1 tree and joint
  angles in 1 s): error in final base attitude and in peak torque versus the reference, against wall
  time (work-precision); the observed convergence order next to the integrator's nominal order.
  Error-controlled engines (``stepping == "adaptive"``: Drake's continuous plant) are swept over their
  ``accuracy`` option instead, since their time step is chosen by the integrator.

Agreement is checked on every run before its time is used: a run whose base attitude differs from
the reference by more than ``AGREE_ATTITUDE_REL`` of the reference's attitude excursion, or whose
joint torques differ by more than ``AGREE_TORQUE_REL`` of the reference's peak torque, gets
``status = disagrees`` (its times are still written, flagged).

Times: ``us_per_step`` = wall_s / steps (one ``step``; adaptive engines make one per output sample;
native rows: the minimum over repeats), ``wall_per_sim_s`` = wall_s / simulated seconds: the measure
comparable across engines; ``ratio_to_pinocchio`` = this row's wall_per_sim_s over Pinocchio's median
in the same measure, case and step.

Modules: :mod:`~harness.ops.bench.settings`, :mod:`~harness.ops.bench.cases`,
:mod:`~harness.ops.bench.measure`, :mod:`~harness.ops.bench.errors`, :mod:`~harness.ops.bench.analysis`,
:mod:`~harness.ops.bench.markdown`, :mod:`~harness.ops.bench.command`.
"""
from harness.ops.bench.analysis import (  # noqa: F401
    SUMMARY_COLUMNS,
    add_native_ratios,
    add_ratios,
    observed_order,
    scaling_exponent,
    stdout_table,
    summarize_bench,
)
from harness.ops.bench.cases import ROBOTS, BenchCase, generated_case, mission_case, paper_stage_case, robot_case  # noqa: F401
from harness.ops.bench.command import CSV_COLUMNS, Bench, cmd_bench, register, run_bench, write_bench  # noqa: F401
from harness.ops.bench.errors import agreement, reference_scales, run_errors  # noqa: F401
from harness.ops.bench.markdown import bench_markdown  # noqa: F401
from harness.ops.bench.measure import TimedEngine, native_run, timed_run  # noqa: F401
from harness.ops.bench.settings import BenchSettings, engine_specs  # noqa: F401
