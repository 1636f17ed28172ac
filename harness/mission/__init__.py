"""Mission sources (scenario files, generated assemblies), feasibility, and the compiled mission plan."""
