"""The :class:`System`: a symbolic right-hand side ``xdot = f(x, u, p)`` with compiled numerics.

A system holds CasADi SX symbols for its state ``x``, input ``u`` and parameters ``p``, the symbolic
right-hand side, and compiled functions for ``f`` and its exact Jacobians ``A = df/dx``,
``B = df/du``. Parameters stay symbolic, so a plant with other parameter values (mismatch, tuning)
reuses the same compiled functions: :meth:`System.with_params` only swaps the numeric values.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import casadi as ca
import numpy as np

from .._util.checks import as_vector, index_of
from .._util.names import check_identifier
from ..errors import ShapeError

__all__ = ["System"]


@dataclass(frozen=True, eq=False)
class System:
    """A continuous-time nonlinear system ``xdot = f(x, u, p)``.

    Build one with :meth:`System.from_expressions` (CasADi SX expressions) or
    :meth:`System.from_callable` (a Python function of symbols); the cart-pendulum presets live in
    :mod:`swingup.models.families.cart_pendulum`.

    Attributes
    ----------
    name : str
        A short name used in reports and output folders.
    state_names, input_names, param_names : tuple of str
        Names in the order of the vectors ``x``, ``u`` and ``p``: identifiers (ASCII letters, digits
        and ``_``, not starting with a digit, at most 64 characters), unique within each tuple. They
        are printed into generated C, LaTeX and HTML, so anything else raises :class:`ShapeError`.
    param_values : ndarray
        The nominal parameter values, in the order of ``param_names``.
    angle_states : tuple of bool
        ``True`` for states that are angles: their tracking errors are wrapped to (-pi, pi].
    info : dict
        Free-form description (for the cart-pendulum family: ``{"family": "cart_pendulum", ...}``).

    Examples
    --------
    >>> import casadi as ca
    >>> from swingup.models import System
    >>> def rhs(x, u, p):
    ...     return ca.vertcat(x[1], -p["k"] * x[0] + u[0])
    >>> osc = System.from_callable(rhs, states=["q", "dq"], inputs=["F"], params={"k": 4.0})
    >>> osc.f([1.0, 0.0], [0.0]).tolist()
    [0.0, -4.0]
    """

    name: str
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    param_names: tuple[str, ...]
    param_values: np.ndarray
    angle_states: tuple[bool, ...]
    x_sym: ca.SX = field(repr=False)
    u_sym: ca.SX = field(repr=False)
    p_sym: ca.SX = field(repr=False)
    f_expr: ca.SX = field(repr=False)
    info: Mapping[str, Any] = field(default_factory=dict, repr=False)
    _fun: ca.Function = field(init=False, repr=False)
    _jac: ca.Function = field(init=False, repr=False)
    _kernels: dict = field(default_factory=dict, repr=False, compare=False)

    # ------------------------------------------------------------------ construction
    def __post_init__(self) -> None:
        n, m, q = self.x_sym.numel(), self.u_sym.numel(), self.p_sym.numel()
        if len(self.state_names) != n:
            raise ShapeError(f"{len(self.state_names)} state names for {n} states")
        if len(self.input_names) != m:
            raise ShapeError(f"{len(self.input_names)} input names for {m} inputs")
        if len(self.param_names) != q:
            raise ShapeError(f"{len(self.param_names)} parameter names for {q} parameters")
        if len(self.angle_states) != n:
            raise ShapeError(f"angle_states must have one flag per state ({n}), got {len(self.angle_states)}")
        if self.f_expr.shape != (n, 1):
            raise ShapeError(f"the right-hand side must be a column of {n} expressions, got shape {self.f_expr.shape}")
        for names, kind in ((self.state_names, "state"), (self.input_names, "input"), (self.param_names, "parameter")):
            if len(set(names)) != len(names):
                raise ShapeError(f"{kind} names must be unique, got {names}")
            for name in names:  # names are printed into generated C, LaTeX and HTML: identifiers only
                check_identifier(name, f"{kind} name", error=ShapeError)
        pv = np.asarray(self.param_values, dtype=float).reshape(-1)
        if pv.shape != (q,):
            raise ShapeError(f"param_values must have {q} entries, got {pv.shape}")
        object.__setattr__(self, "param_values", pv)
        free = set(ca.symvar(self.f_expr)) if hasattr(ca, "symvar") else set()
        known = {str(s) for s in ca.symvar(ca.vertcat(self.x_sym, self.u_sym, self.p_sym))}
        unknown = sorted(str(s) for s in free if str(s) not in known)
        if unknown:
            raise ShapeError(f"the right-hand side uses symbols that are not states, inputs or parameters: {unknown}")
        A = ca.jacobian(self.f_expr, self.x_sym)
        B = ca.jacobian(self.f_expr, self.u_sym)
        object.__setattr__(
            self, "_fun", ca.Function("f", [self.x_sym, self.u_sym, self.p_sym], [self.f_expr], ["x", "u", "p"], ["xdot"])
        )
        object.__setattr__(
            self, "_jac", ca.Function("AB", [self.x_sym, self.u_sym, self.p_sym], [A, B], ["x", "u", "p"], ["A", "B"])
        )

    @classmethod
    def from_expressions(
        cls,
        x: ca.SX,
        u: ca.SX,
        p: ca.SX,
        f: ca.SX,
        *,
        state_names: Sequence[str],
        input_names: Sequence[str],
        param_names: Sequence[str],
        param_values: Sequence[float],
        angles: Sequence[str] | Sequence[bool] = (),
        name: str = "system",
        info: Mapping[str, Any] | None = None,
    ) -> "System":
        """Build a system from CasADi SX column vectors ``x, u, p`` and the right-hand side ``f``.

        ``angles`` lists the names (or gives one flag per state) of the states that are angles.
        """
        n = x.numel()
        flags = _angle_flags(angles, tuple(state_names), n)
        return cls(
            name=name,
            state_names=tuple(state_names),
            input_names=tuple(input_names),
            param_names=tuple(param_names),
            param_values=np.asarray(param_values, dtype=float),
            angle_states=flags,
            x_sym=x,
            u_sym=u,
            p_sym=p,
            f_expr=ca.vertcat(*[f[i] for i in range(f.numel())]) if f.shape[1] != 1 else f,
            info=dict(info or {}),
        )

    @classmethod
    def from_callable(
        cls,
        rhs: Callable[[ca.SX, ca.SX, Mapping[str, ca.SX]], Any],
        *,
        states: Sequence[str],
        inputs: Sequence[str],
        params: Mapping[str, float] | None = None,
        angles: Sequence[str] = (),
        name: str = "system",
        info: Mapping[str, Any] | None = None,
    ) -> "System":
        """Build a system from a Python function ``rhs(x, u, p)``.

        ``x`` and ``u`` are CasADi SX column vectors (index them, ``x[0]``), ``p`` maps each parameter
        name to its symbol. Use ``casadi.sin``/``casadi.cos`` (or ``numpy.sin``, which dispatches to
        CasADi) inside. The function returns a list or a column of ``len(states)`` expressions.

        The built model is checked against the function itself: it must have no NaN in it, and at
        a few points (seeded, so the check is the same on every call) it must give what ``rhs`` gives
        on plain numbers. Both fail when something in ``rhs`` turned a symbol into a number
        (``math.sin``, ``float()``, ...), which would otherwise give a model that silently computes NaN
        or ignores a state.

        Raises
        ------
        ShapeError
            For a right-hand side of the wrong size, one that reads a parameter that ``params`` does
            not give (the message names it), one that cannot be evaluated on symbols, or one whose
            model computes NaN or differs from ``rhs`` on numbers (the message says what to write).
        """
        params = dict(params or {})
        x = ca.SX.sym("x", len(states))
        u = ca.SX.sym("u", len(inputs))
        psyms = [ca.SX.sym(k) for k in params]
        p = ca.vertcat(*psyms) if psyms else ca.SX(0, 1)
        out = _evaluate_rhs(rhs, x, u, dict(zip(params.keys(), psyms)))
        f = _to_column(out, len(states))
        _check_rhs(rhs, f, x, u, p, tuple(states), params)
        return cls.from_expressions(
            x,
            u,
            p,
            f,
            state_names=states,
            input_names=inputs,
            param_names=list(params.keys()),
            param_values=list(params.values()),
            angles=angles,
            name=name,
            info=info,
        )

    # ------------------------------------------------------------------ sizes and names
    @property
    def n_states(self) -> int:
        """Number of states ``n``."""
        return int(self.x_sym.numel())

    @property
    def n_inputs(self) -> int:
        """Number of inputs ``m``."""
        return int(self.u_sym.numel())

    @property
    def angle_mask(self) -> np.ndarray:
        """Boolean mask of the angle states."""
        return np.asarray(self.angle_states, dtype=bool)

    def rate_pairs(self) -> list[tuple[int, int]]:
        """Pairs ``(i, j)`` where ``d/dt x_i = x_j`` exactly: state ``j`` is the rate of position ``i``.

        Read off the symbolic model (for the cart pendulum: ``dphi_k`` and ``dx``), not off the names.
        """

        def build() -> list[tuple[int, int]]:
            out = []
            for i in range(self.n_states):
                for j in range(self.n_states):
                    if ca.is_equal(self.f_expr[i], self.x_sym[j], 1):
                        out.append((i, j))
                        break
            return out

        return list(self.kernel("rate_pairs", build))

    @property
    def rate_mask(self) -> np.ndarray:
        """Boolean mask of the states that are the rate of another state (see :meth:`rate_pairs`)."""
        mask = np.zeros(self.n_states, dtype=bool)
        for _, j in self.rate_pairs():
            mask[j] = True
        return mask

    def state_index(self, name: str) -> int:
        """Index of a state by name."""
        return index_of(self.state_names, name, "state")

    def input_index(self, name: str) -> int:
        """Index of an input by name."""
        return index_of(self.input_names, name, "input")

    @property
    def params(self) -> dict[str, float]:
        """The nominal parameters as a name -> value mapping."""
        return {k: float(v) for k, v in zip(self.param_names, self.param_values)}

    def with_params(self, **values: float) -> "System":
        """A copy with some parameter values changed (the symbolic model is shared).

        Raises
        ------
        ShapeError
            For a name that is not a parameter of this system.
        """
        pv = self.param_values.copy()
        for k, v in values.items():
            pv[index_of(self.param_names, k, "parameter")] = float(v)
        return System(
            name=self.name,
            state_names=self.state_names,
            input_names=self.input_names,
            param_names=self.param_names,
            param_values=pv,
            angle_states=self.angle_states,
            x_sym=self.x_sym,
            u_sym=self.u_sym,
            p_sym=self.p_sym,
            f_expr=self.f_expr,
            info=self.info,
            _kernels=self._kernels,
        )

    # ------------------------------------------------------------------ numerics
    @property
    def casadi_f(self) -> ca.Function:
        """The compiled CasADi function ``(x, u, p) -> xdot``."""
        return self._fun

    @property
    def casadi_jacobians(self) -> ca.Function:
        """The compiled CasADi function ``(x, u, p) -> (A, B)``."""
        return self._jac

    def _p(self, p: object | None) -> np.ndarray:
        return self.param_values if p is None else as_vector(p, self.p_sym.numel(), "p")

    def f(self, x: object, u: object, p: object | None = None) -> np.ndarray:
        """Evaluate the right-hand side at one point; returns ``xdot`` of shape (n,)."""
        xv = as_vector(x, self.n_states, "x")
        uv = as_vector(u, self.n_inputs, "u")
        return np.asarray(self._fun(xv, uv, self._p(p))).reshape(-1)

    def linearize(self, x: object, u: object, p: object | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Exact Jacobians ``A = df/dx`` (n, n) and ``B = df/du`` (n, m) at one point."""
        xv = as_vector(x, self.n_states, "x")
        uv = as_vector(u, self.n_inputs, "u")
        A, B = self._jac(xv, uv, self._p(p))
        return np.asarray(A), np.asarray(B).reshape(self.n_states, self.n_inputs)

    def f_many(self, X: np.ndarray, U: np.ndarray, p: object | None = None) -> np.ndarray:
        """Evaluate ``f`` at many points: ``X`` (N, n), ``U`` (N, m) -> (N, n)."""
        X, U = self._batch(X, U)
        if X.shape[0] == 0:
            return np.zeros((0, self.n_states))
        out = self.kernel(f"f_map_{X.shape[0]}", lambda: self._fun.map(X.shape[0]))(X.T, U.T, self._p(p))
        return np.asarray(out).T

    def linearize_many(
        self, X: np.ndarray, U: np.ndarray, p: object | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Jacobians at many points: returns ``A`` (N, n, n) and ``B`` (N, n, m)."""
        X, U = self._batch(X, U)
        N, n, m = X.shape[0], self.n_states, self.n_inputs
        A, B = self.kernel(f"jac_map_{N}", lambda: self._jac.map(N))(X.T, U.T, self._p(p))
        # CasADi's map concatenates the per-point matrices horizontally: (n, N * n)
        A = np.asarray(A).reshape(n, N, n).transpose(1, 0, 2)
        B = np.asarray(B).reshape(n, N, m).transpose(1, 0, 2)
        return A, B

    def _batch(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        if X.ndim != 2 or X.shape[1] != self.n_states:
            raise ShapeError(f"X must have shape (N, {self.n_states}), got {X.shape}")
        if U.ndim == 1 and self.n_inputs == 1:
            U = U[:, None]
        if U.shape != (X.shape[0], self.n_inputs):
            raise ShapeError(f"U must have shape ({X.shape[0]}, {self.n_inputs}), got {U.shape}")
        return X, U

    def params_json(self) -> str:
        """The parameters as JSON (the cart-pendulum family uses ``{"g":..,"links":[..]}``)."""
        builder = self.info.get("params_json")
        if callable(builder):
            return str(builder(self.params))
        return json.dumps(self.params)

    @property
    def structure_key(self) -> str:
        """A hash of the symbolic model (the same for copies that differ only in parameter values)."""
        key = self._kernels.get("__key__")
        if key is None:
            text = f"{self.n_states}|{self.n_inputs}|{self.f_expr}"
            key = hashlib.sha1(text.encode()).hexdigest()[:12]
            self._kernels["__key__"] = key
        return str(key)

    def kernel(self, name: str, build: Callable[[], Any]) -> Any:
        """A compiled helper of this model, built once by ``build()`` and shared by parameter copies."""
        if name not in self._kernels:
            self._kernels[name] = build()
        return self._kernels[name]

    def __repr__(self) -> str:
        return (
            f"System({self.name!r}, states={list(self.state_names)}, inputs={list(self.input_names)}, "
            f"params={self.params})"
        )


def _angle_flags(angles: Sequence[str] | Sequence[bool], names: tuple[str, ...], n: int) -> tuple[bool, ...]:
    angles = list(angles)
    if angles and all(isinstance(a, (bool, np.bool_)) for a in angles):
        if len(angles) != n:
            raise ShapeError(f"angle flags must have one entry per state ({n}), got {len(angles)}")
        return tuple(bool(a) for a in angles)
    flags = [False] * n
    for a in angles:
        flags[index_of(names, str(a), "state")] = True
    return tuple(flags)


_SYMPY_TO_CASADI = {
    "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "asin": ca.asin, "acos": ca.acos, "atan": ca.atan,
    "atan2": ca.atan2, "sinh": ca.sinh, "cosh": ca.cosh, "tanh": ca.tanh, "exp": ca.exp, "log": ca.log,
    "sqrt": ca.sqrt, "Abs": ca.fabs, "sign": ca.sign, "Min": ca.fmin, "Max": ca.fmax, "pi": np.pi,
}


def _has_sympy(out: Any) -> bool:
    """Whether ``out`` holds sympy objects (sympy's ``sin`` of a CasADi symbol gives ``nan``, silently)."""
    sympy = sys.modules.get("sympy")
    if sympy is None:
        return False
    items = out if isinstance(out, (list, tuple)) else [out]
    return any(isinstance(e, sympy.Basic) for e in items)


WRITE_WITH_SYMBOLS = (
    "write it with casadi's functions (casadi.sin, casadi.cos, casadi.sqrt, ...; numpy.sin works too) or "
    "sympy's, not math.sin/math.sqrt or float() on the entries of x and u, and casadi.if_else/fmax/fmin "
    "instead of if/max/min on them"
)
"""What a right-hand side that did not survive symbols should be written with."""


def _missing_parameter(exc: BaseException, pmap: Mapping[str, Any]) -> ShapeError | None:
    """The error for ``p["name"]`` of a parameter that is not given (``None`` for other errors)."""
    if isinstance(exc, KeyError) and exc.args and isinstance(exc.args[0], str) and exc.args[0] not in pmap:
        given = ", ".join(pmap) if pmap else "none"
        return ShapeError(
            f"the right-hand side reads the parameter {exc.args[0]!r}, which params does not give (given: {given}); "
            f"add it: params={{..., {exc.args[0]!r}: value}}"
        )
    return None


def _evaluate_rhs(rhs: Callable[..., Any], x: ca.SX, u: ca.SX, pmap: Mapping[str, ca.SX]) -> Any:
    """``rhs`` on CasADi columns; else on lists of scalars (for ``x1, x2 = x``); else on sympy
    symbols, whose expressions are converted to CasADi (for sympy's ``sin``/``cos``)."""
    xs = [x[i] for i in range(x.numel())]
    us = [u[i] for i in range(u.numel())]
    for args in ((x, u, pmap), (xs, us, pmap)):
        try:
            out = rhs(*args)
        except Exception as exc:  # noqa: BLE001 - the next way of writing a model is tried
            missing = _missing_parameter(exc, pmap)
            if missing is not None:
                raise missing from None
            continue
        if not _has_sympy(out):
            return out
    import sympy

    sx = sympy.symbols(f"x0:{len(xs)}")
    su = sympy.symbols(f"u0:{len(us)}")
    sp = {k: sympy.Symbol(k) for k in pmap}
    try:
        exprs = rhs(list(sx), list(su), sp)
    except Exception as exc:
        missing = _missing_parameter(exc, pmap)
        if missing is not None:
            raise missing from None
        raise ShapeError(
            f"the right-hand side could not be evaluated on CasADi or sympy symbols ({type(exc).__name__}: {exc}); "
            f"{WRITE_WITH_SYMBOLS}"
        ) from exc
    exprs = list(exprs.tolist() if hasattr(exprs, "tolist") else exprs)
    args = [*sx, *su, *sp.values()]
    fn = sympy.lambdify(args, [sympy.sympify(e) for e in exprs], modules=[_SYMPY_TO_CASADI, "math"])
    return fn(*xs, *us, *pmap.values())


def _to_column(out: Any, n: int) -> ca.SX:
    if isinstance(out, (ca.SX, ca.MX, ca.DM)):
        col = ca.SX(out)
    else:
        col = ca.vertcat(*[ca.SX(e) if not isinstance(e, ca.SX) else e for e in list(out)])
    if col.shape == (1, n):
        col = col.T
    if col.shape != (n, 1):
        raise ShapeError(f"the right-hand side must return {n} expressions (one per state), got shape {col.shape}")
    return col


RHS_TEST_POINTS = 8
"""Points at which :meth:`System.from_callable` compares the model with the function on numbers."""


def _numbers(out: Any, n: int) -> np.ndarray:
    """The value of a right-hand side evaluated on numbers, as ``n`` floats."""
    if isinstance(out, (ca.DM, ca.SX, ca.MX)):
        vals = np.asarray(ca.DM(out)).reshape(-1)
    else:
        items = out.tolist() if isinstance(out, np.ndarray) else list(out)
        vals = np.concatenate(
            [np.asarray(ca.DM(e) if isinstance(e, (ca.SX, ca.MX)) else e, dtype=float).reshape(-1) for e in items]
        )
    if vals.shape != (n,):
        raise ValueError(f"{vals.shape} values")
    return vals.astype(float)


def _check_rhs(
    rhs: Callable[..., Any], f: ca.SX, x: ca.SX, u: ca.SX, p: ca.SX, states: tuple[str, ...], params: Mapping[str, float]
) -> None:
    """Refuse a model that computes NaN, or that differs from ``rhs`` evaluated on numbers.

    A symbol turned into a number (``math.sin(x[0])``, ``float(x[0])``) becomes NaN in CasADi, and a
    NaN folded into a comparison or ``min`` can leave a constant where a state should be: both show as
    a NaN constant in the expression, or as a value that is not the function's own on numbers.
    """
    fun = ca.Function("rhs_check", [x, u, p], [f])
    n, m = x.numel(), u.numel()
    pv = np.asarray(list(params.values()), dtype=float)
    for k in range(fun.n_instructions()):
        if fun.instruction_id(k) == ca.OP_CONST and math.isnan(fun.instruction_constant(k)):
            at_zero = np.asarray(fun(np.zeros(n), np.zeros(m), pv)).reshape(-1)
            names = ", ".join(repr(states[i]) for i in np.flatnonzero(np.isnan(at_zero))) or "a state"
            raise ShapeError(
                f"the right-hand side computes NaN (the derivative of {names}) for any state: something in it turned "
                f"a symbol into a number; {WRITE_WITH_SYMBOLS}"
            )
    rng = np.random.default_rng(20240611)
    bad_everywhere = np.ones(n, dtype=bool)
    for _ in range(RHS_TEST_POINTS):
        xv, uv = rng.uniform(-1.0, 1.0, n), rng.uniform(-1.0, 1.0, m)
        sym = np.asarray(fun(xv, uv, pv)).reshape(-1)
        bad_everywhere &= ~np.isfinite(sym)
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore")
                num = _numbers(rhs(xv.copy(), uv.copy(), dict(zip(params, pv.tolist()))), n)
        except Exception:  # noqa: BLE001 - a function that only runs on symbols cannot be compared
            continue
        ok = np.isfinite(num) & np.isfinite(sym)
        # the two evaluations differ by rounding only (an operation order); a lost symbol differs by O(1)
        scale = max(1.0, float(np.max(np.abs(num[ok])))) if np.any(ok) else 1.0
        far = ok & ~np.isclose(sym, num, rtol=1e-6, atol=1e-6 * scale)
        if np.any(far) or np.any(np.isfinite(num) & ~np.isfinite(sym)):
            i = int(np.argmax(far | (np.isfinite(num) & ~np.isfinite(sym))))
            raise ShapeError(
                f"the model built from the right-hand side gives {sym[i]:.6g} for the derivative of {states[i]!r} where "
                f"the function on numbers gives {num[i]:.6g} (x = {np.round(xv, 3).tolist()}, u = {np.round(uv, 3).tolist()}): something "
                f"in it turned a symbol into a number; {WRITE_WITH_SYMBOLS}"
            )
    if np.any(bad_everywhere):
        name = states[int(np.argmax(bad_everywhere))]
        raise ShapeError(
            f"the right-hand side of {name!r} is NaN or infinite at every test point (x and u in [-1, 1]); "
            f"check it for a division by zero or a function of a symbol that became a number; {WRITE_WITH_SYMBOLS}"
        )
