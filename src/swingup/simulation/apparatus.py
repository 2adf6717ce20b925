"""The real apparatus in the loop: drive model, encoders, velocity estimation, mismatch, disturbances.

The model-in-the-loop simulation (:mod:`swingup.simulation.ideal`) gives the controller the exact
state and applies its acceleration exactly. The paper's rig (its Figs. 2-5) does neither:

* **drive** (:class:`Drive`): ``ideal`` applies ``u`` as the cart acceleration; ``speed_loop`` integrates
  ``u`` to the speed set-point ``vsp`` and the cart follows it through ``1 / (tau s + 1)``, i.e. the cart
  acceleration is ``(vsp - dx) / tau``. Optional limits on the set-point speed and on the cart
  acceleration; the track ends are hard stops: reaching one ends the run as a failure;
* **sensors** (:class:`Sensors`): an incremental encoder on every joint (counts per revolution; the
  joint angle is the link's angle relative to the one below, so absolute angles are sums of readings)
  and on the cart (metres per count), rounded to the nearest count; optional white noise before the
  quantiser; a delay of whole samples; the velocities are not measured but estimated from the
  positions: ``backward`` differences as on the paper's rig, ``filtered``: the backward difference
  through a first-order low pass of time constant ``filter_tc`` (the usual "filtered derivative"
  ``s / (T_f s + 1)`` in its exact discretisation, which trades a lag of ``T_f`` for suppressing the
  quantisation spikes of a backward difference, ``count / dt`` high), ``kalman`` (an extended Kalman
  filter on the design model, below), or ``exact`` (the true rates);
* **mismatch** and **disturbances** (:class:`Scenario`): plant parameters relative to the design's,
  an initial offset, velocity jumps (impulsive pushes) and added accelerations (step disturbances).

The controller sees only what the sensors give (plus its own set-point ``vsp`` when it was designed on
the speed-loop model, :mod:`swingup.models.actuator`). One control period is one call of a CasADi
function (:func:`apparatus_step_function`): measure, estimate, control, integrate the plant with RK4
(``substeps`` steps, ``u`` held); :class:`swingup.codegen.native.StepLoop` runs it as a compiled C loop.

Timing within a period ``[t_k, t_k+1)``: the encoders are read at ``t_k``; with ``delay = d`` the
controller gets the reading of ``t_{k-d}``; the command ``u_k`` is held over the period.

The ``kalman`` estimator
------------------------
A difference of quantised positions is noisy (one count over one period: 3 rad/s for a 2048-count
encoder at 1 ms) and a low pass on it lags; both feed the controller wrong rates. The estimator that
uses everything known instead is a Kalman filter on the model the controller was designed on: the
rates follow from the dynamics and the commanded input, and the encoders only correct the drift.
It is an *extended* Kalman filter rather than one linearised along the reference because the
linearisation point then follows the estimate: a run pushed away from the reference (a large offset,
a push, the start of a failure) keeps a consistent model, and the filter needs no per-step tables
(it is the same code for every design). For ``2N + 2 <= 8`` states the covariance update is a few
thousand floating-point operations per period, compiled into the step like the rest.

* **model**: the design's :class:`~swingup.models.system.System` at the design's (nominal)
  parameters -- not the plant's, which the controller does not know. Input: the commanded ``u``
  (known exactly). For a design on the speed-loop model (actuator-aware) the filter's model is the
  drive as well: the cart acceleration is ``(vsp - dx) / tau`` with the design's ``tau`` and the
  controller's own set-point ``vsp``; a plain design is filtered on the acceleration model
  (``u`` is the cart acceleration). ``Sensors.kalman_tau`` puts the speed loop (with that ``tau``)
  into the filter of a plain design too.
* **prediction** from ``t_{k-1}`` to ``t_k``: the mean by one RK4 step of the model with ``u_{k-1}``
  held (the plant's own integrator), the covariance ``P <- F P F' + Q`` with
  ``F = I + A dt + (A dt)^2 / 2``, ``A = df/dx`` at the previous estimate (the second-order
  transition matrix; its error ``(|A| dt)^3 / 6`` is far below the uncertainty it propagates).
* **process noise** ``Q`` (the tunables): an unmodelled cart acceleration, constant over a period,
  of standard deviation ``kalman_accel_cart`` (m/s^2), entering through the input direction
  ``B = df/da`` (so it moves the links as a real cart acceleration would: a drive lag or a wrong
  ``tau`` is of this kind), and an independent unmodelled angular acceleration of each link of
  standard deviation ``kalman_accel_angle`` (rad/s^2; parameter mismatch). A term ``w`` held over
  ``dt`` enters the state as ``g w`` with ``g = B dt + A B dt^2 / 2``. Larger values trust the
  encoders more (less lag after a model error, more quantisation noise in the rates).
* **correction** with the raw encoder readings, one at a time (their errors are independent): the
  relative angle of every joint (the reading of its encoder) and the cart position, of variance
  ``q^2 / 12 + sigma^2`` (``q`` one count, uniform rounding error; ``sigma`` the configured white
  noise; a floor of ``1e-14`` keeps exact sensors well posed); Joseph form, so ``P`` stays
  symmetric positive semi-definite.
* **start**: the positions of the first reading, the rates zero (the rig starts at rest) with a
  standard deviation of :data:`KALMAN_RATE0_STD`.
* **delay**: with ``delay = d`` the filter runs ``d`` samples behind, on the delayed readings, and
  the controller gets its estimate predicted forward over the last ``d`` commands (mean only), an
  estimate of the state now rather than of the state ``d`` samples ago.

The carried estimator memory (``vest``) is ``[x_post (n), P (n (n + 1) / 2, packed lower triangle),
u history (d + 1), vsp history (d + 1)]``. Everything is deterministic (no random draws).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import casadi as ca
import numpy as np

from .._util.checks import as_vector
from .._util.grid import grid_steps, uniform_grid
from .._util.limits import COMPILE_BYTES_PER_OP, check_budget, current_limit, format_count, linear_ops
from ..codegen.native import StepLoop
from ..control.law import law_function
from ..control.tables import TwoDofController
from ..errors import ConfigError, ShapeError
from ..models.actuator import SPEED_STATE, base_model, is_speed_loop_model
from ..models.integrators import rk4_step
from ..models.system import System
from .result import DIVERGENCE_BOUND, ApparatusCriteria, ClosedLoopRun, SuccessCriteria  # noqa: F401  (DIVERGENCE_BOUND: re-exported)

__all__ = [
    "DRIVES",
    "VELOCITY_ESTIMATORS",
    "Drive",
    "Sensors",
    "Disturbance",
    "Scenario",
    "ApparatusCriteria",
    "ApparatusResult",
    "Apparatus",
    "apparatus_step_function",
    "simulate_apparatus",
    "apparatus_for",
    "check_apparatus_size",
    "sensor_step_function",
    "run_sensors",
    "estimator_model",
    "ESTIMATOR_MODELS",
    "KALMAN_RATE0_STD",
    "KALMAN_VARIANCE_FLOOR",
]

DRIVES = ("ideal", "speed_loop")
"""``ideal``: ``u`` is the cart acceleration; ``speed_loop``: ``u`` integrates to ``vsp``, lag ``tau``."""

VELOCITY_ESTIMATORS = ("exact", "backward", "filtered", "kalman")
"""How the controller gets the rates: the true values, backward differences, filtered differences, an
extended Kalman filter on the design model."""

ESTIMATOR_MODELS = ("accel", "speed_loop")
"""The drive in the ``kalman`` filter's model: ``u`` is the cart acceleration, or the speed loop."""

KALMAN_RATE0_STD = 0.1
"""Standard deviation of the ``kalman`` filter's initial rates (rad/s, m/s): the rig starts at rest."""

KALMAN_VARIANCE_FLOOR = 1e-14
"""Added to every measurement variance of the ``kalman`` filter (exact sensors have none)."""


def _positive_or_none(value: float | None, what: str) -> float | None:
    if value is None:
        return None
    v = float(value)
    if not (v > 0 and math.isfinite(v)):
        raise ConfigError(f"{what} must be a positive number (or omitted), got {value}")
    return v


@dataclass(frozen=True)
class Drive:
    """How the controller's command moves the cart.

    Parameters
    ----------
    kind : {"ideal", "speed_loop"}
    tau : float
        Time constant of the speed loop (s); used by ``speed_loop`` only.
    v_max : float, optional
        Limit of the speed set-point ``|vsp|`` (m/s); with ``ideal``, of the cart speed.
    a_max : float, optional
        Limit of the cart acceleration (m/s^2).
    """

    kind: str = "ideal"
    tau: float = 0.01
    v_max: float | None = None
    a_max: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in DRIVES:
            raise ConfigError(f"unknown drive {self.kind!r}; valid: {', '.join(DRIVES)}")
        if not (math.isfinite(self.tau) and self.tau > 0):
            raise ConfigError(f"the speed-loop time constant tau must be positive, got {self.tau}")
        object.__setattr__(self, "v_max", _positive_or_none(self.v_max, "v_max"))
        object.__setattr__(self, "a_max", _positive_or_none(self.a_max, "a_max"))

    @classmethod
    def speed_loop(cls, tau: float = 0.01, **kw: Any) -> "Drive":
        """The paper's speed loop with time constant ``tau``."""
        return cls(kind="speed_loop", tau=tau, **kw)


@dataclass(frozen=True)
class Sensors:
    """What the controller measures.

    Parameters
    ----------
    angle_counts : int, optional
        Counts per revolution of every joint encoder (``None``: exact angles).
    cart_resolution : float, optional
        Metres per count of the cart encoder (``None``: exact position).
    velocity : {"exact", "backward", "filtered", "kalman"}
        Velocity estimator (see the module notes).
    filter_tc : float
        Time constant of the ``filtered`` estimator (s).
    kalman_accel_angle : float
        ``kalman``: standard deviation of the unmodelled angular acceleration of each link (rad/s^2),
        constant over a period.
    kalman_accel_cart : float
        ``kalman``: standard deviation of the unmodelled cart acceleration (m/s^2), entering the
        model through its input (it moves the links too).
    kalman_tau : float, optional
        ``kalman``: put the speed loop with this time constant (s) into the filter's model of a
        plain design (default: the design's model; an actuator-aware design brings its own ``tau``).
    delay : int
        Measurement delay in samples (control periods).
    angle_noise, cart_noise : float
        Standard deviation of white noise added to each joint angle (rad) and the cart position (m)
        before quantisation.
    """

    angle_counts: int | None = None
    cart_resolution: float | None = None
    velocity: str = "exact"
    filter_tc: float = 0.005
    delay: int = 0
    angle_noise: float = 0.0
    cart_noise: float = 0.0
    kalman_accel_angle: float = 5.0
    kalman_accel_cart: float = 1.0
    kalman_tau: float | None = None

    def __post_init__(self) -> None:
        if self.angle_counts is not None:
            if int(self.angle_counts) != self.angle_counts or int(self.angle_counts) < 1:
                raise ConfigError(f"angle_counts must be a positive integer (counts per revolution), got {self.angle_counts}")
            object.__setattr__(self, "angle_counts", int(self.angle_counts))
        object.__setattr__(self, "cart_resolution", _positive_or_none(self.cart_resolution, "cart_resolution"))
        if self.velocity not in VELOCITY_ESTIMATORS:
            raise ConfigError(f"unknown velocity estimator {self.velocity!r}; valid: {', '.join(VELOCITY_ESTIMATORS)}")
        if not (math.isfinite(self.filter_tc) and self.filter_tc > 0):
            raise ConfigError(f"filter_tc must be positive, got {self.filter_tc}")
        if int(self.delay) != self.delay or self.delay < 0:
            raise ConfigError(f"delay is a whole number of samples >= 0, got {self.delay}")
        object.__setattr__(self, "delay", int(self.delay))
        for k in ("angle_noise", "cart_noise"):
            v = float(getattr(self, k))
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{k} must be >= 0, got {v}")
            object.__setattr__(self, k, v)
        for k in ("kalman_accel_angle", "kalman_accel_cart"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(
                    f"{k} (process noise of the kalman estimator, a standard deviation) must be a positive number, got {v!r}"
                )
            object.__setattr__(self, k, float(v))
        object.__setattr__(self, "kalman_tau", _positive_or_none(self.kalman_tau, "kalman_tau"))

    @classmethod
    def paper_rig(cls, **kw: Any) -> "Sensors":
        """Encoders of 2048 counts per revolution and 10 um per count, backward-difference rates."""
        base: dict[str, Any] = {"angle_counts": 2048, "cart_resolution": 10e-6, "velocity": "backward"}
        base.update(kw)
        return cls(**base)

    @property
    def angle_resolution(self) -> float:
        """One count of a joint encoder (rad); 0 for exact angles."""
        return 0.0 if self.angle_counts is None else 2.0 * math.pi / self.angle_counts

    @property
    def noisy(self) -> bool:
        """Whether there is measurement noise."""
        return self.angle_noise > 0 or self.cart_noise > 0


DISTURBANCE_KINDS = ("impulse", "step")


@dataclass(frozen=True)
class Disturbance:
    """A push on the plant.

    Parameters
    ----------
    kind : {"impulse", "step"}
        ``impulse``: the velocity state ``state`` jumps by ``value`` at ``time`` (an impulsive push);
        ``step``: ``value`` is added to the derivative of ``state`` from ``time`` on (for
        ``duration`` seconds, default to the end).
    time : float
        When (s); rounded to the control grid.
    state : str
        A velocity state, e.g. ``"dphi1"`` (rad/s) or ``"dx"`` (m/s).
    value : float
        Jump (state units) or added acceleration (state units per second).
    duration : float, optional
        Length of a ``step`` (s).
    """

    kind: str
    time: float
    state: str
    value: float
    duration: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in DISTURBANCE_KINDS:
            raise ConfigError(f"unknown disturbance kind {self.kind!r}; valid: {', '.join(DISTURBANCE_KINDS)}")
        if not (math.isfinite(self.time) and self.time >= 0):
            raise ConfigError(f"the disturbance time must be >= 0, got {self.time}")
        if not math.isfinite(self.value):
            raise ConfigError(f"the disturbance value must be finite, got {self.value}")
        if self.duration is not None and not self.duration > 0:
            raise ConfigError(f"the disturbance duration must be positive, got {self.duration}")


@dataclass(frozen=True)
class Scenario:
    """Everything about the apparatus that differs from the design model.

    Parameters
    ----------
    drive : Drive
    sensors : Sensors
    mismatch : mapping of parameter name -> relative deviation
        The plant's parameter is ``(1 + rel)`` times the design's (``{"m1": 0.05}``: 5 % heavier).
    x0_offset : mapping of state name -> offset
        Added to the reference's start state (``{"phi1": 0.01}``).
    disturbances : sequence of Disturbance
    t_end : float, optional
        Length of the run (default: the case's ``t_end``).
    substeps : int
        RK4 steps of the plant per control period (more for a stiff speed loop, ``tau`` < ~3 dt).
    track : float, optional
        Half-length of the track (m); default: the case's. ``inf`` disables the hard stops.
    criteria : SuccessCriteria
        When a run counts as a swing-up (default :func:`ApparatusCriteria`, "upright and balancing").
    """

    drive: Drive = field(default_factory=Drive)
    sensors: Sensors = field(default_factory=Sensors)
    mismatch: Mapping[str, float] = field(default_factory=dict)
    x0_offset: Mapping[str, float] = field(default_factory=dict)
    disturbances: tuple[Disturbance, ...] = ()
    t_end: float | None = None
    substeps: int = 1
    track: float | None = None
    criteria: SuccessCriteria = field(default_factory=ApparatusCriteria)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mismatch", {str(k): float(v) for k, v in dict(self.mismatch).items()})
        object.__setattr__(self, "x0_offset", {str(k): float(v) for k, v in dict(self.x0_offset).items()})
        object.__setattr__(self, "disturbances", tuple(self.disturbances))
        for k, v in self.mismatch.items():
            if not (math.isfinite(v) and v > -1.0):
                raise ConfigError(f"the relative mismatch of {k!r} must be a number > -1, got {v}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ConfigError(f"substeps must be a positive integer, got {self.substeps}")
        if self.t_end is not None and not self.t_end > 0:
            raise ConfigError(f"t_end must be positive, got {self.t_end}")
        if self.track is not None and not self.track > 0:
            raise ConfigError(f"track must be positive, got {self.track}")

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with some fields changed."""
        from dataclasses import replace

        return replace(self, **changes)

    def check_names(self, system: System, t_end: float | None = None) -> None:
        """Raise :class:`ConfigError` for a mismatch, offset or disturbance that does not fit ``system``
        (an unknown name, a push on a state that is not a rate, a push after ``t_end``).

        The commands call this before any run, so that a misspelt name costs no simulation.
        """
        params = base_model(system).param_names if is_speed_loop_model(system) else system.param_names
        for k in self.mismatch:
            if k not in params:
                raise ConfigError(f"unknown parameter {k!r} in the mismatch; valid: {', '.join(params)}")
        for k in self.x0_offset:
            if k not in system.state_names:
                raise ConfigError(f"unknown state {k!r} in the initial offset; valid: {', '.join(system.state_names)}")
        rates = [name for name, r in zip(system.state_names, system.rate_mask) if r]
        for dist in self.disturbances:
            if dist.state not in rates:
                raise ConfigError(f"a disturbance acts on a velocity state ({', '.join(rates)}), got {dist.state!r}")
            end = self.t_end if self.t_end is not None else t_end
            if end is not None and dist.time >= end:
                raise ConfigError(f"a disturbance at t = {dist.time:g} s comes after the run ends (t_end = {end:g} s)")

    @classmethod
    def paper_rig(cls, tau: float = 0.01, **kw: Any) -> "Scenario":
        """The paper's rig: speed loop ``tau`` and :meth:`Sensors.paper_rig` encoders."""
        kw.setdefault("drive", Drive.speed_loop(tau))
        kw.setdefault("sensors", Sensors.paper_rig())
        return cls(**kw)


# ---------------------------------------------------------------------------------------------- layout


def _mechanical_layout(plant: System) -> tuple[list[int], list[int]]:
    """Indices of the positions and of their rates (a rate follows its position)."""
    if plant.info.get("family") != "cart_pendulum":
        raise ShapeError(f"the apparatus simulates the cart-pendulum family; {plant.name!r} is not one")
    pairs = plant.rate_pairs()  # declared by the family: (position, its rate)
    return [i for i, _ in pairs], [j for _, j in pairs]


@dataclass(frozen=True)
class _Layout:
    n: int  # plant states
    nq: int  # measured positions
    pos: tuple[int, ...]
    vel: tuple[int, ...]
    n_ctrl: int  # controller states (n or n + 1 with vsp)
    velocity: str
    delay: int
    nb: int  # size of one delay slot
    nv: int  # estimator memory

    @property
    def size(self) -> int:
        # x, vsp, k, failed, ylast, vest, buffer
        return self.n + 3 + self.nq + self.nv + self.delay * self.nb

    def slices(self) -> dict[str, slice]:
        n, nq = self.n, self.nq
        o = {"x": slice(0, n), "vsp": slice(n, n + 1), "k": slice(n + 1, n + 2), "failed": slice(n + 2, n + 3)}
        s = n + 3
        o["ylast"] = slice(s, s + nq)
        s += nq
        o["vest"] = slice(s, s + self.nv)
        s += self.nv
        o["buf"] = slice(s, s + self.delay * self.nb)
        return o


def _layout(plant: System, n_ctrl: int, velocity: str, delay: int) -> _Layout:
    pos, vel = _mechanical_layout(plant)
    nq = len(pos)
    n = plant.n_states
    nb = 2 * nq if velocity == "exact" else nq
    if velocity == "filtered":
        nv = nq
    elif velocity == "kalman":  # x_post, packed P, u and vsp histories
        nv = n + n * (n + 1) // 2 + 2 * (int(delay) + 1)
    else:
        nv = 0
    return _Layout(n, nq, tuple(pos), tuple(vel), n_ctrl, velocity, int(delay), nb, nv)


def _tri(n: int) -> list[tuple[int, int]]:
    """The packed lower triangle of an ``n x n`` symmetric matrix, column by column."""
    return [(i, j) for j in range(n) for i in range(j, n)]


def estimator_model(plant: System, sensors: Sensors, *, aware_tau: float | None = None) -> tuple[str, float]:
    """The drive in the ``kalman`` filter's model and its ``tau``: ``("accel", 1.0)`` or ``("speed_loop", tau)``.

    Parameters
    ----------
    plant : System
        The design model; a speed-loop model (:func:`~swingup.models.actuator.with_speed_loop`)
        brings its ``tau``.
    sensors : Sensors
        ``sensors.kalman_tau`` overrides the design's choice.
    aware_tau : float, optional
        ``tau`` of an actuator-aware controller whose ``plant`` is given without the speed loop.
    """
    from ..models.actuator import is_speed_loop_model

    if sensors.kalman_tau is not None:
        return "speed_loop", float(sensors.kalman_tau)
    if is_speed_loop_model(plant):
        return "speed_loop", float(plant.params["tau"])
    if aware_tau is not None:
        return "speed_loop", float(aware_tau)
    return "accel", 1.0


def kalman_measurement_variance(sensors: Sensors, nq: int) -> np.ndarray:
    """Variance of every raw encoder reading (joints, then the cart): ``q^2 / 12 + sigma^2`` plus the floor."""
    q = np.full(nq, sensors.angle_resolution)
    q[-1] = sensors.cart_resolution or 0.0
    sd = np.full(nq, sensors.angle_noise)
    sd[-1] = sensors.cart_noise
    return q * q / 12.0 + sd * sd + KALMAN_VARIANCE_FLOOR


def kalman_process_std(sensors: Sensors, nq: int) -> np.ndarray:
    """Standard deviations of the unmodelled accelerations: every link, then the cart."""
    out = np.full(nq, sensors.kalman_accel_angle)
    out[-1] = sensors.kalman_accel_cart
    return out


def _kalman_memory(lay: _Layout, y0: np.ndarray, vsp0: float, r: np.ndarray) -> np.ndarray:
    """The ``kalman`` memory at the start: positions of the first reading, rates zero, at rest."""
    n, nq = lay.n, lay.nq
    xe = np.zeros(n)
    P = np.zeros((n, n))
    for j, i in enumerate(lay.pos):
        xe[i] = y0[j]
        P[lay.vel[j], lay.vel[j]] = KALMAN_RATE0_STD**2
    # absolute angles are sums of joint readings: cov(phi_a, phi_b) = sum of the joint variances up to min(a, b)
    links = list(lay.pos[: nq - 1])
    for a, ia in enumerate(links):
        for b, ib in enumerate(links):
            P[ia, ib] = float(np.sum(r[: min(a, b) + 1]))
    P[lay.pos[-1], lay.pos[-1]] = r[-1]
    packed = np.array([P[i, j] for i, j in _tri(n)])
    d1 = lay.delay + 1
    return np.concatenate([xe, packed, np.zeros(d1), np.full(d1, float(vsp0))])


# ------------------------------------------------------------------------------------- symbolic parts


def _quantise(z: ca.SX, res: ca.SX) -> ca.SX:
    safe = ca.if_else(res > 0, res, 1.0)
    return ca.if_else(res > 0, safe * ca.floor(z / safe + 0.5), z)


def _measure(lay: _Layout, x: ca.SX, noise: ca.SX, res: ca.SX) -> ca.SX:
    """Encoder readings of the positions: joint angles relative to the link below, summed back."""
    out = []
    prev_true = 0.0
    acc = 0.0
    for j, i in enumerate(lay.pos):
        if j < lay.nq - 1:  # a link angle: the encoder is on the joint
            rel = x[i] - prev_true
            prev_true = x[i]
            acc = acc + _quantise(rel + noise[j], res[j])
            out.append(acc)
        else:  # the cart
            out.append(_quantise(x[i] + noise[j], res[j]))
    return ca.vertcat(*out)


@dataclass(frozen=True)
class _KalmanInputs:
    """The symbolic inputs of the ``kalman`` estimator."""

    plant: System
    model: str  # ESTIMATOR_MODELS
    p: ca.SX  # design parameters
    tau: ca.SX  # tau of the speed loop in the model
    q: ca.SX  # (nq,) unmodelled acceleration std: links, cart
    r: ca.SX  # (nq,) variances of the raw readings: joints, cart


def _kalman_model(plant: System, model: str) -> ca.Function:
    """``(x, vsp, u, p, tau) -> (xdot, vsp_dot, A, B)`` of the filter's model (``B = df/da``)."""
    n = plant.n_states
    xs = ca.SX.sym("x", n)
    vs = ca.SX.sym("vsp")
    us = ca.SX.sym("u", 1)
    ps = ca.SX.sym("p", int(plant.p_sym.numel()))
    ts = ca.SX.sym("tau")
    a = ca.SX.sym("a", 1)
    fa = plant.casadi_f(xs, a, ps)
    Ba = ca.jacobian(fa, a)
    a_expr = (vs - xs[plant.state_index("dx")]) / ts if model == "speed_loop" else us
    f = ca.substitute(fa, a, a_expr)
    B = ca.substitute(Ba, a, a_expr)
    A = ca.jacobian(f, xs)
    return ca.Function("kalman_model", [xs, vs, us, ps, ts], [f, us, A, B])


def _kalman_predict_mean(fm: ca.Function, x: ca.SX, vs: ca.SX, u: ca.SX, p: ca.SX, tau: ca.SX, h: ca.SX) -> ca.SX:
    """One RK4 step of the filter's model (``u`` held, ``vsp`` integrating it)."""

    def rhs(xx: ca.SX, vv: ca.SX) -> tuple[ca.SX, ca.SX]:
        out = fm(xx, vv, u, p, tau)
        return out[0], out[1]

    return rk4_step(lambda c, y: rhs(*y), (x, vs), h)[0]


def _kalman_update(lay: _Layout, vest: ca.SX, y: ca.SX, dt: ca.SX, est: _KalmanInputs) -> tuple[ca.SX, ca.SX]:
    """One period of the extended Kalman filter: predict, correct with the readings ``y``, look ahead.

    Returns the controller's estimate and the memory without the newest command (see :func:`_with_command`).
    """
    n, nq, d = lay.n, lay.nq, lay.delay
    tri = _tri(n)
    npk = len(tri)
    xe = vest[0:n]
    packed = vest[n : n + npk]
    uh = vest[n + npk : n + npk + d + 1]
    vh = vest[n + npk + d + 1 : n + npk + 2 * (d + 1)]
    P = ca.SX.zeros(n, n)
    for idx, (i, j) in enumerate(tri):
        P[i, j] = packed[idx]
        P[j, i] = packed[idx]
    fm = _kalman_model(est.plant, est.model)
    # prediction: mean by RK4, covariance by the second-order transition matrix at the last estimate
    _, _, A, B = fm(xe, vh[0], uh[0], est.p, est.tau)
    Ah = A * dt
    F = ca.SX.eye(n) + Ah + 0.5 * (Ah @ Ah)
    xm = _kalman_predict_mean(fm, xe, vh[0], uh[0], est.p, est.tau, dt)
    Pm = F @ P @ F.T
    g = B * dt + (A @ B) * (dt * dt / 2)  # an unmodelled cart acceleration held over the period
    Pm = Pm + est.q[nq - 1] ** 2 * (g @ g.T)
    for j in range(nq - 1):  # an unmodelled angular acceleration of link j
        gj = ca.SX.zeros(n, 1)
        gj[lay.pos[j]] = dt * dt / 2
        gj[lay.vel[j]] = dt
        Pm = Pm + est.q[j] ** 2 * (gj @ gj.T)
    # correction with the raw readings one by one (independent errors), Joseph form
    xk, Pk = xm, Pm
    for j in range(nq):
        if j < nq - 1:  # joint encoder j: phi_j - phi_{j-1}
            z = y[j] - (y[j - 1] if j > 0 else 0.0)
            hi = [(lay.pos[j], 1.0)] + ([(lay.pos[j - 1], -1.0)] if j > 0 else [])
        else:  # the cart
            z = y[j]
            hi = [(lay.pos[j], 1.0)]
        Ph = sum(c * Pk[:, i] for i, c in hi)
        zhat = sum(c * xk[i] for i, c in hi)
        sj = sum(c * Ph[i] for i, c in hi) + est.r[j]
        K = Ph / sj
        xk = xk + K * (z - zhat)
        P1 = Pk - K @ Ph.T  # (I - K h) P
        P1h = sum(c * P1[:, i] for i, c in hi)
        Pk = P1 - P1h @ K.T + est.r[j] * (K @ K.T)  # (I - K h) P (I - K h)' + K r K'
    packed_next = ca.vertcat(*[(Pk[i, j] + Pk[j, i]) / 2 for i, j in tri])
    # the delayed filter's estimate carried forward over the commands since the reading
    xf = xk
    for i in range(1, d + 1):
        xf = _kalman_predict_mean(fm, xf, vh[i], uh[i], est.p, est.tau, dt)
    partial = ca.vertcat(xk, packed_next, uh[1:], vh[1:])
    return xf, partial


def _with_command(lay: _Layout, vest: ca.SX, u: ca.SX, vsp: ca.SX) -> ca.SX:
    """The estimator memory with the command of this period (``kalman``; others unchanged)."""
    if lay.velocity != "kalman":
        return vest
    n, d = lay.n, lay.delay
    base = n + n * (n + 1) // 2
    uh = vest[base : base + d]
    vh = vest[base + d : base + 2 * d]
    return ca.vertcat(vest[0:base], uh, u[0], vh, vsp)


def _sensor_side(
    lay: _Layout,
    mem: dict[str, ca.SX],
    x: ca.SX,
    noise: ca.SX,
    res: ca.SX,
    dt: ca.SX,
    alpha: ca.SX,
    est: _KalmanInputs | None = None,
) -> tuple[ca.SX, dict[str, ca.SX]]:
    """What the controller sees of ``x`` (plant states, estimated) and the next sensor memory.

    With ``kalman`` the memory's command slots are still to be filled by :func:`_with_command`
    once the command of the period is known.
    """
    if lay.velocity == "kalman" and est is None:
        raise ConfigError("the 'kalman' velocity estimator needs the design model and the commands; this plant does not provide them")
    y_now = _measure(lay, x, noise, res)
    if lay.velocity == "exact":
        y_now = ca.vertcat(y_now, ca.vertcat(*[x[i] for i in lay.vel]))
    if lay.delay > 0:
        buf = mem["buf"]
        y_used = buf[0 : lay.nb]
        buf_next = ca.vertcat(buf[lay.nb :], y_now)
    else:
        y_used = y_now
        buf_next = mem["buf"]
    q = y_used[0 : lay.nq]
    if lay.velocity == "kalman":
        if est is None:
            raise ConfigError("the Kalman estimator needs the design model and the commands (est); pass them")
        xk, vest_next = _kalman_update(lay, mem["vest"], q, dt, est)
        return xk, {"ylast": q, "vest": vest_next, "buf": buf_next}
    if lay.velocity == "exact":
        v = y_used[lay.nq :]
        vest_next = mem["vest"]
    else:
        diff = (q - mem["ylast"]) / dt
        if lay.velocity == "backward":
            v = diff
            vest_next = mem["vest"]
        else:
            v = alpha * mem["vest"] + (1.0 - alpha) * diff
            vest_next = v
    xhat = [None] * lay.n
    for j, (i, iv) in enumerate(zip(lay.pos, lay.vel)):
        xhat[i] = q[j]
        xhat[iv] = v[j]
    return ca.vertcat(*xhat), {"ylast": q, "vest": vest_next, "buf": buf_next}


def _control(
    angle_flags: Sequence[bool], xhat: ca.SX, xr: ca.SX, ur: ca.SX, Kv: ca.SX, fb: ca.SX, umin: ca.SX, umax: ca.SX
) -> ca.SX:
    """The 2-DOF law of :mod:`swingup.control.law` on the controller's estimate."""
    return law_function(list(angle_flags), ur.numel())(xhat, xr, ur, Kv, fb, umin, umax)


def _drive_rhs(
    plant: System, drive_kind: str, xs: ca.SX, vs: ca.SX, u: ca.SX, p: ca.SX, tau: ca.SX, vmax: ca.SX, amax: ca.SX, accd: ca.SX
) -> tuple[ca.SX, ca.SX, ca.SX]:
    idx = plant.state_index("dx")
    dx = xs[idx]
    if drive_kind == "speed_loop":
        a = ca.fmin(ca.fmax((vs - dx) / tau, -amax), amax)
        blocked = ca.logic_or(ca.logic_and(vs >= vmax, u[0] > 0), ca.logic_and(vs <= -vmax, u[0] < 0))
        dvs = ca.if_else(blocked, 0.0, u[0])
    else:
        a = ca.fmin(ca.fmax(u[0], -amax), amax)
        blocked = ca.logic_or(ca.logic_and(dx >= vmax, a > 0), ca.logic_and(dx <= -vmax, a < 0))
        a = ca.if_else(blocked, 0.0, a)
        dvs = a
    xdot = plant.casadi_f(xs, ca.vertcat(a), p) + accd
    return xdot, dvs, a


def apparatus_step_function(
    plant: System,
    *,
    n_ctrl: int,
    drive: str,
    velocity: str,
    delay: int,
    substeps: int = 1,
    controller_angles: Sequence[bool] | None = None,
    estimator_model: str = "accel",
) -> ca.Function:
    """One control period of the apparatus as a CasADi function (for :class:`StepLoop`).

    Parameters
    ----------
    plant : System
        The plant model (cart-pendulum family, input = cart acceleration).
    n_ctrl : int
        States of the controller: ``n`` (designed on the plant model) or ``n + 1`` (on the speed-loop
        model: the controller's own ``vsp`` is appended to the estimate).
    drive : {"ideal", "speed_loop"}
    velocity : {"exact", "backward", "filtered", "kalman"}
    delay : int
        Measurement delay in samples.
    substeps : int
        RK4 steps per period.
    controller_angles : sequence of bool, optional
        Angle flags of the controller's states (default: the plant's, plus ``False`` for ``vsp``).
    estimator_model : {"accel", "speed_loop"}
        The drive in the ``kalman`` filter's model (:func:`estimator_model`).

    Returns
    -------
    casadi.Function
        Inputs: ``S`` (carried state, see :class:`Apparatus`), per step ``x_ref (n_ctrl)``, ``u_ref (1)``,
        ``K (n_ctrl)``, ``exo (nq + 2 n)`` = noise of each encoder, velocity jumps, added accelerations;
        constants ``p``, ``dt``, ``tau``, ``v_max``, ``a_max``, ``track``, ``feedback``, ``u_min``,
        ``u_max``, ``res (nq)``, ``alpha``, and of the ``kalman`` estimator (unused by the others)
        ``p_est`` (the design's parameters), ``est_tau``, ``est_q (nq)`` (unmodelled acceleration
        std, links then cart), ``est_r (nq)`` (variance of each raw reading). Outputs: ``S_next``,
        ``u``, ``xhat (n_ctrl)``, ``a`` (cart acceleration at the start of the period).
    """
    if drive not in DRIVES:
        raise ConfigError(f"unknown drive {drive!r}; valid: {', '.join(DRIVES)}")
    if velocity not in VELOCITY_ESTIMATORS:
        raise ConfigError(f"unknown velocity estimator {velocity!r}")
    if estimator_model not in ESTIMATOR_MODELS:
        raise ConfigError(f"unknown estimator model {estimator_model!r}; valid: {', '.join(ESTIMATOR_MODELS)}")
    n = plant.n_states
    if plant.n_inputs != 1:
        raise ShapeError("the apparatus drives plants with one input (the cart acceleration)")
    if n_ctrl not in (n, n + 1):
        raise ShapeError(f"the controller must have {n} or {n + 1} states, got {n_ctrl}")
    lay = _layout(plant, n_ctrl, velocity, delay)
    flags = list(controller_angles) if controller_angles is not None else [*plant.angle_states, False][:n_ctrl]
    S = ca.SX.sym("S", lay.size)
    sl = lay.slices()
    x = S[sl["x"]]
    vsp = S[sl["vsp"]][0]
    k = S[sl["k"]][0]
    failed = S[sl["failed"]][0]
    mem = {"ylast": S[sl["ylast"]], "vest": S[sl["vest"]], "buf": S[sl["buf"]]}
    xr = ca.SX.sym("xr", n_ctrl)
    ur = ca.SX.sym("ur", 1)
    Kv = ca.SX.sym("K", n_ctrl)
    exo = ca.SX.sym("exo", lay.nq + 2 * n)
    p = ca.SX.sym("p", int(plant.p_sym.numel()))
    dt = ca.SX.sym("dt")
    tau = ca.SX.sym("tau")
    vmax = ca.SX.sym("vmax")
    amax = ca.SX.sym("amax")
    track = ca.SX.sym("track")
    fb = ca.SX.sym("fb")
    umin = ca.SX.sym("umin", 1)
    umax = ca.SX.sym("umax", 1)
    res = ca.SX.sym("res", lay.nq)
    alpha = ca.SX.sym("alpha")
    p_est = ca.SX.sym("p_est", int(plant.p_sym.numel()))
    est_tau = ca.SX.sym("est_tau")
    est_q = ca.SX.sym("est_q", lay.nq)
    est_r = ca.SX.sym("est_r", lay.nq)
    est = _KalmanInputs(plant, estimator_model, p_est, est_tau, est_q, est_r)

    noise = exo[0 : lay.nq]
    jump = exo[lay.nq : lay.nq + n]
    accd = exo[lay.nq + n :]
    xhat, mem_next = _sensor_side(lay, mem, x, noise, res, dt, alpha, est)
    xc = ca.vertcat(xhat, vsp) if n_ctrl == n + 1 else xhat
    u = _control(flags, xc, xr, ur, Kv, fb, umin, umax)
    mem_next["vest"] = _with_command(lay, mem_next["vest"], u, vsp)

    xs = x + jump
    vs = vsp
    h = dt / substeps
    _, _, a0 = _drive_rhs(plant, drive, xs, vs, u, p, tau, vmax, amax, accd)
    for _ in range(substeps):  # u held over the period
        xs, vs = rk4_step(lambda c, y: _drive_rhs(plant, drive, y[0], y[1], u, p, tau, vmax, amax, accd)[:2], (xs, vs), h)
    if drive == "speed_loop":
        vs = ca.fmin(ca.fmax(vs, -vmax), vmax)
    cart = xs[plant.state_index("x")]
    hit = ca.fabs(cart) > track
    x_next = ca.if_else(failed > 0, x, xs)
    vs_next = ca.if_else(failed > 0, vsp, vs)
    failed_next = ca.if_else(failed > 0, failed, ca.if_else(hit, k + 1.0, 0.0))
    S_next = ca.vertcat(x_next, vs_next, k + 1.0, failed_next, mem_next["ylast"], mem_next["vest"], mem_next["buf"])
    est_key = f"_{estimator_model}" if velocity == "kalman" else ""
    name = f"apparatus_{plant.structure_key}_{n_ctrl}_{drive}_{velocity}{est_key}_{delay}_{substeps}"
    return ca.Function(
        name,
        [S, xr, ur, Kv, exo, p, dt, tau, vmax, amax, track, fb, umin, umax, res, alpha, p_est, est_tau, est_q, est_r],
        [S_next, u, xc, a0],
        [
            "S", "x_ref", "u_ref", "K", "exo", "p", "dt", "tau", "v_max", "a_max", "track", "feedback", "u_min", "u_max",
            "res", "alpha", "p_est", "est_tau", "est_q", "est_r",
        ],
        ["S_next", "u", "xhat", "a"],
    )


def sensor_step_function(plant: System, *, velocity: str, delay: int, estimator_model: str = "accel") -> ca.Function:
    """The sensor side alone: ``(mem, x_true, noise, res, dt, alpha, u, vsp, p_est, est_tau, est_q, est_r) -> (mem_next, xhat)``.

    ``mem`` is ``[ylast (nq), vest, buffer]`` as in the apparatus state (used by :func:`run_sensors`
    and by external plants); ``u`` and ``vsp`` are the command and set-point of the period (the
    ``kalman`` filter predicts with them; the other estimators ignore them and the last four inputs,
    see :func:`apparatus_step_function`).
    """
    if velocity not in VELOCITY_ESTIMATORS:
        raise ConfigError(f"unknown velocity estimator {velocity!r}; valid: {', '.join(VELOCITY_ESTIMATORS)}")
    if estimator_model not in ESTIMATOR_MODELS:
        raise ConfigError(f"unknown estimator model {estimator_model!r}; valid: {', '.join(ESTIMATOR_MODELS)}")
    lay = _layout(plant, plant.n_states, velocity, delay)
    nmem = lay.nq + lay.nv + lay.delay * lay.nb
    M = ca.SX.sym("mem", nmem)
    mem = {"ylast": M[0 : lay.nq], "vest": M[lay.nq : lay.nq + lay.nv], "buf": M[lay.nq + lay.nv :]}
    x = ca.SX.sym("x", lay.n)
    noise = ca.SX.sym("noise", lay.nq)
    res = ca.SX.sym("res", lay.nq)
    dt = ca.SX.sym("dt")
    alpha = ca.SX.sym("alpha")
    u = ca.SX.sym("u", 1)
    vsp = ca.SX.sym("vsp")
    p_est = ca.SX.sym("p_est", int(plant.p_sym.numel()))
    est_tau = ca.SX.sym("est_tau")
    est_q = ca.SX.sym("est_q", lay.nq)
    est_r = ca.SX.sym("est_r", lay.nq)
    est = _KalmanInputs(plant, estimator_model, p_est, est_tau, est_q, est_r)
    xhat, nxt = _sensor_side(lay, mem, x, noise, res, dt, alpha, est)
    M_next = ca.vertcat(nxt["ylast"], _with_command(lay, nxt["vest"], u, vsp), nxt["buf"])
    est_key = f"_{estimator_model}" if velocity == "kalman" else ""
    name = f"sensors_{plant.structure_key}_{velocity}{est_key}_{delay}"
    return ca.Function(name, [M, x, noise, res, dt, alpha, u, vsp, p_est, est_tau, est_q, est_r], [M_next, xhat])


# ----------------------------------------------------------------------------------------- results


ApparatusResult = ClosedLoopRun
"""A run on the apparatus: a :class:`~swingup.simulation.result.ClosedLoopRun` (one type for every simulator)."""


# ---------------------------------------------------------------------------------------- the runner


@dataclass(frozen=True)
class RunInputs:
    """The per-run inputs of the compiled loop (internal to :mod:`swingup.simulation.batch`)."""

    S0: np.ndarray
    exo: np.ndarray | None
    consts: list[Any]


def check_apparatus_size(
    plant: System,
    scenario: Scenario,
    *,
    n_ctrl: int,
    n_steps: int,
    estimator_model: str = "accel",
    kernel: bool = True,
    max_bytes: float | None = None,
    max_steps: float | None = None,
) -> None:
    """Refuse a run of the apparatus that is larger than the limits, before anything is built.

    Checked from the sizes alone: the measurement delay against the run, the arrays of one recorded
    run (their rows grow with the delay buffer), the integrator steps (``n_steps`` times
    ``substeps``) and, with ``kernel``, the size of the compiled step, which unrolls the substeps and
    the delay (its operations are extrapolated from builds at delay 0 and 1, substeps 1 and 2).

    Parameters
    ----------
    plant : System
        The plant model (without the speed loop).
    scenario : Scenario
    n_ctrl : int
        States of the controller (``n``, or ``n + 1`` for an actuator-aware design).
    n_steps : int
        Control periods of the run.
    estimator_model : {"accel", "speed_loop"}
        The drive in the ``kalman`` filter's model.
    kernel : bool
        Also check the compiled step.
    max_bytes, max_steps : float, optional
        The limits (default: those in force, :func:`swingup.resource_limits`).

    Raises
    ------
    ConfigError
        For a delay that is not shorter than the run.
    ResourceLimitError
        For a run or a compiled step larger than the limits.
    """
    s = scenario.sensors
    delay, substeps = int(s.delay), int(scenario.substeps)
    if delay >= n_steps:
        raise ConfigError(
            f"a measurement delay of {format_count(delay)} samples is not shorter than the run ({format_count(n_steps)} samples): "
            "the controller would never see a measurement; lower the delay"
        )
    n = plant.n_states
    lay = _layout(plant, n_ctrl, s.velocity, delay)
    # grid; controller tables sampled and copied; noise and disturbances (twice); the recorded carried
    # state (twice: the loop's output and the assembled result); the per-step outputs
    row = 1 + 2 * (2 * n_ctrl + 1) + 2 * (lay.nq + 2 * n) + 2 * lay.size + n_ctrl + 2 + lay.nq
    what = f"the apparatus run ({format_count(n_steps)} steps"
    check_budget(
        f"{what}, a carried state of {format_count(lay.size)} values with the delay of {format_count(delay)} samples)",
        8.0 * (n_steps + 1) * row,
        "shorten the run or lower the delay",
        limit=max_bytes,
    )
    check_budget(f"{what} x {substeps} substeps)", float(n_steps) * substeps, "lower substeps or shorten the run", limit=max_steps, kind="work")
    if kernel and (delay > 1 or substeps > 2):

        def ops(delay: int, substeps: int) -> int:
            return apparatus_step_function(
                plant, n_ctrl=n_ctrl, drive=scenario.drive.kind, velocity=s.velocity, delay=delay, substeps=substeps,
                estimator_model=estimator_model,
            ).n_instructions()

        size = linear_ops(ops, {"delay": 0, "substeps": 1}, {"delay": delay, "substeps": substeps})
        check_budget(
            f"the compiled step of the apparatus (delay {format_count(delay)} samples, {substeps} substeps, "
            f"{s.velocity} velocities: about {format_count(size)} operations)",
            size * COMPILE_BYTES_PER_OP,
            "lower the delay or substeps",
            limit=max_bytes,
        )


class Apparatus:
    """A design on the apparatus: the compiled loop, the controller tables and the scenario.

    Parameters
    ----------
    plant : System
        The plant model without the speed loop (the cart-pendulum family); its nominal parameters
        are the design's; a speed-loop design model is accepted and reduced to its base.
    controller : TwoDofController
        Designed on ``plant`` (``n`` states) or on its speed-loop model (``n + 1`` states, the last
        ``vsp``).
    scenario : Scenario
    track : float
        Half-length of the track (overridden by ``scenario.track``).
    t_end : float
        Length of the run (overridden by ``scenario.t_end``).
    dt : float
        Control period (the tables' grid).
    max_bytes, max_steps : float, optional
        Limits of the run's arrays and compiled step (bytes) and of its integrator steps (default: the
        limits in force, :func:`swingup.resource_limits`); see :func:`check_apparatus_size`.

    The carried state of the loop is ``S = [x (n), vsp, k, failed, ylast (nq), vest, buffer]``:
    ``failed`` holds ``k + 1`` of the step at which a stop was hit (0 while running).
    """

    def __init__(
        self,
        plant: System,
        controller: TwoDofController,
        scenario: Scenario,
        *,
        track: float | None,
        t_end: float,
        dt: float = 1e-3,
        max_bytes: float | None = None,
        max_steps: float | None = None,
    ) -> None:
        self.design_plant = base_model(plant)
        self.plant = self.design_plant
        n = self.plant.n_states
        nc = controller.n_states
        if nc not in (n, n + 1):
            raise ShapeError(f"the controller has {nc} states; the plant {n} (or {n + 1} with vsp)")
        if nc == n + 1 and scenario.drive.kind != "speed_loop":
            raise ConfigError("a design on the speed-loop model (with vsp) needs the speed_loop drive")
        if controller.n_inputs != 1:
            raise ShapeError("the apparatus drives one input")
        self.controller = controller
        self.scenario = scenario
        self.dt = float(dt)
        self.t_end = float(scenario.t_end if scenario.t_end is not None else t_end)
        tr = scenario.track if scenario.track is not None else track
        self.track = float("inf") if tr is None else float(tr)
        self.n_ctrl = nc
        s = scenario.sensors
        self.layout = _layout(self.plant, nc, s.velocity, s.delay)
        if s.velocity == "kalman":
            self.estimator_model, self.estimator_tau = estimator_model(
                plant, s, aware_tau=scenario.drive.tau if nc == n + 1 else None
            )
            if self.estimator_model == "speed_loop" and scenario.drive.kind != "speed_loop":
                raise ConfigError("kalman_tau (the speed loop in the estimator's model) needs the speed_loop drive")
        else:
            self.estimator_model, self.estimator_tau = "accel", 1.0
        self.max_bytes = current_limit("memory", max_bytes)
        self.max_steps = current_limit("work", max_steps)
        size = {
            "n_ctrl": nc, "estimator_model": self.estimator_model, "max_bytes": self.max_bytes, "max_steps": self.max_steps,
        }
        steps = grid_steps(self.t_end, self.dt, what="the run length t_end", step="dt")
        check_apparatus_size(self.plant, scenario, n_steps=steps, kernel=False, **size)
        self.t = uniform_grid(self.t_end, self.dt, what="the run length t_end", step="dt")
        self.n_steps = self.t.size - 1
        xr, ur, K = controller.sample(self.t)
        self.x_ref = xr
        self.u_ref = ur
        self._tables = [
            np.ascontiguousarray(xr[:-1]),
            np.ascontiguousarray(ur[:-1]),
            np.ascontiguousarray(K[:-1].reshape(self.t.size - 1, -1)),
        ]
        key = f"apparatus_{nc}_{scenario.drive.kind}_{s.velocity}_{self.estimator_model}_{s.delay}_{scenario.substeps}"

        def build() -> StepLoop:
            check_apparatus_size(self.plant, scenario, n_steps=self.n_steps, **size)  # the compiled step
            return StepLoop(
                apparatus_step_function(
                    self.plant,
                    n_ctrl=nc,
                    drive=scenario.drive.kind,
                    velocity=s.velocity,
                    delay=s.delay,
                    substeps=scenario.substeps,
                    controller_angles=controller.angle_mask.tolist(),
                    estimator_model=self.estimator_model,
                )
            )

        self.loop: StepLoop = self.plant.kernel(key, build)
        self._exo_size = self.layout.nq + 2 * n
        self._disturbance_exo = self._disturbances()

    # -------------------------------------------------------------- per-run pieces
    @property
    def nominal_params(self) -> np.ndarray:
        """The design's parameter vector of the plant."""
        return self.design_plant.param_values

    def params_with(self, mismatch: Mapping[str, float] | None = None) -> np.ndarray:
        """The plant's parameters with relative deviations ``{name: rel}``."""
        pv = self.nominal_params.copy()
        for k, v in dict(self.scenario.mismatch if mismatch is None else mismatch).items():
            if k not in self.plant.param_names:
                raise ConfigError(f"unknown parameter {k!r} in the mismatch; valid: {', '.join(self.plant.param_names)}")
            pv[self.plant.param_names.index(k)] *= 1.0 + float(v)
        return pv

    def x0_with(self, offset: Mapping[str, float] | np.ndarray | None = None) -> np.ndarray:
        """The start state: the reference's plus ``offset`` (mapping by state name or an (n,) array)."""
        n = self.plant.n_states
        x0 = self.x_ref[0, :n].copy()
        off = self.scenario.x0_offset if offset is None else offset
        if isinstance(off, Mapping):
            for k, v in off.items():
                if k not in self.plant.state_names:
                    raise ConfigError(f"unknown state {k!r} in the initial offset; valid: {', '.join(self.plant.state_names)}")
                x0[self.plant.state_names.index(k)] += float(v)
        else:
            x0 = x0 + as_vector(off, n, "x0 offset")
        return x0

    def _disturbances(self) -> np.ndarray | None:
        dist = self.scenario.disturbances
        if not dist:
            return None
        n, nq = self.plant.n_states, self.layout.nq
        exo = np.zeros((self.n_steps, self._exo_size))
        self.scenario.check_names(self.plant, self.n_steps * self.dt)
        for d in dist:
            i = self.plant.state_names.index(d.state)
            k0 = int(round(d.time / self.dt))
            if d.kind == "impulse":
                exo[k0, nq + i] += d.value
            else:
                k1 = self.n_steps if d.duration is None else min(self.n_steps, k0 + int(round(d.duration / self.dt)))
                exo[k0:k1, nq + n + i] += d.value
        return exo

    def noise(self, rng: np.random.Generator) -> np.ndarray:
        """White measurement noise of every encoder for every step, (n_steps, nq)."""
        s = self.scenario.sensors
        sd = np.full(self.layout.nq, s.angle_noise)
        sd[-1] = s.cart_noise
        return rng.standard_normal((self.n_steps, self.layout.nq)) * sd

    def resolutions(self) -> np.ndarray:
        """One count of every encoder (0: exact)."""
        s = self.scenario.sensors
        res = np.full(self.layout.nq, s.angle_resolution)
        res[-1] = s.cart_resolution or 0.0
        return res

    def initial_state(self, x0: np.ndarray) -> np.ndarray:
        """The carried state at ``t = 0``: sensors initialised with the noise-free reading of ``x0``."""
        lay = self.layout
        S = np.zeros(lay.size)
        sl = lay.slices()
        S[sl["x"]] = x0
        S[sl["vsp"]] = x0[self.plant.state_index("dx")]
        y0 = _measure_numpy(lay, x0, self.resolutions())
        S[sl["ylast"]] = y0
        if lay.velocity == "kalman":
            S[sl["vest"]] = _kalman_memory(lay, y0, float(S[sl["vsp"]][0]), kalman_measurement_variance(self.scenario.sensors, lay.nq))
        if lay.delay:
            slot = np.concatenate([y0, x0[list(lay.vel)]]) if lay.velocity == "exact" else y0
            S[sl["buf"]] = np.tile(slot, lay.delay)
        return S

    def run_inputs(
        self,
        *,
        params: np.ndarray | None = None,
        tau: float | None = None,
        x0: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        noise: np.ndarray | None = None,
    ) -> RunInputs:
        """The inputs of one run (defaults: the scenario's mismatch, ``tau`` and offset)."""
        pv = self.params_with() if params is None else np.asarray(params, dtype=float)
        x0v = self.x0_with() if x0 is None else np.asarray(x0, dtype=float)
        exo = self._disturbance_exo
        if noise is None and self.scenario.sensors.noisy:
            noise = self.noise(rng if rng is not None else np.random.default_rng(0))
        if noise is not None:
            base = np.zeros((self.n_steps, self._exo_size)) if exo is None else exo.copy()
            base[:, : self.layout.nq] += noise
            exo = base
        drv = self.scenario.drive
        cu = self.controller
        inf = float("inf")
        consts: list[Any] = [
            pv,
            self.dt,
            float(drv.tau if tau is None else tau),
            drv.v_max if drv.v_max is not None else inf,
            drv.a_max if drv.a_max is not None else inf,
            self.track,
            1.0 if cu.feedback else 0.0,
            cu.u_min if cu.u_min is not None else np.array([-inf]),
            cu.u_max if cu.u_max is not None else np.array([inf]),
            self.resolutions(),
            math.exp(-self.dt / self.scenario.sensors.filter_tc),
            *self.estimator_consts(),
        ]
        return RunInputs(self.initial_state(x0v), exo, consts)

    def estimator_consts(self) -> list[Any]:
        """The ``kalman`` constants of the loop: design parameters, model ``tau``, process std, reading variances."""
        s, nq = self.scenario.sensors, self.layout.nq
        return [
            self.nominal_params.copy(),
            float(self.estimator_tau),
            kalman_process_std(s, nq),
            kalman_measurement_variance(s, nq),
        ]

    def _exo_array(self, ri: RunInputs) -> np.ndarray:
        return ri.exo if ri.exo is not None else np.zeros(self._exo_size)

    def execute(self, ri: RunInputs, *, record: bool = True) -> tuple[np.ndarray, np.ndarray | None, list[np.ndarray]]:
        """Run the compiled loop on prepared inputs: ``(S_final, S_history, [u, xhat, a])``."""
        return self.loop(ri.S0, [*self._tables, self._exo_array(ri), *ri.consts], self.n_steps, record=record)

    def result(self, ri: RunInputs, states: np.ndarray, outs: list[np.ndarray], wall: float = 0.0, **info: Any) -> ApparatusResult:
        """Assemble an :class:`ApparatusResult` from a recorded run."""
        sl = self.layout.slices()
        S = np.vstack([ri.S0, states])
        u = np.vstack([outs[0], outs[0][-1:]])
        xhat = np.vstack([outs[1], outs[1][-1:]])
        a = np.vstack([outs[2], outs[2][-1:]])
        failed = float(S[-1, sl["failed"]][0])
        failed_at = None if failed == 0 else float(self.t[int(failed)])
        names = self.plant.state_names
        ctrl_names = names + ((SPEED_STATE,) if self.n_ctrl == self.plant.n_states + 1 else ())
        return self.run_record(x=S[:, sl["x"]], u=u, xhat=xhat, applied=a, drive_state=S[:, sl["vsp"]], failed_at=failed_at,
                               ctrl_names=ctrl_names, wall=wall, info=info)

    def run_record(
        self,
        *,
        x: np.ndarray,
        u: np.ndarray,
        xhat: np.ndarray,
        applied: np.ndarray,
        drive_state: np.ndarray,
        failed_at: float | None,
        ctrl_names: tuple[str, ...],
        wall: float = 0.0,
        info: Any = None,
    ) -> ClosedLoopRun:
        """A :class:`~swingup.simulation.result.ClosedLoopRun` of this apparatus from a run's arrays."""
        n = self.plant.n_states
        return ClosedLoopRun(
            t=self.t,
            x=x,
            u=u,
            x_ref=self.x_ref,
            u_ref=self.u_ref,
            closed_loop=bool(self.controller.feedback),
            states=self.plant.states,
            inputs=self.plant.inputs,
            criteria=self.scenario.criteria,
            wall_time=wall,
            info=dict(info or {}),
            horizon=self.controller.horizon,
            x_end=self.controller.x_ref[-1, :n],
            dt=self.dt,
            xhat=xhat,
            ctrl_names=ctrl_names,
            drive_state=drive_state,
            drive_names=(SPEED_STATE,),
            applied=applied,
            track=self.track,
            failed_at=failed_at,
        )

    def run(
        self,
        *,
        params: np.ndarray | None = None,
        tau: float | None = None,
        x0: np.ndarray | None = None,
        rng: np.random.Generator | None = None,
        seed: int | None = None,
    ) -> ApparatusResult:
        """One run (defaults: the scenario's mismatch, ``tau``, offset; noise from ``seed`` or ``rng``)."""
        t0 = time.perf_counter()
        if rng is None:
            rng = np.random.default_rng(seed)
        ri = self.run_inputs(params=params, tau=tau, x0=x0, rng=rng)
        _, states, outs = self.execute(ri)
        if states is None:  # pragma: no cover - execute records the states
            raise RuntimeError("internal: the apparatus loop recorded no states")
        return self.result(ri, states, outs, time.perf_counter() - t0)


def _measure_numpy(lay: _Layout, x: np.ndarray, res: np.ndarray) -> np.ndarray:
    out = np.empty(lay.nq)
    prev = 0.0
    acc = 0.0
    for j, i in enumerate(lay.pos):
        if j < lay.nq - 1:
            rel = x[i] - prev
            prev = x[i]
            acc += res[j] * np.floor(rel / res[j] + 0.5) if res[j] > 0 else rel
            out[j] = acc
        else:
            out[j] = res[j] * np.floor(x[i] / res[j] + 0.5) if res[j] > 0 else x[i]
    return out


def simulate_apparatus(
    design: Any,
    scenario: Scenario | None = None,
    *,
    seed: int | None = 0,
    params: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    max_bytes: float | None = None,
    max_steps: float | None = None,
) -> ApparatusResult:
    """Run a :class:`~swingup.pipeline.Design` on the apparatus.

    Parameters
    ----------
    design : swingup.pipeline.Design
        Designed on a cart-pendulum model or on its speed-loop model (actuator-aware).
    scenario : Scenario, optional
        Default: the ideal drive with exact sensors (the model-in-the-loop run).
    seed : int, optional
        Seed of the measurement noise.
    params, x0 : ndarray, optional
        Override the plant's parameter vector (of the model without the speed loop) and start state.
    max_bytes, max_steps : float, optional
        Limits of the run (see :class:`Apparatus`).

    Returns
    -------
    ApparatusResult

    Examples
    --------
    >>> from swingup.pipeline import design
    >>> from swingup.simulation.apparatus import Scenario, simulate_apparatus
    >>> res = simulate_apparatus(design("paper"), Scenario.paper_rig(tau=0.01))
    >>> res.success
    True
    """
    apparatus = apparatus_for(design, scenario or Scenario(), max_bytes=max_bytes, max_steps=max_steps)
    return apparatus.run(params=params, x0=x0, seed=seed)


def apparatus_for(design: Any, scenario: Scenario, *, max_bytes: float | None = None, max_steps: float | None = None) -> Apparatus:
    """The :class:`Apparatus` of a design and a scenario (``max_bytes``, ``max_steps``: its limits)."""
    case = design.case
    return Apparatus(
        design.system, design.controller(), scenario, track=case.track, t_end=case.t_end, dt=case.dt,
        max_bytes=max_bytes, max_steps=max_steps,
    )


def run_sensors(
    plant: System,
    sensors: Sensors,
    X: np.ndarray,
    dt: float,
    *,
    rng: np.random.Generator | None = None,
    u: np.ndarray | None = None,
    vsp: np.ndarray | None = None,
) -> np.ndarray:
    """What the controller would see of a given true state sequence.

    Parameters
    ----------
    plant : System
        A cart-pendulum model (for the state layout; for ``kalman`` also the filter's model at its
        parameter values, with the speed loop when it is a speed-loop model).
    sensors : Sensors
    X : ndarray (M, n)
        True states at the samples.
    dt : float
        Sample period.
    rng : numpy.random.Generator, optional
        For the noise (default: seed 0).
    u : ndarray (M,), optional
        ``kalman``: the command held over ``[t_k, t_k+1)`` (required).
    vsp : ndarray (M,), optional
        ``kalman`` with a speed loop in the model: the set-point at ``t_k`` (required then).

    Returns
    -------
    ndarray (M, n)
        The estimates (row ``k`` is what the controller uses at sample ``k``); the sensors start from
        the noise-free reading of ``X[0]``.
    """
    model, est_tau = estimator_model(plant, sensors) if sensors.velocity == "kalman" else ("accel", 1.0)
    plant = base_model(plant)
    X = np.atleast_2d(np.asarray(X, dtype=float))
    if X.ndim != 2 or X.shape[1] != plant.n_states:
        raise ShapeError(f"X must have shape (M, {plant.n_states}), got {X.shape}")
    m = X.shape[0]

    def per_sample(v: np.ndarray | None, what: str) -> np.ndarray:
        if v is None:
            if sensors.velocity == "kalman" and (what == "u" or model == "speed_loop"):
                raise ConfigError(f"the kalman estimator needs {what} at every sample (run_sensors(..., {what}=...))")
            return np.zeros(m)
        arr = np.asarray(v, dtype=float).reshape(-1)
        if arr.size != m:
            raise ShapeError(f"{what} must have one entry per sample ({m}), got {np.asarray(v).shape}")
        return arr

    U = per_sample(u, "u")
    V = per_sample(vsp, "vsp")
    lay = _layout(plant, plant.n_states, sensors.velocity, sensors.delay)
    fun = sensor_step_function(plant, velocity=sensors.velocity, delay=sensors.delay, estimator_model=model)
    res = np.full(lay.nq, sensors.angle_resolution)
    res[-1] = sensors.cart_resolution or 0.0
    sd = np.full(lay.nq, sensors.angle_noise)
    sd[-1] = sensors.cart_noise
    rng = rng if rng is not None else np.random.default_rng(0)
    noise = rng.standard_normal((m, lay.nq)) * sd
    y0 = _measure_numpy(lay, X[0], res)
    r = kalman_measurement_variance(sensors, lay.nq)
    vest0 = _kalman_memory(lay, y0, float(V[0]), r) if lay.velocity == "kalman" else np.zeros(lay.nv)
    mem = [y0, vest0]
    if lay.delay:
        slot = np.concatenate([y0, X[0, list(lay.vel)]]) if lay.velocity == "exact" else y0
        mem.append(np.tile(slot, lay.delay))
    M0 = np.concatenate(mem)
    # the carried state is the sensor memory; the true states are per-step inputs
    loop = StepLoop(fun, compile=False)
    alpha = math.exp(-dt / sensors.filter_tc)
    est = [plant.param_values.copy(), float(est_tau), kalman_process_std(sensors, lay.nq), r]
    _, _, outs = loop(M0, [X, noise, res, float(dt), alpha, U[:, None], V[:, None], *est], m, record=False)
    return outs[0]
