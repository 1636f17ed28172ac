"""The project uses its dependencies through their public APIs only.

Every module of ``harness/``, ``adapters/`` and ``reports/`` is parsed; an import of a dependency's
private or internal module (a dotted name with a part ``internal`` or starting with ``_``), a
private name imported from a dependency, or a private attribute read from an imported dependency
module (``np._core``, ``hypothesis.internal``) fails the test, naming file and line.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OWN = {"harness", "adapters", "reports", "scenarios", "tests"} | set(sys.stdlib_module_names)
SCANNED = ("harness", "adapters", "reports")


def _private(part: str) -> bool:
    return part == "internal" or (part.startswith("_") and not (part.startswith("__") and part.endswith("__")))


def private_uses(source: str, filename: str = "<string>") -> list[str]:
    """``file:line: what`` for every use of a dependency's private API in ``source``."""
    tree = ast.parse(source, filename)
    found, modules = [], {}  # local name -> dotted module it is bound to (third-party only)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                if parts[0] in OWN:
                    continue
                if any(map(_private, parts)):
                    found.append(f"{filename}:{node.lineno}: import {a.name}")
                modules[a.asname or parts[0]] = a.name if a.asname else parts[0]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            parts = node.module.split(".")
            if parts[0] in OWN or parts[0] == "__future__":
                continue
            if any(map(_private, parts)):
                found.append(f"{filename}:{node.lineno}: from {node.module} import ...")
            for a in node.names:
                if _private(a.name):
                    found.append(f"{filename}:{node.lineno}: from {node.module} import {a.name}")
                else:
                    modules[a.asname or a.name] = f"{node.module}.{a.name}"
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id in modules and base.id != "self":
                found.append(f"{filename}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_the_checker_finds_private_uses():
    src = ("import hypothesis.internal.conjecture.engine as e\n"
           "from numpy._core import multiarray\n"
           "from scipy.linalg import _flapack\n"
           "import hypothesis\n"
           "hypothesis.internal.conjecture.engine.MAX_SHRINKING_SECONDS = 1\n"
           "import numpy as np\nx = np._core\n"
           "from harness.model import _own_private\n"
           "print(np.__version__, np.linalg.solve)\n")
    found = private_uses(src, "x.py")
    assert {f.split(": ", 1)[1] for f in found} == {
        "import hypothesis.internal.conjecture.engine",
        "from numpy._core import ...",
        "from scipy.linalg import _flapack",
        "hypothesis.internal",
        "np._core",
    }
    assert all(f.startswith("x.py:") for f in found)
    # the standard library's documented underscore names (os._exit, sys._getframe) are not a dependency's
    assert private_uses("import os\nos._exit(0)\n") == []


def test_no_private_api_of_a_dependency_is_used():
    found = []
    for package in SCANNED:
        for path in sorted((ROOT / package).rglob("*.py")):
            found += private_uses(path.read_text(encoding="utf-8"), str(path.relative_to(ROOT)))
    assert not found, "private or internal APIs of dependencies used:\n" + "\n".join(found)
