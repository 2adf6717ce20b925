"""Linear-quadratic regulators: infinite horizon (CARE) and finite horizon along a reference."""

from .care import LQRResult, equilibrium_lqr, is_stabilizable, lqr
from .riccati import GainSchedule, riccati_rhs, tvlqr

__all__ = ["LQRResult", "lqr", "equilibrium_lqr", "is_stabilizable", "GainSchedule", "tvlqr", "riccati_rhs"]
