"""The result of trajectory generation: the feed-forward reference ``x_ref(t), u_ref(t)``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .._util.grid import uniform_grid
from .reference import HermiteSimpsonReference, SampledReference

if TYPE_CHECKING:  # pragma: no cover
    from .problem import TransitionProblem

__all__ = ["SolveStats", "Trajectory"]


@dataclass(frozen=True)
class SolveStats:
    """How the trajectory was obtained.

    Attributes
    ----------
    status : str
        IPOPT's return status.
    success : bool
    iterations : int
    solve_time : float
        IPOPT's wall time (s).
    total_time : float
        Wall time including building the NLP (s).
    objective : float
        The optimal cost (integral of the running cost).
    max_knot_defect : float
        Largest collocation-constraint violation at the solution (absolute).
    """

    status: str
    success: bool
    iterations: int
    solve_time: float
    total_time: float
    objective: float
    max_knot_defect: float


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A solved transition: the dense reference, the problem it solves and solver statistics.

    Examples
    --------
    >>> from swingup.trajectory import paper_problem, solve_transition
    >>> traj = solve_transition(paper_problem())
    >>> t, X, U = traj.sample(0.001)
    >>> X.shape, U.shape
    ((2001, 4), (2001, 1))
    """

    problem: "TransitionProblem"
    reference: HermiteSimpsonReference
    stats: SolveStats

    @property
    def horizon(self) -> float:
        """The horizon ``T``."""
        return self.reference.horizon

    @property
    def knots(self) -> np.ndarray:
        """The mesh knot times."""
        return self.reference.t

    def evaluate(self, t: Any) -> tuple[np.ndarray, np.ndarray]:
        """State (M, n) and input (M, m) of the dense interpolant at times ``t``."""
        return self.reference.evaluate(np.asarray(t, dtype=float))

    def sample(self, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The dense reference on the uniform grid ``0, dt, ..., T``: ``(t, X, U)``."""
        t = uniform_grid(self.horizon, dt)
        X, U = self.reference.evaluate(t)
        return t, X, U

    def dense_defect(self, dt: float = 1e-3) -> np.ndarray:
        """Per-state maximum of ``|d/dt x_ref(t) - f(x_ref(t), u_ref(t))|`` on a grid of step ``dt``.

        This is how well the dense reference satisfies the dynamics between the knots.
        """
        t = uniform_grid(self.horizon, dt)
        X, U = self.reference.evaluate(t)
        resid = self.reference.derivative(t) - self.problem.system.f_many(X, U)
        return np.max(np.abs(resid), axis=0)

    def paper_reference(self, sample_dt: float = 0.01) -> SampledReference:
        """The reference as the paper had it: samples every ``sample_dt`` (10 ms), linear in between.

        Evaluated on the controller's 1 ms grid this is the linear interpolation of 10 ms samples
        the paper fed to ``getlinsys`` and to Simulink; its deviation from the dynamics is what makes
        the open loop of the paper's Fig. 9 fail.
        """
        t = uniform_grid(self.horizon, sample_dt)
        X, U = self.reference.evaluate(t)
        return SampledReference(t=t, x=X, u=U)
