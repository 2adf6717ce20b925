"""A robustness score of a candidate design, and the multi-start criterion ``robust`` built on it.

:func:`robustness_score` runs a design ``runs`` times on the apparatus under the draws of a fixed
seed (:func:`~swingup.analysis.robust.monte_carlo`: run ``i`` draws from ``default_rng([seed, i,
0])`` and its noise from ``default_rng([seed, i, 1])``), through the batch engine (vector lanes by
default, threads, or Dask with a scheduler address). The seed does not depend on the candidate, so
every candidate of one plant sees the same plants, drive time constants, start offsets and noise
(*common random numbers*): the differences between two candidates' scores come from the candidates,
not from their draws, and a few hundred runs rank them where independent batches would need
thousands.

The score (:class:`RobustnessScore`) holds the success rate with its Wilson interval, the mean and
90th percentile of the cost of the successful runs (each run's :attr:`RunSummary.score
<swingup.simulation.batch.RunSummary.score>`: its largest final-window error relative to the
tolerance, below 1 for a success) and the failures by kind. Its :attr:`RobustnessScore.key` orders
candidates, lower is better: the failure rate first, the cost as a tie-break only.

:class:`RobustCriterion` is that score as a criterion of the multi-start
(:mod:`swingup.trajectory.multistart`): registered as ``"robust"`` (the paper's rig and the standard
uncertainty; ``[trajectory] criterion = "robust"`` in an experiment file uses the file's
``[plant]``, ``[sensors]`` and ``[scenario]`` instead), it designs the TV-LQR of the case's weights
on each local optimum and keeps the optimum with the lowest :attr:`RobustnessScore.key`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..simulation.apparatus import Scenario
from ..simulation.batch import check_runs, check_seed
from ..trajectory.multistart import register_criterion
from .robust import STANDARD_UNCERTAINTY, RobustResult, Uncertainty, monte_carlo, wilson_interval

log = logging.getLogger(__name__)

SCORE_RUNS = 200
"""Runs of a robustness score by default."""

SCORE_SEED = 1
"""The seed of the common draws of a score by default: another stream than the seed 0 that
``swingup robust`` reports on, so that the candidate kept is judged on draws it was not picked on."""

FAILURE_KINDS = ("track_end", "diverged", "final_error")
"""How a run fails: it hit a track end, it diverged, or it ended outside the final-window tolerances."""


@dataclass(frozen=True)
class RobustnessScore:
    """The robustness of one candidate on common draws.

    Attributes
    ----------
    runs, successes : int
    interval : (float, float)
        Wilson interval of the success rate at ``confidence``.
    mean_cost, p90_cost : float
        Mean and 90th percentile of the cost (the final-window error relative to its tolerance) of
        the successful runs (``inf`` without a success).
    failures : dict of str -> int
        Failed runs by kind (:data:`FAILURE_KINDS`).
    seed : int
    confidence : float
    """

    runs: int
    successes: int
    interval: tuple[float, float]
    mean_cost: float
    p90_cost: float
    failures: dict[str, int] = field(default_factory=dict)
    seed: int = SCORE_SEED
    confidence: float = 0.95

    @property
    def success_rate(self) -> float:
        """Fraction of successful runs."""
        return self.successes / self.runs

    @property
    def key(self) -> float:
        """Lower is better: the failure rate, then the mean cost as a tie-break that never outweighs
        one run (``(1 - rate) + c / (1 + c) / (runs + 1)`` with ``c`` the mean cost)."""
        c = self.mean_cost
        tie = 1.0 if not math.isfinite(c) else c / (1.0 + c)
        return (1.0 - self.success_rate) + tie / (self.runs + 1)

    def as_dict(self) -> dict[str, Any]:
        """Plain values (for tables and JSON)."""
        lo, hi = self.interval
        return {
            "runs": self.runs,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "wilson_interval": [lo, hi],
            "mean_cost": self.mean_cost,
            "p90_cost": self.p90_cost,
            "failures": dict(self.failures),
            "seed": self.seed,
        }

    def describe(self) -> str:
        """One line: success with its interval, cost, failures."""
        lo, hi = self.interval
        fails = ", ".join(f"{k} {v}" for k, v in self.failures.items() if v) or "none"
        return (
            f"{self.successes}/{self.runs} = {100 * self.success_rate:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] %, "
            f"cost mean {self.mean_cost:.3g} p90 {self.p90_cost:.3g}, failures: {fails}"
        )


def score_of(mc: RobustResult) -> RobustnessScore:
    """The :class:`RobustnessScore` of a Monte Carlo batch."""
    ok = mc.array("success").astype(bool)
    hit = mc.array("hit_stop").astype(bool)
    div = mc.array("diverged").astype(bool) & ~hit
    cost = mc.array("score")[ok]
    cost = cost[np.isfinite(cost)]
    failures = {
        "track_end": int(hit.sum()),
        "diverged": int(div.sum()),
        "final_error": int((~ok & ~hit & ~div).sum()),
    }
    return RobustnessScore(
        runs=mc.runs,
        successes=mc.successes,
        interval=wilson_interval(mc.successes, mc.runs, mc.confidence),
        mean_cost=float(cost.mean()) if cost.size else math.inf,
        p90_cost=float(np.quantile(cost, 0.9)) if cost.size else math.inf,
        failures=failures,
        seed=mc.seed,
        confidence=mc.confidence,
    )


def robustness_score(
    design: Any,
    scenario: Scenario,
    uncertainty: Uncertainty = STANDARD_UNCERTAINTY,
    *,
    runs: int = SCORE_RUNS,
    seed: int = SCORE_SEED,
    workers: int = 1,
    scheduler: str | None = None,
    lanes: bool = True,
    progress: Callable[[int], object] | None = None,
) -> RobustnessScore:
    """The robustness score of a design: a Monte Carlo batch on the common draws of ``seed``.

    Parameters
    ----------
    design : swingup.pipeline.Design
        The candidate (its reference and gains; an actuator-aware design too).
    scenario : Scenario
        The apparatus the draws come on top of.
    uncertainty : Uncertainty
    runs : int
        Runs (a whole number >= 1).
    seed : int
        The seed of the draws, the same for every candidate (a whole number >= 0).
    workers, scheduler, lanes, progress
        As :func:`~swingup.analysis.robust.monte_carlo` (the results do not depend on them).

    Returns
    -------
    RobustnessScore

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.analysis import robustness_score
    >>> from swingup.simulation.apparatus import Scenario
    >>> s = robustness_score(design("paper"), Scenario.paper_rig(), runs=20)
    >>> s.successes, s.failures["track_end"]
    (20, 0)
    """
    mc = monte_carlo(
        design, scenario, uncertainty, runs=runs, seed=seed, workers=workers, scheduler=scheduler, progress=progress, lanes=lanes
    )
    return score_of(mc)


@dataclass(frozen=True, eq=False)
class RobustCriterion:
    """The multi-start criterion ``robust``: the :attr:`RobustnessScore.key` of each local optimum.

    Called on a :class:`~swingup.trajectory.multistart.LocalOptimum`, it designs the TV-LQR of the
    case's weights on the optimum's trajectory (:func:`swingup.pipeline.design`) and scores it by
    :func:`robustness_score`. The case is bound by :meth:`for_case` (the design does it:
    :func:`swingup.pipeline.solve_case`); an actuator-aware case scores the aware design.

    Parameters
    ----------
    scenario : Scenario, optional
        The apparatus (default: the paper's rig, :meth:`Scenario.paper_rig`).
    uncertainty : Uncertainty
    runs, seed : int
        Of each score (the same draws for every optimum).
    workers : int
        Threads of each batch (0: one per CPU; ``swingup robust`` passes its ``--workers``).
    scheduler : str, optional
        A Dask scheduler address for the batches (``swingup robust`` passes its ``--scheduler``).
    case : Case, optional
        Bound by :meth:`for_case`.
    progress : callable, optional
        Called with the number of runs just finished, over all the scores (e.g. ``tqdm.update``).

    Notes
    -----
    The score is of the multi-start's optimum on its own mesh; the design then refines the kept one
    to its dense-defect tolerance as usual.
    """

    scenario: Scenario | None = None
    uncertainty: Uncertainty = STANDARD_UNCERTAINTY
    runs: int = SCORE_RUNS
    seed: int = SCORE_SEED
    workers: int = 1
    scheduler: str | None = None
    case: Any = None
    progress: Callable[[int], object] | None = None
    _scores: dict[int, RobustnessScore] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        check_runs(self.runs, "the runs of the robustness score")
        check_seed(self.seed, "the seed of the robustness score")
        if not isinstance(self.uncertainty, Uncertainty):
            raise ConfigError(f"the robustness criterion needs an Uncertainty, got {type(self.uncertainty).__name__}")

    def for_case(self, case: Any) -> RobustCriterion:
        """This criterion bound to ``case`` (its weights, grids and track design each optimum's gains)."""
        return replace(self, case=case)

    @property
    def name(self) -> str:
        """``"robust"`` (the multi-start report's criterion)."""
        return "robust"

    def score(self, optimum: Any) -> RobustnessScore:
        """The score of a local optimum (computed once, then remembered)."""
        key = id(optimum.trajectory)
        if key not in self._scores:
            if self.case is None:
                raise ConfigError(
                    "the criterion 'robust' needs the case: run the multi-start through the design (design() / swingup run)"
                )
            from ..pipeline import design

            d = design(self.case, trajectory=optimum.trajectory)
            scenario = self.scenario if self.scenario is not None else Scenario.paper_rig()
            s = robustness_score(d, scenario, self.uncertainty, runs=self.runs, seed=self.seed, workers=self.workers, scheduler=self.scheduler,
                                 progress=self.progress)
            log.info("robust criterion: objective %.6g: %s", optimum.objective, s.describe())
            self._scores[key] = s
        return self._scores[key]

    def __call__(self, optimum: Any) -> float:
        """:attr:`RobustnessScore.key` of the optimum (lower is better)."""
        return self.score(optimum).key

    def details(self, optimum: Any) -> dict[str, Any]:
        """The optimum's score as plain values (the multi-start table and summary show them)."""
        s = self.score(optimum)
        lo, hi = s.interval
        return {
            "robust_success": s.success_rate, "robust_low": lo, "robust_high": hi, "robust_mean_cost": s.mean_cost,
            "robust_p90_cost": s.p90_cost, **{f"robust_{k}": v for k, v in s.failures.items()}, "robust_runs": s.runs,
            "robust_seed": s.seed,
        }


register_criterion("robust", RobustCriterion(), replace=True)
