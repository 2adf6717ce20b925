"""The ``[plant]``, ``[sensors]`` and ``[scenario]`` sections of an experiment file.

::

    [plant]                      # the apparatus the design runs on
    engine = "own"               # "own" (compiled simulator) or "mujoco"
    drive = "speed_loop"         # or "ideal"
    tau = 0.01                   # speed-loop time constant (s)
    v_max = 2.0                  # optional limit of the speed set-point (m/s)
    a_max = 40.0                 # optional limit of the cart acceleration (m/s^2)
    track = 0.52                 # half-length of the track, hard stops (default: the case's)
    mismatch = {m1 = 0.05}       # relative parameter deviations of the plant
    design = "aware"             # "plain" (design on the model) or "aware" (on the speed-loop model)
    design_tau = 0.01            # tau of the aware design model (default: tau)
    substeps = 1                 # RK4 steps per control period

    [sensors]
    angle_counts = 2048          # counts per revolution of every joint encoder
    cart_resolution = 1e-5       # metres per count of the cart encoder
    velocity = "backward"        # "backward", "filtered", "kalman" or "exact"
    filter_tc = 0.005            # time constant of "filtered" (s)
    kalman_accel_angle = 5.0     # "kalman": unmodelled angular acceleration of each link, std (rad/s^2)
    kalman_accel_cart = 1.0      # "kalman": unmodelled cart acceleration, std (m/s^2)
    kalman_tau = 0.01            # "kalman": speed loop in the filter's model of a plain design (s)
    delay = 0                    # samples
    angle_noise = 0.0            # rad (standard deviation)
    cart_noise = 0.0             # m

    [scenario]
    x0_offset = {phi1 = 0.01}
    disturbances = [{kind = "impulse", time = 3.0, state = "dphi1", value = 0.5}]
    t_end = 4.0
    angle_tol = 0.05             # success: upright within this over the final window
    window = 0.5

    [scenario.uncertainty]       # the draws of `swingup robust`
    runs = 1000
    seed = 0
    param_rel = 0.05
    tau_range = [0.005, 0.02]
    angle_offset = 0.01
    cart_offset = 0.0

Every key is optional. ``swingup run`` runs the apparatus only when ``[plant]`` or ``[sensors]`` is
given (or ``--plant``); ``swingup robust`` uses the paper's rig (speed loop 10 ms, 2048-count and
10 um encoders, backward differences) for whatever is not given.

The sections are registered with the others in :data:`swingup.io.config.BUILTIN_SECTIONS`.
:func:`apparatus_setup` turns them into the pipeline's
:class:`~swingup.pipeline.apparatus.ApparatusSetup`; the design that runs on the apparatus and the
run itself are the pipeline's (:mod:`swingup.pipeline.apparatus`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from ..errors import ConfigError

__all__ = [
    "PlantConfig",
    "SensorsConfig",
    "ScenarioConfig",
    "UncertaintyConfig",
    "DisturbanceConfig",
    "scenario_from_config",
    "uncertainty_from_config",
    "apparatus_setup",
    "apparatus_requested",
]


def _pos(v: float | int | None, label: str) -> None:
    if v is not None and not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{label} must be a positive number, got {v}")


def _nonneg(v: float | None, label: str) -> None:
    if v is not None and not (math.isfinite(v) and v >= 0):
        raise ConfigError(f"{label} must be >= 0, got {v}")


@dataclass(frozen=True)
class PlantConfig:
    """``[plant]``: the drive, the physics engine, the mismatch and which design runs on it."""

    engine: Literal["own", "mujoco"] | None = None
    drive: Literal["ideal", "speed_loop"] | None = None
    tau: float | None = None
    v_max: float | None = None
    a_max: float | None = None
    track: float | None = None
    mismatch: dict[str, float] | None = None
    design: Literal["plain", "aware"] | None = None
    design_tau: float | None = None
    substeps: int | None = None

    def __post_init__(self) -> None:
        for k in ("tau", "v_max", "a_max", "track", "design_tau"):
            _pos(getattr(self, k), k)
        if self.substeps is not None and self.substeps < 1:
            raise ConfigError(f"substeps must be at least 1, got {self.substeps}")
        for k, v in (self.mismatch or {}).items():
            if not (math.isfinite(v) and v > -1):
                raise ConfigError(f"mismatch.{k} must be a relative deviation > -1, got {v}")


@dataclass(frozen=True)
class SensorsConfig:
    """``[sensors]``: encoders, velocity estimator, delay and noise."""

    angle_counts: int | None = None
    cart_resolution: float | None = None
    velocity: Literal["exact", "backward", "filtered", "kalman"] | None = None
    filter_tc: float | None = None
    delay: int | None = None
    angle_noise: float | None = None
    cart_noise: float | None = None
    kalman_accel_angle: float | None = None
    kalman_accel_cart: float | None = None
    kalman_tau: float | None = None

    def __post_init__(self) -> None:
        _pos(self.angle_counts, "angle_counts")
        _pos(self.cart_resolution, "cart_resolution")
        _pos(self.filter_tc, "filter_tc")
        _pos(self.kalman_accel_angle, "kalman_accel_angle")
        _pos(self.kalman_accel_cart, "kalman_accel_cart")
        _pos(self.kalman_tau, "kalman_tau")
        if self.delay is not None and self.delay < 0:
            raise ConfigError(f"delay must be >= 0 samples, got {self.delay}")
        _nonneg(self.angle_noise, "angle_noise")
        _nonneg(self.cart_noise, "cart_noise")


@dataclass(frozen=True)
class DisturbanceConfig:
    """One entry of ``[scenario] disturbances``."""

    kind: Literal["impulse", "step"] = "impulse"
    time: float = 0.0
    state: str = "dphi1"
    value: float = 0.0
    duration: float | None = None

    def __post_init__(self) -> None:
        _nonneg(self.time, "time")
        _pos(self.duration, "duration")


@dataclass(frozen=True)
class UncertaintyConfig:
    """``[scenario.uncertainty]``: the Monte Carlo draws (see :class:`swingup.analysis.Uncertainty`)."""

    runs: int | None = None
    seed: int | None = None
    param_rel: float | None = None
    params: tuple[str, ...] | None = None
    tau_range: tuple[float, float] | None = None
    angle_offset: float | None = None
    cart_offset: float | None = None

    def __post_init__(self) -> None:
        if self.runs is not None and self.runs < 1:
            raise ConfigError(f"runs must be at least 1, got {self.runs}")
        if self.seed is not None and self.seed < 0:
            raise ConfigError(f"seed must be a whole number >= 0, got {self.seed}")
        if self.param_rel is not None and not 0 <= self.param_rel < 1:
            raise ConfigError(f"param_rel must be in [0, 1), got {self.param_rel}")
        if self.tau_range is not None and not 0 < self.tau_range[0] <= self.tau_range[1]:
            raise ConfigError(f"tau_range must be [low, high] with 0 < low <= high, got {list(self.tau_range)}")
        _nonneg(self.angle_offset, "angle_offset")
        _nonneg(self.cart_offset, "cart_offset")


@dataclass(frozen=True)
class ScenarioConfig:
    """``[scenario]``: initial offset, disturbances, run length, success tolerances, draws."""

    x0_offset: dict[str, float] | None = None
    disturbances: tuple[DisturbanceConfig, ...] | None = None
    t_end: float | None = None
    angle_tol: float | None = None
    position_tol: float | None = None
    rate_tol: float | None = None
    window: float | None = None
    uncertainty: UncertaintyConfig | None = None

    def __post_init__(self) -> None:
        for k in ("t_end", "angle_tol", "position_tol", "rate_tol", "window"):
            _pos(getattr(self, k), k)


def _section(cfg: Any, name: str, cls: type) -> Any:
    sections = getattr(cfg, "sections", {}) if cfg is not None else {}
    obj = sections.get(name) if hasattr(sections, "get") else None
    return obj if obj is not None else cls()


def apparatus_requested(cfg: Any, engine: str | None = None) -> bool:
    """Whether a run is asked for on the apparatus: an ``engine`` (``--plant``) is given, or the file
    gives ``[plant]`` or ``[sensors]`` (so ``swingup run`` runs the apparatus)."""
    return engine is not None or _section(cfg, "plant", PlantConfig) != PlantConfig() or _section(cfg, "sensors", SensorsConfig) != SensorsConfig()


def scenario_from_config(cfg: Any, *, rig_defaults: bool = True, engine: str | None = None) -> Any:
    """The :class:`~swingup.simulation.apparatus.Scenario` of a configuration.

    Parameters
    ----------
    cfg : swingup.io.config.ExperimentConfig or None
    rig_defaults : bool
        Fill what is not given with the paper's rig (speed loop 10 ms, 2048 counts, 10 um, backward
        differences); otherwise with the ideal drive and exact sensors.
    engine : str, optional
        Unused here (the engine is chosen by the caller); accepted for symmetry.
    """
    from ..simulation.apparatus import ApparatusCriteria, Disturbance, Drive, Scenario, Sensors

    pc: PlantConfig = _section(cfg, "plant", PlantConfig)
    sc: SensorsConfig = _section(cfg, "sensors", SensorsConfig)
    xc: ScenarioConfig = _section(cfg, "scenario", ScenarioConfig)
    kind = pc.drive or ("speed_loop" if rig_defaults else "ideal")
    drive = Drive(kind=kind, tau=pc.tau if pc.tau is not None else 0.01, v_max=pc.v_max, a_max=pc.a_max)
    base = Sensors.paper_rig() if rig_defaults else Sensors()
    keys = (
        "angle_counts", "cart_resolution", "velocity", "filter_tc", "delay", "angle_noise", "cart_noise",
        "kalman_accel_angle", "kalman_accel_cart", "kalman_tau",
    )
    skw = {k: getattr(sc, k) for k in keys}
    skw = {k: v for k, v in skw.items() if v is not None}
    from dataclasses import asdict, replace

    sensors = replace(base, **skw) if skw else base
    given = [k for k in skw if k.startswith("kalman_")]
    if given and sensors.velocity != "kalman":
        raise ConfigError(f"[sensors] {', '.join(given)} apply to velocity = \"kalman\" only (velocity is {sensors.velocity!r})")
    crit_kw = {k: getattr(xc, k) for k in ("angle_tol", "position_tol", "rate_tol", "window") if getattr(xc, k) is not None}
    dist = tuple(Disturbance(**asdict(d)) for d in (xc.disturbances or ()))
    return Scenario(
        drive=drive,
        sensors=sensors,
        mismatch=dict(pc.mismatch or {}),
        x0_offset=dict(xc.x0_offset or {}),
        disturbances=dist,
        t_end=xc.t_end,
        substeps=pc.substeps or 1,
        track=pc.track,
        criteria=ApparatusCriteria(**crit_kw),
    )


def uncertainty_from_config(cfg: Any) -> tuple[Any, int | None, int | None]:
    """``(Uncertainty, runs, seed)`` of ``[scenario.uncertainty]`` (``None`` where not given)."""
    from ..analysis.robust import Uncertainty

    uc: UncertaintyConfig = _section(cfg, "scenario", ScenarioConfig).uncertainty or UncertaintyConfig()
    kw: dict[str, Any] = {}
    for k in ("param_rel", "params", "tau_range", "angle_offset", "cart_offset"):
        v = getattr(uc, k)
        if v is not None:
            kw[k] = v
    return Uncertainty(**kw), uc.runs, uc.seed


def apparatus_setup(
    cfg: Any, *, engine: str | None = None, aware: bool | None = None, design_tau: float | None = None
) -> Any:
    """The :class:`~swingup.pipeline.apparatus.ApparatusSetup` of a configuration.

    The scenario is :func:`scenario_from_config` with the paper's rig for what is not given.

    Parameters
    ----------
    cfg : swingup.io.config.ExperimentConfig or None
    engine : {"own", "mujoco"}, optional
        Overrides ``[plant] engine`` (default ``own``).
    aware : bool, optional
        Overrides ``[plant] design`` (``"aware"``: the design on the speed-loop model).
    design_tau : float, optional
        Overrides ``[plant] design_tau`` (default ``[plant] tau``, else 10 ms).
    """
    from ..pipeline.apparatus import ApparatusSetup

    pc: PlantConfig = _section(cfg, "plant", PlantConfig)
    return ApparatusSetup(
        scenario=scenario_from_config(cfg, rig_defaults=True),
        engine=engine or pc.engine or "own",
        aware=(pc.design == "aware") if aware is None else bool(aware),
        design_tau=design_tau or pc.design_tau or pc.tau or 0.01,
    )
