"""The uniform time grids every stage works on, and the lookup rule of tables on them (internal).

The lookup rule, :func:`lookup_row`: at a time strictly inside the grid the row ``i = floor((t - t0)
/ dt)`` and the weight ``w = (t - t0) / dt - i`` (a table value is ``(1 - w) row[i] + w row[i + 1]``,
on a grid point the row itself); before the grid (and for NaN) the first row, at and after the end
the last row. The controller, the gain schedule and the generated C controller all use it;
:func:`lookup_rows` is the same rule for many times at once.
"""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError
from .limits import check_budget, format_count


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


def lookup_row(t: float, t0: float, dt: float, n_rows: int) -> tuple[int, float]:
    """Row index ``i`` and weight ``w`` so that a table value is ``(1 - w) row[i] + w row[i + 1]``.

    Outside the grid ``w = 0`` and ``i`` is the first or last row.
    """
    s = (t - t0) / dt
    if not s > 0.0:  # also catches NaN: first row
        return 0, 0.0
    if s >= n_rows - 1:
        return n_rows - 1, 0.0
    i = int(s)
    return i, s - i


def lookup_rows(t: np.ndarray, t0: float, dt: float, n_rows: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lookup_row` for many times: row indices (int) and weights, each of the shape of ``t``."""
    tq = np.asarray(t, dtype=float)
    with np.errstate(invalid="ignore"):
        s = (tq - t0) / dt
        last = n_rows - 1
        inside = (s > 0.0) & (s < last)  # NaN is neither: first row
        i = np.where(inside, np.floor(np.where(inside, s, 0.0)), np.where(s >= last, last, 0)).astype(int)
        w = np.where(inside, s - i, 0.0)
    return i, w
