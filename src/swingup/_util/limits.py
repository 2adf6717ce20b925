"""Memory and work limits, checked before anything large is allocated (internal).

A request's sizes (the steps of a grid, the intervals of a mesh, the runs of a batch, the samples of a
measurement delay, the substeps of a period) give an estimate of the bytes it would allocate and of
the integrator steps it would take. Each place that allocates per-step arrays computes its estimate
from those sizes first and calls :func:`check_budget`; an estimate over the limit raises
:class:`~swingup.errors.ResourceLimitError` with the estimate, the limit, what to change and how to
lift the limit, before a byte is allocated.

The limits hold per request (one simulation, one sweep, one mesh, one batch, one compiled step):

* :data:`DEFAULT_MAX_BYTES`, 2 GiB: a laptop runs it next to everything else; every request of the
  built-in cases (their stages, the apparatus runs, 1000-run batches) stays below 0.1 GiB.
* :data:`DEFAULT_MAX_STEPS`, 1e9 integrator steps: 15 to 30 minutes of the compiled loop at the
  measured 0.7 to 1.7 us per step; a 1000-run batch of the paper's case is 4e6.

A compiled step counts against the memory limit by its size: :data:`COMPILE_BYTES_PER_OP` per
operation of the generated C (the C compiler's peak, measured at ``-O1``).

Lift or change the limits with the ``max_bytes=`` / ``max_steps=`` keywords of the functions that
check, for a whole block with :func:`resource_limits` (``math.inf`` lifts a limit), or with
``--allow-large`` on the command line. A block's limits hold in its thread (and in the threads of a
batch); worker processes start with the defaults.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Callable, Iterator, Mapping

from ..errors import ConfigError, ResourceLimitError

DEFAULT_MAX_BYTES = 2 * 1024**3
"""Memory one request may allocate (bytes)."""

DEFAULT_MAX_STEPS = 1e9
"""Integrator steps one request may take."""

COMPILE_BYTES_PER_OP = 6 * 1024
"""Memory to generate and compile one operation of a step function (gcc ``-O1`` on a 143,000-operation
step peaked at 890 MB, 6.2 KiB per operation)."""

_KINDS: Mapping[str, tuple[str, float]] = {"memory": ("max_bytes", DEFAULT_MAX_BYTES), "work": ("max_steps", DEFAULT_MAX_STEPS)}

_limits: contextvars.ContextVar[tuple[float, float]] = contextvars.ContextVar(
    "swingup_limits", default=(DEFAULT_MAX_BYTES, DEFAULT_MAX_STEPS)
)


def _valid(value: float | None, keyword: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) or value <= 0:
        raise ConfigError(f"{keyword} must be a positive number (math.inf: no limit), got {value!r}")
    return float(value)


@contextlib.contextmanager
def resource_limits(*, max_bytes: float | None = None, max_steps: float | None = None) -> Iterator[None]:
    """Use these limits inside the block (``None`` keeps the current one, ``math.inf`` lifts it).

    Examples
    --------
    >>> import math
    >>> with resource_limits(max_bytes=math.inf):
    ...     current_limit("memory")
    inf
    >>> current_limit("memory") == DEFAULT_MAX_BYTES
    True
    """
    b, s = _limits.get()
    b = _valid(max_bytes, "max_bytes") or b
    s = _valid(max_steps, "max_steps") or s
    token = _limits.set((b, s))
    try:
        yield
    finally:
        _limits.reset(token)


def current_limit(kind: str, given: float | None = None) -> float:
    """``given`` if it is not ``None``, else the limit in force for ``kind`` (``"memory"``: bytes,
    ``"work"``: integrator steps)."""
    keyword, _ = _KINDS[kind]
    checked = _valid(given, keyword)
    if checked is not None:
        return checked
    b, s = _limits.get()
    return b if kind == "memory" else s


def format_bytes(n: float) -> str:
    """``n`` bytes for a message: ``'7.5 GiB'``, ``'512 bytes'``, ``'9.2e+21 bytes'``."""
    if not math.isfinite(n) or n >= 1024**7:
        return f"{n:.3g} bytes"
    for unit, size in (("EiB", 1024**6), ("PiB", 1024**5), ("TiB", 1024**4), ("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} bytes"


def format_count(n: float) -> str:
    """A count for a message: ``'4000'``, ``'1.2e+10'``."""
    return str(int(n)) if math.isfinite(n) and n < 1e6 and n == int(n) else f"{n:.3g}"


def _amount(kind: str, value: float) -> str:
    return format_bytes(value) if kind == "memory" else f"{format_count(value)} integrator steps"


def check_budget(what: str, amount: float, how_to_raise: str, *, limit: float | None = None, kind: str = "memory") -> None:
    """Raise :class:`ResourceLimitError` when ``amount`` is over the limit.

    Parameters
    ----------
    what : str
        The request, with the sizes it comes from (``"the simulation (t_end = 1e+07 s at dt = 0.001 s,
        1e+10 steps)"``).
    amount : float
        The estimate: bytes (``kind="memory"``) or integrator steps (``kind="work"``).
    how_to_raise : str
        What to change to make the request smaller (``"shorten t_end or raise dt"``).
    limit : float, optional
        The limit (default: the one in force, see :func:`resource_limits`).
    kind : {"memory", "work"}

    Examples
    --------
    >>> check_budget("the grid (10 points)", 80, "use fewer points")
    >>> check_budget("the grid (1e+10 points)", 8e10, "use fewer points")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    swingup.errors.ResourceLimitError: the grid (1e+10 points) would need about 74.5 GiB, more than the limit of 2 GiB; use fewer points, ...
    """
    if kind not in _KINDS:
        raise ConfigError(f"unknown budget kind {kind!r}; valid: {', '.join(_KINDS)}")
    lim = current_limit(kind, limit)
    if amount > lim:
        keyword, _ = _KINDS[kind]
        raise ResourceLimitError(
            f"{what} would need about {_amount(kind, amount)}, more than the limit of {_amount(kind, lim)}; "
            f"{how_to_raise}, or lift the limit ({keyword}=..., or --allow-large on the command line)"
        )


def linear_ops(ops: Callable[..., int], base: Mapping[str, int], at: Mapping[str, float]) -> float:
    """The size (operations) of a generated step at the sizes ``at``, from small builds.

    A step that unrolls a loop over each size grows linearly in it: ``ops(**base)`` plus, for each size,
    its distance from ``base`` times the growth of one unit (``ops`` with that size one above ``base``).
    This costs ``1 + len(base)`` builds at the smallest sizes, whatever ``at`` is. The first unit
    costs a little more than the next ones (common subexpressions), so the estimate errs high: by
    under 2 % on the simulation and apparatus steps.
    """
    b = ops(**base)
    total = float(b)
    for key, value in at.items():
        step = ops(**{**base, key: base[key] + 1}) - b
        total += max(0.0, float(value) - base[key]) * max(step, 0)
    return total
