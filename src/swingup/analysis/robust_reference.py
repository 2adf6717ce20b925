"""A reference shaped for robustness: the ensemble transcription around a design, with its feedback.

:func:`robust_reference` starts from a design (its reference and TV-LQR), draws ``draws`` parameter
vectors from the Monte Carlo's uncertainty (antithetic pairs: each draw and its mirror about the
nominal parameters), solves the ensemble transition
(:func:`~swingup.trajectory.ensemble.solve_ensemble`) with the design's gains and weights for the
draws' closed loops, and redesigns the TV-LQR on the new reference; ``iterations`` repeats the
ensemble solve with the new gains. The returned design has the case's weights, so a Monte Carlo of
it against the starting design compares the references alone.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..pipeline import Case, Design, design
from ..trajectory.ensemble import EnsembleFeedback, EnsembleOptions, EnsembleTrajectory, solve_ensemble
from .robust import STANDARD_UNCERTAINTY, Uncertainty

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RobustReferenceResult:
    """The robust design, the design it started from and the ensemble solves.

    Attributes
    ----------
    design : Design
        The case's weights on the ensemble's nominal reference.
    nominal : Design
        The design the ensemble started from.
    trajectories : list of EnsembleTrajectory
        One per iteration (the last is ``design.trajectory``).
    params : ndarray, shape (K, q)
        The draws.
    wall_time : float
        Seconds, the nominal design excluded.
    """

    design: Design
    nominal: Design
    trajectories: list[EnsembleTrajectory] = field(default_factory=list)
    params: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    wall_time: float = 0.0

    def report(self) -> dict[str, Any]:
        """Numbers for a summary: per iteration the nominal cost, the draws' mean cost, iterations."""
        return {
            "draws": int(self.params.shape[0]),
            "iterations": [
                {
                    "nominal_cost": t.nominal_cost,
                    "mean_draw_cost": float(np.mean(t.draw_cost)) if t.draw_cost.size else 0.0,
                    "ipopt_iterations": t.stats.iterations,
                    "solve_time_s": t.stats.total_time,
                }
                for t in self.trajectories
            ],
            "max_abs_K": float(np.max(np.abs(self.design.gains.K))),
            "wall_time_s": self.wall_time,
        }


def ensemble_draws(system: Any, uncertainty: Uncertainty = STANDARD_UNCERTAINTY, draws: int = 4, *, seed: int = 0) -> np.ndarray:
    """``draws`` parameter vectors of ``system``: the varied parameters of ``uncertainty`` uniform in
    ``+/- param_rel``, in antithetic pairs (draw ``2i + 1`` mirrors draw ``2i`` about the nominal values).

    A model with the speed loop in it (a parameter ``tau``, :func:`swingup.models.with_speed_loop`)
    also draws ``tau`` within ``uncertainty.tau_range``: a draw at the fraction ``z`` of the way from
    the nominal ``tau`` to one end of the range, its mirror at ``z`` towards the other end.

    Parameters
    ----------
    system : System
    uncertainty : Uncertainty
        Its ``param_rel`` and ``params`` (identified intervals are not used here).
    draws : int
        An even whole number >= 0.
    seed : int
        The generator is ``numpy.random.default_rng([seed, 3])``.

    Returns
    -------
    ndarray, shape (draws, q)

    Raises
    ------
    ConfigError
        An odd or negative number of draws.
    """
    if isinstance(draws, bool) or not isinstance(draws, (int, np.integer)) or draws < 0 or draws % 2:
        raise ConfigError(f"the ensemble needs an even number of draws >= 0 (antithetic pairs), got {draws!r}")
    names = list(system.param_names)
    varied = uncertainty.varied(names)
    mask = np.array([nm in varied for nm in names], dtype=bool)
    p0 = np.asarray(system.param_values, dtype=float)
    tau_range = uncertainty.tau_range
    i_tau = names.index("tau") if "tau" in names and tau_range is not None else None
    rng = np.random.default_rng([int(seed), 3])
    out = []
    for _ in range(int(draws) // 2):
        z = rng.uniform(-1.0, 1.0, p0.size)
        dev = np.where(mask, z, 0.0) * uncertainty.param_rel
        pair = [p0 * (1.0 + dev), p0 * (1.0 - dev)]
        if i_tau is not None and tau_range is not None:  # the speed loop of an aware model: both sides of the nominal
            lo, hi = tau_range
            t0 = p0[i_tau]
            for p, zz in zip(pair, (z[i_tau], -z[i_tau]), strict=True):
                p[i_tau] = t0 + zz * ((hi - t0) if zz > 0 else (t0 - lo))
        out += pair
    return np.array(out).reshape(int(draws), p0.size)


def robust_reference(
    case: Case | Design,
    uncertainty: Uncertainty = STANDARD_UNCERTAINTY,
    *,
    draws: int = 4,
    weight: float = 3.0,
    iterations: int = 1,
    n_intervals: int | None = None,
    seed: int = 0,
    open_loop: bool = False,
    max_iter: int = 1000,
) -> RobustReferenceResult:
    """The case's design on a reference shaped by the ensemble transcription.

    Parameters
    ----------
    case : Case or Design
        A case (designed first) or a nominal design to start from.
    uncertainty : Uncertainty
        Where the draws come from (:func:`ensemble_draws`).
    draws : int
        Even number of parameter draws (antithetic pairs).
    weight : float
        Weight of the draws' mean closed-loop tracking cost (:class:`~swingup.trajectory.ensemble.EnsembleOptions`).
    iterations : int
        Ensemble solves, each with the gains of the previous design (>= 1).
    n_intervals : int, optional
        Uniform Hermite-Simpson intervals of the ensemble (default: the nominal trajectory's mesh
        size).
    seed : int
        Seed of the draws.
    open_loop : bool
        Run the draws without feedback (the open-loop ensemble; for comparison).
    max_iter : int
        IPOPT's iteration limit per solve.

    Returns
    -------
    RobustReferenceResult

    Raises
    ------
    ConfigError
        Bad ``draws`` or ``iterations``.
    """
    if isinstance(iterations, bool) or not isinstance(iterations, (int, np.integer)) or iterations < 1:
        raise ConfigError(f"iterations must be a whole number >= 1, got {iterations!r}")
    nominal = case if isinstance(case, Design) else design(case)
    t0 = time.perf_counter()
    c = nominal.case
    P = ensemble_draws(c.system, uncertainty, draws, seed=seed)
    N = int(n_intervals) if n_intervals is not None else int(nominal.trajectory.knots.size - 1)
    opts = EnsembleOptions(n_intervals=N, weight=weight, max_iter=max_iter)
    current, trajs = nominal, []
    for it in range(int(iterations)):
        fb = EnsembleFeedback.from_schedule(current.gains)
        if open_loop:
            fb = fb.zero()
        traj = solve_ensemble(c.problem, P, fb, opts, guess=current.trajectory)
        trajs.append(traj)
        current = design(c, trajectory=traj)
        log.info("robust reference, iteration %d: nominal cost %.6g, mean draw cost %.6g", it + 1, traj.nominal_cost,
                 float(np.mean(traj.draw_cost)) if traj.draw_cost.size else 0.0)
    return RobustReferenceResult(design=current, nominal=nominal, trajectories=trajs, params=P, wall_time=time.perf_counter() - t0)
