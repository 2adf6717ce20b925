"""The paper's speed loop: ``u`` integrates to the set-point ``vsp``, the rate follows it through ``1 / (tau s + 1)``."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from ....errors import ConfigError
from ..members import positive_or_none
from . import Drive, clamp, register_drive


@dataclass(frozen=True)
class SpeedLoop(Drive):
    """The rig's drive (the paper's Figs. 3-4): ``vsp' = u`` and the applied acceleration is
    ``(vsp - dx) / tau``, ``dx`` the rate the plant's input accelerates (the cart speed).

    Parameters
    ----------
    tau : float
        Time constant of the speed loop (s).
    v_max : float, optional
        Limit of the set-point ``|vsp|`` (m/s): ``u`` is cut while it would push ``vsp`` beyond it,
        and ``vsp`` is clamped after every period.
    a_max : float, optional
        Limit of the applied acceleration (m/s^2).
    """

    name: ClassVar[str] = "speed_loop"
    memory: ClassVar[tuple[str, ...]] = ("vsp",)
    requires_rate: ClassVar[bool] = True

    tau: float = 0.01
    v_max: float | None = None
    a_max: float | None = None

    def __post_init__(self) -> None:
        if isinstance(self.tau, bool) or not isinstance(self.tau, (int, float)) or not (math.isfinite(self.tau) and self.tau > 0):
            raise ConfigError(f"the speed-loop time constant tau must be positive, got {self.tau}")
        object.__setattr__(self, "tau", float(self.tau))
        object.__setattr__(self, "v_max", positive_or_none(self.v_max, "v_max"))
        object.__setattr__(self, "a_max", positive_or_none(self.a_max, "a_max"))

    def rhs(self, rate: Any, memory: Any, u: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """``a = clamp((vsp - rate) / tau, a_max)``; ``vsp' = u``, cut while ``vsp`` is at ``+/- v_max``."""
        vs, vmax = memory[0], p["v_max"]
        a = clamp((vs - rate) / p["tau"], p["a_max"])
        blocked = ca.logic_or(ca.logic_and(vs >= vmax, u[0] > 0), ca.logic_and(vs <= -vmax, u[0] < 0))
        return ca.vertcat(a), ca.vertcat(ca.if_else(blocked, 0.0, u[0]))

    def after_step(self, memory: Any, u: Any, p: Mapping[str, Any]) -> Any:
        """``vsp`` clamped to ``+/- v_max``."""
        return ca.vertcat(clamp(memory[0], p["v_max"]))

    def nominal(self, rate: Any, memory: Any, u: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """``a = (vsp - rate) / tau``, ``vsp' = u`` (no limits)."""
        return ca.vertcat((memory[0] - rate) / p["tau"]), ca.vertcat(u[0])

    def initial_memory(self, x0: np.ndarray, rate_index: int | None) -> np.ndarray:
        """The set-point starts at the rate (the drive at rest or following the plant)."""
        return np.array([float(x0[rate_index]) if rate_index is not None else 0.0])


register_drive(SpeedLoop)
