"""Analysis of designs on the apparatus: Monte Carlo robustness and its figures."""

from .robust import RobustResult, Uncertainty, monte_carlo, replay, wilson_interval

__all__ = ["Uncertainty", "RobustResult", "monte_carlo", "replay", "wilson_interval"]
