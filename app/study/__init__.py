"""The study's rules, pure and at the bottom: trial states, the Williams schedule, settings validation."""
