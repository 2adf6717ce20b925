"""The two-degree-of-freedom controller ``u = u_ref(t) + K(t) (x - x_ref(t))``.

Semantics (the generated C code implements exactly the same):

* the tables ``t, x_ref, u_ref, K`` live on a uniform grid ``t[0] = 0, ..., t[-1] = T``;
* at a time ``t`` strictly inside the grid, each table is interpolated linearly between the two
  neighbouring rows ``i = floor((t - t[0]) / dt)`` and ``i + 1`` (on a grid point this is the row itself);
* before the grid the first row is used; at and after ``T`` the last row is held (reference at its end
  state and input, gain ``K(T)``, which is the infinite-horizon gain when ``S`` is the CARE solution);
* the error ``x - x_ref`` of every angle state is wrapped to (-pi, pi];
* optional saturation of the command to ``[u_min, u_max]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .._util.checks import as_vector, uniform_step
from ..errors import ShapeError

if TYPE_CHECKING:  # pragma: no cover
    from ..lqr.riccati import GainSchedule

__all__ = ["TwoDofController", "lookup_row"]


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


@dataclass(frozen=True, eq=False)
class TwoDofController:
    """Feed-forward plus time-varying state feedback on a uniform table grid.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Uniform grid from 0 to the horizon ``T``.
    x_ref : ndarray, shape (N, n)
    u_ref : ndarray, shape (N, m)
    K : ndarray, shape (N, m, n)
        Gains with the paper's sign: ``u = u_ref + K (x - x_ref)``.
    angle_mask : ndarray of bool, shape (n,)
        States whose error is wrapped to (-pi, pi].
    u_min, u_max : ndarray, optional
        Saturation of the command (default none).
    feedback : bool
        ``False`` gives the feed-forward alone (open loop).

    Examples
    --------
    >>> import numpy as np
    >>> from swingup.control.tables import TwoDofController
    >>> t = np.linspace(0.0, 1.0, 3)
    >>> c = TwoDofController(t, np.zeros((3, 1)), np.ones((3, 1)), -2.0 * np.ones((3, 1, 1)), np.array([False]))
    >>> float(c(0.25, np.array([0.5]))[0])
    0.0
    """

    t: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    K: np.ndarray
    angle_mask: np.ndarray
    u_min: np.ndarray | None = None
    u_max: np.ndarray | None = None
    feedback: bool = True
    _dt: float = field(init=False, repr=False)
    _rows: np.ndarray = field(init=False, repr=False)
    _t0: float = field(init=False, repr=False)
    _angle_idx: tuple[int, ...] = field(init=False, repr=False)
    _nm: tuple[int, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        dt = uniform_step(t)
        N = t.size
        xr = np.asarray(self.x_ref, dtype=float)
        ur = np.asarray(self.u_ref, dtype=float)
        if ur.ndim == 1:
            ur = ur[:, None]
        K = np.asarray(self.K, dtype=float)
        if xr.ndim != 2 or xr.shape[0] != N:
            raise ShapeError(f"x_ref must have shape ({N}, n), got {xr.shape}")
        n = xr.shape[1]
        if ur.ndim != 2 or ur.shape[0] != N:
            raise ShapeError(f"u_ref must have shape ({N}, m), got {ur.shape}")
        m = ur.shape[1]
        if K.shape != (N, m, n):
            raise ShapeError(f"K must have shape ({N}, {m}, {n}), got {K.shape}")
        mask = np.asarray(self.angle_mask, dtype=bool).reshape(-1)
        if mask.shape != (n,):
            raise ShapeError(f"angle_mask must have {n} entries, got {mask.shape}")
        for name, arr in (("t", t), ("x_ref", xr), ("u_ref", ur), ("K", K)):
            if not np.all(np.isfinite(arr)):
                raise ShapeError(f"{name} contains NaN or Inf")
        umin = None if self.u_min is None else as_vector(self.u_min, m, "u_min")
        umax = None if self.u_max is None else as_vector(self.u_max, m, "u_max")
        for k, v in (("t", t), ("x_ref", xr), ("u_ref", ur), ("K", K), ("angle_mask", mask), ("u_min", umin), ("u_max", umax)):
            object.__setattr__(self, k, v)
        object.__setattr__(self, "_dt", float(dt))
        # one row per grid time, [x_ref | u_ref | K (row-major)], so that a lookup interpolates all
        # tables in one operation (elementwise, hence the same numbers as table by table)
        object.__setattr__(self, "_rows", np.concatenate([xr, ur, K.reshape(N, m * n)], axis=1))
        object.__setattr__(self, "_t0", float(t[0]))
        object.__setattr__(self, "_angle_idx", tuple(int(j) for j in np.flatnonzero(mask)))
        object.__setattr__(self, "_nm", (n, m))

    @classmethod
    def from_schedule(cls, gains: "GainSchedule", *, feedback: bool = True, u_min=None, u_max=None) -> "TwoDofController":
        """The controller of a :class:`~swingup.lqr.GainSchedule` (its grid, reference and gains), or of
        any tables with the same attributes ``t, x_ref, u_ref, K, angle_mask`` (a loaded design file)."""
        return cls(
            t=gains.t,
            x_ref=gains.x_ref,
            u_ref=gains.u_ref,
            K=gains.K,
            angle_mask=gains.angle_mask,
            u_min=u_min,
            u_max=u_max,
            feedback=feedback,
        )

    @property
    def n_states(self) -> int:
        """Number of states."""
        return int(self.x_ref.shape[1])

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return int(self.u_ref.shape[1])

    @property
    def dt(self) -> float:
        """Spacing of the table grid."""
        return self._dt

    @property
    def horizon(self) -> float:
        """The last time of the tables ``T``."""
        return float(self.t[-1])

    def tables_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_ref, u_ref, K)`` at time ``t`` by the lookup rule of this module."""
        i, w = lookup_row(float(t), float(self.t[0]), self._dt, self.t.size)
        if w == 0.0:
            return self.x_ref[i], self.u_ref[i], self.K[i]
        v = 1.0 - w
        return (
            v * self.x_ref[i] + w * self.x_ref[i + 1],
            v * self.u_ref[i] + w * self.u_ref[i + 1],
            v * self.K[i] + w * self.K[i + 1],
        )

    def error(self, x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
        """``x - x_ref`` with angle errors wrapped to (-pi, pi]."""
        e = np.asarray(x, dtype=float) - x_ref
        if self.angle_mask.any():
            e = e.copy()
            e[self.angle_mask] = np.pi - np.mod(np.pi - e[self.angle_mask], 2.0 * np.pi)
        return e

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """The command ``u`` (shape (m,)) for the measured state ``x`` at time ``t``."""
        # lookup_row and tables_at inlined, on the stacked rows (same arithmetic, fewer calls)
        rows = self._rows
        s = (float(t) - self._t0) / self._dt
        last = rows.shape[0] - 1
        if not s > 0.0:  # also catches NaN: first row
            row = rows[0]
        elif s >= last:
            row = rows[last]
        else:
            i = int(s)
            w = s - i
            row = rows[i] if w == 0.0 else (1.0 - w) * rows[i] + w * rows[i + 1]
        n, m = self._nm
        ur = row[n : n + m]
        if not self.feedback:
            u = ur.copy()
        else:
            e = np.asarray(x, dtype=float) - row[:n]
            if e.shape == (n,):
                two_pi = 2.0 * np.pi
                for j in self._angle_idx:  # wrap to (-pi, pi]: np.mod and float % agree exactly
                    e[j] = np.pi - ((np.pi - float(e[j])) % two_pi)
            else:  # not a state vector: let error() broadcast or raise as it does
                e = self.error(x, row[:n])
            u = ur + row[n + m :].reshape(m, n) @ e
        if self.u_min is not None:
            u = np.maximum(u, self.u_min)
        if self.u_max is not None:
            u = np.minimum(u, self.u_max)
        return u

    def sample(self, t_grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tables at many times (vectorised lookup): ``x_ref`` (M, n), ``u_ref`` (M, m), ``K`` (M, m, n)."""
        tg = np.asarray(t_grid, dtype=float)
        s = (tg - self.t[0]) / self._dt
        last = self.t.size - 1
        i = np.clip(np.floor(s), 0, last).astype(int)
        w = np.where((s > 0) & (s < last), s - i, 0.0)
        i = np.where(s >= last, last, np.where(s > 0, i, 0))
        j = np.minimum(i + 1, last)
        v = 1.0 - w
        # all tables in one pass over the stacked rows (elementwise: the same numbers as table by table)
        rows = v[:, None] * self._rows[i] + w[:, None] * self._rows[j]
        n, m = self._nm
        xr = np.ascontiguousarray(rows[:, :n])
        ur = np.ascontiguousarray(rows[:, n : n + m])
        K = np.ascontiguousarray(rows[:, n + m :]).reshape(-1, m, n)
        return xr, ur, K
