"""One fuzz case run end to end: compiled once, every engine in its own process, compared with the
reference, classified.

:func:`run_case` never raises for what it finds: a scenario the harness refuses is a *rejected*
draw (the generator's pre-checks missed an infeasibility), a Python exception escaping the harness
is a ``harness`` finding that keeps the exception, and every engine's status and numbers are in the
outcome (:mod:`harness.ops.fuzz.classify`).  The one exception it raises is a
:class:`~harness.ops.fuzz.failure.CampaignFailure` when the fuzz classifier itself fails: that is the
campaign's own code, not the harness under test, and the campaign ends.
"""
from __future__ import annotations

import shutil
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from harness.errors import InputError
from harness.ops.fuzz.classify import EngineNumbers, classify, engine_numbers, harness_finding
from harness.ops.fuzz.failure import CampaignFailure
from harness.ops.fuzz.strategies import FuzzCase


@dataclass
class CaseOutcome:
    case: FuzzCase
    engines: list  # the labels of the engines run
    bodies: int = 0  # largest number of bodies over the stages (0: not compiled)
    numbers: dict = field(default_factory=dict)  # engine -> EngineNumbers
    findings: list = field(default_factory=list)  # harness.ops.fuzz.classify.Finding, by priority
    rejected: str = ""  # why the harness refused the scenario (an infeasible draw)
    wall_time_s: float = 0.0
    exception: BaseException | None = None  # the exception of a harness finding

    def restricted(self, engines) -> "CaseOutcome":
        """The outcome as a run of only ``engines`` would have found it (harness findings kept)."""
        keep = set(engines)
        return CaseOutcome(self.case, [e for e in self.engines if e in keep], self.bodies,
                           {e: n for e, n in self.numbers.items() if e in keep},
                           [f for f in self.findings if f.kind == "harness" or keep & set(f.involved)], self.rejected,
                           self.wall_time_s, self.exception)


def run_case(case: FuzzCase, specs, tolerances, timeout_s: float | dict | None = None, jobs: int = 1) -> CaseOutcome:
    """Compile ``case``, run it on ``specs`` (EngineSpec list, the reference first) in isolation and
    classify the result against ``tolerances``.  ``timeout_s``: the wall-time limit of every engine,
    or per engine as :func:`harness.ops.isolation.run_plan_isolated`'s ``timeouts``."""
    from harness.mission.plan import compile_mission
    from harness.ops.isolation import run_plan_isolated
    from harness.results.assemble import assemble_result
    from harness.results.compare import REFERENCE, check

    t0 = time.perf_counter()
    outcome = CaseOutcome(case, [s.label for s in specs])
    work = Path(tempfile.mkdtemp(prefix="msr-fuzz-"))
    stage = "compiling the plan"
    try:
        path = work / f"fuzz-{case.case_id}.toml"
        path.write_text(case.toml)
        try:
            plan = compile_mission(path)
        except InputError as exc:
            outcome.rejected = str(exc).replace(f"{path}: ", "", 1)
            return outcome
        outcome.bodies = plan.max_bodies
        stage = "running the engines"
        timeouts = dict(timeout_s) if isinstance(timeout_s, dict) else {"default": timeout_s} if timeout_s else None
        runs = run_plan_isolated(plan, specs, timeouts=timeouts, jobs=jobs)
        with warnings.catch_warnings():  # NaN statistics of joint-less stages: the numbers say it
            warnings.simplefilter("ignore", RuntimeWarning)
            stage = "assembling the result"
            result = assemble_result(plan, runs, plan.dt)
            stage = "comparing with the reference"
            # the classifier checks the tolerances only when the reference ran (as classify does)
            ref_ok = any(r.engine == REFERENCE and r.status == "ok" for r in runs)
            violations = check(result, tolerances) if ref_ok else []
            stage = "classifying"  # the fuzz classifier: the campaign's own code
            try:
                outcome.findings = classify(result, runs, tolerances, violations=violations)
                outcome.numbers = engine_numbers(result, runs)
                for f in outcome.findings:
                    if f.engine in outcome.numbers:
                        outcome.numbers[f.engine].findings.append(f.kind)
            except Exception as exc:  # noqa: BLE001 - not a finding: the campaign cannot go on
                raise CampaignFailure.of("the classifier", exc) from exc
    except CampaignFailure:
        raise
    except Exception as exc:  # noqa: BLE001 - an exception escaping the harness is what is looked for
        outcome.findings = [harness_finding(stage, exc)]
        outcome.exception = exc
        for label in outcome.engines:
            outcome.numbers.setdefault(label, EngineNumbers(label, "not run", f"harness exception while {stage}"))
    finally:
        shutil.rmtree(work, ignore_errors=True)
        outcome.wall_time_s = time.perf_counter() - t0
    return outcome

