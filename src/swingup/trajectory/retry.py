"""Reliable trajectory generation: retries, continuation and mesh refinement, with a report.

Written against the :class:`~swingup.trajectory.transcription.Transcription` protocol: every solve
is ``member.solve(problem, options, guess=...)`` of the chosen transcription (a registry name or a
member; default ``"hermite_simpson"``), and the refinement asks the member (``member.refine``).

:func:`solve_robust` tries, in order, until one attempt converges:

0. for a long horizon (``T >= 2 short_horizon``), **a lead-in from a shorter horizon**: the problem
   solved at ``short_horizon`` first, then the real one from that solution delayed to the end of the
   horizon, at rest before it (:func:`~swingup.trajectory.guesses.delayed_guess`: an exact solution
   of the dynamics when the start is an equilibrium); the paper's case at ``T = 8 s`` takes 39 + 18
   IPOPT iterations so, against 200 from the ``linear`` guess, and finds a cheaper swing-up;
1. the given ``initial_guess`` (if any), then each named guess of :class:`RetryOptions.guesses`
   (``smooth``, ``linear``, then ``swing`` with ``swing_seeds`` sign patterns);
2. **continuation in the horizon**: solve with ``T * factor`` for each of ``continuation_T``
   (longer horizons are easier), then solve the real problem from that solution (time-scaled);
3. **continuation in the parameters** (when ``continuation_params`` is given): solve the model with
   those parameter values (e.g. the nominal ones), then walk in ``continuation_steps`` linear
   steps to the real parameters, each step starting from the previous solution.

With ``multistart`` (:class:`~swingup.trajectory.multistart.MultiStartOptions`) the guesses are
replaced by the multi-start (:func:`~swingup.trajectory.multistart.run_multistart`): every start is
solved, in parallel where asked, every local optimum is reported and the best by the criterion is
kept (the continuations still run if no start converges).

The converged solution is then refined (:mod:`swingup.trajectory.refine`) until its dense
reference meets ``defect_tol`` (or ``max_refinements`` passes, or the transcription cannot refine
further). Every solve is recorded as an :class:`Attempt`; the result is a :class:`RobustTrajectory`
(a :class:`Trajectory` with the :class:`SolveReport` attached), and when every attempt fails the
:class:`SolverError` lists them.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError, SolverError, SwingupError
from .guesses import GuessLike, delayed_guess, swing_guess
from .multistart import MultiStartOptions, MultiStartReport, run_multistart
from .problem import TransitionProblem
from .refine import DefectReport, dense_defect_report
from .result import Trajectory
from .transcription import Transcription, get_transcription, options_intervals, transcription_options

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RetryOptions:
    """Options of :func:`solve_robust`.

    Parameters
    ----------
    defect_tol : float
        Tolerance on the relative dense defect at 1 ms (see :mod:`swingup.trajectory.refine`);
        default 5 % of each state equation's peak magnitude.
    max_refinements : int
        Refinement passes at most.
    strict : bool
        Raise :class:`SolverError` when the tolerance is not met after ``max_refinements``
        (default: return the last solution; its report says ``met_tolerance=False``).
    guesses : tuple of str
        Named initial guesses tried in order (``"swing"`` expands into ``swing_seeds`` attempts).
    swing_seeds : int
    continuation_T : tuple of float
        Horizon factors (> 1) for the continuation in ``T``.
    continuation_params : mapping, optional
        Parameter values of an easier problem to continue from (e.g. the nominal plant).
    continuation_steps : int
    max_iter : int
        IPOPT iteration limit of each attempt (refinement solves use the transcription options').
    dense_dt : float
        Grid of the dense-defect check (1 ms).
    short_horizon : float, optional
        Horizons of at least twice this (s) are first solved at this horizon (the lead-in, see the
        module notes); ``None`` never.
    multistart : MultiStartOptions, optional
        Solve from every start of the multi-start instead of the first guess that converges.
    """

    defect_tol: float = 5e-2
    max_refinements: int = 3
    strict: bool = False
    guesses: tuple[str, ...] = ("linear", "smooth", "swing")
    swing_seeds: int = 2
    continuation_T: tuple[float, ...] = (1.2, 1.5)
    continuation_params: Mapping[str, float] | None = None
    continuation_steps: int = 3
    max_iter: int = 400
    dense_dt: float = 1e-3
    short_horizon: float | None = 2.0
    multistart: MultiStartOptions | None = None

    def __post_init__(self) -> None:
        if not self.defect_tol > 0:
            raise ConfigError(f"defect_tol must be positive, got {self.defect_tol}")
        if self.max_refinements < 0 or self.swing_seeds < 0 or self.continuation_steps < 1:
            raise ConfigError("max_refinements and swing_seeds must be >= 0 and continuation_steps >= 1")
        if any(f <= 1.0 for f in self.continuation_T):
            raise ConfigError(f"continuation_T factors must exceed 1 (longer horizons), got {self.continuation_T}")
        if self.short_horizon is not None and not self.short_horizon > 0:
            raise ConfigError(f"short_horizon must be a positive number of seconds (or None), got {self.short_horizon}")
        if self.multistart is not None and not isinstance(self.multistart, MultiStartOptions):
            raise ConfigError(f"multistart must be MultiStartOptions, got {type(self.multistart).__name__}")
        from .guesses import GUESSES

        bad = [g for g in self.guesses if g not in GUESSES]
        if bad:
            raise ConfigError(f"unknown guesses {bad}; valid: {', '.join(GUESSES)}")


@dataclass(frozen=True)
class Attempt:
    """One NLP solve made by :func:`solve_robust`.

    Attributes
    ----------
    stage : str
        ``guess``, ``continuation_T``, ``continuation_params`` or ``refine``.
    detail : str
        Which guess, horizon or parameter step.
    n_intervals : int
    success : bool
    status : str
        IPOPT's status, or the error's class name.
    iterations : int
        IPOPT iterations (-1 when unknown).
    time : float
        Wall time (s).
    max_relative_defect : float or None
        The dense defect of the solution (for successful solves of the real problem).
    message : str
        The error message of a failed attempt.
    """

    stage: str
    detail: str
    n_intervals: int
    success: bool
    status: str
    iterations: int
    time: float
    max_relative_defect: float | None = None
    message: str = ""


@dataclass(frozen=True)
class SolveReport:
    """What :func:`solve_robust` did.

    Attributes
    ----------
    attempts : tuple of Attempt
    defect : DefectReport
        The dense defect of the returned trajectory.
    defect_tol : float
    met_tolerance : bool
    total_time : float
        Wall time of the whole call (s).
    total_iterations : int
    multistart : MultiStartReport or None
        Every local optimum the multi-start found (with ``RetryOptions.multistart``).
    """

    attempts: tuple[Attempt, ...]
    defect: DefectReport
    defect_tol: float
    met_tolerance: bool
    total_time: float
    total_iterations: int
    multistart: MultiStartReport | None = None

    def summary(self) -> str:
        """One line per attempt."""
        lines = []
        for a in self.attempts:
            d = "" if a.max_relative_defect is None else f", defect {a.max_relative_defect:.3g}"
            lines.append(
                f"{a.stage}[{a.detail}]: N={a.n_intervals}, {a.status}, {a.iterations} it, {a.time:.2f} s{d}"
                + (f" ({a.message})" if a.message and not a.success else "")
            )
        return "\n".join(lines)


@dataclass(frozen=True, eq=False)
class RobustTrajectory(Trajectory):
    """A :class:`Trajectory` with the :class:`SolveReport` of how it was obtained."""

    report: SolveReport | None = None

    @property
    def attempts(self) -> tuple[Attempt, ...]:
        """Every solve that was made (failed ones included)."""
        return () if self.report is None else self.report.attempts


_Run = Callable[[list[Attempt]], "Trajectory | None"]


RobustOptions = RetryOptions
"""The former name of :class:`RetryOptions` (``Case(robust=RobustOptions())`` keeps working)."""


def _continuation_guess(ro: RetryOptions) -> str:
    """The named guess the easier problems of the continuations start from."""
    first = ro.guesses[0] if ro.guesses else "linear"
    return "smooth" if first == "swing" else first


def _try(
    member: Transcription,
    stage: str,
    detail: str,
    problem: TransitionProblem,
    opts: Any,
    guess: GuessLike | None,
    log_: list[Attempt],
    check: bool,
) -> Trajectory | None:
    t0 = time.perf_counter()
    try:
        tr = member.solve(problem, opts, guess=guess)
    except SwingupError as exc:
        log_.append(Attempt(stage, detail, options_intervals(opts), False, type(exc).__name__, -1, time.perf_counter() - t0, None, str(exc)))
        log.info("%s[%s] failed: %s", stage, detail, exc)
        return None
    dd = dense_defect_report(tr).max_relative if check else None
    log_.append(Attempt(stage, detail, tr.knots.size - 1, True, tr.stats.status, tr.stats.iterations, time.perf_counter() - t0, dd))
    return tr


def _candidates(member: Transcription, problem: TransitionProblem, opts: Any, ro: RetryOptions) -> list[tuple[str, str, _Run]]:
    base = dataclasses.replace(opts, max_iter=min(int(opts.max_iter), int(ro.max_iter)))
    attempt = functools.partial(_try, member)
    out: list[tuple[str, str, _Run]] = []

    def guessed(detail: str, guess: Any) -> _Run:
        def run(lg: list[Attempt]) -> Trajectory | None:
            return attempt("guess", detail, problem, base, guess, lg, True)

        return run

    if opts.initial_guess is not None:
        out.append(("guess", "given", guessed("given", opts.initial_guess)))
    if ro.short_horizon is not None and problem.T >= 2.0 * ro.short_horizon:
        Ts = float(ro.short_horizon)

        def lead_in(lg: list[Attempt]) -> Trajectory | None:
            n_s = max(2, int(round(options_intervals(base) * Ts / problem.T)))
            short_opts = dataclasses.replace(base, n_intervals=n_s, mesh=None)
            d = f"T={Ts:g}"
            short = attempt("lead_in", d, problem.replace(T=Ts), short_opts, _continuation_guess(ro), lg, False)
            if short is None:
                return None
            return attempt("lead_in", f"T={problem.T:g} from {d}", problem, base, delayed_guess(short), lg, True)

        out.append(("lead_in", f"T={Ts:g}", lead_in))
    for name in ro.guesses:
        if name == "swing":
            for seed in range(ro.swing_seeds):
                d = f"swing seed={seed}"
                out.append(("guess", d, guessed(d, functools.partial(swing_guess, seed=seed))))
        else:
            out.append(("guess", name, guessed(name, name)))
    first = _continuation_guess(ro)
    for fac in ro.continuation_T:
        def cont_T(lg: list[Attempt], fac: float = fac) -> Trajectory | None:
            T2 = problem.T * fac
            d = f"T={T2:g}"
            easy = attempt("continuation_T", d, problem.replace(T=T2), base, first, lg, False)
            if easy is None:
                return None
            return attempt("continuation_T", f"T={problem.T:g} from {d}", problem, base, easy, lg, True)

        out.append(("continuation_T", f"x{fac:g}", cont_T))
    if ro.continuation_params:
        start_params = dict(ro.continuation_params)

        def cont_p(lg: list[Attempt]) -> Trajectory | None:
            sys_ = problem.system
            start = sys_.with_params(**start_params)
            p0, p1 = start.param_values, sys_.param_values
            prev = attempt("continuation_params", "start", problem.replace(system=start), base, first, lg, False)
            for k in range(1, ro.continuation_steps + 1):
                if prev is None:
                    return None
                lam = k / ro.continuation_steps
                pv = dict(zip(sys_.param_names, (1 - lam) * p0 + lam * p1, strict=True))
                step_sys = sys_ if k == ro.continuation_steps else sys_.with_params(**pv)
                prev = attempt(
                    "continuation_params", f"step {k}/{ro.continuation_steps}", problem.replace(system=step_sys),
                    base, prev, lg, k == ro.continuation_steps,
                )
            return prev

        out.append(("continuation_params", "", cont_p))
    return out


def solve_robust(
    problem: TransitionProblem,
    options: Any | None = None,
    robust: RetryOptions | None = None,
    *,
    transcription: str | Transcription = "hermite_simpson",
    gain: Callable[[Trajectory], float] | None = None,
) -> RobustTrajectory:
    """Solve a transition problem with retries, continuation and mesh refinement.

    Parameters
    ----------
    problem : TransitionProblem
    options : options of the transcription, optional
        The starting mesh and solver options (:class:`CollocationOptions` for Hermite-Simpson; the
        guess is chosen by the retries). Default: the transcription's defaults.
    robust : RetryOptions, optional
    transcription : str or Transcription
        A name of :data:`~swingup.trajectory.transcription.TRANSCRIPTIONS` or a member.
    gain : callable, optional
        ``gain(trajectory) -> max |K|`` for the multi-start's table and criteria (the design passes
        its TV-LQR); unused without ``robust.multistart``.

    Returns
    -------
    RobustTrajectory
        ``.report`` (and ``.attempts``) says what was tried and the final dense defect.

    Raises
    ------
    SolverError
        Every attempt failed (the message lists them and what to change), or ``strict`` and the
        defect tolerance was not met.
    ConfigError
        An unknown transcription, options of another transcription, or a named guess of
        ``robust.guesses`` the transcription does not accept.

    Examples
    --------
    >>> from swingup.trajectory import paper_problem
    >>> from swingup.trajectory import solve_robust
    >>> traj = solve_robust(paper_problem())
    >>> traj.report.met_tolerance
    True
    """
    member = get_transcription(transcription)
    opts = transcription_options(member, options)
    ro = robust or RetryOptions()
    named = list(ro.guesses)
    if ro.continuation_T or ro.continuation_params:
        named.append(_continuation_guess(ro))
    refused = sorted({g for g in named if g not in member.guesses})
    if refused:
        raise ConfigError(
            f"transcription {member.name!r} does not accept the guesses {refused}; set RetryOptions.guesses "
            f"to some of {', '.join(member.guesses) or '(none)'}"
        )
    t0 = time.perf_counter()
    attempts: list[Attempt] = []
    tr: Trajectory | None = None
    ms_report: MultiStartReport | None = None
    candidates = _candidates(member, problem, opts, ro)
    if ro.multistart is not None:
        try:
            tr, ms_report = run_multistart(member, problem, opts, ro.multistart, initial_guess=opts.initial_guess, gain=gain, dense_dt=ro.dense_dt)
        except SolverError as exc:
            log.info("multi-start: %s", exc)
        else:
            for st in ms_report.starts:
                attempts.append(Attempt("multistart", st.label, options_intervals(opts), st.success, st.status, st.iterations, st.time, None, st.message))
        candidates = [c for c in candidates if c[0] not in ("guess", "lead_in")]
    for _, _, run in candidates:
        if tr is not None:
            break
        tr = run(attempts)
    if tr is None:
        listing = "\n  ".join(
            f"{a.stage}[{a.detail}] N={a.n_intervals}: {a.status}" + (f" - {a.message}" if a.message else "")
            for a in attempts
        )
        raise SolverError(
            f"no attempt converged for {problem.describe()} ({len(attempts)} solves):\n  {listing}\n"
            "Lengthen the horizon T, relax the input or track bounds, add mesh intervals, or pass a previous "
            "solution as the options' initial_guess (CollocationOptions.initial_guess)."
        )
    report = dense_defect_report(tr, ro.dense_dt)
    passes = 0
    for k in range(ro.max_refinements):
        if report.max_relative <= ro.defect_tol:
            break
        finer = member.refine(tr, opts, report, ro.defect_tol)
        if finer is None:
            break
        nxt = _try(member, "refine", f"pass {k + 1}", problem, finer, tr, attempts, True)
        if nxt is None:
            break
        tr = nxt
        passes += 1
        report = dense_defect_report(tr, ro.dense_dt)
    met = report.max_relative <= ro.defect_tol
    if not met:
        msg = (
            f"the dense defect {report.max_relative:.3g} exceeds the tolerance {ro.defect_tol:g} after "
            f"{passes} refinement passes ({tr.knots.size - 1} intervals); raise max_refinements, "
            "start from more intervals or relax defect_tol"
        )
        if ro.strict:
            raise SolverError(msg)
        log.warning(msg)
    total = time.perf_counter() - t0
    rep = SolveReport(
        attempts=tuple(attempts),
        defect=report,
        defect_tol=ro.defect_tol,
        met_tolerance=met,
        total_time=total,
        total_iterations=int(sum(max(a.iterations, 0) for a in attempts)),
        multistart=ms_report,
    )
    log.info("solve_robust: %d solves, %.2f s, defect %.3g", len(attempts), total, report.max_relative)
    return RobustTrajectory(
        problem=tr.problem, reference=tr.reference, stats=tr.stats, transcription=tr.transcription, knots=tr.knots, duals=tr.duals, report=rep
    )
