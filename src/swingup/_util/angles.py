"""Angle wrapping, once: ``wrap(a) = a - 2 pi ceil((a - pi) / (2 pi))``, in (-pi, pi] (internal).

The formula is written once, :func:`wrap_with`, over the ``ceil`` of the caller's arithmetic: NumPy
arrays (:func:`wrap_angle`), Python floats (:func:`wrap_scalar`), CasADi expressions
(:func:`wrap_sx`), and C text (the generated controller, :mod:`swingup.control.law`). Every one of
them therefore rounds alike: the Python controller, the compiled simulation and the generated C agree
to the last bit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

PI = math.pi
TWO_PI = 2.0 * math.pi


def wrap_with(a: Any, ceil: Callable[[Any], Any]) -> Any:
    """``a - 2 pi ceil((a - pi) / (2 pi))``: ``a`` wrapped to (-pi, pi], with the given ``ceil``."""
    return a - TWO_PI * ceil((a - PI) / TWO_PI)


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to the interval (-pi, pi] (NumPy; NaN and infinities give NaN).

    Examples
    --------
    >>> wrap_angle([np.pi, -np.pi, 3 * np.pi / 2]).tolist() == [np.pi, np.pi, -np.pi / 2]
    True
    """
    arr = np.asarray(a, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.asarray(wrap_with(arr, np.ceil), dtype=float)


def wrap_scalar(a: float) -> float:
    """:func:`wrap_angle` of one Python float (the real-time controller's path; NaN for non-finite)."""
    if not math.isfinite(a):
        return math.nan
    return float(wrap_with(a, math.ceil))


def wrap_sx(a: Any) -> Any:
    """:func:`wrap_angle` of a CasADi expression."""
    import casadi as ca

    return wrap_with(a, ca.ceil)
