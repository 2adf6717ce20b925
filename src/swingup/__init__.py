"""swingup: two-degree-of-freedom swing-up control with finite-horizon, time-varying LQR."""

from ._util.limits import resource_limits
from .errors import (
    ConfigError,
    NotStabilizableError,
    NumericalError,
    ResourceLimitError,
    ShapeError,
    SolverError,
    SwingupError,
    TransitionInfeasibleError,
    WeightError,
)
from .models import Link, System, cart_pendulum, paper_pendulum

__version__ = "0.1.0"

__all__ = [
    "System",
    "Link",
    "cart_pendulum",
    "paper_pendulum",
    "SwingupError",
    "ShapeError",
    "WeightError",
    "NotStabilizableError",
    "TransitionInfeasibleError",
    "SolverError",
    "ConfigError",
    "NumericalError",
    "ResourceLimitError",
    "resource_limits",
]
