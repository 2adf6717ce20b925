"""Backward differences of the readings, as on the paper's rig."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from . import Estimator, EstimatorContext, assemble_state, register_estimator


@dataclass(frozen=True)
class Backward(Estimator):
    """``v_k = (y_k - y_{k-1}) / dt`` (0 at the first sample); carries the last reading."""

    name: ClassVar[str] = "backward"

    def memory_size(self, ctx: EstimatorContext) -> int:
        """The last reading of every encoder."""
        return ctx.encoders.n

    def initial_memory(self, ctx: EstimatorContext, y0: np.ndarray, x0: np.ndarray, drive0: np.ndarray, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """The first reading."""
        return np.asarray(y0, dtype=float).copy()

    def update(self, ctx: EstimatorContext, memory: Any, y: Any, rates: Any, dt: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """The readings and their backward differences."""
        return assemble_state(ctx, y, (y - memory) / dt), y


register_estimator(Backward)
