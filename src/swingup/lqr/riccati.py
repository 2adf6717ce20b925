"""Finite-horizon, time-varying LQR: the differential Riccati equation integrated backward.

Along a reference ``x_ref(t), u_ref(t)`` the plant is linearised, ``A(t) = df/dx``, ``B(t) = df/du``
(exact Jacobians of the symbolic model, as the paper's ``getlinsys``), and the paper's eq. (9)

    ``P'(t) = -P A - A^T P + P B R^-1 B^T P - Q``,   ``P(T) = S``

is integrated from ``T`` back to 0; the gains are ``K(t) = -R^-1 B(t)^T P(t)`` (eq. 11).

The default integrator is the classical 4th-order Runge-Kutta method, run backward over steps whose
boundaries include every output time and every breakpoint of the reference (where its derivatives
jump), so it keeps its full order; the Jacobians are evaluated inside the compiled step at the
stage times. Its error falls 16-fold per halving of the step and grows with the stiffness of the
model along the reference, so the default step is chosen interval by interval (between output
times and breakpoints): ``min(1/3 ms, 8e-3 / rho)`` with ``rho`` the largest spectral radius of
``A(t)`` sampled around the interval (:func:`step_rule`). Three steps a millisecond where the model
is mild, more where it is stiff (the triple's stiffest half second takes steps of 0.11-0.25 ms):
the largest relative gain errors are then 1.8e-9, 3.6e-10 and 3.1e-9 for the paper's, the double
and the triple pendulum against a sweep at a tenth of the step (the first two the same against
DOP853 at ``rtol=1e-12``), with 6000, 7700 and 9900 steps instead of 8000, 10000 and 18000 for
the previous uniform ``min(0.25 ms, 1e-2 / max rho)`` (5.6e-10, 8.4e-10, 2.2e-9).
``method="scipy"`` integrates with ``scipy.integrate.solve_ivp`` instead (slower; an independent check).
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .._util.blas import single_thread_blas
from .._util.checks import check_weights
from .._util.grid import lookup_row, uniform_grid
from .._util.limits import check_budget, format_count
from ..codegen.cache import compile_in_background, compiler_available
from ..codegen.riccati import RiccatiKernel, sweep_opt, sweep_source
from ..codegen.steploop import StepLoop, prepare_loop
from ..errors import NumericalError, RiccatiBlowUpError, ShapeError
from ..models.integrators import rk4_step
from ..models.system import InputInfo, StateInfo, System
from ..trajectory.reference import Reference
from .care import LQRResult, _equilibrium_lqr

log = logging.getLogger(__name__)

_METHODS = ("rk4", "scipy")


@dataclass(frozen=True, eq=False)
class GainSchedule:
    """Time-varying gains on a grid, with the reference sampled on the same grid.

    Attributes
    ----------
    t : ndarray (N,)
    K : ndarray (N, m, n)
        ``K(t) = -R^-1 B(t)^T P(t)``, used as ``u = u_ref + K (x - x_ref)``.
    P : ndarray (N, n, n)
        Solution of the differential Riccati equation.
    x_ref : ndarray (N, n)
    u_ref : ndarray (N, m)
    Q, R, S : ndarray
        Weights and terminal cost ``P(T) = S``.
    states : tuple of StateInfo
        What each state is (:attr:`swingup.models.System.states`).
    inputs : tuple of InputInfo
    terminal : LQRResult or None
        The CARE design at the end of the reference when ``S`` came from it.
    compute_time : float
        Wall time of the integration (s).
    method : str
    """

    t: np.ndarray
    K: np.ndarray
    P: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    states: tuple[StateInfo, ...]
    inputs: tuple[InputInfo, ...]
    terminal: LQRResult | None = None
    compute_time: float = 0.0
    method: str = "rk4"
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
        """Boolean mask of the angle states (their errors are wrapped)."""
        return np.array([st.kind == "angle" for st in self.states], dtype=bool)

    @property
    def horizon(self) -> float:
        """The last grid time."""
        return float(self.t[-1])

    @property
    def dt(self) -> float:
        """Grid spacing (for uniform grids)."""
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    def gain_at(self, t: float) -> np.ndarray:
        """``K`` at time ``t`` by the controller's lookup rule (:func:`swingup._util.grid.lookup_row`)."""
        i, w = lookup_row(float(t), float(self.t[0]), self.dt, self.t.size)
        return self.K[i].copy() if w == 0.0 else (1.0 - w) * self.K[i] + w * self.K[i + 1]


def riccati_rhs(P: np.ndarray, A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The right-hand side of eq. (9): ``-(P A + A^T P - P B R^-1 B^T P + Q)``."""
    PB = P @ B
    return -(P @ A + A.T @ P - PB @ np.linalg.solve(R, PB.T) + Q)


def _jacobian_nonzeros(system: System) -> tuple[ca.Function, ca.Sparsity, ca.Sparsity]:
    """``(x, u, p) -> (nonzeros of A, nonzeros of B)`` and the sparsity of ``A`` and ``B``."""
    A_e = ca.jacobian(system.f_expr, system.x_sym)
    B_e = ca.jacobian(system.f_expr, system.u_sym)
    name = f"riccati_ab_{system.structure_key}"
    fun = ca.Function(name, [system.x_sym, system.u_sym, system.p_sym], [A_e.nz[:], B_e.nz[:]])
    return fun, A_e.sparsity(), B_e.sparsity()


def _sweep_source(system: System) -> tuple[ca.Function, ca.Sparsity, ca.Sparsity, tuple[str, str, bool]]:
    ab, sp_a, sp_b = _jacobian_nonzeros(system)
    return ab, sp_a, sp_b, sweep_source(ab, sp_a, sp_b)


C_SWEEP_MIN_STATES = 5
"""Models with at least this many states run the hand-written sweep (:mod:`swingup.codegen.riccati`).

Smaller ones run CasADi's C of the whole RK4 step, fully unrolled over the structural nonzeros:
for the paper's pendulum (4 states, 745 operations a step) that is faster (1.26 ms against 1.9 ms
for its 8000 steps, ``benchmarks/bench_riccati.py``), and its code is small. From 6 states on the
hand-written sweep is the faster (about 1.2x for the double, 2-3x for 4 and 5 links) and its code
does not grow.
"""


def _sweep_kernel(system: System) -> tuple[RiccatiKernel | None, ca.Function]:
    """The compiled sweep of the model (:mod:`swingup.codegen.riccati`), or ``None`` (small models,
    see :data:`C_SWEEP_MIN_STATES`, or no compiler); the Jacobian function."""
    if system.n_states < C_SWEEP_MIN_STATES:
        return None, _jacobian_nonzeros(system)[0]
    ab, sp_a, sp_b, src = system.kernel("riccati_source", lambda: _sweep_source(system))
    return RiccatiKernel.build(ab, sp_a, sp_b, src), ab


def prepare_sweep(system: System) -> list[Future[Path | None]]:
    """Start compiling the model's TV-LQR libraries in the background; their builds' futures
    (none without a compiler).

    Those are the Riccati sweep (:mod:`swingup.codegen.riccati` from :data:`C_SWEEP_MIN_STATES`
    states on; else CasADi's step in its loop and the default step's Jacobians in theirs) and the
    gains' loop. :func:`swingup.pipeline.solve_case`
    calls it before it solves the trajectory: on a first run the libraries are then built by the
    compiler while IPOPT works, and the TV-LQR finds them in the compile cache (verified as always,
    :func:`swingup.codegen.load_library`). The symbolic work happens here, in the caller's thread,
    and its functions are kept with the model for the TV-LQR (not built twice); the threads run
    only the compiler.
    """
    if not compiler_available():
        return []
    try:
        if system.n_states < C_SWEEP_MIN_STATES:  # CasADi's step, and the default step's Jacobians
            futs = [prepare_loop(_rk4_carry_fn(system)[0]), prepare_loop(_state_jacobian_fn(system))]
        else:
            _, _, _, (prefix, src, _) = system.kernel("riccati_source", lambda: _sweep_source(system))
            futs = [compile_in_background(src, prefix, opt=sweep_opt(system.n_states))]
        futs.append(prepare_loop(_gain_fn(system)))
    except (RuntimeError, ValueError) as exc:  # CasADi refuses the model: the TV-LQR will say why, if it runs
        log.debug("the Riccati sweep of %s is not prepared: %s", system.name, exc)
        return []
    return [f for f in futs if f is not None]


def _rk4_carry_step_function(system: System) -> tuple[StepLoop, ca.Function]:
    """:func:`_rk4_carry_step` in its step loop, and the Jacobians' nonzeros."""
    step, AB_nz = _rk4_carry_fn(system)
    return StepLoop(step), AB_nz


def _rk4_carry_fn(system: System) -> tuple[ca.Function, ca.Function]:
    """:func:`_rk4_carry_step` of the model, built once (:func:`prepare_sweep` and the sweep share it)."""
    return system.kernel("riccati_rk4_carry_fn", lambda: _rk4_carry_step(system))


def _state_jacobian_fn(system: System) -> ca.Function:
    """:func:`_state_jacobian_function` of the model, built once."""
    return system.kernel("riccati_jac_fn", lambda: _state_jacobian_function(system))


def _gain_fn(system: System) -> ca.Function:
    """:func:`_gain_function` of the model, built once."""
    return system.kernel("riccati_gain_fn", lambda: _gain_function(system))


def _rk4_carry_step(system: System) -> tuple[ca.Function, ca.Function]:
    """The backward RK4 step of the Riccati equation as one CasADi function, the Jacobians evaluated inside.

    It runs for the small models (:data:`C_SWEEP_MIN_STATES`), compiled in the step loop, and
    wherever the hand-written sweep is not available (in CasADi's VM without a compiler): the same
    integration as :mod:`swingup.codegen.riccati`, to rounding.

    Each step goes from node ``t_{j+1}`` back to ``t_j`` with the Jacobians at ``t_{j+1}``, the
    midpoint and ``t_j``. The end node of one backward step is the start node of the next, so its
    Jacobians are computed once and handed on: the carried state is ``[vec(P), nonzeros of A,
    nonzeros of B]`` (kept sparse, so the products skip the structural zeros), the per-step output is
    ``vec(P)``. The second return value gives the initial nonzeros at the last node.
    """
    n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
    A_e = ca.jacobian(system.f_expr, system.x_sym)
    B_e = ca.jacobian(system.f_expr, system.u_sym)
    AB = ca.Function("AB", [system.x_sym, system.u_sym, system.p_sym], [A_e, B_e])
    AB_nz = ca.Function("AB_nz", [system.x_sym, system.u_sym, system.p_sym], [A_e.nz[:], B_e.nz[:]])
    na, nb = A_e.nnz(), B_e.nnz()
    Zv = ca.SX.sym("Z", n * n + na + nb)
    P = ca.reshape(Zv[: n * n], n, n)
    A1 = ca.SX(A_e.sparsity(), Zv[n * n : n * n + na])
    B1 = ca.SX(B_e.sparsity(), Zv[n * n + na :])
    xs = [ca.SX.sym(f"x{i}", n) for i in (1, 2)]
    us = [ca.SX.sym(f"u{i}", m) for i in (1, 2)]
    p = ca.SX.sym("p", q)
    Qv = ca.SX.sym("Q", n * n)
    Rv = ca.SX.sym("Rinv", m * m)
    h = ca.SX.sym("h")
    Q = ca.reshape(Qv, n, n)
    Ri = ca.reshape(Rv, m, m)

    def G(Pm: ca.SX, A: ca.SX, B: ca.SX) -> ca.SX:  # dP/dtau, tau = T - t
        PB = Pm @ B
        return Pm @ A + A.T @ Pm - PB @ Ri @ PB.T + Q

    (A2, B2), (A3, B3) = (AB(xs[i], us[i], p) for i in range(2))
    at_node = {0.0: (A1, B1), 0.5: (A2, B2), 1.0: (A3, B3)}  # the step's end nodes and midpoint
    Pn = rk4_step(lambda c, Pm: G(Pm, *at_node[c]), P, h)
    Pn = 0.5 * (Pn + Pn.T)
    name = f"riccati_rk4c_{system.structure_key}"
    state = ca.vertcat(ca.vec(Pn), A3.nz[:], B3.nz[:])
    step = ca.Function(name, [Zv, xs[0], us[0], xs[1], us[1], p, Qv, Rv, h], [state, ca.vec(Pn)])
    return step, AB_nz


def _gain_step_function(system: System) -> StepLoop:
    """Compiled ``K = -R^-1 B(x, u)^T P`` at many points (the loop's carried state is a dummy)."""
    return StepLoop(_gain_fn(system))


def _gain_function(system: System) -> ca.Function:
    """The step function of :func:`_gain_step_function`."""
    n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
    B_e = ca.jacobian(system.f_expr, system.u_sym)
    Bf = ca.Function("B", [system.x_sym, system.u_sym, system.p_sym], [B_e])
    z = ca.SX.sym("z")
    Pv = ca.SX.sym("P", n * n)
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", m)
    p = ca.SX.sym("p", q)
    Rv = ca.SX.sym("Rinv", m * m)
    P = ca.reshape(Pv, n, n)
    Ri = ca.reshape(Rv, m, m)
    B = Bf(x, u, p)
    # the sum of products in the order of numpy's einsum("ij,njk,nkl->nil", Rinv, B^T, P)
    K = ca.SX(m, n)
    for i in range(m):
        for c in range(n):
            acc = ca.SX(0)
            for j in range(m):
                for k in range(n):
                    acc = acc + Ri[i, j] * B[k, j] * P[k, c]
            K[i, c] = -acc
    name = f"riccati_gain_{system.structure_key}"
    return ca.Function(name, [z, Pv, x, u, p, Rv], [z, ca.vec(K)])


def _gains(
    system: System, P: np.ndarray, X: np.ndarray, U: np.ndarray, pv: np.ndarray, Rinv: np.ndarray, *, symmetric: bool = False
) -> np.ndarray:
    """``K = -R^-1 B^T P`` at every row of ``P`` (N, n, n), ``X`` (N, n), ``U`` (N, m); returns (N, m, n).

    ``symmetric=True`` says that every ``P[k]`` is exactly symmetric, so its rows are its columns.
    """
    N, n, m = P.shape[0], system.n_states, system.n_inputs
    loop = system.kernel("riccati_gain", lambda: _gain_step_function(system))
    if symmetric and P.flags.c_contiguous:  # noqa: SIM108 - a comment per branch
        Pf = P.reshape(N, n * n)  # column-major rows of a symmetric matrix: its row-major rows
    else:
        Pf = np.ascontiguousarray(P.transpose(0, 2, 1)).reshape(N, n * n)  # column-major rows
    _, _, (Kf,) = loop(np.zeros(1), [Pf, X, U, pv, Rinv.reshape(-1, order="F")], N, record=False)
    return Kf.reshape(N, n, m).transpose(0, 2, 1)


STEP_TIMES_RHO = 8e-3
"""``max_step * rho`` of the default step rule (see :func:`step_rule`)."""


MAX_STEP_CAP = 1e-3 / 3
"""The largest default Runge-Kutta step of the sweep (s): three steps a millisecond (:func:`step_rule`)."""


def default_max_step(system: System, reference: Reference, p: np.ndarray | None = None, *, cap: float = MAX_STEP_CAP) -> float:
    """The smallest step of the default rule: ``min(cap, STEP_TIMES_RHO / rho)`` with ``rho`` the
    largest spectral radius of ``A(t) = df/dx`` along the reference.

    A uniform ``max_step`` of this size is at least as fine as :func:`step_rule` everywhere. ``rho``
    is sampled every 5 ms (at least 51, at most 4001 times: a coarser sampling missed the triple's
    peak, 44 instead of 76, on a Legendre-Gauss-Radau reference).
    """
    X, U = reference.evaluate(_step_samples(float(reference.horizon)))
    return _max_step_at(system, X, U, p, cap)


def _step_samples(T: float) -> np.ndarray:
    """The times at which :func:`default_max_step` looks at the reference."""
    return np.linspace(0.0, T, min(4001, max(51, int(np.ceil(T / 5e-3)) + 1)))


def _max_step_at(system: System, X: np.ndarray, U: np.ndarray, p: np.ndarray | None, cap: float) -> float:
    """:func:`default_max_step` from the reference at :func:`_step_samples`."""
    rho = largest_spectral_radius(_state_jacobians(system, X, U, system.param_values if p is None else p))
    return cap if rho <= 0 else min(cap, STEP_TIMES_RHO / rho)


@dataclass(frozen=True, eq=False)
class StepRule:
    """The default Runge-Kutta step of the sweep, interval by interval (see :func:`step_rule`).

    Attributes
    ----------
    t0, ds : float
        The first sample time and the samples' spacing.
    rho : ndarray
        Per sample, the largest of the bounds of ``A``'s spectral radius at it and its two neighbours
        (:func:`spectral_radius_bounds`).
    cap : float
        The largest step.
    """

    t0: float
    ds: float
    rho: np.ndarray
    cap: float

    def bounds(self, pts: np.ndarray) -> np.ndarray:
        """The largest step on each interval ``pts[k] .. pts[k + 1]`` (increasing times): ``min(cap,
        STEP_TIMES_RHO / r)`` with ``r`` the largest ``rho`` of the samples within and beside it."""
        last = self.rho.size - 1
        lo = np.clip(np.floor((pts[:-1] - self.t0) / self.ds), 0, last).astype(np.int64)
        hi = np.clip(np.ceil((pts[1:] - self.t0) / self.ds), 0, last).astype(np.int64)
        r = np.maximum(np.maximum.reduceat(self.rho, lo), self.rho[hi]) if lo.size else np.zeros(0)
        with np.errstate(divide="ignore"):
            return np.where(r > 0, np.minimum(self.cap, STEP_TIMES_RHO / np.where(r > 0, r, 1.0)), self.cap)


def step_rule(system: System, reference: Reference, p: np.ndarray | None = None, *, cap: float = MAX_STEP_CAP) -> StepRule:
    """The default step of the sweep: ``min(cap, STEP_TIMES_RHO / rho)`` on each interval between
    output times and breakpoints, ``rho`` the largest spectral radius of ``A(t) = df/dx`` (an upper
    bound of it within a few percent, :func:`spectral_radius_bounds`) at the samples of
    :func:`default_max_step` within and next to the interval.

    The sweep's relative gain error behaves like ``(h rho)^4`` where the model is stiff and like
    ``h^4`` (the reference's own variation) where it is not; the cap (three steps a millisecond) and
    the constant keep it below 4e-9 on the single, double and triple pendulum
    (tests/test_nlink_pipeline.py, tests/test_riccati.py), with a uniform step of the stiffest
    interval's size taking up to twice the steps (:func:`default_max_step`). The Riccati equation's
    own stiffness is that of the closed loop ``A - B K(t)``, which the model's ``A`` does not show:
    :func:`tvlqr` (and the tuning's sweep) therefore checks the steps against the closed loop of the
    ``P`` it found and sweeps again where that is more than :data:`CLOSED_LOOP_SLACK` times stiffer
    (:func:`solve_sweep`): the 4- and 5-link presets (closed loops 8 and 15 times as stiff as ``A``
    in places) are then within 1e-9 and 7e-9 of a sweep at a tenth of the step, per component (5e-7
    and 2e-5 on the rule of ``A`` alone).
    """
    T = float(reference.horizon)
    X, U = reference.evaluate(_step_samples(T))
    return _rule_at(system, X, U, system.param_values if p is None else p, T, cap)


def _with_neighbours(rho: np.ndarray) -> np.ndarray:
    """Per sample, the largest of its value and its two neighbours' (the rule's samples bound the
    intervals beside them)."""
    if rho.size < 2:
        return rho
    return np.maximum(rho, np.maximum(np.r_[rho[1:], rho[-1]], np.r_[rho[0], rho[:-1]]))


def _rule_at(system: System, X: np.ndarray, U: np.ndarray, p: np.ndarray, T: float, cap: float) -> StepRule:
    """:func:`step_rule` from the reference at :func:`_step_samples` ``(T)``."""
    # where the bound is below STEP_TIMES_RHO / cap the step is the cap: no need to sharpen it there
    rho = spectral_radius_bounds(_state_jacobians(system, X, U, p), floor=STEP_TIMES_RHO / cap)
    rho = _with_neighbours(rho)
    return StepRule(0.0, T / max(rho.size - 1, 1), rho, float(cap))


def _closed_loop_rule(
    system: System, rule: StepRule, X: np.ndarray, U: np.ndarray, p: np.ndarray, t_out: np.ndarray, P: np.ndarray, Rinv: np.ndarray
) -> StepRule | None:
    """The rule with ``rho`` also bounding the closed loop ``A - B R^-1 B' P`` at the rule's samples
    ``X, U`` (``P`` from a sweep on ``t_out``, taken at the output time nearest each sample); ``None``
    when that shortens no interval's step by more than :data:`CLOSED_LOOP_SLACK`.

    The deviation of a Riccati solution evolves by ``d/dt dP = -(A_cl' dP + dP A_cl)``: where the
    feedback makes the closed loop faster than ``A`` itself, the sweep is stiffer than ``A`` says."""
    if not np.all(np.isfinite(P)) or np.max(np.abs(P)) > 1e100:
        return None  # a sweep that blew up: the gains' own checks say so
    ts = rule.t0 + rule.ds * np.arange(rule.rho.size)
    k = np.clip(np.searchsorted(t_out, ts), 1, t_out.size - 1)
    k = np.where(np.abs(t_out[k - 1] - ts) <= np.abs(t_out[k] - ts), k - 1, k)
    kernel, _ = system.kernel("riccati_sweep", lambda: _sweep_kernel(system))
    A, B = kernel.jacobians(X, U, p) if kernel is not None else system.linearize_many(X, U, p)
    Acl = A - B @ (Rinv @ np.swapaxes(B, 1, 2) @ P[k])
    rho = spectral_radius_bounds(Acl, floor=STEP_TIMES_RHO / rule.cap)
    rho = _with_neighbours(rho)
    merged = np.maximum(rule.rho, rho)
    finer = StepRule(rule.t0, rule.ds, merged, rule.cap)
    knots = np.r_[ts, ts[-1] + rule.ds] if ts.size == 1 else ts
    if np.all(rule.bounds(knots) <= finer.bounds(knots) * CLOSED_LOOP_SLACK):
        return None
    return finer


def solve_sweep(
    sweep: RiccatiSweep, S: np.ndarray, Q: np.ndarray, Rinv: np.ndarray, *, _probe: _Probe | None = None
) -> tuple[RiccatiSweep, np.ndarray]:
    """``P`` of ``sweep`` (:meth:`RiccatiSweep.solve`); with the default step, solved again on the
    closed loop's steps where the closed loop is stiffer than the model (:func:`_closed_loop_rule`).
    Returns the sweep that gave ``P`` (its steps) and ``P``."""
    P = sweep.solve(S, Q, Rinv)
    if sweep.rule is None or sweep.rule_samples is None:
        return sweep, P
    X, U = sweep.rule_samples
    with single_thread_blas():
        finer = _closed_loop_rule(sweep.system, sweep.rule, X, U, sweep._p, sweep.t, P, Rinv)
    if finer is None:
        return sweep, P
    again = RiccatiSweep(sweep.system, sweep.reference, sweep.t, p=sweep._p, _probe=_probe, _rule=finer)
    return again, again.solve(S, Q, Rinv)


CLOSED_LOOP_SLACK = 2.5
"""The default sweep is redone on :func:`_closed_loop_rule`'s steps when they are shorter than this
factor somewhere (the error of a step falls as its fourth power). The presets' single, double and
triple pendulums' closed loops shorten the steps by at most 2.1, 1.6 and 1.8 times, and their gains
are within 4e-9 without the second sweep; the 4- and 5-link chains' by 8.3 and 15 times, and their
gains are within 1e-9 and 7e-9 with it (5e-7 and 2e-5 without)."""


SQUARINGS = 6
"""The default rule bounds ``rho(A)`` by ``||A^(2^SQUARINGS)||_inf^(2^-SQUARINGS)`` (:func:`spectral_radius_bounds`)."""


def spectral_radius_bounds(A: np.ndarray, *, squarings: int = SQUARINGS, floor: float = 0.0) -> np.ndarray:
    """Upper bounds of ``rho(A[k])`` for a stack of square matrices (N, n, n): ``||A^q||_F^(1/q)``,
    ``q = 2^squarings``, by repeated squaring, each square scaled to norm 1 (no overflow).

    The Frobenius norm of ``A^q`` bounds ``rho(A)^q``, and the bound falls to ``rho`` as ``q`` grows:
    with ``q = 64`` it is 2-8 % above the largest spectral radius along the presets' references,
    in a tenth of the eigenvalues' time or less. A matrix whose bound is at most ``floor`` after
    fewer squarings keeps that bound.

    Raises
    ------
    NumericalError
        For a matrix with a non-finite entry (or one beyond 1e150).
    """
    log_floor = np.log(floor) if floor > 0 else -np.inf
    log_bound = np.zeros(A.shape[0])
    live = np.arange(A.shape[0])  # the matrices still squared
    B = A
    for k in range(squarings + 1):
        norm = np.sqrt(np.einsum("nij,nij->n", B, B))
        if k == 0 and not np.all(np.isfinite(norm)):
            i = int(np.argmin(np.isfinite(norm)))
            raise NumericalError(f"the model's Jacobian df/dx is not finite (or beyond 1e150) at sample {i} of the reference")
        zero = norm == 0.0  # a power that vanishes: rho = 0
        safe = np.where(zero, 1.0, norm)
        # the bound so far: the product of the scaled norms' roots, ||A^(2^k)||^(2^-k)
        log_bound[live] = np.where(zero, -np.inf, log_bound[live] + np.log(safe) / 2.0**k)
        go = ~zero & (log_bound[live] > log_floor)
        if k == squarings or not np.any(go):
            break
        B = B[go] / safe[go, None, None]
        B = B @ B
        live = live[go]
    return np.exp(log_bound) * (1.0 + 1e-12)


def _state_jacobians(system: System, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``A = df/dx`` (N, n, n) at the rows of ``X, U``, compiled: from the hand-written sweep's library
    where the model has one, else from a loop of its own (:func:`_state_jacobian_function`); in
    CasADi's VM without a compiler. The same arithmetic as :meth:`System.linearize_many` either way."""
    kernel, _ = system.kernel("riccati_sweep", lambda: _sweep_kernel(system))
    if kernel is not None:
        return kernel.jacobians(X, U, p)[0]
    loop = system.kernel("riccati_jac", lambda: StepLoop(_state_jacobian_fn(system)))
    if not loop.compiled:
        return system.linearize_many(X, U, p)[0]
    n = system.n_states
    _, _, (Af,) = loop(np.zeros(1), [X, U, np.asarray(p, dtype=float)], X.shape[0], record=False)
    return Af.reshape(-1, n, n).transpose(0, 2, 1)  # column-major rows


def _state_jacobian_function(system: System) -> ca.Function:
    """``(dummy, x, u, p) -> (dummy, vec(df/dx))``, a step of :class:`StepLoop` (the dummy is its carried state)."""
    z = ca.SX.sym("z")
    A = ca.densify(ca.jacobian(system.f_expr, system.x_sym))
    return ca.Function(f"riccati_jac_{system.structure_key}", [z, system.x_sym, system.u_sym, system.p_sym], [z, ca.vec(A)])


def largest_spectral_radius(A: np.ndarray, *, chunk: int = 16) -> float:
    """``max_k rho(A[k])`` over a stack of square matrices ``A`` (N, n, n), the eigenvalues of few.

    ``rho(A) <= ||A^4||_inf^(1/4)`` (any induced norm bounds the spectral radius); the matrices are
    visited from the largest bound down, ``chunk`` at a time, and the visit stops when the next bound
    (with a margin of 1e-8 for rounding) is below the largest spectral radius found: the result is
    that of ``np.abs(np.linalg.eigvals(A)).max()``, for which the triple's 601 samples need 28
    eigenvalue problems instead of 601. A stack with a non-finite entry takes the eigenvalues of all.
    """
    if A.shape[0] == 0:
        return 0.0
    with np.errstate(all="ignore"):
        A2 = A @ A
        bound = np.max(np.sum(np.abs(A2 @ A2), axis=2), axis=1) ** 0.25 * (1.0 + 1e-8)
    if not np.all(np.isfinite(bound)):
        return float(np.max(np.abs(np.linalg.eigvals(A))))
    order = np.argsort(-bound, kind="stable")
    best = 0.0
    for i in range(0, order.size, chunk):
        if bound[order[i]] < best:
            break
        best = max(best, float(np.max(np.abs(np.linalg.eigvals(A[order[i : i + chunk]])))))
    return best


@dataclass(frozen=True, eq=False)
class _Probe:
    """The reference where the TV-LQR looks at it before the sweep, from one evaluation.

    A reference's evaluation can have a large fixed cost per call (a piecewise polynomial visits
    each of its intervals); the end point, the samples of :func:`default_max_step` and the two
    sides of every inner breakpoint (:func:`_split_jumps`) are therefore taken in one call.
    """

    xT: np.ndarray
    uT: np.ndarray
    X: np.ndarray  # at _step_samples(T)
    U: np.ndarray
    inner: np.ndarray  # the inner breakpoints
    sides: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # x, u from the left; x, u from the right


def _probe(reference: Reference, T: float, *, samples: bool = True) -> _Probe:
    """:class:`_Probe` of ``reference`` (without the default step's samples if not ``samples``)."""
    breaks = np.asarray(reference.breakpoints, dtype=float)
    inner = breaks[(breaks > 0) & (breaks < T)]
    ts = _step_samples(T) if samples else np.zeros(0)
    X, U = reference.evaluate(np.concatenate([[T], ts, np.nextafter(inner, -np.inf), np.nextafter(inner, np.inf)]))
    a, b, c = 1 + ts.size, 1 + ts.size + inner.size, 1 + ts.size + 2 * inner.size
    return _Probe(X[0], U[0], X[1:a], U[1:a], inner, (X[a:b], U[a:b], X[b:c], U[b:c]))


def _segments(t_out: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """The output times and the inner breakpoints, sorted, closer ones than 1e-10 s taken once."""
    T = t_out[-1]
    pts = np.concatenate([t_out, breaks[(breaks > 0) & (breaks < T)]])
    pts = np.unique(np.round(pts, 12))
    keep = np.concatenate([[True], np.diff(pts) > 1e-10])
    return pts[keep]


def _substeps(pts: np.ndarray, max_step: float | StepRule) -> np.ndarray:
    """Steps on each interval of ``pts``: of at most ``max_step``, or of the rule's bound there."""
    bound = max_step.bounds(pts) if isinstance(max_step, StepRule) else max_step
    return np.maximum(1, np.ceil(np.diff(pts) / bound - 1e-9).astype(int))


def _integration_nodes(t_out: np.ndarray, pts: np.ndarray, nsub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Step boundaries, ``nsub[k]`` equal steps on each interval of ``pts`` (:func:`_segments`);
    index of each output time in them."""
    seg = np.diff(pts)
    owner = np.repeat(np.arange(seg.size), nsub)
    within = np.arange(owner.size) - np.repeat(np.cumsum(nsub) - nsub, nsub) + 1
    nodes_arr = np.concatenate([pts[:1], pts[owner] + seg[owner] * within / nsub[owner]])
    nodes_arr[np.cumsum(nsub)] = pts[1:]
    idx = np.searchsorted(nodes_arr, t_out - 1e-10)
    idx = np.clip(idx, 0, nodes_arr.size - 1)
    # exact-ish match of each output time
    if np.max(np.abs(nodes_arr[idx] - t_out)) > 1e-9:
        raise NumericalError("internal error: output times are not integration nodes")
    return nodes_arr, idx


def _split_jumps(
    reference: Reference,
    nodes: np.ndarray,
    breaks: np.ndarray,
    t_out: np.ndarray,
    probe: _Probe | None = None,
    idx: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[int, tuple[np.ndarray, np.ndarray]]]:
    """Nodes with every breakpoint where the reference's input jumps taken twice, a step of length 0
    between the copies; the first copy evaluated from the left, the second from the right.

    The sweep evaluates the Jacobians once per node and uses them for the steps on both sides of
    it; at a jump of the input (a reference whose input is not continuous at its breakpoints, such
    as Legendre-Gauss-Radau collocation's) one of those steps would see the other side's input, a
    first-order error. A step of length 0 leaves ``P`` exactly as it is, so each side's step sees
    its own input and nothing else changes. Returns the nodes, the output indices in them (the same
    rule as :func:`_integration_nodes`) and, per copied node, the values ``(x, u)`` of its side.
    ``probe`` holds the two sides of the breakpoints already (:func:`_probe`); ``idx``, the output
    indices in ``nodes`` (returned as they are when nothing jumps).
    """
    if idx is None:
        idx = np.clip(np.searchsorted(nodes, t_out - 1e-10), 0, nodes.size - 1)
    T = float(t_out[-1])
    inner = breaks[(breaks > 0) & (breaks < T)]
    if inner.size == 0:
        return nodes, idx, {}
    if probe is not None and np.array_equal(probe.inner, inner):
        xl, ul, xr, ur = probe.sides
    else:
        X2, U2 = reference.evaluate(np.concatenate([np.nextafter(inner, -np.inf), np.nextafter(inner, np.inf)]))
        xl, ul, xr, ur = X2[: inner.size], U2[: inner.size], X2[inner.size :], U2[inner.size :]
    scale = np.maximum(1.0, np.maximum(np.abs(ul), np.abs(ur)))
    jump = np.any(np.abs(ul - ur) > 1e-12 * scale, axis=1)
    if not np.any(jump):
        return nodes, idx, {}
    at = np.clip(np.searchsorted(nodes, inner[jump] - 1e-10), 0, nodes.size - 1)
    at, first = np.unique(at, return_index=True)  # breakpoints closer than the node rule are one node
    which = np.flatnonzero(jump)[first]
    nodes = np.insert(nodes, at + 1, nodes[at])  # the copies sit at at[k] + k and at[k] + k + 1
    sides: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for k, (i, b) in enumerate(zip(at, which, strict=True)):
        sides[int(i) + k] = (xl[b], ul[b])
        sides[int(i) + k + 1] = (xr[b], ur[b])
    idx = np.clip(np.searchsorted(nodes, t_out - 1e-10), 0, nodes.size - 1)
    return nodes, idx, sides


def check_sweep_size(
    system: System,
    T: float,
    max_step: float,
    n_out: int,
    n_breaks: int = 0,
    *,
    n_steps: int | None = None,
    max_bytes: float | None = None,
) -> None:
    """Refuse a Riccati sweep larger than the memory limit, from its sizes alone.

    The sweep holds the reference at every step boundary, midpoint and output time and ``P`` at every
    boundary (``T / max_step`` steps plus one per output time, or ``n_steps`` when they are counted,
    and one per breakpoint), then ``P``, ``K`` and the reference at the ``n_out`` output times.
    """
    n, m = system.n_states, system.n_inputs
    n_nodes = (T / max_step + n_out if n_steps is None else n_steps + 1.0) + n_breaks  # a copy per breakpoint at most
    steps = f"in steps of at most {max_step:g} s" if n_steps is None else f"in {format_count(n_steps)} steps"
    check_budget(
        f"the Riccati sweep (T = {T:g} s {steps} and {format_count(n_out)} output times, {n} states)",
        8.0 * (n_nodes * (3 * (n + m) + n * n + 2) + n_out * (2 * n * n + 2 * m * n + 2 * (n + m) + 1)),
        "shorten the horizon T or raise dt (or max_step)",
        limit=max_bytes,
    )


class RiccatiSweep:
    """The backward RK4 sweep along one reference, with the weight-independent work done once.

    The step boundaries, the reference at every stage time and output time and the Jacobians at the
    last node do not depend on ``Q, R, S``: a weight search builds one sweep and calls
    :meth:`solve` for each candidate.

    Parameters
    ----------
    system : System
    reference : Reference
    t_out : ndarray
        Output times from 0 to the horizon.
    max_step : float, optional
        Largest RK4 step; default: the rule of :func:`step_rule`, interval by interval.
    p : ndarray
        Model parameters.
    """

    def __init__(
        self,
        system: System,
        reference: Reference,
        t_out: np.ndarray,
        *,
        max_step: float | None = None,
        p: np.ndarray,
        _probe: _Probe | None = None,
        _rule: StepRule | None = None,
    ) -> None:
        if max_step is not None and not (max_step > 0):
            raise ShapeError(f"max_step must be positive, got {max_step}")
        self.system = system
        self.t = t_out
        self._p = p
        T = float(t_out[-1]) if t_out.size else 0.0
        breaks = np.asarray(reference.breakpoints, dtype=float)
        self.reference = reference
        self.rule: StepRule | None = None  # the default step's rule (None: a given max_step)
        self.rule_samples: tuple[np.ndarray, np.ndarray] | None = None  # the reference where the rule looked
        if max_step is None:
            if _rule is not None:
                self.rule = _rule
            else:
                if _probe is not None and _probe.X.shape[0]:
                    Xs, Us = _probe.X, _probe.U
                else:
                    Xs, Us = reference.evaluate(_step_samples(float(reference.horizon)))
                with single_thread_blas():  # stacks of small matrices
                    self.rule = _rule_at(system, Xs, Us, p, float(reference.horizon), MAX_STEP_CAP)
                self.rule_samples = (Xs, Us)
            bound: float | StepRule = self.rule
        else:
            bound = float(max_step)
            check_sweep_size(system, T, bound, t_out.size, breaks.size)  # before the steps are counted
        pts = _segments(t_out, breaks)
        nsub = _substeps(pts, bound)
        if max_step is None:
            check_sweep_size(system, T, MAX_STEP_CAP, t_out.size, breaks.size, n_steps=int(nsub.sum()))
        nodes, idx = _integration_nodes(t_out, pts, nsub)
        nodes, idx, sides = _split_jumps(reference, nodes, breaks, t_out, _probe, idx)
        mids = 0.5 * (nodes[:-1] + nodes[1:])
        # one evaluation (it is pointwise): the nodes, the midpoints, and the output times that are not
        # bit for bit a node (the others are read off the nodes)
        on_node = nodes[idx] == t_out
        off = t_out[~on_node]
        N1 = nodes.size
        X_all, U_all = reference.evaluate(np.concatenate([nodes, mids, off]))
        Xn, Un, Xm, Um = X_all[:N1], U_all[:N1], X_all[N1 : 2 * N1 - 1], U_all[N1 : 2 * N1 - 1]
        Xr, Ur = X_all[idx], U_all[idx]  # copies: the outputs take the reference's own values
        Xr[~on_node], Ur[~on_node] = X_all[2 * N1 - 1 :], U_all[2 * N1 - 1 :]
        for j, (xs, us) in sides.items():  # a node where the input jumps: each copy takes its side's limit
            Xn[j], Un[j] = xs, us
        self.x_ref, self.u_ref = Xr, Ur
        self._kernel, ab_nz = system.kernel("riccati_sweep", lambda: _sweep_kernel(system))
        # the Jacobians at the last node start the carry (compiled where the sweep is)
        if self._kernel is not None:
            self._AB_T = self._kernel.nonzeros(Xn[-1:], Un[-1:], p)[0]
        else:
            A_T, B_T = ab_nz(Xn[-1], Un[-1], p)
            self._AB_T = np.concatenate([np.asarray(A_T).ravel(), np.asarray(B_T).ravel()])
        self._n_steps = N1 - 1
        self._h_fwd = np.diff(nodes)
        self._n_out = t_out.size
        if self._kernel is not None:
            self._nodes = (Xn, Un, Xm, Um)
            # out_row[j]: the output row that takes P at node j (the last node holds S)
            self._out_row = np.full(N1 - 1, -1, dtype=np.int64)
            inner = idx < N1 - 1
            self._out_row[idx[inner]] = np.nonzero(inner)[0]
            self._at_end = ~inner
            return
        self._loop, _ = system.kernel("riccati_rk4_carry", lambda: _rk4_carry_step_function(system))
        rev = slice(None, None, -1)
        self._per_step = [Xm[rev], Um[rev], Xn[:-1][rev], Un[:-1][rev]]
        self._h = self._h_fwd[rev][:, None]
        # states[j] of the loop is P at node N1 - 2 - j; the last node holds S
        self._row = N1 - 2 - idx

    @property
    def max_step(self) -> float:
        """The largest step taken (s)."""
        return float(np.max(self._h_fwd)) if self._h_fwd.size else 0.0

    @property
    def n_steps(self) -> int:
        """The number of Runge-Kutta steps (steps of length 0 at a jump of the input included)."""
        return self._n_steps

    @property
    def hand_written(self) -> bool:
        """Whether the hand-written C sweep runs (:mod:`swingup.codegen.riccati`), else CasADi's step
        (compiled in the step loop, or in the VM without a compiler)."""
        return self._kernel is not None

    def solve(self, S: np.ndarray, Q: np.ndarray, Rinv: np.ndarray, *, isa: int | None = None) -> np.ndarray:
        """``P`` at the output times, shape (N, n, n), for terminal cost ``S`` and weights ``Q, R``.

        ``isa`` chooses the hand-written sweep's instruction set (0 portable, 1 AVX2, 2 AVX-512;
        default the best the CPU has); CasADi's step (:attr:`hand_written` false) ignores it.
        """
        n = self.system.n_states
        if self._kernel is not None:
            Xn, Un, Xm, Um = self._nodes
            P = self._kernel.sweep(
                Xn, Un, Xm, Um, self._h_fwd, self._p, S, Q, Rinv, self._AB_T, self._out_row, self._n_out, isa=isa
            )
            P[self._at_end] = S
            return P
        z0 = np.concatenate([S.reshape(-1, order="F"), self._AB_T])
        _, _, (states,) = self._loop(
            z0,
            [*self._per_step, self._p, Q.reshape(-1, order="F"), Rinv.reshape(-1, order="F"), self._h],
            self._n_steps,
            record=False,
        )
        # column-major rows; the step makes P exactly symmetric, so these are its row-major rows too
        P = states[np.maximum(self._row, 0)].reshape(-1, n, n)
        P[self._row < 0] = S
        return P


def _schedule(
    system: System,
    t: np.ndarray,
    P: np.ndarray,
    Xr: np.ndarray,
    Ur: np.ndarray,
    pv: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    S: np.ndarray,
    Rinv: np.ndarray,
    terminal: LQRResult | None,
    *,
    symmetric: bool,
    t0: float,
    method: str = "rk4",
    info: dict[str, Any] | None = None,
) -> GainSchedule:
    """Check ``P``, compute ``K = -R^-1 B^T P`` and assemble the :class:`GainSchedule` (shared by
    :func:`tvlqr` and the weight search)."""
    if not np.all(np.isfinite(P)):
        raise RiccatiBlowUpError(
            "the Riccati solution blew up (NaN/Inf): the reference may pass through an uncontrollable "
            "region with a large Q/R ratio; reduce Q or increase R"
        )
    K = _gains(system, P, Xr, Ur, pv, Rinv, symmetric=symmetric)
    return GainSchedule(
        t=t,
        K=K,
        P=P,
        x_ref=Xr,
        u_ref=Ur,
        Q=Q,
        R=R,
        S=S,
        states=system.states,
        inputs=system.inputs,
        terminal=terminal,
        compute_time=time.perf_counter() - t0,
        method=method,
        info=dict(info or {}),
    )


def tvlqr(
    system: System,
    reference: Reference,
    Q: object,
    R: object,
    S: object | None = None,
    *,
    dt: float = 1e-3,
    t_grid: np.ndarray | None = None,
    max_step: float | None = None,
    method: str = "rk4",
    rtol: float = 1e-11,
    p: object | None = None,
    discrete: bool = False,
    substeps: int = 1,
    discretisation: str = "rk4",
) -> GainSchedule:
    """Finite-horizon LQR gains along a reference.

    Parameters
    ----------
    system : System
        The model whose Jacobians are evaluated along the reference.
    reference : Reference
        A :class:`~swingup.trajectory.Trajectory`'s ``reference`` or a ``SampledReference``.
    Q : array_like (n, n) or (n,)
        State weight (symmetric PSD; a vector is the diagonal).
    R : array_like (m, m), (m,) or scalar
        Input weight (symmetric PD).
    S : array_like (n, n), optional
        Terminal cost ``P(T)``; default: the CARE solution at the end of the reference (which must be
        an equilibrium), so that ``K(T)`` is the infinite-horizon gain.
    dt : float
        Spacing of the output grid (default 1 ms), unless ``t_grid`` is given.
    t_grid : ndarray, optional
        Output times from 0 to ``T`` (increasing).
    max_step : float, optional
        Largest Runge-Kutta step (``method="rk4"``); default: the step of :func:`step_rule`, interval by
        interval (``info["max_step"]`` is the largest step taken, ``info["steps"]`` their number).
    method : {"rk4", "scipy"}
    rtol : float
        Relative tolerance of ``method="scipy"`` (DOP853).
    p : array_like, optional
        Model parameters (default: the system's).
    discrete : bool
        The discrete-time design per controller sample of ``dt`` instead
        (:func:`swingup.lqr.discrete.discrete_tvlqr`, with ``substeps`` and ``discretisation``;
        ``max_step``, ``method`` and ``rtol`` do not apply).
    substeps, discretisation
        Of the discrete design.

    Returns
    -------
    GainSchedule

    Examples
    --------
    >>> import numpy as np
    >>> from swingup.models import paper_pendulum
    >>> from swingup.trajectory import SampledReference
    >>> sys1 = paper_pendulum()
    >>> up = SampledReference(np.array([0.0, 1.0]), np.zeros((2, 4)), np.zeros((2, 1)))
    >>> g = tvlqr(sys1, up, np.diag([10, 10, 50, 180]), 1.0)
    >>> bool(np.allclose(g.K[0], g.terminal.K, rtol=1e-8))   # at an equilibrium P stays at S
    True
    """
    if discrete:
        from .discrete import discrete_tvlqr

        return discrete_tvlqr(
            system, reference, Q, R, S, dt=dt, t_grid=t_grid, substeps=substeps, discretisation=discretisation, p=p
        )
    if method not in _METHODS:
        raise ShapeError(f"unknown Riccati method {method!r}; valid: {', '.join(_METHODS)}")
    t0 = time.perf_counter()
    n, m = system.n_states, system.n_inputs
    with single_thread_blas():  # matrices of a few rows: OpenBLAS's threads only cost here
        Qa, Ra = check_weights(Q, R, n, m)
        pv = system.param_values if p is None else np.asarray(p, dtype=float).reshape(-1)
        T = float(reference.horizon)
        if t_grid is None:
            t_out = uniform_grid(T, dt)
        else:
            t_out = np.asarray(t_grid, dtype=float)
            if t_out.ndim != 1 or t_out.size < 2 or np.any(np.diff(t_out) <= 0):
                raise ShapeError("t_grid must be increasing with at least two times")
            if abs(t_out[0]) > 1e-12 or abs(t_out[-1] - T) > 1e-9 * max(1.0, T):
                raise ShapeError(f"t_grid must run from 0 to the reference horizon {T}")
        probe = _probe(reference, T, samples=method == "rk4" and max_step is None)
        xT, uT = probe.xT, probe.uT
        terminal: LQRResult | None = None
        if S is None:
            terminal = _equilibrium_lqr(system, xT, uT, Qa, Ra, pv)
            Sa = terminal.S
        else:
            Sa, _ = check_weights(S, Ra, n, m, q_name="S")
    Rinv = np.linalg.inv(Ra)
    if method == "rk4":
        sweep, P = solve_sweep(RiccatiSweep(system, reference, t_out, max_step=max_step, p=pv, _probe=probe), Sa, Qa, Rinv, _probe=probe)
        Xr, Ur = sweep.x_ref, sweep.u_ref
        symmetric = bool(np.array_equal(Sa, Sa.T))
    else:
        from scipy.integrate import solve_ivp  # only this check needs it: kept off the import of the package

        def rhs(t: float, y: np.ndarray) -> np.ndarray:
            Xr, Ur = reference.evaluate(np.array([t]))
            A, B = system.linearize(Xr[0], Ur[0], pv)
            return riccati_rhs(y.reshape(n, n), A, B, Qa, Ra).reshape(-1)

        # integrate piece by piece between the reference's breakpoints (where its derivatives jump)
        br = np.asarray(reference.breakpoints, dtype=float)
        cuts = np.unique(np.concatenate([[0.0, T], br[(br > 0) & (br < T)]]))[::-1]
        atol = rtol * 1e-3 * max(1.0, float(np.max(np.abs(Sa))))
        y = Sa.reshape(-1)
        P = np.zeros((t_out.size, n, n))
        P[-1] = Sa
        for hi, lo in zip(cuts[:-1], cuts[1:], strict=True):
            sel = np.nonzero((t_out < hi - 1e-12) & (t_out > lo + 1e-12))[0][::-1]
            t_eval = np.concatenate([t_out[sel], [lo]])
            sol = solve_ivp(rhs, (hi, lo), y, method="DOP853", t_eval=t_eval, rtol=rtol, atol=atol)
            if not sol.success:
                raise NumericalError(f"the Riccati integration failed: {sol.message}")
            P[sel] = sol.y.T[:-1].reshape(-1, n, n)
            y = sol.y[:, -1]
            at_lo = np.nonzero(np.abs(t_out - lo) <= 1e-12)[0]
            P[at_lo] = y.reshape(n, n)
        P = 0.5 * (P + P.transpose(0, 2, 1))  # exactly symmetric
        symmetric = True
        Xr, Ur = reference.evaluate(t_out)
    return _schedule(
        system, t_out, P, Xr, Ur, pv, Qa, Ra, Sa, Rinv, terminal, symmetric=symmetric, t0=t0, method=method,
        info={"max_step": sweep.max_step, "steps": sweep.n_steps} if method == "rk4" else {},
    )
