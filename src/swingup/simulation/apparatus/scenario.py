"""Everything about the apparatus that differs from the design model: :class:`Scenario`, :class:`Disturbance`."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ...errors import ConfigError
from ...models.actuator import base_model, is_speed_loop_model
from ...models.system import System
from ..result import ApparatusCriteria, SuccessCriteria
from .drives import Drive, make_drive
from .members import member_fields
from .sensors import Sensors

DISTURBANCE_KINDS = ("impulse", "step")
"""``impulse``: a rate jumps; ``step``: an acceleration is added."""


@dataclass(frozen=True)
class Disturbance:
    """A push on the plant.

    Parameters
    ----------
    kind : {"impulse", "step"}
        ``impulse``: the rate state ``state`` jumps by ``value`` at ``time`` (an impulsive push);
        ``step``: ``value`` is added to the derivative of ``state`` from ``time`` on (for
        ``duration`` seconds, default to the end).
    time : float
        When (s); rounded to the control grid.
    state : str
        A rate state, e.g. ``"dphi1"`` (rad/s) or ``"dx"`` (m/s).
    value : float
        Jump (state units) or added acceleration (state units per second).
    duration : float, optional
        Length of a ``step`` (s).
    """

    kind: str
    time: float
    state: str
    value: float
    duration: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in DISTURBANCE_KINDS:
            raise ConfigError(f"unknown disturbance kind {self.kind!r}; valid: {', '.join(DISTURBANCE_KINDS)}")
        if not (math.isfinite(self.time) and self.time >= 0):
            raise ConfigError(f"the disturbance time must be >= 0, got {self.time}")
        if not math.isfinite(self.value):
            raise ConfigError(f"the disturbance value must be finite, got {self.value}")
        if self.duration is not None and not self.duration > 0:
            raise ConfigError(f"the disturbance duration must be positive, got {self.duration}")


@dataclass(frozen=True)
class Scenario:
    """Everything about the apparatus that differs from the design model.

    Parameters
    ----------
    drive : Drive
        How the command moves the plant (a member of :data:`~swingup.simulation.apparatus.DRIVES`).
    sensors : Sensors
        Encoders and the velocity estimator.
    mismatch : mapping of parameter name -> relative deviation
        The plant's parameter is ``(1 + rel)`` times the design's (``{"m1": 0.05}``: 5 % heavier).
    x0_offset : mapping of state name -> offset
        Added to the reference's start state (``{"phi1": 0.01}``).
    disturbances : sequence of Disturbance
    t_end : float, optional
        Length of the run (default: the case's ``t_end``).
    substeps : int
        RK4 steps of the plant per control period (more for a stiff speed loop, ``tau`` < ~3 dt).
    track : float, optional
        Half-length of the track (m); default: the case's. ``inf`` disables the hard stops.
    criteria : SuccessCriteria
        When a run counts as a swing-up (default :func:`ApparatusCriteria`, "upright and balancing").
    engine : str or PlantBackend
        What integrates the plant: a member of :data:`~swingup.simulation.backends.BACKENDS`
        (``"own"``: the project's model, compiled; ``"mujoco"``) or a backend object.
    """

    drive: Drive = field(default_factory=Drive)
    sensors: Sensors = field(default_factory=Sensors)
    mismatch: Mapping[str, float] = field(default_factory=dict)
    x0_offset: Mapping[str, float] = field(default_factory=dict)
    disturbances: tuple[Disturbance, ...] = ()
    t_end: float | None = None
    substeps: int = 1
    track: float | None = None
    criteria: SuccessCriteria = field(default_factory=ApparatusCriteria)
    engine: Any = "own"

    def __post_init__(self) -> None:
        object.__setattr__(self, "drive", make_drive(self.drive))
        object.__setattr__(self, "mismatch", {str(k): float(v) for k, v in dict(self.mismatch).items()})
        object.__setattr__(self, "x0_offset", {str(k): float(v) for k, v in dict(self.x0_offset).items()})
        object.__setattr__(self, "disturbances", tuple(self.disturbances))
        for k, v in self.mismatch.items():
            if not (math.isfinite(v) and v > -1.0):
                raise ConfigError(f"the relative mismatch of {k!r} must be a number > -1, got {v}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ConfigError(f"substeps must be a positive integer, got {self.substeps}")
        if self.t_end is not None and not self.t_end > 0:
            raise ConfigError(f"t_end must be positive, got {self.t_end}")
        if self.track is not None and not self.track > 0:
            raise ConfigError(f"track must be positive, got {self.track}")
        if not isinstance(self.criteria, SuccessCriteria):
            raise ConfigError(f"criteria must be SuccessCriteria (or ApparatusCriteria(...)), got {type(self.criteria).__name__}")
        from ..backends import get_backend

        get_backend(self.engine)  # a known engine

    def replace(self, **changes: Any) -> Scenario:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    @property
    def backend(self) -> Any:
        """The :class:`~swingup.simulation.backends.PlantBackend` of :attr:`engine`."""
        from ..backends import get_backend

        return get_backend(self.engine)

    def check_names(self, system: System, t_end: float | None = None) -> None:
        """Raise :class:`ConfigError` for a mismatch, offset or disturbance that does not fit ``system``
        (an unknown name, a push on a state that is not a rate, a push after ``t_end``).

        The commands call this before any run, so that a misspelt name costs no simulation.
        """
        params = base_model(system).param_names if is_speed_loop_model(system) else system.param_names
        for k in self.mismatch:
            if k not in params:
                raise ConfigError(f"unknown parameter {k!r} in the mismatch; valid: {', '.join(params)}")
        for k in self.x0_offset:
            if k not in system.state_names:
                raise ConfigError(f"unknown state {k!r} in the initial offset; valid: {', '.join(system.state_names)}")
        rates = [name for name, r in zip(system.state_names, system.rate_mask, strict=True) if r]
        for dist in self.disturbances:
            if dist.state not in rates:
                raise ConfigError(f"a disturbance acts on a velocity state ({', '.join(rates)}), got {dist.state!r}")
            end = self.t_end if self.t_end is not None else t_end
            if end is not None and dist.time >= end:
                raise ConfigError(f"a disturbance at t = {dist.time:g} s comes after the run ends (t_end = {end:g} s)")

    def as_dict(self) -> dict[str, Any]:
        """A JSON-friendly copy: every field, the drive with its ``kind`` and parameters, the sensors flat
        with their estimator's parameters, the engine by name."""
        drive = {"kind": self.drive.name, **{f.name: getattr(self.drive, f.name) for f in member_fields(type(self.drive))}}
        backend = self.backend
        return {
            "drive": drive,
            "sensors": self.sensors.as_dict(),
            "mismatch": dict(self.mismatch),
            "x0_offset": dict(self.x0_offset),
            "disturbances": [dataclasses.asdict(d) for d in self.disturbances],
            "t_end": self.t_end,
            "substeps": int(self.substeps),
            "track": self.track,
            "criteria": dataclasses.asdict(self.criteria),
            "engine": {"name": backend.name, **{f.name: getattr(backend, f.name) for f in member_fields(type(backend))}},
        }

    @classmethod
    def paper_rig(cls, tau: float = 0.01, **kw: Any) -> Scenario:
        """The paper's rig: speed loop ``tau`` and :meth:`Sensors.paper_rig` encoders."""
        kw.setdefault("drive", Drive.speed_loop(tau))
        kw.setdefault("sensors", Sensors.paper_rig())
        return cls(**kw)
