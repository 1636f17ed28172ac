"""Events of a stage (``events = [{ action = ..., ... }]``), applied in order at the stage start:

* ``dock``: ``a`` and ``b`` are ports (``platform.<port>`` first when docking to the platform); the
  faces must be adjacent and opposed on the lattice at that moment;
* ``undock``: ``a`` and ``b`` are two docked ports;
* ``stow``: ``module`` is locked (its joint becomes rigid, as in the platform's cabin);
* ``release``: ``module`` is unlocked (its joint moves again).
"""
from __future__ import annotations

from dataclasses import dataclass

from harness.errors import did_you_mean
from harness.mission.limits import MAX_EVENTS_PER_STAGE
from harness.mission.tables.names import read_port
from harness.mission.toml_reader import TomlReader, show
from harness.model.topology import Port

EVENT_FIELDS = ("action", "a", "b", "module")
#: action -> the fields it takes besides ``action``
ACTIONS = {"dock": ("a", "b"), "undock": ("a", "b"), "stow": ("module",), "release": ("module",)}


@dataclass(frozen=True)
class Event:
    action: str  # dock | undock | stow | release
    a: Port | None = None
    b: Port | None = None
    module: int | None = None

    def __str__(self) -> str:
        if self.action in ("dock", "undock"):
            return f"{self.action} {self.a} <-> {self.b}"
        return f"{self.action} m{self.module}"


def read_event(er: TomlReader, module_ids, platform_ports) -> Event:
    er.check_keys(EVENT_FIELDS)
    action = er.get("action", required=True, what=f"one of {', '.join(ACTIONS)}")
    if not isinstance(action, str) or action not in ACTIONS:
        hint = did_you_mean(action, ACTIONS) if isinstance(action, str) else ""
        er.fail("action", f"unknown action {show(action)}{hint} (actions: {', '.join(ACTIONS)})")
    takes = ACTIONS[action]
    for key in er.table:
        if key != "action" and key not in takes:
            er.fail(key, f"not a field of a {action!r} event ({action} takes {' and '.join(takes)})")
    if action in ("dock", "undock"):
        return Event(action, read_port(er, "a", module_ids, platform_ports), read_port(er, "b", module_ids, platform_ports))
    m = er.get("module", required=True, what="the module number")
    if isinstance(m, bool) or not isinstance(m, int) or m not in module_ids:
        er.fail("module", f"unknown module {show(m)} (modules are 1..{max(module_ids)})")
    return Event(action, module=m)


def read_events(sr: TomlReader, module_ids, platform_ports) -> tuple[Event, ...]:
    readers = sr.table_list("events", max_items=MAX_EVENTS_PER_STAGE, what="event tables")
    return tuple(read_event(er, module_ids, platform_ports) for er in readers)
