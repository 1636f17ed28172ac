"""``msr-harness fuzz``: differential fuzzing of the engines with generated missions.

* :mod:`~harness.ops.fuzz.strategies`: valid lattice missions drawn by Hypothesis (scenario TOML);
* :mod:`~harness.ops.fuzz.case`: one case compiled once and run on every engine in isolation;
* :mod:`~harness.ops.fuzz.classify`: what counts as a finding and its one-line classification;
* :mod:`~harness.ops.fuzz.search`: a search lane (the Hypothesis property, shrinking, budget);
* :mod:`~harness.ops.fuzz.database`: the example database, kept by the driver, relayed to lanes;
* :mod:`~harness.ops.fuzz.campaign`: the lanes on Dask and the output directory;
* :mod:`~harness.ops.fuzz.failure`: a failure of the campaign's own code (the campaign is void);
* :mod:`~harness.ops.fuzz.cli`: the command line (``register``).

See docs/fuzzing.md.  Importing this package does not import Hypothesis or Dask.
"""
from harness.ops.fuzz.cli import register

__all__ = ["register"]
