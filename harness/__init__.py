"""msr-harness: cross-validation of free-floating multibody dynamics across physics engines.

Public API: :func:`run_scenario` (see :mod:`harness.api`).
"""

import os as _os

# The dynamics here are many small matrix operations: BLAS threads only fight over the cores
# (measured: a 300-body R-W step took 53 ms of CPU with OpenBLAS threading under load, 15 ms
# without).  Respect an explicit user setting.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
_os.environ.setdefault("OMP_NUM_THREADS", "1")

__version__ = "0.1.0"


def run_scenario(path, engines=None, dt=None, out_dir=None, **kwargs):
    """Run a scenario on the given engines and return a :class:`harness.results.run_result.RunResult`."""
    from harness.api import run_scenario as _run

    return _run(path, engines=engines, dt=dt, out_dir=out_dir, **kwargs)
