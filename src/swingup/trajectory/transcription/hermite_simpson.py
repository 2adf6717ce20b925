"""Direct collocation (Hermite-Simpson, separated-input form) solved by IPOPT through CasADi.

Decision variables on a mesh ``t_0 = 0 < ... < t_N = T``: the knot states ``x_k``, the knot inputs
``u_k`` and the midpoint inputs ``u_c``. With ``f_k = f(x_k, u_k)`` and the midpoint state
``x_c = (x_k + x_{k+1})/2 + h/8 (f_k - f_{k+1})``, the collocation (defect) constraints are
``x_{k+1} - x_k - h/6 (f_k + 4 f(x_c, u_c) + f_{k+1}) = 0``, and the objective is Simpson's rule of
the running cost. Path bounds (input, track) hold at knots and midpoints.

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
  and the initial guess decide them, see :func:`variable_scales`), and each defect row is divided by
  its state's scale.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..._util.limits import check_budget, format_count
from ...errors import ShapeError, SolverError, TransitionInfeasibleError
from ...models.system import System
from ..problem import TransitionProblem
from ..reference import HermiteSimpsonReference
from ..result import SolveStats, Trajectory

__all__ = ["CollocationOptions", "solve_transition", "variable_scales", "hs_midpoint_defects", "check_nlp_size", "NLP_BYTES_PER_INTERVAL"]

log = logging.getLogger(__name__)

_INFEASIBLE = {"Infeasible_Problem_Detected", "Restoration_Failed", "Error_In_Step_Computation"}
_SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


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
        time axis stretched to the new horizon).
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

    def __post_init__(self) -> None:
        if self.mesh is None and int(self.n_intervals) < 2:
            raise ShapeError(f"n_intervals must be at least 2, got {self.n_intervals}")
        if self.max_iter < 1:
            raise ShapeError(f"max_iter must be positive, got {self.max_iter}")
        if not (self.tol > 0 and self.constr_viol_tol > 0):
            raise ShapeError(f"tol and constr_viol_tol must be positive, got {self.tol}, {self.constr_viol_tol}")

    def replace(self, **changes: Any) -> "CollocationOptions":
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
        mesh = np.asarray(opts.mesh, dtype=float)
        check_nlp_size(problem, max(0, mesh.size - 1))
        if mesh.ndim != 1 or mesh.size < 3 or np.any(np.diff(mesh) <= 0):
            raise ShapeError("the mesh must be increasing knot times with at least 2 intervals")
        if abs(mesh[0]) > 1e-12 or abs(mesh[-1] - problem.T) > 1e-9 * problem.T:
            raise ShapeError(f"the mesh must run from 0 to T = {problem.T}, got [{mesh[0]}, {mesh[-1]}]")
        mesh = mesh.copy()
        mesh[0], mesh[-1] = 0.0, problem.T
        return mesh
    check_nlp_size(problem, int(opts.n_intervals))
    return np.linspace(0.0, problem.T, int(opts.n_intervals) + 1)


def _initial_guess(
    problem: TransitionProblem, mesh: np.ndarray, opts: CollocationOptions
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n, m = problem.n_states, problem.n_inputs
    tm = 0.5 * (mesh[:-1] + mesh[1:])
    if opts.initial_guess is not None:
        ref = opts.initial_guess.reference
        if ref.x.shape[1] != n or ref.u.shape[1] != m:
            raise ShapeError(
                f"the initial guess has {ref.x.shape[1]} states / {ref.u.shape[1]} inputs, the problem "
                f"{n} / {m}: pass a trajectory of the same system"
            )
        scale = ref.horizon / problem.T
        X, U = ref.evaluate(mesh * scale)
        _, Uc = ref.evaluate(tm * scale)
        if abs(scale - 1.0) > 1e-12:  # time-stretched: rates and inputs change with the time scale
            X, U, Uc = _stretch(problem.system, X, U, Uc, scale)
        return X, U, Uc
    from ..guesses import get_guess

    fn = get_guess(opts.guess) if isinstance(opts.guess, str) else opts.guess
    X, U, Uc = fn(problem, mesh)
    X, U, Uc = (np.asarray(a, dtype=float) for a in (X, U, Uc))
    if X.shape != (mesh.size, n) or U.shape != (mesh.size, m) or Uc.shape != (mesh.size - 1, m):
        raise ShapeError(
            f"the initial guess must return X {(mesh.size, n)}, U {(mesh.size, m)} and Uc {(mesh.size - 1, m)}, "
            f"got {X.shape}, {U.shape}, {Uc.shape}"
        )
    return X, U, Uc


def _stretch(system: System, X: np.ndarray, U: np.ndarray, Uc: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rates of a time-stretched guess: ``x(t) = x_old(t s)`` has rates multiplied by ``s``."""
    from ..guesses import rate_pairs

    X = X.copy()
    for _, j in rate_pairs(system):
        X[:, j] *= scale
    return X, U * scale**2, Uc * scale**2


def variable_scales(
    problem: TransitionProblem, X: np.ndarray, U: np.ndarray, opts: CollocationOptions | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One scale per state and per input for the NLP variables.

    A state's scale is the largest of its magnitude in the initial guess, at the boundaries and
    its bound's half-width (where bounded), floored at ``1e-2``; an input's scale is its bound's
    half-width when bounded, else the guess's magnitude (floored at 1). Explicit
    ``state_scale`` / ``input_scale`` options take precedence; ``scaling=False`` gives ones.
    """
    n, m = problem.n_states, problem.n_inputs
    o = opts or CollocationOptions()
    if not o.scaling:
        return np.ones(n), np.ones(m)
    sx = np.maximum.reduce([np.max(np.abs(X), axis=0), np.abs(problem.x0), np.abs(problem.xT)])
    for name, (lo, hi) in problem.state_bounds.items():
        i = problem.system.state_index(name)
        if np.isfinite(lo) and np.isfinite(hi):
            sx[i] = max(sx[i], 0.5 * (hi - lo))
    sx = np.maximum(sx, 1e-2)
    if problem.u_bounds is not None and np.all(np.isfinite(problem.u_bounds[0])) and np.all(np.isfinite(problem.u_bounds[1])):
        su = 0.5 * (problem.u_bounds[1] - problem.u_bounds[0])
    else:
        su = np.maximum(np.max(np.abs(U), axis=0), 1.0)
    if o.state_scale is not None:
        sx = np.asarray(o.state_scale, dtype=float).reshape(n)
    if o.input_scale is not None:
        su = np.asarray(o.input_scale, dtype=float).reshape(m)
    if np.any(sx <= 0) or np.any(su <= 0):
        raise ShapeError("state_scale and input_scale must be positive")
    return sx.astype(float), su.astype(float)


# ---------------------------------------------------------------------------------------------- the NLP
def _cost_function(problem: TransitionProblem) -> tuple[ca.Function, str]:
    sys_ = problem.system
    expr = problem.cost_expression(sys_.x_sym, sys_.u_sym, sys_.p_sym)
    return ca.Function("L", [sys_.x_sym, sys_.u_sym, sys_.p_sym], [expr]), str(expr)


def _sum_matrix(n_out: int, targets: np.ndarray) -> ca.DM:
    """The 0/1 matrix that adds entry ``t`` of a vector into position ``targets[t]``."""
    cols = np.arange(targets.size)
    sp = ca.Sparsity.triplet(n_out, targets.size, [int(v) for v in targets], [int(v) for v in cols])
    return ca.DM(sp, 1.0)


def _interval_kernels(
    system: System, cost: ca.Function, cost_key: str, bounded: tuple[int, ...]
) -> tuple[ca.Function, ca.Function, ca.Function, ca.Function, ca.Sparsity, ca.Sparsity]:
    """The per-interval functions (constraints and cost, gradient, Jacobian, Hessian), compiled.

    Inputs of each: the scaled window ``z``, the step ``h``, the parameters, the state and input
    scales (and, for the Hessian, the objective factor and the interval's multipliers). They do not
    depend on the number of intervals, so they are built (and compiled) once per model structure.
    """
    key = f"hs_kernels|{bounded}|{cost_key}"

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
        xc = 0.5 * (xk + xn) + h / 8.0 * (fk - fn)
        fc = f(xc, uc, p)
        d = (xn - xk - h / 6.0 * (fk + 4.0 * fc + fn)) / sx
        g = ca.vertcat(d, *[xc[i] for i in bounded]) if bounded else d
        J = h / 6.0 * (cost(xk, uk, p) + 4.0 * cost(xc, uc, p) + cost(xn, un, p))
        args = [zs, h, p, sx, su]
        Jg = ca.jacobian(g, zs)
        sigma = ca.SX.sym("sigma")
        lam = ca.SX.sym("lam", g.numel())
        H = ca.triu(ca.hessian(sigma * J + ca.dot(lam, g), zs)[0])
        import hashlib

        tag = system.structure_key + "_" + hashlib.sha1(key.encode()).hexdigest()[:8]
        funs = [
            ca.Function(f"hs_ivl_{tag}", args, [g, J]),
            ca.Function(f"hs_grad_{tag}", args, [J, ca.gradient(J, zs)]),
            ca.Function(f"hs_jac_{tag}", args, [ca.vertcat(*Jg.nonzeros())]),
            ca.Function(f"hs_hess_{tag}", args + [sigma, lam], [ca.vertcat(*H.nonzeros()) if H.nnz() else ca.SX(0, 1)]),
        ]
        funs = funs[:1] + _compile(funs[1:])  # the constraints stay differentiable (for IPOPT's own checks)
        return (*funs, Jg.sparsity(), H.sparsity())

    return system.kernel(key, build)


def _compile(funs: list[ca.Function]) -> list[ca.Function]:
    """The functions as compiled C (cached on disk and verified, :func:`swingup.codegen.native.load_library`);
    unchanged without a compiler or after a fault of the compiler or the cache (logged once)."""
    from ...codegen.native import load_library

    cg = ca.CodeGenerator("hs_kernels.c", {"with_header": False})
    for fn in funs:
        cg.add(fn)

    def load(path: str) -> list[ca.Function]:
        lib = ca.Importer(path, "dll")  # opens the library now; the Functions keep it open
        return [ca.external(fn.name(), lib) for fn in funs]

    t0 = time.perf_counter()
    compiled = load_library(cg.dump(), "hs_kernels", opt="-O1", loader=load)
    if compiled is None:
        return funs
    log.info("collocation kernels ready in %.1f s", time.perf_counter() - t0)
    return list(compiled)  # type: ignore[call-overload]


class _HSTranscription:
    """The Hermite-Simpson NLP of one model structure and mesh size, with its IPOPT solver."""

    def __init__(
        self,
        system: System,
        N: int,
        cost: ca.Function,
        cost_key: str,
        bounded: tuple[int, ...],
        ipopt: dict[str, Any],
    ) -> None:
        t0 = time.perf_counter()
        n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
        s = n + 2 * m
        nz = 2 * n + 3 * m
        nb = len(bounded)
        ng = n + nb
        self.N, self.n, self.m, self.s, self.nz, self.nb, self.ng = N, n, m, s, nz, nb, ng
        self.nw = N * s + n + m
        ivl, grad_k, jac, hes, spJ, spH = _interval_kernels(system, cost, cost_key, bounded)
        self.kernels = (ivl, grad_k, jac, hes)

        # ---- assembly patterns
        ks = np.arange(N)
        rJ, cJ = (np.asarray(v) for v in spJ.get_triplet())
        rows = (ks[:, None] * ng + rJ[None, :]).reshape(-1)
        cols = (ks[:, None] * s + cJ[None, :]).reshape(-1)
        sp_jac, mapping = ca.Sparsity.triplet(N * ng, self.nw, [int(v) for v in rows], [int(v) for v in cols], True)
        jac_perm = np.empty(len(mapping), dtype=int)
        jac_perm[np.asarray(mapping)] = np.arange(len(mapping))  # no duplicates: a permutation
        rH, cH = (np.asarray(v) for v in spH.get_triplet())
        hrows = (ks[:, None] * s + rH[None, :]).reshape(-1)
        hcols = (ks[:, None] * s + cH[None, :]).reshape(-1)
        sp_hes, hmap = ca.Sparsity.triplet(self.nw, self.nw, [int(v) for v in hrows], [int(v) for v in hcols], True)
        M_hes = _sum_matrix(sp_hes.nnz(), np.asarray(hmap))
        gcols = (ks[:, None] * s + np.arange(nz)[None, :]).reshape(-1)
        M_grad = _sum_matrix(self.nw, gcols)

        # ---- MX graph
        W = ca.MX.sym("w", self.nw)
        self.n_p = N + q + n + m
        Pp = ca.MX.sym("p", self.n_p)
        Hrow = Pp[:N].T
        pv, sxv, suv = Pp[N : N + q], Pp[N + q : N + q + n], Pp[N + q + n :]
        Z = ca.reshape(W[[int(v) for v in gcols]], nz, N)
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
        Jglob = ca.MX(sp_jac, ca.vec(Jnz)[[int(v) for v in jac_perm]])
        opts = {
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


def _transcription(problem: TransitionProblem, N: int, opts: CollocationOptions) -> tuple[_HSTranscription, tuple[int, ...], dict[str, Any]]:
    sys_ = problem.system
    bounded = tuple(sys_.state_index(k) for k in problem.state_bounds)
    ipopt = {
        "tol": opts.tol,
        "constr_viol_tol": opts.constr_viol_tol,
        "max_iter": int(opts.max_iter),
        "print_level": 0,
        "sb": "yes",
        "mu_strategy": "adaptive",
    }
    ipopt.update(opts.ipopt_options or {})
    cost, cost_key = _cost_function(problem)
    key = f"hs_nlp|{N}|{bounded}|{cost_key}|{sorted((k, repr(v)) for k, v in ipopt.items())}"
    tr = sys_.kernel(key, lambda: _HSTranscription(sys_, N, cost, cost_key, bounded, ipopt))
    return tr, bounded, ipopt


def hs_midpoint_defects(system: System, mesh: np.ndarray, X: np.ndarray, U: np.ndarray, Uc: np.ndarray, p: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Knot dynamics, midpoint states and dynamics, and the collocation defects of a solution.

    Returns ``(F, Xc, Fc, defect)`` with ``F`` (N+1, n) at the knots and the others (N, n).
    """
    h = np.diff(mesh)[:, None]
    F = system.f_many(X, U, p)
    Xc = 0.5 * (X[:-1] + X[1:]) + (F[:-1] - F[1:]) * (h / 8.0)
    Fc = system.f_many(Xc, Uc, p)
    defect = X[1:] - X[:-1] - (F[:-1] + 4 * Fc + F[1:]) * (h / 6.0)
    return F, Xc, Fc, defect


# ---------------------------------------------------------------------------------------------- solve
def solve_transition(problem: TransitionProblem, options: CollocationOptions | None = None) -> Trajectory:
    """Solve a transition problem by Hermite-Simpson collocation with IPOPT (one mesh, one guess).

    The NLP of a given model structure and mesh size is built once and reused (see the module
    notes); a later solve of the same size costs IPOPT's iterations only. For refinement until
    the dense reference meets a defect tolerance, retries and continuation, use
    :func:`swingup.trajectory.retry.solve_robust`.

    Parameters
    ----------
    problem : TransitionProblem
    options : CollocationOptions, optional

    Returns
    -------
    Trajectory
        With the dense interpolant, the solver status, iterations, wall time and the defects.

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
    opts = options or CollocationOptions()
    t_start = time.perf_counter()
    sys_ = problem.system
    n, m = sys_.n_states, sys_.n_inputs
    mesh = _mesh(problem, opts)
    N = mesh.size - 1
    h = np.diff(mesh)
    tr, bounded, _ = _transcription(problem, N, opts)

    X0, U0, Uc0 = _initial_guess(problem, mesh, opts)
    sx, su = variable_scales(problem, X0, np.vstack([U0, Uc0]), opts)
    D = tr.scales(sx, su)

    # bounds in physical units, knot-by-knot layout
    inf = np.inf
    lbX, ubX = np.full((N + 1, n), -inf), np.full((N + 1, n), inf)
    for name, (lo, hi) in problem.state_bounds.items():
        i = sys_.state_index(name)
        lbX[:, i], ubX[:, i] = lo, hi
    lbX[0] = ubX[0] = problem.x0
    lbX[-1] = ubX[-1] = problem.xT
    if problem.u_bounds is not None:
        ulo, uhi = problem.u_bounds
    else:
        ulo, uhi = np.full(m, -inf), np.full(m, inf)
    lbU, ubU = np.tile(ulo, (N + 1, 1)), np.tile(uhi, (N + 1, 1))
    lbUc, ubUc = np.tile(ulo, (N, 1)), np.tile(uhi, (N, 1))
    if problem.u0 is not None:
        lbU[0] = ubU[0] = problem.u0
    if problem.uT is not None:
        lbU[-1] = ubU[-1] = problem.uT
    lbw = tr.pack(lbX, lbU, lbUc) / D
    ubw = tr.pack(ubX, ubU, ubUc) / D
    w0 = np.clip(tr.pack(X0, U0, Uc0) / D, lbw, ubw)
    lbg = np.zeros((N, tr.ng))
    ubg = np.zeros((N, tr.ng))
    for j, name in enumerate(problem.state_bounds):
        lbg[:, n + j], ubg[:, n + j] = problem.state_bounds[name]
    pp = np.concatenate([h, sys_.param_values, sx, su])

    t_solve = time.perf_counter()
    sol = tr.solver(x0=w0, lbx=lbw, ubx=ubw, lbg=lbg.reshape(-1), ubg=ubg.reshape(-1), p=pp)
    solve_time = time.perf_counter() - t_solve
    st = tr.solver.stats()
    status = str(st.get("return_status", "unknown"))
    iters = int(st.get("iter_count", -1))
    log.info("collocation: %s after %d iterations in %.3f s (%d intervals)", status, iters, solve_time, N)

    wopt = np.asarray(sol["x"]).reshape(-1) * D
    Xs, Us, Ucs = tr.unpack(wopt)
    if status not in _SUCCESS or not np.all(np.isfinite(wopt)):
        what = f"{problem.describe()}, {N} intervals, max_iter = {opts.max_iter}"
        if status in _INFEASIBLE:
            raise TransitionInfeasibleError(
                f"no feasible transition found (IPOPT: {status} after {iters} iterations) for {what}. "
                "The horizon may be too short for the input and track bounds: lengthen T or relax the bounds."
            )
        if status == "Maximum_Iterations_Exceeded":
            raise SolverError(
                f"IPOPT reached its iteration limit ({iters} iterations) for {what}; raise max_iter, "
                "give an initial guess, or refine the mesh"
            )
        raise SolverError(f"IPOPT failed with status {status} after {iters} iterations for {what}")

    Fk, _, Fcs, knot_defect = hs_midpoint_defects(sys_, mesh, Xs, Us, Ucs)
    ref = HermiteSimpsonReference(t=mesh, x=Xs, u=Us, f=Fk, f_mid=Fcs, u_mid=Ucs)
    stats = SolveStats(
        status=status,
        success=True,
        iterations=iters,
        solve_time=solve_time,
        total_time=time.perf_counter() - t_start,
        objective=float(sol["f"]),
        max_knot_defect=float(np.max(np.abs(knot_defect))),
    )
    return Trajectory(problem=problem, reference=ref, stats=stats)
