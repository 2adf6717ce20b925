"""Monte Carlo robustness of a design on the apparatus.

A run draws, independently and uniformly (:class:`Uncertainty`):

* every varied plant parameter ``p_i = p_i,design (1 + r_i)``, ``r_i ~ U[-param_rel, param_rel]``
  (default: every link parameter ``L, a, m, J, d`` of every link; ``g`` is not varied);
* every identified parameter (``Uncertainty.identified``, e.g. the 95 % intervals of
  ``swingup identify``) ``p_i ~ U[c_i - h_i, c_i + h_i]`` instead (its centre replaces the design
  value and the scenario's mismatch of it; ``tau`` so replaces ``tau_range``);
* the drive's time constant ``tau ~ U[tau_range]`` (with a drive that has one: the speed loop);
* an initial offset of every angle ``~ U[-angle_offset, angle_offset]`` (and of every position
  state, the cart's, ``~ U[-cart_offset, cart_offset]``);
* the measurement noise of the scenario's sensors (white, from its own stream).

Run ``i`` of a batch with seed ``s`` uses ``numpy.random.default_rng([s, i, 0])`` for its draws and
``default_rng([s, i, 1])`` for its noise, so any run is replayed from ``(s, i)`` alone
(:func:`replay`) and the results do not depend on the number of workers.

The success rate comes with the Wilson score interval (:func:`wilson_interval`), which keeps its
coverage near 0 % and 100 %, where the normal approximation collapses to a zero-width interval.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..models.system import StateInfo
from ..simulation.apparatus import Apparatus, Scenario, apparatus_for
from ..simulation.batch import (
    RunSpec,
    RunSummary,
    check_batch_size,
    check_runs,
    check_scheduler_address,
    check_seed,
    noise_rng,
    run_batch,
    run_batch_dask,
)
from ..simulation.result import ClosedLoopRun

_LINK_PARAM_PREFIXES = ("L", "a", "m", "J", "d")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    Parameters
    ----------
    successes, n : int
        Successes out of ``n`` trials (``n >= 1``).
    confidence : float
        Two-sided confidence level.

    Returns
    -------
    (float, float)
        Lower and upper bound.

    Examples
    --------
    >>> lo, hi = wilson_interval(1000, 1000)
    >>> round(lo, 4), hi
    (0.9962, 1.0)
    """
    if n < 1:
        raise ConfigError("the Wilson interval needs at least one trial")
    if not 0 <= successes <= n:
        raise ConfigError(f"successes must be within [0, {n}], got {successes}")
    if not 0 < confidence < 1:
        raise ConfigError(f"confidence must be in (0, 1), got {confidence}")
    from scipy.stats import norm

    z = float(norm.ppf(0.5 + confidence / 2.0))
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class Uncertainty:
    """The distributions a Monte Carlo run draws from (all uniform and independent).

    Parameters
    ----------
    param_rel : float
        Half-width of the relative deviation of every varied parameter (0.05: +/-5 %).
    params : tuple of str, optional
        Names of the varied parameters (default: every link parameter, not ``g``).
    tau_range : (float, float), optional
        Range of the speed-loop time constant (s); ``None`` keeps the scenario's ``tau``.
    angle_offset : float
        Half-width of the initial offset of every link angle (rad).
    cart_offset : float
        Half-width of the initial offset of the cart position (m).
    identified : dict of str -> (float, float), optional
        Per parameter (a plant parameter or the drive's ``tau``) the centre and half-width of its
        uniform draw, in the parameter's units: these replace ``param_rel`` (and ``tau_range``) for
        them. :func:`~swingup.analysis.identify.identified_intervals` reads them from the output of
        ``swingup identify``.
    """

    param_rel: float = 0.05
    params: tuple[str, ...] | None = None
    tau_range: tuple[float, float] | None = (0.005, 0.02)
    angle_offset: float = 0.01
    cart_offset: float = 0.0
    identified: dict[str, tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.param_rel) and 0 <= self.param_rel < 1):
            raise ConfigError(f"param_rel must be in [0, 1), got {self.param_rel}")
        if self.tau_range is not None:
            lo, hi = (float(v) for v in self.tau_range)
            if not (0 < lo <= hi and math.isfinite(hi)):
                raise ConfigError(f"tau_range must be (low, high) with 0 < low <= high, got {self.tau_range}")
            object.__setattr__(self, "tau_range", (lo, hi))
        if self.params is not None:
            object.__setattr__(self, "params", tuple(str(p) for p in self.params))
        for k in ("angle_offset", "cart_offset"):
            v = float(getattr(self, k))
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{k} must be >= 0, got {v}")
        if self.identified is not None:
            object.__setattr__(self, "identified", {str(k): _check_identified(str(k), c, h) for k, (c, h) in self.identified.items()})

    def varied(self, param_names: Sequence[str]) -> list[str]:
        """The parameter names that are drawn."""
        if self.params is None:
            return [p for p in param_names if p[:1] in _LINK_PARAM_PREFIXES and p[1:].isdigit()]
        for p in self.params:
            if p not in param_names:
                raise ConfigError(f"unknown parameter {p!r} to vary; valid: {', '.join(param_names)}")
        return list(self.params)

    def identified_of(self, param_names: Sequence[str]) -> dict[str, tuple[float, float]]:
        """The identified draws, each a parameter of ``param_names`` or ``tau``.

        Raises
        ------
        ConfigError
            For a name that is neither.
        """
        ident = dict(self.identified or {})
        for p in ident:
            if p not in param_names and p != "tau":
                raise ConfigError(f"unknown parameter {p!r} in the identified values; valid: {', '.join([*param_names, 'tau'])}")
        return ident

    def describe(self) -> str:
        """One line for reports."""
        parts = [f"parameters +/-{100 * self.param_rel:g} % (uniform)"]
        if self.identified:
            parts.append(f"{', '.join(self.identified)} uniform in their identified intervals")
        if self.tau_range is not None and "tau" not in (self.identified or {}):
            parts.append(f"tau in [{1e3 * self.tau_range[0]:g}, {1e3 * self.tau_range[1]:g}] ms")
        parts.append(f"initial angle offsets within +/-{self.angle_offset:g} rad")
        if self.cart_offset:
            parts.append(f"cart offset within +/-{self.cart_offset:g} m")
        return ", ".join(parts)


def _check_identified(name: str, centre: float, half: float) -> tuple[float, float]:
    """``(centre, half-width)`` of an identified draw, checked: finite, ``half >= 0``, and the interval
    of a length, mass, inertia or time constant above 0 (of a damping at or above 0)."""
    c, h = float(centre), float(half)
    if not (math.isfinite(c) and math.isfinite(h) and h >= 0):
        raise ConfigError(f"the identified draw of {name} needs a finite centre and half-width >= 0, got ({centre}, {half})")
    kind = name.rstrip("0123456789")
    if (kind in ("L", "m", "J", "tau") and not c - h > 0) or (kind == "d" and not c - h >= 0):
        raise ConfigError(
            f"the identified interval of {name}, [{c - h:.6g}, {c + h:.6g}], reaches below 0: identify it from a longer log or hold it"
        )
    return c, h


STANDARD_UNCERTAINTY = Uncertainty()
"""+/-5 % on every link parameter, ``tau`` in [5, 20] ms, 0.01 rad on every initial angle."""


def draw_run(apparatus: Apparatus, uncertainty: Uncertainty, seed: int, index: int) -> RunSpec:
    """The draws of run ``index`` of a batch with ``seed`` (a whole number >= 0)."""
    rng = np.random.default_rng([check_seed(seed), int(index), 0])
    plant = apparatus.plant
    drive_params = apparatus.drive.parameters()
    ident = uncertainty.identified_of(plant.param_names)
    names = [k for k in uncertainty.varied(plant.param_names) if k not in ident]
    rel = rng.uniform(-uncertainty.param_rel, uncertainty.param_rel, size=len(names))
    mismatch = dict(apparatus.scenario.mismatch)
    for k, r in zip(names, rel, strict=True):
        mismatch[k] = (1.0 + mismatch.get(k, 0.0)) * (1.0 + r) - 1.0
    params = apparatus.params_with(mismatch)
    tau: float | None = drive_params.get("tau")
    if uncertainty.tau_range is not None and tau is not None:
        tau = float(rng.uniform(*uncertainty.tau_range))
    n = plant.n_states
    off = np.zeros(n)
    ang = rng.uniform(-uncertainty.angle_offset, uncertainty.angle_offset, size=int(plant.angle_mask.sum()))
    off[plant.angle_mask] = ang
    for i in plant.states_of_kind("position"):  # the cart's x
        off[i] = rng.uniform(-uncertainty.cart_offset, uncertainty.cart_offset)
    x0 = apparatus.x0_with() + off
    # the identified draws last: a batch without them keeps its streams
    for k, (c, h) in ident.items():
        v = c + h * float(rng.uniform(-1.0, 1.0))
        if k != "tau":
            params[plant.param_names.index(k)] = v
        elif tau is not None:
            tau = v
    return RunSpec(index=int(index), seed=int(seed), params=params, tau=tau, x0=x0)


def draw_specs(apparatus: Apparatus, uncertainty: Uncertainty, runs: int, seed: int) -> list[RunSpec]:
    """The draws of every run of a batch."""
    return [draw_run(apparatus, uncertainty, seed, i) for i in range(check_runs(runs))]


@dataclass(frozen=True, eq=False)
class RobustResult:
    """The outcome of a Monte Carlo batch (data only: :func:`swingup.viz.robust.write_robust` writes it).

    Attributes
    ----------
    summaries : list of RunSummary
    specs : list of RunSpec
    uncertainty : Uncertainty
    seed : int
    wall_time : float
    confidence : float
    states : tuple of StateInfo
        What each plant state is.
    param_names : tuple of str
        The plant's parameters (the order of ``RunSpec.params``).
    t : ndarray (M+1,)
        The sample times of a run.
    x_ref : ndarray (M+1, n_ctrl)
        The controller's reference at the samples.
    x0 : ndarray (n,)
        The start state of the scenario (the reference's plus its offset), before the draws.
    info : dict
        ``envelope_every``, ``case``, ``drive``.
    """

    summaries: list[RunSummary]
    specs: list[RunSpec]
    uncertainty: Uncertainty
    seed: int
    wall_time: float
    confidence: float = 0.95
    states: tuple[StateInfo, ...] = ()
    param_names: tuple[str, ...] = ()
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x_ref: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    x0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("t", "x_ref", "x0"):
            arr = np.asarray(getattr(self, name), dtype=float).view()
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def runs(self) -> int:
        """Number of runs."""
        return len(self.summaries)

    @property
    def successes(self) -> int:
        """Number of successful runs."""
        return int(sum(s.success for s in self.summaries))

    @property
    def success_rate(self) -> float:
        """Fraction of successful runs."""
        return self.successes / self.runs

    @property
    def interval(self) -> tuple[float, float]:
        """Wilson interval of the success rate at ``confidence``."""
        return wilson_interval(self.successes, self.runs, self.confidence)

    @property
    def state_names(self) -> tuple[str, ...]:
        """Plant state names."""
        return tuple(st.name for st in self.states)

    @property
    def angle_mask(self) -> np.ndarray:
        """Boolean mask of the angle states of the plant."""
        return np.array([st.kind == "angle" for st in self.states], dtype=bool)

    def array(self, name: str) -> np.ndarray:
        """A per-run field of the summaries as an array (``final_error``: (R, n), ...)."""
        return np.array([getattr(s, name) for s in self.summaries])

    @property
    def envelope_every(self) -> int:
        """Samples between the kept angle values."""
        return int(self.info.get("envelope_every", 10))

    @property
    def envelope_t(self) -> np.ndarray:
        """Times of the envelope samples."""
        return self.t[:: self.envelope_every]

    def envelope(self, quantiles: Sequence[float] = (0.0, 0.05, 0.5, 0.95, 1.0)) -> np.ndarray:
        """Quantiles over the runs of every link angle: (len(quantiles), E, n_links)."""
        A = np.stack([s.angles for s in self.summaries]).astype(float)
        return np.nanquantile(A, quantiles, axis=0)

    def worst(self, k: int = 5) -> list[RunSummary]:
        """The ``k`` runs with the highest score (failures first)."""
        order = sorted(self.summaries, key=lambda s: (-s.score if math.isfinite(s.score) else -math.inf, s.index))
        return order[: int(k)]

    def report(self, k_worst: int = 5) -> dict[str, Any]:
        """A JSON-friendly summary."""
        lo, hi = self.interval
        names = self.state_names
        fe = np.abs(self.array("final_error"))
        tu = self.array("track_use")
        ok = self.array("success").astype(bool)
        ang = self.angle_mask

        def q(a: np.ndarray) -> dict[str, float]:
            a = a[np.isfinite(a)]
            if a.size == 0:
                return {}
            return {f"p{int(100 * p)}": float(np.quantile(a, p)) for p in (0.0, 0.05, 0.5, 0.95, 1.0)}

        worst = []
        for s in self.worst(k_worst):
            spec = self.specs[s.index]
            worst.append(
                {
                    "index": s.index,
                    "seed": s.seed,
                    "success": s.success,
                    "score": s.score if math.isfinite(s.score) else "inf",
                    "hit_stop": s.hit_stop,
                    "failed_at": None if math.isnan(s.failed_at) else s.failed_at,
                    "track_use": s.track_use,
                    "tau": spec.tau,
                    "x0_offset": dict(zip(names, map(float, spec.x0 - self.x0), strict=True)),
                    "params": dict(zip(self.param_names, map(float, spec.params), strict=True)),
                    "replay": f"--seed {s.seed} --replay {s.index}",
                }
            )
        return {
            "runs": self.runs,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "confidence": self.confidence,
            "wilson_interval": [lo, hi],
            "hit_stop": int(self.array("hit_stop").sum()),
            "diverged": int(self.array("diverged").sum()),
            "seed": self.seed,
            "uncertainty": {**asdict(self.uncertainty), "description": self.uncertainty.describe()},
            "final_error_abs": {k: q(fe[:, i]) for i, k in enumerate(names)},
            "final_angle_error_abs_successful": q(np.max(fe[ok][:, ang], axis=1)) if ok.any() else {},
            "track_use": q(tu),
            "worst": worst,
            "wall_time_s": self.wall_time,
            **{k: v for k, v in self.info.items() if isinstance(v, (int, float, str, bool))},
        }


def _without_tau(uncertainty: Uncertainty, scenario: Scenario) -> Uncertainty:
    """``uncertainty`` without its ``tau`` draws for a drive without a time constant."""
    if "tau" not in scenario.drive.parameter_names():
        ident = {k: v for k, v in (uncertainty.identified or {}).items() if k != "tau"}
        if uncertainty.tau_range is not None or ident != (uncertainty.identified or {}):
            return Uncertainty(**{**asdict(uncertainty), "tau_range": None, "identified": ident or None})
    return uncertainty


def monte_carlo(
    design: Any,
    scenario: Scenario,
    uncertainty: Uncertainty = STANDARD_UNCERTAINTY,
    *,
    runs: int = 1000,
    seed: int = 0,
    workers: int = 1,
    scheduler: str | None = None,
    progress: Callable[[int], object] | None = None,
    envelope_every: int = 10,
    confidence: float = 0.95,
    max_bytes: float | None = None,
    max_steps: float | None = None,
    lanes: bool = True,
) -> RobustResult:
    """Run a design ``runs`` times on the apparatus under random draws.

    Parameters
    ----------
    design : swingup.pipeline.Design
    scenario : Scenario
        The apparatus (drive, sensors, fixed mismatch and disturbances); the draws come on top.
    uncertainty : Uncertainty
    runs : int
        A whole number >= 1.
    seed : int
        A whole number >= 0.
    workers : int
        Local threads (0: one per CPU).
    scheduler : str, optional
        Dask scheduler address, ``[tcp://]HOST:PORT`` or ``"local"`` for an in-process cluster
        (:func:`~swingup.simulation.batch.check_scheduler_address`); runs the batch on Dask.
    progress : callable, optional
        Called with the number of finished runs.
    envelope_every : int
        Samples between the kept angle values.
    confidence : float
        Level of the Wilson interval.
    max_bytes, max_steps : float, optional
        Limits of one run and of the whole batch (default: the limits in force,
        :func:`swingup.resource_limits`); a batch over them is refused before any run is drawn
        (:func:`~swingup.simulation.batch.check_batch_size`).
    lanes : bool
        Several runs per call of the compiled code, in vector lanes (default; the results are those
        of one run at a time to the last bit); ``False``: one run per call
        (:func:`~swingup.simulation.batch.run_batch`).

    Returns
    -------
    RobustResult

    Raises
    ------
    ConfigError
        For ``runs``, ``seed`` or ``scheduler`` that are not valid.
    ResourceLimitError
        For a batch larger than the limits.

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.analysis import monte_carlo
    >>> from swingup.simulation.apparatus import Scenario
    >>> mc = monte_carlo(design("paper"), Scenario.paper_rig(), runs=20, seed=1)
    >>> mc.success_rate
    1.0
    """
    t0 = time.perf_counter()
    runs, seed = check_runs(runs), check_seed(seed)
    if scheduler:
        scheduler = check_scheduler_address(scheduler)
    app = apparatus_for(design, scenario, max_bytes=max_bytes, max_steps=max_steps)
    check_batch_size(
        app.plant, scenario, runs, n_steps=app.n_steps, n_ctrl=app.n_ctrl, workers=1 if scheduler else workers,
        envelope_every=envelope_every, max_bytes=app.max_bytes, max_steps=app.max_steps,
    )
    uncertainty = _without_tau(uncertainty, scenario)
    specs = draw_specs(app, uncertainty, runs, seed)
    if scheduler:
        summaries = run_batch_dask(app, specs, scheduler, progress=progress, envelope_every=envelope_every)
    else:
        summaries = run_batch(app, specs, workers=workers, progress=progress, envelope_every=envelope_every, lanes=lanes)
    return RobustResult(
        summaries=summaries,
        specs=specs,
        uncertainty=uncertainty,
        seed=int(seed),
        wall_time=time.perf_counter() - t0,
        confidence=confidence,
        states=app.plant.states,
        param_names=app.plant.param_names,
        t=app.t,
        x_ref=app.x_ref,
        x0=app.x0_with(),
        info={"envelope_every": int(envelope_every), "case": design.case.name, "drive": scenario.drive.name},
    )


def replay(design: Any, scenario: Scenario, uncertainty: Uncertainty, seed: int, index: int) -> ClosedLoopRun:
    """The full history of run ``index`` of the batch seeded with ``seed``."""
    app = apparatus_for(design, scenario)
    uncertainty = _without_tau(uncertainty, scenario)
    spec = draw_run(app, uncertainty, seed, index)
    return app.run(params=spec.params, tau=spec.tau, x0=spec.x0, rng=noise_rng(seed, index))
