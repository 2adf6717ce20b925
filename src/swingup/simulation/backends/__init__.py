"""What integrates the plant of the apparatus: the :class:`PlantBackend` protocol and its registry.

The apparatus loop (:mod:`swingup.simulation.apparatus.loop`) composes the encoders, the estimator,
the controller and the drive; a *plant backend* executes a run of it. Each member is a frozen
dataclass (its fields are its parameters) with

* ``name``: the registry name (``[plant] engine = "mujoco"``; the project's own model is ``"own"``);
* :meth:`PlantBackend.check`: refuse, before anything runs, an apparatus it cannot simulate;
* :meth:`PlantBackend.execute`: one run on prepared inputs
  (:class:`~swingup.simulation.apparatus.loop.RunInputs`), returned as a
  :class:`~swingup.simulation.apparatus.loop.RunRecord`;
* :meth:`PlantBackend.lane_width` and :meth:`PlantBackend.execute_lanes` (optional): several runs
  in one call, each with the numbers :meth:`PlantBackend.execute` gives it (the compiled backend's
  vector lanes; by default a backend runs one run at a time);
* :meth:`PlantBackend.run_info`: what it adds to a run's ``info``.

The built-in members: ``own`` (:mod:`.compiled`: the project's model in the compiled loop, the
default) and ``mujoco`` (:mod:`.mujoco`: the cart pendulum on MuJoCo, ``pip install swingup[mujoco]``).
A new backend is one module: a subclass of :class:`PlantBackend` decorated with
``@dataclass(frozen=True)`` and registered with :func:`register_backend` (a member defined
elsewhere registers the same way). A variant of the project's model (an added friction, another
actuator) subclasses :class:`~.compiled.CompiledBackend` and overrides its ``plant_rhs``.

Examples
--------
>>> from swingup.simulation.apparatus import BACKENDS, get_backend
>>> sorted(BACKENDS)
['mujoco', 'own']
>>> get_backend("own").name
'own'
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, ClassVar

from ...errors import ConfigError
from ..apparatus.members import build_member, check_member_class, replace_member

if TYPE_CHECKING:  # pragma: no cover
    from ..apparatus.loop import Apparatus, LaneRecord, RunInputs, RunRecord

class PlantBackend(abc.ABC):
    """The protocol of a plant backend (see the module notes); members are frozen dataclasses."""

    name: ClassVar[str]

    def structure_key(self) -> str:
        """What a compiled kernel of this backend depends on (its name, by default)."""
        return self.name

    def check(self, apparatus: Apparatus) -> None:  # noqa: B027 - an optional hook, a no-op by default
        """Raise :class:`ConfigError` for an apparatus this backend cannot simulate (nothing by default)."""

    @abc.abstractmethod
    def execute(self, apparatus: Apparatus, inputs: RunInputs) -> RunRecord:
        """One run of ``apparatus`` on ``inputs``."""

    def lane_width(self, apparatus: Apparatus) -> int:
        """Runs that :meth:`execute_lanes` advances together (0, the default: it runs one at a time)."""
        return 0

    def execute_lanes(self, apparatus: Apparatus, inputs: Sequence[RunInputs]) -> LaneRecord:
        """Several runs of ``apparatus`` in one call, each exactly as :meth:`execute` would run it
        (a backend with a :meth:`lane_width` above 0 provides it)."""
        raise ConfigError(f"the {self.name!r} plant backend runs one run at a time (lane_width is 0)")

    def run_info(self) -> dict[str, Any]:
        """What the backend adds to the ``info`` of a run (nothing by default)."""
        return {}

    def replace(self, **changes: Any) -> PlantBackend:
        """A copy with some parameters changed."""
        return replace_member(self, "plant backend", **changes)


BACKENDS: dict[str, type[PlantBackend]] = {}
"""The registered plant backends by name (filled by :func:`register_backend`)."""


def register_backend(cls: type[PlantBackend], *, replace: bool = False) -> type[PlantBackend]:
    """Add a backend class to :data:`BACKENDS` under its ``name`` (usable as a class decorator).

    Raises
    ------
    ConfigError
        A class that is not a frozen-dataclass subclass of :class:`PlantBackend` with defaults for
        every parameter, or a name already taken (without ``replace``).
    """
    name = check_member_class(cls, PlantBackend, "plant backend")
    if name in BACKENDS and BACKENDS[name] is not cls and not replace:
        raise ConfigError(f"a plant backend named {name!r} is already registered; pick another name or pass replace=True")
    BACKENDS[name] = cls
    return cls


def get_backend(engine: Any) -> PlantBackend:
    """The backend of ``engine``: a registered name (with its default parameters) or a member, as it is.

    Raises
    ------
    ConfigError
        An unknown name (listing the valid ones).
    """
    if isinstance(engine, PlantBackend):
        return engine
    return make_backend(engine)


def make_backend(name: Any, **params: Any) -> PlantBackend:
    """The registered backend ``name`` with ``params``."""
    if isinstance(name, str) and name not in BACKENDS:
        raise ConfigError(f"unknown plant engine {name!r}; valid: {', '.join(BACKENDS)}")
    return build_member(BACKENDS, name, params, "plant engine")


# the built-in members, each registered by its own module (this list is the only place they are imported)
from . import compiled, mujoco  # noqa: E402,F401
