"""Model-in-the-loop simulation: the 2-DOF controller on the nonlinear plant at a fixed step.

At each step ``t_k = k dt`` the controller computes ``u_k`` from the state ``x_k`` and its tables at
``t_k`` (:mod:`swingup.control`); ``u_k`` is held over ``[t_k, t_{k+1})`` (zero-order hold) while the
plant is integrated by the classical 4th-order Runge-Kutta method (``substeps`` steps of
``dt / substeps``). The whole loop runs compiled (:mod:`swingup.codegen`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .._util.angles import wrap_angle
from .._util.checks import as_vector
from .._util.grid import grid_steps, uniform_grid
from .._util.limits import COMPILE_BYTES_PER_OP, check_budget, format_count, linear_ops
from ..codegen.steploop import StepLoop
from ..control.law import law_function
from ..control.tables import TwoDofController
from ..errors import ShapeError
from ..models.integrators import rk4_step
from ..models.system import InputInfo, StateInfo, System
from .result import state_tolerances

__all__ = [
    "SuccessCriteria",
    "SimulationResult",
    "simulate",
    "closed_loop_step_function",
    "check_simulation_size",
    "check_substeps",
    "DIVERGENCE_BOUND",
    "bounded",
]

DIVERGENCE_BOUND = 1e6
"""A run whose state or command exceeds this magnitude anywhere has diverged (a blow-up of the loop,
even while its numbers stay finite); no state of a real cart pendulum comes near it."""


def bounded(arr: np.ndarray) -> bool:
    """Finite and within :data:`DIVERGENCE_BOUND` everywhere."""
    with np.errstate(invalid="ignore"):
        return bool(np.all(np.abs(arr) <= DIVERGENCE_BOUND))


@dataclass(frozen=True)
class SuccessCriteria:
    """When a run counts as a success.

    The final state must match the reference's end within ``angle_tol`` (rad, wrapped) for angles,
    ``rate_tol`` for the rates (states that are the time derivative of another state in the model,
    :meth:`System.rate_pairs`: ``dphi_k`` and ``dx`` for the cart pendulum) and ``position_tol`` for
    every other state, and the cart must never leave the track ``|x| <= track`` (when a track is given).
    """

    angle_tol: float = 1e-3
    position_tol: float = 1e-3
    rate_tol: float = 1e-2
    track: float | None = None

    def __post_init__(self) -> None:
        for k in ("angle_tol", "position_tol", "rate_tol"):
            v = getattr(self, k)
            if not (np.isfinite(v) and v > 0):
                raise ShapeError(f"SuccessCriteria.{k} must be a positive number, got {v}")
        if self.track is not None and not (np.isfinite(self.track) and self.track > 0):
            raise ShapeError(f"SuccessCriteria.track must be a positive half-length (m) or None, got {self.track}")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A closed-loop (or open-loop) run.

    Attributes
    ----------
    t : ndarray (M+1,)
    x : ndarray (M+1, n)
        Plant states; ``x[k]`` at ``t[k]``.
    u : ndarray (M+1, m)
        Commands; ``u[k]`` is held over ``[t[k], t[k+1])`` (the last one is the command at the final time).
    x_ref, u_ref : ndarray
        The controller's reference at the sample times (held after the horizon).
    closed_loop : bool
    states : tuple of StateInfo
        What each state is (:attr:`swingup.models.System.states`): angles are wrapped, and each kind
        has its tolerance in :class:`SuccessCriteria`.
    inputs : tuple of InputInfo
        Name, unit and label of each input.
    criteria : SuccessCriteria
    wall_time : float
        Seconds spent in the simulation.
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

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``x - x_ref`` (angles wrapped), shape (M+1, n)."""
        e = self.x - self.x_ref
        e[:, self.angle_mask] = wrap_angle(e[:, self.angle_mask])
        return e

    @property
    def final_error(self) -> np.ndarray:
        """Error at the final time, shape (n,)."""
        return self.error[-1]

    @property
    def max_tracking_error(self) -> np.ndarray:
        """Per-state maximum absolute tracking error over the run, shape (n,)."""
        e = self.error
        return np.max(np.abs(e), axis=0) if np.all(np.isfinite(e)) else np.full(e.shape[1], np.inf)

    @property
    def diverged(self) -> bool:
        """Whether the state or the command became NaN/Inf or passed :data:`DIVERGENCE_BOUND`."""
        return not (bounded(self.x) and bounded(self.u))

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

    @property
    def left_track(self) -> bool:
        """Whether a position state (the cart's ``x``) ever left ``|x| <= track``."""
        pos = [i for i, st in enumerate(self.states) if st.kind == "position"]
        if self.criteria.track is None or not pos:
            return False
        return bool(np.any(np.abs(self.x[:, pos]) > self.criteria.track + 1e-9))

    @property
    def success(self) -> bool:
        """Ends at the reference's end state within the tolerances and never leaves the track."""
        if self.diverged or self.left_track:
            return False
        return bool(np.all(np.abs(self.final_error) <= state_tolerances(self.states, self.criteria)))

    def metrics(self, energy_weight: float = 1e-4) -> dict[str, Any]:
        """A JSON-friendly summary."""
        return {
            "closed_loop": self.closed_loop,
            "success": self.success,
            "left_track": self.left_track,
            "diverged": self.diverged,
            "final_error": dict(zip(self.state_names, map(float, self.final_error))),
            "max_tracking_error": dict(zip(self.state_names, map(float, self.max_tracking_error))),
            "cost_J": self.cost(energy_weight),
            "cost_parts": self.cost_parts(energy_weight),
            "cost_J_total_u": self.cost(energy_weight, feedback_only=False),
            "energy_weight": energy_weight,
            "cost_definition": "sum_k sum_i e_i[k]^2 + w sum_k (u[k] - u_ref[k])^2 over the samples of the run"
            " (cost_J_total_u: with the total command u[k] in the energy term)",
            "max_abs_u": float(np.max(np.abs(self.u))) if not self.diverged else float("inf"),
            "wall_time_s": self.wall_time,
        }


def closed_loop_step_function(system: System, substeps: int = 1) -> ca.Function:
    """One controller step plus ``substeps`` RK4 steps of the plant, as a CasADi function.

    Inputs: ``x (n), x_ref (n), u_ref (m), K (m n, column-major), p, dt, feedback (0/1), u_min (m),
    u_max (m)``; outputs: ``x_next (n), u (m)``.
    """
    n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
    x = ca.SX.sym("x", n)
    xr = ca.SX.sym("xr", n)
    ur = ca.SX.sym("ur", m)
    Kv = ca.SX.sym("K", m * n)
    p = ca.SX.sym("p", q)
    dt = ca.SX.sym("dt")
    fb = ca.SX.sym("fb")
    umin = ca.SX.sym("umin", m)
    umax = ca.SX.sym("umax", m)
    u = system.kernel("two_dof_law", lambda: law_function(system.angle_states, m))(x, xr, ur, Kv, fb, umin, umax)
    f = system.casadi_f
    h = dt / substeps
    xk = x
    for _ in range(substeps):  # u held over the period (zero-order hold)
        xk = rk4_step(lambda c, xx: f(xx, u, p), xk, h)
    name = f"closed_loop_{system.structure_key}_{substeps}"
    return ca.Function(name, [x, xr, ur, Kv, p, dt, fb, umin, umax], [xk, u])


def check_simulation_size(
    n: int,
    m: int,
    *,
    t_end: float,
    dt: float,
    substeps: int = 1,
    max_bytes: float | None = None,
    max_steps: float | None = None,
) -> int:
    """Check a run of :func:`simulate` against the limits from its sizes alone; returns its steps.

    The memory is the grid, the controller's tables (sampled and flattened) and the states and
    commands (recorded and assembled) of ``t_end / dt`` steps of a plant with ``n`` states and ``m``
    inputs; the work is the steps times ``substeps``.

    Raises
    ------
    ShapeError
        For ``t_end`` or ``dt`` not positive, or a ``t_end`` that ``dt`` does not divide.
    ResourceLimitError
        For a run larger than the limits.
    """
    steps = grid_steps(t_end, dt, what="t_end", step="dt")
    what = f"the simulation (t_end = {t_end:g} s at dt = {dt:g} s, {format_count(steps)} steps"
    row = 1 + 4 * n + 4 * m + 3 * m * n
    check_budget(f"{what} of {n} states)", 8.0 * (steps + 1.0) * row, "shorten t_end or raise dt", limit=max_bytes)
    check_budget(f"{what} x {substeps} substeps)", float(steps) * substeps, "lower substeps or shorten t_end", limit=max_steps, kind="work")
    return steps


def check_substeps(substeps: object) -> int:
    """``substeps`` as an ``int`` if it is a whole number >= 1, else :class:`ShapeError`."""
    if isinstance(substeps, bool) or not isinstance(substeps, (int, float, np.integer, np.floating)) or not (
        math.isfinite(substeps) and substeps >= 1 and int(substeps) == substeps
    ):
        raise ShapeError(f"substeps must be a whole number >= 1 (RK4 steps per control period), got {substeps!r}")
    return int(substeps)


def simulate(
    plant: System,
    controller: TwoDofController,
    x0: object | None = None,
    *,
    t_end: float | None = None,
    dt: float = 1e-3,
    substeps: int = 1,
    params: object | None = None,
    criteria: SuccessCriteria | None = None,
    max_bytes: float | None = None,
    max_steps: float | None = None,
) -> SimulationResult:
    """Simulate the controller on the nonlinear plant at a fixed step.

    Parameters
    ----------
    plant : System
        The plant (its nominal parameters unless ``params`` is given).
    controller : TwoDofController
        With ``feedback=False`` this is the open-loop (feed-forward only) run.
    x0 : array_like, optional
        Initial state (default: the reference's start).
    t_end : float, optional
        Final time (default: the horizon plus 2 s).
    dt : float
        Control period and output step (default 1 ms).
    substeps : int
        RK4 steps of the plant per control period.
    params : array_like, optional
        Plant parameter vector (mismatch against the design's model).
    criteria : SuccessCriteria, optional
    max_bytes, max_steps : float, optional
        Limits of the arrays (bytes) and of the integrator steps (``t_end / dt`` times ``substeps``);
        default: the limits in force (:func:`swingup.resource_limits`, 2 GiB and 1e9). The run is
        refused before anything is allocated when its estimate is over either.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ShapeError
        For a controller of another size, ``t_end`` or ``dt`` not positive, a ``t_end`` that ``dt``
        does not divide, ``substeps`` not a positive whole number.
    ResourceLimitError
        For a run larger than the limits.

    Examples
    --------
    >>> import numpy as np
    >>> from swingup.control import TwoDofController
    >>> from swingup.models import paper_pendulum
    >>> from swingup.lqr import equilibrium_lqr
    >>> sys1 = paper_pendulum()
    >>> K = equilibrium_lqr(sys1, np.zeros(4), [0.0], np.diag([10, 10, 50, 180]), 1.0).K
    >>> t = np.linspace(0.0, 1.0, 1001)
    >>> c = TwoDofController(t, np.zeros((1001, 4)), np.zeros((1001, 1)), np.repeat(K[None], 1001, 0), sys1.angle_mask)
    >>> res = simulate(sys1, c, x0=[0.05, 0, 0, 0], t_end=12.0)
    >>> bool(abs(res.x[-1, 0]) < 1e-3)
    True
    """
    t_start = time.perf_counter()
    n, m = plant.n_states, plant.n_inputs
    if controller.n_states != n or controller.n_inputs != m:
        raise ShapeError(
            f"the controller is for {controller.n_states} states / {controller.n_inputs} inputs, the plant has {n} / {m}"
        )
    substeps = check_substeps(substeps)
    x0v = controller.x_ref[0].copy() if x0 is None else as_vector(x0, n, "x0")
    t_end = controller.horizon + 2.0 if t_end is None else float(t_end)
    check_simulation_size(n, m, t_end=t_end, dt=dt, substeps=substeps, max_bytes=max_bytes, max_steps=max_steps)
    t = uniform_grid(t_end, dt, what="t_end", step="dt")
    M = t.size - 1
    pv = plant.param_values if params is None else as_vector(params, int(plant.p_sym.numel()), "params")
    xr, ur, K = controller.sample(t)
    Kflat = K.transpose(0, 2, 1).reshape(t.size, m * n)
    umin = np.full(m, -np.inf) if controller.u_min is None else controller.u_min
    umax = np.full(m, np.inf) if controller.u_max is None else controller.u_max

    def build() -> StepLoop:
        if substeps > 2:  # the step unrolls its substeps: refuse one too large to compile before building it
            ops = linear_ops(
                lambda substeps: closed_loop_step_function(plant, substeps).n_instructions(), {"substeps": 1}, {"substeps": substeps}
            )
            check_budget(
                f"the compiled step of {substeps} substeps (about {format_count(ops)} operations)",
                ops * COMPILE_BYTES_PER_OP,
                "lower substeps",
                limit=max_bytes,
            )
        return StepLoop(closed_loop_step_function(plant, substeps))

    loop = plant.kernel(f"closed_loop_{substeps}", build)
    fb = 1.0 if controller.feedback else 0.0
    _, states, outs = loop(x0v, [xr[:-1], ur[:-1], Kflat[:-1], pv, dt, fb, umin, umax], M)
    X = np.vstack([x0v, states]) if states is not None else x0v[None]
    U = np.vstack([outs[0], controller(t[-1], X[-1]) if np.all(np.isfinite(X[-1])) else np.full(m, np.nan)])
    crit = criteria or SuccessCriteria()
    return SimulationResult(
        t=t,
        x=X,
        u=U,
        x_ref=xr,
        u_ref=ur,
        closed_loop=controller.feedback,
        states=plant.states,
        inputs=plant.inputs,
        criteria=crit,
        wall_time=time.perf_counter() - t_start,
    )
