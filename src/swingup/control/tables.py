"""The two-degree-of-freedom controller ``u = u_ref(t) + K(t) (x - x_ref(t))``.

Semantics (the generated C code implements exactly the same):

* the tables ``t, x_ref, u_ref, K`` live on a uniform grid ``t[0] = 0, ..., t[-1] = T``;
* at a time ``t`` strictly inside the grid, each table is interpolated linearly between the two
  neighbouring rows ``i = floor((t - t[0]) / dt)`` and ``i + 1`` (on a grid point this is the row itself);
* before the grid the first row is used; at and after ``T`` the last row is held (reference at its end
  state and input, gain ``K(T)``, which is the infinite-horizon gain when ``S`` is the CARE solution);
* the law itself (error, angle wrap, feedback sum, saturation) is :mod:`swingup.control.law`, the one
  definition that the compiled simulations and the generated C evaluate too.

:func:`lookup_row` is the lookup rule; :func:`lookup_rows` is the same rule for many times at once
(vectorised, tested against it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .._util.angles import wrap_angle
from .._util.checks import as_vector, uniform_step
from .._util.grid import lookup_row, lookup_rows
from ..errors import ShapeError
from .law import PYTHON, command, tracking_error

if TYPE_CHECKING:  # pragma: no cover
    from ..lqr.riccati import GainSchedule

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
    >>> from swingup.control import TwoDofController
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
    _angle_flags: tuple[bool, ...] = field(init=False, repr=False)
    _bounds: tuple = field(init=False, repr=False)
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
        object.__setattr__(self, "_angle_flags", tuple(bool(a) for a in mask))
        object.__setattr__(self, "_bounds", (None if umin is None else umin.tolist(), None if umax is None else umax.tolist()))
        object.__setattr__(self, "_nm", (n, m))

    @classmethod
    def from_schedule(cls, gains: GainSchedule, *, feedback: bool = True, u_min=None, u_max=None) -> TwoDofController:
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
        """``x - x_ref`` with angle errors wrapped to (-pi, pi] (:func:`swingup._util.angles.wrap_angle`)."""
        e = np.asarray(x, dtype=float) - x_ref
        if self.angle_mask.any():
            e = e.copy()
            e[..., self.angle_mask] = wrap_angle(e[..., self.angle_mask])
        return e

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """The command ``u`` (shape (m,)) for the measured state ``x`` at time ``t``.

        The tables by :func:`lookup_row`, then the law of :mod:`swingup.control.law` on Python floats.
        """
        n, m = self._nm
        xv = np.asarray(x, dtype=float)
        if xv.shape != (n,):
            raise ShapeError(f"the state must have shape ({n},), got {xv.shape}")
        rows = self._rows
        i, w = lookup_row(float(t), self._t0, self._dt, rows.shape[0])
        row = (rows[i] if w == 0.0 else (1.0 - w) * rows[i] + w * rows[i + 1]).tolist()
        e = tracking_error(xv.tolist(), row[:n], self._angle_flags, PYTHON) if self.feedback else []
        K = [row[n + m + k * n : n + m + (k + 1) * n] for k in range(m)] if self.feedback else []
        u = command(row[n : n + m], K, e, self._bounds[0], self._bounds[1], self.feedback, PYTHON)
        return np.array(u, dtype=float)

    def sample(self, t_grid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The tables at many times (vectorised lookup): ``x_ref`` (M, n), ``u_ref`` (M, m), ``K`` (M, m, n)."""
        i, w = lookup_rows(t_grid, self._t0, self._dt, self.t.size)
        j = np.minimum(i + 1, self.t.size - 1)
        v = 1.0 - w
        # all tables in one pass over the stacked rows (elementwise: the same numbers as table by table)
        rows = v[:, None] * self._rows[i] + w[:, None] * self._rows[j]
        n, m = self._nm
        xr = np.ascontiguousarray(rows[:, :n])
        ur = np.ascontiguousarray(rows[:, n : n + m])
        K = np.ascontiguousarray(rows[:, n + m :]).reshape(-1, m, n)
        return xr, ur, K
