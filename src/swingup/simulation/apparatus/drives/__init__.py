"""How the controller's command moves the plant: the :class:`Drive` protocol and its registry.

A drive sits between the controller's command ``u`` and the plant's input. Each member is a frozen
dataclass (its fields are its parameters and its ``[plant]`` keys in a TOML file) with

* ``name``: the registry name (``[plant] drive = "speed_loop"``);
* ``memory``: the names of the states it carries (the speed loop's set-point ``vsp``; none for
  the ideal drive); a controller designed on a model with these states appended (actuator-aware)
  gets them next to its estimate;
* :meth:`Drive.parameters`: its numbers for a run (runtime inputs of the compiled step, so one
  build serves every value; ``None`` limits are ``inf``);
* :meth:`Drive.rhs`: the applied input and the derivative of its memory as CasADi expressions of
  the rate it acts on (the state the plant's input accelerates, :attr:`InputInfo.accelerates`),
  its memory, the command and its parameters; :meth:`Drive.after_step` a discrete update after
  each control period (the speed loop clamps ``vsp``); :meth:`Drive.nominal` the drive without
  limits, as a model-based estimator sees it.

The built-in members: ``ideal`` (:mod:`.ideal`) and ``speed_loop`` (:mod:`.speed_loop`). A new
drive is one module: a subclass of :class:`Drive` decorated with ``@dataclass(frozen=True)`` and
registered with :func:`register_drive` (a member defined elsewhere, e.g. in a test, registers the
same way). ``Drive(kind="speed_loop", tau=0.01)`` builds a registered member by name.

Examples
--------
>>> from swingup.simulation.apparatus import DRIVES, Drive
>>> sorted(DRIVES)
['ideal', 'speed_loop']
>>> d = Drive.speed_loop(0.02, v_max=1.5)
>>> d.kind, d.memory, d.parameters()
('speed_loop', ('vsp',), {'tau': 0.02, 'v_max': 1.5, 'a_max': inf})
"""

from __future__ import annotations

import abc
import math
from collections.abc import Mapping
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from ....errors import ConfigError
from ..members import build_member, check_member_class, member_fields, replace_member


class _DriveMeta(abc.ABCMeta):
    def __call__(cls, *args: Any, **kwargs: Any) -> Any:
        if cls is Drive:  # Drive(kind="speed_loop", tau=...): the registered member of that name
            return make_drive(*args, **kwargs)
        return super().__call__(*args, **kwargs)


class Drive(metaclass=_DriveMeta):
    """The protocol of a drive (see the module notes); members are frozen dataclasses.

    ``Drive(kind="ideal", **parameters)`` (also ``Drive()``) builds the registered member ``kind``.
    """

    name: ClassVar[str]
    memory: ClassVar[tuple[str, ...]] = ()
    requires_rate: ClassVar[bool] = False
    """Whether :meth:`rhs` needs the rate the plant's input accelerates (a plant whose input
    accelerates none cannot take this drive)."""

    @property
    def kind(self) -> str:
        """The member's registry name."""
        return self.name

    def parameters(self) -> dict[str, float]:
        """The drive's numbers for a run, by name (every field; ``None`` is ``inf``, no limit)."""
        out = {}
        for f in member_fields(type(self)):
            v = getattr(self, f.name)
            out[f.name] = math.inf if v is None else float(v)
        return out

    def parameter_names(self) -> tuple[str, ...]:
        """The names of :meth:`parameters`."""
        return tuple(f.name for f in member_fields(type(self)))

    def structure_key(self) -> str:
        """What a compiled step depends on besides the runtime parameters (the name, by default)."""
        return self.name

    @abc.abstractmethod
    def rhs(self, rate: Any, memory: Any, u: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """The applied input and the derivative of the memory, ``(a, memory_dot)`` (CasADi expressions).

        Parameters
        ----------
        rate : SX or None
            The rate state the plant's input accelerates (``None`` when it accelerates none).
        memory : SX
            The drive's carried states (in the order of :attr:`memory`).
        u : SX
            The command (one entry per input).
        p : mapping of str to SX
            The parameters of :meth:`parameters`, as symbols.
        """

    def after_step(self, memory: Any, u: Any, p: Mapping[str, Any]) -> Any:
        """The memory after a control period's integration (unchanged by default)."""
        return memory

    def nominal(self, rate: Any, memory: Any, u: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """The drive without its limits, as a model-based estimator models it (:meth:`rhs` by default)."""
        return self.rhs(rate, memory, u, p)

    def initial_memory(self, x0: np.ndarray, rate_index: int | None) -> np.ndarray:
        """The memory at the start of a run from the plant state ``x0`` (zeros by default)."""
        return np.zeros(len(self.memory))

    def replace(self, **changes: Any) -> Drive:
        """A copy with some parameters changed (:class:`ConfigError` for a parameter it does not have)."""
        return replace_member(self, "drive", **changes)

    @staticmethod
    def speed_loop(tau: float = 0.01, **kw: Any) -> Drive:
        """The paper's speed loop with time constant ``tau`` (the ``speed_loop`` member)."""
        return make_drive("speed_loop", tau=tau, **kw)

    @staticmethod
    def ideal(**kw: Any) -> Drive:
        """The ideal drive (the ``ideal`` member): the command is the plant's input."""
        return make_drive("ideal", **kw)


DRIVES: dict[str, type[Drive]] = {}
"""The registered drives by name (filled by :func:`register_drive`)."""


def register_drive(cls: type[Drive], *, replace: bool = False) -> type[Drive]:
    """Add a drive class to :data:`DRIVES` under its ``name`` (usable as a class decorator).

    Raises
    ------
    ConfigError
        A class that is not a frozen-dataclass subclass of :class:`Drive` with defaults for every
        parameter, memory names that are not identifiers, or a name already taken (without ``replace``).
    """
    name = check_member_class(cls, Drive, "drive")
    from ...._util.names import check_identifier

    for m in cls.memory:
        check_identifier(m, f"memory state of drive {name!r}", error=ConfigError)
    if name in DRIVES and DRIVES[name] is not cls and not replace:
        raise ConfigError(f"a drive named {name!r} is already registered; pick another name or pass replace=True")
    DRIVES[name] = cls
    return cls


def get_drive(name: str) -> type[Drive]:
    """The registered drive class of a name (:class:`ConfigError` listing the valid ones)."""
    try:
        return DRIVES[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown drive {name!r}; valid: {', '.join(DRIVES)}") from None


def make_drive(kind: Any = "ideal", **params: Any) -> Drive:
    """The registered drive ``kind`` with ``params`` (a :class:`Drive` member is returned as it is)."""
    if isinstance(kind, Drive):
        return kind.replace(**params) if params else kind
    return build_member(DRIVES, kind, params, "drive")


def clamp(value: Any, limit: Any) -> Any:
    """``value`` limited to ``[-limit, limit]`` (CasADi)."""
    return ca.fmin(ca.fmax(value, -limit), limit)


# the built-in members, each registered by its own module (this list is the only place they are imported)
from . import ideal, speed_loop  # noqa: E402,F401
