"""The real-time controller loop: the 2-DOF law against a rig over UDP, paced by the wall clock.

Each period ``dt`` (1 ms) on a fixed grid ``t_k = t_0 + k dt`` anchored at the RESET of the rig:

1. wait for ``t_k`` (sleep, then spin for the last ``spin`` seconds);
2. send SAMPLE; wait for the STATE answering it until ``t_k + reply_timeout``;
3. with a fresh state: compute ``u_k = controller(t, x)`` (``t`` = time since RESET at the SAMPLE) and
   send COMMAND; without one (lost, late or corrupt answer): **hold** the last command (sent again, so
   the rig's watchdog keeps seeing commands), at most ``hold_limit`` consecutive periods; one more
   miss stops the run safely: STOP (reason ``LINK_LOST``), the drive brakes the cart to rest.

A tick that ends after the next grid time is an **overrun**; grid times already passed are skipped
(counted) and the loop resumes on the grid. Datagrams that fail to decode are counted as malformed
and dropped; STATEs answering an earlier SAMPLE are counted as late and dropped. Nothing in the loop
raises on a bad or missing datagram.

Recorded per tick: wake-up lateness against ``t_k`` (jitter), the period between wake-ups, the
round-trip latency SAMPLE -> STATE and the compute time STATE -> COMMAND; :meth:`RealtimeResult.stats`
gives their p50 / p99 / max.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import os
import socket
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..control import TwoDofController
from ..errors import ConfigError, SwingupError
from ..simulation import SimulationResult, SuccessCriteria
from ..simulation.apparatus import ApparatusCriteria
from . import protocol as P

__all__ = ["LoopOptions", "RealtimeResult", "RigLinkError", "RealtimeClient", "run_realtime", "parse_address", "rig_criteria"]


class RigLinkError(SwingupError, RuntimeError):
    """The rig does not answer the handshake or refuses the session."""


def parse_address(text: str) -> tuple[str, int]:
    """``"host:port"`` (or ``":port"``, ``"port"``) as ``(host, port)``; the host defaults to 127.0.0.1."""
    host, _, port = text.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        raise ConfigError(f"rig address {text!r} is not HOST:PORT") from None
    if not 0 < p < 65536:
        raise ConfigError(f"rig port {p} is out of range 1..65535")
    return (host or "127.0.0.1"), p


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
        run (20 periods = 20 ms at 1 kHz).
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
        if not self.period > 0:
            raise ConfigError(f"period must be > 0, got {self.period}")
        if not 0 < self.reply_timeout < self.period:
            raise ConfigError(f"reply_timeout must be in (0, period = {self.period}), got {self.reply_timeout}")
        if self.hold_limit < 0:
            raise ConfigError(f"hold_limit must be >= 0, got {self.hold_limit}")
        if not 0 <= self.spin < self.period:
            raise ConfigError(f"spin must be in [0, period), got {self.spin}")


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
        ``ticks, missed, late, malformed, foreign, errors, overruns, skipped, holds, max_hold``.
    stopped_early : bool
        The run ended by the fault handling (safe stop) before its end.
    stop_reason : str
    options : LoopOptions
    state_names, input_names : tuple of str
    angle_mask : ndarray of bool
    criteria : ApparatusCriteria
        When the run counts as a swing-up ("upright and balancing" at the end).
    t_end : float
        The planned run length.
    track : float, optional
        Half-length of the track (for the metrics).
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
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    angle_mask: np.ndarray
    criteria: ApparatusCriteria
    t_end: float
    track: float | None = None
    rig_info: dict[str, Any] = field(default_factory=dict)

    def simulation(self) -> SimulationResult:
        """The run as a :class:`~swingup.simulation.SimulationResult` (measured states) for metrics and figures."""
        return SimulationResult(
            t=self.t.copy(),
            x=self.x.copy(),
            u=self.u.copy(),
            x_ref=self.x_ref.copy(),
            u_ref=self.u_ref.copy(),
            closed_loop=True,
            state_names=self.state_names,
            input_names=self.input_names,
            angle_mask=self.angle_mask,
            criteria=SuccessCriteria(track=self.track),
        )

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

    def window_error(self, smooth: float = 0.02) -> np.ndarray:
        """Per-state maximum absolute error over the last ``criteria.window`` seconds.

        Positions and angles are the encoder readings; the rate errors are first averaged over
        ``smooth`` seconds (the difference of the positions over 20 ms), since one encoder count in a
        1 ms backward difference is a spike of several rad/s that the loop does not respond to.
        """
        if not self.t.size:
            return np.full(len(self.state_names), np.inf)
        e = self.simulation().error
        if not np.all(np.isfinite(e)):
            return np.full(e.shape[1], np.inf)
        w = max(1, int(round(smooth / self.options.period)))
        rate = np.array([nm.startswith("d") for nm in self.state_names])
        if rate.any() and e.shape[0] >= w:
            kern = np.ones(w) / w
            for i in np.flatnonzero(rate):
                e[w - 1 :, i] = np.convolve(e[:, i], kern, mode="valid")
        k0 = int(np.searchsorted(self.t, self.t[-1] - self.criteria.window - 1e-12))
        return np.max(np.abs(e[k0:]), axis=0)

    @property
    def hit_stop(self) -> bool:
        """Whether the rig reported the cart at an end stop."""
        return bool(np.any(self.status & int(P.Status.TRACK_LIMIT)))

    @property
    def success(self) -> bool:
        """Completed, never at an end stop, and balancing at the end (:attr:`criteria`, :meth:`window_error`)."""
        if not self.completed or not self.t.size or self.hit_stop:
            return False
        we = self.window_error()
        cr = self.criteria
        for i, name in enumerate(self.state_names):
            tol = cr.rate_tol if name.startswith("d") else (cr.angle_tol if self.angle_mask[i] else cr.position_tol)
            if not we[i] <= tol:
                return False
        return True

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
            "t_end_planned": self.t_end,
            "t_end_run": float(self.t[-1]) if self.t.size else 0.0,
            "criteria": dict(self.criteria.__dict__),
            "track": self.track,
            "loop": self.stats(),
            "rig": dict(self.rig_info),
        }
        if self.t.size:
            sim = self.simulation()
            m = sim.metrics()
            for key in ("wall_time_s", "success"):
                m.pop(key, None)
            m["final_error_mean_100ms"] = dict(zip(self.state_names, map(float, self.final_error())))
            m["window_error"] = dict(zip(self.state_names, map(float, self.window_error())))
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
            try:
                os.sched_setscheduler(0, old[0], old[1])
            except OSError:  # pragma: no cover
                pass


class RealtimeClient:
    """The controller side of the protocol on one UDP socket.

    Parameters
    ----------
    address : tuple of (str, int)
        The rig.
    options : LoopOptions, optional
    clock : callable
        Monotonic clock in seconds.
    """

    def __init__(
        self,
        address: tuple[str, int],
        *,
        options: LoopOptions | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.address = (socket.gethostbyname(address[0]), int(address[1]))
        self.options = options or LoopOptions()
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("0.0.0.0" if self.address[0] != "127.0.0.1" else "127.0.0.1", 0))
        self._buf = bytearray(P.MAX_DATAGRAM + 1)
        self._seq = 0
        self.counters = {
            "ticks": 0,
            "missed": 0,
            "late": 0,
            "malformed": 0,
            "foreign": 0,
            "errors": 0,
            "overruns": 0,
            "skipped": 0,
            "holds": 0,
            "max_hold": 0,
        }
        self.watchdog_us = 0

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

    def __enter__(self) -> "RealtimeClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ datagrams
    def _next(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return self._seq

    def _us(self) -> int:
        return int(self._clock() * 1e6)

    def _send(self, data: bytes) -> None:
        try:
            self._sock.sendto(data, self.address)
        except OSError:
            self.counters["errors"] += 1

    def _receive(self, ack: int, until: float, want: P.MsgType) -> tuple[P.Message, Any] | None:
        """The first valid ``want`` message answering ``ack`` before the clock reaches ``until``."""
        sock = self._sock
        while True:
            remaining = until - self._clock()
            if remaining <= 0:
                sock.settimeout(0.0)
            else:
                sock.settimeout(remaining)
            try:
                nbytes, addr = sock.recvfrom_into(self._buf)
            except (socket.timeout, BlockingIOError):
                return None
            except OSError:
                self.counters["errors"] += 1
                return None
            if addr[:2] != self.address:
                self.counters["foreign"] += 1
                continue
            try:
                msg = P.decode(bytes(self._buf[:nbytes]))
                body = P.decode_message(msg)
            except P.ProtocolError:
                self.counters["malformed"] += 1
                continue
            if msg.type == P.MsgType.ERROR and msg.ack == ack:
                return msg, body
            if msg.type != want:
                self.counters["foreign"] += 1
                continue
            if msg.ack != ack:
                if want == P.MsgType.STATE:
                    self.counters["late"] += 1
                continue
            return msg, body

    def _request(self, make: Callable[[int], bytes], want: P.MsgType) -> tuple[P.Message, Any]:
        o = self.options
        for _ in range(max(1, o.handshake_retries)):
            seq = self._next()
            self._send(make(seq))
            got = self._receive(seq, self._clock() + o.handshake_timeout, want)
            if got is None:
                continue
            msg, body = got
            if msg.type == P.MsgType.ERROR:
                code = P.ErrorCode(body).name if body in set(int(c) for c in P.ErrorCode) else str(body)
                raise RigLinkError(f"the rig at {self.address[0]}:{self.address[1]} refused the {want.name} request: {code}")
            return msg, body
        raise RigLinkError(
            f"no answer from the rig at {self.address[0]}:{self.address[1]} within "
            f"{o.handshake_retries} x {o.handshake_timeout} s; is `swingup rig` running there?"
        )

    def connect(self, n_states: int, n_inputs: int) -> P.Hello:
        """HELLO / WELCOME: check the rig serves a plant of these dimensions."""
        period_us = int(round(self.options.period * 1e6))
        _, raw = self._request(lambda s: P.hello(s, n_states, n_inputs, period_us, time_us=self._us()), P.MsgType.WELCOME)
        body: P.Hello = P.expect(raw, P.Hello)
        if (body.n_states, body.n_inputs) != (n_states, n_inputs):
            raise RigLinkError(f"the rig serves {body.n_states} states / {body.n_inputs} inputs, the controller has {n_states} / {n_inputs}")
        self.watchdog_us = body.time_us
        return body

    def reset(self, x0: np.ndarray) -> P.StateMsg:
        """RESET the rig to ``x0``; the STATE it answers."""
        _, body = self._request(lambda s: P.reset(s, x0, time_us=self._us()), P.MsgType.STATE)
        return P.expect(body, P.StateMsg)

    def stop(self, reason: P.StopReason, *, wait: float = 0.05) -> P.StateMsg | None:
        """Send STOP (up to three times) and return the rig's answering STATE, if any."""
        for _ in range(3):
            seq = self._next()
            self._send(P.stop(seq, reason, time_us=self._us()))
            got = self._receive(seq, self._clock() + wait, P.MsgType.STATE)
            if got is not None and isinstance(got[1], P.StateMsg):
                return got[1]
        return None

    # ------------------------------------------------------------------ the loop
    def run(
        self,
        controller: TwoDofController,
        *,
        x0: object | None = None,
        t_end: float | None = None,
        state_names: tuple[str, ...] | None = None,
        input_names: tuple[str, ...] | None = None,
        criteria: ApparatusCriteria | None = None,
        track: float | None = None,
    ) -> RealtimeResult:
        """Run the controller against the rig for ``t_end`` seconds.

        Parameters
        ----------
        controller : TwoDofController
        x0 : array_like, optional
            Initial state of the rig (default: the reference's start).
        t_end : float, optional
            Run length (default: the horizon plus 2 s).
        state_names, input_names : tuple of str, optional
        criteria : ApparatusCriteria, optional
            For :attr:`RealtimeResult.success` (default :func:`rig_criteria`).
        track : float, optional
            Half-length of the track (for the metrics).

        Returns
        -------
        RealtimeResult
        """
        o = self.options
        n, m = controller.n_states, controller.n_inputs
        x0a = np.asarray(controller.x_ref[0] if x0 is None else x0, dtype=float).reshape(-1)
        if x0a.size != n:
            raise ConfigError(f"x0 has {x0a.size} entries, the controller {n} states")
        T = controller.horizon + 2.0 if t_end is None else float(t_end)
        if not T > 0:
            raise ConfigError(f"t_end must be > 0, got {T}")
        dt = o.period
        K = int(math.floor(T / dt + 1e-9)) + 1
        self.connect(n, m)
        with realtime_section(o.rt_priority) as rt_info:
            res = self._loop(controller, x0a, T, K, state_names, input_names, criteria, rt_info)
        return dataclasses.replace(res, track=track)

    def _loop(
        self,
        controller: TwoDofController,
        x0a: np.ndarray,
        T: float,
        K: int,
        state_names: tuple[str, ...] | None,
        input_names: tuple[str, ...] | None,
        criteria: ApparatusCriteria | None,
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
        u_last = np.zeros(m)
        rig_status = int(first.status)
        hold = 0
        stopped_early = False
        stop_reason = "finished"
        c = self.counters
        clock = self._clock
        sock = self._sock
        prev_wake = math.nan
        j = 0  # executed ticks
        k = 0  # grid index
        spin = o.spin
        while k < K:
            deadline = t0 + k * dt
            # -- wait for the grid time: sleep, then spin
            now = clock()
            if deadline - now > spin:
                time.sleep(deadline - now - spin)
            while clock() < deadline:
                pass
            wake = clock()
            # -- sample
            seq = self._next()
            t_s = wake - t0
            try:
                sock.sendto(P.sample(seq, time_us=int(wake * 1e6)), self.address)
            except OSError:
                c["errors"] += 1
            got = self._receive(seq, deadline + o.reply_timeout, P.MsgType.STATE)
            t_rx = clock()
            ok = got is not None and isinstance(got[1], P.StateMsg)
            if ok:
                st = got[1]  # type: ignore[index]
                if st.x.size != n:
                    c["malformed"] += 1
                    ok = False
                else:
                    x_last = st.x
                    rig_status = int(st.status)
            if ok:
                hold = 0
                u = controller(t_s, x_last)
                u_last = u
            else:
                c["missed"] += 1
                hold += 1
                c["holds"] += 1
                c["max_hold"] = max(c["max_hold"], hold)
                u = u_last
            if hold > o.hold_limit:
                stopped_early = True
                stop_reason = f"no fresh state for {hold} periods (hold limit {o.hold_limit} = {o.hold_limit * dt * 1e3:g} ms): safe stop"
                ans = self.stop(P.StopReason.LINK_LOST)
                if ans is not None:
                    rig_status = int(ans.status)
                # record the stop tick
                ts[j], xs[j], us[j] = t_s, x_last, 0.0
                fresh[j], status[j], lateness[j] = False, rig_status, wake - deadline
                period[j] = wake - prev_wake
                j += 1
                break
            try:
                sock.sendto(P.command(self._next(), u, time_us=int(clock() * 1e6)), self.address)
            except OSError:
                c["errors"] += 1
            t_tx = clock()
            if ok and not (rig_status & P.Status.RUNNING) and (rig_status & P.Status.STOPPED):
                stopped_early = True
                stop_reason = "the rig stopped the drive (" + ", ".join(
                    f.name or "" for f in P.Status if f & rig_status and f.name
                ) + ")"
            ts[j], xs[j], us[j] = t_s, x_last, u
            fresh[j], status[j] = ok, rig_status
            lateness[j] = wake - deadline
            period[j] = wake - prev_wake
            if ok:
                rtt[j] = t_rx - wake
                compute[j] = t_tx - t_rx
            prev_wake = wake
            j += 1
            c["ticks"] += 1
            if stopped_early:
                break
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
                hold += skipped
                c["max_hold"] = max(c["max_hold"], hold)
                if hold > o.hold_limit and nxt < K:
                    stopped_early = True
                    stop_reason = (
                        f"the loop fell {skipped} periods behind: no fresh state for {hold} periods "
                        f"(hold limit {o.hold_limit} = {o.hold_limit * dt * 1e3:g} ms): safe stop"
                    )
                    ans = self.stop(P.StopReason.LINK_LOST)
                    if ans is not None:
                        rig_status = int(ans.status)
                    if j < K:  # record the stop
                        ts[j], xs[j], us[j] = end - t0, x_last, 0.0
                        fresh[j], status[j], lateness[j] = False, rig_status, end - (t0 + k * dt)
                        period[j] = end - prev_wake
                        j += 1
                    break
            k = nxt
        if not stopped_early:
            ans = self.stop(P.StopReason.FINISHED)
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
            stopped_early=stopped_early,
            stop_reason=stop_reason,
            options=o,
            state_names=tuple(state_names) if state_names else tuple(f"x{i + 1}" for i in range(n)),
            input_names=tuple(input_names) if input_names else tuple(f"u{i + 1}" for i in range(m)),
            angle_mask=np.asarray(controller.angle_mask, dtype=bool),
            criteria=criteria or rig_criteria(),
            t_end=T,
            rig_info={
                "address": f"{self.address[0]}:{self.address[1]}",
                "watchdog_ms": self.watchdog_us / 1e3,
                "final_status": rig_status,
                "final_status_flags": [f.name for f in P.Status if f & rig_status and f.name],
                **rt_info,
            },
        )


def rig_criteria() -> ApparatusCriteria:
    """When a rig run counts as a swing-up: those of the apparatus simulation, "upright and balancing".

    Over the last 0.5 s every angle within 0.05 rad of the end state, the cart within 5 cm, the rates
    within 0.5 (see :meth:`RealtimeResult.window_error`); the cart never at an end stop.
    """
    return ApparatusCriteria()


def run_realtime(
    controller: TwoDofController,
    address: tuple[str, int],
    *,
    x0: object | None = None,
    t_end: float | None = None,
    options: LoopOptions | None = None,
    state_names: tuple[str, ...] | None = None,
    input_names: tuple[str, ...] | None = None,
    criteria: ApparatusCriteria | None = None,
    track: float | None = None,
) -> RealtimeResult:
    """Connect to the rig at ``address`` and run the controller (see :meth:`RealtimeClient.run`).

    Examples
    --------
    >>> from swingup.design import design
    >>> from swingup.rig import RigServer, run_realtime
    >>> d = design("paper")
    >>> with RigServer(d.system) as srv:
    ...     _ = srv.start()
    ...     res = run_realtime(d.controller(), srv.address, t_end=0.05)
    >>> res.counters["ticks"] > 0
    True
    """
    with RealtimeClient(address, options=options) as client:
        return client.run(
            controller, x0=x0, t_end=t_end, state_names=state_names, input_names=input_names, criteria=criteria, track=track
        )

