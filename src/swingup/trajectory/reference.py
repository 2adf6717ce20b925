"""What the feedback tracks: the :class:`Reference` protocol and the sampled (linear) reference.

A reference answers four questions: the horizon ``T``, the state and input at any times
(:meth:`~Reference.evaluate`), the time derivative of its state (:meth:`~Reference.derivative`, which
the dense-defect check compares with the dynamics) and the times where it is not smooth
(:attr:`~Reference.breakpoints`), which the Riccati integrator uses as step boundaries so that it
keeps its full order. Each transcription brings its own interpolant (the Hermite-Simpson one is
:class:`~swingup.trajectory.transcription.hermite_simpson.HermiteSimpsonReference`);
:class:`SampledReference` is the paper's: samples, linear in between.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..errors import ShapeError


@runtime_checkable
class Reference(Protocol):
    """What a tracked reference provides.

    The reference is defined on ``[0, T]`` and held at its end values outside, so there its
    derivative is zero.
    """

    @property
    def horizon(self) -> float:  # pragma: no cover - protocol
        """The end time ``T`` (the start is 0)."""

    @property
    def breakpoints(self) -> np.ndarray:  # pragma: no cover - protocol
        """Increasing times in ``[0, T]``, ``0`` and ``T`` included, where the reference's derivatives
        (or its input: a held input jumps) are not continuous."""

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - protocol
        """State (M, n) and input (M, m) at the times ``t`` (M,); held constant outside ``[0, T]``."""

    def derivative(self, t: np.ndarray) -> np.ndarray:  # pragma: no cover - protocol
        """Time derivative (M, n) of the state at the times ``t`` (M,); zero outside ``[0, T]``.

        Between breakpoints it is the derivative of :meth:`evaluate`; at a breakpoint where the
        slope jumps, each reference documents which side it returns.
        """


@dataclass(frozen=True, eq=False)
class SampledReference:
    """A reference given by samples, linearly interpolated in between (``interp1`` / ``np.interp``).

    This is how the paper used its PyTrajectory output: samples every 10 ms, interpolated linearly
    to the 1 ms grid of the controller.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Increasing sample times from 0 to ``T``.
    x : ndarray, shape (N, n)
    u : ndarray, shape (N, m)
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        x = np.asarray(self.x, dtype=float)
        u = np.asarray(self.u, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ShapeError("a sampled reference needs at least two increasing sample times")
        if abs(t[0]) > 1e-12:
            raise ShapeError(f"a reference starts at t = 0, got {t[0]}")
        if x.ndim != 2 or x.shape[0] != t.size or u.ndim != 2 or u.shape[0] != t.size:
            raise ShapeError(f"x and u need one row per sample time ({t.size}), got {x.shape} and {u.shape}")
        for k, v in (("t", t), ("x", x), ("u", u)):
            object.__setattr__(self, k, v)

    @property
    def horizon(self) -> float:
        """The last sample time."""
        return float(self.t[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        """Every sample time is a kink of the linear interpolant."""
        return self.t

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear interpolation of the samples (held at the ends)."""
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        X = np.column_stack([np.interp(tq, self.t, self.x[:, j]) for j in range(self.x.shape[1])])
        U = np.column_stack([np.interp(tq, self.t, self.u[:, j]) for j in range(self.u.shape[1])])
        return X, U

    def derivative(self, t: np.ndarray) -> np.ndarray:
        """The slope of the chord the times fall on: constant on each ``[t_k, t_{k+1})``.

        At a sample time ``t_k`` (``k < N - 1``) the slope jumps; the value there is the slope of the
        interval to its right (right-continuous), at ``T`` that of the last interval. Outside
        ``[0, T]`` the reference is held, so the derivative is zero.
        """
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        slopes = np.diff(self.x, axis=0) / np.diff(self.t)[:, None]
        k = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, self.t.size - 2)
        out = slopes[k]
        out[(tq < self.t[0]) | (tq > self.t[-1])] = 0.0
        return out
