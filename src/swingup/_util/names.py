"""Names that may reach generated code (internal).

State, input and parameter names are printed into C sources and headers, FMU model descriptions,
LaTeX and HTML. A name that comes from a file (a ``design.npz`` someone sent) is data, never code:
it must be a plain identifier, so no comment, string or markup can be closed by it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

MAX_NAME_LENGTH = 64
"""The longest accepted name (characters)."""

IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
"""The accepted names: ASCII letters, digits and ``_``, not starting with a digit."""


def check_identifier(name: object, what: str, *, error: type[Exception] = ValueError) -> str:
    """Return ``name`` if it is an identifier of at most :data:`MAX_NAME_LENGTH` characters, else raise.

    Parameters
    ----------
    name : object
        The candidate (anything: it may come from a file).
    what : str
        What it names, for the message (``"state name"``).
    error : exception type
        The exception to raise (the caller's taxonomy).

    Examples
    --------
    >>> check_identifier("phi1", "state name")
    'phi1'
    >>> check_identifier("x */ y", "state name")
    Traceback (most recent call last):
    ...
    ValueError: state name 'x */ y' is not an identifier: use ASCII letters, digits and '_' (not starting with a digit), at most 64 characters
    """
    if isinstance(name, str):
        name = str(name)  # a subclass (numpy.str_) as a plain str, also in the messages
    if not isinstance(name, str) or len(name) > MAX_NAME_LENGTH or IDENTIFIER.fullmatch(name) is None:
        shown = repr(name) if not isinstance(name, str) or len(name) <= 80 else repr(name[:80]) + "..."
        raise error(
            f"{what} {shown} is not an identifier: use ASCII letters, digits and '_' "
            f"(not starting with a digit), at most {MAX_NAME_LENGTH} characters"
        )
    return name


def check_identifiers(names: Iterable[object], what: str, *, error: type[Exception] = ValueError) -> list[str]:
    """Check every name (see :func:`check_identifier`) and that none repeats; return them as a list."""
    out = [check_identifier(n, what, error=error) for n in names]
    seen: set[str] = set()
    for n in out:
        if n in seen:
            raise error(f"{what} {n!r} appears twice; names must be unique")
        seen.add(n)
    return out
