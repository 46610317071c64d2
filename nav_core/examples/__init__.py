"""Worked examples of the ``Navigator`` protocol (nav_core.navigators) that are not social-force models."""
