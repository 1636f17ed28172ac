"""User-facing errors, defined below every layer so that any layer can raise them.

Each is one line.  The command line prints ``error: <text>`` and exits with code 2 for all of them,
without a traceback and without writing any output file.

* :class:`InputError`: a bad input file or option, ``FILE-OR-OPTION: field: what is wrong``;
* :class:`UsageError`: a bad combination of options or a bad output path, one free-form line.
"""
from __future__ import annotations


class InputError(ValueError):
    """``FILE: field: message`` (``file`` may be an option such as ``--engines``; an empty field is
    left out: ``--engines: message``)."""

    def __init__(self, file, field_name: str, message: str):
        self.file = str(file)
        self.field = field_name
        self.message = message
        super().__init__(f"{self.file}: {field_name}: {message}" if field_name else f"{self.file}: {message}")


class UsageError(Exception):
    """A one-line user-facing error that names its option or path itself."""


def did_you_mean(word: str, known) -> str:
    """`` (did you mean 'x'?)`` for the closest known word, or an empty string."""
    import difflib

    close = difflib.get_close_matches(str(word), [str(k) for k in known], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class ScenarioError(InputError):
    """A bad scenario file: ``FILE: field: what is wrong``."""
