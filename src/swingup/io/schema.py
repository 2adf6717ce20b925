"""TOML tables <-> frozen dataclasses: the schema of a table derived from the dataclass itself.

A *schema* (:class:`Schema`, made by :func:`schema_of`) lists the keys of a table: one per init
field of a frozen dataclass, with the field's type (its annotation), its default and its description
from the class's numpydoc docstring (the ``Parameters`` or ``Attributes`` section). Every section of
an experiment file (:mod:`swingup.io.config`) is parsed through one, and so is anything else that is
described by a dataclass: the options of a registered transcription (``[problem]
transcription_options``), and any member of a registry that brings its parameters as a dataclass.
Nothing needs to be written twice: the dataclass is the schema.

Parsing is strict: an unknown key raises :class:`~swingup.errors.ConfigError` listing the valid
keys (and, for a near miss, the key meant with its description); a value of the wrong type says which
type is expected. Supported field types are ``bool``, ``int``, ``float`` (integers are accepted),
``str``, ``Literal[...]``, ``tuple[X, ...]`` and ``tuple[X, Y]`` (a TOML array), ``dict[str, X]`` (a
TOML table), nested dataclasses (tables), ``Any`` (taken as it is), unions of these and ``X | None``
(``None`` meaning "not given"). Value checks belong in the dataclass's ``__post_init__`` and raise
:class:`~swingup.errors.ConfigError`; a message that does not start with ``[`` is prefixed with the
table's label and the key.

Examples
--------
>>> from dataclasses import dataclass
>>> from swingup.io import schema_of
>>> @dataclass(frozen=True)
... class Lag:
...     '''A first-order lag.
...
...     Parameters
...     ----------
...     tau : float
...         Time constant (s).
...     gain : float
...         Static gain.
...     '''
...     tau: float = 0.01
...     gain: float = 1.0
>>> s = schema_of(Lag)
>>> s.names, s.key("tau").doc
(('tau', 'gain'), 'Time constant (s).')
>>> s.parse({"tau": 0.02}, "[plant] drive")
Lag(tau=0.02, gain=1.0)
>>> s.parse({"tua": 0.02}, "[plant] drive")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
swingup.errors.ConfigError: unknown key 'tua' in [plant] drive; valid keys: tau, gain; did you mean 'tau' (time constant (s))?
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import functools
import inspect
import json
import math
import re
import sys
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

import numpy as np

from ..errors import ConfigError, SwingupError

_S = TypeVar("_S")
_NONE = type(None)
_MISSING = dataclasses.MISSING


# ---------------------------------------------------------------------------------------------- schema
@dataclass(frozen=True)
class Key:
    """One key of a table: an init field of the dataclass.

    Attributes
    ----------
    name : str
        The key in the table: the field's name, or its ``metadata["key"]`` (for a key that is a
        Python keyword, such as ``from``).
    type : object
        The field's annotation (resolved).
    default : object
        The default value (a ``default_factory`` is called); ``dataclasses.MISSING`` for a key that
        must be given.
    doc : str
        The field's description from the class docstring (empty when it has none).
    """

    name: str
    type: Any
    default: Any = _MISSING
    doc: str = ""
    field: str = ""
    """The dataclass field (empty: the same as :attr:`name`)."""

    @property
    def attr(self) -> str:
        """The name of the dataclass field the key sets."""
        return self.field or self.name

    @property
    def required(self) -> bool:
        """Whether the key has no default."""
        return self.default is _MISSING

    @property
    def summary(self) -> str:
        """The first sentence of :attr:`doc`, without its full stop."""
        first = re.split(r"(?<=[.;])\s", self.doc, maxsplit=1)[0]
        return first.rstrip(".;")

    def describe(self) -> str:
        """``name``: its type, its default and its description, in one line."""
        out = f"{self.name}: {describe_type(self.type)}"
        if not self.required and self.default is not None:
            out += f" (default {shown(self.default)})"
        return out + (f"; {self.doc}" if self.doc else "")


@dataclass(frozen=True)
class Schema:
    """The keys of a TOML table, derived from a frozen dataclass by :func:`schema_of`.

    Attributes
    ----------
    cls : type
        The dataclass; :meth:`parse` returns one.
    keys : tuple of Key
        The keys a table may give, in field order.
    doc : str
        The first paragraph of the class docstring.
    hidden : tuple of str
        Fields that a table cannot give because their types cannot be written in TOML; they keep
        their defaults.
    excluded : tuple of str
        Fields left out on purpose (set elsewhere).
    """

    cls: type
    keys: tuple[Key, ...]
    doc: str = ""
    hidden: tuple[str, ...] = ()
    excluded: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        """The key names, in field order."""
        return tuple(k.name for k in self.keys)

    def key(self, name: str) -> Key:
        """The key ``name``.

        Raises
        ------
        ConfigError
            For a name that is not a key (the message lists the keys).
        """
        for k in self.keys:
            if k.name == name:
                return k
        raise ConfigError(f"{self.cls.__name__} has no key {name!r}; valid keys: {', '.join(self.names)}")

    def check_keys(self, table: Mapping[str, Any], label: str) -> None:
        """Refuse keys of ``table`` that are not keys of the schema (one line listing the valid keys).

        Raises
        ------
        ConfigError
        """
        names = self.names
        unknown = [k for k in table if k not in names]
        if not unknown:
            return
        for group, why in ((self.hidden, "cannot be given in a TOML file"), (self.excluded, "is set elsewhere, not here")):
            found = [k for k in unknown if k in group]
            if found:
                raise ConfigError(f"{label}: {', '.join(repr(k) for k in found)} {why}; valid keys: {', '.join(names)}")
        keys = ", ".join(repr(k) for k in unknown)
        plural = "s" if len(unknown) > 1 else ""
        message = f"unknown key{plural} {keys} in {label}; valid keys: {', '.join(names)}"
        if len(unknown) == 1:
            close = difflib.get_close_matches(str(unknown[0]), names, n=1, cutoff=0.6)
            if close:
                meant = self.key(close[0])
                message += f"; did you mean {meant.name!r}" + (f" ({_lower_first(meant.summary)})" if meant.summary else "") + "?"
        raise ConfigError(message)

    def values(self, table: Any, label: str) -> dict[str, Any]:
        """The keys of a TOML table, each checked against its field's type and converted (lists -> tuples).

        Parameters
        ----------
        table : mapping
            The decoded table.
        label : str
            Where the table is, for messages (``"[problem]"``, ``"[model] links[0]"``).

        Raises
        ------
        ConfigError
            For an unknown key or a value of the wrong type.
        """
        if not isinstance(table, Mapping):
            raise ConfigError(f"{label} must be a table ({describe_type(self.cls)}), got {shown(table)}")
        self.check_keys(table, label)
        sep = " " if " " not in label else "."
        kinds = {k.name: k for k in self.keys}
        return {kinds[k].attr: coerce(v, kinds[k].type, f"{label}{sep}{k}") for k, v in table.items()}

    def parse(self, table: Any, label: str) -> Any:
        """The dataclass of a TOML table (see :meth:`values`); the keys not given keep their defaults.

        Raises
        ------
        ConfigError
            For an unknown key, a missing required key, a value of the wrong type or one that the
            dataclass refuses.
        """
        kwargs = self.values(table, label)
        missing = [k.name for k in self.keys if k.required and k.attr not in kwargs]
        if missing:
            raise ConfigError(f"{label} needs the key{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
        return _build(lambda: self.cls(**kwargs), label)

    def replace(self, obj: Any, table: Any, label: str) -> Any:
        """A copy of the dataclass ``obj`` with the keys of a TOML table changed (see :meth:`values`).

        Raises
        ------
        ConfigError
            As :meth:`parse`.
        """
        kwargs = self.values(table, label)
        return _build(lambda: dataclasses.replace(obj, **kwargs), label)

    def to_dict(self, obj: Any, *, changed_only: bool = False) -> dict[str, Any]:
        """The keys of ``obj`` as plain data for TOML/JSON (``None`` values left out).

        With ``changed_only``, only the values that differ from the defaults.
        """
        out: dict[str, Any] = {}
        for k in self.keys:
            value = getattr(obj, k.attr)
            if changed_only and not k.required and _equal(value, k.default):
                continue
            v = plain(value)
            if v is not None:
                out[k.name] = v
        return out

    def describe(self) -> str:
        """The table's description and its keys, one line each (for help texts and documentation)."""
        head = [self.doc] if self.doc else []
        return "\n".join(head + [f"  {k.describe()}" for k in self.keys])


def _build(make: Any, label: str) -> Any:
    """``make()``, with the dataclass's refusal as a :class:`ConfigError` that says where."""
    sep = " " if " " not in label else "."
    try:
        return make()
    except ConfigError as exc:
        if str(exc).startswith("["):
            raise
        raise ConfigError(f"{label}{sep}{exc}") from exc
    except (SwingupError, TypeError, ValueError) as exc:
        raise ConfigError(f"{label}: {exc}") from exc


@functools.cache
def schema_of(cls: type, *, toml_only: bool = False, exclude: tuple[str, ...] = ()) -> Schema:
    """The schema of the TOML table that the dataclass ``cls`` describes.

    Parameters
    ----------
    cls : type
        A dataclass (frozen, so that a parsed table cannot change afterwards).
    toml_only : bool
        Leave out the fields whose types cannot be written in TOML (arrays, objects, ``Any``) instead
        of refusing the class: for a dataclass written for Python, such as a transcription's options;
        those fields keep their defaults. A section's dataclass needs every field expressible.
    exclude : tuple of str
        Fields left out on purpose (set elsewhere).

    Raises
    ------
    ConfigError
        If ``cls`` is not a dataclass, a field's annotation cannot be resolved or (without
        ``toml_only``) has a type the parser does not support.
    """
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise ConfigError(f"a table's schema needs a dataclass, got {cls!r}")
    hints = _hints(cls)
    docs = _field_docs(cls)
    keys: list[Key] = []
    hidden: list[str] = []
    for f in dataclasses.fields(cls):
        if not f.init or f.name in exclude:
            continue
        tp = hints[f.name]
        ok = _expressible(tp, allow_any=not toml_only)
        if toml_only and not ok:
            hidden.append(f.name)
            continue
        if not ok:
            text = tp if isinstance(tp, str) else getattr(tp, "__name__", tp)
            raise ConfigError(f"{cls.__name__}.{f.name}: the type {text} cannot be read from TOML; see swingup.io.schema for the supported types")
        default: Any = f.default
        if f.default_factory is not _MISSING:
            default = f.default_factory()
        key = str(f.metadata.get("key", f.name))
        keys.append(Key(key, tp, default, docs.get(f.name, ""), "" if key == f.name else f.name))
    excluded = tuple(f.name for f in dataclasses.fields(cls) if f.init and f.name in exclude)
    return Schema(cls, tuple(keys), _summary(cls), tuple(hidden), excluded)


def parse_section(cls: type[_S], table: Mapping[str, Any], section: str) -> _S:
    """Parse the TOML table of ``[section]`` into the dataclass ``cls`` (through :func:`schema_of`).

    Every key must be an init field of ``cls``; each value is checked against the field's type
    annotation (see the module notes for the supported types) and lists become tuples.

    Raises
    ------
    ConfigError
        For an unknown key (the message lists the valid keys), a value of the wrong type (it says
        which type is expected) or a value that the dataclass's ``__post_init__`` rejects.

    Examples
    --------
    >>> from swingup.io.config import SimulationConfig, parse_section
    >>> parse_section(SimulationConfig, {"dt": 0.002}, "simulation")
    SimulationConfig(dt=0.002, t_end=None)
    """
    klass: type = cls  # as a plain class: the key of the schema cache
    return schema_of(klass).parse(table, f"[{section}]")


def section_to_dict(obj: Any) -> dict[str, Any]:
    """A section dataclass as a plain dict for TOML/JSON (fields that are ``None`` are left out)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        v = plain(getattr(obj, f.name))
        if v is not None:
            out[str(f.metadata.get("key", f.name))] = v
    return out


def plain(v: Any) -> Any:
    """``v`` as plain data: dataclasses as dicts, tuples as lists, NumPy scalars as numbers."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return section_to_dict(v)
    if isinstance(v, (list, tuple)):
        return [plain(e) for e in v]
    if isinstance(v, Mapping):
        return {str(k): plain(e) for k, e in v.items()}
    if isinstance(v, np.generic):
        return v.item()
    return v


# ---------------------------------------------------------------------------------------------- types
def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def describe_type(tp: Any) -> str:
    """A human description of a field type (used in error messages): ``"a number"``, ``"a list of strings"``."""
    if _is_union(tp):
        return " or ".join(describe_type(a) for a in typing.get_args(tp) if a is not _NONE)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_plural(args[0])}"
        return f"a list of {len(args)} entries"
    if origin is dict:
        return f"a table of {_plural(args[1])}"
    if dataclasses.is_dataclass(tp):
        return f"a table with keys {', '.join(f.name for f in dataclasses.fields(tp) if f.init)}"
    if tp is Any:
        return "any value"
    return {bool: "true or false", int: "an integer", float: "a number", str: "a string"}.get(tp, str(tp))


def _plural(tp: Any) -> str:
    simple = {bool: "booleans", int: "integers", float: "numbers", str: "strings"}
    if tp in simple:
        return simple[tp]
    if typing.get_origin(tp) is tuple:
        return f"lists of {_plural(typing.get_args(tp)[0])}"
    if dataclasses.is_dataclass(tp):
        return f"tables ({', '.join(f.name for f in dataclasses.fields(tp) if f.init)})"
    return describe_type(tp)


def _expressible(tp: Any, *, allow_any: bool, seen: frozenset[type] = frozenset()) -> bool:
    """Whether a value of type ``tp`` can be read from TOML by :func:`coerce` (a nested dataclass: all
    its fields)."""
    if tp is Any:
        return allow_any
    if tp in (bool, int, float, str):
        return True
    if _is_union(tp):
        return all(a is _NONE or _expressible(a, allow_any=allow_any, seen=seen) for a in typing.get_args(tp))
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Literal:
        return all(isinstance(a, (bool, int, float, str)) for a in args)
    if origin is tuple:
        items = args[:1] if len(args) == 2 and args[1] is Ellipsis else args
        return bool(items) and all(_expressible(a, allow_any=allow_any, seen=seen) for a in items)
    if origin is dict:
        return len(args) == 2 and args[0] is str and _expressible(args[1], allow_any=allow_any, seen=seen)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if tp in seen:  # a dataclass that contains itself cannot be written as finite TOML
            return False
        hints = _hints(tp)
        return all(_expressible(hints[f.name], allow_any=allow_any, seen=seen | {tp}) for f in dataclasses.fields(tp) if f.init)
    return False


def _hints(cls: type) -> dict[str, Any]:
    """The resolved annotations of the fields; a name that cannot be resolved stays its text."""
    try:
        return typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001 - a name known only to a type checker: resolve field by field
        module = sys.modules.get(cls.__module__)
        namespace = dict(vars(module)) if module is not None else {}
        out: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            tp = f.type
            if isinstance(tp, str):
                with contextlib.suppress(Exception):  # unresolved: stays text, which no parser accepts
                    tp = eval(tp, namespace)  # noqa: S307 - an annotation of the class, as typing itself does
            out[f.name] = tp
        return out


def _summary(cls: type) -> str:
    """The first paragraph of the class docstring (empty for the signature dataclasses write)."""
    doc = inspect.getdoc(cls) or ""
    if doc.startswith(f"{cls.__name__}("):
        return ""
    return _rst_to_text(" ".join(doc.split("\n\n", 1)[0].split()))


def _rst_to_text(text: str) -> str:
    """Docstring markup out: ``:func:`~a.b``` -> ``b``, double back-quotes dropped."""
    text = re.sub(r":(?:func|class|meth|mod|data|attr):`(~?)([^`]+)`", lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2), text)
    return text.replace("``", "")


_ENTRY = re.compile(r"^([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)*)\s*(?::.*)?$")


def _field_docs(cls: type) -> dict[str, str]:
    """Field name -> description, from the ``Parameters`` (or ``Attributes``) section of the docstring."""
    lines = (inspect.getdoc(cls) or "").splitlines()
    out: dict[str, str] = {}
    for start in range(len(lines) - 1):
        if lines[start].strip() in ("Parameters", "Attributes") and set(lines[start + 1].strip()) == {"-"}:
            break
    else:
        return out
    names: list[str] = []
    text: list[str] = []

    def flush() -> None:
        for n in names:
            out.setdefault(n, _rst_to_text(" ".join(" ".join(text).split())))

    for i in range(start + 2, len(lines)):
        line = lines[i]
        if line and not line[0].isspace():
            if i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}:  # the next section
                break
            match = _ENTRY.match(line)
            if match is None:
                break
            flush()
            names, text = [n.strip() for n in match.group(1).split(",")], []
        elif line.strip():
            text.append(line.strip())
        elif names and text:  # a blank line ends the entry's first paragraph
            flush()
            names = []
    flush()
    return out


# ---------------------------------------------------------------------------------------------- values
def _lower_first(text: str) -> str:
    """``"Time constant"`` -> ``"time constant"``; ``"IPOPT's tolerance"`` stays as it is."""
    return text[0].lower() + text[1:] if len(text) > 1 and text[0].isupper() and text[1].islower() else text


def shown(value: Any) -> str:
    """A value as it is spelt in TOML, on one line (for error messages)."""
    try:
        return toml_value(plain(value)).replace("\n", " ")
    except ConfigError:
        return repr(value)


def _equal(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except (TypeError, ValueError):  # arrays
        return False


def coerce(value: Any, tp: Any, label: str) -> Any:
    """Check ``value`` (from TOML) against the annotation ``tp``; return it converted (lists -> tuples).

    Raises
    ------
    ConfigError
        ``"<label> must be <the type>, got <value>"``, or the error of a nested table.
    """
    if tp is Any:
        return value
    if _is_union(tp):
        alts = [a for a in typing.get_args(tp) if a is not _NONE]
        if value is None and len(alts) < len(typing.get_args(tp)):
            return None
        first: ConfigError | None = None
        for alt in alts:
            try:
                return coerce(value, alt, label)
            except ConfigError as exc:
                # a nested table with a bad key: report that, not the union
                if first is None or dataclasses.is_dataclass(alt) and isinstance(value, Mapping):
                    first = exc
        if len(alts) == 1 and first is not None:
            raise first
        raise ConfigError(f"{label} must be {describe_type(tp)}, got {shown(value)}")
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Literal:
        for a in args:
            if type(value) is type(a) and value == a:
                return value
        raise ConfigError(f"{label} must be {describe_type(tp)}, got {shown(value)}")
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{label} must be {describe_type(tp)}, got {shown(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(coerce(v, args[0], f"{label}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{label} must be a list of {len(args)} entries, got {shown(value)}")
        return tuple(coerce(v, a, f"{label}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{label} must be {describe_type(tp)}, got {shown(value)}")
        return {str(k): coerce(v, args[1], f"{label}.{k}") for k, v in value.items()}
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return schema_of(tp).parse(value, label)
    if tp is bool:
        if isinstance(value, bool):
            return value
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    else:  # pragma: no cover - schema_of refuses an unsupported annotation
        raise ConfigError(f"{label}: unsupported field type {tp!r} in the section's dataclass")
    raise ConfigError(f"{label} must be {describe_type(tp)}, got {shown(value)}")


# ---------------------------------------------------------------------------------------------- TOML out
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def toml_key(k: str) -> str:
    """A key as TOML spells it: bare when it can be, else quoted."""
    return k if _BARE_KEY.match(k) else json.dumps(k, ensure_ascii=False)


def toml_value(v: Any, indent: str = "") -> str:
    """A plain value (see :func:`plain`) as TOML text; nested arrays one entry per line."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(e)}" for k, e in v.items()) + "}"
    if isinstance(v, (list, tuple)):
        if any(isinstance(e, (list, tuple, Mapping)) for e in v):
            inner = indent + "    "
            return "[\n" + "".join(f"{inner}{toml_value(e, inner)},\n" for e in v) + indent + "]"
        return "[" + ", ".join(toml_value(e) for e in v) + "]"
    raise ConfigError(f"cannot write {v!r} ({type(v).__name__}) to TOML")
