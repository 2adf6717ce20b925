"""The carried state of the apparatus loop, composed from the sizes of its members, with named parts.

The loop's state ``S`` is the concatenation of named parts (:data:`PARTS`, in this order):

* ``x`` (n): the plant state;
* ``drive``: the drive's carried states (the speed loop's ``vsp``; none for the ideal drive);
* ``k``: the step counter; ``failed``: ``k + 1`` of the step at which a track end was hit (0 while running);
* ``estimator``: the velocity estimator's memory;
* ``buffer``: the delay line, ``delay`` slots of the readings (and, for an estimator that uses
  them, the true rates).

Nothing addresses ``S`` by position: the step builder, the runner and the batch use
:meth:`Layout.slices` and :meth:`Layout.split` by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

PARTS = ("x", "drive", "k", "failed", "estimator", "buffer")
"""The parts of the carried state, in order."""


@dataclass(frozen=True)
class Layout:
    """The sizes of the parts of the carried state (:data:`PARTS`).

    Examples
    --------
    >>> lay = Layout(x=4, drive=1, estimator=4, buffer=0)
    >>> lay.size, lay.slices()["failed"]
    (11, slice(6, 7, None))
    """

    x: int
    drive: int
    estimator: int
    buffer: int
    k: int = 1
    failed: int = 1

    @property
    def size(self) -> int:
        """Length of the carried state."""
        return sum(getattr(self, p) for p in PARTS)

    def slices(self) -> dict[str, slice]:
        """The slice of every part, by name."""
        out, start = {}, 0
        for p in PARTS:
            size = getattr(self, p)
            out[p] = slice(start, start + size)
            start += size
        return out

    def split(self, S: Any) -> dict[str, Any]:
        """The parts of a carried state (CasADi or NumPy; the last axis is the state)."""
        return {p: S[..., s] if isinstance(S, np.ndarray) else S[s] for p, s in self.slices().items()}

    def join(self, **parts: Any) -> Any:
        """The carried state of named parts (CasADi expressions), in order."""
        missing = [p for p in PARTS if p not in parts]
        if missing:
            raise KeyError(f"parts {missing} of the carried state are missing")
        return ca.vertcat(*[parts[p] for p in PARTS])

    def assemble(self, **parts: Any) -> np.ndarray:
        """The carried state of named parts (numbers), in order."""
        return np.concatenate([np.asarray(parts[p], dtype=float).reshape(-1) for p in PARTS])
