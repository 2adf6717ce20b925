"""Families of plant models: the :class:`Family` protocol, its registry, and the members (one module each).

A *family* is a kind of plant whose members share a structure: the N-link cart pendulum
(:mod:`~swingup.models.families.cart_pendulum`) is the built-in one. A :class:`System` names its
family in ``info["family"]`` (plain data, so it survives a pickle or a design file); what the rest
of the package needs to know about a family it asks the registered member, never the name:

* :meth:`Family.encoders`: the position encoders of the real apparatus (the cart pendulum's joint
  encoders read the angle of a link relative to the one below, its cart encoder the position
  ``x``); a plant of no family gets one absolute encoder per position state
  (:func:`encoders_of`);
* :meth:`Family.params_data`: the parameters as a JSON object for design files
  (:meth:`System.params_json`);
* :meth:`Family.from_params`: the member rebuilt from that object (a worker process or a cluster
  node rebuilds the plant from plain data).

Adding a family is one module: a class with these members, ``register_family(member)`` at its
end, and a line in the import list at the end of this file (a family defined elsewhere registers
itself the same way, without touching this package).

Examples
--------
>>> from swingup.models import double_pendulum
>>> from swingup.models.families import encoders_of, family_of
>>> family_of(double_pendulum()).name
'cart_pendulum'
>>> [(e.state, e.relative_to) for e in encoders_of(double_pendulum())]
[('phi1', None), ('phi2', 'phi1'), ('x', None)]
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from ..._util.names import check_identifier
from ...errors import ConfigError, ShapeError
from ..system import System


@dataclass(frozen=True)
class Encoder:
    """An incremental encoder on one position state of a plant.

    Parameters
    ----------
    state : str
        The position (or angle) state it measures.
    relative_to : str, optional
        The encoder reads ``state - relative_to`` (a joint encoder between two links); the absolute
        reading is that of ``relative_to`` plus this one's. ``relative_to`` must have its own
        encoder, listed before this one.
    """

    state: str
    relative_to: str | None = None

    def __post_init__(self) -> None:
        check_identifier(self.state, "encoder state", error=ShapeError)
        if self.relative_to is not None:
            check_identifier(self.relative_to, "encoder reference state", error=ShapeError)
            if self.relative_to == self.state:
                raise ShapeError(f"the encoder of {self.state!r} cannot be relative to itself")


@runtime_checkable
class Family(Protocol):
    """A kind of plant (see the module notes).

    Attributes
    ----------
    name : str
        The registry name, the value of ``System.info["family"]`` of its members.
    """

    name: str

    def encoders(self, system: System) -> tuple[Encoder, ...]:  # pragma: no cover - protocol
        """The position encoders of a member's apparatus, in the order of their readings."""

    def params_data(self, params: Mapping[str, float]) -> dict[str, Any]:  # pragma: no cover - protocol
        """The parameters (name -> value) as a JSON object."""

    def from_params(self, data: Mapping[str, Any]) -> System:  # pragma: no cover - protocol
        """The member whose :meth:`params_data` is ``data``."""


FAMILIES: dict[str, Family] = {}
"""The registered families by name (filled by :func:`register_family`)."""


def register_family(member: Family, *, replace: bool = False) -> Family:
    """Add a family to :data:`FAMILIES` under ``member.name``.

    Raises
    ------
    ConfigError
        A member without the protocol's attributes, a name that is not an identifier, or a name
        already taken (without ``replace``).
    """
    if not isinstance(member, Family):
        missing = [a for a in ("name", "encoders", "params_data", "from_params") if not hasattr(member, a)]
        raise ConfigError(f"family {member!r} lacks {', '.join(missing)} of the Family protocol")
    check_identifier(member.name, "family name", error=ConfigError)
    if member.name in FAMILIES and FAMILIES[member.name] is not member and not replace:
        raise ConfigError(f"a family named {member.name!r} is already registered; pick another name or pass replace=True")
    FAMILIES[member.name] = member
    return member


def get_family(name: str) -> Family:
    """The registered family of a name.

    Raises
    ------
    ConfigError
        An unknown name (the message lists the valid ones).
    """
    try:
        return FAMILIES[name]
    except KeyError:
        raise ConfigError(f"unknown plant family {name!r}; valid: {', '.join(FAMILIES)}") from None


def family_of(system: System) -> Family | None:
    """The registered family of ``system`` (``info["family"]``), or ``None`` for a plant of no family."""
    name = system.info.get("family")
    return FAMILIES.get(name) if isinstance(name, str) else None


def encoders_of(system: System) -> tuple[Encoder, ...]:
    """The encoders of ``system``'s apparatus: its family's, else one absolute encoder on every angle and
    position state (in state order).

    Raises
    ------
    ShapeError
        Encoders that name states the system does not have, measure a state that is not an angle or
        a position, measure one twice, or refer to a state without an encoder listed before.
    """
    fam = family_of(system)
    encs = tuple(fam.encoders(system)) if fam is not None else tuple(
        Encoder(system.state_names[i]) for i in system.states_of_kind("angle", "position")
    )
    kinds = {st.name: st.kind for st in system.states}
    seen: list[str] = []
    for e in encs:
        if kinds.get(e.state) not in ("angle", "position"):
            raise ShapeError(f"an encoder of {system.name!r} measures {e.state!r}, which is not an angle or position state")
        if e.state in seen:
            raise ShapeError(f"{system.name!r} has two encoders on {e.state!r}")
        if e.relative_to is not None and e.relative_to not in seen:
            raise ShapeError(f"the encoder of {e.state!r} reads relative to {e.relative_to!r}, which has no encoder before it")
        seen.append(e.state)
    return encs


def params_data(system: System) -> dict[str, Any]:
    """The parameters of ``system`` as a JSON object: its family's form (the cart pendulum's
    ``{"g": .., "links": [..]}``) or ``name -> value``; a model augmented with an actuator
    (:func:`~swingup.models.actuator.with_speed_loop`) adds its own parameters and ``"actuator"``."""
    added = tuple(system.info.get("added_params", ()))
    base = {k: v for k, v in system.params.items() if k not in added}
    fam = family_of(system)
    data: dict[str, Any] = dict(fam.params_data(base)) if fam is not None else dict(base)
    for k in added:
        data[k] = float(system.params[k])
    if "actuator" in system.info:
        data["actuator"] = str(system.info["actuator"])
    return data


# the built-in members, each registered by its own module (this list is the only place they are imported)
from . import cart_pendulum  # noqa: E402,F401
