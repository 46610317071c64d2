"""Durable study storage: the repository, its tables and each trial's 50 Hz series file."""
