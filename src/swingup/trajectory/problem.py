"""The transition problem: move a system from one state to another in a fixed horizon."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .._util.checks import as_vector, index_of
from ..errors import ShapeError, TransitionInfeasibleError
from ..models.system import System

RunningCost = Callable[[ca.SX, ca.SX, ca.SX], Any]
"""A running cost ``L(x, u, p)`` returning a scalar CasADi expression; the objective is its integral."""


@dataclass(frozen=True, eq=False)
class TransitionProblem:
    """Steer ``system`` from ``x0`` to ``xT`` in the horizon ``T``.

    Parameters
    ----------
    system : System
    x0, xT : array_like, shape (n,)
        Start and end states.
    T : float
        Horizon (s).
    u0, uT : array_like, shape (m,), optional
        Start and end inputs; ``None`` leaves them free. Default: both zero (rest to rest).
    u_bounds : (array_like, array_like), optional
        Lower and upper bounds on every input (``None``: unbounded).
    state_bounds : mapping of state name -> (lower, upper), optional
        Bounds on states along the whole path, e.g. the track ``{"x": (-0.5, 0.5)}``.
    running_cost : callable, optional
        ``L(x, u, p)``; the objective is the integral over ``[0, T]``. Default ``u^T u``.

    Examples
    --------
    >>> from swingup.trajectory import paper_problem
    >>> prob = paper_problem()
    >>> prob.T, prob.state_bounds["x"]
    (2.0, (-0.5, 0.5))
    """

    system: System
    x0: np.ndarray
    xT: np.ndarray
    T: float
    u0: np.ndarray | None = field(default_factory=lambda: np.zeros(0))
    uT: np.ndarray | None = field(default_factory=lambda: np.zeros(0))
    u_bounds: tuple[np.ndarray, np.ndarray] | None = None
    state_bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    running_cost: RunningCost | None = None

    def __post_init__(self) -> None:
        sys_ = self.system
        n, m = sys_.n_states, sys_.n_inputs
        object.__setattr__(self, "x0", as_vector(self.x0, n, "x0"))
        object.__setattr__(self, "xT", as_vector(self.xT, n, "xT"))
        if not (np.isfinite(self.T) and self.T > 0):
            raise ShapeError(f"the horizon T must be a positive number of seconds, got {self.T}")
        object.__setattr__(self, "T", float(self.T))
        for k in ("u0", "uT"):
            v = getattr(self, k)
            if v is not None:
                v = np.asarray(v, dtype=float)
                v = np.zeros(m) if v.size == 0 else as_vector(v, m, k)
            object.__setattr__(self, k, v)
        if self.u_bounds is not None:
            try:
                lo, hi = self.u_bounds
                lo = np.broadcast_to(np.asarray(lo, dtype=float), (m,)).copy()
                hi = np.broadcast_to(np.asarray(hi, dtype=float), (m,)).copy()
            except (TypeError, ValueError):
                raise ShapeError(
                    f"u_bounds must be (lower, upper), each a number or {m} numbers (one per input), got {self.u_bounds!r}"
                ) from None
            if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
                raise ShapeError(f"u_bounds contain NaN: {lo}, {hi}; use -inf/inf for an unbounded input")
            if not np.all(lo < hi):
                raise ShapeError(f"u_bounds need lower < upper, got {lo} and {hi}")
            object.__setattr__(self, "u_bounds", (lo, hi))
        sb: dict[str, tuple[float, float]] = {}
        for name, (lo_s, hi_s) in dict(self.state_bounds).items():
            index_of(sys_.state_names, name, "state")
            if not float(lo_s) < float(hi_s):
                raise ShapeError(f"state bound on {name!r} needs lower < upper, got ({lo_s}, {hi_s})")
            sb[name] = (float(lo_s), float(hi_s))
        object.__setattr__(self, "state_bounds", sb)
        self._check_boundaries()

    def _check_boundaries(self) -> None:
        for name, (lo, hi) in self.state_bounds.items():
            i = self.system.state_index(name)
            for label, xv in (("start", self.x0), ("end", self.xT)):
                if not lo <= xv[i] <= hi:
                    raise TransitionInfeasibleError(
                        f"the {label} state has {name} = {xv[i]:g}, outside its bounds [{lo:g}, {hi:g}]; "
                        "move the boundary state or widen the bound"
                    )
        if self.u_bounds is not None:
            u_lo, u_hi = self.u_bounds
            for label, uv in (("u0", self.u0), ("uT", self.uT)):
                if uv is not None and (np.any(uv < u_lo) or np.any(uv > u_hi)):
                    raise TransitionInfeasibleError(
                        f"{label} = {uv} lies outside the input bounds [{u_lo}, {u_hi}]; change {label} or the bounds"
                    )

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.system.n_states

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return self.system.n_inputs

    def cost_expression(self, x: ca.SX, u: ca.SX, p: ca.SX) -> ca.SX:
        """The running cost at symbolic ``x, u, p`` (default ``u^T u``)."""
        if self.running_cost is None:
            return ca.sumsqr(u)
        return ca.SX(self.running_cost(x, u, p))

    def replace(self, **changes: Any) -> TransitionProblem:
        """A copy with some fields changed."""
        kw = {k: getattr(self, k) for k in ("system", "x0", "xT", "T", "u0", "uT", "u_bounds", "state_bounds", "running_cost")}
        kw.update(changes)
        return TransitionProblem(**kw)

    def describe(self) -> str:
        """A one-line description used in error messages and reports."""
        parts = [f"T = {self.T:g} s"]
        if self.u_bounds is not None:
            parts.append(f"u in [{', '.join(f'{v:g}' for v in self.u_bounds[0])}; {', '.join(f'{v:g}' for v in self.u_bounds[1])}]")
        for k, (lo, hi) in self.state_bounds.items():
            parts.append(f"{k} in [{lo:g}, {hi:g}]")
        return ", ".join(parts)


def paper_problem(
    system: System | None = None,
    *,
    T: float = 2.0,
    track: float = 0.5,
    u_max: float = 25.0,
) -> TransitionProblem:
    """The paper's swing-up: hanging at rest at ``x = 0`` to upright at rest at ``x = 0``.

    ``T = 2 s``, ``u(0) = u(T) = 0``, ``|x| <= 0.5 m``, ``|u| <= 25 m/s^2``; the running cost is
    ``u^2``. For a cart pendulum with N links all links start hanging and end upright.
    """
    if system is None:
        from ..models.families.presets import paper_pendulum

        system = paper_pendulum()
    n = system.n_states
    x0 = np.zeros(n)
    from ..models.families.cart_pendulum import is_cart_pendulum

    if is_cart_pendulum(system):
        for i in range(int(system.info["n_links"])):
            x0[2 * i] = np.pi
    else:
        raise ShapeError("paper_problem is defined for the cart-pendulum family; build a TransitionProblem for other systems")
    m = system.n_inputs
    return TransitionProblem(
        system=system,
        x0=x0,
        xT=np.zeros(n),
        T=T,
        u0=np.zeros(m),
        uT=np.zeros(m),
        u_bounds=(-u_max * np.ones(m), u_max * np.ones(m)),
        state_bounds={"x": (-track, track)},
    )
