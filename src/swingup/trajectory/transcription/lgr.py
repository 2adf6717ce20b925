"""Legendre-Gauss-Radau (LGR) collocation with hp mesh refinement, solved by IPOPT through CasADi.

The method of the GPOPS-II family (Garg et al. 2010; Patterson & Rao 2014). The horizon is split
into mesh intervals ``[t_k, t_{k+1}]`` of width ``h_k``; interval ``k`` carries a polynomial of
degree ``N_k`` (its own *degree*) in the local time ``tau in [-1, 1]``,
``t = t_k + (tau + 1) h_k / 2``:

* the **collocation points** are the ``N_k`` LGR points ``-1 = tau_1 < ... < tau_{N_k} < 1`` (the roots of
  ``P_{N-1} + P_N``), computed as ``-1`` and the Gauss-Jacobi nodes of weight ``(1 + tau)``
  (Golub-Welsch, :func:`scipy.special.roots_jacobi`), which is stable at every degree;
* the **support points** are the collocation points and ``tau = +1``, which is the first point of
  the next interval: the state at an interval boundary is one variable shared by the two intervals
  (no linking constraint);
* the **defects** are ``sum_j D_ij x_j - h_k / 2 f(x_i, u_i) = 0`` at each collocation point, with
  the differentiation matrix ``D_ij = l_j'(tau_i)`` of the Lagrange basis of the support points
  (:func:`lgr_differentiation_matrix`, barycentric, rows summing to zero);
* the objective is the LGR quadrature ``sum_k h_k / 2 sum_i w_i L(x_i, u_i)`` (exact for
  polynomials of degree ``2 N_k - 2``);
* the **path bounds** (input, bounded states) hold at the points by default
  (``path_bounds="points"``); with ``path_bounds="hull"`` on the whole interpolant: an interval's
  polynomials have Bernstein coefficients that are a fixed linear map of their values at the points
  (:func:`bernstein_matrix`), and a polynomial lies in the convex hull of its coefficients, so linear
  constraints on the inner coefficients (one quantity per row: constant rows in the scaled
  variables) bound it between the points too. The hull is not the default here: on the presets it
  changes which local solution IPOPT reaches, and the triple's then misses the TV-LQR sweep's
  accuracy at its default step (see docs/trajectory.md).

For the tracking controller:

* the input is a variable at every collocation point and at ``T`` (GPOPS-II has none at ``T``): the
  final interval is also collocated at ``tau = +1`` (one more defect row), so ``u(T)`` is
  determined by the dynamics and the boundary condition ``u(T) = uT`` is exact;
* the interpolant (:class:`LGRReference`) is the degree-``N_k`` polynomial through the support
  points for the state and the degree-``N_k - 1`` polynomial through the collocation points for the
  input (the input the defects see), degree ``N_K`` through ``u(T)`` too on the last interval. As in
  GPOPS-II the input is not forced continuous across a boundary (where it may jump, the reference is
  right-continuous): imposing it made the NLPs of the chains converge in ten times the iterations.

The NLP: the variables are stored point by point, ``w = [x_1, u_1, x_2, u_2, ..., x_P, u_P]`` (``P``
points, the last at ``T``); the defects are a constant sparse linear map of the states plus one term
per point, so their Jacobian is that matrix plus one block per point and the Hessian of the
Lagrangian is block-diagonal, one block per point. The per-point functions (the model's Jacobian
and weighted Hessian, from :func:`~swingup.trajectory.nlp.point_functions`) are compiled once per
model structure and mapped over the points; the built solver is cached per degree pattern, so a
later solve on the same pattern (any interval widths, model parameters, scales) costs IPOPT's
iterations only.

**hp refinement** (:func:`hp_refine`, the member's ``refine``), driven by the per-interval dense
defect ``e_k`` (:func:`~swingup.trajectory.refine.dense_defect_report`) against the tolerance
``eps``: an interval where a bound (input or state) becomes active or inactive is split at the
switch (the solution is not smooth there, a higher degree does not help); a smooth interval that
fails raises its degree by ``P_k = ceil(log(e_k / eps) / log(N_k))`` (Patterson, Hager & Rao 2015)
while ``N_k + P_k <= max_degree``, and is split into ``max(2, ceil((N_k + P_k) / min_degree))``
equal intervals of ``min_degree`` otherwise.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from scipy.special import roots_jacobi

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
from ..refine import DefectReport
from ..result import Trajectory
from . import register_transcription
from .hermite_simpson import check_nlp_size

log = logging.getLogger(__name__)

MAX_DEGREE = 30
"""The largest degree of an interval (the nodes and matrices are accurate well beyond it)."""


# ---------------------------------------------------------------------------------------------- nodes and matrices
def lgr_nodes(N: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``N`` Legendre-Gauss-Radau points on ``[-1, 1)`` (``-1`` included) and their quadrature weights.

    Parameters
    ----------
    N : int
        Number of points (``>= 1``).

    Returns
    -------
    tau : ndarray, shape (N,)
        Increasing, ``tau[0] = -1``.
    w : ndarray, shape (N,)
        Weights summing to 2; ``sum w g(tau)`` is exact for polynomials ``g`` of degree ``<= 2N - 2``.

    Examples
    --------
    >>> tau, w = lgr_nodes(3)
    >>> np.round(tau, 6).tolist(), round(float(w.sum()), 12)
    ([-1.0, -0.289898, 0.689898], 2.0)
    """
    N = int(N)
    if not 1 <= N <= MAX_DEGREE:
        raise ShapeError(f"the number of LGR points must be between 1 and {MAX_DEGREE}, got {N}")
    if N == 1:
        return np.array([-1.0]), np.array([2.0])
    x, wj = roots_jacobi(N - 1, 0.0, 1.0)
    tau = np.concatenate([[-1.0], x])
    w = np.concatenate([[2.0 / N**2], wj / (1.0 + x)])
    return tau, w


def barycentric_weights(s: np.ndarray) -> np.ndarray:
    """The barycentric weights ``b_j = 1 / prod_{m != j} (s_j - s_m)`` of distinct points ``s``."""
    s = np.asarray(s, dtype=float)
    diff = s[:, None] - s[None, :]
    np.fill_diagonal(diff, 1.0)
    return 1.0 / np.prod(diff, axis=1)


def lgr_support(N: int) -> np.ndarray:
    """The ``N + 1`` support points of a degree-``N`` interval: the ``N`` LGR points and ``+1``."""
    return np.concatenate([lgr_nodes(N)[0], [1.0]])


def differentiation_matrix(s: np.ndarray) -> np.ndarray:
    """The square matrix ``D_ij = l_j'(s_i)`` of the Lagrange basis of the points ``s`` (barycentric form).

    Rows sum to zero exactly (the diagonal is the negative sum of the row), so constants have zero
    derivative; ``D @ p(s) = p'(s)`` for every polynomial ``p`` of degree ``< len(s)``.
    """
    s = np.asarray(s, dtype=float)
    b = barycentric_weights(s)
    diff = s[:, None] - s[None, :]
    np.fill_diagonal(diff, 1.0)
    D = (b[None, :] / b[:, None]) / diff
    np.fill_diagonal(D, 0.0)
    np.fill_diagonal(D, -D.sum(axis=1))
    return D


def lgr_differentiation_matrix(N: int) -> np.ndarray:
    """The ``N x (N + 1)`` LGR differentiation matrix: the derivative at the ``N`` collocation points of
    the degree-``N`` polynomial through the ``N + 1`` support points (:func:`lgr_support`).

    Examples
    --------
    >>> D = lgr_differentiation_matrix(4)
    >>> s = lgr_support(4)
    >>> bool(np.allclose(D @ s**4, 4 * s[:-1] ** 3))
    True
    """
    return differentiation_matrix(lgr_support(N))[:-1]


def lagrange_matrix(s: np.ndarray, tau: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """The values ``l_j(tau_q)`` (M, len(s)) of the Lagrange basis of ``s`` at ``tau`` (barycentric, exact at nodes)."""
    s = np.asarray(s, dtype=float)
    tq = np.atleast_1d(np.asarray(tau, dtype=float))
    b = barycentric_weights(s) if b is None else b
    diff = tq[:, None] - s[None, :]
    hit = diff == 0.0
    diff[hit] = 1.0
    L = b[None, :] / diff
    L /= L.sum(axis=1, keepdims=True)
    rows = np.any(hit, axis=1)
    if np.any(rows):
        L[rows] = hit[rows].astype(float)
    return L


def bernstein_matrix(s: np.ndarray) -> np.ndarray:
    """The matrix ``B`` with ``b = B p(s)``: the Bernstein coefficients on ``[-1, 1]`` of the polynomial of
    degree ``len(s) - 1`` through its values at the distinct points ``s`` (``b_0 = p(-1)``, ``b_N = p(1)``).

    Examples
    --------
    >>> s = lgr_support(3)
    >>> bool(np.allclose(bernstein_matrix(s) @ (s**2), [1.0, -1.0 / 3.0, -1.0 / 3.0, 1.0]))
    True
    """
    s = np.asarray(s, dtype=float)
    N = s.size - 1
    r = (s + 1.0) / 2.0
    j = np.arange(N + 1)
    A = np.array([math.comb(N, int(k)) for k in j])[None, :] * r[:, None] ** j[None, :] * (1.0 - r[:, None]) ** (N - j)[None, :]
    return np.linalg.inv(A)


# ---------------------------------------------------------------------------------------------- options
@dataclass(frozen=True)
class LGROptions:
    """Options of the LGR transcription.

    Parameters
    ----------
    n_intervals : int
        Number of mesh intervals (uniform mesh unless ``mesh`` is given).
    mesh : ndarray, optional
        Interval boundaries from 0 to ``T`` (overrides ``n_intervals``); the refinement sets it.
    degree : int
        The degree (number of LGR points) of every interval unless ``degrees`` is given.
    degrees : tuple of int, optional
        One degree per interval (the refinement sets it, with ``mesh``).
    min_degree, max_degree : int
        The degrees the hp refinement keeps to: a split interval starts at ``min_degree``, a degree
        that would pass ``max_degree`` splits instead.
    tol, constr_viol_tol : float
        IPOPT's tolerances.
    max_iter : int
        IPOPT iteration limit.
    initial_guess : Trajectory, optional
        A previous solution to start from (of any transcription; time-stretched to the horizon).
    ipopt_options : dict, optional
        Extra IPOPT options, passed through.
    scaling : bool
        Scale the variables and the defects (:func:`~swingup.trajectory.nlp.variable_scales`).
    state_scale, input_scale : array_like, optional
        Explicit scales instead of the automatic ones.
    guess : str or callable
        The initial guess when ``initial_guess`` is not given (a name of
        :data:`~swingup.trajectory.guesses.GUESSES` or a function ``(problem, times) -> (X, U, Uc)``,
        called on the times of the points).
    path_bounds : {"points", "hull"}
        ``"points"`` (default): the bounds hold at the points; ``"hull"``: on the whole interpolant
        (its Bernstein coefficients are bounded, see the module notes).
    """

    n_intervals: int = 16
    mesh: np.ndarray | None = None
    degree: int = 5
    degrees: tuple[int, ...] | None = None
    min_degree: int = 3
    max_degree: int = 10
    tol: float = 1e-10
    constr_viol_tol: float = 1e-10
    max_iter: int = 1000
    initial_guess: Trajectory | None = None
    ipopt_options: dict[str, Any] | None = None
    scaling: bool = True
    state_scale: np.ndarray | None = None
    input_scale: np.ndarray | None = None
    guess: Any = "linear"
    path_bounds: str = "points"

    def __post_init__(self) -> None:
        check_solver_options(self)
        check_path_bounds(self)
        if not 1 <= int(self.min_degree) <= int(self.max_degree) <= MAX_DEGREE:
            raise ShapeError(
                f"LGR degrees need 1 <= min_degree <= max_degree <= {MAX_DEGREE}, got {self.min_degree} and {self.max_degree}"
            )
        if not int(self.min_degree) <= int(self.degree) <= int(self.max_degree):
            raise ShapeError(f"degree = {self.degree} must lie in [min_degree, max_degree] = [{self.min_degree}, {self.max_degree}]")
        if self.degrees is not None:
            degs = tuple(int(d) for d in self.degrees)
            if any(not 1 <= d <= MAX_DEGREE for d in degs):
                raise ShapeError(f"every LGR degree must be between 1 and {MAX_DEGREE}, got {degs}")
            object.__setattr__(self, "degrees", degs)

    def replace(self, **changes: Any) -> LGROptions:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def _mesh_and_degrees(problem: TransitionProblem, opts: LGROptions) -> tuple[np.ndarray, tuple[int, ...]]:
    mesh = knot_mesh(problem, int(opts.n_intervals), opts.mesh)
    K = mesh.size - 1
    degs = opts.degrees if opts.degrees is not None else (int(opts.degree),) * K
    if len(degs) != K:
        raise ShapeError(f"LGROptions.degrees has {len(degs)} entries for a mesh of {K} intervals; give one per interval")
    check_nlp_size(problem, sum(degs) / 2.0)  # the NLP of a degree-N interval is about N / 2 Hermite-Simpson intervals
    return mesh, tuple(degs)


def point_times(mesh: np.ndarray, degrees: tuple[int, ...]) -> np.ndarray:
    """The times of the NLP's points: every interval's collocation points, then ``T``."""
    parts = [mesh[k] + (lgr_nodes(N)[0] + 1.0) * (0.5 * (mesh[k + 1] - mesh[k])) for k, N in enumerate(degrees)]
    out = np.concatenate(parts + [mesh[-1:]])
    out[0] = mesh[0]
    return out


# ---------------------------------------------------------------------------------------------- the interpolant
@dataclass(frozen=True, eq=False)
class LGRReference:
    """The dense interpolant of an LGR solution (a :class:`~swingup.trajectory.reference.Reference`).

    On interval ``k`` the state is the degree-``N_k`` polynomial through its values at the interval's
    ``N_k + 1`` support points (barycentric form) and its derivative that of the polynomial
    (``L(tau) D X``, exact); the input is the degree-``N_k - 1`` polynomial through its values at the
    ``N_k`` collocation points (on the last interval, degree ``N_K`` through the support points,
    ``u(T)`` included). The state is continuous at the interval boundaries; its derivative and the
    input may jump there (the breakpoints), where the values are those of the interval to the right.

    Parameters
    ----------
    knots : ndarray, shape (K+1,)
        Interval boundaries from 0 to ``T``.
    degrees : tuple of int
        The degree of each interval.
    x : ndarray, shape (P, n)
        The states at the points (:func:`point_times`), ``P = sum(degrees) + 1``.
    u : ndarray, shape (P, m)
        The inputs at the points.
    """

    knots: np.ndarray
    degrees: tuple[int, ...]
    x: np.ndarray
    u: np.ndarray
    _start: np.ndarray = field(init=False, repr=False)
    _basis: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        t = np.asarray(self.knots, dtype=float)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ShapeError("the knots of an LGR reference must be increasing times")
        degs = tuple(int(d) for d in self.degrees)
        if len(degs) != t.size - 1 or any(d < 1 for d in degs):
            raise ShapeError(f"an LGR reference needs one positive degree per interval ({t.size - 1}), got {degs}")
        P = sum(degs) + 1
        x = np.asarray(self.x, dtype=float)
        u = np.asarray(self.u, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        if x.ndim != 2 or x.shape[0] != P or u.ndim != 2 or u.shape[0] != P:
            raise ShapeError(f"x and u need one row per point ({P}), got {x.shape} and {u.shape}")
        object.__setattr__(self, "knots", t)
        object.__setattr__(self, "degrees", degs)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "u", u)
        object.__setattr__(self, "_start", np.concatenate([[0], np.cumsum(degs)]).astype(int))
        basis = {}
        for N in set(degs):
            s = lgr_support(N)
            basis[N] = (s, barycentric_weights(s), differentiation_matrix(s), barycentric_weights(s[:-1]))
        object.__setattr__(self, "_basis", basis)

    @property
    def horizon(self) -> float:
        """The last knot time."""
        return float(self.knots[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        """The interval boundaries: the derivatives jump there."""
        return self.knots

    def _eval(self, t: np.ndarray, derivative: bool) -> tuple[np.ndarray, np.ndarray]:
        tq = np.atleast_1d(np.asarray(t, dtype=float))
        kn = self.knots
        tc = np.clip(tq, kn[0], kn[-1])
        k = np.clip(np.searchsorted(kn, tc, side="right") - 1, 0, kn.size - 2)
        n, m = self.x.shape[1], self.u.shape[1]
        X = np.empty((tq.size, n))
        U = np.empty((tq.size, m))
        order = np.argsort(k, kind="stable")
        ks = k[order]
        cuts = np.flatnonzero(np.diff(ks)) + 1
        for idx in np.split(order, cuts):
            if idx.size == 0:
                continue
            j = int(k[idx[0]])
            N = self.degrees[j]
            s, b, D, bu = self._basis[N]
            h = kn[j + 1] - kn[j]
            tau = 2.0 * (tc[idx] - kn[j]) / h - 1.0
            L = lagrange_matrix(s, tau, b)
            a = self._start[j]
            Xs = self.x[a : a + N + 1]
            if derivative:
                X[idx] = L @ (D @ Xs) * (2.0 / h)
            elif j == kn.size - 2:  # the last interval: its input at T is a variable too
                X[idx] = L @ Xs
                U[idx] = L @ self.u[a : a + N + 1]
            else:
                X[idx] = L @ Xs
                U[idx] = lagrange_matrix(s[:-1], tau, bu) @ self.u[a : a + N]
        if derivative:
            X[(tq < kn[0]) | (tq > kn[-1])] = 0.0
        return X, U

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State (M, n) and input (M, m) of the interpolant (held at the ends)."""
        return self._eval(t, False)

    def derivative(self, t: np.ndarray) -> np.ndarray:
        """Time derivative of the state polynomial; zero outside ``[0, T]``.

        At an interval boundary ``t_k`` (``0 < k < K``) the value is that of the interval to its right.
        """
        return self._eval(t, True)[0]


# ---------------------------------------------------------------------------------------------- the NLP
def _point_kernels(system: System, cost: ca.Function, cost_key: str) -> tuple[ca.Function, ca.Function, ca.Function, ca.Function, ca.Sparsity, ca.Sparsity]:
    """The per-point functions, compiled once per model structure and cost.

    Inputs of each: the scaled point ``v = (x, u) / (s_x, s_u)``, ``c = h / 2``, the quadrature weight
    ``q = h / 2 w_i``, the parameters and the scales (the Hessian also the objective factor and the
    point's multipliers). Outputs: the nonlinear part of the point's defect ``-c f / s_x`` and the
    cost ``q L``; their derivatives in ``v``.
    """
    key = f"lgr_kernels|{cost_key}"

    def build() -> tuple[ca.Function, ca.Function, ca.Function, ca.Function, ca.Sparsity, ca.Sparsity]:
        n, m, qn = system.n_states, system.n_inputs, int(system.p_sym.numel())
        vs = ca.SX.sym("v", n + m)
        c = ca.SX.sym("c")
        q = ca.SX.sym("q")
        p = ca.SX.sym("p", qn)
        sx = ca.SX.sym("sx", n)
        su = ca.SX.sym("su", m)
        sv = ca.vertcat(sx, su)
        v = vs * sv
        x, u = v[:n], v[n:]
        tag = system.structure_key + "_" + hashlib.sha1(key.encode()).hexdigest()[:8]
        pt, hw = point_functions(system, cost, tag)
        f, L, Jf, gL = pt(x, u, p)
        args = [vs, c, q, p, sx, su]
        nl = -c * f / sx
        obj = q * L
        J = ca.diag(-c / sx) @ Jf @ ca.diag(sv)
        grad = q * sv * gL
        sigma = ca.SX.sym("sigma")
        lam = ca.SX.sym("lam", n)
        H = ca.diag(sv) @ hw(x, u, p, -c * lam / sx, sigma * q) @ ca.diag(sv)
        H = ca.triu(H)
        pt_f = ca.Function(f"lgr_pt_{tag}", args, [nl, obj])
        # the point function is compiled with its first derivatives (``fwd1_``/``adj1_``, found by name),
        # which the NLP's own derivative checks ask for; IPOPT gets the kernels below
        point, _, _, grad_f, jac_f, hess_f = compile_kernels(
            [
                pt_f,
                pt_f.forward(1),
                pt_f.reverse(1),
                ca.Function(f"lgr_grad_{tag}", args, [obj, grad]),
                ca.Function(f"lgr_jac_{tag}", args, [nl, J.get_nz(False, ca.Slice())]),
                ca.Function(f"lgr_hess_{tag}", args + [sigma, lam], [H.get_nz(False, ca.Slice())]),
            ],
            "lgr_kernels",
        )
        return point, grad_f, jac_f, hess_f, J.sparsity(), H.sparsity()

    return system.kernel(key, build)


def _linear_part(degrees: tuple[int, ...], n: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triplets ``(row, col, value)`` of the linear part of the defects, ``sum_j D_ij x_j`` (one block
    of ``n`` rows per point), in physical units."""
    rows, cols, vals = [], [], []
    start = 0
    K = len(degrees)
    nv = n + m
    r = np.arange(n)
    for k, N in enumerate(degrees):
        D = differentiation_matrix(lgr_support(N))
        nrow = N + 1 if k == K - 1 else N  # the last interval is collocated at tau = +1 too
        for i in range(nrow):
            for j in range(N + 1):
                rows.append((start + i) * n + r)
                cols.append((start + j) * nv + r)
                vals.append(np.full(n, D[i, j]))
        start += N
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)


def _hull_part(degrees: tuple[int, ...], n: int, m: int, bounded: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Triplets ``(row, col, value)`` of the hull rows (physical units) and, per row, which bound it
    takes (``0 .. nb - 1``: the bounded states, then the inputs).

    The rows are the inner Bernstein coefficients of each interval's polynomials: of the bounded
    states (degree ``N``, through the support points; ``b_0``, ``b_N`` are point values, bounded as
    variables) and of the inputs (degree ``N - 1`` through the collocation points, every coefficient
    but ``b_0``; on the last interval degree ``N`` through ``u(T)`` too, ``b_N`` excluded).
    """
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    which: list[int] = []
    nv, nb, K = n + m, len(bounded), len(degrees)
    start = 0
    for k, N in enumerate(degrees):
        sup = lgr_support(N)
        last = k == K - 1
        Bx = bernstein_matrix(sup)[1:N]
        Bu = bernstein_matrix(sup if last else sup[:-1])[1 : N if last else N + 1]
        for B, offsets in ((Bx, [(q, i) for q, i in enumerate(bounded)]), (Bu, [(nb + j, n + j) for j in range(m)])):
            for q, off in offsets:
                for row in B:
                    rows.append(np.full(row.size, len(which)))
                    cols.append((start + np.arange(row.size)) * nv + off)
                    vals.append(row)
                    which.append(q)
        start += N
    if not which:
        empty = np.zeros(0, dtype=int)
        return empty, empty, np.zeros(0), empty
    return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals), np.asarray(which, dtype=int)


class _LGRNLP:
    """The LGR NLP of one model structure and degree pattern, with its IPOPT solver."""

    def __init__(
        self, system: System, degrees: tuple[int, ...], cost: ca.Function, cost_key: str, ipopt: dict[str, Any], hull: tuple[int, ...] | None = None
    ) -> None:
        t0 = time.perf_counter()
        n, m, qn = system.n_states, system.n_inputs, int(system.p_sym.numel())
        nv = n + m
        P = sum(degrees) + 1
        ng = P * n
        self.P, self.n, self.m, self.nw, self.ng = P, n, m, P * nv, ng
        point, grad_k, jac_k, hess_k, spJ, spH = _point_kernels(system, cost, cost_key)
        lr, lc, lv = _linear_part(degrees, n, m)

        W = ca.MX.sym("w", self.nw)
        self.n_p = 2 * P + qn + n + m
        Pp = ca.MX.sym("p", self.n_p)
        C, Q = Pp[:P].T, Pp[P : 2 * P].T
        pv, sxv, suv = Pp[2 * P : 2 * P + qn], Pp[2 * P + qn : 2 * P + qn + n], Pp[2 * P + qn + n :]
        V = ca.reshape(W, nv, P)
        scale = ca.repmat(ca.vertcat(sxv, suv), P, 1)
        inv_sx = ca.repmat(1.0 / sxv, P, 1)
        Lin = _dm(ng, self.nw, lr, lc, lv)
        lin_sp = Lin.sparsity()
        lin_g = (ca.mtimes(Lin, W * scale)) * inv_sx
        NL, Obj = point.map(P)(V, C, Q, pv, sxv, suv)
        g = lin_g + ca.vec(NL)
        f = ca.sum2(Obj)

        # Jacobian: the linear part (scaled) and one block per point, summed into one pattern
        lrr, lcc = (np.asarray(v) for v in lin_sp.get_triplet())
        lin_vals = np.asarray(Lin.nonzeros(), dtype=float)
        rJ, cJ = (np.asarray(v) for v in spJ.get_triplet())
        ps = np.arange(P)
        br = (ps[:, None] * n + rJ[None, :]).reshape(-1)
        bc = (ps[:, None] * nv + cJ[None, :]).reshape(-1)
        all_r = np.concatenate([lrr, br])
        all_c = np.concatenate([lcc, bc])
        sp_jac, mapping = sparsity_triplet(ng, self.nw, all_r, all_c)
        M_jac = sum_matrix(sp_jac.nnz(), mapping)
        lin_nz = ca.DM(lin_vals) * inv_sx[[int(v) for v in lrr]] * scale[[int(v) for v in lcc]]
        NL2, Jnz = jac_k.map(P)(V, C, Q, pv, sxv, suv)
        Jglob = ca.MX(sp_jac, ca.mtimes(M_jac, ca.vertcat(lin_nz, ca.vec(Jnz))))
        g2 = lin_g + ca.vec(NL2)

        # the hull rows (of the bounded states ``hull``), linear: appended to g and to its Jacobian.
        # Each row holds one quantity, so in the scaled variables it is a constant row (its bounds
        # are divided by the quantity's scale, see :func:`_solve`)
        self.hull_which = np.zeros(0, dtype=int)
        if hull is not None:
            hr, hc, hv, self.hull_which = _hull_part(degrees, n, m, hull)
            if self.hull_which.size:
                Hm = _dm(self.hull_which.size, self.nw, hr, hc, hv)
                gh = ca.mtimes(ca.MX(Hm), W)
                g, g2, Jglob = ca.vertcat(g, gh), ca.vertcat(g2, gh), ca.vertcat(Jglob, ca.MX(Hm))

        Obj2, Gr = grad_k.map(P)(V, C, Q, pv, sxv, suv)
        sig = ca.MX.sym("lam_f")
        LG = ca.MX.sym("lam_g", ng + self.hull_which.size)
        Hnz = hess_k.map(P)(V, C, Q, pv, sxv, suv, sig, ca.reshape(LG[:ng], n, P))
        rH, cH = (np.asarray(v) for v in spH.get_triplet())
        hr = (ps[:, None] * nv + rH[None, :]).reshape(-1)
        hc = (ps[:, None] * nv + cH[None, :]).reshape(-1)
        sp_hes, hmap = sparsity_triplet(self.nw, self.nw, hr, hc)
        perm = np.empty(len(hmap), dtype=int)
        perm[hmap] = np.arange(len(hmap))
        Hglob = ca.MX(sp_hes, ca.vec(Hnz)[[int(v) for v in perm]])
        opts: dict[str, Any] = {
            "ipopt": dict(ipopt),
            "print_time": False,
            "error_on_fail": False,
            "grad_f": ca.Function("nlp_grad_f", [W, Pp], [ca.sum2(Obj2), ca.vec(Gr)], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("nlp_jac_g", [W, Pp], [g2, Jglob], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [W, Pp, sig, LG], [Hglob], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        }
        self.solver = ca.nlpsol("lgr", "ipopt", {"x": W, "p": Pp, "f": f, "g": g}, opts)
        self.build_time = time.perf_counter() - t0
        log.debug("built the LGR NLP (%d intervals, %d points, %d variables) in %.3f s", len(degrees), P, self.nw, self.build_time)


def _dm(nr: int, nc: int, r: np.ndarray, c: np.ndarray, v: np.ndarray) -> ca.DM:
    sp, mapping = sparsity_triplet(nr, nc, r, c)
    vals = np.zeros(sp.nnz())
    np.add.at(vals, mapping, v)
    return ca.DM(sp, vals)


def _nlp(problem: TransitionProblem, degrees: tuple[int, ...], opts: LGROptions) -> _LGRNLP:
    sys_ = problem.system
    ipopt = ipopt_options(opts.tol, opts.constr_viol_tol, opts.max_iter, opts.ipopt_options)
    cost, cost_key = running_cost(problem)
    hull = tuple(sys_.state_index(k) for k in problem.state_bounds) if opts.path_bounds == "hull" else None
    key = f"lgr_nlp|{degrees}|{cost_key}|{hull}|{sorted((k, repr(v)) for k, v in ipopt.items())}"
    return sys_.kernel(key, lambda: _LGRNLP(sys_, degrees, cost, cost_key, ipopt, hull))


def _point_weights(mesh: np.ndarray, degrees: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """``c = h / 2`` and the quadrature weight ``h / 2 w_i`` of every point (the end point has weight 0)."""
    c, q = [], []
    for k, N in enumerate(degrees):
        hh = 0.5 * (mesh[k + 1] - mesh[k])
        c.append(np.full(N, hh))
        q.append(hh * lgr_nodes(N)[1])
    c.append(np.array([0.5 * (mesh[-1] - mesh[-2])]))
    q.append(np.zeros(1))
    return np.concatenate(c), np.concatenate(q)


def lgr_defects(system: System, mesh: np.ndarray, degrees: tuple[int, ...], X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """The collocation defects ``D X - h/2 f`` (one row per point, physical units) of a solution."""
    n, m = X.shape[1], U.shape[1]
    lr, lc, lv = _linear_part(degrees, n, m)
    W = np.hstack([X, U]).reshape(-1)
    lin = np.zeros(X.size)
    np.add.at(lin, lr, lv * W[lc])
    c, _ = _point_weights(mesh, degrees)
    return lin.reshape(X.shape) - c[:, None] * system.f_many(X, U)


# ---------------------------------------------------------------------------------------------- solve
def _solve(problem: TransitionProblem, opts: LGROptions, guess: GuessLike) -> Trajectory:
    t_start = time.perf_counter()
    sys_ = problem.system
    mesh, degrees = _mesh_and_degrees(problem, opts)
    tr = _nlp(problem, degrees, opts)
    P = tr.P
    times = point_times(mesh, degrees)
    X0, U0, _ = initial_values(problem, times, guess)
    sx, su = variable_scales(problem, X0, U0, opts)
    scale = np.tile(np.concatenate([sx, su]), P)
    lbX, ubX, lbU, ubU = knot_bounds(problem, P)
    lbw = np.hstack([lbX, lbU]).reshape(-1) / scale
    ubw = np.hstack([ubX, ubU]).reshape(-1) / scale
    w0 = np.clip(np.hstack([X0, U0]).reshape(-1) / scale, lbw, ubw)
    c, q = _point_weights(mesh, degrees)
    pp = np.concatenate([c, q, sys_.param_values, sx, su])
    ulo, uhi = input_bounds(problem)
    lo = np.concatenate([[b[0] for b in problem.state_bounds.values()], ulo])
    hi = np.concatenate([[b[1] for b in problem.state_bounds.values()], uhi])
    qs = np.concatenate([[sx[sys_.state_index(k)] for k in problem.state_bounds], su])  # the hull rows are scaled
    lbg = np.concatenate([np.zeros(tr.ng), lo[tr.hull_which] / qs[tr.hull_which]])
    ubg = np.concatenate([np.zeros(tr.ng), hi[tr.hull_which] / qs[tr.hull_which]])
    sol = run_ipopt(
        tr.solver, problem=problem, n_intervals=mesh.size - 1, max_iter=opts.max_iter, method="lgr",
        x0=w0, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg, p=pp,
    )
    V = (sol.x * scale).reshape(P, tr.n + tr.m)
    Xs, Us = V[:, : tr.n], V[:, tr.n :]
    Xs[0], Xs[-1] = problem.x0, problem.xT
    if problem.u0 is not None:
        Us[0] = problem.u0
    if problem.uT is not None:
        Us[-1] = problem.uT
    defect = lgr_defects(sys_, mesh, degrees, Xs, Us)
    ref = LGRReference(knots=mesh, degrees=degrees, x=Xs, u=Us)
    stats = solve_stats(sol, t_start, float(np.max(np.abs(defect))))
    log.info("lgr: %d intervals, %d points (degrees %d..%d)", mesh.size - 1, P, min(degrees), max(degrees))
    return Trajectory(problem=problem, reference=ref, stats=stats, transcription=LGR.name, knots=mesh)


# ---------------------------------------------------------------------------------------------- hp refinement
def _switch_point(problem: TransitionProblem, ref: LGRReference, k: int, rtol: float = 1e-6) -> float | None:
    """Where in interval ``k`` a bound becomes active or inactive (a time strictly inside), else ``None``.

    A bound is active at a point when the value is within ``rtol`` of the bound's width (or of 1) of it.
    """
    a = ref._start[k]
    N = ref.degrees[k]
    t = point_times(ref.knots[k : k + 2], (N,))  # the interval's points and its end
    vals: list[tuple[np.ndarray, float, float]] = []
    ulo, uhi = input_bounds(problem)
    for j in range(problem.n_inputs):
        vals.append((ref.u[a : a + N + 1, j], float(ulo[j]), float(uhi[j])))
    for name, (lo, hi) in problem.state_bounds.items():
        i = problem.system.state_index(name)
        vals.append((ref.x[a : a + N + 1, i], lo, hi))
    for v, lo, hi in vals:
        for bound in (lo, hi):
            if not np.isfinite(bound):
                continue
            width = (hi - lo) if np.isfinite(hi - lo) else 1.0
            active = np.abs(v - bound) <= rtol * max(width, 1.0)
            if active.any() and not active.all():
                change = np.flatnonzero(np.diff(active.astype(int)))[0]
                return float(0.5 * (t[change] + t[change + 1]))
    return None


def hp_refine(traj: Trajectory, options: LGROptions, defect: DefectReport, tol: float, *, min_step: float = 2.5e-4) -> LGROptions | None:
    """The options of the next hp mesh of an LGR solution (see the module notes), ``None`` when nothing changes.

    Parameters
    ----------
    traj : Trajectory
        An LGR solution (its reference an :class:`LGRReference`).
    options : LGROptions
        The options it was solved with.
    defect : DefectReport
        Its dense defect (``per_interval`` on ``traj.knots``).
    tol : float
        The tolerance on the relative dense defect.
    min_step : float
        Intervals are not split below this width (s).
    """
    ref = traj.reference
    if not isinstance(ref, LGRReference):
        raise ShapeError(f"hp refinement needs an LGR solution, got a {type(ref).__name__}")
    knots, degrees = ref.knots, ref.degrees
    nmin, nmax = int(options.min_degree), int(options.max_degree)
    new_knots = [knots[:1]]
    new_deg: list[int] = []
    for k, N in enumerate(degrees):
        t0, t1 = knots[k], knots[k + 1]
        e = float(defect.per_interval[k])
        pieces: np.ndarray = np.array([t1])
        degs = [N]
        if e > tol:
            ts = _switch_point(traj.problem, ref, k)
            if ts is not None and min(ts - t0, t1 - ts) >= min_step:
                pieces, degs = np.array([ts, t1]), [max(nmin, N), max(nmin, N)]
            else:
                Pk = max(1, math.ceil(math.log(e / tol) / math.log(max(N, 2))))
                if N + Pk <= nmax:
                    degs = [N + Pk]
                else:
                    B = max(2, math.ceil((N + Pk) / nmin))
                    B = max(1, min(B, int((t1 - t0) // min_step)))
                    pieces = t0 + (t1 - t0) * np.arange(1, B + 1) / B
                    degs = [nmin] * B if B > 1 else [nmax]
        new_knots.append(pieces)
        new_deg.extend(degs)
    mesh = np.concatenate(new_knots)
    mesh[-1] = knots[-1]
    if mesh.size == knots.size and tuple(new_deg) == degrees:
        log.info("the LGR mesh cannot be refined further (%d intervals)", knots.size - 1)
        return None
    log.info("hp refinement: %d -> %d intervals, %d -> %d points", knots.size - 1, mesh.size - 1, sum(degrees), sum(new_deg))
    return dataclasses.replace(options, mesh=mesh, degrees=tuple(new_deg))


class LegendreGaussRadau:
    """The LGR transcription with hp refinement as a member of the registry (see
    :class:`~swingup.trajectory.transcription.Transcription`).

    Attributes
    ----------
    name : str
        ``"lgr"``.
    options_type : type
        :class:`LGROptions`.
    guesses : tuple of str
        Every named guess of :data:`~swingup.trajectory.guesses.GUESSES`.
    defect_order : int
        The order in the mesh step of the dense defect at degree 3, the smallest default degree (in
        general the degree ``N``: the derivative of the degree-``N`` interpolant errs by ``O(h^N)``).

    Examples
    --------
    >>> from swingup.trajectory import paper_problem, get_transcription
    >>> traj = get_transcription("lgr").solve(paper_problem())
    >>> traj.transcription, traj.stats.success
    ('lgr', True)
    """

    name: str = "lgr"
    options_type: type = LGROptions
    guesses: tuple[str, ...] = tuple(GUESSES)
    defect_order: int = 3

    def solve(self, problem: TransitionProblem, options: LGROptions | None = None, *, guess: GuessLike | None = None) -> Trajectory:
        """Solve ``problem`` on the options' mesh and degrees.

        ``guess`` (a name, a function or a previous solution) overrides the options'
        ``initial_guess`` and ``guess``.
        """
        opts = options or LGROptions()
        if guess is None:
            guess = opts.initial_guess if opts.initial_guess is not None else opts.guess
        return _solve(problem, opts, guess)

    def refine(self, traj: Trajectory, options: LGROptions, defect: DefectReport, tol: float) -> LGROptions | None:
        """The next hp mesh (:func:`hp_refine`)."""
        return hp_refine(traj, options, defect, tol)

    def __repr__(self) -> str:
        return "LegendreGaussRadau()"


LGR = LegendreGaussRadau()
"""The registered member (``get_transcription("lgr")``)."""

register_transcription(LGR.name, LGR)
