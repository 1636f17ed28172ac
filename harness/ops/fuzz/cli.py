"""``msr-harness fuzz``: the command line of a fuzz campaign (:mod:`harness.ops.fuzz.campaign`)."""
from __future__ import annotations

import math
import sys

from harness.errors import UsageError, one_line
from harness.outputs import check_output_dir

DEFAULT_BUDGET_S = 300.0


def _positive(args, name: str, integer: bool = False, zero: bool = False) -> None:
    v = getattr(args, name.replace("-", "_"))
    if v is None:
        return
    if integer:
        if v < (0 if zero else 1):
            raise UsageError(f"--{name}: must be at least {0 if zero else 1}, got {v}")
    elif not (math.isfinite(v) and v > 0):
        raise UsageError(f"--{name}: must be a positive number, got {v:g}")


def cmd_fuzz(args) -> int:
    from adapters.registry import parse_engine_list
    from harness.ops.fuzz.campaign import CampaignConfig, run_campaign, summary_lines
    from harness.ops.fuzz.search import DEFAULT_SHRINK_CASES
    from harness.ops.fuzz.strategies import GeneratorOptions
    from harness.resources import FUZZ_TOLERANCES, shipped
    from harness.results.compare import load_tolerances

    for name in ("budget", "timeout", "shrink-seconds", "max-joint-rate", "max-joint-accel"):
        _positive(args, name)
    for name in ("cases", "shrink-cases", "max-modules", "max-stages", "max-moving"):
        _positive(args, name, integer=True)
    _positive(args, "workers", integer=True, zero=True)
    if args.budget is not None and args.cases is not None:
        raise UsageError("--budget and --cases: give one of them")
    if args.scheduler and args.workers == 0:
        raise UsageError("--workers 0 runs the search in this process: it cannot go with --scheduler")
    check_output_dir(args.out, "--out")
    specs, notes = parse_engine_list(args.engines, where="--engines", with_reference=True)
    tolerances = load_tolerances(args.tolerances or shipped(FUZZ_TOLERANCES))
    options = GeneratorOptions(max_modules=args.max_modules, max_stages=args.max_stages, max_moving=args.max_moving,
                               max_joint_rate_deg_s=args.max_joint_rate, max_joint_accel_deg_s2=args.max_joint_accel)
    budget = args.budget if args.budget is not None or args.cases is not None else DEFAULT_BUDGET_S
    config = CampaignConfig(out_dir=args.out, specs=specs, tolerances=tolerances, budget_s=budget, cases=args.cases,
                            seed=args.seed, scheduler=args.scheduler, workers=args.workers, timeout_s=args.timeout,
                            shrink_cases=DEFAULT_SHRINK_CASES if args.shrink_cases is None else args.shrink_cases,
                            shrink_seconds=args.shrink_seconds, options=options)
    for note in notes:
        print(f"note: {note}")

    def log(line: str) -> None:
        print(line, flush=True)

    campaign = run_campaign(config, log=log)
    for line in summary_lines(campaign):
        print(line)
    sys.stdout.flush()
    if campaign.failure is not None:  # the campaign's own code failed, or it generated no case
        print(f"error: {one_line(campaign.failure)}", file=sys.stderr)
        return 1
    found = [r for r in campaign.registry.values() if r.get("campaign") == campaign.id]
    return 1 if found else 0


def register(subparsers) -> None:
    f = subparsers.add_parser(
        "fuzz", help="differential fuzzing: generated missions on every engine, findings shrunk to minimal scenarios",
        description="Generate valid lattice missions with Hypothesis, run each on every engine in isolation, compare "
                    "with the reference and shrink every finding to a minimal scenario file (DIR/findings/). "
                    "Exit code 1 when the run has findings, and when the campaign failed (its own code, not an "
                    "engine, failed, or it generated no case: one 'error:' line on stderr).")
    f.add_argument("--engines", default="all", help="comma list of engine specs, 'core' or 'all' (default: all; "
                                                    "the reference is always added)")
    f.add_argument("--budget", type=float, default=None, metavar="SECONDS",
                   help=f"wall time of the search (default {DEFAULT_BUDGET_S:g} s unless --cases is given); "
                        "a shrink under way finishes first")
    f.add_argument("--cases", type=int, default=None, metavar="N", help="generated cases (over all lanes) instead of a budget")
    f.add_argument("--seed", type=int, default=0, help="campaign seed: lane i's rounds are seeded from it (default 0)")
    f.add_argument("--scheduler", default=None, metavar="ADDRESS", help="address of an existing Dask scheduler "
                                                                       "(default: a local cluster)")
    f.add_argument("--workers", type=int, default=2, metavar="K",
                   help="search lanes: local cluster worker processes, or lanes on --scheduler (default 2); "
                        "0: one lane in this process, without Dask")
    f.add_argument("--out", required=True, metavar="DIR", help="campaign directory (reused: the campaign resumes)")
    f.add_argument("--tolerances", default=None, metavar="FILE", help="tolerance file (default: the shipped "
                                                                      "scenarios/fuzz_tolerances.toml, the generator's "
                                                                      "envelope)")
    f.add_argument("--timeout", type=float, default=300.0, metavar="SECONDS", help="wall-time limit per engine run "
                                                                                   "(default 300 s)")
    f.add_argument("--shrink-cases", type=int, default=None, metavar="N",
                   help="most cases run while one round shrinks its findings (default 100; cases met again do not "
                        "count); a count keeps a --cases campaign reproducible")
    f.add_argument("--shrink-seconds", type=float, default=None, metavar="SECONDS",
                   help="also a wall-time limit on one round's shrink (default none; with --budget a shrink also "
                        "ends with the budget, but gets at least 120 s)")
    f.add_argument("--max-modules", type=int, default=40, help="largest generated assembly (default 40)")
    f.add_argument("--max-stages", type=int, default=3, help="most stages of a generated mission (default 3)")
    f.add_argument("--max-moving", type=int, default=6, help="most joints moving in one stage (default 6)")
    f.add_argument("--max-joint-rate", type=float, default=160.0, metavar="DEG_S",
                   help="peak joint rate of the generated trapezoids (default 160 deg/s, the tolerances' envelope)")
    f.add_argument("--max-joint-accel", type=float, default=320.0, metavar="DEG_S2",
                   help="peak joint acceleration (default 320 deg/s^2, the tolerances' envelope)")
    f.set_defaults(func=cmd_fuzz)
