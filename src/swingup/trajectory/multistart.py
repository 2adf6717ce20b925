"""Multi-start: solve a transition from many starts, report every local optimum, keep the best.

A swing-up has many local optima (how often and which way the links swing before they rise), and
the one a single solve lands in depends on its start: the double preset lands at an objective of
46.1 from the ``linear`` guess and at 24.4 from ``smooth``; the paper's case at 17.51 from
``linear`` and 16.37 from ``rest``. :func:`run_multistart` solves from

* each named guess of :attr:`MultiStartOptions.guesses` (``rest``: hanging, ``u = 0``), ``swing``
  expanded into ``swing_seeds`` sign patterns of the swing;
* each horizon factor of :attr:`MultiStartOptions.horizons` (``!= 1``): the problem solved at
  ``factor * T`` from ``smooth``, then the real problem from that solution (time-stretched when
  longer, :func:`~swingup.trajectory.guesses.delayed_guess` when shorter);

in parallel (:mod:`swingup._util.parallel`: a local process pool, or a Dask cluster when a scheduler
is given; the same machinery as the weight tuning), groups the converged solves into distinct
local optima (objectives equal to ``same_tol``), measures each (objective, peak input, peak rates,
track use and, when the caller gives a gain function, the largest feedback gain) and keeps the best
by a :data:`Criterion`: a function ``LocalOptimum -> float``, lower is better (``"objective"`` by
default; registered by name in :data:`CRITERIA`, so a robustness criterion plugs in with
:func:`register_criterion`). A criterion may also have a method ``details(optimum) -> dict`` (its
values go into the report's rows) and one ``for_case(case) -> Criterion``, with which
:func:`swingup.pipeline.solve_case` binds it to the case being designed: so does ``"robust"``
(:class:`swingup.analysis.robustness.RobustCriterion`, registered when :mod:`swingup.analysis` is
imported), the Monte Carlo success on common draws of each optimum's TV-LQR design.

:func:`~swingup.trajectory.retry.solve_robust` runs it in place of its guesses when
``RetryOptions.multistart`` is set, then refines the best as usual; the returned trajectory
carries the :class:`MultiStartReport` (``traj.report.multistart``).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._util import parallel
from ..errors import ConfigError, SwingupError
from ..models.system import dumps, loads
from .guesses import GUESSES, GuessLike, delayed_guess, swing_guess
from .problem import TransitionProblem
from .result import Trajectory
from .transcription import Transcription, options_intervals

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LocalOptimum:
    """One distinct local optimum found by the multi-start.

    Attributes
    ----------
    objective : float
        The NLP's objective (the integral of the running cost).
    peak_input : float
        ``max |u|`` on the 1 ms grid.
    peak_rates : tuple of float
        ``max |v|`` of each rate state (``rate_names``) on the 1 ms grid.
    rate_names : tuple of str
    track_use : float or None
        ``max |x| / bound`` of the track (``None`` without a bound on ``x``).
    largest_gain : float or None
        ``max |K|`` of the feedback along it (given by the caller's gain function; ``None`` without).
    starts : tuple of str
        The starts that converged to it.
    iterations : int
        IPOPT iterations of the first of them.
    trajectory : Trajectory
    """

    objective: float
    peak_input: float
    peak_rates: tuple[float, ...]
    rate_names: tuple[str, ...]
    track_use: float | None
    largest_gain: float | None
    starts: tuple[str, ...]
    iterations: int
    trajectory: Trajectory = dataclasses.field(repr=False, compare=False)

    @property
    def peak_rate(self) -> float:
        """The largest of :attr:`peak_rates` (0 without rate states)."""
        return max(self.peak_rates, default=0.0)


Criterion = Callable[[LocalOptimum], float]
"""Scores a local optimum; the multi-start keeps the lowest score."""


def _objective(o: LocalOptimum) -> float:
    return o.objective


def _largest_gain(o: LocalOptimum) -> float:
    if o.largest_gain is None:
        raise ConfigError("the criterion 'largest_gain' needs the gains: run the multi-start through the design (design() / swingup run)")
    return o.largest_gain


CRITERIA: dict[str, Criterion] = {
    "objective": _objective,
    "largest_gain": _largest_gain,
    "peak_input": lambda o: o.peak_input,
    "peak_rate": lambda o: o.peak_rate,
}
"""The named criteria (lower is better): ``objective`` (the default), ``largest_gain``, ``peak_input``, ``peak_rate``."""


def register_criterion(name: str, criterion: Criterion, *, replace: bool = False) -> Criterion:
    """Add a criterion to :data:`CRITERIA` (a function ``LocalOptimum -> float``, lower is better).

    Raises
    ------
    ConfigError
        A bad name, something not callable, or a taken name (without ``replace``).
    """
    from .._util.names import check_identifier

    check_identifier(name, "criterion name", error=ConfigError)
    if not callable(criterion):
        raise ConfigError(f"criterion {name!r} must be a function LocalOptimum -> float, got {type(criterion).__name__}")
    if name in CRITERIA and CRITERIA[name] is not criterion and not replace:
        raise ConfigError(f"a criterion named {name!r} is already registered; pick another name or pass replace=True")
    CRITERIA[name] = criterion
    return criterion


def get_criterion(criterion: str | Criterion) -> Criterion:
    """The criterion of a name of :data:`CRITERIA` (a function is returned as it is)."""
    if callable(criterion):
        return criterion
    try:
        return CRITERIA[criterion]
    except KeyError:
        raise ConfigError(f"unknown multi-start criterion {criterion!r}; valid: {', '.join(CRITERIA)}") from None


@dataclass(frozen=True)
class MultiStartOptions:
    """Options of the multi-start (:func:`run_multistart`).

    Parameters
    ----------
    guesses : tuple of str
        Named guesses to start from at the real horizon (``swing`` expands into ``swing_seeds``
        sign patterns).
    swing_seeds : int
        Sign patterns of the ``swing`` guess (seed ``k``'s bits flip the swing of each angle).
    horizons : tuple of float
        Horizon factors (``> 0``, ``!= 1``): solve at ``factor * T`` from ``smooth``, then the real
        problem from that solution.
    criterion : str or callable
        Which optimum is kept: a name of :data:`CRITERIA` or a :data:`Criterion`.
    workers : int
        Processes (1: in this process; ``None``: one per CPU).
    scheduler : str, optional
        A Dask scheduler address: run the starts on that cluster instead.
    max_iter : int
        IPOPT iteration limit of each start (a start that needs more is reported as failed).
    same_tol : float
        Converged starts whose objectives agree to this relative tolerance are one optimum.
    """

    guesses: tuple[str, ...] = ("linear", "smooth", "swing", "rest")
    swing_seeds: int = 2
    horizons: tuple[float, ...] = ()
    criterion: str | Criterion = "objective"
    workers: int | None = 1
    scheduler: str | None = None
    max_iter: int = 200
    same_tol: float = 1e-6

    def __post_init__(self) -> None:
        bad = [g for g in self.guesses if g not in GUESSES]
        if bad:
            raise ConfigError(f"unknown multi-start guesses {bad}; valid: {', '.join(GUESSES)}")
        if isinstance(self.swing_seeds, bool) or not isinstance(self.swing_seeds, int) or self.swing_seeds < 0:
            raise ConfigError(f"swing_seeds must be a whole number >= 0, got {self.swing_seeds!r}")
        if any(not (f > 0 and f != 1.0) for f in self.horizons):
            raise ConfigError(f"multi-start horizons are factors of T, > 0 and != 1, got {self.horizons}")
        if self.workers is not None:
            parallel.check_workers(self.workers)
        if self.scheduler is not None:
            parallel.check_scheduler_address(self.scheduler, "multi-start scheduler")
        if self.max_iter < 1 or not self.same_tol > 0:
            raise ConfigError(f"max_iter must be >= 1 and same_tol > 0, got {self.max_iter}, {self.same_tol}")
        get_criterion(self.criterion)
        if not self.starts():
            raise ConfigError("the multi-start has no start: give guesses or horizons")

    def starts(self) -> list[tuple[str, str, float]]:
        """Every start as ``(label, guess name, horizon factor)``."""
        out: list[tuple[str, str, float]] = []
        for g in self.guesses:
            if g == "swing":
                out += [(f"swing seed={k}", f"swing:{k}", 1.0) for k in range(self.swing_seeds)]
            else:
                out.append((g, g, 1.0))
        out += [(f"T x{f:g}", "smooth", float(f)) for f in self.horizons]
        return out


@dataclass(frozen=True)
class StartOutcome:
    """One start of the multi-start.

    Attributes
    ----------
    label : str
    success : bool
    status : str
        IPOPT's status, or the error's class name.
    iterations : int
        IPOPT iterations (both solves of a horizon start).
    time : float
        Wall time in its worker (s).
    objective : float or None
    message : str
        The error message of a failed start.
    optimum : int or None
        Index of its optimum in :attr:`MultiStartReport.optima`.
    """

    label: str
    success: bool
    status: str
    iterations: int
    time: float
    objective: float | None = None
    message: str = ""
    optimum: int | None = None


@dataclass(frozen=True)
class MultiStartReport:
    """What the multi-start found.

    Attributes
    ----------
    starts : tuple of StartOutcome
    optima : tuple of LocalOptimum
        The distinct local optima, by objective.
    best : int
        Index in ``optima`` of the one kept.
    criterion : str
    backend : str
    total_time : float
    scores : tuple of float
        Each optimum's score by the criterion (lower is better).
    details : tuple of dict
        Each optimum's plain values from the criterion's ``details(optimum)`` method, when it has
        one (the ``robust`` criterion: success rate, interval, cost, failures); else empty dicts.
    """

    starts: tuple[StartOutcome, ...]
    optima: tuple[LocalOptimum, ...]
    best: int
    criterion: str
    backend: str
    total_time: float
    scores: tuple[float, ...] = ()
    details: tuple[dict[str, Any], ...] = ()

    @property
    def kept(self) -> LocalOptimum:
        """The optimum kept."""
        return self.optima[self.best]

    def rows(self) -> list[dict[str, Any]]:
        """One row per local optimum (plain values, for tables and JSON)."""
        out = []
        for i, o in enumerate(self.optima):
            out.append(
                {
                    "kept": i == self.best,
                    "objective": o.objective,
                    "peak_input": o.peak_input,
                    "peak_rate": o.peak_rate,
                    "largest_gain": o.largest_gain,
                    "track_use": o.track_use,
                    "iterations": o.iterations,
                    "starts": ", ".join(o.starts),
                    **({"score": self.scores[i]} if self.scores else {}),
                    **(self.details[i] if self.details else {}),
                }
            )
        return out

    def table(self) -> str:
        """The optima as a Markdown table, then the starts that failed."""
        robust = any("robust_success" in d for d in self.details)
        lines = [
            "| kept | objective | peak input | peak rate | largest gain | track use |" + (" robust success | cost |" if robust else "")
            + " iterations | starts |",
            "| --- | ---: | ---: | ---: | ---: | ---: |" + (" ---: | ---: |" if robust else "") + " ---: | --- |",
        ]
        for r in self.rows():
            gain = "-" if r["largest_gain"] is None else f"{r['largest_gain']:.4g}"
            track = "-" if r["track_use"] is None else f"{100 * r['track_use']:.0f} %"
            score = ""
            if robust:
                score = (f" {100 * r['robust_success']:.1f} % [{100 * r['robust_low']:.1f}, {100 * r['robust_high']:.1f}] of {r['robust_runs']} |"
                         f" {r['robust_mean_cost']:.3g} |")
            lines.append(
                f"| {'*' if r['kept'] else ''} | {r['objective']:.6g} | {r['peak_input']:.4g} | {r['peak_rate']:.4g} | "
                f"{gain} | {track} |{score} {r['iterations']} | {r['starts']} |"
            )
        failed = [s for s in self.starts if not s.success]
        if failed:
            lines.append("")
            lines.append("failed starts: " + "; ".join(f"{s.label} ({s.status})" for s in failed))
        return "\n".join(lines)

    def summary(self) -> str:
        """One line: how many starts, how many optima, which was kept and why."""
        k = self.kept
        ok = sum(s.success for s in self.starts)
        return (
            f"multi-start: {len(self.starts)} starts ({ok} converged) on {self.backend}, {len(self.optima)} local optima, "
            f"kept objective {k.objective:.6g} by {self.criterion} (from {k.starts[0]}), {self.total_time:.2f} s"
        )


# ---------------------------------------------------------------------------------------------- the work
@dataclass(frozen=True, eq=False)
class _Context:
    member: Transcription
    problem: TransitionProblem
    options: Any


_SOLVE_LOCK = threading.Lock()
"""One solve at a time per process: the threads of a Dask worker share the built solvers."""


def _load_context(payload: bytes) -> _Context:
    ctx: _Context = loads(payload)
    return ctx


def _guess_of(name: str) -> GuessLike:
    if name.startswith("swing:"):
        seed = int(name.split(":", 1)[1])

        def seeded(problem: TransitionProblem, mesh: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            return swing_guess(problem, mesh, seed=seed)

        return seeded
    return name


def _run_start(ctx: _Context, start: tuple[str, str, float]) -> tuple[str, bool, str, int, float, str, bytes | None]:
    """One start in a worker: ``(label, success, status, iterations, time, message, solution)``.

    The solution travels as the reference, the statistics, the knots and the multipliers only (pickled with
    :func:`~swingup.models.system.dumps`); the caller puts its own problem back around them.
    """
    with _SOLVE_LOCK:
        return _solve_start(ctx, start)


def _solve_start(ctx: _Context, start: tuple[str, str, float]) -> tuple[str, bool, str, int, float, str, bytes | None]:
    label, guess, factor = start
    t0 = time.perf_counter()
    iters = 0
    try:
        guess_v: GuessLike = _guess_of(guess)
        if factor != 1.0:
            T2 = ctx.problem.T * factor
            n2 = max(2, int(round(options_intervals(ctx.options) * factor)))
            easy = ctx.member.solve(ctx.problem.replace(T=T2), dataclasses.replace(ctx.options, n_intervals=n2, mesh=None), guess=guess_v)
            iters += easy.stats.iterations
            guess_v = delayed_guess(easy) if factor < 1 else easy
        tr = ctx.member.solve(ctx.problem, ctx.options, guess=guess_v)
    except SwingupError as exc:  # the iterations of a failed solve are unknown
        return label, False, type(exc).__name__, -1, time.perf_counter() - t0, str(exc), None
    iters += tr.stats.iterations
    payload = dumps((tr.reference, tr.stats, tr.knots, tr.transcription, tr.duals))
    return label, True, tr.stats.status, iters, time.perf_counter() - t0, "", payload


def _measure(problem: TransitionProblem, tr: Trajectory, dt: float) -> tuple[float, tuple[float, ...], tuple[str, ...], float | None]:
    sys_ = problem.system
    t = np.linspace(0.0, tr.horizon, int(round(tr.horizon / dt)) + 1)
    X, U = tr.evaluate(t)
    rates = [j for _, j in sys_.rate_pairs()]
    peak_rates = tuple(float(np.max(np.abs(X[:, j]))) for j in rates)
    names = tuple(sys_.state_names[j] for j in rates)
    track = None
    b = problem.state_bounds.get("x")
    if b is not None:
        half = max(abs(b[0]), abs(b[1]))
        track = float(np.max(np.abs(X[:, sys_.state_index("x")])) / half)
    return float(np.max(np.abs(U))), peak_rates, names, track


def run_multistart(
    member: Transcription,
    problem: TransitionProblem,
    options: Any,
    ms: MultiStartOptions,
    *,
    initial_guess: Trajectory | None = None,
    gain: Callable[[Trajectory], float] | None = None,
    dense_dt: float = 1e-3,
) -> tuple[Trajectory, MultiStartReport]:
    """Solve from every start of ``ms``, group the local optima and keep the best by ``ms.criterion``.

    Parameters
    ----------
    member : Transcription
    problem : TransitionProblem
    options : the member's options
        The mesh and solver options of every start (``max_iter`` lowered to ``ms.max_iter``).
    ms : MultiStartOptions
    initial_guess : Trajectory, optional
        Also start from this solution.
    gain : callable, optional
        ``gain(trajectory) -> max |K|`` of the feedback along an optimum (the design passes the
        TV-LQR of its weights); evaluated once per distinct optimum, in this process.
    dense_dt : float
        Grid of the peak and track measures.

    Returns
    -------
    (Trajectory, MultiStartReport)
        The kept optimum and the report.

    Raises
    ------
    SolverError
        No start converged (the message lists them).
    """
    from ..errors import SolverError

    t0 = time.perf_counter()
    opts = dataclasses.replace(options, max_iter=min(int(options.max_iter), int(ms.max_iter)), initial_guess=None)
    starts = ms.starts()
    refused = sorted({g for _, g, _ in starts if g.split(":")[0] not in member.guesses} | ({"smooth"} - set(member.guesses) if ms.horizons else set()))
    if refused:
        raise ConfigError(
            f"transcription {member.name!r} does not accept the guesses {refused}; set the multi-start guesses to some of "
            f"{', '.join(member.guesses) or '(none)'}"
        )
    ctx = _Context(member, problem, opts)
    results: list[tuple[str, bool, str, int, float, str, bytes | None]] = []
    if initial_guess is not None:
        t1 = time.perf_counter()
        try:
            given = member.solve(problem, opts, guess=initial_guess)
            results.append(("given", True, given.stats.status, given.stats.iterations, time.perf_counter() - t1, "",
                            dumps((given.reference, given.stats, given.knots, given.transcription, given.duals))))
        except SwingupError as exc:
            results.append(("given", False, type(exc).__name__, -1, time.perf_counter() - t1, str(exc), None))
    with parallel.make_backend(ctx, lambda: dumps(ctx), _load_context, workers=ms.workers, scheduler=ms.scheduler) as backend:
        results += backend.map(_run_start, starts)
        where = backend.describe()
    # group the converged starts into optima
    solved: list[tuple[str, int, Trajectory]] = []
    for label, ok, _status, iters, _t, _msg, payload in results:
        if ok and payload is not None:
            ref, stats, knots, name, duals = loads(payload)
            solved.append((label, iters, Trajectory(problem=problem, reference=ref, stats=stats, transcription=name, knots=knots, duals=duals)))
    if not solved:
        listing = "\n  ".join(f"{r[0]}: {r[2]}" + (f" - {r[5]}" if r[5] else "") for r in results)
        raise SolverError(
            f"no multi-start start converged for {problem.describe()} ({len(results)} starts):\n  {listing}\n"
            "Lengthen the horizon T, relax the input or track bounds, add mesh intervals or raise the multi-start max_iter."
        )
    solved.sort(key=lambda s: s[2].stats.objective)
    groups: list[list[tuple[str, int, Trajectory]]] = []
    for s in solved:
        if groups and abs(s[2].stats.objective - groups[-1][0][2].stats.objective) <= ms.same_tol * max(1.0, abs(groups[-1][0][2].stats.objective)):
            groups[-1].append(s)
        else:
            groups.append([s])
    optima = []
    index_of: dict[str, int] = {}
    for i, g in enumerate(groups):
        label, iters, tr = g[0]
        peak_u, peak_v, names, track = _measure(problem, tr, dense_dt)
        optima.append(
            LocalOptimum(
                objective=float(tr.stats.objective), peak_input=peak_u, peak_rates=peak_v, rate_names=names, track_use=track,
                largest_gain=None if gain is None else float(gain(tr)), starts=tuple(s[0] for s in g), iterations=iters, trajectory=tr,
            )
        )
        for s in g:
            index_of[s[0]] = i
    crit = get_criterion(ms.criterion)
    scores = [float(crit(o)) for o in optima]
    best = int(np.argmin(scores))
    describe = getattr(crit, "details", None)
    details = tuple(dict(describe(o)) for o in optima) if callable(describe) else ()
    outcomes = tuple(
        StartOutcome(
            label=r[0], success=r[1], status=r[2], iterations=r[3], time=r[4],
            objective=optima[index_of[r[0]]].objective if r[0] in index_of else None, message=r[5], optimum=index_of.get(r[0]),
        )
        for r in results
    )
    crit_name = ms.criterion if isinstance(ms.criterion, str) else getattr(ms.criterion, "name", None) or getattr(ms.criterion, "__name__", "custom")
    report = MultiStartReport(outcomes, tuple(optima), best, str(crit_name), where, time.perf_counter() - t0, tuple(scores), details)
    log.info("%s", report.summary())
    return optima[best].trajectory, report

