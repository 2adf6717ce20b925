"""One closed-loop run type for every simulator and the real-time loop, and one success definition.

:class:`ClosedLoopRun` records a run of the 2-DOF controller: the model-in-the-loop simulation
(:func:`swingup.simulation.simulate`), the apparatus (:mod:`swingup.simulation.apparatus`, on
the compiled plant or on MuJoCo) and the real-time loop against a rig
(:class:`swingup.rig.RealtimeResult` holds one). Its arrays are read-only.

A run **succeeds** (:func:`judge`, :meth:`ClosedLoopRun.outcome`) when

* it did not diverge (no state or command NaN, infinite or beyond :data:`DIVERGENCE_BOUND`);
* it hit no track end (the apparatus's hard stops, or a position state beyond ``criteria.track``);
* it was not stopped early (the real-time loop's safe stop) and reached the end of the horizon of
  its reference;
* over the last ``criteria.window`` seconds (0: the last sample) every state's error to the
  reference's **end** state (after the horizon the reference is held there; angles wrapped) is
  within its kind's tolerance (:func:`state_tolerances`), the rates first averaged over
  ``criteria.rate_smoothing`` seconds when that is set.

The criteria are one class, :class:`SuccessCriteria`, with presets: :meth:`SuccessCriteria.design`
(the design model: 1 mrad, 1 mm, 0.01 per second at the last sample), :meth:`SuccessCriteria.apparatus`
(``ApparatusCriteria()``: 0.05 rad, 5 cm, 0.5 per second over the last 0.5 s, "upright and
balancing" with quantised sensors) and :meth:`SuccessCriteria.rig` (the apparatus's, with the
measured rates averaged over 20 ms).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import KW_ONLY, dataclass, field, fields
from typing import Any, Protocol

import numpy as np

from .._util.angles import wrap_angle
from ..errors import ShapeError
from ..models.system import InputInfo, StateInfo

DIVERGENCE_BOUND = 1e6
"""A run whose state or command exceeds this magnitude anywhere has diverged (a blow-up of the loop,
even while its numbers stay finite); no state of a real cart pendulum comes near it."""


def bounded(arr: np.ndarray) -> bool:
    """Finite and within :data:`DIVERGENCE_BOUND` everywhere."""
    with np.errstate(invalid="ignore"):
        return bool(np.all(np.abs(arr) <= DIVERGENCE_BOUND))


class _Tolerances(Protocol):
    """What :func:`state_tolerances` reads (read-only: the criteria are frozen)."""

    @property
    def angle_tol(self) -> float: ...

    @property
    def position_tol(self) -> float: ...

    @property
    def rate_tol(self) -> float: ...


def state_tolerances(states: Sequence[StateInfo], criteria: _Tolerances) -> np.ndarray:
    """The tolerance of each state's error: ``angle_tol`` for angles, ``rate_tol`` for rates,
    ``position_tol`` for positions and every other state.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from swingup.models import paper_pendulum
    >>> state_tolerances(paper_pendulum().states, SimpleNamespace(angle_tol=1.0, position_tol=2.0, rate_tol=3.0)).tolist()
    [1.0, 3.0, 2.0, 3.0]
    """
    by_kind = {"angle": criteria.angle_tol, "rate": criteria.rate_tol}
    return np.array([by_kind.get(st.kind, criteria.position_tol) for st in states], dtype=float)


# ---------------------------------------------------------------------------------------------- criteria


@dataclass(frozen=True)
class SuccessCriteria:
    """When a closed-loop run counts as a swing-up (see the module notes).

    Parameters
    ----------
    angle_tol : float
        Tolerance of the angle errors (rad, wrapped).
    position_tol : float
        Tolerance of the position errors and of every state that is no angle and no rate.
    rate_tol : float
        Tolerance of the rates (states that are the time derivative of another,
        :meth:`System.rate_pairs`).
    track : float, optional
        Half-length of the track: a run whose position states leave ``|x| <= track`` fails.
    window : float
        The errors are judged over the last ``window`` seconds of the run (0: at the last sample).
    rate_smoothing : float
        Average the rate errors over this many seconds before judging them (0: not); for rates
        measured by backward differences, whose single counts are spikes the loop does not follow.

    Examples
    --------
    >>> SuccessCriteria().window, SuccessCriteria.apparatus().window
    (0.0, 0.5)
    """

    angle_tol: float = 1e-3
    position_tol: float = 1e-3
    rate_tol: float = 1e-2
    track: float | None = None
    window: float = 0.0
    rate_smoothing: float = 0.0

    def __post_init__(self) -> None:
        for k in ("angle_tol", "position_tol", "rate_tol"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not (math.isfinite(v) and v > 0):
                raise ShapeError(f"SuccessCriteria.{k} must be a positive number, got {v!r}")
            object.__setattr__(self, k, float(v))
        for k in ("window", "rate_smoothing"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not (math.isfinite(v) and v >= 0):
                raise ShapeError(f"SuccessCriteria.{k} must be a number of seconds >= 0, got {v!r}")
            object.__setattr__(self, k, float(v))
        if self.track is not None and not (np.isfinite(self.track) and self.track > 0):
            raise ShapeError(f"SuccessCriteria.track must be a positive half-length (m) or None, got {self.track}")

    @classmethod
    def design(cls, **changes: Any) -> SuccessCriteria:
        """The design model's criteria: 1 mrad, 1 mm, 0.01 per second at the last sample (the defaults)."""
        return cls(**changes)

    @classmethod
    def apparatus(cls, **changes: Any) -> SuccessCriteria:
        """The apparatus's criteria, "upright and balancing": over the last 0.5 s within 0.05 rad, 5 cm and
        0.5 per second (quantisation keeps a real rig in a small limit cycle)."""
        base: dict[str, Any] = {"angle_tol": 0.05, "position_tol": 0.05, "rate_tol": 0.5, "window": 0.5}
        base.update(changes)
        return cls(**base)

    @classmethod
    def rig(cls, **changes: Any) -> SuccessCriteria:
        """A real rig's run: the apparatus's criteria on the measured state, its rates averaged over 20 ms
        (one encoder count in a 1 ms backward difference is a spike of several rad/s)."""
        changes.setdefault("rate_smoothing", 0.02)
        return cls.apparatus(**changes)

    def replace(self, **changes: Any) -> SuccessCriteria:
        """A copy with some fields changed."""
        data = {f.name: getattr(self, f.name) for f in fields(self)}
        data.update(changes)
        return SuccessCriteria(**data)


def ApparatusCriteria(  # noqa: N802 - the name of the apparatus's criteria, kept for users' code
    angle_tol: float = 0.05,
    position_tol: float = 0.05,
    rate_tol: float = 0.5,
    window: float = 0.5,
    **changes: Any,
) -> SuccessCriteria:
    """The apparatus's :class:`SuccessCriteria` (:meth:`SuccessCriteria.apparatus`), with some changed."""
    return SuccessCriteria.apparatus(angle_tol=angle_tol, position_tol=position_tol, rate_tol=rate_tol, window=window, **changes)


# ---------------------------------------------------------------------------------------------- outcome


@dataclass(frozen=True)
class Outcome:
    """What became of a run: success, why not in one line, and the numbers it was judged on.

    Attributes
    ----------
    success : bool
    reason : str or None
        Why the run failed, in one line (``None`` for a success).
    window_error : ndarray (n,)
        Largest absolute error to the reference's end state over the final window (``inf`` where
        not finite).
    tolerance : ndarray (n,)
        The tolerance of each state.
    score : float
        Largest ``window_error / tolerance``; ``inf`` for a run that diverged, hit a track end, was
        stopped early or ended before the horizon. Above 1 is a failure; higher is worse.
    diverged, hit_stop : bool
    failed_at : float or None
        When a track end was hit.
    reached_horizon : bool
    """

    success: bool
    reason: str | None
    window_error: np.ndarray
    tolerance: np.ndarray
    score: float
    diverged: bool
    hit_stop: bool
    failed_at: float | None
    reached_horizon: bool

    def as_dict(self, state_names: Sequence[str]) -> dict[str, Any]:
        """A JSON-friendly copy, per-state values keyed by ``state_names``."""
        return {
            "success": self.success,
            "failure": self.reason,
            "score": self.score if math.isfinite(self.score) else "inf",
            "diverged": self.diverged,
            "hit_stop": self.hit_stop,
            "failed_at": self.failed_at,
            "reached_horizon": self.reached_horizon,
            "window_error": dict(zip(state_names, map(float, self.window_error), strict=True)),
        }


def _rates(states: Sequence[StateInfo]) -> np.ndarray:
    return np.array([st.kind == "rate" for st in states], dtype=bool)


def _smooth_rows(criteria: SuccessCriteria, dt: float | None) -> int:
    if criteria.rate_smoothing <= 0:
        return 1
    if dt is None or not dt > 0:
        raise ShapeError("rate smoothing needs the run's sample period dt")
    return max(1, int(round(criteria.rate_smoothing / dt)))


def window_start(t: np.ndarray, criteria: SuccessCriteria, dt: float | None = None) -> int:
    """The first row of a run that :func:`judge` reads: the final window, and before it the rows that
    the rate smoothing averages."""
    if t.size == 0:
        return 0
    k0 = max(0, int(np.searchsorted(t, t[-1] - criteria.window - 1e-12)))
    return max(0, k0 - (_smooth_rows(criteria, dt) - 1))


def _end_error(x: np.ndarray, x_end: np.ndarray, states: Sequence[StateInfo]) -> np.ndarray:
    n = len(states)
    e = np.asarray(x, dtype=float)[..., :n] - np.asarray(x_end, dtype=float)[:n]
    mask = np.array([st.kind == "angle" for st in states], dtype=bool)
    e[..., mask] = wrap_angle(e[..., mask])
    return e


def window_errors(
    t: np.ndarray, x: np.ndarray, x_end: np.ndarray, states: Sequence[StateInfo], criteria: SuccessCriteria, dt: float | None
) -> np.ndarray:
    """What :func:`judge` compares with the tolerances: every state's largest absolute error to ``x_end``
    over the final window (the rates first smoothed when the criteria say so; ``inf`` for a run with a
    value that is not finite there).

    Parameters
    ----------
    t : ndarray (M,)
        The sample times (or their rows from :func:`window_start` on).
    x : ndarray (..., M, n)
        The states of one run, or of several runs along the leading axes (each judged alone).
    x_end : ndarray (n,)
    states : sequence of StateInfo
    criteria : SuccessCriteria
    dt : float, optional

    Returns
    -------
    ndarray (..., n)
    """
    n = len(states)
    lead = np.shape(x)[:-2]
    if t.size == 0:
        return np.full((*lead, n), np.inf)
    e = _end_error(x, x_end, states)
    w = _smooth_rows(criteria, dt)
    rate = _rates(states)
    if w > 1 and rate.any() and e.shape[-2] >= w:
        kern = np.ones(w) / w
        for run in np.ndindex(*lead):
            er = e[run]
            for i in np.flatnonzero(rate):
                er[w - 1 :, i] = np.convolve(er[:, i], kern, mode="valid")
    k0 = max(0, int(np.searchsorted(t, t[-1] - criteria.window - 1e-12)))
    ew = e[..., k0:, :]
    finite = np.all(np.isfinite(ew), axis=(-2, -1))
    return np.where(finite[..., None], np.max(np.abs(ew), axis=-2), np.inf)


def judge(
    *,
    t: np.ndarray,
    x: np.ndarray,
    x_end: np.ndarray,
    states: Sequence[StateInfo],
    criteria: SuccessCriteria,
    diverged: bool,
    horizon: float | None = None,
    failed_at: float | None = None,
    left_track: bool = False,
    stop_reason: str | None = None,
    dt: float | None = None,
    window_error: np.ndarray | None = None,
) -> Outcome:
    """The one success definition (see the module notes).

    Parameters
    ----------
    t, x : ndarray
        The sample times and the states of the run, or their rows from :func:`window_start` on
        (the judgement reads no earlier row).
    x_end : ndarray (n,)
        The reference's end state.
    states : sequence of StateInfo
    criteria : SuccessCriteria
    diverged : bool
        Whether the whole run diverged (:func:`bounded` on every state and command).
    horizon : float, optional
        The reference's horizon: a run that ends before it fails (``None``: not checked).
    failed_at : float, optional
        When the run hit a track end (its stops).
    left_track : bool
        Whether a position state left the track (``criteria.track``) anywhere.
    stop_reason : str, optional
        Why the run was stopped before its planned end (``None``: it was not).
    dt : float, optional
        The sample period (for the rate smoothing).
    window_error : ndarray (n,), optional
        :func:`window_errors` of ``x`` when it is already computed (e.g. for many runs at once).

    Returns
    -------
    Outcome
    """
    t = np.asarray(t, dtype=float)
    tol = state_tolerances(states, criteria)
    we = window_errors(t, x, x_end, states, criteria, dt) if window_error is None else np.asarray(window_error, dtype=float)
    hit = failed_at is not None or bool(left_track)
    t_last = float(t[-1]) if t.size else -math.inf
    reached = horizon is None or t_last >= float(horizon) - 1e-9
    reason: str | None = None
    if diverged:
        reason = "the loop diverged"
    elif failed_at is not None:
        reason = f"the run hit a track end at t = {failed_at:.3f} s"
    elif left_track:
        reason = f"a position state left the track |x| <= {criteria.track:g}"
    elif stop_reason is not None:
        reason = f"the run was stopped early: {stop_reason}"
    elif not reached:
        reason = (
            f"not a swing-up: the run ended at t = {max(t_last, 0.0):g} s, before the end of the horizon (T = {float(horizon):g} s)"
            if horizon is not None
            else None
        )
    else:
        bad = [f"{st.name} {e:.3g} > {tl:g}" for st, e, tl in zip(states, we, tol, strict=True) if not e <= tl]
        if bad:
            where = f"over the last {criteria.window:g} s" if criteria.window > 0 else "at the end"
            reason = f"{where}: " + ", ".join(bad)
    finite_run = not (diverged or hit or stop_reason is not None or not reached)
    score = float(np.max(we / tol)) if finite_run and np.all(np.isfinite(we)) and we.size else math.inf
    return Outcome(
        success=reason is None,
        reason=reason,
        window_error=_frozen(we),
        tolerance=_frozen(tol),
        score=score,
        diverged=bool(diverged),
        hit_stop=hit,
        failed_at=failed_at,
        reached_horizon=bool(reached),
    )


def _frozen(a: Any) -> np.ndarray:
    """``a`` as a read-only float array (a read-only view when it already is one)."""
    arr = np.asarray(a, dtype=float).view()
    arr.flags.writeable = False
    return arr


# ------------------------------------------------------------------------------------------------- runs


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """A closed-loop (or open-loop) run of a 2-DOF controller; arrays are read-only.

    Attributes
    ----------
    t : ndarray (M+1,)
        Sample times.
    x : ndarray (M+1, n)
        The plant state (true for a simulation; what the controller measured for a real-time run).
    u : ndarray (M+1, m)
        Commands; ``u[k]`` is held over ``[t[k], t[k+1])`` (the last row is the final command).
    x_ref, u_ref : ndarray
        The controller's reference at the sample times (held after the horizon); ``x_ref`` has the
        controller's states (``n`` or, for an actuator-aware design, ``n + 1`` with ``vsp``).
    closed_loop : bool
    states : tuple of StateInfo
        What each plant state is (:attr:`swingup.models.System.states`).
    inputs : tuple of InputInfo
    criteria : SuccessCriteria
    wall_time : float
        Seconds spent on the run.
    info : dict
    horizon : float, optional
        The reference's horizon ``T`` (a run ending before it is no swing-up).
    x_end : ndarray (n,), optional
        The reference's end state (default: the last row of ``x_ref``).
    dt : float, optional
        The control period.
    xhat : ndarray (M+1, n_ctrl), optional
        What the controller saw (apparatus runs; last row repeated).
    ctrl_names : tuple of str
        Names of the controller's states (default: the plant's).
    drive_state : ndarray (M+1, k), optional
        The drive's carried states (``vsp`` of the speed loop), named by ``drive_names``.
    drive_names : tuple of str
    applied : ndarray (M+1, m), optional
        The input the drive applied to the plant (the cart acceleration; last row repeated).
    track : float, optional
        Half-length of the track of the apparatus (``criteria.track`` when not given).
    failed_at : float, optional
        When a track end was hit (the run stopped there: its state is frozen).
    stop_reason : str, optional
        Why the run was stopped before its planned end (``None``: it ran to it).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    closed_loop: bool
    states: tuple[StateInfo, ...]
    inputs: tuple[InputInfo, ...]
    criteria: SuccessCriteria = field(default_factory=SuccessCriteria)
    wall_time: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)
    _: KW_ONLY
    horizon: float | None = None
    x_end: np.ndarray | None = None
    dt: float | None = None
    xhat: np.ndarray | None = None
    ctrl_names: tuple[str, ...] = ()
    drive_state: np.ndarray | None = None
    drive_names: tuple[str, ...] = ()
    applied: np.ndarray | None = None
    track: float | None = None
    failed_at: float | None = None
    stop_reason: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "states", tuple(self.states))
        object.__setattr__(self, "inputs", tuple(self.inputs))
        n = len(self.states)
        for name in ("t", "x", "u", "x_ref", "u_ref", "xhat", "drive_state", "applied", "x_end"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _frozen(v))
        if self.x.ndim != 2 or self.x.shape[1] != n or self.x.shape[0] != self.t.size:
            raise ShapeError(f"x must have shape ({self.t.size}, {n}) (one row per sample, one column per state), got {self.x.shape}")
        if self.u.ndim == 1:
            object.__setattr__(self, "u", _frozen(self.u[:, None]))
        if self.x_end is None:
            end = self.x_ref[-1, :n] if self.x_ref.size else np.full(n, np.nan)
            object.__setattr__(self, "x_end", _frozen(end))
        if not self.ctrl_names:
            object.__setattr__(self, "ctrl_names", self.state_names)
        object.__setattr__(self, "drive_names", tuple(self.drive_names))

    # ------------------------------------------------------------------ names and masks
    @property
    def state_names(self) -> tuple[str, ...]:
        """The state names."""
        return tuple(st.name for st in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        """The input names."""
        return tuple(i.name for i in self.inputs)

    @property
    def angle_mask(self) -> np.ndarray:
        """Boolean mask of the angle states."""
        return np.array([st.kind == "angle" for st in self.states], dtype=bool)

    # ------------------------------------------------------------------ errors
    def _wrap(self, e: np.ndarray) -> np.ndarray:
        mask = self.angle_mask
        e[:, mask] = wrap_angle(e[:, mask])
        return e

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``x - x_ref`` at every sample (angles wrapped), shape (M+1, n)."""
        n = len(self.states)
        return self._wrap(self.x - self.x_ref[:, :n])

    @property
    def end_error(self) -> np.ndarray:
        """Error to the reference's end state ``x - x_end`` at every sample (angles wrapped), (M+1, n)."""
        return _end_error(self.x, self.x_end, self.states)  # type: ignore[arg-type]

    @property
    def final_error(self) -> np.ndarray:
        """Error to the reference's end state at the final time, shape (n,)."""
        return self.end_error[-1] if self.t.size else np.full(len(self.states), np.inf)

    @property
    def max_tracking_error(self) -> np.ndarray:
        """Per-state maximum absolute tracking error over the run, shape (n,)."""
        e = self.error
        return np.max(np.abs(e), axis=0) if e.size and np.all(np.isfinite(e)) else np.full(len(self.states), np.inf)

    @property
    def estimate_error(self) -> np.ndarray:
        """What the controller saw minus the true state (angles wrapped), (M+1, n); needs :attr:`xhat`."""
        if self.xhat is None:
            raise ShapeError("this run does not record what the controller saw (xhat)")
        n = len(self.states)
        return self._wrap(self.xhat[:, :n] - self.x)

    # ------------------------------------------------------------------ drive
    @property
    def vsp(self) -> np.ndarray | None:
        """The speed set-point of the drive (its carried state ``vsp``), or ``None`` for a drive without one."""
        if self.drive_state is None or "vsp" not in self.drive_names:
            return None
        return self.drive_state[:, self.drive_names.index("vsp")]

    @property
    def a(self) -> np.ndarray | None:
        """The input the drive applied (the cart acceleration) of a one-input plant, (M+1,); ``None`` if not recorded."""
        return None if self.applied is None else self.applied[:, 0]

    # ------------------------------------------------------------------ outcome
    @property
    def diverged(self) -> bool:
        """Whether the state or the command became NaN/Inf or passed :data:`DIVERGENCE_BOUND`."""
        return not (bounded(self.x) and bounded(self.u))

    def _positions(self) -> list[int]:
        return [i for i, st in enumerate(self.states) if st.kind == "position"]

    @property
    def left_track(self) -> bool:
        """Whether the run hit a track end (:attr:`failed_at`) or a position state left ``|x| <= criteria.track``."""
        if self.failed_at is not None:
            return True
        pos = self._positions()
        if self.criteria.track is None or not pos:
            return False
        with np.errstate(invalid="ignore"):
            return bool(np.any(np.abs(self.x[:, pos]) > self.criteria.track + 1e-9))

    @property
    def hit_stop(self) -> bool:
        """Whether the run hit a track end (the same as :attr:`left_track`)."""
        return self.left_track

    @property
    def track_use(self) -> float:
        """``max |x| / track`` over the position states (above 1 when a stop was hit; 0 without a track)."""
        track = self.track if self.track is not None else self.criteria.track
        pos = self._positions()
        if not pos or track is None or not math.isfinite(track) or not self.t.size:
            return 0.0
        return float(np.max(np.abs(self.x[:, pos])) / track)

    def outcome(self) -> Outcome:
        """Success or why not, judged by :func:`judge` (the one success definition)."""
        pos_left = self.failed_at is None and self.left_track
        k0 = window_start(self.t, self.criteria, self._period())
        return judge(
            t=self.t[k0:], x=self.x[k0:], x_end=self.x_end, states=self.states, criteria=self.criteria,  # type: ignore[arg-type]
            diverged=self.diverged, horizon=self.horizon, failed_at=self.failed_at, left_track=pos_left,
            stop_reason=self.stop_reason, dt=self._period(),
        )

    def _period(self) -> float | None:
        if self.dt is not None:
            return float(self.dt)
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else None

    @property
    def success(self) -> bool:
        """Whether the run is a swing-up (:meth:`outcome`)."""
        return self.outcome().success

    def failure(self) -> str | None:
        """Why the run failed, in a line (``None`` for a success)."""
        return self.outcome().reason

    def window_error(self) -> np.ndarray:
        """Per-state largest absolute error to the reference's end over the final window (:attr:`Outcome.window_error`)."""
        return self.outcome().window_error

    # ------------------------------------------------------------------ cost
    def cost(self, energy_weight: float = 1e-4, *, feedback_only: bool = True) -> float:
        """The paper's cost, eq. (23): ``sum_k sum_i e_i[k]^2 + w sum_k u[k]^2`` over every sample.

        Parameters
        ----------
        energy_weight : float
            The "small weight" of the control energy term ``w``.
        feedback_only : bool
            Put the feedback part ``u - u_ref`` in the energy term (default, as ``swingup tune``),
            rather than the total command. The feed-forward's own energy is fixed by the trajectory
            and, on the paper's case, a hundred times the tracking sum: with the total command the
            cost mostly measures the reference, not the controller.
        """
        return float(sum(self.cost_parts(energy_weight, feedback_only=feedback_only).values()))

    def cost_parts(self, energy_weight: float = 1e-4, *, feedback_only: bool = True) -> dict[str, float]:
        """The terms of :meth:`cost`: one tracking sum per state (keyed by name) and ``"energy"``."""
        if self.diverged:
            return {**{k: float("inf") for k in self.state_names}, "energy": float("inf")}
        e = self.error
        parts = {k: float(np.sum(e[:, i] ** 2)) for i, k in enumerate(self.state_names)}
        uu = self.u - self.u_ref if feedback_only else self.u
        parts["energy"] = float(energy_weight * np.sum(uu**2))
        return parts

    def metrics(self, energy_weight: float = 1e-4) -> dict[str, Any]:
        """A JSON-friendly summary: the outcome, the errors, the cost, the commands."""
        out = self.outcome()
        ok = not self.diverged
        m: dict[str, Any] = {
            "closed_loop": self.closed_loop,
            "success": out.success,
            "failure": out.reason,
            "left_track": self.left_track,
            "hit_stop": out.hit_stop,
            "failed_at": self.failed_at,
            "diverged": out.diverged,
            "reached_horizon": out.reached_horizon,
            "track_use": self.track_use,
            "final_error": dict(zip(self.state_names, map(float, self.final_error), strict=True)),
            "window_error": dict(zip(self.state_names, map(float, out.window_error), strict=True)),
            "max_tracking_error": dict(zip(self.state_names, map(float, self.max_tracking_error), strict=True)),
            "cost_J": self.cost(energy_weight),
            "cost_parts": self.cost_parts(energy_weight),
            "cost_J_total_u": self.cost(energy_weight, feedback_only=False),
            "energy_weight": energy_weight,
            "cost_definition": "sum_k sum_i e_i[k]^2 + w sum_k (u[k] - u_ref[k])^2 over the samples of the run"
            " (cost_J_total_u: with the total command u[k] in the energy term)",
            "max_abs_u": float(np.max(np.abs(self.u))) if ok and self.u.size else float("inf"),
            "wall_time_s": self.wall_time,
        }
        if self.xhat is not None:
            m["estimate_rms"] = (
                dict(zip(self.state_names, map(float, np.sqrt(np.mean(self.estimate_error[:-1] ** 2, axis=0))), strict=True)) if ok else None
            )
        if self.applied is not None:
            m["max_abs_a"] = float(np.max(np.abs(self.applied))) if ok else float("inf")
        return m
