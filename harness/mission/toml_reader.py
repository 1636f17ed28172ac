"""Typed access to a parsed TOML table, reporting every problem as ``FILE: dotted.field: what``.

:class:`TomlReader` wraps one table (a dict from :mod:`tomllib`) with the dotted name of its place in
the file (``stages[1].events[0]``).  Each table reader first declares the keys it knows
(:meth:`TomlReader.check_keys`: an unknown key is named, with the closest known one, before any
missing required field is reported), then reads typed values: numbers (finite, optionally within a
range), integers, strings, vectors, inertia matrices, sub-tables and arrays of tables.  Values shown
in messages are shortened (:func:`show`) and keys are quoted where they are not plain words
(:func:`key_text`), so a message is always one line.
"""
from __future__ import annotations

import json
import math
import re
import reprlib
import tomllib

import numpy as np

from harness.errors import ScenarioError, did_you_mean
from harness.mission.limits import MAX_SCENARIO_BYTES

_PLAIN_KEY = re.compile(r"[A-Za-z0-9_+-]+")
# a module joint name: ASCII m followed by an ASCII number without leading zeros
_INDEXED = re.compile(r"(.*?)((?:\[[0-9]+\])*)", re.DOTALL)
_MODULE_KEY = re.compile(r"m([1-9][0-9]{0,8})")

_repr = reprlib.Repr()
_repr.maxlevel = 3
_repr.maxlist = _repr.maxtuple = 6
_repr.maxdict = 4
_repr.maxstring = 60
_repr.maxother = 60
_repr.maxlong = 30


def show(value) -> str:
    """A short one-line repr of a parsed TOML value (nested, long and huge values abbreviated)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**30:
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    try:
        text = _repr.repr(value)
    except (RecursionError, ValueError):
        return f"a {type(value).__name__}"
    return "".join(ch if ch.isprintable() else f"\\u{ord(ch):04x}" for ch in text)


def key_text(key) -> str:
    """A key as it appears in a dotted field name: plain words as they are, others quoted (TOML-like)."""
    key = str(key)
    if _PLAIN_KEY.fullmatch(key):
        return key
    if len(key) > 60:
        key = key[:57] + "..."
    quoted = json.dumps(key, ensure_ascii=False)
    return "".join(ch if ch.isprintable() else f"\\u{ord(ch):04x}" for ch in quoted)


def module_key(key) -> int | None:
    """The module number of a joint name ``m<k>`` (ASCII digits, no leading zero), else None."""
    m = _MODULE_KEY.fullmatch(key) if isinstance(key, str) else None
    return int(m.group(1)) if m else None


def load_toml(raw_bytes: bytes, path) -> dict:
    """The parsed document of a scenario's bytes; malformed, oversized or too deeply nested text is
    a one-line :class:`ScenarioError` (field ``toml``)."""
    if len(raw_bytes) > MAX_SCENARIO_BYTES:
        raise ScenarioError(path, "file", f"{len(raw_bytes)} bytes is larger than the {MAX_SCENARIO_BYTES} "
                                          "bytes a scenario file may have")
    try:
        text = raw_bytes.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(path, "toml", f"not UTF-8 text: byte {exc.start} is {raw_bytes[exc.start]:#04x}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(path, "toml", f"malformed TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(path, "toml", "malformed TOML: arrays or inline tables nested too deeply") from None
    except ValueError as exc:
        if "integer string conversion" in str(exc):
            raise ScenarioError(path, "toml", "malformed TOML: an integer of more than 4300 digits") from None
        raise ScenarioError(path, "toml", f"malformed TOML: {str(exc).splitlines()[0]}") from None


class TomlReader:
    """One table of a scenario, read with types; ``prefix`` is its dotted place in the file."""

    def __init__(self, file, table: dict, prefix: str = ""):
        self.file = file
        self.table = table
        self.prefix = prefix

    # -- names and failures
    def name(self, key) -> str:
        """The dotted field name of ``key`` in this table (``key`` may end in indices: ``docks[2]``)."""
        base, index = _INDEXED.fullmatch(str(key)).groups()
        if not base:
            return f"{self.prefix}{index}"
        k = key_text(base) + index
        return f"{self.prefix}.{k}" if self.prefix else k

    def fail(self, key, message: str):
        raise ScenarioError(self.file, self.name(key), message)

    def has(self, key: str) -> bool:
        return key in self.table

    def check_keys(self, known, accept=None, expected: str = ""):
        """Name the first key that is neither in ``known`` nor accepted by ``accept(key)``, with the
        closest known key, or else ``expected`` (a short description of the accepted keys) or the
        list of known keys."""
        for key in self.table:
            if key in known or (accept is not None and accept(key)):
                continue
            hint = did_you_mean(key, known)
            if not hint:
                hint = f" (expected {expected})" if expected else f" (fields: {', '.join(known)})"
            self.fail(key, f"unknown field{hint}")

    # -- raw access
    def get(self, key: str, default=None, required: bool = False, what: str = ""):
        if key not in self.table:
            if required:
                self.fail(key, "missing required field" + (f" ({what})" if what else ""))
            return default
        return self.table[key]

    # -- typed access
    def number(self, key: str, default=None, required: bool = False, positive: bool = False,
               nonnegative: bool = False, bounds=None, unit: str = "") -> float | None:
        """A finite float; ``bounds`` = (lo, hi) inclusive, printed with ``unit`` when violated."""
        v = self.get(key, default, required)
        if v is None:
            return None
        return self.as_number(key, v, positive, nonnegative, bounds, unit)

    def as_number(self, key, v, positive=False, nonnegative=False, bounds=None, unit: str = "") -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(key, f"expected a number, got {show(v)}")
        try:
            x = float(v)
        except OverflowError:
            x = math.copysign(math.inf, v)
        u = f" {unit}" if unit else ""
        if not math.isfinite(x):
            if bounds is not None:
                self.fail(key, f"must be finite, in {bounds[0]:g} .. {bounds[1]:g}{u}, got {show(v)}")
            self.fail(key, f"must be finite, got {show(v)}")
        in_range = f" (in {bounds[0]:g} .. {bounds[1]:g}{u})" if bounds is not None else ""
        if (positive or (bounds is not None and bounds[0] > 0)) and not x > 0:
            self.fail(key, f"must be positive{in_range}, got {x:g}")
        if nonnegative and x < 0:
            self.fail(key, f"must not be negative, got {x:g}")
        if bounds is not None and not bounds[0] <= x <= bounds[1]:
            self.fail(key, f"must lie in {bounds[0]:g} .. {bounds[1]:g}{u}, got {x:g}")
        return x

    def integer(self, key: str, default=None, required: bool = False, bounds=None, what: str = "") -> int | None:
        v = self.get(key, default, required)
        if v is None:
            return None
        desc = what or "an integer"
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(key, f"expected {desc}, got {show(v)}")
        if bounds is not None and not bounds[0] <= v <= bounds[1]:
            self.fail(key, f"expected {desc} in {bounds[0]} .. {bounds[1]}, got {show(v)}")
        return v

    def string(self, key: str, default=None, required: bool = False) -> str | None:
        v = self.get(key, default, required)
        if v is None:
            return None
        if not isinstance(v, str):
            self.fail(key, f"expected a string, got {show(v)}")
        return v

    def label(self, key: str, default=None, max_chars: int = 200) -> str | None:
        """A one-line printable string of at most ``max_chars`` characters."""
        v = self.string(key, default)
        if v is None:
            return None
        if len(v) > max_chars:
            self.fail(key, f"longer than {max_chars} characters ({len(v)})")
        bad = next((ch for ch in v if not ch.isprintable()), None)
        if bad is not None:
            self.fail(key, f"contains the control character U+{ord(bad):04X}: expected one line of printable text")
        return v

    def vector(self, key: str, default=None, required: bool = False, length: int = 3, bound: float | None = None,
               unit: str = "") -> np.ndarray | None:
        """A list of ``length`` finite numbers, each within ``[-bound, bound]`` when given."""
        v = self.get(key, default, required)
        if v is None:
            return None
        if not isinstance(v, list) or len(v) != length:
            self.fail(key, f"expected a list of {length} numbers, got {show(v)}")
        out = []
        for i, x in enumerate(v):
            bounds = None if bound is None else (-bound, bound)
            out.append(self.as_number(f"{key}[{i}]", x, bounds=bounds, unit=unit))
        return np.array(out)

    def inertia(self, key: str, max_abs: float) -> np.ndarray | None:
        """A symmetric positive-definite 3x3 inertia matrix (kg m^2) whose principal moments satisfy
        the triangle inequality (a rigid body's), entries at most ``max_abs`` in magnitude."""
        v = self.get(key)
        if v is None:
            return None
        if not isinstance(v, list) or len(v) != 3 or not all(isinstance(r, list) and len(r) == 3 for r in v):
            self.fail(key, f"expected a 3x3 matrix (three rows of three numbers), got {show(v)}")
        M = np.array([[self.as_number(f"{key}[{i}][{j}]", x, bounds=(-max_abs, max_abs), unit="kg m^2")
                       for j, x in enumerate(row)] for i, row in enumerate(v)])
        scale = np.abs(M).max()
        if not np.allclose(M, M.T, rtol=0, atol=1e-12 * max(1.0, scale)):
            self.fail(key, "inertia must be symmetric")
        moments = np.linalg.eigvalsh(0.5 * (M + M.T))
        if moments.min() <= 0:
            listed = ", ".join(f"{m:.6g}" for m in moments)
            self.fail(key, f"inertia must be positive definite (principal moments {listed} kg m^2)")
        if moments[0] + moments[1] < moments[2] * (1 - 1e-9):
            self.fail(key, f"principal moments {moments[0]:.6g}, {moments[1]:.6g}, {moments[2]:.6g} kg m^2 violate the "
                           "triangle inequality I1 + I2 >= I3 of a rigid body")
        return M

    def sub(self, key: str, required: bool = False, what: str = "") -> TomlReader:
        """The sub-table ``key`` (empty when absent and not required)."""
        v = self.get(key, None, required, what)
        if v is None:
            v = {}
        if not isinstance(v, dict):
            self.fail(key, f"expected a table, got {show(v)}")
        return TomlReader(self.file, v, self.name(key))

    def table_list(self, key: str, required: bool = False, max_items: int | None = None, nonempty: bool = False,
                   what: str = "tables") -> list[TomlReader]:
        """The array of tables ``key`` as readers named ``key[i]``."""
        v = self.get(key, None, required)
        if v is None:
            v = []
        if not isinstance(v, list):
            self.fail(key, f"expected an array of {what}, got {show(v)}")
        if nonempty and not v:
            self.fail(key, f"expected a non-empty array of {what}")
        if max_items is not None and len(v) > max_items:
            self.fail(key, f"{len(v)} entries; at most {max_items} are allowed")
        out = []
        for i, item in enumerate(v):
            if not isinstance(item, dict):
                self.fail(f"{key}[{i}]", f"expected a table, got {show(item)}")
            out.append(TomlReader(self.file, item, f"{self.name(key)}[{i}]"))
        return out
