"""What the registries of the apparatus share: member checks, parameters from a member's own dataclass (internal).

A member of a registry (a drive, an estimator, a plant backend) is a frozen dataclass whose fields
are its parameters, each with a default: the TOML keys that configure it are those fields
(:func:`member_fields`), and :func:`build_member` constructs it from keyword arguments with one-line
errors that list the valid names.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from ..._util.names import check_identifier
from ...errors import ConfigError


def member_fields(cls: type) -> tuple[dataclasses.Field, ...]:
    """The parameters of a member class: its dataclass fields that ``__init__`` takes."""
    return tuple(f for f in dataclasses.fields(cls) if f.init)


def check_member_class(cls: Any, base: type, what: str, required: tuple[str, ...] = ()) -> str:
    """Check a member class before it is registered; returns its name.

    It must subclass ``base``, be a frozen dataclass whose every parameter has a default (the TOML
    schema and the defaults come from it), and have a ``name`` that is an identifier.

    Raises
    ------
    ConfigError
        Naming what is missing.
    """
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ConfigError(f"a {what} is a subclass of {base.__name__}, got {cls!r}")
    name = getattr(cls, "name", None)
    check_identifier(name, f"{what} name", error=ConfigError)
    if not dataclasses.is_dataclass(cls) or not cls.__dataclass_params__.frozen:  # type: ignore[attr-defined]
        raise ConfigError(f"{what} {name!r} must be a frozen dataclass (its fields are its parameters)")
    missing = [f.name for f in member_fields(cls) if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{what} {name!r}: every parameter needs a default, {', '.join(missing)} has none")
    lacking = [a for a in required if getattr(cls, a, None) is None]
    if lacking:
        raise ConfigError(f"{what} {name!r} lacks {', '.join(lacking)}")
    return str(name)


def build_member(registry: Mapping[str, type], name: Any, params: Mapping[str, Any], what: str) -> Any:
    """The member ``name`` of ``registry`` with the parameters ``params``.

    Raises
    ------
    ConfigError
        An unknown name (listing the registered ones) or a parameter the member does not have
        (listing its parameters).
    """
    if not isinstance(name, str) or name not in registry:
        raise ConfigError(f"unknown {what} {name!r}; valid: {', '.join(registry)}")
    cls = registry[name]
    valid = [f.name for f in member_fields(cls)]
    unknown = [k for k in params if k not in valid]
    if unknown:
        raise ConfigError(
            f"the {what} {name!r} has no parameter {', '.join(repr(k) for k in unknown)}; its parameters: {', '.join(valid) or 'none'}"
        )
    return cls(**params)


def replace_member(member: Any, what: str, **changes: Any) -> Any:
    """A copy of a member with some parameters changed (a :class:`ConfigError` for one it does not have)."""
    valid = [f.name for f in member_fields(type(member))]
    unknown = [k for k in changes if k not in valid]
    if unknown:
        raise ConfigError(
            f"the {what} {member.name!r} has no parameter {', '.join(repr(k) for k in unknown)}; its parameters: {', '.join(valid) or 'none'}"
        )
    return dataclasses.replace(member, **changes)


def positive(value: Any, what: str) -> float:
    """``value`` as a float if it is a finite number > 0, else :class:`ConfigError`."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{what} must be a positive number, got {value!r}")
    return float(value)


def positive_or_none(value: Any, what: str) -> float | None:
    """``None``, or ``value`` as a positive finite float (else :class:`ConfigError`)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{what} must be a positive number (or omitted), got {value}")
    return float(value)
