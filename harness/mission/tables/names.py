"""Names inside a scenario: module joint keys ``m<k>`` and docking ports.

A module is named ``m<k>`` with ``k`` in ASCII digits without a leading zero (``m3``; not ``m03``,
``m３`` or ``m³``, which Python's ``str.isdigit`` would accept).  A port is ``platform.<port>`` or
``m<k>.<active|passive>.<face>`` (:func:`harness.model.topology.parse_port`).
"""
from __future__ import annotations

import unicodedata

from harness.mission.toml_reader import TomlReader, module_key, show
from harness.model.topology import PLATFORM, Port, parse_port


def ascii_hint(key: str) -> str:
    """`` (did you mean 'm3'?)`` for a key that is a module joint name once its Unicode digits are
    read as ASCII (``m３``, ``m³``), else an empty string."""
    folded = unicodedata.normalize("NFKC", key)
    return f" (did you mean {folded!r}?)" if folded != key and module_key(folded) is not None else ""


def module_of_key(r: TomlReader, key, module_ids, where: str = "") -> int:
    """The module a key ``m<k>`` of table ``r`` names; an unknown or malformed name fails there."""
    m = module_key(key)
    if m is None:
        r.fail(key, f"expected a module joint name m<k> (k in ASCII digits){ascii_hint(str(key))}")
    if m not in module_ids:
        r.fail(key, f"unknown module {m} (modules are 1..{max(module_ids)}){where}")
    return m


def read_port(r: TomlReader, key: str, module_ids, platform_ports) -> Port:
    """The port string ``r[key]``, checked against the modules and the platform's ports."""
    text = r.get(key, required=True)
    if not isinstance(text, str):
        r.fail(key, f"expected a port string (m<k>.<active|passive>.<face> or platform.<port>), got {show(text)}")
    head = text.split(".", 1)[0]
    if head != PLATFORM and module_key(head) is None:
        r.fail(key, f"malformed port {show(text)} (expected m<k>.<active|passive>.<face> or platform.<port>, "
                    f"k in ASCII digits){ascii_hint(head)}")
    try:
        return parse_port(text, module_ids, platform_ports)
    except ValueError as exc:
        r.fail(key, str(exc))
