"""Direct multiple shooting at the controller's sample time, with the simulation's own integrator.

The input is held (zero-order hold) over each shooting interval, and every interval is a whole
number ``c`` of controller samples (``sample_time``, 1 ms by default). With
``input_hold="foh"`` the input is piecewise linear instead: the command of sample ``j`` of
interval ``k`` is ``u_k + (j / c) (u_{k+1} - u_k)``, on the line through the knot inputs, and it is
held over its sample (see *First-order hold* below). Inside an interval the model
is integrated exactly as :func:`swingup.simulation.simulate` integrates the plant: ``substeps``
classical Runge-Kutta steps (:func:`~swingup.models.integrators.rk4_step`) of
``sample_time / substeps`` per sample. The reference is therefore the model's own zero-order-hold
response: fed forward by the 1 kHz controller on the same model, it is reproduced at every sample to
rounding, and its linearisation per sample is what :func:`swingup.lqr.discrete.discrete_tvlqr`
designs on.

Decision variables, stage by stage, ``w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N]``; the
constraints of interval ``k`` are its gap ``(x_{k+1} - Phi_c(x_k, u_k)) / s_x = 0`` followed by the
bounded states (the track) at its ``c - 1`` inner samples, so a path bound holds at *every* sample
(the knots carry it as a variable bound). The running cost is integrated by the same Runge-Kutta
steps as a quadrature state (for the default ``u^2`` it is exact: ``h u_k^2``). This is the stage
layout an OCP-structure-exploiting solver detects: ``solver="fatrop"`` hands the same NLP to
CasADi's ``fatrop`` plugin (Riccati-based linear algebra) with ``structure_detection="auto"``;
``solver="ipopt"`` is the default (see the README's transcription benchmark for the measurement).

As in :mod:`~swingup.trajectory.transcription.hermite_simpson`, the interval's constraints, cost and
their exact first and second derivatives are small SX functions of one window
``z_k = [x_k, u_k, x_{k+1}]`` (compiled to C and cached), mapped over the intervals and assembled by
constant sparse matrices into the NLP's Jacobian, gradient and exact Hessian of the Lagrangian. The
interval's Runge-Kutta steps inline the model when they are few and the model small
(:data:`INLINE_OPS`), else they call it, so that the code grows with the steps and not with their
products. The cost grows with the samples per interval: a long hold is a large kernel (the
benchmark in the README has the numbers).

Boundary inputs: ``problem.u0`` (where given) is the first held input, the command of the samples
of the first interval, so the reference's input at ``t = 0`` is ``u0`` exactly; ``problem.uT`` is the
input from ``T`` on (the controller applies it from the sample at ``T``, where the end state is at
rest); the last held input, on ``[T - h, T)``, is free.

The dense interpolant (:class:`ShootingReference`) is, on every Runge-Kutta step, the cubic Hermite
polynomial through the step's ends and the model's derivatives there (with the step's held input).
Its defect against the dynamics falls as the third power of the step (``defect_order = 3``).

First-order hold (``input_hold="foh"``): the decision inputs are the knot values ``u_0 .. u_N``
(``u_N`` at ``T``, which is ``problem.uT`` where given), the window of interval ``k`` is
``[x_k, u_k, x_{k+1}, u_{k+1}]``, and every sample's command lies on the line between the interval's
knot inputs, as a controller that interpolates a table with rows at the knots computes it. Inside a
sample the command is held, because that is what the digital controller and
:func:`swingup.simulation.simulate` do (the law is evaluated at the sample and held over it; the
plant's Runge-Kutta stages all see that one command): an input linear *within* a sample, with the
Runge-Kutta stages at ``t, t + h/2, t + h`` seeing ``u(t)``, ``u(t + h/2)``, ``u(t + h)``, is an input no
sampled controller applies, and its reference would drift from the simulated feed-forward by the
difference. The dense reference's input is therefore the held command of each sample (its values at
the samples are the line's), and the feed-forward reproduces the reference at every sample to
rounding, as with the zero-order hold. ``fatrop`` needs the stage form ``x_{k+1} = F(x_k, u_k)`` and is
refused with it. Over intervals of several samples the first-order hold is the better input
parametrisation: the best line through knots ``h`` apart is within O(h^2) of the optimal input, so
the optimum lies above the one of commands free at every sample by O(h^4) instead of O(h^2) (paper
case, knots 10 ms apart: 17.512819 against 17.512814 free at every 1 ms; held over 10 ms 17.524564).
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..._util.limits import check_budget, format_count
from ...errors import ConfigError, ShapeError, SolverError, TransitionInfeasibleError
from ...models.integrators import rk4_step
from ...models.system import System
from ..guesses import GUESSES, GuessLike, initial_values
from ..nlp import (
    NLPSolution,
    check_solver_options,
    compile_kernels,
    input_bounds,
    ipopt_options,
    knot_bounds,
    run_ipopt,
    running_cost,
    solve_stats,
    sparsity_triplet,
    sum_matrix,
    variable_scales,
)
from ..problem import TransitionProblem
from ..refine import DefectReport
from ..result import Trajectory
from . import register_transcription

log = logging.getLogger(__name__)

SOLVERS = ("ipopt", "fatrop")
"""The NLP solvers a multiple-shooting solve can use."""

INPUT_HOLDS = ("zoh", "foh")
"""How the input runs between the knots: held (``"zoh"``) or linear between the knot inputs, sampled
and held per controller sample (``"foh"``)."""

MAX_SUBSTEPS = 16
"""The refinement doubles ``substeps`` up to this."""

INLINE_OPS = 2500
"""An interval's model evaluations (4 per Runge-Kutta step) times the model's instructions up to
which the interval kernels inline the model: faster to evaluate (about twice, the paper's pendulum
held over 20 samples), but the generated C grows with the product of the steps, so a longer
interval or a larger model calls the model instead (the double pendulum over 10 samples inlined is
4.8 MB of C, which did not compile within two minutes; with calls 0.76 MB)."""


@dataclass(frozen=True)
class ShootingOptions:
    """Options of the multiple-shooting transcription.

    Parameters
    ----------
    n_intervals : int
        Number of shooting intervals (input holds); ``T / n_intervals`` must be a whole number of
        ``sample_time``.
    mesh : ndarray, optional
        Knot times; they must be uniform on the sample grid (an explicit mesh is accepted for the
        protocol's sake; the refinement never sets one).
    sample_time : float
        The controller's sample time (s): the grid the reference is consistent with.
    substeps : int
        Runge-Kutta steps per sample (as :func:`swingup.simulation.simulate`'s ``substeps``).
    solver : {"ipopt", "fatrop"}
        The NLP solver.
    input_hold : {"zoh", "foh"}
        The input held over each interval (``"zoh"``), or linear between the knot inputs with each
        sample's command held over its sample (``"foh"``, see the module notes).
    tol, constr_viol_tol : float
        The solver's convergence and constraint-violation tolerances.
    max_iter : int
        Iteration limit.
    initial_guess : Trajectory, optional
        A previous solution to start from (any transcription's).
    ipopt_options : dict, optional
        Extra options of the solver (IPOPT's, or fatrop's inner options), passed through.
    scaling : bool
        Scale the variables and the gaps (:func:`~swingup.trajectory.nlp.variable_scales`).
    state_scale, input_scale : array_like, optional
        Explicit scales.
    guess : str or callable
        The initial guess when ``initial_guess`` is not given.
    """

    n_intervals: int = 200
    mesh: np.ndarray | None = None
    sample_time: float = 1e-3
    substeps: int = 1
    solver: str = "ipopt"
    input_hold: str = "zoh"
    tol: float = 1e-10
    constr_viol_tol: float = 1e-11
    max_iter: int = 1000
    initial_guess: Trajectory | None = None
    ipopt_options: dict[str, Any] | None = None
    scaling: bool = True
    state_scale: np.ndarray | None = None
    input_scale: np.ndarray | None = None
    guess: Any = "linear"

    def __post_init__(self) -> None:
        check_solver_options(self)
        if not (math.isfinite(self.sample_time) and self.sample_time > 0):
            raise ShapeError(f"sample_time must be a positive number of seconds, got {self.sample_time}")
        if isinstance(self.substeps, bool) or int(self.substeps) != self.substeps or self.substeps < 1:
            raise ShapeError(f"substeps must be a whole number >= 1, got {self.substeps!r}")
        if self.solver not in SOLVERS:
            raise ConfigError(f"unknown solver {self.solver!r} for multiple shooting; valid: {', '.join(SOLVERS)}")
        if self.input_hold not in INPUT_HOLDS:
            raise ConfigError(f"unknown input_hold {self.input_hold!r} for multiple shooting; valid: {', '.join(INPUT_HOLDS)}")
        if self.input_hold == "foh" and self.solver == "fatrop":
            raise ConfigError("fatrop needs the stage form x_{k+1} = F(x_k, u_k): use input_hold = 'zoh' with it, or solver = 'ipopt'")

    def replace(self, **changes: Any) -> ShootingOptions:
        """A copy with some fields changed."""
        from dataclasses import replace

        return replace(self, **changes)


NLP_BYTES_PER_STEP = 256
"""Memory per Runge-Kutta step of the horizon per squared number of states and inputs (the knots'
share of the solver's factorisation and the interval kernels' work arrays; an estimate that
refuses a horizon of millions of steps before it is built, not a measurement of every model)."""


def samples_per_interval(problem: TransitionProblem, opts: ShootingOptions) -> tuple[int, int]:
    """``(N, c)``: the number of shooting intervals and of samples in each.

    Raises
    ------
    ConfigError
        ``T / N`` is not a whole number of samples, or an explicit mesh is not uniform on the sample grid.
    """
    T, dt = problem.T, float(opts.sample_time)
    if opts.mesh is not None:
        mesh = np.asarray(opts.mesh, dtype=float)
        N = mesh.size - 1
        if mesh.ndim != 1 or N < 2 or np.max(np.abs(mesh - np.linspace(0.0, T, N + 1))) > 1e-9 * max(1.0, T):
            raise ConfigError("multiple shooting needs a uniform mesh from 0 to T: give n_intervals instead of mesh")
    else:
        N = int(opts.n_intervals)
    c = T / (N * dt)
    if abs(c - round(c)) > 1e-6 or round(c) < 1:
        raise ConfigError(
            f"multiple shooting: an interval of T / n_intervals = {T / N:g} s is not a whole number of samples of "
            f"{dt:g} s; choose n_intervals dividing T / sample_time = {T / dt:g}"
        )
    c = int(round(c))
    check_budget(
        f"the multiple-shooting optimisation ({format_count(N * c)} samples of {problem.n_states} states)",
        float(N * c * int(opts.substeps)) * NLP_BYTES_PER_STEP * (problem.n_states + problem.n_inputs) ** 2,
        "raise sample_time or lower substeps",
    )
    return N, c


# ---------------------------------------------------------------------------------------------- the interpolant
@dataclass(frozen=True, eq=False)
class ShootingReference:
    """The zero-order-hold response of a multiple-shooting solution (a
    :class:`~swingup.trajectory.reference.Reference`).

    The states at the Runge-Kutta step boundaries are those of the solution; on each step the state
    is the cubic Hermite polynomial through the two ends and the model's derivatives there (computed
    with the step's held input), and the input is the held one. At ``T`` and beyond the input is
    ``u_end`` (the problem's ``uT``, else the last held input).

    Parameters
    ----------
    t : ndarray, shape (M+1,)
        Step boundaries from 0 to ``T``.
    x : ndarray, shape (M+1, n)
        States there.
    u : ndarray, shape (M, m)
        Held input of each step.
    fa, fb : ndarray, shape (M, n)
        The model's derivative at the start and at the end of each step, with its input.
    u_end : ndarray, shape (m,)
        The input from ``T`` on.
    f_end : ndarray, shape (n,)
        The model's derivative at the end state with ``u_end`` (the derivative at ``T``).
    switches : ndarray
        The times where the held input changes: the knots (with a first-order hold every sample).
    sample_time : float
        The controller sample the reference was solved for.
    substeps : int
        Runge-Kutta steps per sample of its integration: a simulation at ``sample_time`` with as many
        ``substeps`` reproduces the reference (:meth:`swingup.pipeline.Design.simulate` uses them).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    fa: np.ndarray
    fb: np.ndarray
    u_end: np.ndarray
    f_end: np.ndarray
    switches: np.ndarray
    sample_time: float = 1e-3
    substeps: int = 1
    _h: np.ndarray = field(init=False, repr=False)
    _t0: float = field(init=False, repr=False)
    _step: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ShapeError("step times must be increasing")
        M = t.size - 1
        for k, rows in (("x", M + 1), ("u", M), ("fa", M), ("fb", M)):
            v = np.asarray(getattr(self, k), dtype=float)
            if v.ndim == 1:
                v = v[:, None]
            if v.shape[0] != rows:
                raise ShapeError(f"{k} needs {rows} rows, got {v.shape}")
            object.__setattr__(self, k, v)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "u_end", np.asarray(self.u_end, dtype=float).reshape(-1))
        object.__setattr__(self, "f_end", np.asarray(self.f_end, dtype=float).reshape(-1))
        object.__setattr__(self, "switches", np.asarray(self.switches, dtype=float))
        object.__setattr__(self, "_h", np.diff(t))
        object.__setattr__(self, "_t0", float(t[0]))
        object.__setattr__(self, "_step", float((t[-1] - t[0]) / M))

    @property
    def horizon(self) -> float:
        """The last step boundary."""
        return float(self.t[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        """Where the held input changes (:attr:`switches`)."""
        return self.switches

    def _locate(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tc = np.clip(tq, self.t[0], self.t[-1])
        # the steps are uniform: the index by division, corrected against the stored times
        k = np.clip(np.floor((tc - self._t0) / self._step + 1e-9).astype(int), 0, self.t.size - 2)
        k = np.where(tc < self.t[k], k - 1, k)
        k = np.clip(np.where(tc >= self.t[np.minimum(k + 1, self.t.size - 1)], k + 1, k), 0, self.t.size - 2)
        s = (tc - self.t[k]) / self._h[k]
        return k, s

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State (cubic Hermite on each step) and held input; from ``T`` on, the end state and ``u_end``."""
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        k, s = self._locate(tq)
        s_ = s[:, None]
        h = self._h[k][:, None]
        x0, x1, f0, f1 = self.x[k], self.x[k + 1], self.fa[k], self.fb[k]
        h00 = (1 + 2 * s_) * (1 - s_) ** 2
        h10 = s_ * (1 - s_) ** 2
        h01 = s_**2 * (3 - 2 * s_)
        h11 = s_**2 * (s_ - 1)
        X = h00 * x0 + h10 * h * f0 + h01 * x1 + h11 * h * f1
        U = self.u[k].copy()
        end = tq >= self.t[-1]
        X[end] = self.x[-1]
        U[end] = self.u_end
        return X, U

    def derivative(self, t: np.ndarray) -> np.ndarray:
        """Derivative of the cubic on each step (right-continuous at a step boundary, so at ``T`` the
        model's derivative with ``u_end``); zero outside ``[0, T]``."""
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        k, s = self._locate(tq)
        s_ = s[:, None]
        h = self._h[k][:, None]
        x0, x1, f0, f1 = self.x[k], self.x[k + 1], self.fa[k], self.fb[k]
        d00 = 6 * s_ * (s_ - 1)
        d10 = (1 - s_) * (1 - 3 * s_)
        d11 = s_ * (3 * s_ - 2)
        out = d00 * (x0 - x1) / h + d10 * f0 + d11 * f1
        out[tq == self.t[-1]] = self.f_end
        out[(tq < self.t[0]) | (tq > self.t[-1])] = 0.0
        return out


# ---------------------------------------------------------------------------------------------- the NLP
def sample_step_function(system: System, cost: ca.Function | None, substeps: int, *, calls: bool = False) -> ca.Function:
    """One controller sample: ``substeps`` RK4 steps with the input held, ``(x, u, p, dt) -> x_next``
    (and, with a running cost, ``(x, u, p, dt) -> (x_next, integral of L over the sample)``).

    The same operations as the step of :func:`swingup.simulation.ideal.closed_loop_step_function`.
    With ``calls=True`` the model is called, never inlined, at each stage: the derivatives of the
    step (and of several steps in a row) are then calls of the model's derivative functions, and
    the generated code grows with the number of stages, not with their products (the double
    pendulum's Hessian of ten samples: 0.76 MB of C instead of 4.8 MB).
    """
    n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", m)
    p = ca.SX.sym("p", q)
    dt = ca.SX.sym("dt")
    f = system.casadi_f
    if calls:
        f = ca.Function(f"ms_f_{system.structure_key}", [system.x_sym, system.u_sym, system.p_sym], [system.f_expr], {"never_inline": True})
        if cost is not None:
            cost = ca.Function(
                f"ms_L_{system.structure_key}", [system.x_sym, system.u_sym, system.p_sym],
                [cost(system.x_sym, system.u_sym, system.p_sym)], {"never_inline": True},
            )
    h = dt / substeps
    xk: Any = x
    if cost is None:
        for _ in range(substeps):
            xk = rk4_step(lambda c, xx: f(xx, u, p), xk, h)
        return ca.Function("ms_sample", [x, u, p, dt], [xk])
    qk: Any = ca.SX(0)
    for _ in range(substeps):
        xk, qk = rk4_step(lambda c, y: (f(y[0], u, p), cost(y[0], u, p)), (xk, qk), h)
    return ca.Function("ms_sample_q", [x, u, p, dt], [xk, qk])


def _interval_expressions(
    system: System, cost: ca.Function, bounded: tuple[int, ...], c: int, substeps: int, *, calls: bool, foh: bool = False
) -> tuple[list[ca.SX], ca.SX, ca.SX]:
    """The arguments ``[z, dt, p, sx, su]`` of an interval and its constraints ``g`` (the scaled gap,
    then the bounded states at the inner samples) and cost ``J``, as SX. The window ``z`` is
    ``[x_k, u_k, x_{k+1}]``, with ``foh`` ``[x_k, u_k, x_{k+1}, u_{k+1}]`` (sample ``j`` commands
    :func:`sample_commands`' line)."""
    n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
    step = sample_step_function(system, cost, substeps, calls=calls)
    zs = ca.SX.sym("z", 2 * (n + m) if foh else 2 * n + m)
    dt = ca.SX.sym("dt")
    p = ca.SX.sym("p", q)
    sx = ca.SX.sym("sx", n)
    su = ca.SX.sym("su", m)
    z = zs * (ca.vertcat(sx, su, sx, su) if foh else ca.vertcat(sx, su, sx))
    xk, uk, xn = z[:n], z[n : n + m], z[n + m : 2 * n + m]
    un = z[2 * n + m :] if foh else uk
    xi: Any = xk
    J: Any = ca.SX(0)
    inner = []
    for j in range(c):
        xi, qj = step(xi, uk + (j / c) * (un - uk) if foh else uk, p, dt)
        J = J + qj
        if j < c - 1:
            inner += [xi[i] for i in bounded]
    return [zs, dt, p, sx, su], ca.vertcat((xn - xi) / sx, *inner), J


def sample_commands(Uk: np.ndarray, c: int, foh: bool) -> np.ndarray:
    """The command of every sample (N c, m) from the knot inputs: ``Uk`` (N, m) held over ``c``
    samples each, or with ``foh`` ``Uk`` (N+1, m) and sample ``j`` of interval ``k`` commanding
    ``u_k + (j / c) (u_{k+1} - u_k)``."""
    if not foh:
        return np.repeat(Uk, c, axis=0)
    w = (np.arange(c) / c)[None, :, None]
    return (Uk[:-1, None, :] + w * (Uk[1:] - Uk[:-1])[:, None, :]).reshape(-1, Uk.shape[1])


def _symbolic_interval(system: System, cost: ca.Function, cost_key: str, bounded: tuple[int, ...], c: int, substeps: int) -> ca.Function:
    """The interval's ``(g, J)`` as one inlined SX function, which CasADi differentiates itself (for fatrop)."""

    def build() -> ca.Function:
        args, g, J = _interval_expressions(system, cost, bounded, c, substeps, calls=False)
        return ca.Function("ms_ivl", args, [g, J])

    return system.kernel(f"ms_symbolic|{bounded}|{cost_key}|{c}|{substeps}", build)


def _interval_kernels(
    system: System, cost: ca.Function, cost_key: str, bounded: tuple[int, ...], c: int, substeps: int, foh: bool = False
) -> tuple[ca.Function, ca.Function, ca.Function, ca.Function, ca.Sparsity, ca.Sparsity]:
    """The per-interval functions of the window ``z = [x_k, u_k, x_{k+1}]`` (scaled; with ``foh``
    ``u_{k+1}`` too), compiled: constraints and cost; cost and its gradient; the Jacobian's nonzeros;
    the Hessian's (upper triangle) nonzeros."""
    key = f"ms_kernels|{bounded}|{cost_key}|{c}|{substeps}" + ("|foh" if foh else "")

    def build() -> tuple[ca.Function, ca.Function, ca.Function, ca.Function, ca.Sparsity, ca.Sparsity]:
        calls = 4 * c * substeps * system.casadi_f.n_instructions() > INLINE_OPS
        args, g, J = _interval_expressions(system, cost, bounded, c, substeps, calls=calls, foh=foh)
        zs = args[0]
        sigma = ca.SX.sym("sigma")
        lam = ca.SX.sym("lam", g.numel())
        Jg = ca.jacobian(g, zs)
        gradJ = ca.gradient(J, zs)
        H = ca.triu(ca.hessian(sigma * J + ca.dot(lam, g), zs)[0])
        tag = system.structure_key + "_" + hashlib.sha1(key.encode()).hexdigest()[:8]
        ivl_c0 = ca.Function(f"ms_ivlc_{tag}", args, [g, J])
        # its reverse derivative in the same library (``adj1_<name>``) lets CasADi differentiate the
        # compiled function once, for the multipliers it reports at the solution
        ivl_c, _, grad, jac, hess = compile_kernels(
            [
                ivl_c0,
                ivl_c0.reverse(1),
                ca.Function(f"ms_grad_{tag}", args, [J, gradJ]),
                ca.Function(f"ms_jac_{tag}", args, [Jg.get_nz(False, ca.Slice())]),
                ca.Function(f"ms_hess_{tag}", args + [sigma, lam], [H.get_nz(False, ca.Slice())]),
            ],
            "ms_kernels",
        )
        return ivl_c, grad, jac, hess, Jg.sparsity(), H.sparsity()

    return system.kernel(key, build)


class _MSNLP:
    """The multiple-shooting NLP of one model structure, number of intervals and samples per interval."""

    def __init__(
        self,
        system: System,
        N: int,
        c: int,
        substeps: int,
        cost: ca.Function,
        cost_key: str,
        bounded: tuple[int, ...],
        solver: str,
        solver_opts: dict[str, Any],
        foh: bool = False,
    ) -> None:
        t0 = time.perf_counter()
        n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
        s = n + m
        nz = 2 * s if foh else 2 * n + m
        ng = n + len(bounded) * (c - 1)
        self.N, self.c, self.n, self.m, self.s, self.ng, self.foh = N, c, n, m, s, ng, foh
        self.nw = N * s + n + (m if foh else 0)
        W = ca.MX.sym("w", self.nw)
        self.n_p = 1 + q + n + m
        Pp = ca.MX.sym("p", self.n_p)
        dtv, pv, sxv, suv = Pp[0], Pp[1 : 1 + q], Pp[1 + q : 1 + q + n], Pp[1 + q + n :]
        ks = np.arange(N)
        gcols = (ks[:, None] * s + np.arange(nz)[None, :]).reshape(-1)
        Z = ca.reshape(W[[int(v) for v in gcols]], nz, N)
        opts: dict[str, Any] = {"print_time": False, "error_on_fail": False}
        if solver == "fatrop":  # the plugin takes no derivative functions: CasADi differentiates the mapped intervals
            ivl = _symbolic_interval(system, cost, cost_key, bounded, c, substeps)
            G, Jk = ivl.map(N)(Z, dtv, pv, sxv, suv)
            opts.update(structure_detection="auto", equality=([True] * n + [False] * (ng - n)) * N, fatrop=dict(solver_opts))
        else:
            G, Jk, derivatives = self._derivatives(system, cost, cost_key, bounded, c, substeps, W, Pp, Z, gcols, foh)
            opts.update(derivatives, ipopt=dict(solver_opts))
        nlp = {"x": W, "p": Pp, "f": ca.sum2(Jk), "g": ca.vec(G)}
        self.solver_name = solver
        self.solver = ca.nlpsol("multiple_shooting", solver, nlp, opts)
        self.build_time = time.perf_counter() - t0
        log.debug("built the multiple-shooting NLP (%d intervals of %d samples, %s) in %.3f s", N, c, solver, self.build_time)

    def _derivatives(
        self,
        system: System,
        cost: ca.Function,
        cost_key: str,
        bounded: tuple[int, ...],
        c: int,
        substeps: int,
        W: ca.MX,
        Pp: ca.MX,
        Z: ca.MX,
        gcols: np.ndarray,
        foh: bool,
    ) -> tuple[ca.MX, ca.MX, dict[str, ca.Function]]:
        """The constraints, the interval costs and IPOPT's derivative functions from the compiled kernels."""
        N, s, ng, nw, q, n = self.N, self.s, self.ng, self.nw, int(system.p_sym.numel()), self.n
        ivl, grad_k, jac, hes, spJ, spH = _interval_kernels(system, cost, cost_key, bounded, c, substeps, foh)
        ks = np.arange(N)
        rJ, cJ = (np.asarray(v) for v in spJ.get_triplet())
        rows = (ks[:, None] * ng + rJ[None, :]).reshape(-1)
        cols = (ks[:, None] * s + cJ[None, :]).reshape(-1)
        sp_jac, mapping = sparsity_triplet(N * ng, nw, rows, cols)
        jac_perm = np.empty(len(mapping), dtype=int)
        jac_perm[mapping] = np.arange(len(mapping))
        rH, cH = (np.asarray(v) for v in spH.get_triplet())
        hrows = (ks[:, None] * s + rH[None, :]).reshape(-1)
        hcols = (ks[:, None] * s + cH[None, :]).reshape(-1)
        sp_hes, hmap = sparsity_triplet(nw, nw, hrows, hcols)
        M_hes = sum_matrix(sp_hes.nnz(), hmap)
        M_grad = sum_matrix(nw, gcols)
        dtv, pv, sxv, suv = Pp[0], Pp[1 : 1 + q], Pp[1 + q : 1 + q + n], Pp[1 + q + n :]
        G, Jk = ivl.map(N)(Z, dtv, pv, sxv, suv)
        Jnz = jac.map(N)(Z, dtv, pv, sxv, suv)
        Jk2, Gr = grad_k.map(N)(Z, dtv, pv, sxv, suv)
        sig = ca.MX.sym("lam_f")
        LG = ca.MX.sym("lam_g", N * ng)
        Hnz = hes.map(N)(Z, dtv, pv, sxv, suv, sig, ca.reshape(LG, ng, N))
        Hglob = ca.MX(sp_hes, ca.mtimes(M_hes, ca.vec(Hnz)))
        Jglob = ca.MX(sp_jac, ca.vec(Jnz)[[int(v) for v in jac_perm]])
        derivatives = {
            "grad_f": ca.Function("nlp_grad_f", [W, Pp], [ca.sum2(Jk2), ca.mtimes(M_grad, ca.vec(Gr))], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("nlp_jac_g", [W, Pp], [ca.vec(G), Jglob], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function(
                "nlp_hess_l", [W, Pp, sig, LG], [Hglob], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]
            ),
        }
        return G, Jk, derivatives

    def scales(self, sx: np.ndarray, su: np.ndarray) -> np.ndarray:
        """The variable scale vector ``D`` of ``w = D w_s``."""
        return np.concatenate([np.tile(np.concatenate([sx, su]), self.N), sx, su if self.foh else su[:0]])

    def pack(self, X: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Stage-by-stage layout of the knot states (N+1, n) and the inputs (N, m held; with ``foh``
        the N+1 knot inputs)."""
        tail = np.concatenate([X[self.N], U[self.N]]) if self.foh else X[self.N]
        return np.concatenate([np.hstack([X[: self.N], U[: self.N]]).reshape(-1), tail])

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`pack`."""
        N, n, s = self.N, self.n, self.s
        body = w[: N * s].reshape(N, s)
        U = body[:, n:].copy()
        if self.foh:
            U = np.vstack([U, w[N * s + n :]])
        return np.vstack([body[:, :n], w[N * s : N * s + n]]), U


def _solver_options(opts: ShootingOptions) -> dict[str, Any]:
    if opts.solver == "fatrop":
        out: dict[str, Any] = {"tol": opts.tol, "max_iter": int(opts.max_iter), "print_level": 0}
        out.update(opts.ipopt_options or {})
        return out
    return ipopt_options(opts.tol, opts.constr_viol_tol, opts.max_iter, opts.ipopt_options)


def _nlp(problem: TransitionProblem, N: int, c: int, opts: ShootingOptions) -> _MSNLP:
    sys_ = problem.system
    bounded = tuple(sys_.state_index(k) for k in problem.state_bounds)
    sopts = _solver_options(opts)
    cost, cost_key = running_cost(problem)
    foh = opts.input_hold == "foh"
    key = f"ms_nlp|{N}|{c}|{opts.substeps}|{bounded}|{cost_key}|{opts.solver}|{foh}|{sorted((k, repr(v)) for k, v in sopts.items())}"
    return sys_.kernel(key, lambda: _MSNLP(sys_, N, c, int(opts.substeps), cost, cost_key, bounded, opts.solver, sopts, foh))


def _run_fatrop(solver: ca.Function, *, problem: TransitionProblem, n_intervals: int, max_iter: int, **args: Any) -> NLPSolution:
    """One fatrop solve, its outcome checked like :func:`~swingup.trajectory.nlp.run_ipopt`'s."""
    t0 = time.perf_counter()
    sol = solver(**args)
    solve_time = time.perf_counter() - t0
    st = solver.stats()
    ok = bool(st.get("success", False))
    iters = int(st.get("iter_count", -1))
    status = "Solve_Succeeded" if ok else f"fatrop return status {st.get('return_status', 'unknown')}"
    log.info("multiple_shooting (fatrop): %s after %d iterations in %.3f s (%d intervals)", status, iters, solve_time, n_intervals)
    x = np.asarray(sol["x"]).reshape(-1)
    if not ok or not np.all(np.isfinite(x)):
        what = f"{problem.describe()}, {n_intervals} intervals, max_iter = {max_iter}"
        g = np.asarray(sol["g"]).reshape(-1)
        viol = float(np.max(np.maximum(args["lbg"] - g, g - args["ubg"]), initial=0.0)) if np.all(np.isfinite(g)) else math.inf
        if iters < max_iter and viol > 1e-3:
            raise TransitionInfeasibleError(
                f"no feasible transition found (fatrop: {status} after {iters} iterations) for {what}. "
                "The horizon may be too short for the input and track bounds: lengthen T or relax the bounds."
            )
        raise SolverError(f"fatrop failed ({status} after {iters} iterations) for {what}; try solver = 'ipopt' or a guess")
    return NLPSolution(x=x, f=float(sol["f"]), status=status, iterations=iters, solve_time=solve_time)


def _solve(problem: TransitionProblem, opts: ShootingOptions, guess: GuessLike) -> Trajectory:
    t_start = time.perf_counter()
    sys_ = problem.system
    n = sys_.n_states
    N, c = samples_per_interval(problem, opts)
    mesh = np.linspace(0.0, problem.T, N + 1)
    tr = _nlp(problem, N, c, opts)
    X0, U0, Uc0 = initial_values(problem, mesh, guess)
    Uh0 = U0 if tr.foh else Uc0  # the knot inputs, or the guess's input at the interval midpoints: the held value
    sx, su = variable_scales(problem, X0, Uh0, opts)
    D = tr.scales(sx, su)
    lbX, ubX, lbK, ubK = knot_bounds(problem, N + 1)
    ulo, uhi = input_bounds(problem)
    lbU, ubU = np.tile(ulo, (N, 1)), np.tile(uhi, (N, 1))
    if tr.foh:  # the knot inputs, u_0 = u0 and u_N = uT where given
        lbU, ubU = lbK, ubK
    if problem.u0 is not None:
        lbU[0] = ubU[0] = problem.u0
    lbw = tr.pack(lbX, lbU) / D
    ubw = tr.pack(ubX, ubU) / D
    w0 = np.clip(tr.pack(X0, Uh0) / D, lbw, ubw)
    lbg = np.zeros((N, tr.ng))
    ubg = np.zeros((N, tr.ng))
    nb = len(problem.state_bounds)
    for j, name in enumerate(problem.state_bounds):
        lo, hi = problem.state_bounds[name]
        lbg[:, n + j :: nb] = lo
        ubg[:, n + j :: nb] = hi
    pp = np.concatenate([[opts.sample_time], sys_.param_values, sx, su])
    args = dict(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg.reshape(-1), ubg=ubg.reshape(-1), p=pp)
    if opts.solver == "fatrop":
        sol = _run_fatrop(tr.solver, problem=problem, n_intervals=N, max_iter=opts.max_iter, **args)
    else:
        sol = run_ipopt(tr.solver, problem=problem, n_intervals=N, max_iter=opts.max_iter, method="multiple_shooting", **args)
    Xk, Uk = tr.unpack(sol.x * D)
    ref, gaps = shooting_reference(problem, Xk, Uk, c, opts)
    stats = solve_stats(sol, t_start, float(np.max(np.abs(gaps))))
    return Trajectory(problem=problem, reference=ref, stats=stats, transcription=MultipleShooting.name, knots=mesh)


def shooting_reference(
    problem: TransitionProblem, Xk: np.ndarray, Uk: np.ndarray, c: int, opts: ShootingOptions
) -> tuple[ShootingReference, np.ndarray]:
    """The reference of knot states ``Xk`` (N+1, n) and held inputs ``Uk`` (N, m): each interval
    integrated from its knot by the simulation's steps; and the gaps at the knots (N, n).

    With ``opts.input_hold == "foh"`` ``Uk`` holds the N+1 knot inputs and each sample's command is
    :func:`sample_commands`'. The states at the samples inside interval ``k`` are ``Phi`` applied to ``x_k`` (not the next knot),
    so the reference is continuous only to the solver's gap tolerance at the knots (the gaps are
    returned, and the end state is the problem's ``xT`` exactly).
    """
    sys_ = problem.system
    n, m = sys_.n_states, sys_.n_inputs
    N = Xk.shape[0] - 1
    foh = opts.input_hold == "foh"
    sub = int(opts.substeps)
    step = sys_.kernel("ms_rk4_step", lambda: sample_step_function(sys_, None, 1))
    h = float(opts.sample_time) / sub
    M = N * c * sub
    X = np.empty((M + 1, n))
    Uc = sample_commands(Uk, c, foh).reshape(N, c, m)  # interval, sample, input
    Us = np.repeat(Uc, sub, axis=1).reshape(M, m)
    # all intervals advance together, one Runge-Kutta step at a time
    cur = Xk[:-1].copy()
    X[0 : M : c * sub] = cur
    pv = sys_.param_values
    stepper = sys_.kernel(f"ms_rk4_map_{N}", lambda: step.map(N))
    for j in range(1, c * sub + 1):
        cur = np.asarray(stepper(cur.T, Uc[:, (j - 1) // sub].T, pv, h)).T
        if j < c * sub:
            X[j : M : c * sub] = cur
    gaps = Xk[1:] - cur
    X[c * sub : M + 1 : c * sub] = Xk[1:]  # the knots, as solved (x_T exact)
    Fa = sys_.f_many(X[:-1], Us)
    ends = X[1:].copy()
    ends[c * sub - 1 :: c * sub] = cur  # the end of each interval's own integration
    Fb = sys_.f_many(ends, Us)
    t = np.linspace(0.0, problem.T, M + 1)
    u_end = np.asarray(problem.uT if problem.uT is not None else Uk[-1], dtype=float).reshape(m)
    f_end = sys_.f_many(X[-1:], u_end[None, :])[0]
    ref = ShootingReference(
        t=t, x=X, u=Us, fa=Fa, fb=Fb, u_end=u_end, f_end=f_end, switches=np.linspace(0.0, problem.T, (N * c if foh else N) + 1),
        sample_time=float(opts.sample_time), substeps=sub,
    )
    return ref, gaps


class MultipleShooting:
    """Direct multiple shooting at the controller's sample time, a member of the registry (see
    :class:`~swingup.trajectory.transcription.Transcription`).

    Attributes
    ----------
    name : str
        ``"multiple_shooting"``.
    options_type : type
        :class:`ShootingOptions`.
    guesses : tuple of str
        Every named guess.
    defect_order : int
        The order in the Runge-Kutta step of the reference's dense defect (3: the derivative of the
        cubic Hermite interpolant).
    """

    name: str = "multiple_shooting"
    options_type: type = ShootingOptions
    guesses: tuple[str, ...] = tuple(GUESSES)
    defect_order: int = 3

    def solve(self, problem: TransitionProblem, options: ShootingOptions | None = None, *, guess: GuessLike | None = None) -> Trajectory:
        """Solve ``problem`` with held inputs on the options' intervals (see the module notes)."""
        opts = options or ShootingOptions()
        if guess is None:
            guess = opts.initial_guess if opts.initial_guess is not None else opts.guess
        return _solve(problem, opts, guess)

    def refine(self, traj: Trajectory, options: ShootingOptions, defect: DefectReport, tol: float) -> ShootingOptions | None:
        """Twice the Runge-Kutta substeps (the dense defect is the integrator's); ``None`` at :data:`MAX_SUBSTEPS`.

        Halving the interval does not lower the dense defect (it is set by the integration step),
        so the refinement makes the steps finer; the closed loop should then simulate with as many
        ``substeps`` to stay consistent with the reference.
        """
        if options.substeps * 2 > MAX_SUBSTEPS:
            log.info("multiple shooting cannot refine further (%d substeps)", options.substeps)
            return None
        return options.replace(substeps=options.substeps * 2, initial_guess=traj)

    def __repr__(self) -> str:
        return "MultipleShooting()"


MULTIPLE_SHOOTING = MultipleShooting()
"""The registered member (``get_transcription("multiple_shooting")``)."""

register_transcription(MULTIPLE_SHOOTING.name, MULTIPLE_SHOOTING)
