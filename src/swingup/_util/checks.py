"""Small input-validation helpers shared by all stages (internal)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..errors import ConfigError, NumericalError, ShapeError, WeightError


def as_vector(value: object, size: int, name: str) -> np.ndarray:
    """Return ``value`` as a float vector of length ``size`` or raise :class:`ShapeError`."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 and size == 1:
        arr = arr.reshape(1)
    if arr.shape != (size,):
        raise ShapeError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NumericalError(f"{name} contains NaN or Inf: {arr}")
    return arr


def as_matrix(value: object, shape: tuple[int, int], name: str) -> np.ndarray:
    """Return ``value`` as a float matrix of ``shape``; a scalar is accepted for 1x1, a vector as a diagonal."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0 and shape == (1, 1):
        arr = arr.reshape(1, 1)
    elif arr.ndim == 1 and shape[0] == shape[1] and arr.shape == (shape[0],):
        arr = np.diag(arr)
    if arr.shape != shape:
        raise ShapeError(f"{name} must have shape {shape} (or be a length-{shape[0]} diagonal), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise NumericalError(f"{name} contains NaN or Inf")
    return arr


def check_weights(Q: object, R: object, n: int, m: int, *, q_name: str = "Q") -> tuple[np.ndarray, np.ndarray]:
    """Validate LQR weights: ``Q`` (n, n) symmetric PSD, ``R`` (m, m) symmetric PD.

    ``q_name`` names the first matrix in the messages (``"S"`` when it is a terminal cost).
    """
    Qa = as_matrix(Q, (n, n), q_name)
    Ra = as_matrix(R, (m, m), "R")
    scale_q = max(1.0, float(np.max(np.abs(Qa))))
    if not np.allclose(Qa, Qa.T, atol=1e-12 * scale_q):
        raise WeightError(f"{q_name} must be symmetric; pass ({q_name} + {q_name}.T) / 2 if that is what you mean")
    if np.min(np.linalg.eigvalsh(Qa)) < -1e-12 * scale_q:
        raise WeightError(
            f"{q_name} must be positive semi-definite; its smallest eigenvalue is {np.min(np.linalg.eigvalsh(Qa)):.3g}"
        )
    scale_r = max(1.0, float(np.max(np.abs(Ra))))
    if not np.allclose(Ra, Ra.T, atol=1e-12 * scale_r):
        raise WeightError("R must be symmetric")
    eig_r = np.linalg.eigvalsh(Ra)
    if np.min(eig_r) <= 0.0:
        raise WeightError(f"R must be positive definite (all entries of a diagonal R > 0); smallest eigenvalue {np.min(eig_r):.3g}")
    return Qa, Ra



def uniform_step(t: object, what: str = "t", *, error: type[Exception] = ShapeError) -> float:
    """The step of a uniform, increasing time grid ``t`` (shape (N,), N >= 2), or raise ``error``.

    The steps must agree with ``(t[-1] - t[0]) / (N - 1)`` to ``1e-9`` relative (``1e-12`` absolute);
    the message names the first offending index.
    """
    arr = np.asarray(t, dtype=float)
    if arr.ndim != 1 or arr.size < 2:
        raise error(f"{what} must be a 1-D grid of at least 2 points, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise error(f"{what} contains NaN or Inf ({what}[{bad[0]}] = {arr[bad[0]]})")
    steps = np.diff(arr)
    back = np.flatnonzero(steps <= 0.0)
    if back.size:
        i = int(back[0])
        raise error(
            f"{what} must be a uniform, increasing time grid: {what}[{i + 1}] = {arr[i + 1]:.17g} "
            f"does not come after {what}[{i}] = {arr[i]:.17g}"
        )
    dt = float((arr[-1] - arr[0]) / (arr.size - 1))
    if not np.all(np.isclose(steps, dt, rtol=1e-9, atol=1e-12)):
        typical = float(np.median(steps))
        odd = np.flatnonzero(~np.isclose(steps, typical, rtol=1e-9, atol=1e-12))
        i = int(odd[0]) if odd.size else int(np.argmax(np.abs(steps - dt)))
        raise error(
            f"{what} must be a uniform, increasing time grid: the step from {what}[{i}] to {what}[{i + 1}] "
            f"is {steps[i]:.9g}, the typical step is {typical:.9g}"
        )
    return dt


def positive_finite(value: object, name: str) -> float:
    """``value`` as a float if it is a finite number > 0, else :class:`ConfigError` naming ``name``."""
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        v = math.nan
    if isinstance(value, bool) or not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def index_of(names: Sequence[str], name: str, kind: str) -> int:
    """Index of ``name`` in ``names`` with an error listing the valid names."""
    try:
        return list(names).index(name)
    except ValueError:
        raise ShapeError(f"unknown {kind} {name!r}; valid names: {', '.join(names)}") from None
