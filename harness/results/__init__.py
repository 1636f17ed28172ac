"""Run results: summary, comparison with tolerances, claims, provenance, run directories."""
