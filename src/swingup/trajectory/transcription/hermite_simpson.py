"""Direct collocation (Hermite-Simpson, separated-input form) solved by IPOPT through CasADi.

Decision variables on a mesh ``t_0 = 0 < ... < t_N = T``: the knot states ``x_k``, the knot inputs
``u_k`` and the midpoint inputs ``u_c``. With ``f_k = f(x_k, u_k)`` and the midpoint state
``x_c = (x_k + x_{k+1})/2 + h/8 (f_k - f_{k+1})``, the collocation (defect) constraints are
``x_{k+1} - x_k - h/6 (f_k + 4 f(x_c, u_c) + f_{k+1}) = 0``, and the objective is Simpson's rule of
the running cost. Path bounds (input, track) hold on the whole interpolant by default
(``path_bounds="hull"``): on each interval the input is a quadratic with the Bernstein coefficients
``u_k, 2 u_c - (u_k + u_{k+1}) / 2, u_{k+1}`` and the state the cubic Hermite polynomial with the
coefficients ``x_k, x_k + h f_k / 3, x_{k+1} - h f_{k+1} / 3, x_{k+1}``; a polynomial lies in the
convex hull of its Bernstein coefficients, so bounding them bounds it between the knots too (the
input's middle coefficient is linear in the variables, the state's two inner ones need the model at
the knots). With ``path_bounds="points"`` the bounds hold at knots and midpoints only.

How the NLP is built (this is what makes the N-link problems fast):

* the variables are stored knot by knot, ``w = [x_0, u_0, u_c0, x_1, u_1, u_c1, ..., x_N, u_N]``, so
  interval ``k`` depends on the contiguous window ``z_k = [x_k, u_k, u_ck, x_{k+1}, u_{k+1}]``;
* the defects, the running cost and their exact first and second derivatives are small CasADi SX
  functions of one window (``z``, the step ``h``, the parameters and the scales), mapped over the
  intervals; the Jacobian of the constraints, the gradient of the objective and the (upper
  triangular) Hessian of the Lagrangian are assembled from the per-interval blocks by constant
  sparse matrices and handed to IPOPT (``jac_g``, ``grad_f``, ``hess_lag``), so no symbolic
  derivative of the whole NLP is ever formed;
* the mesh steps, the model parameters and the scales are NLP parameters, and the boundary values
  and bounds are numeric bounds, so one built solver (cached in :meth:`System.kernel` per model
  structure, number of intervals, running cost, bounded states and IPOPT options) serves every mesh
  of that size, every parameter copy of the model (``with_params``) and every transition;
* variables are scaled, ``w = D w_s`` with one scale per state and per input (bounds, boundary values
  and the initial guess decide them, see :func:`~swingup.trajectory.nlp.variable_scales`), and each
  defect row is divided by its state's scale.

The method is the member :data:`HERMITE_SIMPSON` of the transcription registry (name
``"hermite_simpson"``, see :mod:`swingup.trajectory.transcription`); :func:`solve_transition` is its
``solve``. What is not specific to the method (mesh, bounds, scales, IPOPT options and status,
compiled kernels, statistics) lives in :mod:`swingup.trajectory.nlp`.
"""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..._util.limits import check_budget, format_count
from ...errors import ShapeError
from ...models.system import System
from ..guesses import GUESSES, GuessLike, initial_values
from ..nlp import (
    check_path_bounds,
    check_solver_options,
    compile_kernels,
    input_bounds,
    ipopt_options,
    knot_bounds,
    knot_mesh,
    point_functions,
    run_ipopt,
    running_cost,
    solve_stats,
    sparsity_triplet,
    sum_matrix,
    variable_scales,
)
from ..problem import TransitionProblem
from ..refine import GRADE, DefectReport, subdivide_options
from ..result import Trajectory
from . import register_transcription

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CollocationOptions:
    """Options of :func:`solve_transition`.

    Parameters
    ----------
    n_intervals : int
        Number of mesh intervals (uniform mesh unless ``mesh`` is given).
    mesh : ndarray, optional
        Knot times from 0 to ``T`` (overrides ``n_intervals``).
    tol : float
        IPOPT's convergence tolerance.
    constr_viol_tol : float
        IPOPT's constraint-violation tolerance (the scaled collocation defect at the knots).
    max_iter : int
        IPOPT iteration limit.
    initial_guess : Trajectory, optional
        A previous solution to start from (its dense interpolant is sampled on the new mesh, with its
        time axis stretched to the new horizon; any transcription's trajectory will do).
    ipopt_options : dict, optional
        Extra IPOPT options, passed through.
    scaling : bool
        Scale the variables and the defects (see :func:`variable_scales`); ``False`` solves in
        physical units.
    state_scale, input_scale : array_like, optional
        Explicit scales (one per state / input) instead of the automatic ones.
    guess : str or callable
        The initial guess when ``initial_guess`` is not given: a name of
        :data:`swingup.trajectory.guesses.GUESSES` or a function ``(problem, mesh) -> (X, U, Uc)``.
    path_bounds : {"hull", "points"}
        ``"hull"``: the input and state bounds hold on the whole interpolant (its Bernstein
        coefficients are bounded, see the module notes); ``"points"``: at knots and midpoints only.
    warm_start : bool
        When the guess is a Hermite-Simpson solution of the same horizon and shape (states,
        inputs, bounded states) that carries its multipliers (``Trajectory.duals``: a refinement pass's previous solution,
        or a given ``initial_guess``, of this problem or a nearby one), start IPOPT from them too,
        carried to this mesh, with a small barrier parameter (:data:`WARM_START_IPOPT`); ``False``,
        or any other guess: a cold start from the guess's values.

    Notes
    -----
    ``n_intervals``, ``mesh``, ``max_iter`` and ``initial_guess`` are the fields every
    transcription's options have (:class:`~swingup.trajectory.transcription.TranscriptionOptions`).
    """

    n_intervals: int = 100
    mesh: np.ndarray | None = None
    tol: float = 1e-10
    constr_viol_tol: float = 1e-11
    max_iter: int = 1000
    initial_guess: Trajectory | None = None
    ipopt_options: dict[str, Any] | None = None
    scaling: bool = True
    state_scale: np.ndarray | None = None
    input_scale: np.ndarray | None = None
    guess: Any = "linear"
    path_bounds: str = "hull"
    warm_start: bool = True

    def __post_init__(self) -> None:
        check_solver_options(self)
        check_path_bounds(self)

    def replace(self, **changes: Any) -> CollocationOptions:
        """A copy with some fields changed."""
        from dataclasses import replace

        return replace(self, **changes)


# ---------------------------------------------------------------------------------------------- mesh / guess
NLP_BYTES_PER_INTERVAL = 1024
"""Memory of the transcription and IPOPT's solve per mesh interval, per squared number of states and
inputs (measured: about 560 bytes for the paper's pendulum and the triple; twice that for the
factorisation's growth over the iterations)."""


def check_nlp_size(problem: TransitionProblem, n_intervals: float, *, max_bytes: float | None = None) -> None:
    """Refuse a mesh of ``n_intervals`` whose optimisation would not fit the memory limit, before it is built."""
    n, m = problem.n_states, problem.n_inputs
    check_budget(
        f"the trajectory optimisation ({format_count(n_intervals)} mesh intervals of {n} states and {m} inputs)",
        float(n_intervals) * NLP_BYTES_PER_INTERVAL * (n + m) ** 2,
        "lower n_intervals",
        limit=max_bytes,
    )


def _mesh(problem: TransitionProblem, opts: CollocationOptions) -> np.ndarray:
    if opts.mesh is not None:
        check_nlp_size(problem, max(0, np.asarray(opts.mesh).size - 1))
    else:
        check_nlp_size(problem, int(opts.n_intervals))
    return knot_mesh(problem, int(opts.n_intervals), opts.mesh)


# ---------------------------------------------------------------------------------------------- the interpolant
@dataclass(frozen=True, eq=False)
class HermiteSimpsonReference:
    """The dense interpolant of a Hermite-Simpson solution (a :class:`~swingup.trajectory.reference.Reference`).

    On each interval ``[t_k, t_k + h]`` the state is the cubic whose derivative is the quadratic
    through ``f_k, f_c, f_{k+1}`` (the cubic Hermite interpolant through the knots, matching the
    midpoint state of the transcription), and the input is the quadratic through ``u_k, u_c, u_{k+1}``.

    Parameters
    ----------
    t : ndarray, shape (N+1,)
        Knot times.
    x, f : ndarray, shape (N+1, n)
        Knot states and the dynamics evaluated there.
    u : ndarray, shape (N+1, m)
        Knot inputs.
    f_mid : ndarray, shape (N, n)
        Dynamics at the interval midpoints.
    u_mid : ndarray, shape (N, m)
        Midpoint inputs.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    f: np.ndarray
    f_mid: np.ndarray
    u_mid: np.ndarray
    _h: np.ndarray = field(init=False, repr=False)
    _coef: tuple[np.ndarray, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ShapeError("knot times must be increasing")
        N = t.size - 1
        for k, rows in (("x", N + 1), ("u", N + 1), ("f", N + 1), ("f_mid", N), ("u_mid", N)):
            v = np.asarray(getattr(self, k), dtype=float)
            if v.ndim == 1:
                v = v[:, None]
            if v.shape[0] != rows:
                raise ShapeError(f"{k} needs {rows} rows, got {v.shape}")
            object.__setattr__(self, k, v)
        object.__setattr__(self, "t", t)
        h = np.diff(t)[:, None]
        object.__setattr__(self, "_h", h[:, 0])
        # per interval, the coefficients in s = (t - t_k) / h of [state | input], for Horner's rule:
        # x(s) = x_k + h [fk s + (-3 fk + 4 fc - fk1) s^2 / 2 + (2 fk - 4 fc + 2 fk1) s^3 / 3]
        # u(s) = uk + (-3 uk + 4 uc - uk1) s + (2 uk - 4 uc + 2 uk1) s^2
        fk, fc, fk1 = self.f[:-1], self.f_mid, self.f[1:]
        uk, uc, uk1 = self.u[:-1], self.u_mid, self.u[1:]
        cx = [self.x[:-1], h * fk, h * (-3 * fk + 4 * fc - fk1) / 2, h * (2 * fk - 4 * fc + 2 * fk1) / 3]
        cu = [uk, -3 * uk + 4 * uc - uk1, 2 * uk - 4 * uc + 2 * uk1, np.zeros_like(uk)]
        object.__setattr__(self, "_coef", tuple(np.ascontiguousarray(np.hstack([a, b])) for a, b in zip(cx, cu, strict=True)))

    @property
    def horizon(self) -> float:
        """The last knot time."""
        return float(self.t[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        """The knots: the input is only continuous there."""
        return self.t

    def _locate(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tc = np.clip(tq, self.t[0], self.t[-1])
        k = np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, self.t.size - 2)
        h = self._h[k]
        s = (tc - self.t[k]) / h  # in [0, 1]
        return k, s, h

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State and input of the interpolant (held at the ends)."""
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        k, s, _ = self._locate(tq)
        c0, c1, c2, c3 = self._coef  # each (N, n + m)
        s_ = s[:, None]
        V = np.take(c3, k, axis=0)  # Horner's rule, in place
        V *= s_
        V += np.take(c2, k, axis=0)
        V *= s_
        V += np.take(c1, k, axis=0)
        V *= s_
        V += np.take(c0, k, axis=0)
        n = self.x.shape[1]
        return V[:, :n], V[:, n:]

    def derivative(self, t: np.ndarray) -> np.ndarray:
        """Time derivative of the state interpolant (the quadratic through ``f_k, f_c, f_{k+1}``).

        It is continuous (``f_k`` at the knot ``t_k`` from both sides); zero outside ``[0, T]``,
        where the reference is held.
        """
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        k, s, _ = self._locate(tq)
        s_ = s[:, None]
        fk, fc, fk1 = self.f[k], self.f_mid[k], self.f[k + 1]
        out = fk * (1 - s_) * (1 - 2 * s_) + fc * 4 * s_ * (1 - s_) + fk1 * s_ * (2 * s_ - 1)
        out[(tq < self.t[0]) | (tq > self.t[-1])] = 0.0
        return out


# ---------------------------------------------------------------------------------------------- the NLP
def _interval_kernels(
    system: System, cost: ca.Function, cost_key: str, bounded: tuple[int, ...], hull: bool = True
) -> tuple[ca.Function, ca.Function, ca.Function, ca.Function, ca.Sparsity, ca.Sparsity]:
    """The per-interval functions (constraints and cost, gradient, Jacobian, Hessian), compiled.

    Inputs of each: the scaled window ``z``, the step ``h``, the parameters, the state and input
    scales (and, for the Hessian, the objective factor and the interval's multipliers). The
    constraints are the defects, then the path rows (:func:`_path_rows`). They do not
    depend on the number of intervals, so they are built (and compiled) once per model structure.

    The derivatives are written through the interpolation by hand (:func:`_interval_derivatives`),
    on the model's own derivatives at the three points of the interval (knot, midpoint, knot),
    which are calls of :func:`~swingup.trajectory.nlp.point_functions`: the generated C holds the
    model's Jacobian and weighted Hessian once, not three times inlined into a Hessian of the
    composition. For the triple pendulum that is 221 kB of C instead of 885 kB, compiled in 0.8 s
    instead of 7.8 s (N = 5: 3.8 s instead of 25 s), and the Hessian evaluates twice as fast.
    """
    key = f"hs_kernels|{bounded}|{cost_key}" + ("|hull" if hull else "")

    def build() -> tuple[ca.Function, ca.Function, ca.Function, ca.Function, ca.Sparsity, ca.Sparsity]:
        n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
        s = n + 2 * m
        nz = 2 * n + 3 * m
        f = system.casadi_f
        zs = ca.SX.sym("z", nz)
        h = ca.SX.sym("h")
        p = ca.SX.sym("p", q)
        sx = ca.SX.sym("sx", n)
        su = ca.SX.sym("su", m)
        z = zs * ca.vertcat(sx, su, su, sx, su)
        xk, uk, uc, xn, un = z[:n], z[n : n + m], z[n + m : s], z[s : s + n], z[s + n :]
        fk, fn = f(xk, uk, p), f(xn, un, p)
        xc = hs_midpoint(xk, xn, fk, fn, h)
        fc = f(xc, uc, p)
        d = hs_defect(xk, xn, fk, fc, fn, h) / sx
        g = ca.vertcat(d, *_path_rows(bounded, hull, xk, uk, uc, xn, un, xc, fk, fn, h))
        J = h / 6.0 * (cost(xk, uk, p) + 4.0 * cost(xc, uc, p) + cost(xn, un, p))
        args = [zs, h, p, sx, su]
        sigma = ca.SX.sym("sigma")
        lam = ca.SX.sym("lam", g.numel())
        tag = system.structure_key + "_" + hashlib.sha1(key.encode()).hexdigest()[:8]
        Jg, gradJ, H = _interval_derivatives(system, cost, tag, bounded, hull, args, sigma, lam)
        ivl_f = ca.Function(f"hs_ivl_{tag}", args, [g, J])
        # the values are compiled too (in CasADi's virtual machine they took a sixth of a solve), with
        # their reverse derivative (``adj1_``, found by name), which building the NLP asks for
        ivl, _, grad, jac, hess = _compile(
            [
                ivl_f,
                ivl_f.reverse(1),
                ca.Function(f"hs_grad_{tag}", args, [J, gradJ]),
                ca.Function(f"hs_jac_{tag}", args, [Jg.get_nz(False, ca.Slice())]),  # the nonzeros as a column
                ca.Function(f"hs_hess_{tag}", args + [sigma, lam], [H.get_nz(False, ca.Slice())]),
            ]
        )
        return ivl, grad, jac, hess, Jg.sparsity(), H.sparsity()

    return system.kernel(key, build)


def _rows_per_interval(n: int, m: int, nb: int, hull: bool) -> int:
    """An interval's constraint rows: ``n`` defects, then the path rows of ``nb`` bounded states (:func:`_path_rows`)."""
    return n + (2 * nb + m if hull else nb)


def _path_rows(
    bounded: tuple[int, ...], hull: bool, xk: Any, uk: Any, uc: Any, xn: Any, un: Any, xc: Any, fk: Any, fn: Any, h: Any
) -> list[Any]:
    """An interval's path-constraint rows after its defects (bounded like the quantity they bound).

    ``hull``: the bounded states' inner Bernstein coefficients ``x_k + h f_k / 3`` (all bounded
    states), then ``x_{k+1} - h f_{k+1} / 3``, then the input's middle coefficient
    ``2 u_c - (u_k + u_{k+1}) / 2``; else the bounded states at the midpoint.
    """
    if not hull:
        return [xc[i] for i in bounded]
    return [xk[i] + h / 3.0 * fk[i] for i in bounded] + [xn[i] - h / 3.0 * fn[i] for i in bounded] + [2.0 * uc - 0.5 * (uk + un)]


def _interval_derivatives(
    system: System, cost: ca.Function, tag: str, bounded: tuple[int, ...], hull: bool, args: list[ca.SX], sigma: ca.SX, lam: ca.SX
) -> tuple[ca.SX, ca.SX, ca.SX]:
    """The Jacobian of an interval's constraints, the gradient of its cost and the upper triangle of
    the Hessian of its Lagrangian ``sigma J + lam . g``, all in the scaled window ``z``.

    With ``v = (x, u)`` at a point, ``A_v = df/dv`` there and the midpoint state
    ``x_c = (x_k + x_n) / 2 + h/8 (f_k - f_n)``, the chain rule gives ``d v_c / d z = E_c`` (its state
    rows ``[I/2 + h/8 A_k | h/8 B_k | 0 | I/2 - h/8 A_n | -h/8 B_n]``, its input rows picking ``u_c``).
    For the Hessian, with ``w = lam_d / s_x`` (the defect rows' multipliers over their scales),
    ``Lagrangian = psi_k(v_k) + psi_n(v_n) + psi_c(v_c(z)) + lam_b . x_c(z) + linear`` with
    ``psi_k = sigma h/6 L - h/6 w . f`` (likewise at ``n``) and ``psi_c = 4 sigma h/6 L - 4 h/6 w . f``;
    so, with ``gamma = d psi_c / d x_c + lam_b`` (the weight of the curvature of ``x_c``),

        ``H = H_k(-h/6 w + h/8 gamma) + H_n(-h/6 w - h/8 gamma) + E_c^T H_c(-4 h/6 w) E_c``,

    each ``H_.(weights)`` the weighted Hessian of the model and the cost at its point (``hw``). With
    ``hull`` the path rows are not ``x_c`` but ``x_k + h/3 f_k``, ``x_n - h/3 f_n`` (their multipliers
    ``mu_k``, ``mu_n`` add ``h/3 mu_k`` to the weights at ``k`` and ``-h/3 mu_n`` at ``n``; ``gamma``
    has no ``lam_b``) and the input's middle coefficient (linear). The results equal the derivatives
    of the composed expression to rounding (1e-15 relative) and have the same sparsity.
    """
    zs, h, p, sx, su = args
    n, m = system.n_states, system.n_inputs
    nv, nz = n + m, 2 * n + 3 * m
    pt, hw = point_functions(system, cost, tag)
    D = ca.vertcat(sx, su, su, sx, su)
    z = zs * D
    xk, uk, uc, xn, un = z[:n], z[n : n + m], z[n + m : n + 2 * m], z[n + 2 * m : 2 * n + 2 * m], z[2 * n + 2 * m :]
    fk, _, Jk, gLk = pt(xk, uk, p)
    fn, _, Jn, gLn = pt(xn, un, p)
    xc = hs_midpoint(xk, xn, fk, fn, h)
    _, _, Jc, gLc = pt(xc, uc, p)
    eye = ca.SX.eye(n)
    Dxc = ca.horzcat(0.5 * eye + h / 8.0 * Jk[:, :n], h / 8.0 * Jk[:, n:], ca.SX(n, m), 0.5 * eye - h / 8.0 * Jn[:, :n], -h / 8.0 * Jn[:, n:])
    Ec = ca.vertcat(Dxc, ca.horzcat(ca.SX(m, nv), ca.SX.eye(m), ca.SX(m, nv)))
    at_k = ca.horzcat(Jk, ca.SX(n, nz - nv))
    at_n = ca.horzcat(ca.SX(n, nz - nv), Jn)
    linear = ca.horzcat(-eye, ca.SX(n, 2 * m), eye, ca.SX(n, m))
    dd = ca.diag(1.0 / sx) @ (linear - h / 6.0 * (at_k + 4.0 * (Jc @ Ec) + at_n))
    nb = len(bounded)
    wk, wn = ca.SX(n, 1), ca.SX(n, 1)  # the path rows' curvature weights on the model at k and n
    if hull:
        ek = ca.horzcat(eye, ca.SX(n, nz - n)) + h / 3.0 * at_k
        en = ca.horzcat(ca.SX(n, n + 2 * m), eye, ca.SX(n, m)) - h / 3.0 * at_n
        half = 0.5 * ca.SX.eye(m)
        eu = ca.horzcat(ca.SX(m, n), -half, 2.0 * ca.SX.eye(m), ca.SX(m, n), -half)
        rows = ca.vertcat(dd, ek[list(bounded), :], en[list(bounded), :], eu) if bounded else ca.vertcat(dd, eu)
        for j, i in enumerate(bounded):
            wk[i] += h / 3.0 * lam[n + j]
            wn[i] -= h / 3.0 * lam[n + nb + j]
    else:
        rows = ca.vertcat(dd, Dxc[list(bounded), :]) if bounded else dd
    Jg = rows @ ca.diag(D)
    gradJ = D * (h / 6.0 * (ca.vertcat(gLk, ca.SX(nz - nv, 1)) + 4.0 * (Ec.T @ gLc) + ca.vertcat(ca.SX(nz - nv, 1), gLn)))
    w = lam[:n] / sx
    gamma = 4.0 * h / 6.0 * (sigma * gLc[:n] - Jc[:, :n].T @ w)
    if not hull:
        for j, i in enumerate(bounded):
            gamma[i] += lam[n + j]

    def full(upper: ca.SX) -> ca.SX:
        return upper + ca.triu(upper, False).T

    Hk = full(hw(xk, uk, p, -h / 6.0 * w + h / 8.0 * gamma + wk, sigma * h / 6.0))
    Hn = full(hw(xn, un, p, -h / 6.0 * w - h / 8.0 * gamma + wn, sigma * h / 6.0))
    Hc = full(hw(xc, uc, p, -4.0 * h / 6.0 * w, 4.0 * sigma * h / 6.0))
    Hz = Ec.T @ Hc @ Ec
    Hz[:nv, :nv] += Hk
    Hz[nz - nv :, nz - nv :] += Hn
    H = ca.triu(ca.diag(D) @ Hz @ ca.diag(D))
    return Jg, gradJ, H


def _compile(funs: list[ca.Function]) -> list[ca.Function]:
    """The kernels as compiled C (``hs_kernels_<hash>.so`` in the cache), see :func:`~swingup.trajectory.nlp.compile_kernels`."""
    return compile_kernels(funs, "hs_kernels")


class _HSNLP:
    """The Hermite-Simpson NLP of one model structure and mesh size, with its IPOPT solver."""

    def __init__(
        self,
        system: System,
        N: int,
        cost: ca.Function,
        cost_key: str,
        bounded: tuple[int, ...],
        ipopt: dict[str, Any],
        hull: bool = True,
    ) -> None:
        t0 = time.perf_counter()
        n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
        s = n + 2 * m
        nz = 2 * n + 3 * m
        nb = len(bounded)
        ng = _rows_per_interval(n, m, nb, hull)
        self.N, self.n, self.m, self.s, self.nz, self.nb, self.ng = N, n, m, s, nz, nb, ng
        self.hull = hull
        self.nw = N * s + n + m
        ivl, grad_k, jac, hes, spJ, spH = _interval_kernels(system, cost, cost_key, bounded, hull)
        self.kernels = (ivl, grad_k, jac, hes)

        # ---- assembly patterns
        ks = np.arange(N)
        rJ, cJ = (np.asarray(v) for v in spJ.get_triplet())
        rows = (ks[:, None] * ng + rJ[None, :]).reshape(-1)
        cols = (ks[:, None] * s + cJ[None, :]).reshape(-1)
        sp_jac, mapping = sparsity_triplet(N * ng, self.nw, rows, cols)
        jac_perm = np.empty(len(mapping), dtype=int)
        jac_perm[mapping] = np.arange(len(mapping))  # no duplicates: a permutation
        rH, cH = (np.asarray(v) for v in spH.get_triplet())
        hrows = (ks[:, None] * s + rH[None, :]).reshape(-1)
        hcols = (ks[:, None] * s + cH[None, :]).reshape(-1)
        sp_hes, hmap = sparsity_triplet(self.nw, self.nw, hrows, hcols)
        M_hes = sum_matrix(sp_hes.nnz(), hmap)
        gcols = (ks[:, None] * s + np.arange(nz)[None, :]).reshape(-1)
        M_grad = sum_matrix(self.nw, gcols)

        # ---- MX graph
        W = ca.MX.sym("w", self.nw)
        self.n_p = N + q + n + m
        Pp = ca.MX.sym("p", self.n_p)
        Hrow = Pp[:N].T
        pv, sxv, suv = Pp[N : N + q], Pp[N + q : N + q + n], Pp[N + q + n :]
        Z = ca.reshape(W[gcols.tolist()], nz, N)
        G, Jk = ivl.map(N)(Z, Hrow, pv, sxv, suv)
        Jsum = ca.sum2(Jk)
        Gv = ca.vec(G)
        Jnz = jac.map(N)(Z, Hrow, pv, sxv, suv)
        Jk2, Gr = grad_k.map(N)(Z, Hrow, pv, sxv, suv)
        grad = ca.mtimes(M_grad, ca.vec(Gr))
        sig = ca.MX.sym("lam_f")
        LG = ca.MX.sym("lam_g", N * ng)
        Hnz = hes.map(N)(Z, Hrow, pv, sxv, suv, sig, ca.reshape(LG, ng, N))
        Hglob = ca.MX(sp_hes, ca.mtimes(M_hes, ca.vec(Hnz)))
        Jglob = ca.MX(sp_jac, ca.vec(Jnz)[jac_perm.tolist()])
        opts: dict[str, Any] = {
            "ipopt": dict(ipopt),
            "print_time": False,
            "error_on_fail": False,
            "grad_f": ca.Function("nlp_grad_f", [W, Pp], [ca.sum2(Jk2), grad], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("nlp_jac_g", [W, Pp], [Gv, Jglob], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function(
                "nlp_hess_l", [W, Pp, sig, LG], [Hglob], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]
            ),
        }
        nlp = {"x": W, "p": Pp, "f": Jsum, "g": Gv}
        self.solver = ca.nlpsol("hermite_simpson", "ipopt", nlp, opts)
        self.build_time = time.perf_counter() - t0
        log.debug("built the Hermite-Simpson NLP (%d intervals, %d variables) in %.3f s", N, self.nw, self.build_time)

    def scales(self, sx: np.ndarray, su: np.ndarray) -> np.ndarray:
        """The variable scale vector ``D`` of ``w = D w_s``."""
        blk = np.concatenate([sx, su, su])
        return np.concatenate([np.tile(blk, self.N), sx, su])

    def pack(self, X: np.ndarray, U: np.ndarray, Uc: np.ndarray) -> np.ndarray:
        """Knot-by-knot layout of states and inputs."""
        N = self.N
        body = np.hstack([X[:N], U[:N], Uc]).reshape(-1)
        return np.concatenate([body, X[N], U[N]])

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inverse of :meth:`pack`."""
        N, n, m, s = self.N, self.n, self.m, self.s
        body = w[: N * s].reshape(N, s)
        X = np.vstack([body[:, :n], w[N * s : N * s + n]])
        U = np.vstack([body[:, n : n + m], w[N * s + n :]])
        return X, U, body[:, n + m :].copy()


WARM_START_IPOPT: dict[str, Any] = {
    "warm_start_init_point": "yes",
    "mu_init": 1e-6,
    "warm_start_bound_push": 1e-9,
    "warm_start_bound_frac": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
    "warm_start_slack_bound_frac": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
}
"""IPOPT's options of a warm start (``CollocationOptions.warm_start``): the multipliers given, the
barrier parameter small and the start hardly pushed off its bounds (the user's ``ipopt_options``
win)."""


def _nlp(problem: TransitionProblem, N: int, opts: CollocationOptions, warm: bool = False) -> _HSNLP:
    """The built NLP of the problem's model structure, ``N`` intervals, cost, bounded states and IPOPT options."""
    sys_ = problem.system
    bounded = tuple(sys_.state_index(k) for k in problem.state_bounds)
    ipopt = ipopt_options(opts.tol, opts.constr_viol_tol, opts.max_iter, {**(WARM_START_IPOPT if warm else {}), **(opts.ipopt_options or {})})
    cost, cost_key = running_cost(problem)
    hull = opts.path_bounds == "hull"
    key = f"hs_nlp|{N}|{bounded}|{cost_key}|{hull}|{sorted((k, repr(v)) for k, v in ipopt.items())}"
    return sys_.kernel(key, lambda: _HSNLP(sys_, N, cost, cost_key, bounded, ipopt, hull))


def hs_midpoint(xk: Any, xn: Any, fk: Any, fn: Any, h: Any) -> Any:
    """The Hermite-Simpson midpoint state: the cubic through both knots with their slopes, at ``t + h/2``.

    Written once for NumPy arrays and CasADi expressions alike (the NLP's kernels, the ensemble's,
    and the numerical defects of a solution).
    """
    return 0.5 * (xk + xn) + h / 8.0 * (fk - fn)


def hs_defect(xk: Any, xn: Any, fk: Any, fc: Any, fn: Any, h: Any) -> Any:
    """The Hermite-Simpson (Simpson's rule) collocation defect of one interval, unscaled."""
    return xn - xk - h / 6.0 * (fk + 4.0 * fc + fn)


def hs_midpoint_defects(
    system: System, mesh: np.ndarray, X: np.ndarray, U: np.ndarray, Uc: np.ndarray, p: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Knot dynamics, midpoint states and dynamics, and the collocation defects of a solution.

    Returns ``(F, Xc, Fc, defect)`` with ``F`` (N+1, n) at the knots and the others (N, n).
    """
    h = np.diff(mesh)[:, None]
    F = system.f_many(X, U, p)
    Xc = hs_midpoint(X[:-1], X[1:], F[:-1], F[1:], h)
    Fc = system.f_many(Xc, Uc, p)
    defect = hs_defect(X[:-1], X[1:], F[:-1], Fc, F[1:], h)
    return F, Xc, Fc, defect


# ---------------------------------------------------------------------------------------------- multipliers
@dataclass(frozen=True)
class HSMultipliers:
    """The multipliers of a Hermite-Simpson solution in physical units, for a warm start on another mesh.

    Attributes
    ----------
    t : ndarray (N+1,)
        The knots.
    x, u : ndarray (N+1, n), (N+1, m)
        The bound multipliers of the knot states and inputs.
    uc : ndarray (N, m)
        The bound multipliers of the midpoint inputs.
    rows : ndarray (N, ng)
        Each interval's constraint multipliers: its defects (of the unscaled defect), then its path rows.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    uc: np.ndarray
    rows: np.ndarray

    def on_mesh(self, mesh: np.ndarray, n: int) -> HSMultipliers:
        """The multipliers carried to ``mesh`` (a mesh of the same horizon), ``n`` states.

        A defect's multiplier approximates the costate, whatever the step, and is taken from the
        interval that holds the new interval's midpoint; the multipliers of inequalities scale with
        the step they stand for (an interval's path rows with its length, a knot's bounds with half
        the steps beside it), so their densities are carried (linearly between the knots for the
        knots' bounds) and multiplied by the new steps.
        """
        mesh = np.asarray(mesh, dtype=float)
        h_old, h_new = np.diff(self.t), np.diff(mesh)
        i = np.clip(np.searchsorted(self.t, 0.5 * (mesh[:-1] + mesh[1:]), side="right") - 1, 0, h_old.size - 1)
        ratio = (h_new / h_old[i])[:, None]
        rows = self.rows[i].copy()
        rows[:, n:] *= ratio

        def knot_weights(t: np.ndarray) -> np.ndarray:
            h = np.diff(t)
            return 0.5 * (np.concatenate([[0.0], h]) + np.concatenate([h, [0.0]]))[:, None]

        w_old, w_new = knot_weights(self.t), knot_weights(mesh)

        def at_knots(v: np.ndarray) -> np.ndarray:
            dens = v / w_old
            return np.column_stack([np.interp(mesh, self.t, dens[:, j]) for j in range(v.shape[1])]) * w_new

        return HSMultipliers(t=mesh, x=at_knots(self.x), u=at_knots(self.u), uc=self.uc[i] * ratio, rows=rows)


def _warm_multipliers(guess: GuessLike, problem: TransitionProblem, mesh: np.ndarray, ng: int) -> HSMultipliers | None:
    """The guess's multipliers on ``mesh`` when it is a Hermite-Simpson solution of the same horizon and shape."""
    duals = getattr(guess, "duals", None)
    if not isinstance(duals, HSMultipliers) or not isinstance(guess, Trajectory):
        return None
    shape = (duals.rows.shape[1], duals.x.shape[1], duals.u.shape[1])
    if abs(guess.horizon - problem.T) > 1e-9 * problem.T or shape != (ng, problem.n_states, problem.n_inputs):
        return None
    return duals.on_mesh(mesh, problem.n_states)


# ---------------------------------------------------------------------------------------------- solve
def _solve(problem: TransitionProblem, opts: CollocationOptions, guess: GuessLike) -> Trajectory:
    t_start = time.perf_counter()
    sys_ = problem.system
    n = sys_.n_states
    mesh = _mesh(problem, opts)
    N = mesh.size - 1
    h = np.diff(mesh)
    ng = _rows_per_interval(n, problem.n_inputs, len(problem.state_bounds), opts.path_bounds == "hull")
    warm = _warm_multipliers(guess, problem, mesh, ng) if opts.warm_start else None
    tr = _nlp(problem, N, opts, warm is not None)

    X0, U0, Uc0 = initial_values(problem, mesh, guess)
    sx, su = variable_scales(problem, X0, np.vstack([U0, Uc0]), opts)
    D = tr.scales(sx, su)

    # bounds in physical units, knot-by-knot layout
    lbX, ubX, lbU, ubU = knot_bounds(problem, N + 1)
    ulo, uhi = input_bounds(problem)
    lbUc, ubUc = np.tile(ulo, (N, 1)), np.tile(uhi, (N, 1))
    if tr.hull:  # u_c is a convex combination of the input's coefficients: bounding it too would make them degenerate
        lbUc, ubUc = np.full_like(lbUc, -np.inf), np.full_like(ubUc, np.inf)
    lbw = tr.pack(lbX, lbU, lbUc) / D
    ubw = tr.pack(ubX, ubU, ubUc) / D
    w0 = np.clip(tr.pack(X0, U0, Uc0) / D, lbw, ubw)
    lbg = np.zeros((N, tr.ng))
    ubg = np.zeros((N, tr.ng))
    nb = tr.nb
    for j, name in enumerate(problem.state_bounds):
        lbg[:, n + j], ubg[:, n + j] = problem.state_bounds[name]
        if tr.hull:
            lbg[:, n + nb + j], ubg[:, n + nb + j] = problem.state_bounds[name]
    if tr.hull:
        lbg[:, n + 2 * nb :], ubg[:, n + 2 * nb :] = ulo, uhi
    pp = np.concatenate([h, sys_.param_values, sx, su])
    row_scale = np.concatenate([sx, np.ones(tr.ng - n)])  # the defect rows are divided by the state scales
    start: dict[str, np.ndarray] = {}
    if warm is not None:
        start = {"lam_x0": tr.pack(warm.x, warm.u, warm.uc) * D, "lam_g0": (warm.rows * row_scale).reshape(-1)}

    sol = run_ipopt(
        tr.solver, problem=problem, n_intervals=N, max_iter=opts.max_iter, method="hermite_simpson",
        x0=w0, lbx=lbw, ubx=ubw, lbg=lbg.reshape(-1), ubg=ubg.reshape(-1), p=pp, **start,
    )
    Xs, Us, Ucs = tr.unpack(sol.x * D)
    Fk, _, Fcs, knot_defect = hs_midpoint_defects(sys_, mesh, Xs, Us, Ucs)
    ref = HermiteSimpsonReference(t=mesh, x=Xs, u=Us, f=Fk, f_mid=Fcs, u_mid=Ucs)
    stats = solve_stats(sol, t_start, float(np.max(np.abs(knot_defect))))
    duals = None
    if sol.lam_x is not None and sol.lam_g is not None:
        lx, lu, luc = tr.unpack(sol.lam_x / D)
        duals = HSMultipliers(t=mesh, x=lx, u=lu, uc=luc, rows=sol.lam_g.reshape(N, tr.ng) / row_scale)
    return Trajectory(problem=problem, reference=ref, stats=stats, transcription=HermiteSimpson.name, knots=mesh, duals=duals)


class HermiteSimpson:
    """The Hermite-Simpson transcription as a member of the registry (see
    :class:`~swingup.trajectory.transcription.Transcription`).

    Attributes
    ----------
    name : str
        ``"hermite_simpson"``.
    options_type : type
        :class:`CollocationOptions`.
    guesses : tuple of str
        Every named guess of :data:`~swingup.trajectory.guesses.GUESSES`.
    defect_order : int
        The order in the mesh step of the dense defect (3: the state's derivative is the quadratic
        through the model at the knots and the midpoint).
    """

    name: str = "hermite_simpson"
    options_type: type = CollocationOptions
    guesses: tuple[str, ...] = tuple(GUESSES)
    defect_order: int = 3

    def solve(
        self, problem: TransitionProblem, options: CollocationOptions | None = None, *, guess: GuessLike | None = None
    ) -> Trajectory:
        """Solve ``problem`` on the options' mesh; see :func:`solve_transition`.

        ``guess`` (a name, a function or a previous solution) overrides the options'
        ``initial_guess`` and ``guess``.
        """
        opts = options or CollocationOptions()
        if guess is None:
            guess = opts.initial_guess if opts.initial_guess is not None else opts.guess
        return _solve(problem, opts, guess)

    def refine(
        self, traj: Trajectory, options: CollocationOptions, defect: DefectReport, tol: float
    ) -> CollocationOptions | None:
        """The options on the subdivided mesh (:func:`~swingup.trajectory.refine.subdivide_options`, split
        by the defect order, neighbouring steps within a factor :data:`~swingup.trajectory.refine.GRADE`)."""
        return subdivide_options(traj, options, defect, tol, order=self.defect_order, grade=GRADE)

    def __repr__(self) -> str:
        return "HermiteSimpson()"


HERMITE_SIMPSON = HermiteSimpson()
"""The registered member (``get_transcription("hermite_simpson")``)."""

register_transcription(HERMITE_SIMPSON.name, HERMITE_SIMPSON)


def solve_transition(
    problem: TransitionProblem, options: CollocationOptions | None = None, *, guess: GuessLike | None = None
) -> Trajectory:
    """Solve a transition problem by Hermite-Simpson collocation with IPOPT (one mesh, one guess).

    The NLP of a given model structure and mesh size is built once and reused (see the module
    notes); a later solve of the same size costs IPOPT's iterations only. For refinement until
    the dense reference meets a defect tolerance, retries and continuation, use
    :func:`swingup.trajectory.retry.solve_robust`.

    Parameters
    ----------
    problem : TransitionProblem
    options : CollocationOptions, optional
    guess : str, callable or Trajectory, optional
        Overrides ``options.initial_guess`` and ``options.guess`` (see
        :func:`swingup.trajectory.guesses.resolve_guess`).

    Returns
    -------
    Trajectory
        With the dense interpolant (:class:`HermiteSimpsonReference`), the solver status,
        iterations, wall time and the defects.

    Raises
    ------
    TransitionInfeasibleError
        IPOPT found no feasible trajectory (the message names the bounds and the horizon).
    SolverError
        IPOPT stopped for another reason (iteration limit, numerical trouble).

    Examples
    --------
    >>> from swingup.trajectory import paper_problem, solve_transition
    >>> traj = solve_transition(paper_problem())
    >>> traj.stats.success
    True
    """
    return HERMITE_SIMPSON.solve(problem, options, guess=guess)
