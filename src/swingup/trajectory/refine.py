"""Mesh refinement until the dense reference satisfies the dynamics, for any transcription.

The controller tracks the dense interpolant of the transcription, so what matters is how well it
satisfies the dynamics *between* the knots, not only the constraint defect at them. The measure
used here (the **dense defect**) is, per state ``i`` and on the 1 ms grid plus three interior points
of every interval,

    ``e_i(t) = |d/dt x_ref,i(t) - f_i(x_ref(t), u_ref(t))| / s_i``,  ``s_i = max(max_t |f_i|, floor_i)``,

the residual of the dynamics relative to the peak rate of change of that state along the
trajectory (``floor_i`` keeps states that barely move from dividing by zero: ``1e-3`` times the
largest ``s``). The tolerance is met when ``max_{i,t} e_i(t) <= defect_tol`` (default ``5e-2``: the
reference satisfies each state equation to 5 % of that equation's peak magnitude everywhere).

Without a known order, each refinement pass splits *every* interval into 2 parts (3 when the
defect is more than 4 times the tolerance) and solves again from the previous solution, which takes
a few dozen IPOPT iterations. When the transcription's dense defect falls as ``h^p`` (its
``defect_order``, Hermite-Simpson's 3), each interval is split by its own defect ``e_i``: into
``ceil((2 e_i / tol)^(1/p))`` parts (at most :data:`MAX_PARTS`), the split that brings it to half the
tolerance by that order, and an interval already within half the tolerance stays whole. The margin
of 2 is measured: from a coarse mesh the defect falls slower than the order says (the optimum
sharpens as the mesh is refined: the triple's 150 Hermite-Simpson intervals at 4.4e-2 give 1.6e-3
at 600, 27 times less where ``h^3`` says 64).

Splitting only where the defect is large was tried first with the halving rule and a 5 %
tolerance, and did not work: the swing-up optimum has non-smooth points (where the input or the
track bound becomes active), it moves and sharpens when the mesh changes locally, and the defect
reappeared next to the refined region, where a uniformly subdivided mesh decreased steadily
(triple, ``T = 3 s``: 8.8 % with 150 intervals, 4.0 % with 300, 1.5 % with 450). Split by the
defect order it does: the chain presets' 20 ms meshes meet 1e-3 in one or two passes on a fraction
of the uniform meshes' intervals (double 125 -> 146, triple 150 -> 194 -> 213, quadruple
175 -> 220 -> 231, quintuple 200 -> 260 -> 291, against 500, 750, 1050 and 1200 split uniformly
by the largest defect), in the same optima (objectives within 0.02 %; ``benchmarks/presets.py``).
Hermite-Simpson also grades the split (``grade``, :data:`GRADE`): the neighbours of a split
interval are split too, until neighbouring steps are within a factor 2, because an optimum's sharp
point (an input switch) can move by an interval per pass into the coarse neighbour; the 5-link
chain at ``T = 2.5 s`` met the tolerance in 5 passes instead of 6, the presets in the same passes
on at most one more interval (214 for the triple, 232 for the quadruple).

Each pass solves again from the previous solution. Hermite-Simpson starts that solve warm: the
previous solution's multipliers, carried to the finer mesh, and a small barrier parameter
(``CollocationOptions.warm_start``). A cold start from the same values is pushed off the active
bounds, with every bound multiplier at 1, and walks back to them: the 4-link chain at ``T = 4 s``
took 99, 95, 84 and 213 iterations in four passes, warm 48 and 23 in two.

A transcription decides how it refines (its ``refine``, see
:class:`~swingup.trajectory.transcription.Transcription`); :func:`subdivide_options` is the rule
above applied to the options' ``mesh``, and what Hermite-Simpson uses.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._util.grid import uniform_grid
from ..errors import ConfigError
from .result import Trajectory

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DefectReport:
    """The dense defect of a trajectory.

    Attributes
    ----------
    absolute : ndarray (n,)
        Per-state maximum of ``|d/dt x_ref - f|`` over the check points.
    scale : ndarray (n,)
        Per-state normaliser ``s_i`` (peak ``|f_i|`` along the trajectory, floored).
    relative : ndarray (n,)
        ``absolute / scale``.
    per_interval : ndarray (N,)
        Largest relative defect over the states in each mesh interval.
    max_relative : float
        The measure compared with the tolerance.
    """

    absolute: np.ndarray
    scale: np.ndarray
    relative: np.ndarray
    per_interval: np.ndarray
    max_relative: float


def dense_defect_report(traj: Trajectory, dt: float = 1e-3) -> DefectReport:
    """Dense defect of ``traj`` on the ``dt`` grid plus the quarter points of every interval of ``traj.knots``.

    It uses the reference's :meth:`~swingup.trajectory.reference.Reference.evaluate` and
    :meth:`~swingup.trajectory.reference.Reference.derivative` only, so it measures any transcription.
    """
    ref = traj.reference
    knots = traj.knots
    h = np.diff(knots)
    interior = (knots[:-1, None] + h[:, None] * np.array([0.25, 0.5, 0.75])[None, :]).reshape(-1)
    t = np.concatenate([uniform_grid(traj.horizon, dt), interior])
    X, U = ref.evaluate(t)
    F = traj.problem.system.f_many(X, U)
    resid = np.abs(ref.derivative(t) - F)
    peak = np.max(np.abs(F), axis=0)
    scale = np.maximum(peak, 1e-3 * max(float(np.max(peak)), 1e-12))
    rel = resid / scale
    k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, h.size - 1)
    per_interval = np.zeros(h.size)
    np.maximum.at(per_interval, k, np.max(rel, axis=1))
    absolute = np.max(resid, axis=0)
    return DefectReport(
        absolute=absolute,
        scale=scale,
        relative=absolute / scale,
        per_interval=per_interval,
        max_relative=float(np.max(per_interval)),
    )


MAX_PARTS = 6
"""The most parts :func:`refine_mesh` splits an interval into in one pass."""

ORDER_MARGIN = 2.0
""":func:`refine_mesh` with an order aims at ``tol / ORDER_MARGIN`` (see the module notes)."""


GRADE = 2.0
"""The largest ratio of neighbouring steps that :func:`refine_mesh` with ``grade`` leaves."""


def refine_mesh(
    mesh: np.ndarray,
    per_interval: np.ndarray,
    tol: float,
    *,
    min_step: float = 2.5e-4,
    order: int | None = None,
    grade: float | None = None,
) -> np.ndarray:
    """The mesh refined for the dense defects ``per_interval`` (one per interval of ``mesh``).

    Without ``order``: every interval into 2 equal parts (3 if the largest defect exceeds ``4 tol``).
    With ``order`` (the defect falls as ``h**order``): interval ``i`` into
    ``ceil((ORDER_MARGIN e_i / tol)**(1 / order))`` equal parts, at most :data:`MAX_PARTS`, so an
    interval within ``tol / ORDER_MARGIN`` stays whole (a defect that is not a number counts as
    the largest). With ``grade`` (> 1), the neighbours of a split interval are split too, until no
    new step is more than ``grade`` times the one beside it. Intervals are not split below
    ``min_step`` seconds.
    """
    mesh = np.asarray(mesh, dtype=float)
    h = np.diff(mesh)
    e = np.nan_to_num(np.asarray(per_interval, dtype=float), nan=np.inf)
    if order is None:
        k = np.full(h.size, 3 if float(np.max(e)) > 4 * tol else 2)
    else:
        ratio = np.minimum(ORDER_MARGIN * np.maximum(e, 0.0) / tol, float(MAX_PARTS) ** order)
        k = np.clip(np.ceil(ratio ** (1.0 / order) - 1e-9), 1, MAX_PARTS).astype(int)
    if grade is not None:
        if not grade > 1.0:
            raise ConfigError(f"grade must exceed 1 (the largest ratio of neighbouring steps), got {grade}")
        for _ in range(h.size):  # each round spreads the split one interval further
            step = h / k
            beside = np.minimum(np.concatenate([[np.inf], step[:-1]]), np.concatenate([step[1:], [np.inf]]))
            graded = np.maximum(k, np.ceil(h / (grade * beside) - 1e-9).astype(int))
            if np.array_equal(graded, k):
                break
            k = graded
    parts = np.minimum(k, np.maximum(1, np.floor(h / min_step)).astype(int))
    pieces = [mesh[:1]]
    for i in range(h.size):
        pieces.append(mesh[i] + h[i] * np.arange(1, parts[i] + 1) / parts[i])
    out = np.concatenate(pieces)
    out[-1] = mesh[-1]
    return out


def subdivide_options(
    traj: Trajectory, options: Any, defect: DefectReport, tol: float, *, order: int | None = None, grade: float | None = None
) -> Any | None:
    """``options`` with ``mesh`` set to :func:`refine_mesh` of ``traj.knots``; ``None`` if that changes nothing.

    ``options`` is a dataclass with a ``mesh`` field (every transcription's options have one); the
    mesh stays as it is when every interval is already at the smallest step. ``order`` and
    ``grade`` are passed to :func:`refine_mesh`.
    """
    mesh = refine_mesh(traj.knots, defect.per_interval, tol, order=order, grade=grade)
    if mesh.size == traj.knots.size:
        log.info("the mesh cannot be refined further (%d intervals at the smallest step)", mesh.size - 1)
        return None
    return dataclasses.replace(options, mesh=mesh)
