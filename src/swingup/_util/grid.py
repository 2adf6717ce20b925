"""The uniform time grids every stage works on (internal)."""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError

__all__ = ["uniform_grid"]

def uniform_grid(T: float, dt: float, *, what: str = "the horizon", step: str = "step") -> np.ndarray:
    """The grid ``0, dt, ..., T``; ``T`` must be a whole number of steps (to 1e-9 relative).

    ``what`` and ``step`` name the two quantities in the error message (e.g. ``"t_end"`` and
    ``"dt"``), so that it says which setting to change.
    """
    if not (dt > 0 and np.isfinite(dt)):
        raise ShapeError(f"the {step} must be positive, got {dt}")
    n = T / dt
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-9 * max(1.0, n):
        raise ShapeError(
            f"{what} ({T} s) is not a whole number of {step} = {dt} s; change one so that the {step} divides it"
        )
    return np.linspace(0.0, T, k + 1)
