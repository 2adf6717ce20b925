"""The design stages in one call: trajectory -> CARE -> TV-LQR -> controller, and the named cases.

A :class:`Case` bundles what defines an experiment (plant, transition problem, weights, reference
mode, simulation time); :func:`design` turns it into a :class:`Design` holding every stage's result
and its timing. The built-in cases are listed in :data:`CASES` (``paper``; the chains ``double``,
``triple``, ``quadruple``, ``quintuple`` and ``chain`` of any number of links, :func:`chain_case`).
Nothing here plots or writes files: figures are :mod:`swingup.viz`'s, files :mod:`swingup.io`'s,
and the command line puts them together.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .._util.checks import check_weights
from .._util.grid import uniform_grid
from ..codegen.steploop import prepare_loop
from ..control.tables import TwoDofController
from ..errors import ConfigError, ShapeError
from ..lqr import GainSchedule, LQRResult, tvlqr
from ..lqr.riccati import prepare_sweep
from ..models.system import System
from ..simulation import SimulationResult, SuccessCriteria, simulate
from ..simulation.ideal import closed_loop_step_function
from ..trajectory import (
    CollocationOptions,
    Reference,
    ShootingReference,
    Trajectory,
    TransitionProblem,
    paper_problem,
)
from ..trajectory.multistart import MultiStartOptions
from ..trajectory.refine import dense_defect_report
from ..trajectory.retry import RetryOptions, solve_robust
from ..trajectory.transcription import get_transcription, transcription_options

REFERENCE_MODES = ("dense", "paper")
"""``dense``: the collocation interpolant; ``paper``: 10 ms samples interpolated linearly (as the paper)."""


@dataclass(frozen=True, eq=False)
class Case:
    """An experiment definition.

    Parameters
    ----------
    name : str
        Used for the output folder ``out/<name>/``.
    problem : TransitionProblem
        The plant is ``problem.system``.
    Q, R : ndarray
        LQR weights.
    reference : {"dense", "paper"}
        Which reference the controller tracks (and the Riccati equation is linearised on).
    paper_sample_dt : float
        Sample spacing of the ``paper`` reference (10 ms).
    dt : float
        Grid of the gain tables and of the simulation (1 ms).
    t_end : float
        Simulation length (s).
    collocation : options of the transcription, optional
        The mesh and solver options of ``transcription`` (:class:`CollocationOptions` for
        ``hermite_simpson``; the field keeps its name for compatibility). Default: the
        transcription's defaults.
    max_step : float, optional
        Riccati RK4 step bound (default: interval by interval, :func:`swingup.lqr.riccati.step_rule`).
    energy_weight : float
        Weight of the control-energy term of the cost ``J`` (eq. 23).
    track_margin : float
        How far beyond the planning bound on ``x`` the physical track ends (m). The transition is
        planned within the bound; the closed loop may exceed it by its tracking error, and a run
        fails only when the cart passes the track's end at ``bound + track_margin``.
    robust : RetryOptions, optional
        Solve the transition with :func:`~swingup.trajectory.retry.solve_robust` (retries,
        continuation, refinement to a dense-defect tolerance); ``None`` solves it once on the
        ``collocation`` mesh.
    transcription : str
        The method that solves the transition: a name of
        :data:`~swingup.trajectory.transcription.TRANSCRIPTIONS` (default ``"hermite_simpson"``).
    discrete : bool
        Design the gains in discrete time per sample of ``dt``
        (:func:`swingup.lqr.discrete.discrete_tvlqr`) instead of by the continuous Riccati sweep.

    Notes
    -----
    Any :class:`~swingup.models.System` works: build its :class:`TransitionProblem` (start and end
    states, horizon, bounds) and pass it as ``problem``; ``track`` is ``None`` unless the problem
    bounds a state named ``x``.
    """

    name: str
    problem: TransitionProblem
    Q: np.ndarray
    R: np.ndarray
    reference: str = "dense"
    paper_sample_dt: float = 0.01
    dt: float = 1e-3
    t_end: float = 4.0
    collocation: Any = None
    max_step: float | None = None
    energy_weight: float = 1e-4
    track_margin: float = 0.02
    robust: RetryOptions | None = None
    transcription: str = "hermite_simpson"
    discrete: bool = False

    def __post_init__(self) -> None:
        if self.reference not in REFERENCE_MODES:
            raise ConfigError(f"unknown reference mode {self.reference!r}; valid: {', '.join(REFERENCE_MODES)}")
        if not isinstance(self.transcription, str):
            raise ConfigError(f"Case.transcription is a registry name, got {type(self.transcription).__name__}")
        member = get_transcription(self.transcription)
        object.__setattr__(self, "collocation", transcription_options(member, self.collocation))
        Qa, Ra = check_weights(self.Q, self.R, self.problem.n_states, self.problem.n_inputs)
        object.__setattr__(self, "Q", Qa)
        object.__setattr__(self, "R", Ra)
        if self.t_end < self.problem.T:
            raise ConfigError(f"t_end = {self.t_end} s is shorter than the horizon T = {self.problem.T} s")
        # the grids of every stage, checked before anything is solved
        for total, what, step, name in (
            (self.problem.T, "the horizon T", self.dt, "dt"),
            (self.t_end, "t_end", self.dt, "dt"),
        ) + (((self.problem.T, "the horizon T", self.paper_sample_dt, "paper_sample_dt"),) if self.reference == "paper" else ()):
            try:
                uniform_grid(total, step, what=what, step=name)
            except ShapeError as exc:
                raise ConfigError(str(exc)) from None
        b = self.problem.state_bounds.get("x")
        if b is not None and "x" in self.system.state_names and abs(b[0] + b[1]) > 1e-12 * max(1.0, abs(b[1])):
            raise ConfigError(
                f"the track bound on x must be symmetric, |x| <= b (got [{b[0]:g}, {b[1]:g}]): the success "
                "checks and the apparatus treat the track as centred on x = 0; shift x so that it is"
            )

    @property
    def system(self) -> System:
        """The plant model."""
        return self.problem.system

    @property
    def track(self) -> float | None:
        """Half-length of the physical track (planning bound on ``x`` plus ``track_margin``), if any."""
        b = self.problem.state_bounds.get("x")
        return None if b is None else float(min(-b[0], b[1])) + self.track_margin

    def replace(self, **changes: Any) -> Case:
        """A copy with some fields changed."""
        return replace(self, **changes)


@dataclass(frozen=True, eq=False)
class Design:
    """Every stage of a 2-DOF design.

    Attributes
    ----------
    case : Case
    trajectory : Trajectory
        The collocation solution.
    reference : Reference
        What the controller tracks (dense interpolant or the paper's sampled grid).
    gains : GainSchedule
    terminal : LQRResult
        The CARE design at the end state (``S`` and ``K_inf``).
    timings : dict
        Seconds per stage: ``trajectory``, ``tvlqr``.
    """

    case: Case
    trajectory: Trajectory
    reference: Reference
    gains: GainSchedule
    terminal: LQRResult
    timings: dict[str, float]

    @property
    def system(self) -> System:
        """The design model."""
        return self.case.system

    def controller(self, *, feedback: bool = True, saturate: bool = False) -> TwoDofController:
        """The 2-DOF controller (``feedback=False``: feed-forward only)."""
        ub = self.case.problem.u_bounds if saturate else None
        return TwoDofController.from_schedule(
            self.gains, feedback=feedback, u_min=None if ub is None else ub[0], u_max=None if ub is None else ub[1]
        )

    def simulate(
        self,
        *,
        closed_loop: bool = True,
        plant: System | None = None,
        x0: object | None = None,
        t_end: float | None = None,
        params: object | None = None,
    ) -> SimulationResult:
        """Simulate on the design model (or ``plant``) for ``case.t_end`` seconds.

        The plant is integrated by as many Runge-Kutta steps per sample as a multiple-shooting
        reference at the case's ``dt`` was integrated with (its ``substeps``, raised by the
        refinement), so that the feed-forward stays its response at every sample; else one.
        """
        ref = self.trajectory.reference
        substeps = ref.substeps if isinstance(ref, ShootingReference) and abs(ref.sample_time - self.case.dt) <= 1e-12 * self.case.dt else 1
        return simulate(
            plant or self.system,
            self.controller(feedback=closed_loop),
            x0=x0,
            t_end=self.case.t_end if t_end is None else t_end,
            dt=self.case.dt,
            params=params,
            criteria=SuccessCriteria(track=self.case.track),
            substeps=substeps,
        )

    def verify(self) -> dict[str, Any]:
        """Simulate the closed and the open loop; the metrics a user checks first.

        Nothing is written: the figures of the two runs are made by :func:`swingup.viz.save_figures`
        (``save_figures(d, d.simulate(), d.simulate(closed_loop=False), out_dir)``).
        """
        closed, opened = self.simulate(), self.simulate(closed_loop=False)
        report = getattr(self.trajectory, "report", None)
        metrics: dict[str, Any] = {
            "trajectory_time_s": self.timings["trajectory"],
            "ipopt_iterations": report.total_iterations if report is not None else self.trajectory.stats.iterations,
            "max_abs_K": float(np.max(np.abs(self.gains.K))),
            "closed_loop_success": closed.success,
            "open_loop_success": opened.success,
            "closed_final_error": closed.final_error.tolist(),
        }
        metrics["dense_defect"] = (report.defect if report is not None else dense_defect_report(self.trajectory)).max_relative
        return metrics

    def with_weights(self, Q: object, R: object) -> Design:
        """The same trajectory with new weights: only the CARE and the Riccati sweep are redone."""
        case = self.case.replace(Q=Q, R=R)
        t0 = time.perf_counter()
        gains = tvlqr(case.system, self.reference, case.Q, case.R, dt=case.dt, max_step=case.max_step, discrete=case.discrete)
        timings = dict(self.timings, tvlqr=time.perf_counter() - t0)
        if gains.terminal is None:  # pragma: no cover - S is always from CARE here
            raise ConfigError("internal: the terminal LQR is missing")
        return Design(case, self.trajectory, self.reference, gains, gains.terminal, timings)


def _reference(case: Case, traj: Trajectory) -> Reference:
    if case.reference == "paper":
        return traj.paper_reference(case.paper_sample_dt)
    return traj.reference


def solve_case(case: Case) -> Trajectory:
    """The trajectory of a case by its transcription (looked up in the registry): with retries and
    refinement (:func:`~swingup.trajectory.solve_robust`) when ``case.robust`` is set, else one solve.

    The case's Riccati sweep and the loop of :meth:`Design.simulate` start compiling in the
    background first (:func:`swingup.lqr.riccati.prepare_sweep`,
    :func:`swingup.codegen.steploop.prepare_loop`; nothing to do once they are in the compile cache)."""
    member = get_transcription(case.transcription)
    prepare_sweep(case.system)  # a first run compiles the TV-LQR's sweep while the trajectory is solved
    prepare_loop(closed_loop_step_function(case.system))  # and the closed loop's (the design model, one substep)
    if case.robust is not None:
        gain = None
        if case.robust.multistart is not None:  # the multi-start's table and criteria see the feedback of each optimum

            def gain(traj: Trajectory) -> float:
                sched = tvlqr(case.system, _reference(case, traj), case.Q, case.R, dt=case.dt, max_step=case.max_step)
                return float(np.max(np.abs(sched.K)))

        ro = case.robust
        bind = getattr(ro.multistart.criterion, "for_case", None) if ro.multistart is not None else None
        if ro.multistart is not None and callable(bind):  # a criterion that designs on each optimum (``robust``)
            ro = replace(ro, multistart=replace(ro.multistart, criterion=bind(case)))
        return solve_robust(case.problem, case.collocation, ro, transcription=member, gain=gain)
    return member.solve(case.problem, case.collocation)


def check_case_size(case: Case) -> None:
    """Refuse, before anything runs, a case whose stages would be larger than the limits: the
    trajectory's mesh, the Riccati sweep (at least ``T / MAX_STEP_CAP`` steps) and the simulation.

    Each stage checks its own sizes again before it allocates; this makes a command fail at once
    instead of after the stages before the large one.

    Raises
    ------
    ResourceLimitError
        With the estimate, the limit and what to change (:func:`swingup.resource_limits`).
    """
    from .._util.grid import grid_steps
    from ..lqr.riccati import MAX_STEP_CAP, check_sweep_size
    from ..simulation.ideal import check_simulation_size
    from ..trajectory.transcription.hermite_simpson import check_nlp_size

    coll = case.collocation
    check_nlp_size(case.problem, coll.n_intervals if coll.mesh is None else len(coll.mesh) - 1)
    T = case.problem.T
    n_out = grid_steps(T, case.dt, what="the horizon T", step="dt") + 1
    check_sweep_size(case.system, T, min(case.max_step or MAX_STEP_CAP, MAX_STEP_CAP), n_out)
    check_simulation_size(case.system.n_states, case.system.n_inputs, t_end=case.t_end, dt=case.dt)


def design(case: Case | str = "paper", *, trajectory: Trajectory | None = None) -> Design:
    """Run the design pipeline of a case: trajectory, CARE at the end state, TV-LQR.

    Parameters
    ----------
    case : Case or str
        A case, or the name of a built-in one (see :data:`CASES`).
    trajectory : Trajectory, optional
        Reuse a solved trajectory instead of solving the transition problem again.

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> d = design("paper")
    >>> d.simulate().success, d.simulate(closed_loop=False).success
    (True, False)
    """
    c = get_case(case) if isinstance(case, str) else case
    t0 = time.perf_counter()
    traj = trajectory if trajectory is not None else solve_case(c)
    t1 = time.perf_counter()
    ref = _reference(c, traj)
    gains = tvlqr(c.system, ref, c.Q, c.R, dt=c.dt, max_step=c.max_step, discrete=c.discrete)
    t2 = time.perf_counter()
    if gains.terminal is None:  # pragma: no cover
        raise ConfigError("internal: the terminal LQR is missing")
    return Design(c, traj, ref, gains, gains.terminal, {"trajectory": t1 - t0, "tvlqr": t2 - t1})


DEFECT_TOL = 1e-3
"""The dense-defect tolerance of the built-in chains' references (relative, see
:mod:`swingup.trajectory.refine`): each state equation is met to 0.1 % of its peak everywhere."""

CHAIN_STEP = 0.02
"""The built-in chains' starting mesh step (s): Hermite-Simpson intervals of 20 ms (125 for the
double's 2.5 s, 200 for the quintuple's 4 s), where the starts are solved; the refinement then
splits each interval by its own defect and the defect order
(:func:`~swingup.trajectory.refine.refine_mesh`) to the tolerance, in one or two passes for 2 to 5
links (to 146, 214, 232 and 291 intervals)."""

MULTISTART_LINKS = 4
"""The chains up to this many links run the multi-start (``linear``, ``smooth`` and ``swing``) and
keep the cheapest optimum; longer chains take the first guess
that converges, ``swing``, the start of the cheapest optimum for 3 to 5 links
(``benchmarks/presets.py``)."""


CHAIN_IPOPT: dict[str, Any] = {"max_resto_iter": 25}
"""IPOPT options of the built-in chains' solves: a solve that spends 25 successive iterations in
IPOPT's restoration phase (looking for any feasible point) stops there as failed, and the next
guess is tried. The 5-link chain's ``swing`` start at ``T = 2.5 s`` enters it after about 110
iterations and never leaves it (declared infeasible after 386 iterations, 3.1 s); no solve of
the chain presets' horizon sweeps that converges stays in it that long
(``benchmarks/sweep_triple.py --preset``)."""


def chain_horizon(n_links: int) -> float:
    """The swing-up horizon of the built-in chain of ``n_links`` links: ``1.5 + 0.5 N`` seconds."""
    return 1.5 + 0.5 * n_links


def _paper_case() -> Case:
    # through the retries: the same solve from the linear guess, and a long horizon starts from a lead-in
    return Case(
        name="paper", problem=paper_problem(), Q=np.diag([10.0, 10.0, 50.0, 180.0]), R=np.array([[1.0]]), robust=RetryOptions()
    )


def chain_case(n_links: int) -> Case:
    """The built-in case of a chain of ``n_links`` identical rods on a cart (``double`` for 2, ...).

    Hanging to upright in :func:`chain_horizon` seconds, within the paper's bounds; the reference by
    Hermite-Simpson collocation on a mesh of :data:`CHAIN_STEP`, from the multi-start up to
    :data:`MULTISTART_LINKS` links, refined to a dense defect of :data:`DEFECT_TOL`.

    Raises
    ------
    ConfigError
        ``n_links`` outside 2 .. :data:`~swingup.models.families.presets.MAX_CHAIN_LINKS`.
    """
    from ..models.families import presets

    if isinstance(n_links, bool) or not isinstance(n_links, int) or not 2 <= n_links <= presets.MAX_CHAIN_LINKS:
        raise ConfigError(f"a chain preset has 2 to {presets.MAX_CHAIN_LINKS} links, got {n_links!r}; set links to one of them")
    system = presets.chain_pendulum(n_links)
    T = chain_horizon(n_links)
    q = []
    for _ in range(n_links):
        q += [10.0, 1.0]
    q += [50.0, 1.0]
    multistart = None
    if n_links <= MULTISTART_LINKS:
        # one swing pattern: the second converges in 100 iterations for none of 2 to 5 links (the
        # double's in 43 before its path rows bounded the track between the knots); the others take
        # 37 to 96, so 150 at most
        multistart = MultiStartOptions(guesses=("linear", "smooth", "swing"), swing_seeds=1, max_iter=150)
    return Case(
        name=system.name,
        problem=paper_problem(system, T=T, free_start=True),  # u(0) free: docs/trajectory.md
        Q=np.diag(q),
        R=np.array([[1.0]]),
        t_end=T + 2.0,
        transcription="hermite_simpson",
        collocation=CollocationOptions(n_intervals=int(round(T / CHAIN_STEP)), ipopt_options=dict(CHAIN_IPOPT)),
        # no lead-in from a 2 s horizon: the chains' horizons are their swing-up times (the quintuple's
        # infeasible at 2 s, 367 iterations to find out); one swing pattern, as in the multi-start
        # (the second converged for none of the 5-link horizons 2.5 to 4 s, and took 400 iterations
        # to fail at 2.5 s before linear converged)
        robust=RetryOptions(
            defect_tol=DEFECT_TOL, max_refinements=12, guesses=("swing", "linear", "smooth"), swing_seeds=1, short_horizon=None,
            multistart=multistart,
        ),
    )


def _chain(n_links: int) -> Callable[[], Case]:
    return lambda: chain_case(n_links)


CASES: dict[str, Callable[[], Case]] = {
    "paper": _paper_case,
    "double": _chain(2),  # with the multi-start (chain_case): the linear guess alone lands in 46.1
    "triple": _chain(3),
    "quadruple": _chain(4),
    "quintuple": _chain(5),
    "chain": _chain(4),
}
"""Built-in cases by name; ``chain`` is :func:`chain_case` of any number of links (``get_case("chain",
links=N)``, 4 by default)."""


def get_case(name: str, *, links: int | None = None) -> Case:
    """A built-in case by name (``paper``, ``double``, ``triple``, ``quadruple``, ``quintuple``, or
    ``chain`` with ``links``).

    Raises
    ------
    ConfigError
        An unknown name, or ``links`` that contradicts the name (only ``chain`` takes any number).
    """
    if name not in CASES:
        raise ConfigError(f"unknown case {name!r}; valid: {', '.join(CASES)}")
    if links is not None:
        if name == "chain":
            return chain_case(links)
        built = CASES[name]()
        n = int(built.system.info.get("n_links", 0))
        if n != links:
            raise ConfigError(f"preset {name!r} has {n} links, not {links}; use preset chain for another number of links")
        return built
    return CASES[name]()
