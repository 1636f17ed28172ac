"""User-facing errors, defined below every layer so that any layer can raise them.

Each is one line.  The command line prints ``error: <text>`` and exits with code 2 for all of them,
without a traceback and without writing any output file.

* :class:`InputError`: a bad input file or option, ``FILE-OR-OPTION: field: what is wrong``;
* :class:`UsageError`: a bad combination of options or a bad output path, one free-form line.
"""
from __future__ import annotations

import os

# Characters str.splitlines() breaks at: an error is printed as one line whatever text it echoes.
_LINE_BREAKS = {c: f"\\x{c:02x}" if c < 0x100 else f"\\u{c:04x}"
                for c in (*range(0x0a, 0x0e), 0x1c, 0x1d, 0x1e, 0x85, 0x2028, 0x2029)}


def one_line(text) -> str:
    """``text`` with every line-break character written as its escape (``\\x0a``, ``\\u2028``...)."""
    return str(text).translate(_LINE_BREAKS)


def is_file(path) -> bool:
    """Whether ``path`` names a regular file; ``False`` (not an exception) for a name the file system
    refuses, such as one longer than it allows."""
    return os.path.isfile(path)


class InputError(ValueError):
    """``FILE: field: message`` (``file`` may be an option such as ``--engines``; an empty field is
    left out: ``--engines: message``)."""

    def __init__(self, file, field_name: str, message: str):
        self.file = one_line(file)
        self.field = one_line(field_name)
        self.message = one_line(message)
        file, field_name, message = self.file, self.field, self.message
        super().__init__(f"{self.file}: {field_name}: {message}" if field_name else f"{self.file}: {message}")


class UsageError(Exception):
    """A one-line user-facing error that names its option or path itself."""

    def __str__(self) -> str:
        return one_line(super().__str__())


def did_you_mean(word: str, known) -> str:
    """`` (did you mean 'x'?)`` for the closest known word, or an empty string."""
    import difflib

    close = difflib.get_close_matches(str(word), [str(k) for k in known], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


class ScenarioError(InputError):
    """A bad scenario file: ``FILE: field: what is wrong``."""
