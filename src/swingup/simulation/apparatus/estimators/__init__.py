"""How the controller gets the rates it does not measure: the :class:`Estimator` protocol and its registry.

The encoders give positions (:mod:`..sensors`); an estimator turns the (delayed) readings into the
full state the controller uses. Each member is a frozen dataclass (its fields are its parameters
and its ``[sensors]`` keys in a TOML file) with

* ``name``: the registry name (``[sensors] velocity = "kalman"``);
* ``uses_true_rates``: whether the delay line carries the true rates next to the readings (the
  ``exact`` estimator: the rates are given, delayed like the positions); ``uses_commands`` and
  :meth:`Estimator.drive_states`: whether it needs the commands and which of the drive's states;
* :meth:`Estimator.memory_size`, :meth:`Estimator.initial_memory`: what it carries from one period to
  the next and its start;
* :meth:`Estimator.inputs`, :meth:`Estimator.values`: its runtime inputs of the compiled step (name
  and size) and their numbers for a run;
* :meth:`Estimator.update`: the estimate and the next memory from the readings (CasADi);
  :meth:`Estimator.with_command`: the memory once the period's command is known (a model-based
  estimator predicts with it).

Everything an estimator may use from the apparatus is in its :class:`EstimatorContext`: the design
model (at the design's parameters, which the controller knows), the encoders, the sensors, the
delay, the drive and, for an actuator-aware design, the drive of the design model.

The built-in members: ``exact``, ``backward``, ``filtered``, ``kalman`` (one module each). A new
estimator is one module with a subclass of :class:`Estimator` decorated with
``@dataclass(frozen=True)`` and registered with :func:`register_estimator`.

Examples
--------
>>> from swingup.simulation.apparatus import ESTIMATORS
>>> list(ESTIMATORS)
['exact', 'backward', 'filtered', 'kalman']
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import casadi as ca
import numpy as np

from ....errors import ConfigError
from ....models.system import System
from ..members import build_member, check_member_class, replace_member

if TYPE_CHECKING:  # pragma: no cover
    from ..drives import Drive
    from ..sensors import EncoderModel, Sensors

@dataclass(frozen=True)
class EstimatorContext:
    """What an estimator is built on.

    Attributes
    ----------
    plant : System
        The design model without a speed loop, at the design's parameters.
    encoders : EncoderModel
    sensors : Sensors
    delay : int
        Measurement delay in samples.
    drive : Drive
        The apparatus's drive (its memory, e.g. the set-point ``vsp``, is known to the controller side).
    design_drive : Drive, optional
        The drive in the design model of an actuator-aware design (the speed loop with the design's
        ``tau``); ``None`` for a design on the plant model.
    """

    plant: System
    encoders: EncoderModel
    sensors: Sensors
    delay: int
    drive: Drive
    design_drive: Drive | None = None

    @property
    def rate_index(self) -> int | None:
        """The rate state the plant's input accelerates (``None``: none)."""
        name = self.plant.inputs[0].accelerates if self.plant.n_inputs else None
        return None if name is None else self.plant.state_index(name)


class Estimator(abc.ABC):
    """The protocol of a velocity estimator (see the module notes); members are frozen dataclasses."""

    name: ClassVar[str]
    uses_true_rates: ClassVar[bool] = False
    uses_commands: ClassVar[bool] = False
    """Whether :meth:`with_command` needs the commands (a model-based estimator predicts with them)."""

    def drive_states(self, ctx: EstimatorContext) -> tuple[str, ...]:
        """The states of the drive (by name) that :meth:`with_command` reads (none by default)."""
        return ()

    def check(self, ctx: EstimatorContext) -> None:  # noqa: B027 - an optional hook, a no-op by default
        """Raise :class:`ConfigError` for an apparatus this estimator cannot serve (nothing by default)."""

    def structure_key(self, ctx: EstimatorContext) -> str:
        """What a compiled step depends on besides the runtime inputs (the name, by default)."""
        return self.name

    def memory_size(self, ctx: EstimatorContext) -> int:
        """Values carried from one period to the next (none by default)."""
        return 0

    def inputs(self, ctx: EstimatorContext) -> dict[str, int]:
        """Runtime inputs of the compiled step, name -> size (none by default)."""
        return {}

    def values(self, ctx: EstimatorContext, dt: float) -> dict[str, np.ndarray]:
        """The numbers of :meth:`inputs` for a run with period ``dt``."""
        return {}

    def initial_memory(self, ctx: EstimatorContext, y0: np.ndarray, x0: np.ndarray, drive0: np.ndarray, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """The memory at ``t = 0`` from the first (noise-free) reading ``y0``, the true start ``x0`` and the
        drive's memory ``drive0`` (empty by default)."""
        return np.zeros(self.memory_size(ctx))

    @abc.abstractmethod
    def update(
        self, ctx: EstimatorContext, memory: Any, y: Any, rates: Any, dt: Any, p: Mapping[str, Any]
    ) -> tuple[Any, Any]:
        """``(xhat, memory_next)`` (CasADi): the controller's estimate of the plant state ``(n,)`` from the
        (delayed) readings ``y`` (one per encoder) and, with :attr:`uses_true_rates`, the (delayed) true
        rates of the measured positions ``rates`` (else ``None``); ``p`` holds the symbols of :meth:`inputs`."""

    def with_command(self, ctx: EstimatorContext, memory: Any, u: Any, drive_memory: Any, p: Mapping[str, Any]) -> Any:
        """The memory once the period's command ``u`` is known (``drive_memory``: the drive's at the period's
        start); unchanged by default."""
        return memory

    def replace(self, **changes: Any) -> Estimator:
        """A copy with some parameters changed (:class:`ConfigError` for one it does not have)."""
        return replace_member(self, "velocity estimator", **changes)


ESTIMATORS: dict[str, type[Estimator]] = {}
"""The registered velocity estimators by name (filled by :func:`register_estimator`)."""


def register_estimator(cls: type[Estimator], *, replace: bool = False) -> type[Estimator]:
    """Add an estimator class to :data:`ESTIMATORS` under its ``name`` (usable as a class decorator).

    Raises
    ------
    ConfigError
        A class that is not a frozen-dataclass subclass of :class:`Estimator` with defaults for every
        parameter, or a name already taken (without ``replace``).
    """
    name = check_member_class(cls, Estimator, "velocity estimator")
    if name in ESTIMATORS and ESTIMATORS[name] is not cls and not replace:
        raise ConfigError(f"a velocity estimator named {name!r} is already registered; pick another name or pass replace=True")
    ESTIMATORS[name] = cls
    return cls


def get_estimator(name: str) -> type[Estimator]:
    """The registered estimator class of a name (:class:`ConfigError` listing the valid ones)."""
    try:
        return ESTIMATORS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown velocity estimator {name!r}; valid: {', '.join(ESTIMATORS)}") from None


def make_estimator(name: Any = "exact", **params: Any) -> Estimator:
    """The registered estimator ``name`` with ``params`` (a member is returned as it is)."""
    if isinstance(name, Estimator):
        return name.replace(**params) if params else name
    return build_member(ESTIMATORS, name, params, "velocity estimator")


def assemble_state(ctx: EstimatorContext, q: Any, v: Any) -> Any:
    """The plant state from the measured positions ``q`` and their rates ``v`` (one of each per encoder)."""
    enc = ctx.encoders
    xhat: list[Any] = [None] * ctx.plant.n_states
    for j, (i, iv) in enumerate(zip(enc.positions, enc.rates, strict=True)):
        xhat[i] = q[j]
        xhat[iv] = v[j]
    return ca.vertcat(*xhat)


# the built-in members, each registered by its own module (this list is the only place they are imported)
from . import exact, backward, filtered, kalman  # noqa: E402,F401,I001
