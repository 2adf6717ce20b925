"""Families of plant models (each one module): the N-link cart pendulum and its presets."""
