"""Global search for the diagonal LQR weights (the paper's Table 1).

The search variables are ``log10`` of the free diagonal weights, within bounds
``[lower * w0, upper * w0]`` around the initial values ``w0`` (defaults ``lower = 0.01``,
``upper = 10``: positive lower bounds and upper bounds "several times higher than the initial
setting", as the paper). The variants of Table 1 are ``"all"`` (every diagonal entry of ``Q`` and
``R`` free) and ``"fixed-R"`` (``R`` kept at its initial value); any list of weight names (``q11``,
..., ``R`` or ``r11``, ...) selects other free weights.

Methods
-------
``"multistart"`` (default), in the spirit of MATLAB's ``GlobalSearch`` that the paper used: the
initial weights and a scrambled Sobol scatter of ``n_trial`` points in the log box are evaluated as
one parallel batch; from the ``n_local`` best points that are at least 10 % of the box diagonal
apart, bounded Nelder-Mead local searches run in parallel (one per worker) with ``local_maxfev``
evaluations each. The initial design is the first evaluation, so the result is never worse.

``"de"``: :func:`scipy.optimize.differential_evolution` (Latin-hypercube start from ``seed``, the
initial weights in the first population, deferred updating so that each generation is one parallel
batch, no gradient polish).

Both were run on the paper's scenario (2 processes, seeds 0, 1, 2; ``benchmarks/bench_tuning.py
--compare`` repeats the comparison). Multi-start reached J = 0.0047464 (all free) and 0.0066641
(R fixed) for every seed, with 1250-1390 and 690-840 evaluations and 6.4-8.4 s for the whole table;
differential evolution stopped at 0.0047474-0.0047477 and 0.0066646-0.0066662 after 1250-1550 and
1160-1240 evaluations and 11.6-26.7 s, its best weights spread along the flat directions of the
cost (``q11`` between 12 and 86 at the same J). The optimum lies on the bounds in several weights
(``q11``, ``q22`` at their upper bound, ``q44`` at its lower one), which a bounded local search
reaches exactly and a population method only approaches. Multi-start is therefore the default. Differential evolution
parallelises better (a whole population per batch, against ``n_local`` concurrent local searches),
so it is the better choice on a large Dask cluster.

Note that the gains depend on ``Q`` and ``R`` only through ``R^-1 B^T P``, which is invariant under
scaling both by the same factor: in the variant ``"all"`` one direction of the search space is flat;
the bounds make the variants differ (with ``R`` fixed, ``Q / R`` cannot exceed ``upper * Q0``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import Bounds, differential_evolution, minimize
from scipy.stats import qmc

from ..errors import ConfigError
from ..models.system import InputInfo, StateInfo
from ..pipeline import Design
from .backends import Backend, make_backend
from .cost import CostDefinition, CostParts
from .evaluator import FAILURE_KINDS, Evaluation, Evaluator
from .scenarios import TuningScenario

VARIANTS = ("all", "fixed-R")
"""The variants of the paper's Table 1."""

METHODS = ("multistart", "de")
"""The search methods."""

Progress = Callable[[int, float], None]
"""``progress(evaluations_so_far, best_J_so_far)``, called after every batch."""


def weight_names(n: int, m: int) -> tuple[str, ...]:
    """``q11 .. qnn`` then ``R`` (one input) or ``r11 .. rmm``."""
    q = tuple(f"q{i}{i}" if n < 10 else f"q{i}_{i}" for i in range(1, n + 1))
    r = ("R",) if m == 1 else tuple(f"r{i}{i}" for i in range(1, m + 1))
    return q + r


@dataclass(frozen=True)
class WeightSpace:
    """The free diagonal weights, their bounds and the map from search variables to ``(Q, R)``.

    Parameters
    ----------
    n, m : int
        Numbers of states and inputs.
    initial : ndarray
        The initial diagonal of ``Q`` followed by that of ``R``.
    free : tuple of str
        The free weights' names (see :func:`weight_names`).
    lower, upper : ndarray
        Bounds of the free weights (linear scale, positive).
    """

    n: int
    m: int
    initial: np.ndarray
    free: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def build(
        cls,
        Q0: np.ndarray,
        R0: np.ndarray,
        free: str | Sequence[str] = "all",
        *,
        lower: float = 0.01,
        upper: float = 10.0,
        bounds: Mapping[str, tuple[float, float]] | None = None,
    ) -> WeightSpace:
        """The space of a variant (``"all"``, ``"fixed-R"``) or of a list of free weight names.

        Raises
        ------
        ConfigError
            Non-diagonal initial weights, unknown names, non-positive initial values of free weights,
            or bounds that do not satisfy ``0 < low < high``.
        """
        Q0, R0 = np.atleast_2d(np.asarray(Q0, float)), np.atleast_2d(np.asarray(R0, float))
        n, m = Q0.shape[0], R0.shape[0]
        for M, nm in ((Q0, "Q"), (R0, "R")):
            if np.any(np.abs(M - np.diag(np.diag(M))) > 0):
                raise ConfigError(f"the search tunes diagonal weights; the initial {nm} is not diagonal")
        names = weight_names(n, m)
        init = np.concatenate([np.diag(Q0), np.diag(R0)])
        if isinstance(free, str):
            if free == "all":
                chosen = names
            elif free == "fixed-R":
                chosen = names[:n]
            else:
                raise ConfigError(f"unknown variant {free!r}; valid: {', '.join(VARIANTS)} or a list of weight names")
        else:
            chosen = tuple(free)
            bad = [k for k in chosen if k not in names]
            if bad or not chosen or len(set(chosen)) != len(chosen):
                raise ConfigError(f"free weights must be distinct names among {', '.join(names)}; got {list(chosen)}")
            chosen = tuple(k for k in names if k in chosen)
        if not (0 < lower < upper):
            raise ConfigError(f"the bound factors must satisfy 0 < lower < upper, got {lower}, {upper}")
        lo, hi = [], []
        bounds = dict(bounds or {})
        unknown = [k for k in bounds if k not in chosen]
        if unknown:
            raise ConfigError(f"bounds given for weights that are not free: {unknown}")
        for k in chosen:
            w0 = init[names.index(k)]
            if k in bounds:
                a, b = (float(v) for v in bounds[k])
            else:
                if not w0 > 0:
                    raise ConfigError(f"weight {k} starts at {w0}: a log-scale search needs a positive value or explicit bounds")
                a, b = lower * w0, upper * w0
            if not (0 < a < b and np.isfinite(b)):
                raise ConfigError(f"the bounds of {k} must satisfy 0 < low < high, got ({a}, {b})")
            lo.append(a)
            hi.append(b)
        return cls(n, m, init, chosen, np.array(lo), np.array(hi))

    @property
    def names(self) -> tuple[str, ...]:
        """Every diagonal weight's name."""
        return weight_names(self.n, self.m)

    @property
    def dim(self) -> int:
        """Number of free weights."""
        return len(self.free)

    @property
    def log_bounds(self) -> list[tuple[float, float]]:
        """Bounds of the search variables ``log10 w``."""
        return list(zip(np.log10(self.lower), np.log10(self.upper), strict=True))

    def x0(self) -> np.ndarray:
        """The initial weights as search variables, clipped into the bounds."""
        idx = [self.names.index(k) for k in self.free]
        w = np.clip(self.initial[idx], self.lower, self.upper)
        return np.log10(w)

    def diagonal(self, x: np.ndarray) -> np.ndarray:
        """The full diagonal (Q then R) for search variables ``x``."""
        d = self.initial.copy()
        idx = [self.names.index(k) for k in self.free]
        d[idx] = 10.0 ** np.clip(np.asarray(x, float), np.log10(self.lower), np.log10(self.upper))
        return d

    def weights(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(Q, R)`` for search variables ``x``."""
        d = self.diagonal(x)
        return np.diag(d[: self.n]), np.diag(d[self.n :])


@dataclass(frozen=True)
class SearchOptions:
    """Settings of a search.

    Parameters
    ----------
    method : {"multistart", "de"}
    seed : int
    lower, upper : float
        Bound factors on the initial weights.
    bounds : mapping, optional
        Explicit ``(low, high)`` per weight name.
    maxiter : int
        ``de``: generations after the initial population.
    popsize : int
        ``de``: population per free weight (the population is ``popsize * dim``).
    tol : float
        ``de``: relative convergence tolerance of the population's costs.
    n_trial : int
        ``multistart``: number of Sobol trial points.
    n_local : int
        ``multistart``: number of local searches.
    local_maxfev : int
        ``multistart``: evaluations per local search.
    penalty_factor : float
        A failed design costs ``penalty_factor * J(initial)``.
    require_success : bool
        A candidate whose closed loop does not swing up counts as failed.
    """

    method: str = "multistart"
    seed: int = 0
    lower: float = 0.01
    upper: float = 10.0
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    maxiter: int = 30
    popsize: int = 10
    tol: float = 1e-3
    n_trial: int = 256
    n_local: int = 4
    local_maxfev: int = 300
    penalty_factor: float = 10.0
    require_success: bool = True

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"unknown search method {self.method!r}; valid: {', '.join(METHODS)}")
        for k in ("maxiter", "n_local", "local_maxfev"):
            if int(getattr(self, k)) < 1:
                raise ConfigError(f"{k} must be at least 1, got {getattr(self, k)}")
        if int(self.popsize) < 2 or int(self.n_trial) < 2:
            raise ConfigError("popsize and n_trial must be at least 2")
        if not self.penalty_factor > 1:
            raise ConfigError(f"penalty_factor must exceed 1, got {self.penalty_factor}")


@dataclass(frozen=True, eq=False)
class TuningResult:
    """One row of Table 1 and its search.

    Attributes
    ----------
    variant : str
        ``"initial"``, ``"all"``, ``"fixed-R"`` or ``"free: q11, ..."``.
    names : tuple of str
        Every diagonal weight's name; ``diagonal`` holds their values.
    free : tuple of str
    diagonal : ndarray
    Q, R : ndarray
    J : float
    parts : CostParts
    success : bool
        The tuned controller swings up (every scenario).
    evaluations : int
        Cost evaluations of the search (including the initial design's).
    failures : dict
        Failed candidate designs by kind (see :data:`~swingup.tuning.FAILURE_KINDS`).
    wall_time : float
        Seconds of the search.
    history : ndarray
        The cost of every evaluation, in the search's (deterministic) order.
    method : str
    seed : int
    message : str
    """

    variant: str
    names: tuple[str, ...]
    free: tuple[str, ...]
    diagonal: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    J: float
    parts: CostParts
    success: bool
    evaluations: int
    failures: dict[str, int]
    wall_time: float
    history: np.ndarray
    method: str = ""
    seed: int = 0
    message: str = ""

    @property
    def best_history(self) -> np.ndarray:
        """The best cost so far after each evaluation."""
        return np.minimum.accumulate(self.history) if self.history.size else self.history

    @property
    def weights(self) -> dict[str, float]:
        """``{name: value}`` of the diagonal weights."""
        return dict(zip(self.names, map(float, self.diagonal), strict=True))


@dataclass(frozen=True, eq=False)
class Table1:
    """The initial design and the tuned variants.

    Attributes
    ----------
    initial : TuningResult
    results : list of TuningResult
    cost : CostDefinition
    scenarios : tuple of TuningScenario
    backend : str
    wall_time : float
    states, inputs : tuple of StateInfo, tuple of InputInfo
        What the weights weigh: the design's states (``q_ii`` weighs state ``i``) and inputs.
    """

    initial: TuningResult
    results: list[TuningResult]
    cost: CostDefinition
    scenarios: tuple[TuningScenario, ...]
    backend: str
    wall_time: float
    states: tuple[StateInfo, ...] = ()
    inputs: tuple[InputInfo, ...] = ()

    @property
    def rows(self) -> list[TuningResult]:
        """The initial row, then one per variant."""
        return [self.initial, *self.results]

    def best(self) -> TuningResult:
        """The variant with the lowest cost."""
        return min(self.results, key=lambda r: r.J)


# ---------------------------------------------------------------------------------------------- tasks
def _evaluate_task(ev: Evaluator, diagonals: Sequence[np.ndarray]) -> list[Evaluation]:
    n = ev.design.system.n_states
    return [ev.evaluate(np.diag(d[:n]), np.diag(d[n:])) for d in diagonals]


def _local_task(ev: Evaluator, job: tuple[WeightSpace, np.ndarray, int]) -> tuple[np.ndarray, list[float], list[str | None]]:
    space, x0, maxfev = job
    hist: list[float] = []
    fails: list[str | None] = []

    def f(x: np.ndarray) -> float:
        Q, R = space.weights(x)
        e = ev.evaluate(Q, R)
        hist.append(e.J)
        fails.append(e.failure)
        return e.J

    span = np.array([b - a for a, b in space.log_bounds])
    simplex = np.vstack([x0] + [x0 + np.where(np.arange(space.dim) == i, 0.1 * span, 0.0) for i in range(space.dim)])
    lo, hi = np.array(space.log_bounds).T
    simplex = np.clip(simplex, lo, hi)
    # a simplex vertex pushed back onto a bound would coincide with x0: mirror it inward
    for i in range(1, simplex.shape[0]):
        if np.allclose(simplex[i], x0):
            simplex[i, i - 1] = np.clip(x0[i - 1] - 0.1 * span[i - 1], lo[i - 1], hi[i - 1])
    res = minimize(
        f,
        x0,
        method="Nelder-Mead",
        bounds=space.log_bounds,
        options={"maxfev": int(maxfev), "initial_simplex": simplex, "xatol": 1e-3, "fatol": 1e-9},
    )
    return np.asarray(res.x, float), hist, fails


# ---------------------------------------------------------------------------------------------- search
class _Counter:
    """Evaluation bookkeeping shared by the methods."""

    def __init__(self, progress: Progress | None) -> None:
        self.history: list[float] = []
        self.failures = {k: 0 for k in FAILURE_KINDS}
        self.best_J = math.inf
        self.best_x: np.ndarray | None = None
        self.progress = progress

    def add(self, xs: Sequence[np.ndarray], Js: Sequence[float], fails: Sequence[str | None]) -> None:
        for x, J, fl in zip(xs, Js, fails, strict=True):
            self.history.append(float(J))
            if fl is not None:
                self.failures[fl] += 1
            if J < self.best_J:
                self.best_J, self.best_x = float(J), np.array(x, float)
        if self.progress is not None:
            self.progress(len(self.history), self.best_J)


def _chunks(items: list[Any], n: int) -> list[list[Any]]:
    n = max(1, min(n, len(items)))
    size = math.ceil(len(items) / n)
    return [items[i : i + size] for i in range(0, len(items), size)]


def _batch(backend: Backend, space: WeightSpace, X: np.ndarray, counter: _Counter) -> np.ndarray:
    diags = [space.diagonal(x) for x in X]
    parts = backend.map(_evaluate_task, _chunks(diags, 2 * backend.workers))
    evs = [e for p in parts for e in p]
    Js = np.array([e.J for e in evs])
    counter.add(list(X), list(Js), [e.failure for e in evs])
    return Js


def _de(backend: Backend, space: WeightSpace, opts: SearchOptions, counter: _Counter) -> str:
    def f(Xt: np.ndarray, /) -> np.ndarray:
        X = np.atleast_2d(np.asarray(Xt, float).T) if np.ndim(Xt) > 1 else np.asarray(Xt, float)[None]
        return _batch(backend, space, X, counter)

    lo, hi = np.array(space.log_bounds).T
    res = differential_evolution(
        f,  # type: ignore[arg-type]  # vectorized: a population in, its costs out; the stub knows the scalar form only
        bounds=Bounds(lo, hi),
        x0=space.x0(),
        seed=int(opts.seed),
        popsize=int(opts.popsize),
        maxiter=int(opts.maxiter),
        tol=float(opts.tol),
        mutation=(0.5, 1.0),
        recombination=0.7,
        polish=False,
        updating="deferred",
        vectorized=True,
        init="latinhypercube",
    )
    return f"differential evolution: {res.message} ({res.nit} generations)"


def _multistart(backend: Backend, space: WeightSpace, opts: SearchOptions, counter: _Counter) -> str:
    lo, hi = np.array(space.log_bounds).T
    sob = qmc.Sobol(d=space.dim, scramble=True, seed=int(opts.seed))
    m = int(np.ceil(np.log2(max(2, opts.n_trial))))
    trial = qmc.scale(sob.random_base2(m)[: opts.n_trial], lo, hi)
    X = np.vstack([space.x0(), trial])
    Js = _batch(backend, space, X, counter)
    order = np.argsort(Js, kind="stable")
    starts: list[np.ndarray] = []
    radius = 0.1 * float(np.linalg.norm(hi - lo))
    for i in order:
        if all(np.linalg.norm(X[i] - s) > radius for s in starts):
            starts.append(X[i])
        if len(starts) == opts.n_local:
            break
    jobs = [(space, s, int(opts.local_maxfev)) for s in starts]
    for x_best, hist, fails in backend.map(_local_task, jobs):
        # the points of a local run stay in its worker; its minimiser stands for its best cost
        counter.add([x_best] * len(hist), hist, fails)
    return f"multi-start: {len(trial)} Sobol trial points, {len(starts)} Nelder-Mead local searches"


def _row(
    variant: str,
    space: WeightSpace,
    x: np.ndarray,
    ev: Evaluation,
    counter: _Counter | None,
    wall: float,
    method: str,
    seed: int,
    message: str,
) -> TuningResult:
    d = space.diagonal(x)
    Q, R = space.weights(x)
    hist = np.array(counter.history if counter else [ev.J])
    if ev.parts is None:
        raise ConfigError(f"the {variant} design fails ({ev.failure}); no cost to report")
    return TuningResult(
        variant=variant,
        names=space.names,
        free=space.free if counter else (),
        diagonal=d,
        Q=Q,
        R=R,
        J=float(ev.J),
        parts=ev.parts,
        success=ev.success,
        evaluations=len(hist),
        failures=dict(counter.failures) if counter else {k: 0 for k in FAILURE_KINDS},
        wall_time=wall,
        history=hist,
        method=method,
        seed=seed,
        message=message,
    )


def _initial(ev: Evaluator, space: WeightSpace, opts: SearchOptions) -> tuple[Evaluation, float]:
    Q0, R0 = space.weights(space.x0())
    t0 = time.perf_counter()
    e0 = ev.evaluate(Q0, R0)
    if e0.failure is not None:
        raise ConfigError(
            f"the initial weights fail on the tuning scenarios ({e0.failure}); start from weights whose closed loop swings up"
        )
    return e0, time.perf_counter() - t0


def _search_one(
    ev: Evaluator,
    backend: Backend,
    variant: str | Sequence[str],
    opts: SearchOptions,
    e0: Evaluation,
    progress: Progress | None,
) -> TuningResult:
    t0 = time.perf_counter()
    Q0, R0 = ev.design.case.Q, ev.design.case.R
    space = WeightSpace.build(Q0, R0, variant, lower=opts.lower, upper=opts.upper, bounds=opts.bounds)
    counter = _Counter(progress)
    counter.add([space.x0()], [e0.J], [None])  # the initial design is the first evaluation
    message = _de(backend, space, opts, counter) if opts.method == "de" else _multistart(backend, space, opts, counter)
    if counter.best_x is None:  # pragma: no cover - the initial design is always counted
        raise RuntimeError("internal: the search recorded no evaluation")
    best = ev.evaluate(*space.weights(counter.best_x))
    name = variant if isinstance(variant, str) else "free: " + ", ".join(space.free)
    return _row(name, space, counter.best_x, best, counter, time.perf_counter() - t0, opts.method, opts.seed, message)


def _evaluator(
    design: Design, scenarios: Sequence[TuningScenario] | None, cost: CostDefinition | None, require_success: bool
) -> Evaluator:
    return Evaluator(design, tuple(scenarios or ()), cost=cost, require_success=require_success)


def table_1(
    design: Design,
    variants: Sequence[str | Sequence[str]] = VARIANTS,
    *,
    scenarios: Sequence[TuningScenario] | None = None,
    cost: CostDefinition | None = None,
    options: SearchOptions | None = None,
    workers: int | None = None,
    scheduler: Any = None,
    progress: Callable[[str, int, float], None] | None = None,
) -> Table1:
    """The paper's Table 1 for a design: the initial weights and one search per variant.

    Parameters
    ----------
    design : Design
        Its case's ``Q`` and ``R`` are the initial weights; its reference is what is tracked (use
        ``Case(reference="paper")`` for the paper's 10 ms reference).
    variants : sequence
        ``"all"``, ``"fixed-R"`` or lists of free weight names.
    scenarios : sequence of TuningScenario, optional
        Default: the nominal plant from the reference's start.
    cost : CostDefinition, optional
        Default: feedback part, ``w = design.case.energy_weight``.
    options : SearchOptions, optional
    workers : int, optional
        Local worker processes (default: the CPUs available; 1 runs in this process).
    scheduler : str or distributed.Client, optional
        Run on this Dask cluster instead.
    progress : callable, optional
        ``progress(variant, evaluations, best_J)`` after every batch.

    Returns
    -------
    Table1
    """
    opts = options or SearchOptions()
    t0 = time.perf_counter()
    ev = _evaluator(design, scenarios, cost, opts.require_success)
    space0 = WeightSpace.build(design.case.Q, design.case.R, "all", lower=opts.lower, upper=opts.upper)
    e0, t_eval = _initial(ev, space0, opts)
    ev.penalty = opts.penalty_factor * e0.J
    initial = _row("initial", space0, space0.x0(), e0, None, t_eval, "", opts.seed, "")
    results = []
    with make_backend(ev, workers=workers, scheduler=scheduler) as backend:
        for v in variants:
            name = v if isinstance(v, str) else "free: " + ", ".join(v)
            cb = None if progress is None else (lambda n, J, _name=name: progress(_name, n, J))
            results.append(_search_one(ev, backend, v, opts, e0, cb))
        desc = backend.describe()
    system = ev.design.system
    return Table1(initial, results, ev.cost, ev.scenarios, desc, time.perf_counter() - t0, system.states, system.inputs)


def tune(
    design: Design,
    variant: str | Sequence[str] = "all",
    *,
    scenarios: Sequence[TuningScenario] | None = None,
    cost: CostDefinition | None = None,
    options: SearchOptions | None = None,
    workers: int | None = None,
    scheduler: Any = None,
    progress: Progress | None = None,
) -> TuningResult:
    """One search: the best diagonal weights of ``variant`` for the design's trajectory.

    See :func:`table_1` for the parameters; ``progress(evaluations, best_J)``.

    Examples
    --------
    >>> from swingup.pipeline import design, get_case
    >>> from swingup.tuning import SearchOptions, tune
    >>> d = design(get_case("paper").replace(reference="paper"))
    >>> r = tune(d, "fixed-R", options=SearchOptions(n_trial=8, n_local=1, local_maxfev=10), workers=1)
    >>> bool(r.J <= r.history[0]), r.evaluations == r.history.size
    (True, True)
    """
    cb = None if progress is None else (lambda _v, n, J: progress(n, J))
    return table_1(
        design, [variant], scenarios=scenarios, cost=cost, options=options, workers=workers, scheduler=scheduler, progress=cb
    ).results[0]
