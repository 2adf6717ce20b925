"""Backward differences through a first-order low pass: the filtered derivative ``s / (T_f s + 1)``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from ....errors import ConfigError
from . import Estimator, EstimatorContext, assemble_state, register_estimator


@dataclass(frozen=True)
class Filtered(Estimator):
    """The backward difference through a low pass of time constant ``filter_tc`` in its exact
    discretisation, ``v_k = alpha v_{k-1} + (1 - alpha) (y_k - y_{k-1}) / dt`` with
    ``alpha = exp(-dt / filter_tc)``: a lag of about ``filter_tc`` for suppressing the quantisation
    spikes of a backward difference (``count / dt`` high).

    Parameters
    ----------
    filter_tc : float
        Time constant of the low pass (s).
    """

    name: ClassVar[str] = "filtered"

    filter_tc: float = 0.005

    def __post_init__(self) -> None:
        v = self.filter_tc
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ConfigError(f"filter_tc must be positive, got {v}")
        object.__setattr__(self, "filter_tc", float(v))

    def memory_size(self, ctx: EstimatorContext) -> int:
        """The last reading and the last rate of every encoder."""
        return 2 * ctx.encoders.n

    def inputs(self, ctx: EstimatorContext) -> dict[str, int]:
        """``alpha``."""
        return {"alpha": 1}

    def values(self, ctx: EstimatorContext, dt: float) -> dict[str, np.ndarray]:
        """``alpha = exp(-dt / filter_tc)``."""
        return {"alpha": np.array([math.exp(-dt / self.filter_tc)])}

    def initial_memory(self, ctx: EstimatorContext, y0: np.ndarray, x0: np.ndarray, drive0: np.ndarray, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """The first reading, rates 0."""
        return np.concatenate([np.asarray(y0, dtype=float), np.zeros(ctx.encoders.n)])

    def update(self, ctx: EstimatorContext, memory: Any, y: Any, rates: Any, dt: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """The readings and the filtered differences."""
        nq = ctx.encoders.n
        last, v_last = memory[0:nq], memory[nq : 2 * nq]
        alpha = p["alpha"]
        v = alpha * v_last + (1.0 - alpha) * ((y - last) / dt)
        return assemble_state(ctx, y, v), ca.vertcat(y, v)


register_estimator(Filtered)
