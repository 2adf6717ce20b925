"""Linear-quadratic regulators: infinite horizon (CARE) and finite horizon along a reference."""

from .care import LQRResult, equilibrium_lqr, lqr
from .riccati import GainSchedule, RiccatiSweep, tvlqr

__all__ = ["lqr", "equilibrium_lqr", "LQRResult", "tvlqr", "RiccatiSweep", "GainSchedule"]
