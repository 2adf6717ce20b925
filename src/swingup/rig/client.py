"""The real-time controller loop: the 2-DOF law against a rig over UDP, paced by the wall clock.

Each period ``dt`` (1 ms) on a fixed grid ``t_k = t_0 + k dt`` anchored at the RESET of the rig:

1. wait for ``t_k`` (sleep, then spin for the last ``spin`` seconds);
2. send SAMPLE; wait for the STATE answering it until ``t_k + reply_timeout``;
3. with a fresh state: check it against the sanity envelope (:class:`Safety`), compute
   ``u_k = controller(t, x)`` (``t`` = time since RESET at the SAMPLE), limit it to ``u_max`` (and
   the rate limit) and send COMMAND; without one (lost, late or corrupt answer): **hold** the last
   command (sent again, so the rig's watchdog keeps seeing commands), at most ``hold_limit``
   consecutive periods; one more miss stops the run safely: STOP (reason ``LINK_LOST``), the drive
   brakes the cart to rest. A state outside the envelope, a command that is not finite, or a rig
   that reports its drive stopped or the cart at an end stop stops the run the same way (reason
   ``FAULT``), with the reason in :attr:`RealtimeResult.stop_reason`.

A tick that ends after the next grid time is an **overrun**; grid times already passed are skipped
(counted) and the loop resumes on the grid. Datagrams that fail to decode are counted as malformed
and dropped; STATEs answering an earlier SAMPLE are counted as late and dropped. Nothing in the loop
raises on a bad or missing datagram. The per-tick decisions are :class:`CommandGuard`'s (no clock, no
socket); the clock, the sleep and the socket of :class:`RealtimeClient` can be replaced, so the loop
runs the same in simulated time.

Recorded per tick: wake-up lateness against ``t_k`` (jitter), the period between wake-ups, the
round-trip latency SAMPLE -> STATE and the compute time STATE -> COMMAND; :meth:`RealtimeResult.stats`
gives their p50 / p99 / max.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import math
import os
import secrets
import socket
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._util.checks import positive_finite
from .._util.limits import check_budget, format_count
from ..control.law import PYTHON, rate_limit
from ..control.tables import TwoDofController
from ..errors import ConfigError, RigLinkError
from ..models.system import InputInfo, StateInfo
from ..simulation.result import ClosedLoopRun, SuccessCriteria
from . import protocol as P

MAX_TICKS = (0xFFFFFFFF - 64) // 2
"""The most ticks of one run: each takes two of the session's 2**32 sequence numbers (SAMPLE and
COMMAND), which never wrap (about 24.8 days at 1 kHz)."""

_TRACE_BYTES = 8 * 5 + 1 + 4
"""Bytes per tick of the traces besides the states and inputs: t, lateness, period, rtt and compute
(float64), fresh (bool) and status (int32)."""


def check_run_length(t_end: float, period: float, n_states: int, n_inputs: int, *, what: str = "t_end") -> int:
    """The ticks of a run of ``t_end`` seconds, refused before anything is allocated when the session
    cannot last that long (:data:`MAX_TICKS`) or its per-tick traces are over the memory limit
    (:func:`~swingup._util.limits.check_budget`).

    Parameters
    ----------
    t_end, period : float
        Run length and control period (s), finite and > 0.
    n_states, n_inputs : int
        Sizes of a trace row.
    what : str
        How the messages name the run length (``"--t-end"``).

    Raises
    ------
    ConfigError
        More ticks than a session has sequence numbers for.
    ResourceLimitError
        The traces would need more memory than the limit.

    Examples
    --------
    >>> check_run_length(4.0, 1e-3, 4, 1)
    4001
    """
    ticks = math.floor(t_end / period + 1e-9) + 1.0
    if ticks > MAX_TICKS:
        raise ConfigError(
            f"{what} = {t_end:g} s is {format_count(ticks)} periods of {period * 1e3:g} ms, more than one session can "
            f"last ({format_count(MAX_TICKS)} periods, {MAX_TICKS * period / 86400:.1f} days: its sequence numbers do not wrap); "
            f"give a shorter {what}"
        )
    row = 8 * (n_states + n_inputs) + _TRACE_BYTES
    check_budget(
        f"the real-time run's traces ({what} = {t_end:g} s at {period * 1e3:g} ms, {format_count(ticks)} ticks of {n_states} states)",
        ticks * row,
        f"shorten {what}",
    )
    return int(ticks)


def parse_address(text: str) -> tuple[str, int]:
    """``"host:port"`` (or ``":port"``, ``"port"``) as ``(host, port)``; the host defaults to 127.0.0.1.

    Raises
    ------
    ConfigError
        If the text is not ``HOST:PORT`` with a port in 1..65535.

    Examples
    --------
    >>> parse_address("192.168.1.20:47000")
    ('192.168.1.20', 47000)
    """
    host, _, port = text.rpartition(":")
    if not port.strip().isdigit():
        raise ConfigError(f"rig address {text!r} is not HOST:PORT")
    return (host or "127.0.0.1"), P.check_port(port, what="rig port")


@dataclass(frozen=True)
class LoopOptions:
    """Timing and fault-handling parameters of the loop.

    Parameters
    ----------
    period : float
        Control period (s), 1 ms.
    reply_timeout : float
        How long after ``t_k`` a STATE may arrive and still be used (s); must be < ``period``.
    hold_limit : int
        Consecutive periods the last command is held without a fresh state; one more miss stops the
        run (20 periods = 20 ms at 1 kHz). The hold time ``hold_limit * period`` must stay below the
        rig's watchdog, which its WELCOME reports (:func:`hold_problem`; checked at the handshake).
    spin : float
        The last part of each wait is a busy wait (s), for a sharp wake-up.
    handshake_timeout : float
        Seconds to wait for WELCOME and for the STATE after RESET.
    handshake_retries : int
    rt_priority : int
        When > 0, run the loop thread under ``SCHED_FIFO`` with this priority (Linux; needs the
        privilege, otherwise the loop runs at normal priority and the result records why).
    """

    period: float = 1e-3
    reply_timeout: float = 0.6e-3
    hold_limit: int = 20
    spin: float = 2e-4
    handshake_timeout: float = 0.5
    handshake_retries: int = 4
    rt_priority: int = 0

    def __post_init__(self) -> None:
        positive_finite(self.period, "period")
        positive_finite(self.handshake_timeout, "handshake_timeout")
        if not 0 < self.reply_timeout < self.period:
            raise ConfigError(f"reply_timeout must be in (0, period = {self.period}), got {self.reply_timeout}")
        for name, lo in (("hold_limit", 0), ("handshake_retries", 1), ("rt_priority", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ConfigError(f"{name} must be a whole number >= {lo}, got {v!r}")
        if not 0 <= self.spin < self.period:
            raise ConfigError(f"spin must be in [0, period), got {self.spin}")


@dataclass(frozen=True)
class Safety:
    """The limits of the loop: what it sends, and the sanity envelope of the states it accepts.

    A state outside the envelope (any entry not finite, the cart at or beyond ``track``, a rate
    beyond its limit) or a command that is not finite ends the run with a safe stop and says why.

    Parameters
    ----------
    u_max : float or sequence of float, optional
        Every command is clipped to ``|u_i| <= u_max_i`` (the design's input bound).
    du_max : float, optional
        Rate limit: ``|u_k - u_{k-1}| <= du_max * period`` (units of ``u`` per second).
    track : float, optional
        Half-length of the track: ``|x| >= track`` (the state named ``x``) is a safe stop.
    max_speed : float, optional
        ``|dx|`` (the state named ``dx``, m/s) beyond it is a safe stop.
    max_rate : float, optional
        Any other rate state (a name starting with ``d``, e.g. ``dphi1`` in rad/s) beyond it is a
        safe stop.

    Examples
    --------
    >>> Safety(u_max=25.0, track=0.52).as_dict()["u_max"]
    [25.0]
    """

    u_max: float | tuple[float, ...] | None = None
    du_max: float | None = None
    track: float | None = None
    max_speed: float | None = None
    max_rate: float | None = None

    def __post_init__(self) -> None:
        if self.u_max is not None:
            v = np.atleast_1d(np.asarray(self.u_max, dtype=float)).reshape(-1)
            if v.size == 0 or not np.all(np.isfinite(v) & (v > 0)):
                raise ConfigError(f"u_max must be finite and > 0 for every input, got {self.u_max!r}")
            object.__setattr__(self, "u_max", tuple(float(a) for a in v))
        for name in ("du_max", "track", "max_speed", "max_rate"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, positive_finite(getattr(self, name), name))

    def as_dict(self) -> dict[str, Any]:
        """A JSON-friendly copy."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}


@dataclass(frozen=True)
class Step:
    """What :class:`CommandGuard` decided for one tick: the command to send, or a safe stop.

    Attributes
    ----------
    u : ndarray
        The command (zero on a stop).
    stop : str
        Why the run stops now (``""``: it goes on).
    code : StopReason
        The STOP reason to send with a stop.
    """

    u: np.ndarray
    stop: str = ""
    code: P.StopReason = P.StopReason.FAULT


class CommandGuard:
    """The decisions of the loop, tick by tick, without a clock or a socket.

    Parameters
    ----------
    controller : callable
        ``controller(t, x) -> u`` (a :class:`~swingup.control.TwoDofController`).
    n_inputs : int
    safety : Safety
    hold_limit : int
        Consecutive periods without a fresh state the last command is held.
    period : float
        The control period (s), for the rate limit and the messages.
    states : sequence of StateInfo
        What each state is (:attr:`swingup.models.System.states`): the track bounds the positions,
        ``max_speed`` the rates of positions, ``max_rate`` every other rate.

    Examples
    --------
    >>> import numpy as np
    >>> from swingup.models import StateInfo
    >>> g = CommandGuard(lambda t, x: 1e3 * x, 1, safety=Safety(u_max=25.0), hold_limit=2, period=1e-3,
    ...                  states=(StateInfo("x", "position", "m"),))
    >>> g.fresh(0.0, np.array([1.0]), 1).u.tolist()
    [25.0]
    >>> [bool(g.missed().stop) for _ in range(3)]
    [False, False, True]
    """

    def __init__(
        self,
        controller: Callable[[float, np.ndarray], np.ndarray],
        n_inputs: int,
        *,
        safety: Safety,
        hold_limit: int,
        period: float,
        states: Sequence[StateInfo],
    ) -> None:
        self.controller = controller
        self.safety = safety
        self.hold_limit = int(hold_limit)
        self.period = float(period)
        self._states = tuple(states)
        names = [st.name for st in self._states]
        kind = {st.name: st.kind for st in self._states}
        self._positions = [i for i, st in enumerate(self._states) if st.kind == "position"]
        self._speeds = [i for i, st in enumerate(self._states) if st.kind == "rate" and st.rate_of is not None and kind[st.rate_of] == "position"]
        self._rates = [i for i, st in enumerate(self._states) if st.kind == "rate" and i not in self._speeds]
        self._names = names
        if safety.track is not None and not self._positions:
            raise ConfigError(f"the safety track bounds the position states, and the states {names} have none")
        if safety.max_speed is not None and not self._speeds:
            raise ConfigError(f"max_speed bounds the rates of positions, and the states {names} have none")
        m = int(n_inputs)
        self._u_max = None
        if safety.u_max is not None:
            u_max = np.atleast_1d(np.asarray(safety.u_max, dtype=float))
            if u_max.size not in (1, m):
                raise ConfigError(f"u_max has {u_max.size} entries for {m} inputs")
            self._u_max = np.broadcast_to(u_max, (m,)).copy()
        self.u_last = np.zeros(m)
        self.hold = 0
        self.counters = {"missed": 0, "holds": 0, "max_hold": 0, "clipped": 0}

    def _stop(self, reason: str, code: P.StopReason = P.StopReason.FAULT) -> Step:
        return Step(np.zeros_like(self.u_last), "safe stop: " + reason, code)

    def _outside(self, x: np.ndarray) -> str:
        s = self.safety
        if not np.all(np.isfinite(x)):
            bad = [self._names[i] for i in np.flatnonzero(~np.isfinite(x))]
            return f"the state is not finite ({', '.join(bad)})"
        if s.track is not None:
            for i in self._positions:
                if abs(x[i]) >= s.track:
                    return f"{self._names[i]} = {x[i]:.6g}{_unit(self._states[i])} is at or beyond the track end {s.track:g}{_unit(self._states[i])}"
        if s.max_speed is not None:
            for i in self._speeds:
                if abs(x[i]) > s.max_speed:
                    return f"{self._names[i]} = {x[i]:.6g}{_unit(self._states[i])} is beyond the speed limit {s.max_speed:g}{_unit(self._states[i])}"
        if s.max_rate is not None:
            for i in self._rates:
                if abs(x[i]) > s.max_rate:
                    return f"{self._names[i]} = {x[i]:.6g}{_unit(self._states[i])} is beyond the rate limit {s.max_rate:g}{_unit(self._states[i])}"
        return ""

    def fresh(self, t: float, x: np.ndarray, status: int) -> Step:
        """The step for a fresh state ``x`` at controller time ``t`` with the rig's ``status`` bits."""
        if status & P.Status.STOPPED and not status & P.Status.RUNNING:
            flags = ", ".join(f.name for f in P.Status if f & status and f.name)
            return self._stop(f"the rig stopped the drive ({flags})")
        if status & P.Status.TRACK_LIMIT:
            return self._stop("the rig reports the cart at an end stop (TRACK_LIMIT)")
        why = self._outside(x)
        if why:
            return self._stop(why)
        u = np.asarray(self.controller(t, x), dtype=float).reshape(-1)
        if not np.all(np.isfinite(u)):
            return self._stop(f"the control law gave a command that is not finite ({u.tolist()})")
        limited = u
        if self._u_max is not None:
            limited = np.clip(limited, -self._u_max, self._u_max)
        if self.safety.du_max is not None:  # the law's rate limit (swingup.control.law), as the C module has it
            limited = np.array(rate_limit(limited.tolist(), self.u_last.tolist(), self.safety.du_max * self.period, PYTHON))
        if not np.array_equal(limited, u):
            self.counters["clipped"] += 1
        self.hold = 0
        self.u_last = limited
        return Step(limited)

    def missed(self) -> Step:
        """The step for a tick without a fresh state: hold the last command, or stop past the bound."""
        c = self.counters
        c["missed"] += 1
        c["holds"] += 1
        return self.skipped(1)

    def skipped(self, periods: int) -> Step:
        """Count ``periods`` more periods without a fresh state toward the hold bound."""
        self.hold += int(periods)
        self.counters["max_hold"] = max(self.counters["max_hold"], self.hold)
        if self.hold > self.hold_limit:
            lim = self.hold_limit
            return self._stop(
                f"no fresh state for {self.hold} periods (hold limit {lim} = {lim * self.period * 1e3:g} ms)", P.StopReason.LINK_LOST
            )
        return Step(self.u_last)


def hold_problem(options: LoopOptions, watchdog_us: int) -> str:
    """Why the loop's hold bound does not fit a rig whose WELCOME reports ``watchdog_us`` (``""``: it fits).

    Held commands are sent again, so they feed the rig's watchdog: the loop's own bound,
    ``hold_limit`` periods without a fresh state, must end a blind hold before the rig's watchdog
    would have (``hold_limit * period < watchdog``), and a rig must have a watchdog.
    """
    o = options
    hold_ms, wd_ms = o.hold_limit * o.period * 1e3, watchdog_us * 1e-3
    if watchdog_us <= 0:
        return "the rig reports no watchdog (0 ms in its WELCOME); a rig must stop its drive by itself when commands stop (docs/protocol.md)"
    if hold_ms >= wd_ms:
        most = max(0, math.ceil(wd_ms / (o.period * 1e3)) - 1)
        return (
            f"the hold limit of {o.hold_limit} periods ({hold_ms:g} ms) is not below the rig's watchdog ({wd_ms:g} ms): held commands "
            f"are sent again and keep the drive going past it; use a hold limit of at most {most} periods (--hold-limit)"
        )
    return ""


def _quantiles(v: np.ndarray) -> dict[str, float]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan"), "mean": float("nan"), "n": 0}
    return {
        "p50": float(np.percentile(v, 50)),
        "p99": float(np.percentile(v, 99)),
        "max": float(np.max(v)),
        "mean": float(np.mean(v)),
        "n": int(v.size),
    }


@dataclass(frozen=True, eq=False)
class RealtimeResult:
    """A real-time run.

    Attributes
    ----------
    t : ndarray (K,)
        Controller time of each executed tick (s since RESET, taken at the SAMPLE).
    x : ndarray (K, n)
        The state the controller used (the last fresh one while holding).
    u : ndarray (K, m)
        The command sent.
    x_ref, u_ref : ndarray
        The controller's reference at ``t``.
    fresh : ndarray of bool (K,)
        Whether the tick had a fresh state.
    status : ndarray of int (K,)
        The rig's status bits of the last STATE.
    lateness, period, rtt, compute : ndarray (K,)
        Seconds: wake-up after ``t_k``; between wake-ups (NaN for the first); SAMPLE -> STATE (NaN when
        missed); STATE -> COMMAND sent (NaN when missed).
    counters : dict
        ``ticks, missed, late, malformed, unauthenticated, foreign, errors, overruns, skipped, holds,
        max_hold, clipped`` (``clipped``: ticks whose command was limited by :class:`Safety`).
    stopped_early : bool
        The run ended by the fault handling (safe stop) before its end.
    stop_reason : str
        ``"finished"``, or why the run stopped early (the hold bound, the sanity envelope, the rig).
    options : LoopOptions
    states : tuple of StateInfo
        What each state is (names, kinds, units).
    input_names : tuple of str
    criteria : SuccessCriteria
        When the run counts as a swing-up (default :func:`rig_criteria`, "upright and balancing"
        at the end).
    t_end : float
        The planned run length.
    track : float, optional
        Half-length of the track (for the metrics).
    rig_info : dict
    safety : Safety
        The limits the loop ran with.
    horizon : float, optional
        The controller's horizon (a run that ends before it is no swing-up).
    x_end : ndarray, optional
        The reference's end state (default: the reference at the last tick).

    The closed-loop record is :attr:`run`, a :class:`~swingup.simulation.result.ClosedLoopRun`
    (the type of every simulation), judged by the same success definition.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    fresh: np.ndarray
    status: np.ndarray
    lateness: np.ndarray
    period: np.ndarray
    rtt: np.ndarray
    compute: np.ndarray
    counters: dict[str, int]
    stopped_early: bool
    stop_reason: str
    options: LoopOptions
    states: tuple[StateInfo, ...]
    input_names: tuple[str, ...]
    criteria: SuccessCriteria
    t_end: float
    track: float | None = None
    rig_info: dict[str, Any] = field(default_factory=dict)
    safety: Safety = field(default_factory=lambda: Safety())
    horizon: float | None = None
    x_end: np.ndarray | None = None

    @property
    def state_names(self) -> tuple[str, ...]:
        """The state names."""
        return tuple(st.name for st in self.states)

    @property
    def angle_mask(self) -> np.ndarray:
        """Boolean mask of the angle states."""
        return np.array([st.kind == "angle" for st in self.states], dtype=bool)

    @functools.cached_property
    def run(self) -> ClosedLoopRun:
        """The closed-loop record (measured states): a :class:`~swingup.simulation.result.ClosedLoopRun`."""
        hit = np.flatnonzero(self.status & int(P.Status.TRACK_LIMIT))
        return ClosedLoopRun(
            t=self.t.copy(),
            x=self.x.copy(),
            u=self.u.copy(),
            x_ref=self.x_ref.copy(),
            u_ref=self.u_ref.copy(),
            closed_loop=True,
            states=self.states,
            inputs=tuple(InputInfo(nm) for nm in self.input_names),
            criteria=self.criteria,
            horizon=self.horizon,
            x_end=self.x_end,
            dt=self.options.period,
            track=self.track,
            failed_at=float(self.t[hit[0]]) if hit.size else None,
            stop_reason=None if self.completed else self.stop_reason,
        )

    def simulation(self) -> ClosedLoopRun:
        """The run as a :class:`~swingup.simulation.result.ClosedLoopRun` for metrics and figures (:attr:`run`)."""
        return self.run

    @property
    def completed(self) -> bool:
        """The loop ran to ``t_end`` without a safe stop."""
        return not self.stopped_early

    def final_error(self, window: float = 0.1) -> np.ndarray:
        """Mean tracking error (measured state, angles wrapped) over the last ``window`` seconds."""
        if not self.t.size:
            return np.full(len(self.state_names), np.inf)
        e = self.simulation().error
        sel = self.t >= self.t[-1] - window
        return np.mean(e[sel], axis=0)

    def window_error(self) -> np.ndarray:
        """Per-state maximum absolute error to the reference's end over the last ``criteria.window`` seconds.

        Positions and angles are the encoder readings; the rate errors are first averaged over
        ``criteria.rate_smoothing`` seconds (:func:`rig_criteria`: 20 ms, the difference of the positions
        over 20 ms), since one encoder count in a 1 ms backward difference is a spike of several rad/s
        that the loop does not respond to.
        """
        return self.run.window_error()

    @property
    def hit_stop(self) -> bool:
        """Whether the rig reported the cart at an end stop."""
        return bool(np.any(self.status & int(P.Status.TRACK_LIMIT)))

    @property
    def success(self) -> bool:
        """Completed to the end of the horizon, never at an end stop, and balancing at the end
        (:attr:`criteria`; the one success definition of :meth:`ClosedLoopRun.outcome`)."""
        return self.run.success

    def failure(self) -> str | None:
        """Why the run is no swing-up, in one line (``None`` for a success)."""
        return self.run.failure()

    def stats(self) -> dict[str, Any]:
        """Loop statistics (microseconds) and counters, JSON-friendly."""
        us = 1e6
        dt = self.options.period
        jitter = np.abs(self.period - dt)
        return {
            "period_us": {k: (v * us if k != "n" else v) for k, v in _quantiles(self.period).items()},
            "jitter_us": {k: (v * us if k != "n" else v) for k, v in _quantiles(jitter).items()},
            "wake_lateness_us": {k: (v * us if k != "n" else v) for k, v in _quantiles(self.lateness).items()},
            "rtt_us": {k: (v * us if k != "n" else v) for k, v in _quantiles(self.rtt).items()},
            "compute_us": {k: (v * us if k != "n" else v) for k, v in _quantiles(self.compute).items()},
            "counters": dict(self.counters),
            "nominal_period_us": dt * us,
            "hold_limit_ms": self.options.hold_limit * dt * 1e3,
        }

    def summary(self) -> dict[str, Any]:
        """Statistics, outcome and closed-loop metrics, JSON-friendly."""
        out: dict[str, Any] = {
            "completed": self.completed,
            "success": self.success,
            "stopped_early": self.stopped_early,
            "stop_reason": self.stop_reason,
            "failure": self.failure(),
            "t_end_planned": self.t_end,
            "horizon": self.horizon,
            "t_end_run": float(self.t[-1]) if self.t.size else 0.0,
            "criteria": dict(self.criteria.__dict__),
            "track": self.track,
            "loop": self.stats(),
            "rig": dict(self.rig_info),
            "safety": self.safety.as_dict(),
        }
        if self.t.size:
            sim = self.simulation()
            m = sim.metrics()
            for key in ("wall_time_s", "success"):
                m.pop(key, None)
            m["final_error_mean_100ms"] = dict(zip(self.state_names, map(float, self.final_error()), strict=True))
            m["window_error"] = dict(zip(self.state_names, map(float, self.window_error()), strict=True))
            m["hit_stop"] = self.hit_stop
            out["metrics"] = m
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-tick traces (for ``np.savez``)."""
        return {
            "t": self.t,
            "x": self.x,
            "u": self.u,
            "x_ref": self.x_ref,
            "u_ref": self.u_ref,
            "fresh": self.fresh,
            "status": self.status,
            "lateness": self.lateness,
            "period": self.period,
            "rtt": self.rtt,
            "compute": self.compute,
            "state_names": np.array(self.state_names),
            "input_names": np.array(self.input_names),
        }


@contextmanager
def realtime_section(priority: int) -> Any:
    """Run the body with the garbage collector off and, if ``priority > 0``, under ``SCHED_FIFO``.

    Yields a dict with what was obtained: ``{"gc_disabled": bool, "priority": str}``.
    """
    info: dict[str, Any] = {"gc_disabled": gc.isenabled(), "priority": "normal"}
    old: tuple[int, Any] | None = None
    if priority > 0:
        try:
            old = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
            info["priority"] = f"SCHED_FIFO {int(priority)}"
        except (AttributeError, OSError) as exc:
            old = None
            info["priority"] = f"normal (SCHED_FIFO refused: {exc})"
    was = gc.isenabled()
    gc.disable()
    try:
        yield info
    finally:
        if was:
            gc.enable()
        if old is not None:
            with suppress(OSError):  # pragma: no cover
                os.sched_setscheduler(0, old[0], old[1])


def _default_safety(controller: TwoDofController, track: float | None) -> Safety:
    """The controller's own input bounds (when it saturates; the smaller of ``|u_min|``, ``|u_max|``)
    and the track end."""
    bounds = [np.abs(np.asarray(b, dtype=float)) for b in (controller.u_min, controller.u_max) if b is not None]
    u_max = np.min(bounds, axis=0) if bounds else None
    return Safety(u_max=tuple(u_max.tolist()) if u_max is not None and np.all(u_max > 0) else None, track=track)


class RealtimeClient:
    """The controller side of the protocol on one UDP socket.

    Parameters
    ----------
    address : tuple of (str, int)
        The rig.
    options : LoopOptions, optional
    clock : callable
        Monotonic clock in seconds.
    sleep : callable
        ``sleep(seconds)``, the wait before each tick's spin.
    key : bytes, optional
        Shared key of an authenticated link (:func:`~swingup.rig.protocol.read_key_file`).
    transport : object, optional
        Use this object instead of a UDP socket: ``sendto(data, address)``, ``settimeout(seconds)``
        and ``recvfrom_into(buffer) -> (nbytes, address)`` raising :class:`socket.timeout` (e.g. a
        link to a :class:`~swingup.rig.RigServer` in simulated time, with ``clock`` and ``sleep``
        of the same simulation).

    Raises
    ------
    ConfigError
        If the rig's host does not resolve.
    """

    def __init__(
        self,
        address: tuple[str, int],
        *,
        options: LoopOptions | None = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        key: bytes | None = None,
        transport: Any | None = None,
    ) -> None:
        self.address = (P.resolve_host(address[0]), P.check_port(address[1], what="rig port"))
        self.options = options or LoopOptions()
        self._clock = clock
        self._sleep = sleep
        self._key = key
        if transport is None:
            transport = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            transport.bind(("127.0.0.1" if P.is_loopback(self.address[0]) else "0.0.0.0", 0))
        self._sock: Any = transport
        self._buf = bytearray(P.MAX_DATAGRAM + 1)
        self._seq = 0
        self._nonce: int | None = None
        self.counters = {
            "ticks": 0,
            "missed": 0,
            "late": 0,
            "malformed": 0,
            "unauthenticated": 0,
            "foreign": 0,
            "errors": 0,
            "overruns": 0,
            "skipped": 0,
            "holds": 0,
            "max_hold": 0,
            "clipped": 0,
        }
        self.watchdog_us = 0

    def close(self) -> None:
        """Close the socket."""
        close = getattr(self._sock, "close", None)
        if close is not None:
            close()

    def __enter__(self) -> RealtimeClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ datagrams
    def _next(self) -> int:
        if self._seq >= 0xFFFFFFFF:
            raise RigLinkError("the session used up its 2**32 sequence numbers; start a new session")
        self._seq += 1
        return self._seq

    def _us(self) -> int:
        return int(self._clock() * 1e6)

    def _send(self, data: bytes) -> None:
        try:
            self._sock.sendto(data, self.address)
        except OSError:
            self.counters["errors"] += 1

    def _decode(self, data: bytes, ack: int, handshake: bool) -> P.Message | None:
        """A datagram from the rig as a message of this session, or ``None`` (counted)."""
        c = self.counters
        try:
            return P.decode(data, self._key)
        except P.AuthError:
            if handshake:  # a rig refusing our key answers unsigned: say why instead of timing out
                try:
                    msg = P.decode(data)
                except P.ProtocolError:
                    msg = None
                if msg is not None and msg.type == P.MsgType.ERROR and msg.ack == ack:
                    return msg
            c["unauthenticated"] += 1
        except P.ProtocolError:
            c["malformed"] += 1
        return None

    def _receive(self, ack: int, until: float, want: P.MsgType) -> tuple[P.Message, Any] | None:
        """The first valid ``want`` message answering ``ack`` (or an ERROR answering it) before the
        clock reaches ``until``."""
        sock = self._sock
        handshake = want == P.MsgType.WELCOME
        while True:
            sock.settimeout(max(0.0, until - self._clock()))
            try:
                nbytes, addr = sock.recvfrom_into(self._buf)
            except (TimeoutError, BlockingIOError):
                return None
            except OSError:
                self.counters["errors"] += 1
                return None
            if tuple(addr[:2]) != self.address:
                self.counters["foreign"] += 1
                continue
            msg = self._decode(bytes(self._buf[:nbytes]), ack, handshake)
            if msg is None:
                continue
            try:
                body = P.decode_message(msg)
            except P.ProtocolError:
                self.counters["malformed"] += 1
                continue
            if msg.type == P.MsgType.ERROR and msg.ack == ack:
                return msg, body
            if msg.type != want or (not handshake and msg.nonce != self._nonce):
                self.counters["foreign"] += 1
                continue
            if msg.ack != ack:
                if want == P.MsgType.STATE:
                    self.counters["late"] += 1
                continue
            return msg, body

    def _request(self, make: Callable[[int], bytes], want: P.MsgType) -> tuple[P.Message, Any]:
        o = self.options
        busy = False
        for _ in range(o.handshake_retries):
            seq = self._next()
            self._send(make(seq))
            until = self._clock() + o.handshake_timeout
            got = self._receive(seq, until, want)
            if got is None:
                continue
            msg, body = got
            if msg.type == P.MsgType.ERROR:
                if body == P.ErrorCode.BUSY:  # another controller's session: it ends with its STOP or silence
                    busy = True
                    self._sleep(max(0.0, until - self._clock()))
                    continue
                code = P.error_name(body)
                hint = {
                    "AUTH": " (the link's keys differ, or only one side has a key: give both the same --key-file)",
                    "STALE": f" (the clocks of the two machines differ by more than {P.HELLO_WINDOW:g} s: synchronise them, e.g. with NTP)",
                    "VERSION": f" (the rig speaks another protocol version than {P.VERSION})",
                    "NOT_READY": " (the rig has no session with this controller: its session ended)",
                }.get(code, "")
                asked = {P.MsgType.WELCOME: "HELLO", P.MsgType.STATE: "RESET"}.get(want, want.name)  # what was sent
                raise RigLinkError(f"the rig at {self.address[0]}:{self.address[1]} refused the {asked}: {code}{hint}")
            return msg, body
        where = f"{self.address[0]}:{self.address[1]}"
        if busy:
            raise RigLinkError(f"the rig at {where} is busy with another controller's session (it frees after that one's STOP or silence)")
        raise RigLinkError(
            f"no answer from the rig at {where} within {o.handshake_retries} x {o.handshake_timeout} s; "
            f"is `swingup rig` running there (protocol version {P.VERSION}, the same key on both sides)?"
        )

    def connect(self, n_states: int, n_inputs: int) -> P.Hello:
        """HELLO / WELCOME: check the rig serves a plant of these dimensions and open the session."""
        period_us = int(round(self.options.period * 1e6))
        sent: dict[int, int] = {}  # seq -> client nonce of each HELLO (keyed link: a fresh one each time)

        def make(seq: int) -> bytes:
            sent[seq] = secrets.randbits(64) or 1
            return P.hello(seq, n_states, n_inputs, period_us, time_us=self._us(), key=self._key, client_nonce=sent[seq])

        msg, raw = self._request(make, P.MsgType.WELCOME)
        body: P.Hello = P.expect(raw, P.Hello)
        if self._key is not None and body.client_nonce != sent.get(msg.ack):
            self._nonce = msg.nonce  # whatever answered: a session the rig may have opened for us ends now
            self.stop(P.StopReason.USER, wait=0.01)
            raise RigLinkError(
                f"the WELCOME from {self.address[0]}:{self.address[1]} does not echo this controller's HELLO "
                "(a replayed WELCOME, or a rig of an older protocol revision); not starting a session"
            )
        if (body.n_states, body.n_inputs) != (n_states, n_inputs):
            raise RigLinkError(f"the rig serves {body.n_states} states / {body.n_inputs} inputs, the controller has {n_states} / {n_inputs}")
        self._nonce = msg.nonce
        self.watchdog_us = body.time_us
        problem = hold_problem(self.options, body.time_us)
        if problem:  # before RESET: the drive has not moved; the session ends at once
            self.stop(P.StopReason.USER, wait=0.01)
            raise ConfigError(problem)
        return body

    def _session_nonce(self) -> int:
        if self._nonce is None:
            raise RigLinkError("no session with the rig: connect() first")
        return self._nonce

    def reset(self, x0: np.ndarray) -> P.StateMsg:
        """RESET the rig to ``x0``; the STATE it answers."""
        nonce = self._session_nonce()
        _, body = self._request(lambda s: P.reset(s, x0, nonce=nonce, time_us=self._us(), key=self._key), P.MsgType.STATE)
        return P.expect(body, P.StateMsg)

    def stop(self, reason: P.StopReason, *, wait: float = 0.05) -> P.StateMsg | None:
        """Send STOP (up to three times) and return the rig's answering STATE, if any; ends the session."""
        nonce = self._session_nonce()
        try:
            for _ in range(3):
                seq = self._next()
                self._send(P.stop(seq, reason, nonce=nonce, time_us=self._us(), key=self._key))
                got = self._receive(seq, self._clock() + wait, P.MsgType.STATE)
                if got is not None and isinstance(got[1], P.StateMsg):
                    return got[1]
            return None
        finally:
            self._nonce = None

    # ------------------------------------------------------------------ the loop
    def run(
        self,
        controller: TwoDofController,
        *,
        x0: object | None = None,
        t_end: float | None = None,
        states: Sequence[StateInfo] | None = None,
        input_names: tuple[str, ...] | None = None,
        criteria: SuccessCriteria | None = None,
        track: float | None = None,
        safety: Safety | None = None,
    ) -> RealtimeResult:
        """Run the controller against the rig for ``t_end`` seconds.

        Parameters
        ----------
        controller : TwoDofController
        x0 : array_like, optional
            Initial state of the rig (default: the reference's start).
        t_end : float, optional
            Run length (default: the horizon plus 2 s); finite and > 0.
        states : sequence of StateInfo, optional
            What each state is (:attr:`swingup.models.System.states`; default: ``x1, x2, ...``, the
            angles as the controller wraps them, the rest of kind ``other``).
        input_names : tuple of str, optional
        criteria : SuccessCriteria, optional
            For :attr:`RealtimeResult.success` (default :func:`rig_criteria`).
        track : float, optional
            Half-length of the track (for the metrics, and the envelope's default).
        safety : Safety, optional
            Default: the controller's input bounds (when it saturates) and ``track``.

        Returns
        -------
        RealtimeResult
        """
        o = self.options
        n, m = controller.n_states, controller.n_inputs
        x0a = np.asarray(controller.x_ref[0] if x0 is None else x0, dtype=float).reshape(-1)
        if x0a.size != n:
            raise ConfigError(f"x0 has {x0a.size} entries, the controller {n} states")
        T = positive_finite(controller.horizon + 2.0 if t_end is None else t_end, "t_end")
        infos = tuple(states) if states else tuple(
            StateInfo(f"x{i + 1}", "angle" if a else "other") for i, a in enumerate(np.asarray(controller.angle_mask, dtype=bool))
        )
        if len(infos) != n:
            raise ConfigError(f"{len(infos)} states described for {n} states of the controller")
        safety = _default_safety(controller, track) if safety is None else safety
        guard = CommandGuard(controller, m, safety=safety, hold_limit=o.hold_limit, period=o.period, states=infos)
        K = check_run_length(T, o.period, n, m)
        self.connect(n, m)
        try:
            with realtime_section(o.rt_priority) as rt_info:
                res = self._loop(controller, guard, x0a, T, K, infos, input_names, criteria, rt_info)
        except BaseException as exc:  # interrupted or failed mid-run: the drive stops, the session ends
            if self._nonce is not None:
                self.stop(P.StopReason.USER if isinstance(exc, KeyboardInterrupt) else P.StopReason.FAULT, wait=0.01)
            raise
        return dataclasses.replace(res, track=track, safety=safety)

    def _loop(
        self,
        controller: TwoDofController,
        guard: CommandGuard,
        x0a: np.ndarray,
        T: float,
        K: int,
        states: tuple[StateInfo, ...],
        input_names: tuple[str, ...] | None,
        criteria: SuccessCriteria | None,
        rt_info: dict[str, Any],
    ) -> RealtimeResult:
        o = self.options
        n, m = controller.n_states, controller.n_inputs
        dt = o.period
        first = self.reset(x0a)
        controller(0.0, first.x)  # warm up: the first call allocates
        t0 = self._clock()

        ts = np.full(K, np.nan)
        xs = np.full((K, n), np.nan)
        us = np.zeros((K, m))
        fresh = np.zeros(K, dtype=bool)
        status = np.zeros(K, dtype=np.int32)
        lateness = np.full(K, np.nan)
        period = np.full(K, np.nan)
        rtt = np.full(K, np.nan)
        compute = np.full(K, np.nan)

        x_last = first.x.copy()
        rig_status = int(first.status)
        stop_reason = "finished"
        stop_code = P.StopReason.FINISHED
        c = self.counters
        clock, sleep = self._clock, self._sleep
        nonce, key = self._session_nonce(), self._key
        prev_wake = math.nan
        j = 0  # executed ticks
        k = 0  # grid index
        spin = o.spin
        while k < K:
            deadline = t0 + k * dt
            # -- wait for the grid time: sleep, then spin
            now = clock()
            if deadline - now > spin:
                sleep(deadline - now - spin)
            while clock() < deadline:
                pass
            wake = clock()
            # -- sample
            seq = self._next()
            t_s = wake - t0
            self._send(P.sample(seq, nonce=nonce, time_us=int(wake * 1e6), key=key))
            got = self._receive(seq, deadline + o.reply_timeout, P.MsgType.STATE)
            t_rx = clock()
            st = got[1] if got is not None and isinstance(got[1], P.StateMsg) else None
            if st is not None and st.x.size != n:
                c["malformed"] += 1
                st = None
            if st is not None:
                x_last = st.x
                rig_status = int(st.status)
                step = guard.fresh(t_s, x_last, rig_status)
            elif got is not None:  # an ERROR answering the SAMPLE: the rig ended the session
                step = Step(np.zeros(m), f"safe stop: the rig answered the SAMPLE with ERROR {P.error_name(got[1])}")
            else:
                step = guard.missed()
            ts[j], xs[j], fresh[j], status[j] = t_s, x_last, st is not None, rig_status
            lateness[j] = wake - deadline
            period[j] = wake - prev_wake
            if step.stop:
                stop_reason, stop_code = step.stop, step.code
                us[j] = 0.0
                j += 1
                break
            self._send(P.command(self._next(), step.u, nonce=nonce, time_us=int(clock() * 1e6), key=key))
            t_tx = clock()
            us[j] = step.u
            if st is not None:
                rtt[j] = t_rx - wake
                compute[j] = t_tx - t_rx
            prev_wake = wake
            j += 1
            c["ticks"] += 1
            # -- overrun: this tick ended after the next grid time; skip passed grid times
            end = clock()
            nxt = k + 1
            if end > t0 + nxt * dt:
                c["overruns"] += 1
                behind = int(math.floor((end - t0) / dt)) + 1
                skipped = max(0, behind - nxt)
                c["skipped"] += skipped
                nxt = max(nxt, behind)
                # the rig held the last command through the skipped periods: they count toward the bound
                step = guard.skipped(skipped)
                if step.stop and nxt < K:
                    stop_reason, stop_code = f"{step.stop}, after the loop fell {skipped} periods behind", step.code
                    if j < K:  # record the stop
                        ts[j], xs[j], us[j] = end - t0, x_last, 0.0
                        fresh[j], status[j], lateness[j] = False, rig_status, end - (t0 + k * dt)
                        period[j] = end - prev_wake
                        j += 1
                    break
            k = nxt
        g = guard.counters
        for name in ("missed", "holds", "clipped"):
            c[name] += g[name]
        c["max_hold"] = max(c["max_hold"], g["max_hold"])
        ans = self.stop(stop_code)  # always: the session ends, the drive stops
        if ans is not None:
            rig_status = int(ans.status)
        ts, xs, us = ts[:j], xs[:j], us[:j]
        xr, ur, _ = controller.sample(ts) if j else (np.zeros((0, n)), np.zeros((0, m)), None)
        return RealtimeResult(
            t=ts,
            x=xs,
            u=us,
            x_ref=xr,
            u_ref=ur,
            fresh=fresh[:j],
            status=status[:j],
            lateness=lateness[:j],
            period=period[:j],
            rtt=rtt[:j],
            compute=compute[:j],
            counters=dict(c),
            stopped_early=stop_code != P.StopReason.FINISHED,
            stop_reason=stop_reason,
            options=o,
            states=states,
            input_names=tuple(input_names) if input_names else tuple(f"u{i + 1}" for i in range(m)),
            criteria=criteria or rig_criteria(),
            t_end=T,
            horizon=controller.horizon,
            x_end=controller.x_ref[-1],
            rig_info={
                "address": f"{self.address[0]}:{self.address[1]}",
                "watchdog_ms": self.watchdog_us / 1e3,
                "authenticated": self._key is not None,
                "final_status": rig_status,
                "final_status_flags": [f.name for f in P.Status if f & rig_status and f.name],
                **rt_info,
            },
        )


def rig_criteria() -> SuccessCriteria:
    """When a rig run counts as a swing-up: those of the apparatus simulation, "upright and balancing"
    (:meth:`SuccessCriteria.rig`).

    Over the last 0.5 s every angle within 0.05 rad of the end state, the cart within 5 cm, the rates
    (averaged over 20 ms) within 0.5 (see :meth:`RealtimeResult.window_error`); the run reached the
    end of the horizon, and the cart was never at an end stop.
    """
    return SuccessCriteria.rig()


def _unit(st: StateInfo) -> str:
    """`` unit`` for a message (empty when the unit is unknown)."""
    return f" {st.unit}" if st.unit else ""


def run_realtime(
    controller: TwoDofController,
    address: tuple[str, int],
    *,
    x0: object | None = None,
    t_end: float | None = None,
    options: LoopOptions | None = None,
    states: Sequence[StateInfo] | None = None,
    input_names: tuple[str, ...] | None = None,
    criteria: SuccessCriteria | None = None,
    track: float | None = None,
    safety: Safety | None = None,
    key: bytes | None = None,
) -> RealtimeResult:
    """Connect to the rig at ``address`` and run the controller (see :meth:`RealtimeClient.run`).

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.rig import RigServer, run_realtime
    >>> d = design("paper")
    >>> with RigServer(d.system) as srv:
    ...     _ = srv.start()
    ...     res = run_realtime(d.controller(), srv.address, t_end=0.05)
    >>> res.counters["ticks"] > 0
    True
    """
    with RealtimeClient(address, options=options, key=key) as client:
        return client.run(
            controller,
            x0=x0,
            t_end=t_end,
            states=states,
            input_names=input_names,
            criteria=criteria,
            track=track,
            safety=safety,
        )
