"""A simulated apparatus served over UDP: the plant integrated in wall-clock time.

:class:`RigServer` answers the protocol of :mod:`swingup.rig.protocol` on a UDP socket (loopback by
default; another address only with a shared key) like the drive electronics of a real rig would.
Its logic is two methods that take the time as an argument, so that it runs the same under the wall
clock and under a simulated one: :meth:`RigServer.handle` (one datagram) and :meth:`RigServer.tick`
(the periodic duties: the watchdog and the end of a silent session); :meth:`RigServer.serve` is
the socket loop that calls them at every wake-up, whatever arrived. Between two events the plant
runs on: each accepted request first advances the plant from its last time to the event's time
under the command held since the last COMMAND (zero-order hold), with classical RK4 steps of at most
``max_step``. The plant is the project's model
(:attr:`System.casadi_f`) and the apparatus around it is :class:`ApparatusModel`:

* **drive** and **encoders**: those of :mod:`swingup.simulation.apparatus` (a :class:`Drive`
  member's right-hand side, the plant's :class:`EncoderModel`, :class:`Sensors`; default the
  paper's rig: speed loop with ``tau = 10 ms``, 2048 counts per
  revolution on every joint, 10 um per count on the cart, backward-difference rates). With the speed
  loop the commanded acceleration ``u`` is integrated to the speed set-point ``vsp`` and the cart
  follows it through ``1 / (tau s + 1)``; joint encoders read the angle relative to the link below.
  The encoders are read at every integration step (at most ``max_step`` apart); a rate is the
  backward difference of its position over ``derivative_window`` (1 ms): ``(q(t) - q(t - w')) / w'``
  with ``q(t - w')`` the reading of the last step at or before ``t - w``, so the estimate does not
  depend on when the controller asks. ``velocity = "filtered"`` passes that difference through
  ``Sensors.filter_tc`` at the sample times; ``"exact"`` gives the true rates; noise is added before
  the quantiser; ``Sensors.delay`` is not simulated (the network is the delay). A design on the
  speed-loop model (state ``vsp``) gets the rig's set-point as its last state.
* **end stops**: with ``track`` given, the cart stops dead at ``|x| = track`` (``TRACK_LIMIT``).
* **stop**: after STOP, or when no valid COMMAND arrived within ``watchdog`` seconds, the drive brings
  the cart to rest with at most ``stop_deceleration`` and ignores COMMANDs until the next RESET. The
  watchdog runs on the clock alone: a COMMAND that is not finite, of the wrong size or beyond
  ``u_limit`` counts as no command, and no other traffic delays the stop. The braking and the free
  swing of the pendulum are integrated for ``settle_time`` seconds after the stop (10 s, in one
  compiled call however long the rig was idle); from then on the plant is **held** where it is, at
  rest (every rate and the drive's speed zero), until the next RESET: an idle rig costs nothing, and
  a SAMPLE after a day idle is answered at once, in bounded memory.
* **session**: the first HELLO binds the rig to its sender (a random nonce in WELCOME that every
  later datagram of the session carries, strictly increasing sequence numbers) until STOP or
  ``session_timeout`` seconds of silence; see ``docs/protocol.md``. On a keyed link a HELLO must be
  fresh: its ``client_nonce`` not seen in the last ``2 * HELLO_WINDOW`` seconds (at most
  :data:`MAX_HELLO_NONCES` remembered) and its wall-clock time within ``HELLO_WINDOW`` of the rig's;
  a replayed HELLO is dropped (``replayed``), one of another time answered ``ERROR STALE``.

The server never raises on a bad datagram: it counts it in :class:`RigStats` and drops it.
"""

from __future__ import annotations

import logging
import math
import secrets
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import casadi as ca
import numpy as np

from .._util.checks import positive_finite
from ..codegen.steploop import StepLoop
from ..errors import ConfigError, ShapeError
from ..models.actuator import base_model, is_speed_loop_model
from ..models.integrators import rk4_step
from ..models.system import System
from ..simulation.apparatus import Drive, EncoderModel, Sensors
from ..simulation.apparatus.drives.speed_loop import SpeedLoop
from ..simulation.apparatus.estimators.backward import Backward
from ..simulation.apparatus.estimators.exact import Exact
from ..simulation.apparatus.estimators.filtered import Filtered
from . import protocol as P

logger = logging.getLogger(__name__)

SERVICE_WINDOW = 10_000
"""SAMPLE service times kept for the percentiles of :meth:`RigStats.as_dict` (the most recent ones)."""

MAX_HELLO_NONCES = 4096
"""Keyed HELLOs a rig remembers (each for ``2 * HELLO_WINDOW`` seconds); with that many live, a new
HELLO is refused rather than one forgotten early (only holders of the key can send them)."""


@dataclass(frozen=True)
class ApparatusModel:
    """The simulated apparatus around the plant model (see the module description).

    Parameters
    ----------
    drive : Drive
        Default: the paper's speed loop, ``tau = 10 ms``.
    sensors : Sensors
        Default: :meth:`Sensors.paper_rig` (2048 counts/rev, 10 um/count, backward differences).
    track : float, optional
        Half-length of the track: hard end stops at ``|x| = track``.
    max_step : float
        Largest RK4 step of the plant integration (s).
    stop_deceleration : float
        Deceleration of the cart after a stop (m/s^2).
    watchdog : float
        The drive stops itself when no valid COMMAND arrived for this long (s).
    derivative_window : float
        Baseline of the backward-difference rates (s).
    seed : int
        Seed of the measurement noise.
    u_limit : float
        Largest ``|u|`` the drive accepts (m/s^2); a COMMAND beyond it counts as no command.
    settle_time : float
        Seconds after a stop the braking and the free swing are integrated; then the plant is held
        at rest where it is until the next RESET.
    """

    drive: Drive = field(default_factory=lambda: Drive.speed_loop(0.01))
    sensors: Sensors = field(default_factory=Sensors.paper_rig)
    track: float | None = None
    max_step: float = 2.5e-4
    stop_deceleration: float = 10.0
    watchdog: float = 0.05
    derivative_window: float = 1e-3
    seed: int = 0
    u_limit: float = 100.0
    settle_time: float = 10.0

    def __post_init__(self) -> None:
        for name in ("max_step", "stop_deceleration", "watchdog", "derivative_window", "u_limit", "settle_time"):
            object.__setattr__(self, name, positive_finite(getattr(self, name), name))
        if self.track is not None:
            object.__setattr__(self, "track", positive_finite(self.track, "track"))
        if not isinstance(self.sensors.estimator, FIRMWARE_ESTIMATORS):
            served = ", ".join(c.name for c in FIRMWARE_ESTIMATORS)
            raise ConfigError(
                f"the simulated rig serves the rates as a real rig's firmware would: velocity must be one of "
                f"{served}, got {self.sensors.velocity!r} (a model-based estimator belongs in the "
                "controller, on the measured positions)"
            )

    @classmethod
    def ideal(cls, **kw: Any) -> ApparatusModel:
        """The design model: ideal acceleration drive, exact sensors."""
        return cls(drive=Drive.ideal(), sensors=Sensors(), **kw)


@dataclass(frozen=True)
class FaultPlan:
    """Faults the server injects, for testing the controller's fault handling.

    Parameters
    ----------
    drop_replies : tuple of float, optional
        ``(start, stop)`` in seconds after RESET: SAMPLE requests in this window get no answer.
    corrupt_every : int
        Before every ``corrupt_every``-th STATE, send a corrupted copy (bad checksum) and a truncated
        datagram (0: never).
    """

    drop_replies: tuple[float, float] | None = None
    corrupt_every: int = 0

    def __post_init__(self) -> None:
        k = self.corrupt_every
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ConfigError(f"corrupt_every must be a whole number >= 0 (0: never), got {k!r}")
        if self.drop_replies is not None:
            try:
                a, b = (float(v) for v in self.drop_replies)
            except (TypeError, ValueError):
                raise ConfigError(f"drop_replies must be (start, stop) in seconds, got {self.drop_replies!r}") from None
            if not (math.isfinite(a) and a >= 0 and b > a):
                raise ConfigError(f"drop_replies must be (start, stop) with 0 <= start < stop (s), got {self.drop_replies!r}")
            object.__setattr__(self, "drop_replies", (a, b))


@dataclass
class RigStats:
    """Counters of a server.

    ``received`` datagrams are ``malformed`` (any framing or payload defect), ``unauthenticated``
    (MAC missing, unexpected or wrong), ``version_mismatch``, ``foreign`` (not from the session's
    peer), ``refused`` (a HELLO while another session is live), ``bad_nonce`` or ``replayed`` (a
    sequence number not above the last accepted one), or accepted; of the accepted COMMANDs,
    ``rejected_commands`` were not finite, of the wrong size or beyond the drive's ``u_limit`` (no
    command), the others are ``commands``.
    """

    received: int = 0
    sent: int = 0
    malformed: int = 0
    unauthenticated: int = 0
    version_mismatch: int = 0
    foreign: int = 0
    refused: int = 0
    bad_nonce: int = 0
    replayed: int = 0
    rejected_commands: int = 0
    dropped: int = 0
    corrupted_sent: int = 0
    commands: int = 0
    samples: int = 0
    sessions: int = 0
    sessions_expired: int = 0
    watchdog_stops: int = 0
    last_error: str = ""
    service: deque[float] = field(default_factory=lambda: deque(maxlen=SERVICE_WINDOW), repr=False)
    """Seconds from the receipt of a SAMPLE to its STATE sent, the last :data:`SERVICE_WINDOW` ones."""
    service_count: int = 0
    service_max: float = 0.0

    def add_service(self, seconds: float) -> None:
        """Record the service time of one SAMPLE (memory stays bounded)."""
        self.service.append(seconds)
        self.service_count += 1
        self.service_max = max(self.service_max, seconds)

    def as_dict(self) -> dict[str, object]:
        """A JSON-friendly copy, with the SAMPLE service time in microseconds: p50 / p99 of the last
        :data:`SERVICE_WINDOW`, max and count of all."""
        skip = ("service", "service_count", "service_max")
        out: dict[str, object] = {k: v for k, v in self.__dict__.items() if k not in skip}
        if self.service:
            v = np.asarray(self.service) * 1e6
            out["service_us"] = {
                "p50": float(np.percentile(v, 50)),
                "p99": float(np.percentile(v, 99)),
                "max": self.service_max * 1e6,
                "n": self.service_count,
            }
        return out


FIRMWARE_ESTIMATORS = (Exact, Backward, Filtered)
"""The estimators the simulated rig serves (a real rig's firmware: the true rates, backward or filtered
differences over :attr:`ApparatusModel.derivative_window`)."""

_BRAKE_TC = 5e-3
"""Time constant (s) of the braking after a stop: the command is ``-v / _BRAKE_TC``, limited to the
stop deceleration, with ``v`` the drive's speed (set-point or cart speed) at the start of each step."""


def _rk4_step(plant: System, drive: Drive, speed: int) -> ca.Function:
    """One RK4 step ``[x, drive states] -> [x, drive states]_next`` of the plant under the drive
    (:meth:`Drive.rhs`, its parameters as constants), under the held command ``u`` or, with
    ``brake = 1``, the braking command from the speed ``X[speed]`` (at most ``decel``), held over the step."""
    n, m, q = plant.n_states, plant.n_inputs, int(plant.p_sym.numel())
    nd = len(drive.memory)
    X = ca.SX.sym("X", n + nd)
    u = ca.SX.sym("u", m)
    p = ca.SX.sym("p", q)
    h = ca.SX.sym("h")
    brake = ca.SX.sym("brake")
    decel = ca.SX.sym("decel")
    u_brake = ca.fmin(ca.fmax(-X[speed] / _BRAKE_TC, -decel), decel)
    held = ca.vertcat(ca.if_else(brake > 0, u_brake, u[0]), *[u[k] for k in range(1, m)])  # the rig drives the first input
    params = drive.parameters()
    rate = plant.inputs[0].accelerates

    def rhs(Xk: ca.SX) -> ca.SX:
        a, m_dot = drive.rhs(Xk[plant.state_index(rate)] if rate is not None else None, Xk[n:], held, params)
        return ca.vertcat(plant.casadi_f(Xk[:n], a, p), m_dot)

    values = "_".join(f"{v:g}" for v in params.values())
    name = f"rig_rk4b{speed}_{plant.structure_key}_{drive.structure_key()}_{values}".replace(".", "p").replace("-", "m").replace("+", "")
    return ca.Function(name, [X, u, p, h, brake, decel], [rk4_step(lambda c, Xk: rhs(Xk), X, h)])


class RigPlant:
    """The plant and apparatus integrated in (wall-clock) time; used by :class:`RigServer`.

    Parameters
    ----------
    system : System
        The plant model.
    apparatus : ApparatusModel
    params : array_like, optional
        Plant parameters (default: the system's nominal values).
    """

    def __init__(self, system: System, apparatus: ApparatusModel | None = None, params: object | None = None) -> None:
        self.system = system
        self.apparatus = apparatus or ApparatusModel()
        plant = base_model(system)
        self.plant = plant
        self.augmented = is_speed_loop_model(system)
        self.n, self.m = system.n_states, system.n_inputs
        self.nb = plant.n_states
        rate = plant.inputs[0].accelerates if self.m == 1 else None
        if self.m != 1 or rate is None:
            raise ShapeError(f"the rig drives plants with one input that accelerates a rate state (the cart's); got {system.name!r}")
        self._rate_index = plant.state_index(rate)
        self._stops = [(i, plant.rate_index(i)) for i in plant.states_of_kind("position")]  # the track bounds the cart's x
        drive = self.apparatus.drive
        if self.augmented:  # the model holds the speed loop: the rig's drive is its own
            lim = {k: getattr(drive, k, None) for k in ("v_max", "a_max")}
            drive = SpeedLoop(tau=float(system.params["tau"]), **lim)
        self.drive = drive
        self.nd = len(drive.memory)
        if self.augmented and self.nd != self.n - self.nb:
            raise ShapeError(f"the speed-loop model {system.name!r} needs a drive with its set-point")
        pv = np.asarray(plant.param_values if params is None else params, dtype=float).reshape(-1)
        if pv.size != int(plant.p_sym.numel()):
            raise ShapeError(f"params must have {int(plant.p_sym.numel())} entries, got {pv.size}")
        self._p = pv
        fun = _rk4_step(plant, drive, self.nb if self.nd else self._rate_index)  # the speed the command integrates to
        self._loop = plant.kernel(fun.name(), lambda: StepLoop(fun))
        sens = self.apparatus.sensors
        self.encoders = EncoderModel(plant)
        self._pos = list(self.encoders.positions)
        self._vel = list(self.encoders.rates)
        nq = self.encoders.n
        self._res = self.encoders.resolutions(sens)
        self._sd = self.encoders.noise_std(sens)
        self._rng = np.random.default_rng(self.apparatus.seed)
        self.X = np.zeros(self.nb + self.nd)
        self.u = np.zeros(self.m)
        self.t = 0.0
        self.started = False
        self.running = False
        self.status = P.Status.STOPPED
        self._hist: deque[tuple[float, np.ndarray]] = deque()
        self._vest = np.zeros(nq)
        self._t_meas = 0.0
        self._t_stop = 0.0
        self.held = False
        """Whether the plant is held at rest (``settle_time`` after a stop)."""

    @property
    def x(self) -> np.ndarray:
        """The true plant state (with ``vsp`` for a speed-loop design)."""
        return self.X[: self.n].copy()

    def reset(self, x0: np.ndarray, t: float) -> None:
        """Put the plant in ``x0`` at time ``t`` (speed set-point = cart speed unless given) and start."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.n:
            raise ShapeError(f"RESET with {x0.size} states, the plant has {self.n}")
        self.X = np.zeros(self.nb + self.nd)
        self.X[: self.nb] = x0[: self.nb]
        self.X[self.nb :] = x0[self.nb :] if self.augmented else self.drive.initial_memory(x0, self._rate_index)
        self.u = np.zeros(self.m)
        self.t = t
        self.started = True
        self.running = True
        self.held = False
        self.status = P.Status.RUNNING
        self._hist.clear()
        self._hist.append((t, self._encoders(self.X[None, :])[0]))
        self._vest = np.zeros(len(self._pos))
        self._t_meas = t

    def command(self, u: np.ndarray) -> None:
        """Apply the command ``u`` from now on (ignored when stopped)."""
        if self.running:
            self.u = np.asarray(u, dtype=float).reshape(-1)

    def stop(self, watchdog: bool = False) -> None:
        """Bring the drive to rest (after STOP or the watchdog); the command is 0 from now on."""
        if self.running:
            self.running = False
            self._t_stop = self.t
            self.u = np.zeros(self.m)
            self.status = (self.status & ~P.Status.RUNNING) | P.Status.STOPPED
            if watchdog:
                self.status |= P.Status.WATCHDOG

    def _encoders(self, states: np.ndarray) -> np.ndarray:
        """Encoder readings of the rows of ``states`` (the apparatus's encoders, :class:`EncoderModel`)."""
        rows = states[:, : self.nb]
        noise = self._rng.standard_normal((rows.shape[0], self.encoders.n)) * self._sd if self._sd.any() else None
        return self.encoders.read(rows, self._res, noise)

    def advance(self, t: float) -> None:
        """Integrate from the plant's time to ``t`` under the held command (braking after a stop, for
        at most ``settle_time``; then the plant is held at rest), reading the encoders each step
        (nothing before the first :meth:`reset`, which gives the plant its time)."""
        if t <= self.t or not self.started:
            return
        if not self.running:
            until = self._t_stop + self.apparatus.settle_time
            if self.t < until:
                self._integrate(min(t, until))
            if t > self.t:
                self._hold(t)
            return
        self._integrate(t)

    def _integrate(self, t: float) -> None:
        """RK4 steps of at most ``max_step`` to ``t`` in one compiled call; only the steps the rates
        need are recorded and read by the encoders (memory bounded by the derivative window)."""
        span = t - self.t
        a = self.apparatus
        h_max = a.max_step
        steps = max(1, int(math.ceil(span / h_max - 1e-9)))
        h = span / steps
        args = [self.u, self._p, np.array([h]), np.array([0.0 if self.running else 1.0]), np.array([a.stop_deceleration])]
        tail = min(steps, int(math.ceil((2.0 * a.derivative_window + 2.0 * h_max) / h)) + 2)
        if steps > tail:
            self.X, _, _ = self._loop(self.X, args, steps - tail, record=False)
        self.X, recorded, _ = self._loop(self.X, args, tail, record=True)
        states = recorded if recorded is not None else self.X[None, :].copy()
        self._end_stops()
        states[-1] = self.X
        enc = self._encoders(states)
        t_first = self.t + h * (steps - tail)
        self._remember([t_first + h * (i + 1) for i in range(tail)], enc, t)

    def _hold(self, t: float) -> None:
        """``settle_time`` after a stop: the plant stays where it is, at rest, until the next RESET."""
        if not self.held:
            self.X[self._vel] = 0.0
            self.X[self.nb :] = 0.0  # the drive at rest too
            self.held = True
        self._remember([t], self._encoders(self.X[None, :]), t)

    def _remember(self, times: Sequence[float], enc: np.ndarray, t: float) -> None:
        """Append encoder readings to the history, now at ``t``; keep what the rates need."""
        hist = self._hist
        for tk, ek in zip(times, enc, strict=True):
            hist.append((tk, ek))
        self.t = t
        keep = t - 2.0 * self.apparatus.derivative_window - 2.0 * self.apparatus.max_step
        while len(hist) > 2 and hist[1][0] <= keep:
            hist.popleft()

    def _end_stops(self) -> None:
        tr = self.apparatus.track
        if tr is None:
            return
        for xi, vi in self._stops:
            if abs(self.X[xi]) < tr:
                continue
            self.X[xi] = math.copysign(tr, self.X[xi])
            if vi is not None:
                self.X[vi] = 0.0
            self.X[self.nb :] = 0.0
            self.status |= P.Status.TRACK_LIMIT

    def measure(self, t: float) -> np.ndarray:
        """What the sensors give at ``t``: encoder positions and estimated rates (see the module notes);
        the zero state before the first :meth:`reset`."""
        self.advance(t)
        y = self.X[: self.n].copy()
        if not self.started:
            return y
        t_now, pos = self._hist[-1]
        y[self._pos] = pos
        est = self.apparatus.sensors.estimator
        if isinstance(est, Exact):
            return y
        target = t_now - self.apparatus.derivative_window
        t_old, old = self._hist[0]
        for tk, pk in reversed(self._hist):
            if tk <= target + 1e-12:
                t_old, old = tk, pk
                break
        span = t_now - t_old
        diff = (pos - old) / span if span > 0 else np.zeros_like(pos)
        if isinstance(est, Filtered):
            alpha = math.exp(-max(t - self._t_meas, 0.0) / est.filter_tc)
            diff = alpha * self._vest + (1.0 - alpha) * diff
            self._vest = diff
        self._t_meas = t
        y[self._vel] = diff
        return y


def check_session_timeout(session_timeout: float, watchdog: float) -> float:
    """``session_timeout`` if it is finite and longer than the ``watchdog`` (a silent controller's
    drive stops before its session ends), else :class:`ConfigError`."""
    t = positive_finite(session_timeout, "session_timeout")
    if t <= watchdog:
        raise ConfigError(f"session_timeout ({t:g} s) must exceed the watchdog ({watchdog:g} s): a silent controller's drive stops first")
    return t


class Transport(Protocol):
    """What :class:`RigServer` needs of its socket: ``sendto`` (and, for :meth:`RigServer.serve`,
    ``recvfrom_into`` with a timeout raising :class:`socket.timeout`)."""

    def sendto(self, data: bytes, address: Any) -> int: ...


@dataclass
class _Session:
    peer: tuple[str, int] | None = None
    """The live session's peer; ``None``: no session is live."""
    nonce: int = 0
    last_seq: int = 0
    """Highest sequence number accepted from the peer."""
    last_heard: float = 0.0
    reset_time: float = 0.0
    last_command: float = 0.0
    replies: int = 0


class RigServer:
    """The simulated apparatus behind a UDP socket.

    Parameters
    ----------
    system : System
        The plant model (its state order is the protocol's state order).
    host, port : str, int
        Address to bind (port 0: any free port; see :attr:`address`). A host that is not a loopback
        address (``0.0.0.0``, a LAN address) needs ``key``.
    apparatus : ApparatusModel, optional
    faults : FaultPlan, optional
    params : array_like, optional
        Plant parameters (default nominal).
    record : bool
        Keep the true state at every SAMPLE in :attr:`trace` (time, true state, measured state, command).
    clock : callable
        Monotonic clock in seconds (:meth:`serve` and the SAMPLE service times read it).
    key : bytes, optional
        Shared key of an authenticated link (:func:`~swingup.rig.protocol.read_key_file`): every
        datagram must then carry its HMAC.
    session_timeout : float
        A session ends after this many seconds without an accepted datagram from its peer (> the
        watchdog).
    wall_clock : callable
        The wall clock in seconds since 1970 (:func:`time.time`), against which a keyed HELLO's time
        is checked.
    transport : object, optional
        Send replies through this object's ``sendto`` instead of binding a UDP socket (no ``host`` or
        ``port`` then): the server driven by :meth:`handle` and :meth:`tick` alone, e.g. in
        simulated time.

    Examples
    --------
    >>> from swingup.models import paper_pendulum
    >>> srv = RigServer(paper_pendulum())
    >>> srv.address[0]
    '127.0.0.1'
    >>> srv.close()
    """

    def __init__(
        self,
        system: System,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        apparatus: ApparatusModel | None = None,
        faults: FaultPlan | None = None,
        params: object | None = None,
        record: bool = True,
        clock: Callable[[], float] = time.perf_counter,
        key: bytes | None = None,
        session_timeout: float = 1.0,
        transport: Transport | None = None,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.system = system
        self.plant = RigPlant(system, apparatus, params)
        self.apparatus = self.plant.apparatus
        self.faults = faults or FaultPlan()
        self.stats = RigStats()
        self.record = record
        self.trace: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self.session_timeout = check_session_timeout(session_timeout, self.apparatus.watchdog)
        if key is not None and len(key) < P.MIN_KEY_BYTES:
            raise ConfigError(f"the shared key has {len(key)} bytes, at least {P.MIN_KEY_BYTES} are needed")
        self._key = key
        self._clock = clock
        self._wall = wall_clock
        self._hellos: dict[int, float] = {}  # client nonce of a keyed HELLO -> wall time it is forgotten
        if transport is None:
            transport = self._bind(host, P.check_port(port, allow_any=True), key)
        self._sock: Any = transport
        self._seq = 0
        self._session = _Session()
        self._ended: tuple[tuple[str, int], int] | None = None  # (peer, nonce) of the session that ended last
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._finished = threading.Event()

    @staticmethod
    def _bind(host: str, port: int, key: bytes | None) -> socket.socket:
        ip = P.check_bind_host(host, key)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((ip, port))
        except OSError as exc:
            sock.close()
            raise ConfigError(f"cannot bind the rig to {host}:{port}: {exc.strerror or exc}") from None
        sock.settimeout(0.002)
        return sock

    # ------------------------------------------------------------------ lifecycle
    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)``."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def peer(self) -> tuple[str, int] | None:
        """The peer of the live session, if any."""
        return self._session.peer

    def start(self, *, once: bool = False) -> threading.Thread:
        """Serve in a daemon thread (see :meth:`serve`)."""
        self._thread = threading.Thread(target=self.serve, kwargs={"once": once}, name="swingup-rig", daemon=True)
        self._thread.start()
        return self._thread

    def shutdown(self) -> None:
        """Ask :meth:`serve` to return and wait for the serving thread."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def close(self) -> None:
        """Shut down and close the socket."""
        self.shutdown()
        close = getattr(self._sock, "close", None)
        if close is not None:
            close()

    def __enter__(self) -> RigServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wait_finished(self, timeout: float | None = None) -> bool:
        """Wait until a session ended (STOP or silence); whether one did."""
        return self._finished.wait(timeout)

    # ------------------------------------------------------------------ serving
    def serve(self, *, once: bool = False, duration: float | None = None) -> RigStats:
        """Answer datagrams until :meth:`shutdown` (or the end of the first session with ``once``, or
        ``duration`` s on the clock, checked at every wake-up whatever the traffic).

        Every wake-up (a datagram, or the socket's 2 ms timeout) runs :meth:`tick` on the clock:
        the watchdog and the session timeout never wait for traffic.

        Returns
        -------
        RigStats
        """
        t_end = None if duration is None else self._clock() + positive_finite(duration, "duration")
        buf = bytearray(P.MAX_DATAGRAM + 1)
        while not self._stop.is_set():
            try:
                nbytes, addr = self._sock.recvfrom_into(buf)
            except (TimeoutError, BlockingIOError):
                nbytes, addr = -1, None
            except OSError:
                break
            now = self._clock()
            if nbytes < 0:
                self.tick(now)
            else:
                try:
                    self.handle(bytes(buf[:nbytes]), addr, now)
                except Exception as exc:  # a server must survive any datagram; handle() raises on none known
                    logger.exception("rig: datagram from %s not handled", addr)
                    self.stats.last_error = f"{type(exc).__name__}: {exc}"
            if once and self._finished.is_set():
                break
            if t_end is not None and now >= t_end:
                break
        return self.stats

    def tick(self, now: float) -> None:
        """The periodic duties at time ``now``: the watchdog (the drive stops at exactly
        ``watchdog`` seconds after the last valid COMMAND, in the plant's time) and the end of a
        session whose peer has been silent for ``session_timeout``."""
        s = self._session
        plant = self.plant
        if plant.running:
            deadline = s.last_command + self.apparatus.watchdog
            if now >= deadline:
                plant.advance(deadline)
                plant.stop(watchdog=True)
                self.stats.watchdog_stops += 1
        if s.peer is not None and now - s.last_heard > self.session_timeout:
            plant.advance(now)
            plant.stop()
            self.stats.sessions_expired += 1
            self._end_session()

    def handle(self, data: bytes, addr: tuple[str, int], now: float) -> None:
        """Take one datagram from ``addr`` received at ``now``: first :meth:`tick`, then check it
        and act on it (replies go out through the socket or transport). Never raises on a bad
        datagram: it is counted in :attr:`stats` and dropped."""
        self.tick(now)
        st = self.stats
        st.received += 1
        try:
            msg = P.decode(data, self._key)
        except P.VersionError as exc:
            st.version_mismatch += 1
            st.last_error = str(exc)
            reply = P.version_reply(data)
            if reply is not None:
                self._send(reply, addr)
            return
        except P.AuthError as exc:
            st.unauthenticated += 1
            st.last_error = str(exc)
            if exc.mtype == P.MsgType.HELLO:  # say why, unsigned: the sender has not the key
                self._send(P.error(self._next_seq(), exc.seq, P.ErrorCode.AUTH, time_us=self._us(now)), addr)
            return
        except P.ProtocolError as exc:
            st.malformed += 1
            st.last_error = str(exc)
            return
        try:
            self._dispatch(msg, addr, now)
        except P.ProtocolError as exc:
            st.malformed += 1
            st.last_error = str(exc)

    # ------------------------------------------------------------------ internals
    def _send(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            self._sock.sendto(data, addr)
            self.stats.sent += 1
        except OSError as exc:  # pragma: no cover - loopback send failures are transient
            self.stats.last_error = str(exc)

    def _next_seq(self) -> int:
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        return self._seq

    def _us(self, now: float) -> int:
        return int(now * 1e6)

    def _error(self, ack: int, code: P.ErrorCode, addr: tuple[str, int], now: float, nonce: int = 0) -> None:
        self._send(P.error(self._next_seq(), ack, code, nonce=nonce, time_us=self._us(now), key=self._key), addr)

    def _end_session(self) -> None:
        s = self._session
        if s.peer is not None:
            self._ended = (s.peer, s.nonce)
        self._session = _Session()
        self._finished.set()

    def _reply_state(self, ack: int, addr: tuple[str, int], now: float, y: np.ndarray, nonce: int) -> None:
        s = self._session
        s.replies += 1
        plant = self.plant
        data = P.state(self._next_seq(), ack, int(plant.status), y, plant.u, nonce=nonce, time_us=self._us(now), key=self._key)
        k = self.faults.corrupt_every
        if k and s.replies % k == 0:
            bad = bytearray(data)
            bad[P.HEADER.size] ^= 0x5A
            self._send(bytes(bad), addr)
            self._send(data[: len(data) // 2], addr)
            self.stats.corrupted_sent += 2
        self._send(data, addr)

    def _dispatch(self, msg: P.Message, addr: tuple[str, int], now: float) -> None:
        if msg.type in (P.MsgType.WELCOME, P.MsgType.STATE, P.MsgType.ERROR):
            raise P.ProtocolError(f"{msg.type.name} is not a message a rig accepts")
        if msg.type == P.MsgType.HELLO:
            self._hello(msg, addr, now)
            return
        s = self._session
        plant = self.plant
        if addr != s.peer:
            if msg.type == P.MsgType.STOP and self._ended is not None and addr == self._ended[0]:
                P.decode_message(msg)  # the peer of the session that just ended repeats its STOP
                self._reply_state(msg.seq, addr, now, plant.measure(now), self._ended[1])
                return
            self.stats.foreign += 1
            self._error(msg.seq, P.ErrorCode.NOT_READY, addr, now)
            return
        if msg.type == P.MsgType.STOP:  # from the peer, whatever its nonce or sequence number: stopping is safe
            P.decode_message(msg)
            plant.advance(now)
            plant.stop()
            self._reply_state(msg.seq, addr, now, plant.measure(now), s.nonce)
            self._end_session()
            return
        if msg.nonce != s.nonce:
            self.stats.bad_nonce += 1
            self.stats.last_error = f"{msg.type.name} with a nonce not of this session"
            return
        if msg.seq <= s.last_seq:
            self.stats.replayed += 1
            self.stats.last_error = f"{msg.type.name} seq {msg.seq} not above {s.last_seq} (replayed or reordered)"
            return
        s.last_seq = msg.seq
        s.last_heard = now
        if msg.type == P.MsgType.RESET:
            x0 = P.expect(P.decode_message(msg), np.ndarray)
            if x0.size != plant.n:
                self._error(msg.seq, P.ErrorCode.DIMENSION, addr, now, s.nonce)
                return
            plant.reset(x0, now)
            s.reset_time = now
            s.last_command = now
            self.trace.clear()
            self._reply_state(msg.seq, addr, now, plant.measure(now), s.nonce)
        elif msg.type == P.MsgType.SAMPLE:
            P.decode_message(msg)
            self.stats.samples += 1
            y = plant.measure(now)
            if self.record:
                self.trace.append((now - s.reset_time, plant.x, y, plant.u.copy()))
            win = self.faults.drop_replies
            if win is not None and win[0] <= now - s.reset_time < win[1]:
                self.stats.dropped += 1
                return
            self._reply_state(msg.seq, addr, now, y, s.nonce)
            self.stats.add_service(self._clock() - now)
        else:  # COMMAND
            self._command(msg, now)

    def _fresh(self, h: P.Hello, msg: P.Message, addr: tuple[str, int], now: float) -> bool:
        """On a keyed link: whether a HELLO is fresh (remembered from now on); a replay is dropped, a
        HELLO without freshness or of another time answered ERROR STALE."""
        st = self.stats
        wall = self._wall()
        if not h.fresh:
            st.refused += 1
            st.last_error = "keyed HELLO without a client nonce and wall-clock time"
            self._error(msg.seq, P.ErrorCode.STALE, addr, now)
            return False
        for nonce in [n for n, until in self._hellos.items() if until <= wall]:
            del self._hellos[nonce]
        if h.client_nonce in self._hellos:
            st.replayed += 1
            st.last_error = f"HELLO from {addr[0]}:{addr[1]} replays the client nonce of an earlier one"
            return False
        skew = h.wall_us * 1e-6 - wall
        if abs(skew) > P.HELLO_WINDOW:
            st.refused += 1
            st.last_error = f"HELLO from {addr[0]}:{addr[1]} dated {skew:+.1f} s from the rig's clock (window {P.HELLO_WINDOW:g} s)"
            self._error(msg.seq, P.ErrorCode.STALE, addr, now)
            return False
        if len(self._hellos) >= MAX_HELLO_NONCES:
            st.refused += 1
            st.last_error = f"{MAX_HELLO_NONCES} HELLOs in the last {2 * P.HELLO_WINDOW:g} s; refusing more"
            return False
        self._hellos[h.client_nonce] = wall + 2.0 * P.HELLO_WINDOW
        return True

    def _hello(self, msg: P.Message, addr: tuple[str, int], now: float) -> None:
        h = P.expect(P.decode_message(msg), P.Hello)
        if self._key is not None and not self._fresh(h, msg, addr, now):
            return
        s = self._session
        plant = self.plant
        if s.peer is not None and addr != s.peer:
            self.stats.refused += 1
            self.stats.last_error = f"HELLO from {addr[0]}:{addr[1]} while the session of {s.peer[0]}:{s.peer[1]} is live"
            self._error(msg.seq, P.ErrorCode.BUSY, addr, now)
            return
        if (h.n_states, h.n_inputs) != (plant.n, plant.m):
            self._error(msg.seq, P.ErrorCode.DIMENSION, addr, now)
            return
        if addr == s.peer:  # the peer repeats its HELLO (its WELCOME was lost): the same session
            if msg.seq <= s.last_seq:
                self.stats.replayed += 1
                return
            s.last_seq = msg.seq
            s.last_heard = now
        else:
            s = self._session = _Session(peer=addr, nonce=secrets.randbits(64) or 1, last_seq=msg.seq, last_heard=now)
            self._ended = None
            plant.stop()
            self.stats.sessions += 1
        wd = int(self.apparatus.watchdog * 1e6)
        welcome = P.welcome(
            self._next_seq(), msg.seq, plant.n, plant.m, wd, nonce=s.nonce, time_us=self._us(now), key=self._key,
            client_nonce=h.client_nonce, wall=int(self._wall() * 1e6),
        )
        self._send(welcome, addr)

    def _command(self, msg: P.Message, now: float) -> None:
        plant = self.plant
        try:
            u = P.expect(P.decode_message(msg), np.ndarray)
        except P.ProtocolError as exc:
            u, why = None, str(exc)
        else:
            lim = self.apparatus.u_limit
            why = (
                f"COMMAND with {u.size} inputs, the plant has {plant.m}" if u.size != plant.m
                else f"COMMAND {u.tolist()} beyond the drive's limit |u| <= {lim:g}" if np.any(np.abs(u) > lim)
                else ""
            )
        if u is None or why:  # counts as no command: the watchdog keeps running
            self.stats.rejected_commands += 1
            self.stats.last_error = why
            return
        self.stats.commands += 1
        if plant.running:
            plant.advance(now)
            plant.command(u)
            self._session.last_command = now
