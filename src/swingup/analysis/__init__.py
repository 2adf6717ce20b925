"""Analysis of designs on the apparatus: Monte Carlo robustness (its figures and files are :mod:`swingup.viz`)."""

from .robust import STANDARD_UNCERTAINTY, RobustResult, Uncertainty, draw_specs, monte_carlo, replay, wilson_interval

__all__ = ["monte_carlo", "replay", "Uncertainty", "STANDARD_UNCERTAINTY", "RobustResult", "draw_specs", "wilson_interval"]
