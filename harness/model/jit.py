"""Numba compilation for the model layer and the adapters: ``njit`` with an on-disk cache that is always usable and never stale.

* Where: Numba's own place (``__pycache__`` beside the module) when that directory is writable, or
  the directory ``NUMBA_CACHE_DIR`` names when it is set; otherwise (a read-only install) a per-user
  directory, ``$XDG_CACHE_HOME/msr-harness/numba`` (``~/.cache/...``), then one under the system
  temporary directory.  With no writable place at all the functions compile in every process
  (Numba itself would refuse to import the module: "no locator available").
* Freshness: Numba keys a cached function by the content of its own source file only, so a compiled
  function that calls compiled functions of *another* file would keep running their old code after
  that file changes.  ``depends`` names those files' modules: their contents are added to the
  function's source stamp, so any change to them recompiles it.

The cache for one module is chosen when its functions are decorated (at import).  ``adapters.jit``
is this same module under the adapters' name.
"""
from __future__ import annotations

import hashlib
import inspect
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numba

APP_DIR = ("msr-harness", "numba")


def _writable(directory: Path) -> bool:
    """Whether files can be created in ``directory`` (created if missing), as Numba itself checks."""
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=directory).close()
        return True
    except OSError:
        return False


def user_cache_candidates() -> list[Path]:
    """Per-user cache directories, in order of preference."""
    out = []
    base = os.environ.get("XDG_CACHE_HOME") or (os.path.join(os.path.expanduser("~"), ".cache") if os.path.expanduser("~") != "~" else "")
    if base:
        out.append(Path(base).joinpath(*APP_DIR))
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    out.append(Path(tempfile.gettempdir()) / f"{APP_DIR[0]}-{APP_DIR[1]}-{uid}")
    return out


_chosen: dict = {}


def cache_directory(module_file: str) -> str | None | bool:
    """The cache directory for a module's compiled functions: None for Numba's default (the
    module's ``__pycache__`` is writable, or ``NUMBA_CACHE_DIR`` is set), a path otherwise, False
    when nothing is writable (no cache)."""
    folder = Path(module_file).resolve().parent
    if folder in _chosen:
        return _chosen[folder]
    if numba.config.CACHE_DIR or _writable(folder / "__pycache__"):
        choice = None
    else:
        choice = next((str(d) for d in user_cache_candidates() if _writable(d)), False)
    _chosen[folder] = choice
    return choice


@contextmanager
def _numba_cache_dir(directory: str | None):
    """Numba's cache directory set to ``directory`` while functions are decorated (Numba fixes a
    function's cache location when it is decorated); the process setting is restored afterwards."""
    if directory is None:
        yield
        return
    before = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = directory
    try:
        yield
    finally:
        numba.config.CACHE_DIR = before


def _file_digest(module) -> bytes:
    return hashlib.sha256(Path(inspect.getfile(module)).read_bytes()).digest()


def _add_dependencies(dispatcher, depends) -> bool:
    """Add the dependency files' contents to the function's cache stamp; False if this Numba's
    cache object does not have the expected layout (the caller then compiles without a cache)."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is None or not hasattr(cache_file, "_source_stamp"):
        return False
    cache_file._source_stamp = (cache_file._source_stamp, tuple(_file_digest(m) for m in depends))
    return True


def njit(func=None, *, depends=(), **options):
    """``numba.njit(cache=True, **options)`` with the cache placed and stamped as the module
    docstring says; ``depends``: modules whose compiled functions ``func`` calls."""

    def decorate(f):
        directory = cache_directory(inspect.getfile(f))
        if directory is False:
            return numba.njit(cache=False, **options)(f)
        with _numba_cache_dir(directory):
            dispatcher = numba.njit(cache=True, **options)(f)
        if depends and not _add_dependencies(dispatcher, depends):
            return numba.njit(cache=False, **options)(f)
        return dispatcher

    return decorate if func is None else decorate(func)


def cfunc(func, signature, depends=()):
    """``numba.cfunc(signature, cache=True)(func)``, a C callback, with the cache placed and stamped
    as the module docstring says (compiled here, or loaded from the cache); ``depends`` as for
    :func:`njit`.  Numba keys a cached closure by the values of its free variables too, so one
    closure compiled for several values keeps one cached function each."""
    from numba.core import sigutils
    from numba.core.ccallback import CFunc

    sig = sigutils.normalize_signature(signature)
    directory = cache_directory(inspect.getfile(func))
    result = CFunc(func, sig, locals={}, options={})
    if directory is not False:
        with _numba_cache_dir(directory):
            result.enable_caching()
        if depends and not _add_dependencies(result, depends):
            result = CFunc(func, sig, locals={}, options={})
    result.compile()
    return result
