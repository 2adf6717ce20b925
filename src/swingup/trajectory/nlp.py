"""What every transcription into a nonlinear program shares, whatever the method.

A transcription (:mod:`swingup.trajectory.transcription`) decides the decision variables, the
constraints and the interpolant; this module holds the rest, so that each method is one file:

* :func:`knot_mesh`: the knot times of ``n_intervals`` uniform intervals or of an explicit mesh;
* :func:`knot_bounds`, :func:`input_bounds`: the numeric bounds at the knots (path bounds and
  boundary conditions);
* :func:`variable_scales`: one scale per state and per input;
* :func:`running_cost`: the running cost as a CasADi function (and the key that identifies it);
* :func:`point_functions`: the model and the cost at one point with their first and (weighted)
  second derivatives, called (never inlined) from the per-interval kernels;
* :func:`check_solver_options`: the checks every transcription's options share;
* :func:`ipopt_options`: IPOPT's options from the tolerances and the extra ones a user passes;
* :func:`compile_kernels`: small CasADi functions as compiled C (cached and verified);
* :func:`run_ipopt`: one IPOPT solve, its status mapped to :class:`~swingup.errors.SolverError` /
  :class:`~swingup.errors.TransitionInfeasibleError`, and :func:`solve_stats` for the
  :class:`~swingup.trajectory.result.SolveStats` of the result.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ConfigError, ShapeError, SolverError, TransitionInfeasibleError
from .problem import TransitionProblem
from .result import SolveStats

log = logging.getLogger(__name__)

def check_solver_options(opts: Any) -> None:
    """The checks every transcription's options share: a mesh or at least 2 intervals, a positive
    iteration limit and positive tolerances (raises :class:`~swingup.errors.ShapeError`)."""
    if opts.mesh is None and int(opts.n_intervals) < 2:
        raise ShapeError(f"n_intervals must be at least 2, got {opts.n_intervals}")
    if opts.max_iter < 1:
        raise ShapeError(f"max_iter must be positive, got {opts.max_iter}")
    if not (opts.tol > 0 and opts.constr_viol_tol > 0):
        raise ShapeError(f"tol and constr_viol_tol must be positive, got {opts.tol}, {opts.constr_viol_tol}")


PATH_BOUNDS = ("hull", "points")
"""How a collocation transcription bounds its path (input and bounded states) between its points:
``"hull"`` bounds the coefficients of each interval's polynomials in the Bernstein basis, whose
convex hull contains the whole polynomial, so the dense interpolant keeps the bounds everywhere;
``"points"`` bounds the values at the collocation points only (the interpolant may pass a bound
between them)."""


def check_path_bounds(opts: Any) -> None:
    """``opts.path_bounds`` is one of :data:`PATH_BOUNDS` (else :class:`~swingup.errors.ConfigError`)."""
    if opts.path_bounds not in PATH_BOUNDS:
        raise ConfigError(f"unknown path_bounds {opts.path_bounds!r}; valid: {', '.join(PATH_BOUNDS)}")


INFEASIBLE_STATUSES = frozenset({"Infeasible_Problem_Detected", "Restoration_Failed", "Error_In_Step_Computation"})
"""IPOPT statuses reported as :class:`~swingup.errors.TransitionInfeasibleError`."""

SUCCESS_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level"})
"""IPOPT statuses accepted as a solution."""


# ---------------------------------------------------------------------------------------------- mesh and bounds
def knot_mesh(problem: TransitionProblem, n_intervals: int, mesh: np.ndarray | None = None) -> np.ndarray:
    """Knot times from 0 to ``T``: ``mesh`` when given (checked), else ``n_intervals`` uniform intervals.

    Raises
    ------
    ShapeError
        The mesh is not increasing, has fewer than 2 intervals or does not run from 0 to ``T``.
    """
    if mesh is None:
        return np.linspace(0.0, problem.T, int(n_intervals) + 1)
    out = np.asarray(mesh, dtype=float)
    if out.ndim != 1 or out.size < 3 or np.any(np.diff(out) <= 0):
        raise ShapeError("the mesh must be increasing knot times with at least 2 intervals")
    if abs(out[0]) > 1e-12 or abs(out[-1] - problem.T) > 1e-9 * problem.T:
        raise ShapeError(f"the mesh must run from 0 to T = {problem.T}, got [{out[0]}, {out[-1]}]")
    out = out.copy()
    out[0], out[-1] = 0.0, problem.T
    return out


def knot_bounds(problem: TransitionProblem, n_knots: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bounds of the states and inputs at ``n_knots`` knots, in physical units.

    The state bounds of the problem hold at every knot, the input bounds too; the first and the last
    knot are fixed to ``x0, xT`` (and to ``u0, uT`` where given). Unbounded is ``-inf`` / ``inf``.

    Returns
    -------
    lbX, ubX : ndarray, shape (n_knots, n)
    lbU, ubU : ndarray, shape (n_knots, m)
    """
    sys_ = problem.system
    n = sys_.n_states
    lbX, ubX = np.full((n_knots, n), -np.inf), np.full((n_knots, n), np.inf)
    for name, (lo, hi) in problem.state_bounds.items():
        i = sys_.state_index(name)
        lbX[:, i], ubX[:, i] = lo, hi
    lbX[0] = ubX[0] = problem.x0
    lbX[-1] = ubX[-1] = problem.xT
    ulo, uhi = input_bounds(problem)
    lbU, ubU = np.tile(ulo, (n_knots, 1)), np.tile(uhi, (n_knots, 1))
    if problem.u0 is not None:
        lbU[0] = ubU[0] = problem.u0
    if problem.uT is not None:
        lbU[-1] = ubU[-1] = problem.uT
    return lbX, ubX, lbU, ubU


def input_bounds(problem: TransitionProblem) -> tuple[np.ndarray, np.ndarray]:
    """The lower and upper input bounds (m,) of the path (``-inf`` / ``inf`` when unbounded)."""
    if problem.u_bounds is not None:
        return problem.u_bounds
    m = problem.n_inputs
    return np.full(m, -np.inf), np.full(m, np.inf)


def variable_scales(
    problem: TransitionProblem, X: np.ndarray, U: np.ndarray, opts: Any | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One scale per state and per input for the NLP variables.

    A state's scale is the largest of its magnitude in the initial guess, at the boundaries and
    its bound's half-width (where bounded), floored at ``1e-2``; an input's scale is its bound's
    half-width when bounded, else the guess's magnitude (floored at 1).

    Parameters
    ----------
    problem : TransitionProblem
    X : ndarray, shape (M, n)
        The initial guess of the states.
    U : ndarray, shape (M', m)
        The initial guess of the inputs.
    opts : options of a transcription, optional
        Its ``scaling`` (``False`` gives ones), ``state_scale`` and ``input_scale`` (explicit scales
        that take precedence) are used when it has them; ``None``: the automatic scales.

    Returns
    -------
    sx : ndarray, shape (n,)
    su : ndarray, shape (m,)
    """
    n, m = problem.n_states, problem.n_inputs
    if not getattr(opts, "scaling", True):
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
    state_scale, input_scale = getattr(opts, "state_scale", None), getattr(opts, "input_scale", None)
    if state_scale is not None:
        sx = np.asarray(state_scale, dtype=float).reshape(n)
    if input_scale is not None:
        su = np.asarray(input_scale, dtype=float).reshape(m)
    if np.any(sx <= 0) or np.any(su <= 0):
        raise ShapeError("state_scale and input_scale must be positive")
    return sx.astype(float), su.astype(float)


# ---------------------------------------------------------------------------------------------- functions
def running_cost(problem: TransitionProblem) -> tuple[ca.Function, str]:
    """The running cost ``L(x, u, p)`` as a CasADi function, and its expression as text (a cache key)."""
    sys_ = problem.system
    expr = problem.cost_expression(sys_.x_sym, sys_.u_sym, sys_.p_sym)
    return ca.Function("L", [sys_.x_sym, sys_.u_sym, sys_.p_sym], [expr]), str(expr)


def point_functions(system: Any, cost: ca.Function, tag: str) -> tuple[ca.Function, ca.Function]:
    """The model and the running cost at one point with their derivatives, as functions never inlined.

    ``pt(x, u, p) -> (f, L, df/d(x, u), dL/d(x, u))`` and ``hw(x, u, p, w, wl) -> triu(d^2 (w.f + wl L) /
    d(x, u)^2)``. A transcription calls them at each of its points from its per-interval kernels
    (the call stays a call: the generated C holds each function once, whatever the number of
    points), and writes the chain rule through its interpolation itself. The code then grows with
    the model, not with the model times the points of an interval squared.
    """
    x, u, p = system.x_sym, system.u_sym, system.p_sym
    v = ca.vertcat(x, u)
    f = system.f_expr
    L = cost(x, u, p)
    n = system.n_states
    w = ca.SX.sym("w", n)
    wl = ca.SX.sym("wl")
    opts = {"never_inline": True}
    pt = ca.Function(f"pt_{tag}", [x, u, p], [f, L, ca.jacobian(f, v), ca.gradient(L, v)], opts)
    hw = ca.Function(f"hw_{tag}", [x, u, p, w, wl], [ca.triu(ca.hessian(ca.dot(w, f) + wl * L, v)[0])], opts)
    return pt, hw


def ipopt_options(tol: float, constr_viol_tol: float, max_iter: int, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """IPOPT's options: the tolerances, the iteration limit, silent output, adaptive barrier; ``extra`` wins."""
    ipopt: dict[str, Any] = {
        "tol": tol,
        "constr_viol_tol": constr_viol_tol,
        "max_iter": int(max_iter),
        "print_level": 0,
        "sb": "yes",
        "mu_strategy": "adaptive",
    }
    ipopt.update(extra or {})
    return ipopt


def sparsity_triplet(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray) -> tuple[ca.Sparsity, np.ndarray]:
    """The sparsity of the entries ``(rows[t], cols[t])`` and, per entry, the index of its nonzero
    (repeated entries share one): what ``casadi.Sparsity.triplet(nrow, ncol, rows, cols, mapping, True)``
    gives, sorted by NumPy (the NLPs' assembly patterns have 10^5 entries; CasADi's own takes them as
    Python lists)."""
    r = np.asarray(rows, dtype=np.int64).reshape(-1)
    c = np.asarray(cols, dtype=np.int64).reshape(-1)
    uniq, mapping = np.unique(c * int(nrow) + r, return_inverse=True)
    colind = np.searchsorted(uniq // int(nrow), np.arange(int(ncol) + 1))
    return ca.Sparsity(int(nrow), int(ncol), colind.tolist(), (uniq % int(nrow)).tolist()), mapping.reshape(-1)


def sum_matrix(n_out: int, targets: np.ndarray) -> ca.DM:
    """The 0/1 matrix that adds entry ``t`` of a vector into position ``targets[t]``."""
    t = np.asarray(targets, dtype=np.int64).reshape(-1)
    return ca.DM(ca.Sparsity(int(n_out), t.size, np.arange(t.size + 1).tolist(), t.tolist()), 1.0)


def compile_kernels(funs: list[ca.Function], stem: str) -> list[ca.Function]:
    """The functions as compiled C (cached on disk and verified, :func:`swingup.codegen.cache.load_library`).

    Returned unchanged without a compiler or after a fault of the compiler or the cache (logged
    once). ``stem`` names the library (``<stem>_<hash>.so`` in the cache).
    """
    from ..codegen.cache import load_library

    cg = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
    for fn in funs:
        cg.add(fn)

    def load(path: str) -> list[ca.Function]:
        lib = ca.Importer(path, "dll")  # opens the library now; the Functions keep it open
        return [ca.external(fn.name(), lib) for fn in funs]

    t0 = time.perf_counter()
    compiled = load_library(cg.dump(), stem, opt="-O1", loader=load)
    if compiled is None:
        return funs
    log.info("kernels %s ready in %.1f s", stem, time.perf_counter() - t0)
    return list(compiled)  # type: ignore[call-overload]


# ---------------------------------------------------------------------------------------------- solve
@dataclass(frozen=True)
class NLPSolution:
    """A converged IPOPT solve.

    Attributes
    ----------
    x : ndarray
        The decision variables (as the solver sees them, i.e. scaled if the transcription scales).
    f : float
        The objective.
    status : str
    iterations : int
    solve_time : float
        IPOPT's wall time (s).
    lam_x, lam_g : ndarray, optional
        The multipliers of the variable bounds and of the constraints at the solution (as the
        solver sees them).
    """

    x: np.ndarray
    f: float
    status: str
    iterations: int
    solve_time: float
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None


def run_ipopt(
    solver: ca.Function, *, problem: TransitionProblem, n_intervals: int, max_iter: int, method: str, **args: Any
) -> NLPSolution:
    """Solve once with a CasADi ``nlpsol`` (IPOPT) and check the outcome.

    Parameters
    ----------
    solver : casadi.Function
        Built with ``error_on_fail = False``.
    problem : TransitionProblem
        Named in the error messages.
    n_intervals, max_iter : int
        Named in the error messages.
    method : str
        The transcription, for the log.
    **args
        The solver's inputs (``x0``, ``lbx``, ``ubx``, ``lbg``, ``ubg``, ``p``).

    Raises
    ------
    TransitionInfeasibleError
        IPOPT found no feasible trajectory (the message names the bounds and the horizon).
    SolverError
        IPOPT stopped for another reason (iteration limit, too many successive iterations in its
        restoration phase, numerical trouble), or returned non-finite values.
    """
    t0 = time.perf_counter()
    sol = solver(**args)
    solve_time = time.perf_counter() - t0
    st = solver.stats()
    status = str(st.get("return_status", "unknown"))
    iters = int(st.get("iter_count", -1))
    log.info("%s: %s after %d iterations in %.3f s (%d intervals)", method, status, iters, solve_time, n_intervals)
    x = np.asarray(sol["x"]).reshape(-1)
    if status not in SUCCESS_STATUSES or not np.all(np.isfinite(x)):
        what = f"{problem.describe()}, {n_intervals} intervals, max_iter = {max_iter}"
        if status in INFEASIBLE_STATUSES:
            raise TransitionInfeasibleError(
                f"no feasible transition found (IPOPT: {status} after {iters} iterations) for {what}. "
                "The horizon may be too short for the input and track bounds: lengthen T or relax the bounds."
            )
        if status == "Maximum_Iterations_Exceeded" and 0 <= iters < max_iter:  # IPOPT's max_resto_iter
            raise SolverError(
                f"IPOPT stopped in its restoration phase after {iters} iterations (its max_resto_iter successive "
                f"iterations without a feasible step) for {what}: no feasible point found from this start; "
                "start from another guess, lengthen T or relax the bounds"
            )
        if status == "Maximum_Iterations_Exceeded":
            raise SolverError(
                f"IPOPT reached its iteration limit ({iters} iterations) for {what}; raise max_iter, "
                "give an initial guess, or refine the mesh"
            )
        raise SolverError(f"IPOPT failed with status {status} after {iters} iterations for {what}")
    return NLPSolution(
        x=x, f=float(sol["f"]), status=status, iterations=iters, solve_time=solve_time,
        lam_x=np.asarray(sol["lam_x"]).reshape(-1), lam_g=np.asarray(sol["lam_g"]).reshape(-1),
    )


def solve_stats(sol: NLPSolution, t_start: float, max_knot_defect: float) -> SolveStats:
    """The :class:`SolveStats` of a converged solve that started (building included) at ``t_start``
    (a :func:`time.perf_counter` value)."""
    return SolveStats(
        status=sol.status,
        success=True,
        iterations=sol.iterations,
        solve_time=sol.solve_time,
        total_time=time.perf_counter() - t_start,
        objective=sol.f,
        max_knot_defect=float(max_knot_defect),
    )
