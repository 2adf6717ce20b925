"""The ``[plant]``, ``[sensors]`` and ``[scenario]`` sections of an experiment file.

::

    [plant]                      # the apparatus the design runs on
    file = "plant.py"            # the design model from a plant file (swingup.io.plant_file; it is code)
    engine = "own"               # a plant backend: "own" (compiled simulator) or "mujoco"
    drive = "speed_loop"         # a drive: "speed_loop" or "ideal"
    tau = 0.01                   # speed_loop: time constant (s)
    v_max = 2.0                  # optional limit of the speed set-point (m/s; ideal: of the cart speed)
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
    from = "identify/identified.toml"   # draw the identified parameters in their 95 % intervals

Every key is optional. ``swingup run`` runs the apparatus only when ``[plant]`` (other than its
``file``) or ``[sensors]`` is given (or ``--plant``); ``swingup robust`` uses the paper's rig (speed loop 10 ms, 2048-count and
10 um encoders, backward differences) for whatever is not given.

The keys come from the members' own dataclasses: ``drive``, ``engine`` and ``velocity`` name members
of the registries (:data:`~swingup.simulation.apparatus.DRIVES`,
:data:`~swingup.simulation.backends.BACKENDS`, :data:`~swingup.simulation.apparatus.ESTIMATORS`),
and every field of a registered member is a key of its section (``tau`` of the ``speed_loop``
drive, ``timestep`` of the ``mujoco`` engine, ``filter_tc`` of the ``filtered`` estimator, ...), its
value checked by the member itself. A key of a member other than the one selected is an error. A
member registered after this module was imported adds its keys with
:func:`refresh_apparatus_sections`.

The sections are registered with the others in :data:`swingup.io.config.BUILTIN_SECTIONS`.
:func:`apparatus_setup` turns them into the pipeline's
:class:`~swingup.pipeline.apparatus.ApparatusSetup`; the design that runs on the apparatus and the
run itself are the pipeline's (:mod:`swingup.pipeline.apparatus`).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from ..errors import ConfigError


def _pos(v: float | int | None, label: str) -> None:
    if v is not None and not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{label} must be a positive number, got {v}")


def _nonneg(v: float | None, label: str) -> None:
    if v is not None and not (math.isfinite(v) and v >= 0):
        raise ConfigError(f"{label} must be >= 0, got {v}")


# ------------------------------------------------------------------------- keys from the members


def _registries() -> dict[str, tuple[tuple[str, Mapping[str, type]], ...]]:
    """Section -> the registries whose members' fields are its keys: (selecting key, registry)."""
    from ..simulation.apparatus import DRIVES, ESTIMATORS
    from ..simulation.backends import BACKENDS

    return {"plant": (("drive", DRIVES), ("engine", BACKENDS)), "sensors": (("velocity", ESTIMATORS),)}


def member_keys(registry: Mapping[str, type]) -> dict[str, tuple[Any, tuple[str, ...]]]:
    """Every parameter of the registry's members: key -> (its type, the members that have it).

    Raises
    ------
    ConfigError
        Two members that give one key different types.
    """
    from ..simulation.apparatus.members import member_fields

    out: dict[str, tuple[Any, tuple[str, ...]]] = {}
    for name, cls in registry.items():
        hints = typing.get_type_hints(cls)
        for f in member_fields(cls):
            tp = hints[f.name] | None  # any annotation, made optional
            if f.name in out and out[f.name][0] != tp:
                raise ConfigError(f"the members {', '.join(out[f.name][1])} and {name!r} give the key {f.name!r} different types")
            out[f.name] = (tp, (*out.get(f.name, (None, ()))[1], name))
    return out


def _validate_members(section: Any, name: str) -> None:
    """Check the values of the members' keys given in a section: each member that has one builds itself from them."""
    from ..simulation.apparatus.members import member_fields

    for selector, registry in _registries()[name]:
        for cls in registry.values():
            given = {f.name: getattr(section, f.name) for f in member_fields(cls) if getattr(section, f.name, None) is not None}
            if given:
                cls(**given)
        chosen = getattr(section, selector)
        if chosen is not None and chosen not in registry:
            what = {"drive": "drive", "engine": "plant engine", "velocity": "velocity estimator"}[selector]
            raise ConfigError(f"unknown {what} {chosen!r}; valid: {', '.join(registry)}")


def _with_member_keys(name: str, base: type, doc: str) -> type:
    """The section class of ``[name]``: ``base``'s keys and those of the members of its registries."""
    own = {f.name for f in dataclasses.fields(base)}
    extra: list[tuple[str, Any, Any]] = []
    seen: dict[str, str] = {}
    for selector, registry in _registries()[name]:
        for key, (tp, owners) in member_keys(registry).items():
            if key in own:
                raise ConfigError(f"[{name}] {key} is a key of the section and a parameter of {', '.join(owners)}; rename the parameter")
            if key in seen and seen[key] != selector:
                raise ConfigError(f"[{name}] {key} is a parameter of a {seen[key]} and of a {selector} member; rename one of them")
            seen[key] = selector
            extra.append((key, tp, dataclasses.field(default=None)))
    cls = dataclasses.make_dataclass(base.__name__.lstrip("_"), extra, bases=(base,), frozen=True, namespace={"__doc__": doc})
    cls.__module__ = __name__
    return cls


def plant_file_problem(path: str) -> str | None:
    """Why ``path`` cannot be a ``[plant] file`` (``None``: it can): a ``.py`` file named relative to
    the experiment file's folder, without ``..`` (an experiment file does not reach elsewhere)."""
    from pathlib import PurePath

    p = PurePath(path)
    if p.is_absolute() or p.anchor:
        return "is absolute"
    if ".." in p.parts:
        return "leaves the experiment file's folder through '..'"
    if p.suffix != ".py":
        return "is not a Python module (.py)"
    return None


@dataclass(frozen=True)
class _PlantConfig:
    file: str | None = None
    engine: str | None = None
    drive: str | None = None
    track: float | None = None
    mismatch: dict[str, float] | None = None
    design: Literal["plain", "aware"] | None = None
    design_tau: float | None = None
    substeps: int | None = None

    def __post_init__(self) -> None:
        if self.file is not None:
            why = plant_file_problem(self.file)
            if why is not None:
                raise ConfigError(
                    f"file = {self.file!r} {why}: name the plant file relative to the experiment file's folder, or pass --plant-file"
                )
        for k in ("track", "design_tau"):
            _pos(getattr(self, k), k)
        if self.substeps is not None and self.substeps < 1:
            raise ConfigError(f"substeps must be at least 1, got {self.substeps}")
        for k, v in (self.mismatch or {}).items():
            if not (math.isfinite(v) and v > -1):
                raise ConfigError(f"mismatch.{k} must be a relative deviation > -1, got {v}")
        _validate_members(self, "plant")


@dataclass(frozen=True)
class _SensorsConfig:
    angle_counts: int | None = None
    cart_resolution: float | None = None
    velocity: str | None = None
    delay: int | None = None
    angle_noise: float | None = None
    cart_noise: float | None = None

    def __post_init__(self) -> None:
        _pos(self.angle_counts, "angle_counts")
        _pos(self.cart_resolution, "cart_resolution")
        if self.delay is not None and self.delay < 0:
            raise ConfigError(f"delay must be >= 0 samples, got {self.delay}")
        _nonneg(self.angle_noise, "angle_noise")
        _nonneg(self.cart_noise, "cart_noise")
        _validate_members(self, "sensors")


_PLANT_DOC = """``[plant]``: the drive and its parameters, the physics engine and its parameters, the mismatch
and which design runs on it (the keys of the members: module notes)."""
_SENSORS_DOC = """``[sensors]``: encoders, the velocity estimator and its parameters, delay and noise."""

PlantConfig: type = _with_member_keys("plant", _PlantConfig, _PLANT_DOC)
SensorsConfig: type = _with_member_keys("sensors", _SensorsConfig, _SENSORS_DOC)


def refresh_apparatus_sections() -> tuple[type, type]:
    """Rebuild ``[plant]`` and ``[sensors]`` from the registries (after a member was registered) and
    register them; returns the new ``(PlantConfig, SensorsConfig)``. Configurations parsed before keep
    their sections."""
    from .config import register_section

    global PlantConfig, SensorsConfig
    PlantConfig = _with_member_keys("plant", _PlantConfig, _PLANT_DOC)
    SensorsConfig = _with_member_keys("sensors", _SensorsConfig, _SENSORS_DOC)
    register_section("plant", PlantConfig, replace=True)
    register_section("sensors", SensorsConfig, replace=True)
    return PlantConfig, SensorsConfig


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
    """``[scenario.uncertainty]``: the Monte Carlo draws (see :class:`swingup.analysis.Uncertainty`).

    Parameters
    ----------
    from_file : str, optional
        The TOML key ``from``: the output of ``swingup identify`` (its folder, ``identified.toml`` or
        ``summary.json``; relative to the experiment file's folder); its parameters are drawn
        uniformly in their 95 % intervals instead of ``param_rel`` (``tau`` instead of ``tau_range``).
    """

    runs: int | None = None
    seed: int | None = None
    param_rel: float | None = None
    params: tuple[str, ...] | None = None
    tau_range: tuple[float, float] | None = None
    angle_offset: float | None = None
    cart_offset: float | None = None
    from_file: str | None = dataclasses.field(default=None, metadata={"key": "from"})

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
    plant = dataclasses.replace(_section(cfg, "plant", PlantConfig), file=None)
    return engine is not None or plant != PlantConfig() or _section(cfg, "sensors", SensorsConfig) != SensorsConfig()


def _member_of(section: Any, name: str, selector: str, registry: Mapping[str, type], chosen: str) -> dict[str, Any]:
    """The keys of ``section`` that belong to the member ``chosen`` of ``registry``; a key of another member is an error."""
    from ..simulation.apparatus.members import member_fields

    own = {f.name for f in member_fields(registry[chosen])}
    keys = member_keys(registry)
    given = {k: getattr(section, k) for k in keys if getattr(section, k, None) is not None}
    alien = [k for k in given if k not in own]
    if alien:
        owners = sorted({o for k in alien for o in keys[k][1]})
        which = " or ".join(f'{selector} = "{o}"' for o in owners)
        raise ConfigError(f"[{name}] {', '.join(alien)} apply to {which} only ({selector} is {chosen!r})")
    return given


def scenario_from_config(cfg: Any, *, rig_defaults: bool = True, engine: str | None = None) -> Any:
    """The :class:`~swingup.simulation.apparatus.Scenario` of a configuration.

    Parameters
    ----------
    cfg : swingup.io.config.ExperimentConfig or None
    rig_defaults : bool
        Fill what is not given with the paper's rig (speed loop 10 ms, 2048 counts, 10 um, backward
        differences); otherwise with the ideal drive and exact sensors.
    engine : str, optional
        The plant engine (overrides ``[plant] engine``, e.g. ``--plant mujoco``).

    Raises
    ------
    ConfigError
        A key of a member other than the selected one (``tau`` with ``drive = "ideal"``, ``kalman_*``
        without ``velocity = "kalman"``).
    """
    from ..simulation import SuccessCriteria
    from ..simulation.apparatus import BACKENDS, DRIVES, ESTIMATORS, Disturbance, Scenario, Sensors
    from ..simulation.apparatus.drives import make_drive
    from ..simulation.backends import make_backend

    pc = _section(cfg, "plant", PlantConfig)
    sc = _section(cfg, "sensors", SensorsConfig)
    xc: ScenarioConfig = _section(cfg, "scenario", ScenarioConfig)
    kind = pc.drive or ("speed_loop" if rig_defaults else "ideal")
    drive = make_drive(kind, **_member_of(pc, "plant", "drive", DRIVES, kind))
    eng = engine or pc.engine or "own"
    backend = make_backend(eng, **_member_of(pc, "plant", "engine", BACKENDS, eng))
    base = Sensors.paper_rig() if rig_defaults else Sensors()
    velocity = sc.velocity or base.velocity
    skw = {k: getattr(sc, k) for k in ("angle_counts", "cart_resolution", "delay", "angle_noise", "cart_noise") if getattr(sc, k) is not None}
    skw.update(_member_of(sc, "sensors", "velocity", ESTIMATORS, velocity))
    if sc.velocity is not None:
        skw["velocity"] = sc.velocity
    sensors = base.replace(**skw) if skw else base
    crit_kw = {k: getattr(xc, k) for k in ("angle_tol", "position_tol", "rate_tol", "window") if getattr(xc, k) is not None}
    dist = tuple(Disturbance(**dataclasses.asdict(d)) for d in (xc.disturbances or ()))
    return Scenario(
        drive=drive,
        sensors=sensors,
        mismatch=dict(pc.mismatch or {}),
        x0_offset=dict(xc.x0_offset or {}),
        disturbances=dist,
        t_end=xc.t_end,
        substeps=pc.substeps or 1,
        track=pc.track,
        criteria=SuccessCriteria.apparatus(**crit_kw),
        engine=backend,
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
    if uc.from_file is not None:
        from ..analysis.identify import identified_intervals

        source = getattr(cfg, "source", None)
        base = Path(source).parent if source else Path(".")
        try:
            kw["identified"] = identified_intervals(base / uc.from_file)
        except ConfigError as exc:
            raise ConfigError(f"[scenario.uncertainty] from: {exc}") from None
    return Uncertainty(**kw), uc.runs, uc.seed


def apparatus_setup(
    cfg: Any, *, engine: str | None = None, aware: bool | None = None, design_tau: float | None = None
) -> Any:
    """The :class:`~swingup.pipeline.apparatus.ApparatusSetup` of a configuration.

    The scenario is :func:`scenario_from_config` with the paper's rig for what is not given.

    Parameters
    ----------
    cfg : swingup.io.config.ExperimentConfig or None
    engine : str, optional
        A member of :data:`swingup.simulation.backends.BACKENDS`; overrides ``[plant] engine``
        (default ``own``).
    aware : bool, optional
        Overrides ``[plant] design`` (``"aware"``: the design on the speed-loop model).
    design_tau : float, optional
        Overrides ``[plant] design_tau`` (default ``[plant] tau``, else 10 ms).
    """
    from ..pipeline.apparatus import ApparatusSetup

    pc: _PlantConfig = _section(cfg, "plant", PlantConfig)
    return ApparatusSetup(
        scenario=scenario_from_config(cfg, rig_defaults=True, engine=engine),
        aware=(pc.design == "aware") if aware is None else bool(aware),
        design_tau=design_tau or pc.design_tau or getattr(pc, "tau", None) or 0.01,
    )
