"""Linear-quadratic regulators: infinite horizon (CARE) and finite horizon along a reference, in
continuous time (the Riccati sweep) or per controller sample (the discrete recursion from the DARE)."""

from .care import LQRResult, equilibrium_lqr, lqr
from .discrete import discrete_tvlqr
from .riccati import GainSchedule, RiccatiSweep, tvlqr

__all__ = ["lqr", "equilibrium_lqr", "LQRResult", "tvlqr", "discrete_tvlqr", "RiccatiSweep", "GainSchedule"]
