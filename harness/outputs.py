"""Output paths checked before any work starts: a command that would fail to write its results at the
end refuses at the start instead, with one line naming the option and the path, and leaves nothing
behind."""
from __future__ import annotations

import os
from pathlib import Path

from harness.errors import UsageError


def _existing_ancestor(p: Path) -> Path:
    a = p.absolute()
    while not a.exists():
        if a.parent == a:
            break
        a = a.parent
    return a


def _writable_parent(p: Path, option: str) -> None:
    a = _existing_ancestor(p.parent if p.parent != p else p)
    if not a.is_dir():
        raise UsageError(f"{option} {p}: {a} is a file, not a directory")
    if not os.access(a, os.W_OK | os.X_OK):
        raise UsageError(f"{option} {p}: {a} is not writable")


def check_output_dir(path, option: str) -> Path:
    """A directory a command will create or write into: not an existing file, under no file, writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {p}: exists and is not a directory")
    if p.is_dir():
        if not os.access(p, os.W_OK | os.X_OK):
            raise UsageError(f"{option} {p}: is not writable")
        return p
    _writable_parent(p, option)
    return p


def check_output_file(path, option: str) -> Path:
    """A file a command will write (replacing it): not a directory, under no file, writable."""
    p = Path(path)
    if p.is_dir():
        raise UsageError(f"{option} {p}: is a directory")
    if p.exists() and not os.access(p, os.W_OK):
        raise UsageError(f"{option} {p}: is not writable")
    _writable_parent(p, option)
    return p
