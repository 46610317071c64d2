"""Sweeps over the navigator's parameters, the base limits and the simulated pedestrian:
designs, tasks, executors, streamed results, the paper's claims per design point, the report."""
