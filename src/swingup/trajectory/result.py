"""The result of trajectory generation: the feed-forward reference ``x_ref(t), u_ref(t)``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._util.grid import uniform_grid
from ..errors import ShapeError
from .reference import Reference, SampledReference

if TYPE_CHECKING:  # pragma: no cover
    from .problem import TransitionProblem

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

    Parameters
    ----------
    problem : TransitionProblem
    reference : Reference
        The transcription's interpolant (any :class:`~swingup.trajectory.reference.Reference`).
    stats : SolveStats
    transcription : str, optional
        Registry name of the transcription that produced it (see
        :mod:`swingup.trajectory.transcription`); ``None`` for a trajectory built otherwise.
    knots : ndarray, optional
        The mesh knot times from 0 to ``T``: the intervals the per-interval defect of the refinement
        is measured on. Default: the reference's breakpoints.
    duals : object, optional
        The solver's multipliers at the solution, in the transcription's own form, from which a
        refined solve of the same problem starts warm (Hermite-Simpson's
        :class:`~swingup.trajectory.transcription.hermite_simpson.HSMultipliers`); ``None`` when
        unknown.

    Examples
    --------
    >>> from swingup.trajectory import paper_problem, solve_transition
    >>> traj = solve_transition(paper_problem())
    >>> t, X, U = traj.sample(0.001)
    >>> X.shape, U.shape, traj.transcription
    ((2001, 4), (2001, 1), 'hermite_simpson')
    """

    problem: TransitionProblem
    reference: Reference
    stats: SolveStats
    transcription: str | None = None
    knots: np.ndarray = None  # type: ignore[assignment]  # filled in by __post_init__
    duals: Any = field(default=None, repr=False)

    def __post_init__(self) -> None:
        T = self.reference.horizon
        knots = np.asarray(self.reference.breakpoints if self.knots is None else self.knots, dtype=float)
        if knots.ndim != 1 or knots.size < 2 or np.any(np.diff(knots) <= 0):
            raise ShapeError("the knots of a trajectory must be at least two increasing times")
        if abs(knots[0]) > 1e-12 or abs(knots[-1] - T) > 1e-9 * max(T, 1.0):
            raise ShapeError(f"the knots of a trajectory must run from 0 to T = {T}, got [{knots[0]}, {knots[-1]}]")
        object.__setattr__(self, "knots", knots)

    @property
    def horizon(self) -> float:
        """The horizon ``T``."""
        return self.reference.horizon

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

        This is how well the dense reference satisfies the dynamics between the knots
        (``d/dt x_ref`` is the reference's :meth:`~swingup.trajectory.reference.Reference.derivative`).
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
