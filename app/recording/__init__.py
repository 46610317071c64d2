"""Rerun recordings of trials: the writer (a tick sink) and a reader without a viewer."""
