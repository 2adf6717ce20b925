"""Minimum-time transitions: the shortest horizon ``T`` within bounds, plus a small energy term.

The objective is ``J(T) = T + eps * integral (u / u_max)^2 dt`` over ``T_min <= T <= T_max``. Since
``|u| <= u_max``, the energy term is at most ``eps * T``, so ``J`` is minimised within ``eps * T`` of
the shortest feasible horizon ``T_f``; the term only decides between the horizons of that window and
makes the solution unique and smooth (a pure minimum-time input is bang-bang, which leaves the
feedback no authority). The horizon is an outer variable: every probe is a fixed-``T`` solve of the
chosen transcription (so every transcription supports it, and the mesh step stays the same: the
number of intervals follows ``T``), and ``T`` lives on the controller's grid (a multiple of ``dt``):

1. solve at the problem's own horizon (clipped to the bounds; the named guesses in turn) and, if
   no start converges there, at longer ones (``T <- T / 0.8``) up to ``T_max``;
2. **continuation downwards**: ``T <- 0.8 T`` (on the grid), each solve started from the last
   feasible solution time-compressed, until ``T_min`` is reached or two steps in a row fail (a
   single failure is stepped over: a long horizon's NLP can fail where a shorter one converges);
3. **bisection** between the last feasible and the first failed horizon, to one grid step; a probe
   starts from the nearest feasible solution, then from the named guesses;
4. ``J`` at the feasible grid horizons of ``[T_f, T_f (1 + eps)]``, the least kept.

A failed probe means that the solver converged from none of its starts, not a proof that no
transition exists: the result is the shortest horizon found feasible (``T``) and the longest found
infeasible (``T_infeasible``), one grid step apart unless ``T`` is at a bound.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError, SwingupError, TransitionInfeasibleError
from .guesses import GUESSES, GuessLike
from .problem import TransitionProblem
from .result import Trajectory
from .transcription import Transcription, get_transcription, options_intervals, transcription_options

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MinTimeOptions:
    """Options of :func:`solve_min_time`.

    Parameters
    ----------
    T_bounds : (float, float)
        ``T_min <= T <= T_max`` (s).
    energy_weight : float
        ``eps`` of ``J = T + eps * integral (u/u_max)^2 dt`` (``u_max``: the input bound's half-width;
        1 for an unbounded input).
    dt : float
        The horizon is a multiple of this (the controller's grid, 1 ms).
    interval : float, optional
        The mesh step (s); default: that of the options (``T / n_intervals`` of the problem given).
    guesses : tuple of str
        Named guesses tried when a probe's warm start fails.
    max_iter : int
        IPOPT iteration limit of each solve.
    shrink : float
        Factor of the continuation downwards (``0 < shrink < 1``).
    """

    T_bounds: tuple[float, float] = (0.5, 6.0)
    energy_weight: float = 1e-3
    dt: float = 1e-3
    interval: float | None = None
    guesses: tuple[str, ...] = ("smooth", "swing", "linear")
    max_iter: int = 300
    shrink: float = 0.8

    def __post_init__(self) -> None:
        try:
            lo, hi = (float(v) for v in self.T_bounds)
        except (TypeError, ValueError):
            raise ConfigError(f"T_bounds must be (T_min, T_max) in seconds, got {self.T_bounds!r}") from None
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ConfigError(f"T_bounds need 0 < T_min < T_max, got ({lo:g}, {hi:g})")
        object.__setattr__(self, "T_bounds", (lo, hi))
        if not (self.energy_weight >= 0 and math.isfinite(self.energy_weight)):
            raise ConfigError(f"energy_weight must be >= 0, got {self.energy_weight}")
        if not self.dt > 0 or (self.interval is not None and not self.interval > 0):
            raise ConfigError(f"dt and interval must be positive, got {self.dt}, {self.interval}")
        if hi - lo < self.dt:
            raise ConfigError(f"T_bounds ({lo:g}, {hi:g}) are closer than one grid step dt = {self.dt:g}")
        bad = [g for g in self.guesses if g not in GUESSES]
        if bad or not self.guesses:
            raise ConfigError(f"min-time guesses must be some of {', '.join(GUESSES)}, got {self.guesses}")
        if self.max_iter < 1 or not 0 < self.shrink < 1:
            raise ConfigError(f"max_iter must be >= 1 and 0 < shrink < 1, got {self.max_iter}, {self.shrink}")


@dataclass(frozen=True)
class Probe:
    """One horizon tried.

    Attributes
    ----------
    T : float
    success : bool
    stage : str
        ``start``, ``continuation``, ``bisection`` or ``energy``.
    iterations : int
        IPOPT iterations of its solves (a failed solve counts its limit when it reached it, else 0).
    energy : float or None
        ``integral u^2 dt`` (the problem's running cost) of a feasible probe.
    objective : float or None
        ``J = T + eps * integral (u/u_max)^2 dt``.
    """

    T: float
    success: bool
    stage: str
    iterations: int
    energy: float | None = None
    objective: float | None = None


@dataclass(frozen=True)
class MinTimeResult:
    """The minimum-time transition.

    Attributes
    ----------
    T : float
        The horizon kept (on the ``dt`` grid).
    T_infeasible : float or None
        The longest horizon found infeasible (``None`` when ``T_min`` itself was feasible).
    trajectory : Trajectory
        The solution at ``T``.
    objective : float
        ``J`` at ``T``.
    energy : float
        ``integral u^2 dt`` at ``T``.
    probes : tuple of Probe
    total_iterations : int
    total_time : float
    """

    T: float
    T_infeasible: float | None
    trajectory: Trajectory
    objective: float
    energy: float
    probes: tuple[Probe, ...]
    total_iterations: int
    total_time: float

    def summary(self) -> str:
        """One line."""
        lower = "T_min" if self.T_infeasible is None else f"{self.T_infeasible:g} s infeasible"
        return (
            f"minimum time T = {self.T:g} s ({lower}), J = {self.objective:.6g}, integral u^2 = {self.energy:.4g}; "
            f"{len(self.probes)} horizons, {self.total_iterations} iterations, {self.total_time:.2f} s"
        )


def _on_grid(T: float, dt: float, up: bool) -> float:
    k = T / dt
    k = math.ceil(k - 1e-9) if up else math.floor(k + 1e-9)
    return round(k * dt, 12)


def solve_min_time(
    problem: TransitionProblem,
    options: Any | None = None,
    mt: MinTimeOptions | None = None,
    *,
    transcription: str | Transcription = "hermite_simpson",
) -> MinTimeResult:
    """The shortest horizon of a transition within ``mt.T_bounds``, with a small energy term.

    Parameters
    ----------
    problem : TransitionProblem
        Its ``T`` is ignored but for the default mesh step (``T / n_intervals``).
    options : options of the transcription, optional
    mt : MinTimeOptions, optional
    transcription : str or Transcription

    Returns
    -------
    MinTimeResult

    Raises
    ------
    TransitionInfeasibleError
        No start converged at ``T_max``.

    Examples
    --------
    >>> from swingup.trajectory import CollocationOptions, MinTimeOptions, paper_problem, solve_min_time
    >>> res = solve_min_time(paper_problem(), CollocationOptions(n_intervals=40), MinTimeOptions(T_bounds=(0.5, 1.5), dt=0.05))
    >>> res.T, res.T_infeasible
    (0.65, 0.6)
    """
    t0 = time.perf_counter()
    member = get_transcription(transcription)
    opts = transcription_options(member, options)
    mt = mt or MinTimeOptions()
    h = mt.interval if mt.interval is not None else problem.T / options_intervals(opts)
    opts = dataclasses.replace(opts, max_iter=min(int(opts.max_iter), mt.max_iter), initial_guess=None)
    refused = [g for g in mt.guesses if g not in member.guesses]
    if refused:
        raise ConfigError(f"transcription {member.name!r} does not accept the guesses {refused}; set MinTimeOptions.guesses")
    u_scale = 1.0
    if problem.u_bounds is not None and np.all(np.isfinite(problem.u_bounds[0])) and np.all(np.isfinite(problem.u_bounds[1])):
        u_scale = float(np.max(0.5 * (problem.u_bounds[1] - problem.u_bounds[0])))
    lo = _on_grid(mt.T_bounds[0], mt.dt, up=True)
    hi = _on_grid(mt.T_bounds[1], mt.dt, up=False)
    probes: list[Probe] = []
    feasible: dict[float, Trajectory] = {}

    def solve_at(T: float, stage: str, warm: Trajectory | None) -> Trajectory | None:
        prob = problem.replace(T=T)
        o = dataclasses.replace(opts, n_intervals=max(2, int(round(T / h))), mesh=None)
        starts: list[GuessLike] = [warm] if warm is not None else []
        starts += list(mt.guesses)
        iters = 0
        for g in starts:
            try:
                tr = member.solve(prob, o, guess=g)
            except SwingupError as exc:
                iters += o.max_iter if "iteration limit" in str(exc) else 0
                continue
            iters += tr.stats.iterations
            energy = float(tr.stats.objective)
            J = T + mt.energy_weight * energy / u_scale**2
            probes.append(Probe(T, True, stage, iters, energy, J))
            feasible[T] = tr
            log.info("min-time: T = %g s feasible (%s), J = %.6g", T, stage, J)
            return tr
        probes.append(Probe(T, False, stage, iters))
        log.info("min-time: T = %g s failed (%s)", T, stage)
        return None

    def nearest(T: float) -> Trajectory:
        return feasible[min(feasible, key=lambda k: abs(k - T))]

    def below(T: float) -> float:
        nxt = max(lo, _on_grid(T * mt.shrink, mt.dt, up=False))
        return nxt if nxt < T else round(T - mt.dt, 12)

    start = min(hi, max(lo, _on_grid(problem.T, mt.dt, up=True)))
    tried: list[float] = []
    while solve_at(start, "start", None) is None:
        tried.append(start)
        if start >= hi:
            raise TransitionInfeasibleError(
                f"no transition found at T = {', '.join(f'{v:g}' for v in tried)} s (up to T_max) for {problem.describe()}; "
                "raise T_max or relax the bounds"
            )
        start = min(hi, _on_grid(start / mt.shrink, mt.dt, up=True))
    good: float = start
    bad: float | None = tried[-1] if tried else None
    if bad is None:
        while good > lo:  # continuation downwards, stepping over a single failure
            T = below(good)
            if solve_at(T, "continuation", feasible[good]) is not None:
                good = T
                continue
            if T > lo and solve_at(below(T), "continuation", feasible[good]) is not None:
                good = below(T)
                continue
            bad = T
            break
    while bad is not None and good - bad > mt.dt * (1 + 1e-9):  # bisection on the grid
        mid = _on_grid(0.5 * (good + bad), mt.dt, up=False)
        if mid <= bad or mid >= good:
            break
        if solve_at(mid, "bisection", nearest(mid)) is None:
            bad = mid
        else:
            good = mid
    # the energy term: J at the grid horizons of [T_f, T_f (1 + eps)]
    T_top = min(hi, _on_grid(good * (1 + mt.energy_weight), mt.dt, up=False))
    T = round(good + mt.dt, 12)
    while T <= T_top + 1e-12:
        if T not in feasible:
            solve_at(T, "energy", feasible[good])
        T = round(T + mt.dt, 12)
    best = min((p for p in probes if p.success and p.T >= good), key=lambda p: (p.objective, p.T))
    result = MinTimeResult(
        T=best.T,
        T_infeasible=bad,
        trajectory=feasible[best.T],
        objective=float(best.objective or 0.0),
        energy=float(best.energy or 0.0),
        probes=tuple(probes),
        total_iterations=int(sum(p.iterations for p in probes)),
        total_time=time.perf_counter() - t0,
    )
    log.info("%s", result.summary())
    return result
