"""What every closed-loop run shares: the tolerance of each state by its kind (internal)."""

from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np

from ..models.system import StateInfo

__all__ = ["state_tolerances"]


class _Tolerances(Protocol):
    angle_tol: float
    position_tol: float
    rate_tol: float


def state_tolerances(states: Sequence[StateInfo], criteria: _Tolerances) -> np.ndarray:
    """The tolerance of each state's error: ``angle_tol`` for angles, ``rate_tol`` for rates,
    ``position_tol`` for positions and every other state.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from swingup.models import paper_pendulum
    >>> state_tolerances(paper_pendulum().states, SimpleNamespace(angle_tol=1.0, position_tol=2.0, rate_tol=3.0)).tolist()
    [1.0, 3.0, 2.0, 3.0]
    """
    by_kind = {"angle": criteria.angle_tol, "rate": criteria.rate_tol}
    return np.array([by_kind.get(st.kind, criteria.position_tol) for st in states], dtype=float)
