"""The ideal drive: the command is the plant's input (the cart acceleration), within optional limits."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from ..members import positive_or_none
from . import Drive, clamp, register_drive


@dataclass(frozen=True)
class IdealDrive(Drive):
    """``u`` is applied as the plant's input (the model-in-the-loop drive).

    Parameters
    ----------
    v_max : float, optional
        Limit of the rate the input accelerates (the cart speed, m/s): the input is cut while it
        would drive that rate beyond ``+/- v_max``.
    a_max : float, optional
        Limit of the applied input (the cart acceleration, m/s^2).
    """

    name: ClassVar[str] = "ideal"
    memory: ClassVar[tuple[str, ...]] = ()

    v_max: float | None = None
    a_max: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "v_max", positive_or_none(self.v_max, "v_max"))
        object.__setattr__(self, "a_max", positive_or_none(self.a_max, "a_max"))

    @property
    def requires_rate(self) -> bool:  # type: ignore[override]
        """A speed limit acts on the rate the input accelerates."""
        return self.v_max is not None

    def rhs(self, rate: Any, memory: Any, u: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """``a = clamp(u, a_max)``, cut to 0 while it would push ``rate`` beyond ``v_max``."""
        a = clamp(u[0], p["a_max"])
        if rate is not None:
            vmax = p["v_max"]
            blocked = ca.logic_or(ca.logic_and(rate >= vmax, a > 0), ca.logic_and(rate <= -vmax, a < 0))
            a = ca.if_else(blocked, 0.0, a)
        return ca.vertcat(a), ca.SX(0, 1)

    def nominal(self, rate: Any, memory: Any, u: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """The command itself: ``a = u``."""
        return ca.vertcat(u[0]), ca.SX(0, 1)

    def initial_memory(self, x0: np.ndarray, rate_index: int | None) -> np.ndarray:
        """None carried."""
        return np.zeros(0)


register_drive(IdealDrive)
