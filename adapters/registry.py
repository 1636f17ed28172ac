"""Engines by name, and the one grammar of engine specs that run, bench, nightly and sweep read.

Spec grammar (one engine)::

    name                                   a registered engine: ``pinocchio``
    name:key=value[,key=value...]          with options: ``rw:kernel=numpy``, ``drake:plant=discrete,accuracy=1e-6``
    label=package.module:Class[:key=value,...]   a third-party :class:`adapters.base.Engine` subclass, run as ``label``

A list is comma separated (``reference,rw:kernel=numpy,pinocchio``); a ``key=value`` item without a
colon continues the options of the engine before it.  ``core`` and ``all`` name sets: ``core`` the
six engines installed with the package, ``all`` those plus every installed optional engine.

Everything is checked before any work starts: an unknown engine or option is refused with the known
names and a "did you mean", an explicitly named engine that is not installed, an empty list and a
duplicate are refused; each as one :class:`harness.errors.InputError` line.  Engine classes are
imported lazily, so a missing engine never hides the others.
"""
from __future__ import annotations

import importlib
import importlib.util
import inspect
from dataclasses import dataclass

from adapters.base import Engine, EngineError, close_quietly, failure_message
from harness.errors import InputError, did_you_mean

# name -> "module:Class"
ENGINES: dict[str, str] = {
    "reference": "adapters.reference:ReferenceEngine",
    "rw": "adapters.rw.adapter:RWEngine",
    "pinocchio": "adapters.pinocchio:PinocchioEngine",
    "dart": "adapters.dart:DartEngine",
    "pybullet": "adapters.pybullet:PyBulletEngine",
    "exudyn": "adapters.exudyn:ExudynEngine",
    "mujoco": "adapters.mujoco:MujocoEngine",
    "drake": "adapters.drake:DrakeEngine",
}
#: the library each registered engine needs (checked without importing it, so that checking an engine
#: list stays cheap; the adapter itself is imported when the engine runs or when options are checked)
LIBRARIES = {"reference": "scipy", "rw": "numba", "pinocchio": "pinocchio", "dart": "dartpy", "pybullet": "pybullet",
             "exudyn": "exudyn", "mujoco": "mujoco", "drake": "pydrake"}
#: relative wall time of each engine on the paper mission (seconds, `msr-harness bench`'s mission
#: split on 2 cores, docs/benchmarks.md), used only to start the slowest engines first when several
#: run at a time; an engine not listed counts as 1 s
COST_HINTS = {"reference": 1.0, "rw": 0.6, "pinocchio": 1.8, "dart": 2.3, "pybullet": 5.0, "exudyn": 8.2,
              "mujoco": 3.6, "drake": 36.0}
#: each registered engine's ``nominal_order`` with its default options (known without importing its
#: library; tests/test_engine_specs.py checks it against the classes)
NOMINAL_ORDERS = {"reference": 8, "rw": 4, "pinocchio": 4, "dart": 1, "pybullet": 1, "exudyn": 4, "mujoco": 4,
                  "drake": 3}
CORE_ENGINES = ("reference", "rw", "pinocchio", "dart", "pybullet", "exudyn")
EXTRA_ENGINES = ("mujoco", "drake")
INSTALL_EXTRA = "pip install 'msr-harness[extra-engines]'"
REFERENCE = "reference"


def first_order_engines() -> tuple[str, ...]:
    """The registered engines whose integrator is first order (:data:`NOMINAL_ORDERS`)."""
    return tuple(name for name in ENGINES if NOMINAL_ORDERS.get(name) == 1)


def _value(text: str):
    """An option value: int, float, true/false, or the text itself."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


@dataclass(frozen=True)
class EngineSpec:
    """One engine of a run: its name (or third-party label), options and, for a third-party engine,
    the ``module:Class`` it is loaded from."""

    name: str
    options: tuple = ()  # ((key, value), ...) in the order given
    target: str | None = None
    alias: str | None = None  # the label, when options were added from a configuration

    @property
    def options_text(self) -> str:
        return ",".join(f"{k}={v}" for k, v in self.options)

    @property
    def label(self) -> str:
        """The engine's name in every output: ``rw`` or ``rw:kernel=numpy`` (the options written in
        the spec; options added from a configuration's ``engine_options`` keep the spec's label)."""
        return self.alias or (self.name + (":" + self.options_text if self.options else ""))

    @property
    def cost_hint(self) -> float:
        """The engine's :data:`COST_HINTS` entry (1 for an engine not listed)."""
        return float(COST_HINTS.get(self.name, 1.0)) if self.target is None else 1.0

    @property
    def kwargs(self) -> dict:
        return dict(self.options)

    def __str__(self) -> str:
        """The spec's text (re-parsed by an isolated child): name, target and every option."""
        if self.target:
            return f"{self.name}={self.target}" + (":" + self.options_text if self.options else "")
        return self.name + (":" + self.options_text if self.options else "")

    def engine_class(self) -> type[Engine]:
        """The engine class (imported now); EngineError if it cannot be imported or is not installed."""
        return _load(self.name, self.target or ENGINES.get(self.name))

    def make(self, dt: float) -> Engine:
        return self.engine_class()(dt=dt, **self.kwargs)


def _load(name: str, target: str | None) -> type[Engine]:
    if target is None:
        raise EngineError(f"unknown engine {name!r} (known: {', '.join(ENGINES)}){did_you_mean(name, ENGINES)}")
    module, _, cls_name = target.partition(":")
    try:
        cls = getattr(importlib.import_module(module), cls_name)
    except ImportError as exc:
        raise EngineError(f"engine {name} is not available: {exc}") from None
    except AttributeError:
        raise EngineError(f"engine {name}: module {module} has no class {cls_name}") from None
    if not (isinstance(cls, type) and issubclass(cls, Engine)):
        raise EngineError(f"engine {name}: {target} is not an adapters.base.Engine subclass")
    if not cls.available():
        raise EngineError(f"engine {name} is not installed ({INSTALL_EXTRA})")
    return cls


def engine_class(name: str) -> type[Engine]:
    """The class of a registered engine (EngineError if unknown, not importable or not installed)."""
    return _load(name, ENGINES.get(name))


def is_available(name: str) -> bool:
    """Whether a registered engine's library is installed (found without importing it)."""
    library = LIBRARIES.get(name)
    if library is not None:
        return importlib.util.find_spec(library) is not None
    try:
        engine_class(name)
        return True
    except EngineError:
        return False


def option_names(cls: type[Engine]) -> tuple[str, ...]:
    """The options an engine class takes: its ``__init__`` keyword parameters besides ``dt``, and
    those it lists in ``extra_options``."""
    params = inspect.signature(cls.__init__).parameters.values()
    named = [p.name for p in params if p.name not in ("self", "dt") and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return tuple(named) + tuple(getattr(cls, "extra_options", ()))


def parse_spec(text: str, where: str = "--engines", field: str = "") -> EngineSpec:
    """One engine spec (grammar above); InputError(where, field, ...) when malformed."""
    text = text.strip()
    if not text:
        raise InputError(where, field, "empty engine name")
    head, sep, rest = text.partition(":")
    target = None
    if "=" in head:  # label=module:Class[:options]
        label, _, module = head.partition("=")
        cls_name, _, rest = rest.partition(":")
        label, module, cls_name = label.strip(), module.strip(), cls_name.strip()
        if not label or not module or not cls_name or not sep:
            raise InputError(where, field, f"{text!r}: expected label=package.module:Class")
        name, target = label, f"{module}:{cls_name}"
    else:
        name = head.strip()
        if not name.replace("_", "").replace("-", "").isalnum() or not name.isascii():
            raise InputError(where, field, f"{text!r}: expected an engine name, name:key=value or label=module:Class")
    options = []
    if rest.strip():
        for item in rest.split(","):
            key, eq, value = item.partition("=")
            if not eq or not key.strip():
                raise InputError(where, field, f"{text!r}: engine option {item!r}: expected key=value")
            options.append((key.strip(), _value(value.strip())))
    elif sep and target is None:
        raise InputError(where, field, f"{text!r}: expected options after ':' (name:key=value)")
    return EngineSpec(name, tuple(options), target)


def split_list(text: str) -> list[str]:
    """Split a comma list of specs; ``key=value`` items without a colon continue the previous spec."""
    items: list[str] = []
    for raw in text.split(","):
        item = raw.strip()
        continues = items and ":" not in item and "=" in item and ":" in items[-1]
        if continues:
            items[-1] += "," + item
        else:
            items.append(item)
    return items


def check_spec(spec: EngineSpec, where: str = "--engines", field: str = "") -> None:
    """The engine known, installed and its options known, or InputError.  A registered engine
    without options is checked without importing its adapter."""
    if spec.target is None and spec.name not in ENGINES:
        raise InputError(where, field, f"unknown engine {spec.name!r} (known: {', '.join(ENGINES)})"
                                       f"{did_you_mean(spec.name, ENGINES)}")
    if spec.target is None and not spec.options and spec.name in LIBRARIES:
        if not is_available(spec.name):
            raise InputError(where, field, f"engine {spec.name} is not installed ({INSTALL_EXTRA})")
        return
    try:
        cls = spec.engine_class()
    except EngineError as exc:
        raise InputError(where, field, str(exc)) from None
    known = option_names(cls)
    for key, _ in spec.options:
        if key not in known:
            raise InputError(where, field, f"unknown option {key!r} of engine {spec.name} (options: "
                                           f"{', '.join(known) or 'none'}){did_you_mean(key, known)}")
    if spec.options:  # the values too: the engine's constructor checks them (it loads nothing)
        engine = None
        try:
            engine = cls(dt=1e-3, **spec.kwargs)
        except (EngineError, TypeError, ValueError) as exc:
            raise InputError(where, field, f"engine {spec.label}: {failure_message(exc)}") from None
        finally:
            if engine is not None:
                close_quietly(engine)


def parse_engine_list(spec, where: str = "--engines", with_reference: bool = False,
                      field: str = "") -> tuple[list[EngineSpec], list[str]]:
    """Engine specs from a list text (``core``, ``all`` or a comma list) or a list of spec texts or
    EngineSpec objects; every spec checked (:func:`check_spec`).  Returns (specs, notes); the
    reference first when present (errors versus the reference need it first); ``with_reference``
    adds it when missing."""
    notes: list[str] = []
    if spec is None:
        spec = "core"
    if isinstance(spec, str) and not spec.strip():
        raise InputError(where, field, "no engine given (a comma list of engines, 'core' or 'all')")
    if isinstance(spec, str):
        if spec.strip() in ("core", "all"):
            names = list(CORE_ENGINES)
            if spec.strip() == "all":
                for extra in EXTRA_ENGINES:
                    if is_available(extra):
                        names.append(extra)
                    else:
                        notes.append(f"{extra} is not installed ({INSTALL_EXTRA})")
            items: list = names
        else:
            items = split_list(spec)
    else:
        items = list(spec)
    specs = [s if isinstance(s, EngineSpec) else parse_spec(str(s), where, field) for s in items]
    if not specs:
        raise InputError(where, field, "no engine given")
    seen = set()
    for s in specs:
        if s.label in seen:
            raise InputError(where, field, f"engine {s.label!r} given twice")
        seen.add(s.label)
        check_spec(s, where, field)
    if with_reference and REFERENCE not in {s.label for s in specs}:
        specs.insert(0, EngineSpec(REFERENCE))
        notes.append("reference added: every error is measured against it")
    specs.sort(key=lambda s: s.label != REFERENCE)
    return specs, notes


def with_options(specs: list[EngineSpec], engine_options: dict | None, where: str = "engine_options",
                 field: str = "") -> list[EngineSpec]:
    """Specs with per-engine options from a mapping (label or name -> {key: value}) added, each
    checked; options written in a spec itself win."""
    if not engine_options:
        return specs
    out = []
    for s in specs:
        extra = engine_options.get(s.label, engine_options.get(s.name, {}))
        given = dict(s.options)
        merged = EngineSpec(s.name, tuple((k, v) for k, v in extra.items() if k not in given) + s.options, s.target,
                            s.label)
        if extra:
            check_spec(merged, where, field)
        out.append(merged if extra else s)
    return out
