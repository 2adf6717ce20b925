"""The tuning cost of the paper's eq. (23), with its definition fixed precisely.

Definition
----------
A closed-loop run is simulated at the control period ``dt`` (1 ms) from ``t_0 = 0`` to
``t_M = t_end`` (the case's ``t_end``, 4 s for the paper: ``M + 1 = 4001`` samples, both ends
included). At every sample ``k = 0 .. M``

* ``e_i[k] = x_i[k] - x_ref,i[k]`` is the tracking error of state ``i`` (angle errors wrapped to
  (-pi, pi]; after the horizon ``T`` the reference is held at its end state), and
* ``u_fb[k] = u[k] - u_ref[k]`` is the **feedback part** of the command (the command ``u[k]`` is the
  one held over ``[t_k, t_k + dt)``; the last one is the command at ``t_end``).

The cost is

    ``J = sum_i sum_k e_i[k]^2  +  w * sum_k |u_fb[k]|^2``,   ``w = 1e-4`` (the "small weight"),

with the states in their own units (rad, rad/s, m, m/s), unweighted, as eq. (23). Its parts are
reported separately: one tracking sum per state (keyed by the state's name) and ``energy``
(already multiplied by ``w``). Over several scenarios, ``J`` and each part are the weighted means
of the scenarios' values.

Why the feedback part: the feed-forward ``u_ref`` is fixed by the trajectory and does not depend on
``Q`` and ``R``; on the paper's case ``sum_k u[k]^2 ~ 17500`` of which the feedback changes less
than 0.5 %, so with the total command the energy term would be a constant offset (1.75 at
``w = 1e-4``, 100 times the tracking sum) and every ratio of Table 1 would be close to 1. The
energy of the feedback part is what the weights trade against the tracking errors. The total-command
variant stays available (``feedback_only=False``) for comparison: with it the search on the paper's
scenario finds nearly the same weights, but J only falls from 1.7653 to 1.7561 (ratio 0.995),
since 1.7514 of it is the feed-forward's energy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ShapeError
from ..simulation import SimulationResult

DEFAULT_ENERGY_WEIGHT = 1e-4
"""The weight ``w`` of the control-energy term."""


@dataclass(frozen=True)
class CostDefinition:
    """Which ``u`` enters the energy term and with which weight.

    Parameters
    ----------
    energy_weight : float
        ``w`` of ``w * sum_k |u[k]|^2`` (non-negative).
    feedback_only : bool
        ``True`` (default): the feedback part ``u - u_ref``; ``False``: the total command ``u``.
    """

    energy_weight: float = DEFAULT_ENERGY_WEIGHT
    feedback_only: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.energy_weight) and self.energy_weight >= 0.0):
            raise ShapeError(f"the energy weight must be finite and non-negative, got {self.energy_weight}")

    def describe(self) -> str:
        """One line for reports."""
        which = "feedback part u - u_ref" if self.feedback_only else "total command u"
        return (
            "J = sum_k sum_i (x_i[k] - x_ref,i[k])^2 + w sum_k |u_fb[k]|^2 over the 1 ms samples of [0, t_end]; "
            f"energy of the {which}; w = {self.energy_weight:g}"
        )


@dataclass(frozen=True)
class CostParts:
    """The terms of ``J``.

    Attributes
    ----------
    tracking : dict
        ``sum_k e_i[k]^2`` per state name.
    energy : float
        ``w sum_k |u_fb[k]|^2`` (weight included).
    """

    tracking: Mapping[str, float]
    energy: float

    @property
    def J(self) -> float:
        """The cost: every tracking sum plus the energy term."""
        return float(sum(self.tracking.values()) + self.energy)

    @property
    def tracking_total(self) -> float:
        """The sum of the tracking terms."""
        return float(sum(self.tracking.values()))

    def as_dict(self) -> dict[str, float]:
        """``{state: tracking sum, ..., "energy": ...}``."""
        return {**{k: float(v) for k, v in self.tracking.items()}, "energy": float(self.energy)}

    @property
    def finite(self) -> bool:
        """Whether every part is finite."""
        return bool(np.isfinite(self.J))


def closed_loop_cost(result: SimulationResult, definition: CostDefinition | None = None) -> CostParts:
    """The cost of one run (see the module docstring for the definition).

    Parameters
    ----------
    result : SimulationResult
        A closed-loop run (its own sample grid is used, ``dt`` from ``0`` to ``t_end``).
    definition : CostDefinition, optional

    Returns
    -------
    CostParts
        Infinite parts for a diverged run.
    """
    d = definition or CostDefinition()
    parts = result.cost_parts(d.energy_weight, feedback_only=d.feedback_only)
    energy = parts.pop("energy")
    return CostParts(tracking=parts, energy=energy)


def mean_parts(parts: Sequence[CostParts], weights: Sequence[float] | None = None) -> CostParts:
    """The weighted mean of several scenarios' parts (the same states in each)."""
    if not parts:
        raise ShapeError("no cost parts to average")
    w = np.ones(len(parts)) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (len(parts),) or np.any(w < 0) or not np.sum(w) > 0:
        raise ShapeError("scenario weights must be non-negative with a positive sum, one per scenario")
    w = w / np.sum(w)
    names = list(parts[0].tracking)
    tracking = {k: float(sum(wi * p.tracking[k] for wi, p in zip(w, parts, strict=True))) for k in names}
    energy = float(sum(wi * p.energy for wi, p in zip(w, parts, strict=True)))
    return CostParts(tracking=tracking, energy=energy)
