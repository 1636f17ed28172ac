"""Scenario files shipped with msr-harness (package data): the paper mission, the tolerances, the example
nightly configuration and the robot scenarios.  Found from any directory through
:func:`harness.resources.shipped`."""
