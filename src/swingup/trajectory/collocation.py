"""Direct collocation (Hermite-Simpson, separated-input form) solved by IPOPT through CasADi.

Decision variables on a mesh ``t_0 = 0 < ... < t_N = T``: the knot states ``x_k``, the knot inputs
``u_k`` and the midpoint inputs ``u_c``. With ``f_k = f(x_k, u_k)`` and the midpoint state
``x_c = (x_k + x_{k+1})/2 + h/8 (f_k - f_{k+1})``, the collocation (defect) constraints are
``x_{k+1} - x_k - h/6 (f_k + 4 f(x_c, u_c) + f_{k+1}) = 0``, and the objective is Simpson's rule of
the running cost. Path bounds (input, track) hold at knots and midpoints.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ShapeError, SolverError, TransitionInfeasibleError
from .problem import TransitionProblem
from .reference import HermiteSimpsonReference
from .trajectory import SolveStats, Trajectory

__all__ = ["CollocationOptions", "solve_transition"]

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
        IPOPT's constraint-violation tolerance (the collocation defect at the knots).
    max_iter : int
        IPOPT iteration limit.
    initial_guess : Trajectory, optional
        A previous solution to start from (its dense interpolant is sampled on the new mesh).
    ipopt_options : dict, optional
        Extra IPOPT options, passed through.
    """

    n_intervals: int = 100
    mesh: np.ndarray | None = None
    tol: float = 1e-10
    constr_viol_tol: float = 1e-11
    max_iter: int = 1000
    initial_guess: Trajectory | None = None
    ipopt_options: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.mesh is None and int(self.n_intervals) < 2:
            raise ShapeError(f"n_intervals must be at least 2, got {self.n_intervals}")
        if self.max_iter < 1:
            raise ShapeError(f"max_iter must be positive, got {self.max_iter}")


def _mesh(problem: TransitionProblem, opts: CollocationOptions) -> np.ndarray:
    if opts.mesh is not None:
        mesh = np.asarray(opts.mesh, dtype=float)
        if mesh.ndim != 1 or mesh.size < 3 or np.any(np.diff(mesh) <= 0):
            raise ShapeError("the mesh must be increasing knot times with at least 2 intervals")
        if abs(mesh[0]) > 1e-12 or abs(mesh[-1] - problem.T) > 1e-9 * problem.T:
            raise ShapeError(f"the mesh must run from 0 to T = {problem.T}, got [{mesh[0]}, {mesh[-1]}]")
        mesh = mesh.copy()
        mesh[0], mesh[-1] = 0.0, problem.T
        return mesh
    return np.linspace(0.0, problem.T, int(opts.n_intervals) + 1)


def _initial_guess(problem: TransitionProblem, mesh: np.ndarray, opts: CollocationOptions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n, m = problem.n_states, problem.n_inputs
    tm = 0.5 * (mesh[:-1] + mesh[1:])
    if opts.initial_guess is not None:
        ref = opts.initial_guess.reference
        if ref.x.shape[1] != n or ref.u.shape[1] != m:
            raise ShapeError("the initial guess belongs to a system of another size")
        scale = ref.horizon / problem.T
        X, _ = ref.evaluate(mesh * scale)
        _, U = ref.evaluate(mesh * scale)
        _, Uc = ref.evaluate(tm * scale)
        return X, U, Uc
    s = (mesh / problem.T)[:, None]
    X = problem.x0 + (problem.xT - problem.x0) * s
    # rates consistent with the straight-line positions where a state is the rate of another
    U = np.zeros((mesh.size, m))
    Uc = np.zeros((tm.size, m))
    if problem.u0 is not None:
        U[0] = problem.u0
    if problem.uT is not None:
        U[-1] = problem.uT
    return X, U, Uc


def solve_transition(problem: TransitionProblem, options: CollocationOptions | None = None) -> Trajectory:
    """Solve a transition problem by Hermite-Simpson collocation with IPOPT.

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
    p = sys_.param_values

    X = ca.SX.sym("X", n, N + 1)
    U = ca.SX.sym("U", m, N + 1)
    Uc = ca.SX.sym("Uc", m, N)
    f = sys_.casadi_f
    xs, us = sys_.x_sym, sys_.u_sym
    L = ca.Function("L", [xs, us, sys_.p_sym], [problem.cost_expression(xs, us, sys_.p_sym)])

    F = f.map(N + 1)(X, U, p)  # n x (N+1)
    Hrow = ca.DM(h).T
    Xc = 0.5 * (X[:, :-1] + X[:, 1:]) + (F[:, :-1] - F[:, 1:]) * ca.repmat(Hrow / 8.0, n, 1)
    Fc = f.map(N)(Xc, Uc, p)
    defect = X[:, 1:] - X[:, :-1] - (F[:, :-1] + 4 * Fc + F[:, 1:]) * ca.repmat(Hrow / 6.0, n, 1)
    Lk = L.map(N + 1)(X, U, p)
    Lc = L.map(N)(Xc, Uc, p)
    J = ca.sum2((Lk[:, :-1] + 4 * Lc + Lk[:, 1:]) * Hrow / 6.0)

    g = [ca.vec(defect)]
    lbg = [np.zeros(n * N)]
    ubg = [np.zeros(n * N)]
    for name, (lo, hi) in problem.state_bounds.items():
        i = sys_.state_index(name)
        g.append(Xc[i, :].T)
        lbg.append(np.full(N, lo))
        ubg.append(np.full(N, hi))

    w = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(Uc))
    nX, nU = n * (N + 1), m * (N + 1)
    lbw = np.full(w.numel(), -np.inf)
    ubw = np.full(w.numel(), np.inf)
    lbX = lbw[:nX].reshape(N + 1, n).T  # views in (n, N+1) layout (column-major vec)
    ubX = ubw[:nX].reshape(N + 1, n).T
    for name, (lo, hi) in problem.state_bounds.items():
        i = sys_.state_index(name)
        lbX[i, :] = lo
        ubX[i, :] = hi
    lbX[:, 0] = ubX[:, 0] = problem.x0
    lbX[:, -1] = ubX[:, -1] = problem.xT
    if problem.u_bounds is not None:
        lo, hi = problem.u_bounds
        lbw[nX:] = np.tile(lo, (w.numel() - nX) // m)
        ubw[nX:] = np.tile(hi, (w.numel() - nX) // m)
    lbU = lbw[nX : nX + nU].reshape(N + 1, m).T
    ubU = ubw[nX : nX + nU].reshape(N + 1, m).T
    if problem.u0 is not None:
        lbU[:, 0] = ubU[:, 0] = problem.u0
    if problem.uT is not None:
        lbU[:, -1] = ubU[:, -1] = problem.uT

    X0, U0, Uc0 = _initial_guess(problem, mesh, opts)
    w0 = np.concatenate([X0.reshape(-1), U0.reshape(-1), Uc0.reshape(-1)])
    w0 = np.clip(w0, lbw, ubw)

    ipopt = {
        "tol": opts.tol,
        "constr_viol_tol": opts.constr_viol_tol,
        "max_iter": int(opts.max_iter),
        "print_level": 0,
        "sb": "yes",
        "mu_strategy": "adaptive",
    }
    ipopt.update(opts.ipopt_options or {})
    nlp = {"x": w, "f": J, "g": ca.vertcat(*g)}
    solver = ca.nlpsol("transcription", "ipopt", nlp, {"ipopt": ipopt, "print_time": False, "error_on_fail": False})
    t_solve = time.perf_counter()
    sol = solver(x0=w0, lbx=lbw, ubx=ubw, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    solve_time = time.perf_counter() - t_solve
    st = solver.stats()
    status = str(st.get("return_status", "unknown"))
    iters = int(st.get("iter_count", -1))
    log.info("collocation: %s after %d iterations in %.3f s", status, iters, solve_time)

    wopt = np.asarray(sol["x"]).reshape(-1)
    Xs = wopt[:nX].reshape(N + 1, n)
    Us = wopt[nX : nX + nU].reshape(N + 1, m)
    Ucs = wopt[nX + nU :].reshape(N, m)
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

    Fk = sys_.f_many(Xs, Us)
    Xcs = 0.5 * (Xs[:-1] + Xs[1:]) + (Fk[:-1] - Fk[1:]) * (h[:, None] / 8.0)
    Fcs = sys_.f_many(Xcs, Ucs)
    knot_defect = Xs[1:] - Xs[:-1] - (Fk[:-1] + 4 * Fcs + Fk[1:]) * (h[:, None] / 6.0)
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
