"""The two-degree-of-freedom controller ``u = u_ref(t) + K(t) (x - x_ref(t))`` and its table lookup rule."""

from .tables import TwoDofController

__all__ = ["TwoDofController"]
