"""The two-degree-of-freedom law, written once: ``u = sat(u_ref + K (x - x_ref))``, angle errors wrapped.

The law is defined by two small functions over the arithmetic of the caller (:class:`Arithmetic`):

* :func:`tracking_error`: ``e_j = x_j - x_ref_j``, wrapped to (-pi, pi] for the angle states
  (:func:`swingup._util.angles.wrap_with`);
* :func:`command`: ``u_k = u_ref_k + (K_k0 e_0 + K_k1 e_1 + ...)``, summed from ``j = 0`` on (the
  feed-forward alone when ``feedback`` is off), then saturated: below ``u_min`` it is ``u_min``, above
  ``u_max`` it is ``u_max`` (a NaN stays NaN, so a broken state is never hidden by the bounds);
* :func:`rate_limit`: the command kept within ``step`` of the last one sent (the same clamp), for a
  rig's rate limit ``|u_k - u_{k-1}| <= du_max * period``.

Three arithmetics evaluate them: Python floats (:data:`PYTHON`, the real-time controller
:class:`~swingup.control.TwoDofController`), CasADi expressions (:data:`CASADI`, the compiled
simulations and the apparatus, :func:`law_function`), and C text (:func:`render_c`, the generated
controller). They perform the same operations in the same order, so the three agree to the last bit
in double precision.

Examples
--------
>>> tracking_error([3.0], [-3.0], [True], PYTHON)[0] == 6.0 - 2 * 3.141592653589793
True
>>> command([1.0], [[-2.0, 0.5]], [0.5, 4.0], None, [1.5], True, PYTHON)  # 1 - 1 + 2, saturated at 1.5
[1.5]
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from .._util.angles import wrap_with


@dataclass(frozen=True)
class Arithmetic:
    """The operations the law needs beyond ``+ - * /``.

    Attributes
    ----------
    ceil : callable
        Rounding up (for the angle wrap).
    select : callable
        ``select(cond_lt, a, b, c, d)`` is ``c if a < b else d`` (the saturation).
    zero : object
        The zero the feedback sum starts from.
    """

    ceil: Callable[[Any], Any]
    select: Callable[[Any, Any, Any, Any], Any]
    zero: Any = 0.0


def _select_py(a: float, b: float, c: float, d: float) -> float:
    return c if a < b else d


PYTHON = Arithmetic(ceil=lambda v: math.ceil(v) if math.isfinite(v) else math.nan, select=_select_py)
"""The law on Python floats (the real-time path)."""


def _select_ca(a: Any, b: Any, c: Any, d: Any) -> Any:
    import casadi as ca

    return ca.if_else(a < b, c, d)


def _ceil_ca(v: Any) -> Any:
    import casadi as ca

    return ca.ceil(v)


CASADI = Arithmetic(ceil=_ceil_ca, select=_select_ca)
"""The law on CasADi expressions (the compiled loops)."""


def tracking_error(x: Sequence[Any], x_ref: Sequence[Any], angle_flags: Sequence[bool], ar: Arithmetic) -> list[Any]:
    """``x - x_ref`` element by element, wrapped to (-pi, pi] where ``angle_flags`` is set."""
    out = []
    for xj, rj, angle in zip(x, x_ref, angle_flags, strict=True):
        d = xj - rj
        out.append(wrap_with(d, ar.ceil) if angle else d)
    return out


def command(
    u_ref: Sequence[Any],
    K: Sequence[Sequence[Any]],
    e: Sequence[Any],
    u_min: Sequence[Any] | None,
    u_max: Sequence[Any] | None,
    feedback: bool,
    ar: Arithmetic,
) -> list[Any]:
    """``u_ref + K e`` (rows of ``K`` summed from the first column), then the bounds ``u_min``, ``u_max``."""
    out = []
    for k, uk in enumerate(u_ref):
        v = uk
        if feedback:
            acc = ar.zero
            for Kkj, ej in zip(K[k], e, strict=True):
                acc = acc + Kkj * ej
            v = uk + acc
        out.append(_clamp(v, None if u_min is None else u_min[k], None if u_max is None else u_max[k], ar))
    return out


def _clamp(v: Any, lo: Any, hi: Any, ar: Arithmetic) -> Any:
    """``v`` below ``lo`` is ``lo``, above ``hi`` is ``hi`` (a NaN stays NaN); ``None``: no bound."""
    if lo is not None:
        v = ar.select(v, lo, lo, v)
    if hi is not None:
        v = ar.select(hi, v, hi, v)
    return v


def rate_limit(u: Sequence[Any], u_last: Sequence[Any], step: Any, ar: Arithmetic) -> list[Any]:
    """Each ``u_k`` within ``[u_last_k - step, u_last_k + step]`` (the clamp of :func:`command`).

    >>> rate_limit([1.0, -3.0], [0.0, 0.0], 0.5, PYTHON)
    [0.5, -0.5]
    """
    return [_clamp(v, last - step, last + step, ar) for v, last in zip(u, u_last, strict=True)]


def law_function(angle_flags: Sequence[bool], n_inputs: int, *, name: str = "two_dof_law") -> Any:
    """The law as a CasADi function ``(x, x_ref, u_ref, K, feedback, u_min, u_max) -> u``.

    ``K`` is the ``(m, n)`` gain flattened column-major (CasADi's order); ``feedback`` is 0 or 1
    (0: the feed-forward alone); the bounds may be infinite.
    """
    import casadi as ca

    n, m = len(angle_flags), int(n_inputs)
    x, xr = ca.SX.sym("x", n), ca.SX.sym("x_ref", n)
    ur, Kv = ca.SX.sym("u_ref", m), ca.SX.sym("K", m * n)
    fb = ca.SX.sym("feedback")
    lo, hi = ca.SX.sym("u_min", m), ca.SX.sym("u_max", m)
    Km = ca.reshape(Kv, m, n)
    e = tracking_error([x[j] for j in range(n)], [xr[j] for j in range(n)], angle_flags, CASADI)
    closed = command([ur[k] for k in range(m)], [[Km[k, j] for j in range(n)] for k in range(m)], e,
                     [lo[k] for k in range(m)], [hi[k] for k in range(m)], True, CASADI)
    opened = command([ur[k] for k in range(m)], [], [], [lo[k] for k in range(m)], [hi[k] for k in range(m)], False, CASADI)
    u = [ca.if_else(fb != 0, c, o) for c, o in zip(closed, opened, strict=True)]
    return ca.Function(name, [x, xr, ur, Kv, fb, lo, hi], [ca.vertcat(*u)], ["x", "x_ref", "u_ref", "K", "feedback", "u_min", "u_max"], ["u"])


# ---------------------------------------------------------------------------------------------- C text
class CExpr:
    """A C expression as text, with the arithmetic of the law (for :func:`render_c`)."""

    def __init__(self, text: str, literal: Callable[[float], str]) -> None:
        self.text = text
        self._lit = literal

    def _wrap(self, other: Any) -> CExpr:
        if isinstance(other, CExpr):
            return other
        return CExpr(self._lit(float(other)), self._lit)

    def _op(self, op: str, other: Any, *, right: bool = False) -> CExpr:
        a, b = (self._wrap(other), self) if right else (self, self._wrap(other))
        return CExpr(f"({a.text} {op} {b.text})", self._lit)

    def __add__(self, o: Any) -> CExpr:
        return self._op("+", o)

    def __radd__(self, o: Any) -> CExpr:
        return self._op("+", o, right=True)

    def __sub__(self, o: Any) -> CExpr:
        return self._op("-", o)

    def __rsub__(self, o: Any) -> CExpr:
        return self._op("-", o, right=True)

    def __mul__(self, o: Any) -> CExpr:
        return self._op("*", o)

    def __rmul__(self, o: Any) -> CExpr:
        return self._op("*", o, right=True)

    def __truediv__(self, o: Any) -> CExpr:
        return self._op("/", o)

    def __str__(self) -> str:
        return self.text


def render_c(
    n: int,
    m: int,
    angle_flags: Sequence[bool],
    *,
    x: Callable[[int], str],
    x_ref: Callable[[int], str],
    u_ref: Callable[[int], str],
    K: Callable[[int, int], str],
    e: Callable[[int], str],
    out: Callable[[int], str],
    u_min: Callable[[int], str] | None,
    u_max: Callable[[int], str] | None,
    feedback: bool,
    literal: Callable[[float], str],
    ceil: str = "ceil",
) -> list[str]:
    """The law as C statements: ``e[j] = ...;`` for every state, then ``out[k] = ...;`` for every input.

    The arguments name the C lvalues and rvalues (``x(j) -> "x[3]"``); ``literal`` writes a number
    in the module's precision, ``ceil`` is ``ceil`` or ``ceilf``.
    """

    def sym(text: str) -> CExpr:
        return CExpr(text, literal)

    ar = Arithmetic(
        ceil=lambda v: sym(f"{ceil}({v})"),
        select=lambda a, b, c, d: sym(f"({a} < {b} ? {c} : {d})"),
        zero=sym(literal(0.0)),
    )
    lines: list[str] = []
    if feedback:
        for j, ej in enumerate(tracking_error([sym(x(j)) for j in range(n)], [sym(x_ref(j)) for j in range(n)], angle_flags, ar)):
            lines.append(f"{e(j)} = {ej};")
    uk = command(
        [sym(u_ref(k)) for k in range(m)],
        [[sym(K(k, j)) for j in range(n)] for k in range(m)] if feedback else [],
        [sym(e(j)) for j in range(n)] if feedback else [],
        None if u_min is None else [sym(u_min(k)) for k in range(m)],
        None if u_max is None else [sym(u_max(k)) for k in range(m)],
        feedback,
        ar,
    )
    lines += [f"{out(k)} = {v};" for k, v in enumerate(uk)]
    return lines


def render_c_rate_limit(
    m: int, *, u: Callable[[int], str], last: Callable[[int], str], step: str, literal: Callable[[float], str]
) -> list[str]:
    """:func:`rate_limit` as C statements ``u[k] = ...;`` (``u(k)``, ``last(k)``: the C lvalues; ``step``
    a C expression)."""
    ar = Arithmetic(ceil=lambda v: v, select=lambda a, b, c, d: CExpr(f"({a} < {b} ? {c} : {d})", literal))
    limited = rate_limit([CExpr(u(k), literal) for k in range(m)], [CExpr(last(k), literal) for k in range(m)], CExpr(step, literal), ar)
    return [f"{u(k)} = {v};" for k, v in enumerate(limited)]
