"""The uniform time grids every stage works on (internal)."""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError
from .limits import check_budget, format_count

__all__ = ["grid_steps", "uniform_grid"]

def grid_steps(T: float, dt: float, *, what: str = "the horizon", step: str = "step") -> int:
    """The number of steps of :func:`uniform_grid` ``(T, dt)``, checked, without building the grid.

    ``T`` and ``dt`` must be positive and ``T`` a whole number of steps (to 1e-9 relative). ``what``
    and ``step`` name the two quantities in the error message (e.g. ``"t_end"`` and ``"dt"``), so
    that it says which setting to change.
    """
    if not (dt > 0 and np.isfinite(dt)):
        raise ShapeError(f"{step} must be a positive number of seconds, got {dt}")
    if not (T > 0 and np.isfinite(T)):
        raise ShapeError(f"{what} must be a positive number of seconds, got {T}")
    n = T / dt
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-9 * max(1.0, n):
        raise ShapeError(
            f"{what} ({T} s) is not a whole number of {step} = {dt} s; change one so that the {step} divides it"
        )
    return k


def uniform_grid(T: float, dt: float, *, what: str = "the horizon", step: str = "step") -> np.ndarray:
    """The grid ``0, dt, ..., T``; ``T`` must be a whole number of steps (see :func:`grid_steps`).

    Raises
    ------
    ShapeError
        For a step or a length that is not positive, or a length that the step does not divide.
    ResourceLimitError
        For a grid larger than the memory limit (:mod:`swingup._util.limits`).
    """
    k = grid_steps(T, dt, what=what, step=step)
    check_budget(
        f"the grid of {what} ({T:g} s) at {step} = {dt:g} s ({format_count(k + 1)} points)", 8.0 * (k + 1), f"shorten {what} or raise {step}"
    )
    return np.linspace(0.0, T, k + 1)
