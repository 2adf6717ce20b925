"""The :class:`System`: a symbolic right-hand side ``xdot = f(x, u, p)`` with compiled numerics.

A system holds CasADi SX symbols for its state ``x``, input ``u`` and parameters ``p``, the symbolic
right-hand side, and compiled functions for ``f`` and its exact Jacobians ``A = df/dx``,
``B = df/du``. Parameters stay symbolic, so a plant with other parameter values (mismatch, tuning)
reuses the same compiled functions: :meth:`System.with_params` only swaps the numeric values.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import math
import sys
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .._util.checks import as_vector, index_of
from .._util.names import check_identifier
from ..errors import ShapeError

STATE_KINDS = ("angle", "position", "rate", "other")
"""What a state is: an ``angle`` (its errors are wrapped to (-pi, pi]), a ``position`` (a length or
any coordinate that is not an angle), a ``rate`` (the time derivative of another state, or a
velocity), or ``other`` (a state that is none of these: a set-point, a filter or motor state)."""


@dataclass(frozen=True)
class StateInfo:
    """What one state means: its kind, unit, label, and which state it is the rate of.

    Parameters
    ----------
    name : str
        The state's name (an identifier).
    kind : {"angle", "position", "rate", "other"}
        See :data:`STATE_KINDS`.
    unit : str
        Free text for figures, tables and generated code (``"rad"``, ``"m/s"``); empty when unknown.
    label : str
        A longer description for figures (default: the name).
    rate_of : str, optional
        For a ``rate``: the state whose time derivative it is (``dphi1`` is the rate of ``phi1``).
    symbol : str
        The symbol in formulas and on figure axes, as TeX math without the ``$`` (``\\varphi_{1}``);
        default: the name in upright letters.

    Examples
    --------
    >>> StateInfo("dx", "rate", "m/s", rate_of="x").rate_of
    'x'
    """

    name: str
    kind: str
    unit: str = ""
    label: str = ""
    rate_of: str | None = None
    symbol: str = ""

    def __post_init__(self) -> None:
        check_identifier(self.name, "state name", error=ShapeError)
        if self.kind not in STATE_KINDS:
            raise ShapeError(f"unknown kind {self.kind!r} of state {self.name!r}; valid kinds: {', '.join(STATE_KINDS)}")
        if self.rate_of is not None and self.kind != "rate":
            raise ShapeError(f"state {self.name!r} is the rate of {self.rate_of!r}, so its kind must be 'rate', not {self.kind!r}")
        _check_texts(self, "state")


@dataclass(frozen=True)
class InputInfo:
    """What one input means: its unit, label and symbol (see :class:`StateInfo`), and what it drives.

    Parameters
    ----------
    name, unit, label, symbol : str
        As for :class:`StateInfo`.
    accelerates : str, optional
        The rate state whose time derivative this input is (the cart-pendulum family's ``u``
        accelerates ``dx``): the coordinate a drive of the apparatus acts on
        (:mod:`swingup.simulation.apparatus.drives`). ``None``: the input acts otherwise (a torque,
        a force through a mass).

    Examples
    --------
    >>> InputInfo("u", "m/s^2", accelerates="dx").accelerates
    'dx'
    """

    name: str
    unit: str = ""
    label: str = ""
    symbol: str = ""
    accelerates: str | None = None

    def __post_init__(self) -> None:
        check_identifier(self.name, "input name", error=ShapeError)
        if self.accelerates is not None:
            check_identifier(self.accelerates, "state name", error=ShapeError)
        _check_texts(self, "input")


def _check_texts(info: StateInfo | InputInfo, what: str) -> None:
    """Unit, label and symbol are printable text; the label and symbol default to the name."""
    for key in ("unit", "label", "symbol"):
        value = getattr(info, key)
        if not isinstance(value, str) or not value.isprintable() or len(value) > 200:
            raise ShapeError(f"the {key} of {what} {info.name!r} must be printable text of at most 200 characters, got {value!r}")
    if not info.label:
        object.__setattr__(info, "label", info.name)
    if not info.symbol:
        object.__setattr__(info, "symbol", rf"\mathrm{{{info.name}}}".replace("_", r"\_"))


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
    states : tuple of StateInfo
        What each state of ``x`` is, in order: name, kind (angle, position, rate, other), unit,
        label, and for a rate the state it is the rate of. Every stage reads meaning from here
        (angle wrapping, success tolerances, encoders, units in figures and generated code), never
        from a name.
    inputs : tuple of InputInfo
        Name, unit and label of each input.
    param_names : tuple of str
        Parameter names in the order of ``p``. Every name (states, inputs, parameters) is an
        identifier (ASCII letters, digits and ``_``, not starting with a digit, at most 64
        characters), unique within its tuple: names are printed into generated C, LaTeX and HTML,
        so anything else raises :class:`ShapeError`.
    param_values : ndarray
        The nominal parameter values, in the order of ``param_names``.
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
    states: tuple[StateInfo, ...]
    inputs: tuple[InputInfo, ...]
    param_names: tuple[str, ...]
    param_values: np.ndarray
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
        object.__setattr__(self, "states", tuple(self.states))
        object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "param_names", tuple(self.param_names))
        if not all(isinstance(s, StateInfo) for s in self.states) or not all(isinstance(i, InputInfo) for i in self.inputs):
            raise ShapeError("states must be StateInfo and inputs InputInfo objects (System.from_expressions builds them from names)")
        if len(self.states) != n:
            raise ShapeError(f"{len(self.states)} state names for {n} states")
        if len(self.inputs) != m:
            raise ShapeError(f"{len(self.inputs)} input names for {m} inputs")
        if len(self.param_names) != q:
            raise ShapeError(f"{len(self.param_names)} parameter names for {q} parameters")
        if self.f_expr.shape != (n, 1):
            raise ShapeError(f"the right-hand side must be a column of {n} expressions, got shape {self.f_expr.shape}")
        for names, kind in ((self.state_names, "state"), (self.input_names, "input"), (self.param_names, "parameter")):
            if len(set(names)) != len(names):
                raise ShapeError(f"{kind} names must be unique, got {names}")
            for name in names:  # names are printed into generated C, LaTeX and HTML: identifiers only
                check_identifier(name, f"{kind} name", error=ShapeError)
        for st in self.states:
            if st.rate_of is not None and st.rate_of not in self.state_names:
                raise ShapeError(f"state {st.name!r} is declared the rate of {st.rate_of!r}, which is not a state; states: {', '.join(self.state_names)}")
            if st.rate_of == st.name:
                raise ShapeError(f"state {st.name!r} cannot be its own rate")
        kinds = {st.name: st.kind for st in self.states}
        for inp in self.inputs:
            if inp.accelerates is not None and kinds.get(inp.accelerates) != "rate":
                raise ShapeError(
                    f"input {inp.name!r} is declared to accelerate {inp.accelerates!r}, which is not a rate state; "
                    f"rate states: {', '.join(k for k, v in kinds.items() if v == 'rate') or 'none'}"
                )
        pv = np.asarray(self.param_values, dtype=float).reshape(-1)
        if pv.shape != (q,):
            raise ShapeError(f"param_values must have {q} entries, got {pv.shape}")
        _check_param_values(self.param_names, pv)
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
        rates: Mapping[str, str] | None = None,
        units: Mapping[str, str] | None = None,
        labels: Mapping[str, str] | None = None,
        kinds: Mapping[str, str] | None = None,
        symbols: Mapping[str, str] | None = None,
        accelerates: Mapping[str, str | None] | None = None,
        name: str = "system",
        info: Mapping[str, Any] | None = None,
    ) -> System:
        """Build a system from CasADi SX column vectors ``x, u, p`` and the right-hand side ``f``.

        The meaning of the states (:class:`StateInfo`) is declared by the arguments; what is not
        declared is read off the model, never off the names:

        * ``angles`` lists the names (or gives one flag per state) of the states that are angles;
        * ``rates`` maps a rate to the state it is the rate of (``{"dq": "q"}``); by default a state
          ``x_j`` is the rate of ``x_i`` when the model says exactly ``d/dt x_i = x_j``;
        * ``kinds`` sets the kind of any state outright (``{"vsp": "other"}``); the others are
          ``angle``, ``rate`` or else ``position``;
        * ``units``, ``labels`` and ``symbols`` (TeX math without ``$``) map state and input names to
          free text. By default an angle is in ``rad`` and the rate of a state with unit ``U`` is in
          ``U/s``; other units are empty;
        * ``accelerates`` maps an input to the rate state it accelerates (``{"u": "dx"}``, ``None``
          for none); by default input ``u_k`` accelerates the rate state ``x_j`` whose derivative the
          model says is exactly ``u_k`` (``d/dt dx = u``), if there is one.
        """
        n = x.numel()
        snames = tuple(str(v) for v in state_names)
        inames = tuple(str(v) for v in input_names)
        f = ca.vertcat(*[f[i] for i in range(f.numel())]) if f.shape[1] != 1 else f
        states = _state_infos(x, f, snames, _angle_flags(angles, snames, n), rates, units, labels, kinds, symbols)
        units = dict(units or {})
        labels = dict(labels or {})
        symbols = dict(symbols or {})
        for key in [*units, *labels, *symbols]:
            if key not in snames and key not in inames:
                raise ShapeError(f"a unit or label is given for {key!r}, which is neither a state nor an input; states: "
                                 f"{', '.join(snames)}; inputs: {', '.join(inames)}")
        driven = _accelerated_states(u, f, inames, states, accelerates)
        inputs = tuple(
            InputInfo(k, str(units.get(k, "")), str(labels.get(k, "")), str(symbols.get(k, "")), driven[k]) for k in inames
        )
        return cls(
            name=name,
            states=states,
            inputs=inputs,
            param_names=tuple(param_names),
            param_values=np.asarray(param_values, dtype=float),
            x_sym=x,
            u_sym=u,
            p_sym=p,
            f_expr=f,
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
        rates: Mapping[str, str] | None = None,
        units: Mapping[str, str] | None = None,
        labels: Mapping[str, str] | None = None,
        kinds: Mapping[str, str] | None = None,
        symbols: Mapping[str, str] | None = None,
        accelerates: Mapping[str, str | None] | None = None,
        name: str = "system",
        info: Mapping[str, Any] | None = None,
    ) -> System:
        """Build a system from a Python function ``rhs(x, u, p)``, or ``rhs(x, u)`` for a model without parameters.

        ``angles``, ``rates``, ``units``, ``labels``, ``symbols``, ``kinds`` and ``accelerates`` declare
        what the states and inputs are, as for :meth:`from_expressions` (``units={"x": "m", "u": "N"}``,
        ``rates={"dx": "x"}``, ``accelerates={"u": "dx"}``); what is not declared is read off the model.

        ``x`` and ``u`` are CasADi SX column vectors (index them, ``x[0]``), ``p`` maps each parameter
        name to its symbol. A function of two arguments, ``f(x, u)`` as PyTrajectory writes it
        (``x1, x2 = x`` and sympy's ``sin``/``cos`` work too), is called without ``p``; its numbers are
        its own, so ``params`` must then be empty. Use ``casadi.sin``/``casadi.cos`` (or ``numpy.sin``, which dispatches to
        CasADi) inside. The function returns a list or a column of ``len(states)`` expressions.

        The built model is checked against the function itself: it must have no NaN in it, and at
        a few points (seeded, so the check is the same on every call) it must give what ``rhs`` gives
        on plain numbers. Both fail when something in ``rhs`` turned a symbol into a number
        (``math.sin``, ``float()``, ...), which would otherwise give a model that silently computes NaN
        or ignores a state.

        Raises
        ------
        ShapeError
            For a parameter value that is not a finite number (the message names it), a right-hand
            side of the wrong size or that returns nothing, one that reads a parameter that ``params``
            does not give (the message names it), one that cannot be evaluated on symbols, or one whose
            model computes NaN or differs from ``rhs`` on numbers (the message says what to write).
        """
        params = dict(params or {})
        _check_param_values(list(params), list(params.values()))
        rhs = _three_arguments(rhs, params)
        x = ca.SX.sym("x", len(states))
        u = ca.SX.sym("u", len(inputs))
        psyms = [ca.SX.sym(k) for k in params]
        p = ca.vertcat(*psyms) if psyms else ca.SX(0, 1)
        out = _evaluate_rhs(rhs, x, u, dict(zip(params.keys(), psyms, strict=True)))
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
            rates=rates,
            units=units,
            labels=labels,
            kinds=kinds,
            symbols=symbols,
            accelerates=accelerates,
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
    def state_names(self) -> tuple[str, ...]:
        """The state names, in the order of ``x``."""
        return tuple(st.name for st in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        """The input names, in the order of ``u``."""
        return tuple(i.name for i in self.inputs)

    @property
    def angle_states(self) -> tuple[bool, ...]:
        """``True`` for the angle states (their tracking errors are wrapped to (-pi, pi])."""
        return tuple(st.kind == "angle" for st in self.states)

    @property
    def angle_mask(self) -> np.ndarray:
        """Boolean mask of the angle states."""
        return np.asarray(self.angle_states, dtype=bool)

    def rate_pairs(self) -> list[tuple[int, int]]:
        """Pairs ``(i, j)``: state ``j`` is the rate of state ``i`` (declared in :attr:`states`), by ``i``."""
        index = {st.name: k for k, st in enumerate(self.states)}
        return sorted((index[st.rate_of], j) for j, st in enumerate(self.states) if st.rate_of is not None)

    @property
    def rate_mask(self) -> np.ndarray:
        """Boolean mask of the rate states (kind ``rate``)."""
        return np.array([st.kind == "rate" for st in self.states], dtype=bool)

    def states_of_kind(self, *kinds: str) -> list[int]:
        """Indices of the states of the given kinds, in state order."""
        for k in kinds:
            if k not in STATE_KINDS:
                raise ShapeError(f"unknown state kind {k!r}; valid kinds: {', '.join(STATE_KINDS)}")
        return [i for i, st in enumerate(self.states) if st.kind in kinds]

    def rate_index(self, state: str | int) -> int | None:
        """Index of the rate of ``state`` (a name or an index), or ``None`` if no state is its rate."""
        name = self.state_names[state] if isinstance(state, int) else state
        for j, st in enumerate(self.states):
            if st.rate_of == name:
                return j
        return None

    @property
    def state_units(self) -> tuple[str, ...]:
        """The unit of each state (free text, possibly empty)."""
        return tuple(st.unit for st in self.states)

    @property
    def input_units(self) -> tuple[str, ...]:
        """The unit of each input (free text, possibly empty)."""
        return tuple(i.unit for i in self.inputs)

    def state_label(self, i: int, *, unit: bool = True) -> str:
        """The label of state ``i`` for a figure or a table, with its unit in brackets when known."""
        st = self.states[i]
        return f"{st.label} [{st.unit}]" if unit and st.unit else st.label

    def input_label(self, i: int, *, unit: bool = True) -> str:
        """The label of input ``i``, with its unit in brackets when known."""
        inp = self.inputs[i]
        return f"{inp.label} [{inp.unit}]" if unit and inp.unit else inp.label

    def state_index(self, name: str) -> int:
        """Index of a state by name."""
        return index_of(self.state_names, name, "state")

    def input_index(self, name: str) -> int:
        """Index of an input by name."""
        return index_of(self.input_names, name, "input")

    @property
    def params(self) -> dict[str, float]:
        """The nominal parameters as a name -> value mapping."""
        return {k: float(v) for k, v in zip(self.param_names, self.param_values, strict=True)}

    def with_params(self, **values: float) -> System:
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
            states=self.states,
            inputs=self.inputs,
            param_names=self.param_names,
            param_values=pv,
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
        """The parameters as JSON, in the form of the system's family (:func:`swingup.models.families.params_data`;
        the cart-pendulum family uses ``{"g":..,"links":[..]}``)."""
        from .families import params_data

        return json.dumps(params_data(self))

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


def _state_infos(
    x: ca.SX,
    f: ca.SX,
    names: tuple[str, ...],
    angle_flags: tuple[bool, ...],
    rates: Mapping[str, str] | None,
    units: Mapping[str, str] | None,
    labels: Mapping[str, str] | None,
    kinds: Mapping[str, str] | None,
    symbols: Mapping[str, str] | None = None,
) -> tuple[StateInfo, ...]:
    """The :class:`StateInfo` of every state: what is declared, the rest read off the model."""
    n = len(names)
    for what, mapping in (("rates", rates), ("kinds", kinds)):
        for key in mapping or {}:
            if key not in names:
                raise ShapeError(f"{what} names {key!r}, which is not a state; states: {', '.join(names)}")
    rate_of: dict[str, str] = {}
    if rates is not None:
        for r, q in rates.items():
            if q not in names:
                raise ShapeError(f"rates says {r!r} is the rate of {q!r}, which is not a state; states: {', '.join(names)}")
            rate_of[str(r)] = str(q)
    else:  # d/dt x_i = x_j exactly: x_j is the rate of x_i (the first such j, as the model is written)
        for i in range(n):
            for j in range(n):
                if i != j and ca.is_equal(f[i], x[j], 1):
                    rate_of.setdefault(names[j], names[i])
                    break
    kinds = dict(kinds or {})
    units = dict(units or {})
    labels = dict(labels or {})
    symbols = dict(symbols or {})
    out: list[StateInfo] = []
    kind_of: dict[str, str] = {}
    for k, name in enumerate(names):
        kind = kinds.get(name) or ("angle" if angle_flags[k] else "rate" if name in rate_of else "position")
        if angle_flags[k] and kind != "angle":
            raise ShapeError(f"state {name!r} is listed as an angle but declared of kind {kind!r}")
        kind_of[name] = kind
    for name in names:
        of = rate_of.get(name)
        unit = units.get(name)
        if unit is None:
            if kind_of[name] == "angle":
                unit = "rad"
            elif of is not None:
                base = units.get(of, "rad" if kind_of[of] == "angle" else "")
                unit = f"{base}/s" if base else ""
            else:
                unit = ""
        out.append(StateInfo(name, kind_of[name], str(unit), str(labels.get(name, "")), of if kind_of[name] == "rate" else None,
                             str(symbols.get(name, ""))))
    return tuple(out)


def _accelerated_states(
    u: ca.SX,
    f: ca.SX,
    inames: tuple[str, ...],
    states: tuple[StateInfo, ...],
    accelerates: Mapping[str, str | None] | None,
) -> dict[str, str | None]:
    """The rate state each input accelerates: as declared, else the rate state whose derivative is exactly the input."""
    given = dict(accelerates or {})
    for key in given:
        if key not in inames:
            raise ShapeError(f"accelerates names {key!r}, which is not an input; inputs: {', '.join(inames)}")
    out: dict[str, str | None] = {}
    for k, name in enumerate(inames):
        if name in given:
            out[name] = None if given[name] is None else str(given[name])
            continue
        out[name] = next(
            (st.name for j, st in enumerate(states) if st.kind == "rate" and ca.is_equal(f[j], u[k], 1)), None
        )
    return out


def _angle_flags(angles: Sequence[str] | Sequence[bool], names: tuple[str, ...], n: int) -> tuple[bool, ...]:
    given: list[object] = list(angles)
    if given and all(isinstance(a, (bool, np.bool_)) for a in given):
        if len(given) != n:
            raise ShapeError(f"angle flags must have one entry per state ({n}), got {len(given)}")
        return tuple(bool(a) for a in given)
    flags = [False] * n
    for a in given:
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
    symbols = [*sx, *su, *sp.values()]
    fn = sympy.lambdify(symbols, [sympy.sympify(e) for e in exprs], modules=[_SYMPY_TO_CASADI, "math"])
    return fn(*xs, *us, *pmap.values())


def _three_arguments(rhs: Callable[..., Any], params: Mapping[str, float]) -> Callable[..., Any]:
    """``rhs`` as a function of ``(x, u, p)``: a function of exactly two positional arguments,
    ``f(x, u)`` (PyTrajectory's form), is called without ``p``.

    Raises
    ------
    ShapeError
        For a function that cannot take ``(x, u)`` or ``(x, u, p)``, or a two-argument function given
        ``params`` (it could not read them).
    """
    if not callable(rhs):
        raise ShapeError(f"the right-hand side must be a function f(x, u, p) or f(x, u), got {type(rhs).__name__}")
    try:
        sig = inspect.signature(rhs)
    except (TypeError, ValueError):  # a builtin or extension without a signature: called as f(x, u, p)
        return rhs
    kinds = [q.kind for q in sig.parameters.values()]
    if inspect.Parameter.VAR_POSITIONAL in kinds:
        return rhs
    positional = [q for q in sig.parameters.values() if q.kind in (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)]
    required = [q for q in positional if q.default is inspect.Parameter.empty]
    if len(required) > 3 or len(positional) < 2:
        raise ShapeError(
            f"the right-hand side takes {len(required)} required and {len(positional)} positional arguments; write it as "
            "f(x, u, p) (p: the parameters by name) or f(x, u)"
        )
    if len(positional) >= 3:
        return rhs
    if params:
        raise ShapeError(
            f"the right-hand side f(x, u) takes no parameters, but params gives {', '.join(params)}; write it as f(x, u, p) "
            "to read them from p, or leave params out"
        )

    def with_p(x: Any, u: Any, p: Mapping[str, Any]) -> Any:
        return rhs(x, u)

    return with_p


def _check_param_values(names: Sequence[str], values: Iterable[Any]) -> None:
    """Every parameter value is a finite number; else :class:`ShapeError` naming the parameter."""
    for name, v in zip(names, values, strict=True):
        try:
            ok = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)
        except OverflowError:  # an int beyond the floats
            ok = False
        if not ok:
            raise ShapeError(f"parameter {name!r} is {v!r}: every parameter value must be a finite number")


def _to_column(out: Any, n: int) -> ca.SX:
    if out is None or isinstance(out, (str, bytes, int, float)) or not (isinstance(out, (ca.SX, ca.MX, ca.DM)) or hasattr(out, "__iter__")):
        raise ShapeError(
            f"the right-hand side returned {type(out).__name__ if out is not None else 'None'} instead of the {n} derivatives "
            f"(a list or a column of {n} expressions, one per state: did it miss a return?); {WRITE_WITH_SYMBOLS}"
        )
    parts: list[ca.SX] = []
    for e in [out] if isinstance(out, (ca.SX, ca.MX, ca.DM)) else list(out):
        if isinstance(e, ca.MX):
            raise ShapeError(
                f"the right-hand side returned a CasADi MX expression; write it with the operations of the symbols it is given "
                f"(SX: ca.sin, ca.vertcat, ...), not with MX; {WRITE_WITH_SYMBOLS}"
            )
        parts.append(e if isinstance(e, ca.SX) else ca.SX(e))
    col = ca.vertcat(*parts)
    if col.shape == (1, n):
        col = col.T
    if col.shape != (n, 1):
        raise ShapeError(f"the right-hand side must return {n} expressions (one per state), got shape {col.shape}")
    return col


RHS_TEST_POINTS = 8
"""Points at which :meth:`System.from_callable` compares the model with the function on numbers."""


def _numbers(out: Any, n: int) -> np.ndarray:
    """The value of a right-hand side evaluated on numbers, as ``n`` floats."""
    items = [out] if isinstance(out, (ca.DM, ca.SX, ca.MX)) else out.tolist() if isinstance(out, np.ndarray) else list(out)
    vals = np.concatenate([np.asarray(ca.evalf(e) if isinstance(e, (ca.SX, ca.MX)) else e, dtype=float).reshape(-1) for e in items])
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
                num = _numbers(rhs(xv.copy(), uv.copy(), dict(zip(params, pv.tolist(), strict=True))), n)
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
