"""Equations of motion of the cart-pendulum family as LaTeX, from a sympy derivation.

The derivation here is a twin of :mod:`swingup.models.families.lagrange` written in sympy only (no CasADi):
the same kinetic energy, potential energy and Rayleigh dissipation function of the chain on a
kinematic cart (``x'' = u``), and Lagrange's equations in the mass-matrix form

.. math::

    M(q)\\,\\ddot q = f(q, \\dot q, u), \\qquad q = [\\phi_1, \\dots, \\phi_N]^T.

:func:`chain_equations` returns the symbolic ``M`` and ``f`` (and a numerical right-hand side
built from them, to compare the two derivations); :func:`equations_latex` prints them for a
:class:`~swingup.models.System` of the family.
"""

from __future__ import annotations

import numbers
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import sympy as sp
from sympy.simplify.fu import TR10i

from ..errors import ShapeError
from .system import System

_Term = tuple[int, tuple[sp.Expr, ...]]  # sign and factors of one printed term

_LINK_KEYS = ("L", "a", "m", "J", "d")


@dataclass(frozen=True, eq=False)
class ChainEquations:
    """Lagrange's equations of the N-link chain on a kinematic cart, in sympy.

    Attributes
    ----------
    n : int
        Number of links.
    q, dq, ddq : tuple of sympy.Symbol
        Link angles ``phi_i``, rates ``\\dot\\phi_i`` and accelerations ``\\ddot\\phi_i``.
    xc, dxc, u : sympy.Symbol
        Cart position ``x``, velocity ``\\dot x`` and acceleration (the input) ``u``.
    params : dict of str to sympy.Symbol
        Parameter symbols by the family's names (``"g"``, ``"L1"``, ``"a1"``, ...).
    T, V, R : sympy.Expr
        Kinetic energy, potential energy and Rayleigh dissipation function of the links.
    M : sympy.Matrix, shape (n, n)
        The mass matrix ``d^2 T / d\\dot q^2``, simplified.
    f : sympy.Matrix, shape (n, 1)
        The right-hand side of ``M(q) \\ddot q = f``, simplified.
    """

    n: int
    q: tuple[sp.Symbol, ...]
    dq: tuple[sp.Symbol, ...]
    ddq: tuple[sp.Symbol, ...]
    xc: sp.Symbol
    dxc: sp.Symbol
    u: sp.Symbol
    params: dict[str, sp.Symbol]
    T: sp.Expr
    V: sp.Expr
    R: sp.Expr
    M: sp.Matrix
    f: sp.Matrix
    _M_terms: tuple[tuple[_Term, ...], ...] = field(repr=False)
    _f_terms: tuple[tuple[tuple[_Term, ...], ...], ...] = field(repr=False)

    def numeric_rhs(self) -> Callable[[object, object, Mapping[str, float]], np.ndarray]:
        """A NumPy right-hand side ``rhs(x, u, params) -> xdot`` built from ``M`` and ``f``.

        ``x`` is the state ``[phi1, dphi1, ..., phiN, dphiN, x, dx]``, ``u`` the cart acceleration
        and ``params`` maps the family's parameter names to values. ``q''`` is obtained with
        :func:`numpy.linalg.solve`.
        """
        names = list(self.params)
        args = [*self.q, *self.dq, self.dxc, self.u, *(self.params[k] for k in names)]
        M_fun = sp.lambdify(args, self.M, modules="numpy")
        f_fun = sp.lambdify(args, self.f, modules="numpy")
        n = self.n

        def rhs(x: object, u: object, params: Mapping[str, float]) -> np.ndarray:
            xv = np.asarray(x, dtype=float).reshape(-1)
            if xv.shape != (2 * n + 2,):
                raise ShapeError(f"x must have 2n + 2 = {2 * n + 2} entries for {n} links, got {xv.shape}")
            uv = float(np.asarray(u, dtype=float).reshape(-1)[0])
            missing = [k for k in names if k not in params]
            if missing:
                raise ShapeError(f"parameters missing for a {n}-link chain: {missing}")
            vals = [*xv[0 : 2 * n : 2], *xv[1 : 2 * n : 2], xv[2 * n + 1], uv, *(float(params[k]) for k in names)]
            M = np.asarray(M_fun(*vals), dtype=float).reshape(n, n)
            f = np.asarray(f_fun(*vals), dtype=float).reshape(n)
            ddq = np.linalg.solve(M, f)
            out = np.empty(2 * n + 2)
            out[0 : 2 * n : 2] = xv[1 : 2 * n : 2]
            out[1 : 2 * n : 2] = ddq
            out[2 * n] = xv[2 * n + 1]
            out[2 * n + 1] = uv
            return out

        return rhs


@lru_cache(maxsize=8)
def chain_equations(n: int) -> ChainEquations:
    """Derive the equations of motion of the ``n``-link chain on a kinematic cart in sympy.

    Parameters
    ----------
    n : int
        Number of links, ``n >= 1``.

    Returns
    -------
    ChainEquations
        The symbols, energies, mass matrix and right-hand side.

    Raises
    ------
    ShapeError
        If ``n`` is not a positive integer.
    """
    if not isinstance(n, numbers.Integral) or isinstance(n, bool) or n < 1:
        raise ShapeError(f"the number of links n must be an integer >= 1, got {n!r}")
    n = int(n)
    idx = range(1, n + 1)
    q = tuple(sp.Symbol(f"phi_{i}", real=True) for i in idx)
    dq = tuple(sp.Symbol(f"phidot_{i}", real=True) for i in idx)
    ddq = tuple(sp.Symbol(f"phiddot_{i}", real=True) for i in idx)
    xc, dxc, u = sp.Symbol("x", real=True), sp.Symbol("xdot", real=True), sp.Symbol("u", real=True)
    g = sp.Symbol("g", positive=True)
    params: dict[str, sp.Symbol] = {"g": g}
    for i in idx:
        params[f"L{i}"] = sp.Symbol(f"L_{i}", positive=True)
        params[f"a{i}"] = sp.Symbol(f"a_{i}", nonnegative=True)
        params[f"m{i}"] = sp.Symbol(f"m_{i}", positive=True)
        params[f"J{i}"] = sp.Symbol(f"J_{i}", nonnegative=True)
        params[f"d{i}"] = sp.Symbol(f"d_{i}", nonnegative=True)

    # Kinematics: pivot of link i at (px, py) moving with (vx, vy); the cart pivot is at height 0.
    vx: sp.Expr = dxc
    vy: sp.Expr = sp.Integer(0)
    py: sp.Expr = sp.Integer(0)
    T: sp.Expr = sp.Integer(0)
    V: sp.Expr = sp.Integer(0)
    R: sp.Expr = sp.Integer(0)
    half = sp.Rational(1, 2)
    for k in range(n):
        i = k + 1
        L, a, m, J, d = (params[f"{key}{i}"] for key in _LINK_KEYS)
        s, c = sp.sin(q[k]), sp.cos(q[k])
        T += half * m * ((vx - a * c * dq[k]) ** 2 + (vy - a * s * dq[k]) ** 2) + half * J * dq[k] ** 2
        V += m * g * (py + a * c)
        R += half * d * (dq[k] - (dq[k - 1] if k > 0 else 0)) ** 2
        vx, vy, py = vx - L * c * dq[k], vy - L * s * dq[k], py + L * c
    Lag = T - V
    mom = [sp.diff(Lag, v) for v in dq]
    lengths = [params[f"L{i}"] for i in idx]
    M_terms = tuple(tuple(_product_term(sp.diff(mom[i], dq[j]), q, lengths) for j in range(n)) for i in range(n))
    f_terms = []
    for i in range(n):
        fi = sp.expand(
            sp.diff(Lag, q[i])
            - sum((sp.diff(mom[i], q[j]) * dq[j] for j in range(n)), sp.Integer(0))
            - sp.diff(mom[i], dxc) * u
            - sp.diff(R, dq[i])
        )
        f_terms.append(_row_terms(fi, i, q, dq, u, params))
    M = sp.Matrix(n, n, lambda i, j: _value(M_terms[i][j]))
    f = sp.Matrix([sp.Add(*(_value(t) for group in row for t in group)) for row in f_terms])
    return ChainEquations(
        n=n,
        q=q,
        dq=dq,
        ddq=ddq,
        xc=xc,
        dxc=dxc,
        u=u,
        params=params,
        T=T,
        V=V,
        R=R,
        M=M,
        f=f,
        _M_terms=M_terms,
        _f_terms=tuple(f_terms),
    )


def _value(term: _Term) -> sp.Expr:
    sign, factors = term
    return sign * sp.Mul(*factors)


def _product_term(c: sp.Expr, q: tuple[sp.Symbol, ...], lengths: list[sp.Symbol]) -> _Term:
    """Write ``c`` as ``sign * coefficient * trigonometric factor`` with the coefficient collected in the lengths.

    The entries of a chain's mass matrix and right-hand side are sums of ``k sin(a) sin(b) + k cos(a) cos(b)``
    and ``sin^2 + cos^2`` products; two targeted rewrites (``sin^2 -> 1 - cos^2``, then sympy's ``TR10i``,
    the sum-to-angle-difference rule) give the same forms as a general ``trigsimp`` at a third of its cost.
    """
    c = sp.expand(c)
    c = sp.expand(c.xreplace({sp.sin(v) ** 2: 1 - sp.cos(v) ** 2 for v in q}))
    c = sp.factor(TR10i(c))
    if c == 0:
        return (1, (sp.Integer(0),))
    coef, trig = c.as_independent(*q, as_Add=False)
    coef = sp.expand(coef)
    sign = 1
    if coef.could_extract_minus_sign():
        sign, coef = -1, -coef
    coef = sp.collect(coef, lengths)
    factors = tuple(fac for fac in (coef, trig) if fac != 1)
    return (sign, factors or (sp.Integer(1),))


def _row_terms(
    fi: sp.Expr,
    i: int,
    q: tuple[sp.Symbol, ...],
    dq: tuple[sp.Symbol, ...],
    u: sp.Symbol,
    params: Mapping[str, sp.Symbol],
) -> tuple[tuple[_Term, ...], ...]:
    """Split row ``i`` of ``f`` into groups of readable terms: centripetal, gravity and input, damping."""
    n = len(q)
    g = params["g"]
    lengths = [params[f"L{k + 1}"] for k in range(n)]
    keys = [v**2 for v in dq] + [g, u] + list(dq)
    coeffs = sp.collect(fi, keys, evaluate=False)
    if any(k not in keys for k in coeffs):
        # Not of the expected form: print the row as one simplified expression.
        return (((1, (sp.factor(sp.trigsimp(fi)),)),),)
    centripetal: list[_Term] = []
    forcing: list[_Term] = []
    for v in dq:
        sign, factors = _product_term(coeffs.get(v**2, sp.Integer(0)), q, lengths)
        if factors != (sp.Integer(0),):
            centripetal.append((sign, factors + (v**2,)))
    sg, fg = _product_term(coeffs.get(g, sp.Integer(0)), q, lengths)
    su, fu = _product_term(coeffs.get(u, sp.Integer(0)), q, lengths)
    sin_i, cos_i = sp.sin(q[i]), sp.cos(q[i])
    if sg == su and fg[-1] == sin_i and fu[-1] == cos_i and fg[:-1] == fu[:-1]:
        # The cart acceleration acts like a horizontal gravity: k (g sin(phi_i) + u cos(phi_i)).
        forcing.append((sg, fg[:-1] + (sp.Add(g * sin_i, u * cos_i, evaluate=False),)))
    else:
        for sign, factors, sym in ((sg, fg, g), (su, fu, u)):
            if factors != (sp.Integer(0),):
                forcing.append((sign, factors + (sym,)))
    # Damping on the relative joint rates: -d_i (phi_i' - phi_{i-1}') + d_{i+1} (phi_{i+1}' - phi_i').
    damping: list[_Term] = []
    d_i = params[f"d{i + 1}"]
    damping.append((-1, (d_i, sp.Add(dq[i], -dq[i - 1], evaluate=False) if i > 0 else dq[i])))
    if i + 1 < n:
        damping.append((1, (params[f"d{i + 2}"], sp.Add(dq[i + 1], -dq[i], evaluate=False))))
    collected = sp.Add(*(coeffs.get(v, sp.Integer(0)) * v for v in dq))
    if sp.expand(sp.Add(*(_value(t) for t in damping)) - collected) != 0:
        damping = []
        for v in dq:
            sign, factors = _product_term(coeffs.get(v, sp.Integer(0)), q, lengths)
            if factors != (sp.Integer(0),):
                damping.append((sign, factors + (v,)))
    return tuple(tuple(group) for group in (centripetal, forcing, damping) if group)


# ---------------------------------------------------------------------------------------- LaTeX
_TEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "{": r"\{",
    "}": r"\}",
    "$": r"\$",
    "&": r"\&",
    "#": r"\#",
    "^": r"\textasciicircum{}",
    "_": r"\_",
    "%": r"\%",
    "~": r"\textasciitilde{}",
}


def tex_escape(text: object) -> str:
    r"""Plain text for a LaTeX document: the one way a name gets into the LaTeX this module writes.

    LaTeX's special characters are escaped (``_`` becomes ``\_``, ``\`` becomes
    ``\textbackslash{}``, ...) and every character that is not printable (line breaks, tabs, other
    control and separator characters) becomes ``?``, so the result stays on its line: it can
    neither end a comment nor start a command.

    Examples
    --------
    >>> print(tex_escape("cart_pendulum_2"))
    cart\_pendulum\_2
    >>> print(tex_escape("a\rb}"))
    a?b\}
    """
    return "".join(_TEX_SPECIAL.get(ch, ch if ch.isprintable() else "?") for ch in str(text))


def _tex(expr: sp.Expr) -> str:
    """LaTeX of ``expr`` with the order of the arguments as built (no re-sorting)."""
    return sp.latex(expr, order="none")


def _term_tex(factors: tuple[sp.Expr, ...]) -> str:
    """LaTeX of a product of factors; sums among several factors get parentheses."""
    parts = []
    for fac in factors:
        t = _tex(fac)
        if isinstance(fac, sp.Add) and len(factors) > 1:
            t = f"\\left({t}\\right)"
        parts.append(t)
    return " ".join(parts)


def _sum_tex(terms: tuple[_Term, ...], fix: Callable[[sp.Expr], sp.Expr], *, leading: bool = True) -> str:
    """LaTeX of a signed sum of terms; ``leading=False`` writes a ``+`` before a positive first term."""
    out = ""
    for sign, factors in terms:
        factors = tuple(fix(fac) for fac in factors)
        if any(fac == 0 for fac in factors):
            continue
        num = [fac for fac in factors if fac.is_number]
        if num and len(factors) > 1:
            # Numeric mode: merge the numbers into one leading coefficient.
            value = sp.Mul(*num) * sign
            sign = -1 if value < 0 else 1
            rest = tuple(fac for fac in factors if not fac.is_number)
            factors = (abs(value),) + rest if abs(value) != 1 else rest
        body = _term_tex(factors)
        if not out and leading:
            out = f"- {body}" if sign < 0 else body
        else:
            out += f" - {body}" if sign < 0 else f" + {body}"
    return out.lstrip() or "0"


def _row_tex(groups: tuple[tuple[_Term, ...], ...], fix: Callable[[sp.Expr], sp.Expr], brk: str) -> str:
    """One row of ``f``, its groups of terms separated by ``brk`` (a space or a line break)."""
    parts = []
    for k, group in enumerate(groups):
        t = _sum_tex(group, fix, leading=k == 0)
        if t != "0":
            parts.append(t)
    return brk.join(parts) if parts else "0"


def _chain_of(system: Any, what: str) -> tuple[int, Any]:
    """The number of links and the sympy derivation of a cart-pendulum ``system`` (or a clear error)."""
    from .families.cart_pendulum import is_cart_pendulum

    if not is_cart_pendulum(system) or "n_links" not in system.info:
        raise ShapeError(f"{what} needs a cart-pendulum system (built by cart_pendulum() or a preset), got {system.name!r}")
    n = int(system.info["n_links"])
    eq = chain_equations(n)
    missing = [k for k in eq.params if k not in system.param_names]
    if missing:
        raise ShapeError(f"system {system.name!r} lacks the cart-pendulum parameters {missing}")
    return n, eq


def equations_latex(system: System, *, numeric: bool = False, digits: int = 4) -> str:
    """The equations of motion of a cart-pendulum system as a LaTeX fragment.

    The fragment gives the mass-matrix form ``M(q) q'' = f(q, q', u)`` as a ``bmatrix`` equation,
    the entries of ``M`` and ``f`` in an ``align`` block and the state derivative ``xdot``. It needs
    the ``amsmath`` package.

    Parameters
    ----------
    system : System
        A member of the cart-pendulum family (:func:`~swingup.models.families.cart_pendulum.is_cart_pendulum`).
    numeric : bool, optional
        Substitute the system's parameter values (rounded to ``digits`` significant digits) instead
        of printing the parameter symbols ``L_i, a_i, m_i, J_i, d_i, g``.
    digits : int, optional
        Significant digits of the numbers when ``numeric`` is true.

    Returns
    -------
    str
        LaTeX source (no document preamble).

    Raises
    ------
    ShapeError
        If ``system`` is not a cart-pendulum system.
    """
    n, eq = _chain_of(system, "equations_latex")
    if digits < 1:
        raise ShapeError(f"digits must be >= 1, got {digits}")

    def fix(expr: sp.Expr) -> sp.Expr:
        if not numeric:
            return expr
        vals = system.params
        return expr.xreplace({s: sp.Float(vals[k], digits) for k, s in eq.params.items()})

    ddq_tex = r" \\ ".join(_tex(v) for v in eq.ddq)
    lines = [
        f"% Equations of motion of '{tex_escape(system.name)}': {n}-link pendulum on a cart driven by its acceleration u.",
        r"% Absolute link angles from the upright vertical; joint damping on the relative rates.",
    ]
    if n == 1:
        lines += [
            r"\begin{equation}",
            f"  \\left({_sum_tex(eq._M_terms[0][0:1], fix)}\\right) {_tex(eq.ddq[0])} = {_row_tex(eq._f_terms[0], fix, ' ')}",
            r"\end{equation}",
        ]
    else:
        Mrows = r" \\ ".join(" & ".join(f"M_{{{i + 1}{j + 1}}}" for j in range(n)) for i in range(n))
        frows = r" \\ ".join(f"f_{{{i + 1}}}" for i in range(n))
        lines += [
            r"\begin{equation}",
            f"  \\begin{{bmatrix}} {Mrows} \\end{{bmatrix}}",
            f"  \\begin{{bmatrix}} {ddq_tex} \\end{{bmatrix}}",
            f"  = \\begin{{bmatrix}} {frows} \\end{{bmatrix}}",
            r"\end{equation}",
            r"with $M_{ji} = M_{ij}$ and",
            r"\begin{align}",
        ]
        brk = " \\nonumber \\\\\n  &\\quad "
        body = []
        for i in range(n):
            for j in range(i, n):
                body.append(f"  M_{{{i + 1}{j + 1}}} &= {_sum_tex(eq._M_terms[i][j : j + 1], fix)}")
        for i in range(n):
            body.append(f"  f_{{{i + 1}}} &= {_row_tex(eq._f_terms[i], fix, brk)}")
        lines.append(" \\\\\n".join(body))
        lines.append(r"\end{align}")
    states, derivs = [], []
    for i in range(n):
        states += [_tex(eq.q[i]), _tex(eq.dq[i])]
        derivs += [_tex(eq.dq[i]), _tex(eq.ddq[i])]
    states += [_tex(eq.xc), _tex(eq.dxc)]
    derivs += [_tex(eq.dxc), _tex(eq.u)]
    sep = r" \\ "
    states_tex, derivs_tex = sep.join(states), sep.join(derivs)
    lines += [
        r"and the state derivative",
        r"\begin{equation}",
        f"  \\frac{{\\mathrm{{d}}}}{{\\mathrm{{d}}t}} \\begin{{bmatrix}} {states_tex} \\end{{bmatrix}}",
        f"  = \\begin{{bmatrix}} {derivs_tex} \\end{{bmatrix}}.",
        r"\end{equation}",
    ]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------- mathtext
_MATHTEXT_FIXES = (
    ("\\operatorname", "\\mathrm"),
    ("\\nonumber", ""),
    ("&", ""),
)


_ONE_TOKEN = re.compile(r"([_^])\{([A-Za-z0-9])\}")
_TRIG_ARG = re.compile(r"\\(sin|cos)\{\(([^{}()]*)\)\}")
_OP_AFTER_FACTOR = re.compile(r"(?<=[A-Za-z0-9})]) \\(sin|cos)\b")


def _mathtext(tex: str) -> str:
    """Rewrite sympy's LaTeX of one line for matplotlib's mathtext.

    The constructs mathtext does not know are replaced; then, as mathtext's parser is slow on
    groups, ``x_{1}`` becomes ``x_1`` and, in a line without fractions (where no delimiter needs
    to grow), ``\\left( .. \\right)`` become plain parentheses and ``\\sin{(a)}`` becomes ``\\sin(a)``.
    A thin space goes before ``\\sin`` and ``\\cos`` after a factor, as in LaTeX.
    """
    for old, new in _MATHTEXT_FIXES:
        tex = tex.replace(old, new)
    tex = _ONE_TOKEN.sub(r"\1\2", " ".join(tex.split()))
    if "frac" not in tex:
        tex = tex.replace("\\left(", "(").replace("\\right)", ")")
        tex = _TRIG_ARG.sub(lambda m: f"\\{m.group(1)}({m.group(2).strip()})", tex)
    # mathtext puts no space before an operator name that follows a factor (LaTeX puts a thin one).
    return _OP_AFTER_FACTOR.sub(lambda m: f" \\,\\{m.group(1)}", tex)


def _chunks(terms: tuple[_Term, ...], size: int) -> list[tuple[_Term, ...]]:
    return [terms[k : k + size] for k in range(0, len(terms), size)] or [terms]


def _row_lines(
    lhs: str, groups: tuple[tuple[_Term, ...], ...], fix: Callable[[sp.Expr], sp.Expr], per_line: int
) -> str:
    """``lhs = row`` in lines of at most ``per_line`` terms; continuation lines start with ``\\qquad``.

    The groups of terms (centripetal, forcing, damping) are kept together on a line where they fit.
    """
    packed: list[tuple[_Term, ...]] = []
    current: tuple[_Term, ...] = ()
    for group in groups:
        for chunk in _chunks(group, per_line):
            if current and len(current) + len(chunk) > per_line:
                packed.append(current)
                current = ()
            current += chunk
    if current:
        packed.append(current)
    lines: list[str] = []
    for terms in packed:
        t = _sum_tex(terms, fix, leading=not lines)
        if t != "0":
            lines.append(t)
    if not lines:
        lines = ["0"]
    first = f"{lhs} = {lines[0]}"
    return "\n".join(_mathtext(s) for s in [first, *(f"\\qquad {s}" for s in lines[1:])])


def equation_lines(system: System, *, numeric: bool = False, digits: int = 4, per_line: int = 2) -> list[str]:
    """The equations of motion of a cart-pendulum system as strings for matplotlib's mathtext.

    The same equations as :func:`equations_latex`, written without ``align`` or ``bmatrix``
    environments so that each one can be typeset on its own (for instance with
    :func:`matplotlib.mathtext.math_to_image` after wrapping a line in ``$...$``). In order:

    * for ``n > 1`` links, row ``i`` of the mass-matrix form,
      ``M_i1 phi_1'' + ... + M_in phi_n'' = f_i``; then the entries ``M_ij = ...`` for ``j >= i``
      (``M`` is symmetric) and the right-hand sides ``f_i = ...``;
    * for one link, the single equation ``M_11 phi_1'' = f_1`` with both sides written out;
    * the state derivative ``d/dt (phi_1, phi_1', ..., x, x') = (phi_1', phi_1'', ..., x', u)``.

    Parameters
    ----------
    system : System
        A member of the cart-pendulum family (:func:`~swingup.models.families.cart_pendulum.is_cart_pendulum`).
    numeric : bool, optional
        Substitute the system's parameter values (rounded to ``digits`` significant digits).
    digits : int, optional
        Significant digits of the numbers when ``numeric`` is true.
    per_line : int, optional
        A long right-hand side is broken after this many terms.

    Returns
    -------
    list of str
        One entry per equation, without the ``$`` delimiters. An entry broken into several lines
        holds them separated by ``"\\n"``; each line is a complete mathtext expression, the
        continuation lines starting with ``\\qquad``.

    Raises
    ------
    ShapeError
        If ``system`` is not a cart-pendulum system, or ``digits`` or ``per_line`` is below 1.

    Examples
    --------
    >>> from swingup.models import triple_pendulum
    >>> lines = equation_lines(triple_pendulum())
    >>> print(lines[0])
    M_{11} \\ddot{\\phi}_1 + M_{12} \\ddot{\\phi}_2 + M_{13} \\ddot{\\phi}_3 = f_1
    >>> print(lines[3])
    M_{11} = J_1 + m_1 a_1^2 + L_1^2 (m_2 + m_3)
    """
    n, eq = _chain_of(system, "equation_lines")
    if digits < 1 or per_line < 1:
        raise ShapeError(f"digits and per_line must be >= 1, got {digits} and {per_line}")

    def fix(expr: sp.Expr) -> sp.Expr:
        if not numeric:
            return expr
        vals = system.params
        return expr.xreplace({s: sp.Float(vals[k], digits) for k, s in eq.params.items()})

    out: list[str] = []
    if n == 1:
        lhs = f"\\left({_sum_tex(eq._M_terms[0][0:1], fix)}\\right) {_tex(eq.ddq[0])}"
        out.append(_row_lines(lhs, eq._f_terms[0], fix, per_line))
    else:
        for i in range(n):
            row = " + ".join(f"M_{{{i + 1}{j + 1}}} {_tex(eq.ddq[j])}" for j in range(n))
            out.append(_mathtext(f"{row} = f_{{{i + 1}}}"))
        for i in range(n):
            for j in range(i, n):
                out.append(_mathtext(f"M_{{{i + 1}{j + 1}}} = {_sum_tex(eq._M_terms[i][j : j + 1], fix)}"))
        for i in range(n):
            out.append(_row_lines(f"f_{{{i + 1}}}", eq._f_terms[i], fix, per_line))
    states, derivs = [], []
    for i in range(n):
        states += [_tex(eq.q[i]), _tex(eq.dq[i])]
        derivs += [_tex(eq.dq[i]), _tex(eq.ddq[i])]
    states += [_tex(eq.xc), _tex(eq.dxc)]
    derivs += [_tex(eq.dxc), _tex(eq.u)]
    out.append(
        _mathtext(
            f"\\dfrac{{\\mathrm{{d}}}}{{\\mathrm{{d}}t}} \\left({', '.join(states)}\\right)"
            f" = \\left({', '.join(derivs)}\\right)"
        )
    )
    return out
