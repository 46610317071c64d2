"""Results: the paper's statistics, figures, the simulated campaign and one trial's plot."""
