"""A simulated apparatus served over UDP: the plant integrated in wall-clock time.

:class:`RigServer` answers the protocol of :mod:`swingup.rig.protocol` on a UDP socket (loopback by
default) like the drive electronics of a real rig would. Between two datagrams the plant runs on:
each received datagram first advances the plant from its last time to the current wall-clock time
(:func:`time.perf_counter`) under the command held since the last COMMAND (zero-order hold),
with classical RK4 steps of at most ``max_step``. The plant is the project's model
(:attr:`System.casadi_f`) and the apparatus around it is :class:`ApparatusModel`:

* **drive** and **encoders**: those of :mod:`swingup.simulation.apparatus` (:class:`Drive`,
  :class:`Sensors`; default the paper's rig: speed loop with ``tau = 10 ms``, 2048 counts per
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
* **stop**: after STOP, or when no COMMAND arrived within ``watchdog`` seconds, the drive brings the cart
  to rest with at most ``stop_deceleration`` and ignores COMMANDs until the next RESET.

The server never raises on a bad datagram: it counts it in :class:`RigStats` and drops it.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from .._native import StepLoop
from ..errors import ConfigError, ShapeError
from ..models.actuator import base_model, is_speed_loop_model
from ..models.system import System
from ..simulation.apparatus import Drive, Sensors, _drive_rhs
from . import protocol as P

__all__ = ["ApparatusModel", "FaultPlan", "RigStats", "RigPlant", "RigServer"]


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
        The drive stops itself when no COMMAND arrived for this long (s).
    derivative_window : float
        Baseline of the backward-difference rates (s).
    seed : int
        Seed of the measurement noise.
    """

    drive: Drive = field(default_factory=lambda: Drive.speed_loop(0.01))
    sensors: Sensors = field(default_factory=Sensors.paper_rig)
    track: float | None = None
    max_step: float = 2.5e-4
    stop_deceleration: float = 10.0
    watchdog: float = 0.05
    derivative_window: float = 1e-3
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.max_step > 0 and self.stop_deceleration > 0 and self.watchdog > 0 and self.derivative_window > 0):
            raise ConfigError("max_step, stop_deceleration, watchdog and derivative_window must be > 0")
        if self.track is not None and not self.track > 0:
            raise ConfigError(f"track must be > 0, got {self.track}")
        served = ("exact", "backward", "filtered")
        if self.sensors.velocity not in served:
            raise ConfigError(
                f"the simulated rig serves the rates as a real rig's firmware would: velocity must be one of "
                f"{', '.join(served)}, got {self.sensors.velocity!r} (a model-based estimator belongs in the "
                "controller, on the measured positions)"
            )

    @classmethod
    def ideal(cls, **kw: object) -> "ApparatusModel":
        """The design model: ideal acceleration drive, exact sensors."""
        return cls(drive=Drive(), sensors=Sensors(), **kw)  # type: ignore[arg-type]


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


@dataclass
class RigStats:
    """Counters of a server."""

    received: int = 0
    sent: int = 0
    malformed: int = 0
    foreign: int = 0
    dropped: int = 0
    corrupted_sent: int = 0
    commands: int = 0
    samples: int = 0
    sessions: int = 0
    watchdog_stops: int = 0
    last_error: str = ""
    service: list[float] = field(default_factory=list, repr=False)
    """Seconds from the receipt of each SAMPLE to its STATE sent."""

    def as_dict(self) -> dict[str, object]:
        """A JSON-friendly copy (with p50 / p99 / max of the SAMPLE service time in microseconds)."""
        out: dict[str, object] = {k: v for k, v in self.__dict__.items() if k != "service"}
        if self.service:
            v = np.asarray(self.service) * 1e6
            out["service_us"] = {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}
        return out


def _rk4_step(plant: System, drive: Drive) -> ca.Function:
    """One RK4 step ``[x, vsp] -> [x, vsp]_next`` of the plant and drive of :mod:`swingup.simulation.apparatus`."""
    n, m, q = plant.n_states, plant.n_inputs, int(plant.p_sym.numel())
    X = ca.SX.sym("X", n + 1)
    u = ca.SX.sym("u", m)
    p = ca.SX.sym("p", q)
    h = ca.SX.sym("h")
    inf = float("inf")
    tau, vmax, amax = drive.tau, drive.v_max or inf, drive.a_max or inf

    def rhs(Xk: ca.SX) -> ca.SX:
        xdot, dvs, _ = _drive_rhs(plant, drive.kind, Xk[:n], Xk[n], u, p, tau, vmax, amax, ca.DM.zeros(n))
        return ca.vertcat(xdot, dvs)

    k1 = rhs(X)
    k2 = rhs(X + h / 2 * k1)
    k3 = rhs(X + h / 2 * k2)
    k4 = rhs(X + h * k3)
    name = f"rig_rk4_{plant.structure_key}_{drive.kind}_{tau:g}_{vmax:g}_{amax:g}".replace(".", "p").replace("-", "m")
    return ca.Function(name, [X, u, p, h], [X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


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
        if plant.info.get("family") != "cart_pendulum" or "dx" not in plant.state_names or self.m != 1:
            raise ShapeError(f"the rig simulates the cart-pendulum family (one input, states ending x, dx); got {system.name!r}")
        names = plant.state_names
        self._x_index = names.index("x")
        self._dx_index = names.index("dx")
        drive = self.apparatus.drive
        if self.augmented:  # the model holds the speed loop: the rig's drive is its own
            tau = float(system.params.get("tau", drive.tau))
            drive = Drive.speed_loop(tau, v_max=drive.v_max, a_max=drive.a_max)
        self.drive = drive
        self.speed_loop = drive.kind == "speed_loop"
        pv = np.asarray(plant.param_values if params is None else params, dtype=float).reshape(-1)
        if pv.size != int(plant.p_sym.numel()):
            raise ShapeError(f"params must have {int(plant.p_sym.numel())} entries, got {pv.size}")
        self._p = pv
        fun = _rk4_step(plant, drive)
        self._loop = plant.kernel(fun.name(), lambda: StepLoop(fun))
        sens = self.apparatus.sensors
        self._pos = [i for i, nm in enumerate(names) if not nm.startswith("d")]  # joint angles..., x
        self._vel = [names.index("d" + names[i]) for i in self._pos]
        nq = len(self._pos)
        self._res = np.full(nq, sens.angle_resolution)
        self._res[-1] = sens.cart_resolution or 0.0
        self._sd = np.full(nq, sens.angle_noise)
        self._sd[-1] = sens.cart_noise
        self._rng = np.random.default_rng(self.apparatus.seed)
        self.X = np.zeros(self.nb + 1)
        self.u = np.zeros(self.m)
        self.t = 0.0
        self.running = False
        self.status = P.Status.STOPPED
        self._hist: deque[tuple[float, np.ndarray]] = deque()
        self._vest = np.zeros(nq)
        self._t_meas = 0.0

    @property
    def x(self) -> np.ndarray:
        """The true plant state (with ``vsp`` for a speed-loop design)."""
        return self.X[: self.n].copy()

    def reset(self, x0: np.ndarray, t: float) -> None:
        """Put the plant in ``x0`` at time ``t`` (speed set-point = cart speed unless given) and start."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.size != self.n:
            raise ShapeError(f"RESET with {x0.size} states, the plant has {self.n}")
        self.X = np.zeros(self.nb + 1)
        self.X[: self.nb] = x0[: self.nb]
        self.X[self.nb] = x0[self.nb] if self.augmented else x0[self._dx_index]
        self.u = np.zeros(self.m)
        self.t = t
        self.running = True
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
        """Bring the drive to rest (after STOP or the watchdog)."""
        if self.running:
            self.running = False
            self.status = (self.status & ~P.Status.RUNNING) | P.Status.STOPPED
            if watchdog:
                self.status |= P.Status.WATCHDOG

    def _braking(self) -> np.ndarray:
        v = self.X[self.nb] if self.speed_loop else self.X[self._dx_index]
        a = self.apparatus.stop_deceleration
        return np.array([float(np.clip(-v / 5e-3, -a, a))])

    def _encoders(self, states: np.ndarray) -> np.ndarray:
        """Encoder readings (rows of ``states``): joints relative to the link below, summed back; the cart."""
        q = states[:, self._pos]
        rel = np.diff(q[:, :-1], axis=1, prepend=0.0)
        z = np.concatenate([rel, q[:, -1:]], axis=1)
        if self._sd.any():
            z = z + self._rng.standard_normal(z.shape) * self._sd
        r = self._res
        z = np.where(r > 0, np.floor(z / np.where(r > 0, r, 1.0) + 0.5) * r, z)
        z[:, :-1] = np.cumsum(z[:, :-1], axis=1)
        return z

    def advance(self, t: float) -> None:
        """Integrate from the plant's time to ``t`` under the held command, reading the encoders each step."""
        span = t - self.t
        if span <= 0:
            return
        h_max = self.apparatus.max_step
        steps = max(1, int(math.ceil(span / h_max - 1e-9)))
        h = span / steps
        if self.running:
            self.X, recorded, _ = self._loop(self.X, [self.u, self._p, np.array([h])], steps, record=True)
            states = recorded if recorded is not None else self.X[None, :].copy()
        else:
            rows = []
            for _ in range(steps):  # braking: the command follows the speed
                self.X, _, _ = self._loop(self.X, [self._braking(), self._p, np.array([h])], 1, record=False)
                rows.append(self.X.copy())
            states = np.array(rows)
        self._end_stops()
        states[-1] = self.X
        enc = self._encoders(states)
        t_prev = self.t
        hist = self._hist
        for i in range(steps):
            hist.append((t_prev + h * (i + 1), enc[i]))
        self.t = t
        keep = t - 2.0 * self.apparatus.derivative_window - 2.0 * h_max
        while len(hist) > 2 and hist[1][0] <= keep:
            hist.popleft()

    def _end_stops(self) -> None:
        tr = self.apparatus.track
        xi = self._x_index
        if tr is None or abs(self.X[xi]) < tr:
            return
        self.X[xi] = math.copysign(tr, self.X[xi])
        self.X[self._dx_index] = 0.0
        self.X[self.nb] = 0.0
        self.status |= P.Status.TRACK_LIMIT

    def measure(self, t: float) -> np.ndarray:
        """What the sensors give at ``t``: encoder positions and estimated rates (see the module notes)."""
        self.advance(t)
        y = self.X[: self.n].copy()
        t_now, pos = self._hist[-1]
        y[self._pos] = pos
        sens = self.apparatus.sensors
        if sens.velocity == "exact":
            return y
        target = t_now - self.apparatus.derivative_window
        t_old, old = self._hist[0]
        for tk, pk in reversed(self._hist):
            if tk <= target + 1e-12:
                t_old, old = tk, pk
                break
        span = t_now - t_old
        diff = (pos - old) / span if span > 0 else np.zeros_like(pos)
        if sens.velocity == "filtered":
            alpha = math.exp(-max(t - self._t_meas, 0.0) / sens.filter_tc)
            diff = alpha * self._vest + (1.0 - alpha) * diff
            self._vest = diff
        self._t_meas = t
        y[self._vel] = diff
        return y


@dataclass
class _Session:
    peer: tuple[str, int] | None = None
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
        Address to bind (port 0: any free port; see :attr:`address`).
    apparatus : ApparatusModel, optional
    faults : FaultPlan, optional
    params : array_like, optional
        Plant parameters (default nominal).
    record : bool
        Keep the true state at every SAMPLE in :attr:`trace` (time, true state, measured state, command).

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
    ) -> None:
        self.system = system
        self.plant = RigPlant(system, apparatus, params)
        self.apparatus = self.plant.apparatus
        self.faults = faults or FaultPlan()
        self.stats = RigStats()
        self.record = record
        self.trace: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise ConfigError(f"cannot bind the rig to {host}:{port}: {exc}") from None
        self._sock.settimeout(0.002)
        self._seq = 0
        self._session = _Session()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._finished = threading.Event()

    # ------------------------------------------------------------------ lifecycle
    @property
    def address(self) -> tuple[str, int]:
        """The bound ``(host, port)``."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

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
        self._sock.close()

    def __enter__(self) -> "RigServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def wait_finished(self, timeout: float | None = None) -> bool:
        """Wait until a session ended with STOP (``once`` mode); whether it did."""
        return self._finished.wait(timeout)

    # ------------------------------------------------------------------ serving
    def serve(self, *, once: bool = False, duration: float | None = None) -> RigStats:
        """Answer datagrams until :meth:`shutdown` (or the first STOP with ``once``, or ``duration`` s).

        Returns
        -------
        RigStats
        """
        buf = bytearray(P.MAX_DATAGRAM + 1)
        t_end = None if duration is None else self._clock() + duration
        while not self._stop.is_set():
            try:
                nbytes, addr = self._sock.recvfrom_into(buf)
            except socket.timeout:
                self._idle()
                if t_end is not None and self._clock() > t_end:
                    break
                continue
            except OSError:
                break
            now = self._clock()
            self.stats.received += 1
            try:
                msg = P.decode(bytes(buf[:nbytes]))
                done = self._handle(msg, addr, now)
            except P.ProtocolError as exc:
                self.stats.malformed += 1
                self.stats.last_error = str(exc)
                continue
            except Exception as exc:  # pragma: no cover - a server must survive any datagram
                self.stats.malformed += 1
                self.stats.last_error = f"{type(exc).__name__}: {exc}"
                continue
            if done and once:
                self._finished.set()
                break
            self._idle()
        return self.stats

    def _idle(self) -> None:
        s = self._session
        if self.plant.running and s.peer is not None:
            now = self._clock()
            if now - s.last_command > self.apparatus.watchdog:
                self.plant.advance(now)
                self.plant.stop(watchdog=True)
                self.stats.watchdog_stops += 1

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

    def _reply_state(self, ack: int, addr: tuple[str, int], now: float, y: np.ndarray) -> None:
        s = self._session
        s.replies += 1
        data = P.state(self._next_seq(), ack, int(self.plant.status), y, self.plant.u, time_us=self._us(now))
        k = self.faults.corrupt_every
        if k and s.replies % k == 0:
            bad = bytearray(data)
            bad[-6] ^= 0x5A
            self._send(bytes(bad), addr)
            self._send(data[: len(data) // 2], addr)
            self.stats.corrupted_sent += 2
        self._send(data, addr)

    def _handle(self, msg: P.Message, addr: tuple[str, int], now: float) -> bool:
        s = self._session
        plant = self.plant
        if msg.type == P.MsgType.HELLO:
            h = P.expect(P.decode_message(msg), P.Hello)
            if (h.n_states, h.n_inputs) != (plant.n, plant.m):
                self._send(P.error(self._next_seq(), msg.seq, P.ErrorCode.DIMENSION, time_us=self._us(now)), addr)
                return False
            self._session = _Session(peer=addr)
            plant.stop()
            self.stats.sessions += 1
            wd = int(self.apparatus.watchdog * 1e6)
            self._send(P.welcome(self._next_seq(), msg.seq, plant.n, plant.m, wd, time_us=self._us(now)), addr)
            return False
        if s.peer is None or addr != s.peer:
            self.stats.foreign += 1
            if msg.type in (P.MsgType.RESET, P.MsgType.SAMPLE, P.MsgType.COMMAND, P.MsgType.STOP):
                self._send(P.error(self._next_seq(), msg.seq, P.ErrorCode.NOT_READY, time_us=self._us(now)), addr)
            return False
        if msg.type == P.MsgType.RESET:
            x0 = P.expect(P.decode_message(msg), np.ndarray)
            if x0.size != plant.n:
                self._send(P.error(self._next_seq(), msg.seq, P.ErrorCode.DIMENSION, time_us=self._us(now)), addr)
                return False
            plant.reset(x0, now)
            s.reset_time = now
            s.last_command = now
            self.trace.clear()
            self._reply_state(msg.seq, addr, now, plant.measure(now))
            return False
        if msg.type == P.MsgType.SAMPLE:
            P.decode_message(msg)
            self.stats.samples += 1
            y = plant.measure(now)
            if self.record:
                self.trace.append((now - s.reset_time, plant.x, y, plant.u.copy()))
            win = self.faults.drop_replies
            if win is not None and win[0] <= now - s.reset_time < win[1]:
                self.stats.dropped += 1
                return False
            self._reply_state(msg.seq, addr, now, y)
            self.stats.service.append(self._clock() - now)
            return False
        if msg.type == P.MsgType.COMMAND:
            u = P.expect(P.decode_message(msg), np.ndarray)
            if u.size != plant.m:
                raise P.ProtocolError(f"COMMAND with {u.size} inputs, the plant has {plant.m}")
            self.stats.commands += 1
            plant.advance(now)
            plant.command(u)
            if plant.running:
                s.last_command = now
            return False
        if msg.type == P.MsgType.STOP:
            P.decode_message(msg)
            plant.advance(now)
            plant.stop()
            self._reply_state(msg.seq, addr, now, plant.measure(now))
            return True
        # WELCOME, STATE, ERROR are rig -> controller only
        raise P.ProtocolError(f"{msg.type.name} is not a message a rig accepts")
