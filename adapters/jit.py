"""The adapters' name for :mod:`harness.model.jit` (the Numba ``njit`` with a placed, stamped cache).

The helper lives in the model layer, whose compiled recursions use it too; this module *is* that
module (the same object in ``sys.modules``), so its settings and state are shared, not copied.
"""
import sys

from harness.model import jit as _jit

sys.modules[__name__] = _jit
