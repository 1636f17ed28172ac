"""The engine-neutral model: conventions, lattice and modules, trees, kinematics, motions, metrics."""
