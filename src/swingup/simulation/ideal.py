"""Model-in-the-loop simulation: the 2-DOF controller on the nonlinear plant at a fixed step.

At each step ``t_k = k dt`` the controller computes ``u_k`` from the state ``x_k`` and its tables at
``t_k`` (:mod:`swingup.control`); ``u_k`` is held over ``[t_k, t_{k+1})`` (zero-order hold) while the
plant is integrated by the classical 4th-order Runge-Kutta method (``substeps`` steps of
``dt / substeps``). The whole loop runs compiled (:mod:`swingup.codegen`).
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from .._util.checks import as_vector
from .._util.grid import grid_steps, uniform_grid
from .._util.limits import COMPILE_BYTES_PER_OP, check_budget, format_count, linear_ops
from ..codegen.steploop import StepLoop
from ..control.law import law_function
from ..control.tables import TwoDofController
from ..errors import ShapeError
from ..models.integrators import rk4_step
from ..models.system import System
from .result import ClosedLoopRun, SuccessCriteria

SimulationResult = ClosedLoopRun
"""The run of :func:`simulate`: a :class:`~swingup.simulation.result.ClosedLoopRun` (one type for every simulator)."""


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
    xk = held_input_step(system, x, u, p, dt, substeps)
    name = f"closed_loop_{system.structure_key}_{substeps}"
    return ca.Function(name, [x, xr, ur, Kv, p, dt, fb, umin, umax], [xk, u])


def held_input_step(system: System, x: ca.SX, u: ca.SX, p: ca.SX, dt: ca.SX | float, substeps: int) -> ca.SX:
    """The plant's state after one control period ``dt`` with ``u`` held (zero-order hold):
    ``substeps`` RK4 steps of ``dt / substeps``, the plant step of :func:`simulate`."""
    f = system.casadi_f
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        xk = rk4_step(lambda c, xx: f(xx, u, p), xk, h)
    return xk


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
    ClosedLoopRun
        Judged by ``criteria`` (default :meth:`SuccessCriteria.design`) against the reference's end
        state at the horizon.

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
    return ClosedLoopRun(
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
        horizon=controller.horizon,
        x_end=controller.x_ref[-1],
        dt=dt,
    )
