"""Mission sources (scenario files, generated assemblies, URDF robots), feasibility, and the compiled mission plan."""
