"""The true rates (delayed like the positions): the model-in-the-loop estimator."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

from . import Estimator, EstimatorContext, assemble_state, register_estimator


@dataclass(frozen=True)
class Exact(Estimator):
    """The positions as the encoders read them, the rates as they are (no parameters)."""

    name: ClassVar[str] = "exact"
    uses_true_rates: ClassVar[bool] = True

    def update(self, ctx: EstimatorContext, memory: Any, y: Any, rates: Any, dt: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """The readings and the true rates."""
        return assemble_state(ctx, y, rates), memory


register_estimator(Exact)
