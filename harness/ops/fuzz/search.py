"""A search lane: Hypothesis searching generated missions for findings, one case at a time.

The property (:func:`fuzz_property`): every engine runs the generated mission within its
tolerances of the reference, with no crash, hang or divergence, no momentum jump across an event,
and no exception escaping the harness.  Each kind of finding is raised as its own exception class
from its own line (:func:`raise_finding`), one class per kind and engine, so that Hypothesis
(``report_multiple_bugs``) keeps distinct findings apart and shrinks each to a minimal mission.

A lane runs Hypothesis in *rounds*.  A round generates up to :data:`ROUND_CASES` cases (seeded from
the campaign seed, the lane and the round; the first is always the simplest mission, run once per
lane) and when one shows a finding whose signature is not yet known (or is known only from a
larger case), Hypothesis shrinks it;
while shrinking, only the reference and the engines of the findings being shrunk run (an engine's
result does not depend on the others).  The round ends when Hypothesis has shrunk what it found; the
next round starts with those signatures known with their sizes: a known finding met again is only
recorded, unless in a smaller case, which is shrunk further (so a shrink cut short by the budget
goes on when the finding turns up again, in a later round or run).  Every minimal case is run once more on every engine, so its
file carries all the engines' numbers.  The budget (wall time or case count) is checked before each
generated case; reaching it stops the round at once (:class:`StopSearch`), never in the middle of a
shrink.  A shrink is bounded by a count: at most ``shrink_cases`` cases run while one round shrinks
(cases met again come from the cache and do not count).  Reaching it ends the round
(:class:`ShrinkLimit`) with the smallest case of each finding seen so far; the example database
already holds those, so the next round or run goes on from them.  A count keeps a campaign with
``--cases`` reproducible; a wall-time limit (``shrink_seconds``, and with a time budget the time
left, at least :data:`MIN_SHRINK_SECONDS`) can be added and then ends a shrink the same way.
Hypothesis's own fixed limit (it ends any shrink after five minutes) still applies above these.
The first round of a lane
with ``replay`` set replays the examples stored in the campaign's database (findings of earlier
runs: still failing, or gone and removed) on the reference and the stored findings' engines
(Hypothesis does not shrink a stored failure again).  Round seeds include the number of earlier
runs of the directory, so a resumed campaign draws new cases.

Results leave the lane as messages (dicts with a ``type``) through a channel: ``case`` (one per
case run, with every engine's numbers), ``rejected`` (a draw the harness refused), ``finding`` (a
shrunk finding), ``db`` (example-database changes), ``note`` (anything else worth a line),
``failure`` (the campaign's own code failed, :mod:`harness.ops.fuzz.failure`: the mission
generator, the classifier, the lane itself, or an error Hypothesis raised that is no finding; the
lane stops at once).
"""
from __future__ import annotations

import hashlib
import math
import threading
import time
from collections import Counter, OrderedDict
from dataclasses import asdict, dataclass, field

from hypothesis import HealthCheck, Phase, Verbosity, given, reject, seed, settings
from hypothesis import strategies as st
from hypothesis.errors import Flaky, HypothesisException, InvalidArgument, InvalidDefinition, Unsatisfiable

from harness.ops.fuzz.case import CaseOutcome, run_case
from harness.ops.fuzz.classify import Finding
from harness.ops.fuzz.database import RelayDatabase
from harness.ops.fuzz.failure import CampaignAbort, CampaignFailure
from harness.ops.fuzz.strategies import FuzzCase, GeneratorOptions, missions

REFERENCE = "reference"
CACHE_SIZE = 4096  # case outcomes kept per lane (a shrink revisits cases)
MIN_SHRINK_SECONDS = 120.0  # a shrink met near the end of a time budget still gets this long
DEFAULT_SHRINK_CASES = 100  # cases run while one round shrinks
MAX_IDLE_ROUNDS = 3  # rounds that ran no case (every draw rejected, or an error)
#: valid cases of one Hypothesis round.  Below 10 Hypothesis runs no zero-extended "small case"
#: twins and no target optimisation, which cost a full engine run each: every call is a fresh draw
ROUND_CASES = 9


class StopSearch(BaseException):
    """The lane's budget is spent: ends a Hypothesis round at once (not a test failure)."""


class ShrinkLimit(BaseException):
    """The round's shrink limit is reached: ends the round with the smallest cases seen so far."""


class FuzzFinding(Exception):
    """A finding of a fuzz case; ``finding`` and ``outcome`` say which and where."""

    finding: Finding
    outcome: CaseOutcome


class HarnessFinding(FuzzFinding):
    pass


class CrashedFinding(FuzzFinding):
    pass


class TimeoutFinding(FuzzFinding):
    pass


class DivergedFinding(FuzzFinding):
    pass


class FailedFinding(FuzzFinding):
    pass


class MomentumJumpFinding(FuzzFinding):
    pass


class TorqueFinding(FuzzFinding):
    pass


class ToleranceFinding(FuzzFinding):
    pass


KIND_CLASSES = {"harness": HarnessFinding, "crashed": CrashedFinding, "timeout": TimeoutFinding,
                "diverged": DivergedFinding, "failed": FailedFinding, "momentum_jump": MomentumJumpFinding,
                "torque": TorqueFinding, "tolerance": ToleranceFinding}
_CLASSES: dict[str, type] = {}


def finding_class(finding: Finding) -> type:
    """The exception class of a finding's signature: one subclass per kind and engine (or origin)."""
    cls = _CLASSES.get(finding.signature)
    if cls is None:
        base = KIND_CLASSES[finding.kind]
        cls = type(f"{base.__name__}[{finding.signature.split(':', 1)[1]}]", (base,), {"signature": finding.signature})
        _CLASSES[finding.signature] = cls
    return cls


def finding_exception(finding: Finding, outcome: CaseOutcome) -> FuzzFinding:
    exc = finding_class(finding)(finding.line)
    exc.finding, exc.outcome = finding, outcome
    return exc


def raise_finding(finding: Finding, outcome: CaseOutcome):
    exc = finding_exception(finding, outcome)
    if finding.kind == "harness":
        exc.__context__ = outcome.exception  # distinct harness exceptions stay distinct findings
        raise exc
    if finding.kind == "crashed":
        raise exc
    if finding.kind == "timeout":
        raise exc
    if finding.kind == "diverged":
        raise exc
    if finding.kind == "failed":
        raise exc
    if finding.kind == "momentum_jump":
        raise exc
    if finding.kind == "torque":
        raise exc
    if finding.kind == "tolerance":
        raise exc
    raise ValueError(f"unknown finding kind {finding.kind!r}")


# ---------------------------------------------------------------------------------------------- lane


@dataclass
class LaneTask:
    """What a lane needs (sent to a Dask worker): engines, tolerances, generator and budget."""

    lane: int
    seed: int
    specs: list  # EngineSpec, the reference first
    tolerances: object  # harness.results.compare.Tolerances
    options: GeneratorOptions = field(default_factory=GeneratorOptions)
    timeout_s: float | None = None  # per engine run
    budget_s: float | None = None  # wall time of the lane's search (from its start)
    cases: int | None = None  # generated cases of this lane
    shrink_cases: int = DEFAULT_SHRINK_CASES  # cases run while one round shrinks
    shrink_seconds: float | None = None  # wall time of one round's shrink (none: the count alone)
    replay: bool = False
    snapshot: dict = field(default_factory=dict)  # the campaign database's examples (replaying lane)
    known: tuple = ()  # (signature, size key) of the findings already shrunk
    replay_engines: tuple = ()  # the engines of the stored findings (run while replaying them)
    run_index: int = 0  # how many campaign runs the output directory had before this one


_current = threading.local()


def fuzz_property(case: FuzzCase) -> None:
    """Every engine runs the generated mission within its tolerances of the reference: no crash,
    hang or divergence, no momentum jump across an event, no exception escaping the harness."""
    _current.lane.check(case)


GENERATOR = "the mission generator"


@st.composite
def guarded_missions(draw, options: GeneratorOptions) -> FuzzCase:
    """:func:`missions`, with a failure of the generator itself ending the campaign: an exception
    raised while drawing a case (a misused strategy too) is a :class:`CampaignAbort`, which
    Hypothesis does not shrink; its own control flow (rejections, the end of a draw) passes."""
    try:
        return draw(missions(options))
    except (InvalidArgument, InvalidDefinition) as exc:
        raise CampaignAbort(CampaignFailure.of(GENERATOR, exc)) from exc
    except HypothesisException:
        raise
    except Exception as exc:  # noqa: BLE001 - the generator's own failure
        raise CampaignAbort(CampaignFailure.of(GENERATOR, exc)) from exc


def round_seed(campaign_seed: int, lane: int, round_: int, run_index: int = 0) -> int:
    """The seed of a round: a fresh directory repeats a campaign seed's cases, a resumed one goes on
    with new ones."""
    text = f"{campaign_seed}/{lane}/{round_}" + (f"/run{run_index}" if run_index else "")
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:8], "big")


class Lane:
    """One search lane (see the module docstring); ``channel`` has ``emit(message)`` and
    ``known()`` (signature -> size key of the findings shrunk so far, by any lane)."""

    def __init__(self, task: LaneTask, channel):
        self.task = task
        self.channel = channel
        self.labels = [s.label for s in task.specs]
        self.start = time.monotonic()
        self.cache: OrderedDict[str, CaseOutcome] = OrderedDict()
        self.found: dict[str, tuple] = {sig: tuple(size) for sig, size in task.known}
        self.stats = Counter()
        self.db = RelayDatabase(task.snapshot if task.replay else {}, channel.emit)
        self.round = 0
        self.phase = "search"
        self.known: dict[str, tuple] = {}
        self.shrinking = False
        self.focus: set[str] = set()
        self.shrink_runs = 0  # cases run while this round shrinks
        self.shrink_deadline = math.inf  # time.monotonic() at which this round's shrink ends
        self.smallest: dict[str, tuple] = {}  # signature -> (finding, outcome) raised this round, smallest case

    # --- budget
    def time_left(self) -> float:
        if self.task.budget_s is None:
            return math.inf
        return self.task.budget_s - (time.monotonic() - self.start)

    def spent(self) -> bool:
        return self.time_left() <= 0 or (self.task.cases is not None and self.stats["cases"] >= self.task.cases)

    # --- the property's body
    def engines_now(self) -> list[str]:
        if self.focus and (self.shrinking or self.phase == "replay"):
            return [e for e in self.labels if e == REFERENCE or e in self.focus]
        return list(self.labels)

    def cached(self, case: FuzzCase, engines: list[str]) -> CaseOutcome | None:
        cached = self.cache.get(case.case_id)
        if cached is not None and (cached.rejected or set(engines) <= set(cached.engines)):
            self.cache.move_to_end(case.case_id)
            return cached if cached.rejected else cached.restricted(engines)
        return None

    def outcome(self, case: FuzzCase, engines: list[str]) -> CaseOutcome:
        cached = self.cached(case, engines)
        if cached is not None:
            return cached
        if self.shrinking and self.phase == "search":
            self.shrink_runs += 1
        specs = [s for s in self.task.specs if s.label in engines]
        out = run_case(case, specs, self.task.tolerances, self.task.timeout_s)
        self.cache[case.case_id] = out
        while len(self.cache) > CACHE_SIZE:
            self.cache.popitem(last=False)
        if out.rejected:
            self.stats["rejected"] += 1
            self.channel.emit({"type": "rejected", "lane": self.task.lane, "case": case.case_id, "reason": out.rejected})
        else:
            phase = "shrink" if self.shrinking and self.phase == "search" else self.phase
            self.stats["cases" if phase == "search" else f"{phase}_cases"] += 1
            self.stats["engine_runs"] += len(specs)
            self.emit_case(out, phase)
        return out

    def emit_case(self, out: CaseOutcome, phase: str, raised: str = "") -> None:
        c = out.case
        self.channel.emit({
            "type": "case", "lane": self.task.lane, "round": self.round, "phase": phase, "case": c.case_id,
            "kind": c.kind, "modules": c.modules, "bodies": out.bodies, "stages": c.stages, "events": c.events,
            "moving": c.moving, "stowed": c.stowed, "engines": out.engines, "wall_time_s": out.wall_time_s,
            "rows": [asdict(out.numbers[e]) for e in out.engines if e in out.numbers],
            "findings": [{"kind": f.kind, "engine": f.engine, "who": f.who, "line": f.line, "signature": f.signature,
                          "known": not self.is_new(f, out.case)} for f in out.findings],
        })

    def is_new(self, finding: Finding, case: FuzzCase) -> bool:
        """Not known, or known only from a structurally larger case (more modules, stages, events or
        moving joints: then worth shrinking from this one)."""
        size = self.known.get(finding.signature)
        return size is None or tuple(case.size_key[:4]) < tuple(size[:4])

    def check(self, case: FuzzCase) -> None:
        if not self.shrinking and self.phase == "search" and self.spent():
            raise StopSearch()
        try:
            engines = self.engines_now()
            if self.cached(case, engines) is None:
                if self.stop_requested():
                    raise StopSearch()
                if self.shrinking and self.phase == "search" and self.shrink_spent():
                    raise ShrinkLimit()
            out = self.outcome(case, engines)
            new = [] if out.rejected else [f for f in out.findings if self.is_new(f, out.case)]
            if new:
                self.enter_shrink(new[0])
                self.note_smallest(new[0], out)
        except (CampaignAbort, ShrinkLimit, StopSearch):
            raise
        except CampaignFailure as failure:  # the classifier, or the driver behind the channel
            raise CampaignAbort(failure) from failure
        except Exception as exc:  # noqa: BLE001 - the lane's own code
            raise CampaignAbort(CampaignFailure.of("the search lane", exc)) from exc
        if out.rejected:
            reject()
        if new:
            raise_finding(new[0], out)

    def stop_requested(self) -> bool:
        """The campaign has failed elsewhere (another lane, the driver): stop before the next case."""
        stopped = getattr(self.channel, "stopped", None)
        return bool(stopped()) if stopped is not None else False

    def shrink_spent(self) -> bool:
        """This round's shrink has run its ``shrink_cases`` (or reached its wall-time limit)."""
        return self.shrink_runs >= self.task.shrink_cases or time.monotonic() >= self.shrink_deadline

    def note_smallest(self, finding: Finding, out: CaseOutcome) -> None:
        """Keep the smallest case raising each signature this round (what a cut shrink reports)."""
        old = self.smallest.get(finding.signature)
        if old is None or tuple(out.case.size_key) < tuple(old[1].case.size_key):
            self.smallest[finding.signature] = (finding, out)

    def shrink_time_limit(self) -> float:
        """Seconds one shrink may take: ``shrink_seconds`` and, with a time budget, the budget left
        (at least :data:`MIN_SHRINK_SECONDS`); infinite when neither is set."""
        limit = self.task.shrink_seconds if self.task.shrink_seconds is not None else math.inf
        left = self.time_left()
        if math.isfinite(left):
            limit = min(limit, max(MIN_SHRINK_SECONDS, left))
        return limit

    def enter_shrink(self, finding: Finding) -> None:
        if self.phase != "search":
            return
        if not self.shrinking:
            self.shrink_deadline = time.monotonic() + self.shrink_time_limit()
        self.shrinking = True
        if finding.involved:
            self.focus.add(finding.involved[0])

    # --- rounds
    def run_round(self, phases) -> tuple[list[FuzzFinding], list[BaseException], bool]:
        """Run one Hypothesis round: (findings, other exceptions, whether the budget stopped it).
        A :class:`CampaignAbort` goes through."""
        self.shrink_runs, self.shrink_deadline, self.smallest = 0, math.inf, {}
        test = given(case=guarded_missions(self.task.options))(fuzz_property)
        test = seed(round_seed(self.task.seed, self.task.lane, self.round, self.task.run_index))(test)
        test = settings(database=self.db, max_examples=ROUND_CASES, deadline=None, report_multiple_bugs=True,
                        phases=phases, suppress_health_check=list(HealthCheck), verbosity=Verbosity.quiet,
                        print_blob=False)(test)
        _current.lane = self
        try:
            test()
        except StopSearch:
            return [], [], True
        except ShrinkLimit:
            found = []
            for finding, outcome in self.smallest.values():
                exc = finding_exception(finding, outcome)
                exc.shrink_cut = True
                found.append(exc)
            return found, [], False
        except (KeyboardInterrupt, SystemExit, CampaignAbort):
            raise
        except BaseException as exc:  # noqa: BLE001 - what Hypothesis reports
            found, other = _split(exc)
            return found, other, False
        finally:
            _current.lane = None
        return [], [], False

    def confirm(self, exc: FuzzFinding) -> dict:
        """The finding's minimal case on every engine, reported as a ``finding`` message."""
        f, minimal = exc.finding, exc.outcome
        full = self.cache.get(minimal.case.case_id)
        if full is None or set(full.engines) != set(self.labels):
            self.phase = "confirm"
            try:
                full = self.outcome(minimal.case, self.labels)
            finally:
                self.phase = "search"
        c = minimal.case
        same = [g for g in full.findings if g.signature == f.signature]
        if same:  # the line as every engine's run states it (a shrink ran only some engines)
            f = same[0]
        return {"type": "finding", "lane": self.task.lane, "round": self.round, "kind": f.kind, "engine": f.engine,
                "who": f.who, "engines": list(f.involved),
                "signature": f.signature, "slug": f.slug, "line": f.line, "origin": f.origin, "case": c.case_id,
                "toml": c.toml, "size": list(c.size_key), "modules": c.modules, "bodies": minimal.bodies,
                "stages": c.stages, "events": c.events, "moving": c.moving, "replayed": self.task.replay and self.round == 0,
                "rows": [asdict(full.numbers[e]) for e in full.engines if e in full.numbers],
                "other_findings": [g.line for g in full.findings if g.signature != f.signature],
                "reproduced": any(g.signature == f.signature for g in full.findings),
                "flaky": bool(getattr(exc, "flaky", False)), "shrink_cut": bool(getattr(exc, "shrink_cut", False)),
                "shrink_cases": self.shrink_runs}

    def run(self) -> dict:
        stopped = False
        while not stopped:
            replay = self.task.replay and self.round == 0
            if not replay and (self.spent() or self.stop_requested()):
                break
            # a replay reports every stored finding again; a search round raises only new ones
            self.known = {} if replay else merge_known(self.channel.known(), self.found)
            self.phase = "replay" if replay else "search"
            self.shrinking = False
            self.focus = set(self.task.replay_engines) if replay else set()  # a replay runs the stored findings' engines
            phases = (Phase.reuse,) if replay else (Phase.generate, Phase.shrink)
            before = self.stats["cases"]
            found, other, stopped = self.run_round(phases)
            self.phase = "search"
            self.shrinking = False
            for exc in found:
                message = self.confirm(exc)
                self.found = merge_known(self.found, {exc.finding.signature: tuple(exc.outcome.case.size_key)})
                self.stats["findings"] += 1
                self.channel.emit(message)
            for exc in other:
                if not isinstance(exc, (Flaky, Unsatisfiable)):  # no finding, no rejected round: a failure
                    raise CampaignAbort(CampaignFailure.of("the search", exc)) from exc
                self.stats["lane_errors"] += 1
                self.channel.emit({"type": "note", "lane": self.task.lane,
                                   "text": f"lane {self.task.lane} round {self.round}: {type(exc).__name__}: "
                                           f"{str(exc).splitlines()[0] if str(exc) else ''}"[:400]})
            if not replay and not found and not stopped and self.stats["cases"] == before:
                self.stats["idle_rounds"] += 1  # nothing ran: every draw rejected, or an error
                if self.stats["idle_rounds"] >= MAX_IDLE_ROUNDS:
                    break
            self.round += 1
        return {"lane": self.task.lane, "rounds": self.round + 1, **self.stats,
                "wall_time_s": time.monotonic() - self.start}


def merge_known(*knowns) -> dict[str, tuple]:
    """Signature -> the smallest size key among ``knowns`` (dicts, or lists of (signature, size))."""
    out: dict[str, tuple] = {}
    for known in knowns:
        for sig, size in (known.items() if isinstance(known, dict) else known):
            size = tuple(size)
            if sig not in out or size < out[sig]:
                out[sig] = size
    return out


def _split(exc: BaseException, flaky: bool = False) -> tuple[list[FuzzFinding], list[BaseException]]:
    """The findings in what Hypothesis raised (one exception or a group of them), and the rest.  A
    finding inside Hypothesis's Flaky group (it did not fail again on replay) is marked ``flaky``."""
    if isinstance(exc, FuzzFinding):
        exc.flaky = flaky
        return [exc], []
    if isinstance(exc, BaseExceptionGroup):
        found, other = [], []
        for e in exc.exceptions:
            f, o = _split(e, flaky or isinstance(exc, Flaky))
            found += f
            other += o
        if isinstance(exc, Flaky):
            other.append(exc)
        return found, other
    return [], [exc]


def run_lane(task: LaneTask, channel) -> dict:
    """Run one lane to its budget; returns its counts (cases, engine runs, findings, ...).  When the
    campaign's own code fails, the lane stops, sends a ``failure`` message and returns the failure's
    line as ``failure`` with the counts so far."""
    import warnings

    from hypothesis.errors import HypothesisDeprecationWarning

    lane = None
    try:
        with warnings.catch_warnings():
            # a Dask worker's own threads draw from the `random` module while a case is drawn; Hypothesis
            # would warn about it on every draw (the strategy itself uses only Hypothesis's draws)
            warnings.filterwarnings("ignore", message="Do not use the `random` module", category=HypothesisDeprecationWarning)
            lane = Lane(task, channel)
            return lane.run()
    except (CampaignAbort, Exception) as exc:  # noqa: BLE001 - the lane's own failure ends the campaign
        failure = CampaignFailure.of("the search lane", exc)
        stats = {"lane": task.lane, "rounds": lane.round + 1 if lane else 0, **(lane.stats if lane else {}),
                 "wall_time_s": time.monotonic() - lane.start if lane else 0.0}
        stats["failure"] = str(failure)
        try:
            channel.emit({"type": "failure", "lane": task.lane, "text": str(failure)})
        except Exception:  # noqa: BLE001 - the lane's result carries it too
            pass
        return stats
