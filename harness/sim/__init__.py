"""The simulation loop: stage grids and the run of one engine over a mission plan."""
