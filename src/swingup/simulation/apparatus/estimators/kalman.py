"""An extended Kalman filter on the design model: the rates from the dynamics, the encoders correct the drift.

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
  (known exactly), through a *model drive* (:meth:`Kalman.model_drive`): for a design on the
  speed-loop model (actuator-aware) the speed loop with the design's ``tau``, fed the controller's
  own set-point ``vsp``; for a plain design the ideal drive (``u`` is the cart acceleration), or
  with ``kalman_tau`` the speed loop with that ``tau``.
* **prediction** from ``t_{k-1}`` to ``t_k``: the mean by one RK4 step of the model with ``u_{k-1}``
  held (the plant's own integrator), the covariance ``P <- F P F' + Q`` with
  ``F = I + A dt + (A dt)^2 / 2``, ``A = df/dx`` at the previous estimate (the second-order
  transition matrix; its error ``(|A| dt)^3 / 6`` is far below the uncertainty it propagates).
* **process noise** ``Q`` (the tunables): an unmodelled input acceleration (the cart's), constant
  over a period, of standard deviation ``kalman_accel_cart`` (m/s^2), entering through the input
  direction ``B = df/da`` (so it moves the links as a real cart acceleration would: a drive lag or
  a wrong ``tau`` is of this kind), and an independent unmodelled acceleration of every other
  measured coordinate (each link) of standard deviation ``kalman_accel_angle`` (rad/s^2; parameter
  mismatch). A term ``w`` held over ``dt`` enters the state as ``g w`` with
  ``g = B dt + A B dt^2 / 2``. Larger values trust the encoders more (less lag after a model error,
  more quantisation noise in the rates).
* **correction** with the raw encoder readings, one at a time (their errors are independent): each
  encoder's own reading (a joint encoder's is the difference of two absolute readings), of
  variance ``q^2 / 12 + sigma^2`` (``q`` one count, uniform rounding error; ``sigma`` the
  configured white noise; a floor of :data:`KALMAN_VARIANCE_FLOOR` keeps exact sensors well
  posed); Joseph form, so ``P`` stays symmetric positive semi-definite.
* **start**: the positions of the first reading, the rates zero (the rig starts at rest) with a
  standard deviation of :data:`KALMAN_RATE0_STD`.
* **delay**: with ``delay = d`` the filter runs ``d`` samples behind, on the delayed readings, and
  the controller gets its estimate predicted forward over the last ``d`` commands (mean only), an
  estimate of the state now rather than of the state ``d`` samples ago.

The memory is ``[x_post (n), P (n (n + 1) / 2, packed lower triangle), u history (d + 1), one
history (d + 1) per state of the model drive]``. Everything is deterministic (no random draws).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from ....errors import ConfigError
from ....models.actuator import is_speed_loop_model
from ....models.integrators import rk4_step
from ....models.system import System
from ..drives import Drive
from ..drives.ideal import IdealDrive
from ..drives.speed_loop import SpeedLoop
from ..members import positive_or_none
from . import Estimator, EstimatorContext, register_estimator

KALMAN_RATE0_STD = 0.1
"""Standard deviation of the ``kalman`` filter's initial rates (rad/s, m/s): the rig starts at rest."""

KALMAN_VARIANCE_FLOOR = 1e-14
"""Added to every measurement variance of the ``kalman`` filter (exact sensors have none)."""

ESTIMATOR_MODELS = ("accel", "speed_loop")
"""The drive in the ``kalman`` filter's model (:func:`estimator_model`): ``u`` is the cart acceleration, or the speed loop."""


def packed_pairs(n: int) -> list[tuple[int, int]]:
    """The packed lower triangle of an ``n x n`` symmetric matrix, column by column."""
    return [(i, j) for j in range(n) for i in range(j, n)]


def _std(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{what} must be a positive number (the process noise of the kalman estimator, a standard deviation), got {value!r}")
    return float(value)


@dataclass(frozen=True)
class Kalman(Estimator):
    """The extended Kalman filter (see the module notes).

    Parameters
    ----------
    kalman_accel_angle : float
        Standard deviation of the unmodelled acceleration of every measured coordinate but the
        driven one (each link, rad/s^2), constant over a period.
    kalman_accel_cart : float
        Standard deviation of the unmodelled input acceleration (the cart's, m/s^2), entering the
        model through its input (it moves the links too).
    kalman_tau : float, optional
        Put the speed loop with this time constant (s) into the filter's model of a plain design
        (default: the design's model; an actuator-aware design brings its own ``tau``).
    """

    name: ClassVar[str] = "kalman"
    uses_commands: ClassVar[bool] = True

    kalman_accel_angle: float = 5.0
    kalman_accel_cart: float = 1.0
    kalman_tau: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "kalman_accel_angle", _std(self.kalman_accel_angle, "kalman_accel_angle"))
        object.__setattr__(self, "kalman_accel_cart", _std(self.kalman_accel_cart, "kalman_accel_cart"))
        object.__setattr__(self, "kalman_tau", positive_or_none(self.kalman_tau, "kalman_tau"))

    # ------------------------------------------------------------------ the model
    def model_drive(self, ctx: EstimatorContext) -> Drive:
        """The drive in the filter's model: ``kalman_tau``'s speed loop, the design's, or the ideal drive."""
        if self.kalman_tau is not None:
            return SpeedLoop(tau=self.kalman_tau)
        if ctx.design_drive is not None:
            return ctx.design_drive
        return IdealDrive()

    def drive_states(self, ctx: EstimatorContext) -> tuple[str, ...]:
        """The states of the model drive (the set-point ``vsp`` of a speed loop in the model)."""
        return tuple(self.model_drive(ctx).memory)

    def check(self, ctx: EstimatorContext) -> None:
        """The model drive's states must be the apparatus drive's (the filter is fed the real set-point)."""
        model = self.model_drive(ctx)
        missing = [m for m in model.memory if m not in ctx.drive.memory]
        if missing:
            raise ConfigError(
                f"the kalman filter's model drives through {model.name!r}, whose {', '.join(missing)} the {ctx.drive.name!r} drive "
                "does not carry: kalman_tau (the speed loop in the estimator's model) needs the speed_loop drive"
            )
        if model.requires_rate and ctx.rate_index is None:
            raise ConfigError(f"the kalman filter's model drive {model.name!r} acts on the rate the plant's input accelerates; it declares none")

    def structure_key(self, ctx: EstimatorContext) -> str:
        """``kalman_<model drive>``."""
        return f"kalman_{self.model_drive(ctx).structure_key()}"

    def _n_memory(self, ctx: EstimatorContext) -> int:
        return len(self.model_drive(ctx).memory)

    def memory_size(self, ctx: EstimatorContext) -> int:
        """``x_post``, the packed ``P``, the command history and the model drive's state histories."""
        n, d1 = ctx.plant.n_states, ctx.delay + 1
        return n + n * (n + 1) // 2 + d1 * (1 + self._n_memory(ctx))

    def inputs(self, ctx: EstimatorContext) -> dict[str, int]:
        """The design's parameters, the process and measurement noise, the model drive's parameters."""
        nq = ctx.encoders.n
        out = {"p_est": int(ctx.plant.p_sym.numel()), "q": nq, "q_input": 1, "r": nq}
        out.update({f"model_{k}": 1 for k in self.model_drive(ctx).parameter_names()})
        return out

    def measurement_variance(self, ctx: EstimatorContext) -> np.ndarray:
        """Variance of every raw encoder reading: ``q^2 / 12 + sigma^2`` plus :data:`KALMAN_VARIANCE_FLOOR`."""
        return ctx.encoders.variances(ctx.sensors) + KALMAN_VARIANCE_FLOOR

    def _driven(self, ctx: EstimatorContext) -> int | None:
        """The encoder of the coordinate the input drives (its rate is the accelerated state)."""
        r = ctx.rate_index
        enc = ctx.encoders
        return next((j for j, iv in enumerate(enc.rates) if iv == r), None) if r is not None else None

    def process_std(self, ctx: EstimatorContext) -> np.ndarray:
        """The unmodelled acceleration of every measured coordinate (the driven one's: the input's)."""
        out = np.full(ctx.encoders.n, self.kalman_accel_angle)
        j = self._driven(ctx)
        if j is not None:
            out[j] = self.kalman_accel_cart
        return out

    def values(self, ctx: EstimatorContext, dt: float) -> dict[str, np.ndarray]:
        """The design's parameters, ``q``, ``q_input``, ``r`` and the model drive's parameters."""
        out = {
            "p_est": ctx.plant.param_values.copy(),
            "q": self.process_std(ctx),
            "q_input": np.array([self.kalman_accel_cart]),
            "r": self.measurement_variance(ctx),
        }
        out.update({f"model_{k}": np.array([v]) for k, v in self.model_drive(ctx).parameters().items()})
        return out

    def initial_memory(self, ctx: EstimatorContext, y0: np.ndarray, x0: np.ndarray, drive0: np.ndarray, values: Mapping[str, np.ndarray]) -> np.ndarray:
        """At rest at the positions of the first reading; ``P`` from the readings' variances (an absolute
        reading that is a sum of relative ones has the sum of their variances, and shares them)."""
        enc = ctx.encoders
        n = ctx.plant.n_states
        r = np.asarray(values["r"], dtype=float)
        xe = np.zeros(n)
        P = np.zeros((n, n))
        for j, i in enumerate(enc.positions):
            xe[i] = y0[j]
            P[enc.rates[j], enc.rates[j]] = KALMAN_RATE0_STD**2
        chains: list[set[int]] = []
        for j in range(enc.n):  # the encoders whose readings make up reading j
            chain: set[int] = set()
            k: int | None = j
            while k is not None:
                chain.add(k)
                k = enc.references[k]
            chains.append(chain)
        for a, ia in enumerate(enc.positions):
            for b, ib in enumerate(enc.positions):
                common = sorted(chains[a] & chains[b])
                if common:
                    P[ia, ib] = float(np.sum(r[common]))
        packed = np.array([P[i, j] for i, j in packed_pairs(n)])
        d1 = ctx.delay + 1
        model = self.model_drive(ctx)
        hist = [np.full(d1, float(drive0[ctx.drive.memory.index(m)])) for m in model.memory]
        return np.concatenate([xe, packed, np.zeros(d1), *hist])

    def unpack(self, ctx: EstimatorContext, memory: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(x_post, P)`` of a memory (numbers)."""
        n = ctx.plant.n_states
        memory = np.asarray(memory, dtype=float)
        P = np.zeros((n, n))
        for idx, (i, j) in enumerate(packed_pairs(n)):
            P[i, j] = P[j, i] = memory[n + idx]
        return memory[:n].copy(), P

    def _model(self, ctx: EstimatorContext) -> ca.Function:
        """``(x, m, u, p, *drive params) -> (xdot, m_dot, A, B)`` of the filter's model (``B = df/da``)."""
        plant = ctx.plant
        model = self.model_drive(ctx)
        n = plant.n_states
        xs = ca.SX.sym("x", n)
        ms = ca.SX.sym("m", len(model.memory))
        us = ca.SX.sym("u", 1)
        ps = ca.SX.sym("p", int(plant.p_sym.numel()))
        dp = {k: ca.SX.sym(k) for k in model.parameter_names()}
        a = ca.SX.sym("a", 1)
        fa = plant.casadi_f(xs, a, ps)
        Ba = ca.jacobian(fa, a)
        r = ctx.rate_index
        a_expr, m_dot = model.nominal(xs[r] if r is not None else None, ms, us, dp)
        f = ca.substitute(fa, a, a_expr)
        B = ca.substitute(Ba, a, a_expr)
        A = ca.jacobian(f, xs)
        return ca.Function("kalman_model", [xs, ms, us, ps, *dp.values()], [f, m_dot, A, B])

    # ------------------------------------------------------------------ one period
    def update(self, ctx: EstimatorContext, memory: Any, y: Any, rates: Any, dt: Any, p: Mapping[str, Any]) -> tuple[Any, Any]:
        """Predict, correct with the readings ``y``, look ahead over the delay (the memory's command
        slots are filled by :meth:`with_command`)."""
        enc = ctx.encoders
        n, nq, d = ctx.plant.n_states, enc.n, ctx.delay
        model = self.model_drive(ctx)
        k = len(model.memory)
        tri = packed_pairs(n)
        npk = len(tri)
        xe = memory[0:n]
        packed = memory[n : n + npk]
        base = n + npk
        uh = memory[base : base + d + 1]
        mh = [memory[base + (d + 1) * (1 + c) : base + (d + 1) * (2 + c)] for c in range(k)]
        P = ca.SX.zeros(n, n)
        for idx, (i, j) in enumerate(tri):
            P[i, j] = packed[idx]
            P[j, i] = packed[idx]
        fm = self._model(ctx)
        dpar = [p[f"model_{name}"] for name in model.parameter_names()]
        p_est = p["p_est"]

        def m_at(i: int) -> Any:
            return ca.vertcat(*[h[i] for h in mh])

        def predict(x: Any, i: int) -> Any:  # one RK4 step of the model, u held, its drive state integrating it
            mi, ui = m_at(i), uh[i]
            if k == 0:
                return rk4_step(lambda c, xx: fm(xx, mi, ui, p_est, *dpar)[0], x, dt)

            def rhs(xx: Any, mm: Any) -> tuple[Any, Any]:
                out = fm(xx, mm, ui, p_est, *dpar)
                return out[0], out[1]

            return rk4_step(lambda c, yy: rhs(*yy), (x, mi), dt)[0]

        # prediction: mean by RK4, covariance by the second-order transition matrix at the last estimate
        _, _, A, B = fm(xe, m_at(0), uh[0], p_est, *dpar)
        Ah = A * dt
        F = ca.SX.eye(n) + Ah + 0.5 * (Ah @ Ah)
        xm = predict(xe, 0)
        Pm = F @ P @ F.T
        g = B * dt + (A @ B) * (dt * dt / 2)  # an unmodelled input (cart) acceleration held over the period
        Pm = Pm + p["q_input"] ** 2 * (g @ g.T)
        driven = self._driven(ctx)
        q = p["q"]
        for j in range(nq):  # an unmodelled acceleration of every other measured coordinate (each link)
            if j == driven:
                continue
            gj = ca.SX.zeros(n, 1)
            gj[enc.positions[j]] = dt * dt / 2
            gj[enc.rates[j]] = dt
            Pm = Pm + q[j] ** 2 * (gj @ gj.T)
        # correction with the raw readings one by one (independent errors), Joseph form
        r = p["r"]
        xk, Pk = xm, Pm
        for j in range(nq):
            ref = enc.references[j]
            if ref is None:
                z = y[j]
                hi = [(enc.positions[j], 1.0)]
            else:  # a relative encoder: its reading is the difference of two absolute ones
                z = y[j] - y[ref]
                hi = [(enc.positions[j], 1.0), (enc.positions[ref], -1.0)]
            Ph = sum(c * Pk[:, i] for i, c in hi)
            zhat = sum(c * xk[i] for i, c in hi)
            sj = sum(c * Ph[i] for i, c in hi) + r[j]
            K = Ph / sj
            xk = xk + K * (z - zhat)
            P1 = Pk - K @ Ph.T  # (I - K h) P
            P1h = sum(c * P1[:, i] for i, c in hi)
            Pk = P1 - P1h @ K.T + r[j] * (K @ K.T)  # (I - K h) P (I - K h)' + K r K'
        packed_next = ca.vertcat(*[(Pk[i, j] + Pk[j, i]) / 2 for i, j in tri])
        # the delayed filter's estimate carried forward over the commands since the reading
        xf = xk
        for i in range(1, d + 1):
            xf = predict(xf, i)
        partial = ca.vertcat(xk, packed_next, uh[1:], *[h[1:] for h in mh])
        return xf, partial

    def with_command(self, ctx: EstimatorContext, memory: Any, u: Any, drive_memory: Any, p: Mapping[str, Any]) -> Any:
        """The command and the drive's states of this period appended to their histories."""
        n, d = ctx.plant.n_states, ctx.delay
        model = self.model_drive(ctx)
        base = n + n * (n + 1) // 2
        parts = [memory[0:base], memory[base : base + d], u[0]]
        for c, m in enumerate(model.memory):
            parts.append(memory[base + d * (1 + c) : base + d * (2 + c)])
            parts.append(drive_memory[ctx.drive.memory.index(m)])
        return ca.vertcat(*parts)


register_estimator(Kalman)


def estimator_model(plant: System, sensors: Any, *, aware_tau: float | None = None) -> tuple[str, float]:
    """The drive in the ``kalman`` filter's model and its ``tau``: ``("accel", 1.0)`` or ``("speed_loop", tau)``.

    Parameters
    ----------
    plant : System
        The design model; a speed-loop model (:func:`~swingup.models.actuator.with_speed_loop`)
        brings its ``tau``.
    sensors : Sensors
        Its ``kalman_tau`` overrides the design's choice.
    aware_tau : float, optional
        ``tau`` of an actuator-aware controller whose ``plant`` is given without the speed loop.
    """
    kalman_tau = getattr(sensors.estimator, "kalman_tau", None)
    if kalman_tau is not None:
        return "speed_loop", float(kalman_tau)
    if is_speed_loop_model(plant):
        return "speed_loop", float(plant.params["tau"])
    if aware_tau is not None:
        return "speed_loop", float(aware_tau)
    return "accel", 1.0
