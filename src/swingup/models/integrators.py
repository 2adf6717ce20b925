"""The one fixed-step integrator of the method: the classical 4th-order Runge-Kutta step.

Every loop integrates with :func:`rk4_step` (the closed-loop simulation with zero-order hold, the
apparatus and its Kalman filter, the rig's plant, the backward Riccati sweep), so they round alike.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

RK4_NODES = (0.0, 0.5, 0.5, 1.0)
"""Where in the step (fraction of ``h``) the four stages evaluate the derivative."""

Y = TypeVar("Y")


def _axpy(y: Any, a: Any, k: Any) -> Any:
    """``y + a k`` for a vector or, component by component, for a tuple of vectors."""
    if isinstance(y, tuple):
        return tuple(yi + a * ki for yi, ki in zip(y, k, strict=True))
    return y + a * k


def _rk4_sum(y: Any, h: Any, k1: Any, k2: Any, k3: Any, k4: Any) -> Any:
    """``y + h/6 (k1 + 2 k2 + 2 k3 + k4)``, component by component for a tuple of vectors."""
    if isinstance(y, tuple):
        return tuple(yi + h / 6 * (a + 2 * b + 2 * c + d) for yi, a, b, c, d in zip(y, k1, k2, k3, k4, strict=True))
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_step(rhs: Callable[[float, Y], Y], y: Y, h: Any) -> Y:
    """One step ``y(t) -> y(t + h)`` of the classical Runge-Kutta method.

    Parameters
    ----------
    rhs : callable
        ``rhs(c, y) -> dy/dt``, with ``c`` the stage's place in the step as a fraction of ``h``
        (:data:`RK4_NODES`: 0, 1/2, 1/2, 1); an autonomous right-hand side ignores it, a
        time-varying one evaluates its coefficients there (the Riccati sweep evaluates the model's
        Jacobians at the step's ends and midpoint).
    y : vector or tuple of vectors
        The state (CasADi SX or NumPy); a tuple is integrated component by component and ``rhs``
        returns a tuple of the same length.
    h : float or symbol
        The step (negative to integrate backward).

    Returns
    -------
    The state after the step: ``y + h/6 (k1 + 2 k2 + 2 k3 + k4)``.

    Examples
    --------
    >>> import math
    >>> y = 1.0
    >>> for _ in range(10):
    ...     y = rk4_step(lambda c, v: -v, y, 0.1)
    >>> abs(y - math.exp(-1.0)) < 1e-6
    True
    """
    k1 = rhs(RK4_NODES[0], y)
    k2 = rhs(RK4_NODES[1], _axpy(y, h / 2, k1))
    k3 = rhs(RK4_NODES[2], _axpy(y, h / 2, k2))
    k4 = rhs(RK4_NODES[3], _axpy(y, h, k3))
    return _rk4_sum(y, h, k1, k2, k3, k4)
