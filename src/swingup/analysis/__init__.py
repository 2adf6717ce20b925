"""Analysis of designs on the apparatus: Monte Carlo robustness, the region of attraction, parameter identification
from recorded data (their figures and files are :mod:`swingup.viz`)."""

from .identify import IdentLog, IdentResult, default_fit, identify, read_log
from .roa import DEFAULT_BOUNDS, RoaResult, region_of_attraction
from .robust import STANDARD_UNCERTAINTY, RobustResult, Uncertainty, draw_specs, monte_carlo, replay, wilson_interval
from .robust_reference import RobustReferenceResult, ensemble_draws, robust_reference
from .robustness import RobustCriterion, RobustnessScore, robustness_score, score_of

__all__ = [
    "monte_carlo",
    "replay",
    "Uncertainty",
    "STANDARD_UNCERTAINTY",
    "RobustResult",
    "draw_specs",
    "wilson_interval",
    "robustness_score",
    "RobustnessScore",
    "RobustCriterion",
    "score_of",
    "region_of_attraction",
    "RoaResult",
    "DEFAULT_BOUNDS",
    "identify",
    "IdentLog",
    "IdentResult",
    "read_log",
    "default_fit",
    "robust_reference",
    "RobustReferenceResult",
    "ensemble_draws",
]
