"""Axis labels, legends and units of the figures, from what each state and input declares.

A figure never guesses what a state is from its name: the symbol (TeX math, shown as matplotlib
mathtext ``$...$``), the unit and the label come from the :class:`~swingup.models.StateInfo` and
:class:`~swingup.models.InputInfo` of the plant (``System.states``, carried by every gain schedule
and run), and which states a panel shows comes from their kinds (angles, positions, the rate of a
position). A symbol that mathtext cannot typeset is shown as the plain name instead, so a user's
declaration can never break a figure.

Units are free text (``"m/s^2"``, ``"N m"``); ``^2`` and ``^{-1}`` are typeset as superscripts, and the
unit of a gain ``K_ij`` (input ``i`` per state ``j``) is the quotient of the two, with a base unit that
cancels cancelled (``(m/s^2)/m = 1/s^2``, but ``(m/s^2)/rad`` and ``N/(m/s)`` as they are).

Examples
--------
>>> from swingup.models import paper_pendulum
>>> from swingup.viz.labels import gain_unit, state_labels
>>> [lab.axis for lab in state_labels(paper_pendulum().states)]
['$\\\\varphi_{1}$ (rad)', '$\\\\dot\\\\varphi_{1}$ (rad/s)', '$x$ (m)', '$\\\\dot x$ (m/s)']
>>> gain_unit("m/s^2", "m"), gain_unit("m/s^2", "rad")
('1/s$^2$', '(m/s$^2$)/rad')
"""

from __future__ import annotations

import functools
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ..models.system import InputInfo, StateInfo

_REF = r"\mathrm{ref}"

@dataclass(frozen=True)
class Label:
    """How one state or input is written on a figure.

    Attributes
    ----------
    name : str
        The state's or input's name.
    math : str
        Its symbol as TeX math without ``$`` (mathtext-safe).
    unit : str
        Its unit as figure text (superscripts typeset), empty when unknown.
    description : str
        Its label (``"angle of link 1"``), as figure text.
    """

    name: str
    math: str
    unit: str
    description: str

    @property
    def symbol(self) -> str:
        """The symbol as mathtext, ``$\\varphi_{1}$``."""
        return f"${self.math}$"

    @property
    def axis(self) -> str:
        """``symbol (unit)``, or the symbol alone without a unit."""
        return f"{self.symbol} ({self.unit})" if self.unit else self.symbol

    @property
    def reference(self) -> str:
        """The symbol of its reference, ``$\\varphi_{1,\\mathrm{ref}}$``."""
        return "$" + _with_subscript(self.math, _REF) + "$"


def state_labels(states: Sequence[StateInfo]) -> list[Label]:
    """The :class:`Label` of each state, from its declared symbol, unit and label."""
    return [_label(st) for st in states]


def input_labels(inputs: Sequence[InputInfo | str]) -> list[Label]:
    """The :class:`Label` of each input (a bare name is an input that declares nothing)."""
    return [_label(inp if isinstance(inp, InputInfo) else InputInfo(str(inp))) for inp in inputs]


def inputs_of(run: Any) -> tuple[InputInfo | str, ...]:
    """The inputs a run records: its ``inputs`` (InputInfo) where it carries them, else its input names."""
    inputs = getattr(run, "inputs", None)
    return tuple(inputs) if inputs is not None else tuple(run.input_names)


def plot_indices(states: Sequence[StateInfo]) -> list[int]:
    """The states a figure of the motion shows first: the angles; without angles, the positions;
    without either, the first state."""
    for kind in ("angle", "position"):
        idx = [i for i, st in enumerate(states) if st.kind == kind]
        if idx:
            return idx
    return [0]


def error_indices(states: Sequence[StateInfo]) -> list[int]:
    """The states whose tracking errors a figure shows: :func:`plot_indices`, then every other
    position (the cart's ``x``)."""
    first = plot_indices(states)
    return first + [i for i, st in enumerate(states) if st.kind == "position" and i not in first]


def gain_unit(input_unit: str, state_unit: str) -> str:
    """The unit of a gain from a state to an input as figure text (empty if either is unknown)."""
    return unit_text(_quotient(input_unit, state_unit))


def unit_text(unit: str) -> str:
    """A unit as figure text: ``$`` escaped, ``^2`` / ``^{-1}`` as mathtext superscripts."""
    def superscript(m: re.Match[str]) -> str:
        power = m.group(1).strip("{}")
        return f"$^{{{power}}}$" if len(power) > 1 else f"$^{power}$"

    return re.sub(r"\^(\{-?\w+\}|-?\d+)", superscript, unit.replace("$", r"\$"))


# ---------------------------------------------------------------------------------------------- internals
def _label(info: StateInfo | InputInfo) -> Label:
    math = info.symbol if _typesets(info.symbol) else _plain_math(info.name)
    return Label(info.name, math, unit_text(info.unit), info.label.replace("$", r"\$"))


def _plain_math(name: str) -> str:
    return r"\mathrm{" + name.replace("_", r"\_") + "}"


@functools.lru_cache(maxsize=1024)
def _typesets(math: str) -> bool:
    """Whether mathtext can typeset ``$math$`` (a declared symbol is free text)."""
    from matplotlib.mathtext import MathTextParser

    try:
        MathTextParser("path").parse(f"${math}$")
    except Exception:  # noqa: BLE001 - any failure of the parser: the symbol is not used
        return False
    return True


def _closing_group(math: str) -> int | None:
    """Index of the ``{`` that opens the group closing ``math``, if it ends with one."""
    if not math.endswith("}"):
        return None
    depth = 0
    for i in range(len(math) - 1, -1, -1):
        c = math[i]
        if c == "}" and (i == 0 or math[i - 1] != "\\"):
            depth += 1
        elif c == "{" and (i == 0 or math[i - 1] != "\\"):
            depth -= 1
            if depth == 0:
                return i
    return None


def _with_subscript(math: str, sub: str) -> str:
    """``math`` with ``sub`` joined to its subscript: ``x_{1}`` -> ``x_{1,sub}``, ``x`` -> ``x_{sub}``."""
    i = _closing_group(math)
    if i is not None and i > 0 and math[i - 1] == "_":
        out = f"{math[:-1]},{sub}}}"
    elif re.search(r"(?<!\\)_(\w)$", math):
        out = f"{math[:-1]}{{{math[-1]},{sub}}}"
    else:
        out = f"{math}_{{{sub}}}"
    return out if _typesets(out) else f"{{{math}}}_{{{sub}}}"


_UNIT_TOKEN = re.compile(r"([^\W\d_]+|%)(?:\^\{?(-?\d+)\}?)?")


def _powers(unit: str) -> dict[str, int] | None:
    """``"m/s^2"`` -> ``{"m": 1, "s": -2}``; ``None`` for a unit this reading does not cover."""
    text = unit.strip()
    if not text or text.count("/") > 1:
        return None
    num, _, den = text.partition("/")
    den = den.strip()
    if den.startswith("(") and den.endswith(")"):
        den = den[1:-1]
    out: dict[str, int] = {}
    for part, sign in ((num, 1), (den, -1)):
        for token in re.split(r"[\s*·]+", part.strip()):
            if not token or (token == "1" and sign == 1):
                continue
            match = _UNIT_TOKEN.fullmatch(token)
            if match is None:
                return None
            base, exp = match.group(1), int(match.group(2) or 1)
            out[base] = out.get(base, 0) + sign * exp
    return out


def _written(powers: dict[str, int]) -> str:
    num = [b if e == 1 else f"{b}^{e}" for b, e in powers.items() if e > 0]
    den = [b if e == -1 else f"{b}^{-e}" for b, e in powers.items() if e < 0]
    head = " ".join(num) or "1"
    if not den:
        return head
    return f"{head}/{den[0]}" if len(den) == 1 else f"{head}/({' '.join(den)})"


def _quotient(num: str, den: str) -> str:
    """The unit ``num / den`` as text; a base unit that cancels out is cancelled."""
    if not num or not den:
        return ""
    a, b = _powers(num), _powers(den)
    if a is not None and b is not None:
        q = dict(a)
        for k, v in b.items():
            q[k] = q.get(k, 0) - v
        if any(q[k] == 0 for k in b if k in a):
            return _written({k: v for k, v in q.items() if v})

    def wrap(u: str) -> str:
        return f"({u})" if re.search(r"[/\s*·]", u.strip()) else u.strip()

    return f"{wrap(num)}/{wrap(den)}"
