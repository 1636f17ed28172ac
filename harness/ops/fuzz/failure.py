"""A campaign whose own code failed: the campaign is void, never an all-clear.

What fuzzing looks for is what the engines and the harness under test do with a generated mission
(:mod:`harness.ops.fuzz.classify`).  The campaign's own machinery is not under test: the mission
generator, the classifier, the search lanes, the driver that writes the output directory, the
report.  When one of those fails, no case after it can be trusted and the campaign ends with a
:class:`CampaignFailure`, one line ``fuzz: <what> failed: <Type>: <message>``.  The command prints
it as ``error: ...`` on stderr and exits with code 1; ``fuzz.csv``, ``fuzz.json`` and
``index.html`` record that the campaign failed.

Inside a Hypothesis round the failure travels as a :class:`CampaignAbort`, a ``BaseException``:
Hypothesis neither shrinks nor retries it, so the round ends at once.
"""
from __future__ import annotations

from harness.errors import one_line

MAX_CHARS = 500


class CampaignFailure(Exception):
    """The campaign's own code failed (or it generated no case): one line starting ``fuzz:``."""

    def __init__(self, text: str):
        super().__init__(one_line(text)[:MAX_CHARS])

    @classmethod
    def of(cls, part: str, exc: BaseException) -> "CampaignFailure":
        """``fuzz: <part> failed: <Type>: <message>`` for ``exc`` (a failure already is one)."""
        if isinstance(exc, CampaignFailure):
            return exc
        if isinstance(exc, CampaignAbort):
            return exc.failure
        text = str(exc)
        failure = cls(f"fuzz: {part} failed: {type(exc).__name__}" + (f": {text}" if text else ""))
        failure.__cause__ = exc
        return failure


class CampaignAbort(BaseException):
    """Carries a :class:`CampaignFailure` out of a Hypothesis round and out of a search lane."""

    def __init__(self, failure: CampaignFailure):
        super().__init__(str(failure))
        self.failure = failure
