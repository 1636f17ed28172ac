"""msr-harness: cross-validation of free-floating multibody dynamics across physics engines.

Public API: :func:`run_scenario` (see :mod:`harness.api`).
"""

__version__ = "0.1.0"


def run_scenario(path, engines=None, dt=None, out_dir=None, **kwargs):
    """Run a scenario on the given engines and return a :class:`harness.results.RunResult`."""
    from harness.api import run_scenario as _run

    return _run(path, engines=engines, dt=dt, out_dir=out_dir, **kwargs)
