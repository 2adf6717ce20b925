"""Region of attraction of a swing-up, estimated by simulation on the apparatus.

The design's finite-horizon LQR gives the cost-to-go matrix ``P(t)`` of the Riccati sweep
(:attr:`swingup.lqr.GainSchedule.P`; after the horizon the terminal ``S``). With the tracking error
``e = x - x_ref(0)`` of the start state (angles wrapped), :func:`region_of_attraction` estimates

* the **level set** ``{e : e' P(0) e < rho}``: the largest ``rho`` from which every sampled start
  swings up (the apparatus criteria, :func:`swingup.simulation.judge`);
* the **box per state**: along each state's axis (the other errors zero), the largest error of each
  sign from which the run and every smaller one on a grid succeed;
* the **funnel** ``rho(t)``: the largest ``e(t)' P(t) e(t)`` over the successful sampled runs of the
  final level set at every time (the time-varying level sets these trajectories stay in).

**The level set by falsification** (Reist and Tedrake, ICRA 2010; Reist, Preiswerk and Tedrake, IJRR
2016, the estimate of a funnel's inlet by simulation). It starts at ``rho_cap`` (the largest level
set inside the box ``bounds`` of physically meaningful errors) and only shrinks: a round draws starts
uniformly in the current ellipsoid (``e = sqrt(rho) L^-T z`` with ``P(0) = L L'`` and ``z`` uniform
in the unit ball), runs them on the apparatus (the full nonlinear loop with the drive, the encoders
and the estimator of the scenario, at the nominal parameters) and sets ``rho`` to the smallest
``e' P(0) e`` of a failed start (the failed starts of the box search, run first, cut it too). The successes of earlier rounds below the new ``rho`` are uniform
samples of the smaller set, and they count; the estimate stops when ``samples`` successful uniform
starts lie inside the current set (no failure inside it), or when ``max_runs`` runs were spent
(``converged`` is then false). Only the start time is sampled: the apparatus runs every start
from ``t = 0``, so the funnel is the envelope of the sampled trajectories, not the knot-by-knot
falsification of later inlets of those papers.

**What it is.** A falsification result, not a proof (unlike a sums-of-squares certificate): ``rho``
is an upper estimate (a failing start just inside it may not have been drawn), and a failure
on the boundary is the start that set it. With ``M`` uniform starts that all succeeded, the share
``p`` of the set's volume that fails satisfies ``p <= 1 - (1 - c)^(1/M)`` at confidence ``c``
(``M = 100``: 3 % at 95 %): :attr:`RoaResult.failure_bound`. ``validate`` fresh starts (another
stream of the same seed) give the failure rate inside the final set with its Wilson interval.
The draws of start ``i`` come from ``numpy.random.default_rng([seed, i, 2])`` and its noise from
``noise_rng(seed, i)``, so the result does not depend on the workers or the scheduler.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._util.angles import wrap_angle
from ..errors import ConfigError
from ..models.system import StateInfo
from ..simulation.apparatus import Apparatus, Scenario, apparatus_for
from ..simulation.batch import RunSpec, RunSummary, check_runs, check_scheduler_address, check_seed, run_batch, run_batch_dask
from .robust import wilson_interval

DEFAULT_BOUNDS: Mapping[str, float] = {"angle": 1.5, "position": 0.5, "rate": 10.0}
"""The box of start errors the level set starts from, by state kind (rad, m, per second)."""


def _interp_p(t_grid: np.ndarray, P: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``P`` at ``t``, entrywise linear between the grid times, held after the last (symmetrised)."""
    nc = P.shape[1]
    flat = P.reshape(P.shape[0], -1)
    out = np.empty((t.size, nc * nc))
    for j in range(nc * nc):
        out[:, j] = np.interp(t, t_grid, flat[:, j])
    out = out.reshape(t.size, nc, nc)
    return 0.5 * (out + out.transpose(0, 2, 1))


@dataclass(frozen=True, eq=False)
class LevelMeasure:
    """``V(t) = e(t)' P(t) e(t)`` of a run every ``every`` samples (a :data:`~swingup.simulation.batch.Measure`).

    ``e`` is the error of the controller's states (the plant's, then the drive's) to the
    controller's reference, angles wrapped; a diverged sample gives ``inf``.
    """

    every: int
    x_ref: np.ndarray
    P: np.ndarray
    angles: np.ndarray
    n: int

    def __call__(self, record: Any) -> np.ndarray:
        """The values of ``V`` at every ``every``-th sample of ``record``."""
        x = np.asarray(record.x)[:: self.every]
        nc = self.x_ref.shape[1]
        if nc > self.n:
            x = np.hstack([x, np.asarray(record.drive)[:: self.every, : nc - self.n]])
        with np.errstate(invalid="ignore", over="ignore"):
            e = x - self.x_ref
            e[:, self.angles] = wrap_angle(e[:, self.angles])
            v = np.einsum("ki,kij,kj->k", e, self.P, e)
        return np.where(np.isfinite(v), v, np.inf)


@dataclass(frozen=True, eq=False)
class RoaResult:
    """The estimated region of attraction of a design (data only: :func:`swingup.viz.write_roa` writes it).

    Attributes
    ----------
    rho : float
        The level of the set ``{e : e' P0 e < rho}`` of start errors.
    rho_cap : float
        Where the estimate started (the largest level set inside ``bounds``).
    P0 : ndarray (n, n)
        ``P(0)`` of the design on the plant's start errors (for an actuator-aware design, with the
        drive's state started at the cart's rate, as the apparatus starts it).
    converged : bool
        ``samples`` successful starts inside the set before ``max_runs``.
    samples : int
        ``M``: the successful uniform starts required inside the set.
    seed : int
    errors : ndarray (k, n)
        Every sampled start error of the level-set estimate, in draw order.
    levels : ndarray (k,)
        Their ``e' P0 e``.
    success : ndarray (k,) of bool
    history : ndarray
        ``rho`` after every round.
    box_minus, box_plus : ndarray (n,)
        The box per state: the largest error of each sign along the state's axis (grid-resolved).
    box_cap : ndarray (n,)
        The bounds of the box search.
    funnel_t, funnel_rho : ndarray (E,)
        Times and the funnel ``rho(t)``: the largest ``V(t)`` over the successful starts inside the set.
    funnel_levels : ndarray (s, E)
        ``V(t)`` of those runs.
    validation : (int, int)
        Successes and runs of the fresh starts inside the final set (``(0, 0)`` without).
    states : tuple of StateInfo
    wall_time : float
    runs : int
        Simulations run in all.
    confidence : float
    info : dict
    """

    rho: float
    rho_cap: float
    P0: np.ndarray
    converged: bool
    samples: int
    seed: int
    errors: np.ndarray
    levels: np.ndarray
    success: np.ndarray
    history: np.ndarray
    box_minus: np.ndarray
    box_plus: np.ndarray
    box_cap: np.ndarray
    funnel_t: np.ndarray
    funnel_rho: np.ndarray
    funnel_levels: np.ndarray
    validation: tuple[int, int] = (0, 0)
    states: tuple[StateInfo, ...] = ()
    wall_time: float = 0.0
    runs: int = 0
    confidence: float = 0.95
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def state_names(self) -> tuple[str, ...]:
        """Plant state names."""
        return tuple(st.name for st in self.states)

    @property
    def at_cap(self) -> bool:
        """No sampled start failed: the region reaches the bounds of the search."""
        return bool(self.rho >= self.rho_cap)

    @property
    def extent(self) -> np.ndarray:
        """The half-width of the level set along each state (``sqrt(rho (P0^-1)_ii)``)."""
        return np.sqrt(self.rho * np.diag(np.linalg.inv(self.P0)))

    @property
    def failure_bound(self) -> float:
        """Upper bound, at :attr:`confidence`, of the failing share of the set's volume (``1 - (1-c)^(1/M)``)."""
        return float(1.0 - (1.0 - self.confidence) ** (1.0 / self.samples))

    def inside(self, levels: np.ndarray | None = None) -> np.ndarray:
        """Which sampled starts lie inside the final set."""
        return _inside(self.levels if levels is None else np.asarray(levels), self.rho, self.rho_cap)

    def report(self) -> dict[str, Any]:
        """A JSON-friendly summary (the table of ``swingup robust --roa``)."""
        names = self.state_names
        ok, n_val = self.validation
        fails = ~self.success
        out: dict[str, Any] = {
            "rho": self.rho,
            "rho_cap": self.rho_cap,
            "at_cap": self.at_cap,
            "converged": self.converged,
            "samples": self.samples,
            "confidence": self.confidence,
            "failure_bound": self.failure_bound,
            "seed": self.seed,
            "runs": self.runs,
            "rounds": int(self.history.size),
            "failed_starts": int(fails.sum()),
            "extent": dict(zip(names, map(float, self.extent), strict=True)),
            "box": {k: [-float(a), float(b)] for k, a, b in zip(names, self.box_minus, self.box_plus, strict=True)},
            "box_cap": dict(zip(names, map(float, self.box_cap), strict=True)),
            "funnel_rho_max": float(np.max(self.funnel_rho)) if self.funnel_rho.size else float("nan"),
            "funnel_rho_end": float(self.funnel_rho[-1]) if self.funnel_rho.size else float("nan"),
            "wall_time_s": self.wall_time,
            **{k: v for k, v in self.info.items() if isinstance(v, (int, float, str, bool))},
        }
        if n_val:
            lo, hi = wilson_interval(ok, n_val, self.confidence)
            out["validation"] = {"runs": n_val, "successes": ok, "wilson_interval": [lo, hi]}
        return out


def _inside(levels: np.ndarray, rho: float, rho_cap: float) -> np.ndarray:
    """Inside the set: below a falsified ``rho`` (the failure that set it is on the boundary, outside),
    up to the cap itself when no start failed."""
    return np.asarray(levels < rho) if rho < rho_cap else np.asarray(levels <= rho)


def start_map(app: Apparatus) -> np.ndarray:
    """``T`` (n_ctrl, n): the controller's start error from the plant's (the drive's states started as
    the apparatus starts them, :meth:`~swingup.simulation.apparatus.Drive.initial_memory`)."""
    n, nc = app.plant.n_states, app.n_ctrl
    T = np.zeros((nc, n))
    T[:n, :n] = np.eye(n)
    if nc > n:
        x_nom = app.x_ref[0, :n]
        d0 = np.asarray(app.drive.initial_memory(x_nom, app.spec.rate_index), dtype=float)
        for j in range(n):
            xj = x_nom.copy()
            xj[j] += 1.0
            dj = np.asarray(app.drive.initial_memory(xj, app.spec.rate_index), dtype=float) - d0
            T[n:, j] = dj[: nc - n]
    return T


def _bounds(states: Sequence[StateInfo], bounds: Mapping[str, float] | None) -> np.ndarray:
    b = dict(DEFAULT_BOUNDS)
    for k, v in (bounds or {}).items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ConfigError(f"the ROA bound of {k!r} must be a positive number, got {v!r}")
        b[str(k)] = float(v)
    names = [st.name for st in states]
    out = []
    for st in states:
        out.append(b.get(st.name, b.get(st.kind, b["position"])))
    unknown = [k for k in b if k not in DEFAULT_BOUNDS and k not in names]
    if unknown:
        raise ConfigError(f"unknown ROA bound {unknown[0]!r}; valid: a state kind ({', '.join(DEFAULT_BOUNDS)}) or a state ({', '.join(names)})")
    return np.array(out, dtype=float)


def _box_grid(points: int) -> np.ndarray:
    """Fractions of the cap tried along an axis: geometric from 1e-3 to 1."""
    return np.geomspace(1e-3, 1.0, points)


def _smallest_failure(errors: np.ndarray, results: Sequence[RunSummary], P0: np.ndarray, current: float) -> float:
    """``current`` lowered to the smallest ``e' P0 e`` of a failed start among ``errors``."""
    for e, r in zip(errors, results, strict=True):
        if not r.success:
            current = min(current, float(e @ P0 @ e))
    return current


def region_of_attraction(
    design: Any,
    scenario: Scenario,
    *,
    samples: int = 100,
    seed: int = 0,
    bounds: Mapping[str, float] | None = None,
    box_points: int = 16,
    validate: int = 0,
    max_runs: int | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int], object] | None = None,
    funnel_every: int = 10,
    confidence: float = 0.95,
) -> RoaResult:
    """Estimate the region of attraction of a design's swing-up on the apparatus (module notes).

    Parameters
    ----------
    design : swingup.pipeline.Design
        Its :attr:`~swingup.pipeline.Design.gains` give ``P(t)``.
    scenario : Scenario
        The apparatus (drive, sensors, criteria); the plant at the scenario's parameters. Its
        ``x0_offset`` must be empty (the start errors are what is sampled).
    samples : int
        ``M``: successful uniform starts required inside the final level set.
    seed : int
    bounds : mapping, optional
        The box the search starts from, by state kind (``angle``, ``position``, ``rate``) or state
        name (default :data:`DEFAULT_BOUNDS`).
    box_points : int
        Grid points per sign and state of the box (geometric from 1/1000 of the bound to the
        bound, then as many again between the last success and the first failure); 0: no box.
    validate : int
        Fresh starts inside the final set, run after the estimate (0: none).
    max_runs : int, optional
        At most this many level-set runs (default ``20 * samples``).
    workers : int
        Local threads (0: one per CPU).
    scheduler : str, optional
        A Dask scheduler address or ``"local"`` (as :func:`~swingup.analysis.monte_carlo`).
    progress : callable, optional
        Called with the number of finished runs.
    funnel_every : int
        Samples between the kept values of ``V(t)``.
    confidence : float

    Returns
    -------
    RoaResult

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.analysis import region_of_attraction
    >>> from swingup.simulation.apparatus import Scenario
    >>> roa = region_of_attraction(design("paper"), Scenario.paper_rig(), samples=10, box_points=0, seed=1)
    >>> 0 < roa.rho <= roa.rho_cap
    True
    """
    t0 = time.perf_counter()
    samples, seed = check_runs(samples, "samples"), check_seed(seed)
    box_points = int(box_points)
    if box_points < 0:
        raise ConfigError(f"box_points must be >= 0, got {box_points}")
    validate = int(validate)
    if validate < 0:
        raise ConfigError(f"validate must be >= 0, got {validate}")
    max_runs = check_runs(max_runs if max_runs is not None else 20 * samples, "max_runs")
    if funnel_every < 1:
        raise ConfigError(f"funnel_every must be >= 1, got {funnel_every}")
    if scheduler:
        scheduler = check_scheduler_address(scheduler)
    if any(scenario.x0_offset.values()):
        raise ConfigError(
            "the region of attraction draws the start errors itself, from the reference's start; remove the scenario's x0_offset "
            f"({', '.join(scenario.x0_offset)})"
        )
    app = apparatus_for(design, scenario)
    gains = design.gains
    n, nc = app.plant.n_states, app.n_ctrl
    if gains.P.shape[1] != nc:
        raise ConfigError(f"the design's Riccati solution is on {gains.P.shape[1]} states, its controller on {nc}")
    T = start_map(app)
    P0c = 0.5 * (gains.P[0] + gains.P[0].T)
    P0 = T.T @ P0c @ T
    try:
        L = np.linalg.cholesky(P0)
    except np.linalg.LinAlgError:
        raise ConfigError("P(0) of the design is not positive definite on the start errors; no level set to estimate") from None
    caps = _bounds(app.plant.states, bounds)
    P0inv = np.linalg.inv(P0)
    rho_cap = float(np.min(caps**2 / np.diag(P0inv)))
    ft = app.t[::funnel_every]
    measure = LevelMeasure(
        every=int(funnel_every), x_ref=np.array(app.x_ref[::funnel_every]), P=_interp_p(gains.t, gains.P, ft),
        angles=np.array(app.controller.angle_mask, dtype=bool), n=n,
    )
    params = app.params_with()
    x_nom = app.x0_with(np.zeros(n))
    counter = [0]
    total = [0]

    def run(errors: np.ndarray) -> list[RunSummary]:
        specs = []
        for e in errors:
            specs.append(RunSpec(index=counter[0], seed=seed, params=params, tau=None, x0=x_nom + e))
            counter[0] += 1
        total[0] += len(specs)
        if not specs:
            return []
        if scheduler:
            return run_batch_dask(app, specs, scheduler, progress=progress, envelope_every=funnel_every, measure=measure)
        return run_batch(app, specs, workers=workers, progress=progress, envelope_every=funnel_every, measure=measure)

    def unit_ball(index: int) -> np.ndarray:
        rng = np.random.default_rng([seed, index, 2])
        g = rng.standard_normal(n)
        return float(rng.uniform() ** (1.0 / n)) * g / np.linalg.norm(g)

    def draw(rho: float, count: int) -> np.ndarray:
        z = np.array([unit_ball(counter[0] + i) for i in range(count)]).reshape(count, n)
        return math.sqrt(rho) * np.linalg.solve(L.T, z.T).T

    # -- the box per state (first: its runs are numbered 0 .. B-1)
    box_minus, box_plus = np.zeros(n), np.zeros(n)
    box_cut = math.inf  # the smallest level of a failed axis start: a falsifier of the level set too
    nominal = run(np.zeros((1, n)))[0]
    if box_points and nominal.success:
        grid = _box_grid(box_points)
        axes = [(i, s) for i in range(n) for s in (-1.0, 1.0)]
        errs = np.zeros((len(axes) * box_points, n))
        for a, (i, s) in enumerate(axes):
            errs[a * box_points : (a + 1) * box_points, i] = s * caps[i] * grid
        res = run(errs)
        box_cut = _smallest_failure(errs, res, P0, box_cut)
        last = {}
        refine = []
        for a, (i, _sign) in enumerate(axes):
            ok = [r.success for r in res[a * box_points : (a + 1) * box_points]]
            k = next((j for j, v in enumerate(ok) if not v), box_points)  # first failure
            lo = caps[i] * grid[k - 1] if k > 0 else 0.0
            last[a] = lo
            if k < box_points:  # between the last success and the first failure
                refine.append((a, np.linspace(lo, caps[i] * grid[k], box_points + 2)[1:-1]))
        errs = np.zeros((sum(v.size for _, v in refine), n))
        row = 0
        for a, vals in refine:
            i, s = axes[a]
            errs[row : row + vals.size, i] = s * vals
            row += vals.size
        res = run(errs)
        box_cut = _smallest_failure(errs, res, P0, box_cut)
        row = 0
        for a, vals in refine:
            ok = [r.success for r in res[row : row + vals.size]]
            row += vals.size
            k = next((j for j, v in enumerate(ok) if not v), vals.size)
            if k > 0:
                last[a] = float(vals[k - 1])
        for a, (i, s) in enumerate(axes):
            (box_minus if s < 0 else box_plus)[i] = last[a]

    # -- the level set: falsification from the cap
    rho = min(rho_cap, box_cut) if nominal.success else 0.0
    E: list[np.ndarray] = []
    V: list[float] = []
    S: list[RunSummary] = []
    history: list[float] = []
    used = 0
    converged = not nominal.success
    while nominal.success:
        v_arr = np.array(V)
        inside = int(np.sum(_inside(v_arr, rho, rho_cap)))
        need = samples - inside
        if need <= 0:
            converged = True
            break
        if used >= max_runs:
            break
        need = min(need, max_runs - used)
        errs = draw(rho, need)
        res = run(errs)
        used += need
        for e, r in zip(errs, res, strict=True):
            v = float(e @ P0 @ e)
            E.append(e)
            V.append(v)
            S.append(r)
            if not r.success:
                rho = min(rho, v)
        history.append(rho)
    levels = np.array(V, dtype=float)
    success = np.array([r.success for r in S], dtype=bool)
    errors = np.array(E, dtype=float).reshape(len(E), n)
    keep = _inside(levels, rho, rho_cap)
    funnel = np.array([S[i].measure for i in np.flatnonzero(keep & success)], dtype=float).reshape(-1, ft.size)
    funnel_rho = np.max(funnel, axis=0) if funnel.size else np.zeros(ft.size)
    val = (0, 0)
    if validate and rho > 0:
        # fresh starts: indices after every level-set draw, so another stream of the same seed
        res = run(draw(rho, validate))
        val = (int(sum(r.success for r in res)), validate)
    return RoaResult(
        rho=float(rho), rho_cap=rho_cap, P0=P0, converged=bool(converged), samples=samples, seed=seed, errors=errors,
        levels=levels, success=success, history=np.array(history), box_minus=box_minus, box_plus=box_plus, box_cap=caps,
        funnel_t=ft, funnel_rho=funnel_rho, funnel_levels=funnel, validation=val, states=app.plant.states,
        wall_time=time.perf_counter() - t0, runs=total[0], confidence=confidence,
        info={"case": design.case.name, "drive": scenario.drive.name, "velocity": scenario.sensors.velocity},
    )
