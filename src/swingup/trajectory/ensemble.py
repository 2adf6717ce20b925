"""Ensemble (scenario) trajectory optimisation: one input shaped for several parameter draws at once.

The nominal model and ``K`` parameter draws share one input trajectory; each draw has its own
states on the same Hermite-Simpson mesh. The nominal draw is the ordinary transcription of
:mod:`~swingup.trajectory.transcription.hermite_simpson` (its end conditions exact, its running
cost the objective); a draw ``s`` runs in closed loop with the time-varying gains ``K(t)`` of a
previous design,

    ``dx_s/dt = f(x_s, u + K(t) (x_s - x), p_s)``,

so the draws see the feedback that will correct them (an open-loop ensemble asks one input to steer
every draw to the end state without feedback, which over-constrains an unstable swing-up). Each
draw's closed-loop tracking cost is added to the objective,

    ``J = J_nominal + weight / K * sum_s [ integral (e_s' Q e_s + v_s' R v_s) dt + e_s(T)' S e_s(T) ]``

with ``e_s = x_s - x`` and ``v_s = K e_s`` (the feedback's share of the input): the draws' end
conditions are softened into the terminal cost ``S`` of the design. The track bound holds for every
draw (the nominal one included) at the knots and midpoints (the ``"points"`` path bounds of the
nominal transcription, not its ``"hull"``); the input bound for the shared input at its points.

This is the sampled counterpart of the DIRTREL objective (Manchester and Kuindersma, RSS 2017),
whose ellipsoid recursion propagates one constant parameter error through the closed-loop
linearisation: here the error is each draw's parameter deviation and the propagation is the
nonlinear model itself. With the gains held fixed the NLP stays sparse (every draw couples to the
others only through the input), as in ensemble trajectory optimisation (Mordatch, Lowrey and
Todorov, IROS 2015). The gains are those of the design the ensemble starts from; the design layer
recomputes them on the new reference (:func:`swingup.analysis.robust_reference`).

The nominal intervals use the compiled Hermite-Simpson kernels of the nominal transcription; a
draw's interval has its own kernel (values, exact gradient, Jacobian and Hessian by CasADi, compiled
once per model structure); the NLP's derivatives are assembled from the blocks (see
:class:`_EnsembleNLP`). The problem has ``(K + 1) n`` states per knot. docs/robust_reference.md has
the measurements.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..errors import ShapeError
from .guesses import GuessLike, initial_values
from .nlp import (
    check_solver_options,
    compile_kernels,
    input_bounds,
    ipopt_options,
    knot_bounds,
    knot_mesh,
    run_ipopt,
    running_cost,
    solve_stats,
    sparsity_triplet,
    sum_matrix,
    variable_scales,
)
from .problem import TransitionProblem
from .result import Trajectory
from .transcription.hermite_simpson import (
    HermiteSimpsonReference,
    _interval_kernels,
    check_nlp_size,
    hs_defect,
    hs_midpoint,
    hs_midpoint_defects,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EnsembleOptions:
    """Options of :func:`solve_ensemble`.

    Parameters
    ----------
    n_intervals : int
        Number of uniform mesh intervals (unless ``mesh`` is given).
    mesh : ndarray, optional
        Knot times from 0 to ``T``.
    weight : float
        Weight of the draws' mean closed-loop tracking cost against the nominal running cost
        (``>= 0``; 0 solves the nominal problem with the draws carried along; default 3, the best of
        ``benchmarks/robust_trajopt.py`` on every preset).
    tol, constr_viol_tol : float
        IPOPT's tolerances.
    max_iter : int
        IPOPT's iteration limit.
    initial_guess : Trajectory, optional
        The nominal trajectory to start from (the draws start from the nominal states).
    ipopt_options : dict, optional
        Extra IPOPT options.
    guess : str or callable
        The initial guess when ``initial_guess`` is not given (as :class:`CollocationOptions`).
    """

    n_intervals: int = 100
    mesh: np.ndarray | None = None
    weight: float = 3.0
    tol: float = 1e-8
    constr_viol_tol: float = 1e-9
    max_iter: int = 1000
    initial_guess: Trajectory | None = None
    ipopt_options: dict[str, Any] | None = None
    guess: Any = "linear"

    def __post_init__(self) -> None:
        check_solver_options(self)
        if not (np.isfinite(self.weight) and self.weight >= 0):
            raise ShapeError(f"the ensemble weight must be a number >= 0, got {self.weight}")


@dataclass(frozen=True)
class EnsembleFeedback:
    """The feedback the draws run with: ``u = u_ref + K(t) (x - x_ref)`` and the weights of their cost.

    Parameters
    ----------
    t : ndarray, shape (M,)
        Increasing times of the gain samples (linear in between, held outside).
    K : ndarray, shape (M, m, n)
    Q : ndarray, shape (n, n)
    R : ndarray, shape (m, m)
    S : ndarray, shape (n, n)
        The terminal cost of a draw's end error.
    """

    t: np.ndarray
    K: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float).reshape(-1)
        K = np.asarray(self.K, dtype=float)
        if K.ndim != 3 or K.shape[0] != t.size or t.size < 2 or np.any(np.diff(t) <= 0):
            raise ShapeError(f"the feedback needs increasing times (M,) and gains (M, m, n), got {t.shape} and {K.shape}")
        m, n = K.shape[1:]
        for name, shape in (("Q", (n, n)), ("R", (m, m)), ("S", (n, n))):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != shape:
                raise ShapeError(f"the feedback's {name} must be {shape}, got {v.shape}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "K", K)

    @classmethod
    def from_schedule(cls, gains: Any) -> EnsembleFeedback:
        """From a :class:`~swingup.lqr.GainSchedule` (its ``t``, ``K``, ``Q``, ``R`` and ``S``)."""
        return cls(t=gains.t, K=gains.K, Q=gains.Q, R=gains.R, S=gains.S)

    def zero(self) -> EnsembleFeedback:
        """The same weights without feedback (the open-loop ensemble)."""
        return EnsembleFeedback(self.t, np.zeros_like(self.K), self.Q, self.R, self.S)

    def at(self, tq: np.ndarray) -> np.ndarray:
        """The gains at the times ``tq``, shape (len(tq), m, n)."""
        tq = np.clip(np.asarray(tq, dtype=float), self.t[0], self.t[-1])
        flat = self.K.reshape(self.t.size, -1)
        out = np.stack([np.interp(tq, self.t, flat[:, j]) for j in range(flat.shape[1])], axis=1)
        return out.reshape(tq.size, *self.K.shape[1:])


@dataclass(frozen=True, eq=False)
class EnsembleTrajectory(Trajectory):
    """A :class:`Trajectory` (the nominal draw: its reference is what the controller tracks) with the draws.

    Attributes
    ----------
    params : ndarray, shape (K, q)
        The draws' parameter vectors.
    draw_states : ndarray, shape (K, N+1, n)
        Each draw's states at the knots.
    draw_cost : ndarray, shape (K,)
        Each draw's closed-loop tracking cost (the integral and the terminal cost).
    nominal_cost : float
        The nominal running cost (Simpson's rule).
    """

    params: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    draw_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 0)))
    draw_cost: np.ndarray = field(default_factory=lambda: np.zeros(0))
    nominal_cost: float = 0.0


def _draw_kernels(problem: TransitionProblem, bounded: tuple[int, ...]) -> tuple[ca.Function, ca.Function, ca.Function, ca.Function, ca.Sparsity, ca.Sparsity]:
    """A draw's interval: constraints and weighted cost, gradient, Jacobian and Hessian, compiled.

    The window (scaled) is ``z = [x_k, x^s_k, u_k, u_ck, x_n, x^s_n, u_n]`` (the nominal state,
    the draw's state and the shared inputs at both knots, the order of the variables in the NLP);
    the other inputs are the step ``h``, the gains ``K_k, K_c, K_n`` (m x n), the draw's and the
    nominal parameters, the scales, the weights ``Q, R, S``, the factor of the cost (``weight / K``)
    and ``last`` (1 on the last interval: the terminal cost ``e_n' S e_n`` is added there). Built once
    per model structure, running cost and bounded states (not per mesh size or number of draws).
    """
    sys_ = problem.system
    cost, cost_key = running_cost(problem)
    key = f"ens_draw_kernels|{bounded}|{cost_key}"

    def build() -> tuple[ca.Function, ca.Function, ca.Function, ca.Function, ca.Sparsity, ca.Sparsity]:
        n, m, q = sys_.n_states, sys_.n_inputs, int(sys_.p_sym.numel())
        f = sys_.casadi_f
        nz = 4 * n + 3 * m
        zs = ca.SX.sym("z", nz)
        h = ca.SX.sym("h")
        Kk, Kc, Kn = (ca.SX.sym(k, m, n) for k in ("Kk", "Kc", "Kn"))
        p, p0 = ca.SX.sym("p", q), ca.SX.sym("p0", q)
        sx, su = ca.SX.sym("sx", n), ca.SX.sym("su", m)
        Q, R, Sm = ca.SX.sym("Q", n, n), ca.SX.sym("R", m, m), ca.SX.sym("S", n, n)
        wfac, last = ca.SX.sym("wfac"), ca.SX.sym("last")
        z = zs * ca.vertcat(sx, sx, su, su, sx, sx, su)
        x0k, xk, uk, uc = z[:n], z[n : 2 * n], z[2 * n : 2 * n + m], z[2 * n + m : 2 * n + 2 * m]
        o = 2 * n + 2 * m
        x0n, xn, un = z[o : o + n], z[o + n : o + 2 * n], z[o + 2 * n :]

        def mid(xa: ca.SX, xb: ca.SX, ua: ca.SX, ub: ca.SX, pp: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
            fa, fb = f(xa, ua, pp), f(xb, ub, pp)
            return fa, fb, hs_midpoint(xa, xb, fa, fb, h)

        _, _, x0c = mid(x0k, x0n, uk, un, p0)
        ek, en = xk - x0k, xn - x0n
        vk, vn = Kk @ ek, Kn @ en
        fk, fn, xc = mid(xk, xn, uk + vk, un + vn, p)
        ec = xc - x0c
        vc = Kc @ ec
        fc = f(xc, uc + vc, p)
        d = hs_defect(xk, xn, fk, fc, fn, h) / sx

        def ell(e: ca.SX, v: ca.SX) -> ca.SX:
            return ca.bilin(Q, e, e) + ca.bilin(R, v, v)

        Jd = wfac * (h / 6.0 * (ell(ek, vk) + 4.0 * ell(ec, vc) + ell(en, vn)) + last * ca.bilin(Sm, en, en))
        g = ca.vertcat(d, *[xc[i] for i in bounded])
        args = [zs, h, Kk, Kc, Kn, p, p0, sx, su, Q, R, Sm, wfac, last]
        sigma = ca.SX.sym("sigma")
        lam = ca.SX.sym("lam", g.numel())
        Jg = ca.jacobian(g, zs)
        gradJ = ca.gradient(Jd, zs)
        H = ca.triu(ca.hessian(sigma * Jd + ca.dot(lam, g), zs)[0])
        ivl = ca.Function("ens_draw_ivl", args, [g, Jd])
        grad, jac, hess = compile_kernels(
            [
                ca.Function("ens_draw_grad", args, [Jd, gradJ]),
                ca.Function("ens_draw_jac", args, [Jg.get_nz(False, ca.Slice())]),
                ca.Function("ens_draw_hess", args + [sigma, lam], [H.get_nz(False, ca.Slice())]),
            ],
            "ens_kernels",
        )
        return ivl, grad, jac, hess, Jg.sparsity(), H.sparsity()

    return sys_.kernel(key, build)


class _EnsembleNLP:
    """The ensemble NLP of one model structure, mesh size and number of draws, with its IPOPT solver.

    The variables are stored knot by knot, ``[x_k, x^1_k, ..., x^K_k, u_k, u_ck]`` (no ``u_c`` at the
    last knot), scaled per state and input. The nominal intervals are the Hermite-Simpson kernels
    of :mod:`~swingup.trajectory.transcription.hermite_simpson` (their window
    ``[x_k, u_k, u_ck, x_n, u_n]``), each draw's intervals the kernels of :func:`_draw_kernels`; the
    exact Jacobian, gradient and Hessian of the Lagrangian are assembled from the per-call blocks by
    constant sparse matrices, as in the nominal transcription. Every number (steps, parameters,
    draws, gains, weights, scales) is an NLP parameter, so one built solver serves every problem of
    the same sizes.
    """

    def __init__(self, problem: TransitionProblem, N: int, nd: int, bounded: tuple[int, ...], ipopt: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        sys_ = problem.system
        n, m, q = sys_.n_states, sys_.n_inputs, int(sys_.p_sym.numel())
        S = nd + 1
        ng = n + len(bounded)
        s_blk = S * n + 2 * m
        self.nw = nw = N * s_blk + S * n + m
        cost, cost_key = running_cost(problem)
        hs_ivl, hs_grad, hs_jac, hs_hess, spJn, spHn = _interval_kernels(sys_, cost, cost_key, bounded, hull=False)
        d_ivl, d_grad, d_jac, d_hess, spJd, spHd = _draw_kernels(problem, bounded)

        def xs(k: int, s: int) -> np.ndarray:
            return k * s_blk + s * n + np.arange(n)

        def us(k: int) -> np.ndarray:
            return k * s_blk + S * n + np.arange(m)

        def ucs(k: int) -> np.ndarray:
            return k * s_blk + S * n + m + np.arange(m)

        idx_nom = np.stack([np.concatenate([xs(k, 0), us(k), ucs(k), xs(k + 1, 0), us(k + 1)]) for k in range(N)])
        idx_d = np.stack(
            [
                np.concatenate([xs(k, 0), xs(k, s), us(k), ucs(k), xs(k + 1, 0), xs(k + 1, s), us(k + 1)])
                for s in range(1, S)
                for k in range(N)
            ]
        ).reshape(nd * N, -1) if nd else np.zeros((0, 4 * n + 3 * m), dtype=int)
        # every call's window increases in the NLP's order, so upper triangles map to the upper triangle
        calls = [(idx_nom, spJn, spHn)] + ([(idx_d, spJd, spHd)] if nd else [])
        jr, jc, hr, hc = [], [], [], []
        row0 = 0
        for idx, spJ, spH in calls:
            rJ, cJ = (np.asarray(v) for v in spJ.get_triplet())
            rH, cH = (np.asarray(v) for v in spH.get_triplet())
            rows_per = ng
            jr.append((row0 + np.arange(idx.shape[0])[:, None] * rows_per + rJ[None, :]).reshape(-1))
            jc.append(idx[:, cJ].reshape(-1))
            hr.append(idx[:, rH].reshape(-1))
            hc.append(idx[:, cH].reshape(-1))
            row0 += idx.shape[0] * rows_per
        self.ng_total = row0
        jr_, jc_ = np.concatenate(jr), np.concatenate(jc)
        sp_jac, mapping = sparsity_triplet(row0, nw, jr_, jc_)
        jac_perm = np.empty(len(mapping), dtype=int)
        jac_perm[mapping] = np.arange(len(mapping))
        hr_, hc_ = np.concatenate(hr), np.concatenate(hc)
        sp_hes, hmap = sparsity_triplet(nw, nw, hr_, hc_)
        M_hes = sum_matrix(sp_hes.nnz(), hmap)
        M_grad = sum_matrix(nw, np.concatenate([idx.reshape(-1) for idx, _, _ in calls]))

        # parameters: per interval h; per draw call the gains, the draw's parameters and the last flag
        W = ca.MX.sym("w", nw)
        sizes = {"h": N, "p0": q, "Pd": nd * q, "K": 3 * N * m * n, "Q": n * n, "R": m * m, "S": n * n, "sx": n, "su": m, "weight": 1}
        Pp = ca.MX.sym("p", sum(sizes.values()))
        part, o = {}, 0
        for k, size in sizes.items():
            part[k] = Pp[o : o + size]
            o += size
        self.param_sizes = sizes
        hrow = part["h"].T
        sx, su, p0 = part["sx"], part["su"], part["p0"]
        Zn = ca.reshape(W[[int(v) for v in idx_nom.reshape(-1)]], idx_nom.shape[1], N)
        sig = ca.MX.sym("lam_f")
        LG = ca.MX.sym("lam_g", row0)
        nargs: list[Any] = [Zn, hrow, p0, sx, su]
        Gn, Jn = hs_ivl.map(N)(*nargs)
        Jn2, Gr_n = hs_grad.map(N)(*nargs)
        G_parts: list[Any] = [Gn]
        jac_parts: list[Any] = [hs_jac.map(N)(*nargs)]
        grad_parts: list[Any] = [Gr_n]
        hes_parts: list[Any] = [hs_hess.map(N)(*nargs, sig, ca.reshape(LG[: N * ng], ng, N))]
        J_nom: Any = ca.sum2(Jn)
        J_tot: Any = ca.sum2(Jn2)
        f_tot: Any = J_nom
        Jd_per: Any = ca.MX.zeros(1)
        if nd:
            M = nd * N
            Zd = ca.reshape(W[[int(v) for v in idx_d.reshape(-1)]], idx_d.shape[1], M)
            Kall = ca.reshape(part["K"], m, 3 * n * N)
            Kk, Kc, Kn = Kall[:, : n * N], Kall[:, n * N : 2 * n * N], Kall[:, 2 * n * N :]
            Kk_, Kc_, Kn_ = (ca.repmat(v, 1, nd) for v in (Kk, Kc, Kn))
            Pdraw = ca.reshape(part["Pd"], q, nd)
            Pcols = ca.horzcat(*[ca.repmat(Pdraw[:, s], 1, N) for s in range(nd)])
            last = np.zeros((1, M))
            last[0, N - 1 :: N] = 1.0
            hd = ca.repmat(hrow, 1, nd)
            wfac = part["weight"] / nd
            Q, R, Sm = ca.reshape(part["Q"], n, n), ca.reshape(part["R"], m, m), ca.reshape(part["S"], n, n)
            dargs: list[Any] = [Zd, hd, Kk_, Kc_, Kn_, Pcols, p0, sx, su, Q, R, Sm, wfac, ca.DM(last)]
            Gd, Jd = d_ivl.map(M)(*dargs)
            G_parts.append(Gd)
            Jd2, Gr_d = d_grad.map(M)(*dargs)
            jac_parts.append(d_jac.map(M)(*dargs))
            grad_parts.append(Gr_d)
            hes_parts.append(d_hess.map(M)(*dargs, sig, ca.reshape(LG[N * ng :], ng, M)))
            J_tot = J_tot + ca.sum2(Jd2)
            f_tot = f_tot + ca.sum2(Jd)
            Jd1 = d_ivl.map(M)(*dargs[:-2], 1.0, dargs[-1])[1]  # unweighted, for the report
            Jd_per = ca.sum1(ca.reshape(Jd1, N, nd)).T  # per draw
        G = ca.vertcat(*[ca.vec(gp) for gp in G_parts])
        Jnz = ca.vertcat(*[ca.vec(v) for v in jac_parts])
        Jglob = ca.MX(sp_jac, Jnz[[int(v) for v in jac_perm]])
        grad = ca.mtimes(M_grad, ca.vertcat(*[ca.vec(v) for v in grad_parts]))
        Hglob = ca.MX(sp_hes, ca.mtimes(M_hes, ca.vertcat(*[ca.vec(v) for v in hes_parts])))
        opts: dict[str, Any] = {
            "ipopt": dict(ipopt),
            "print_time": False,
            "error_on_fail": False,
            "grad_f": ca.Function("nlp_grad_f", [W, Pp], [J_tot, grad], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("nlp_jac_g", [W, Pp], [G, Jglob], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [W, Pp, sig, LG], [Hglob], ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        }
        self.solver = ca.nlpsol("ensemble", "ipopt", {"x": W, "p": Pp, "f": f_tot, "g": G}, opts)
        self.costs = ca.Function("ens_costs", [W, Pp], [J_nom, Jd_per])
        self.build_time = time.perf_counter() - t0
        log.debug("built the ensemble NLP (%d intervals, %d draws, %d variables) in %.3f s", N, nd, nw, self.build_time)

    def parameters(
        self, h: np.ndarray, p0: np.ndarray, P: np.ndarray, gains: list[np.ndarray], fb: EnsembleFeedback,
        sx: np.ndarray, su: np.ndarray, weight: float,
    ) -> np.ndarray:
        """The NLP's parameter vector (gains: at the knots, midpoints and next knots, each (N, m, n))."""
        K = np.concatenate([np.hstack(list(g)).T.reshape(-1) for g in gains])  # each block m x (n N), column-major
        pp = np.concatenate([h, p0, P.reshape(-1), K, fb.Q.T.reshape(-1), fb.R.T.reshape(-1), fb.S.T.reshape(-1), sx, su, [weight]])
        if pp.size != sum(self.param_sizes.values()):  # pragma: no cover - internal consistency
            raise ShapeError("internal: the ensemble's parameter vector has the wrong size")
        return pp

    def pack(self, U: np.ndarray, Uc: np.ndarray, Xs: list[np.ndarray]) -> np.ndarray:
        """Knot-by-knot layout of the inputs and the states of every draw (the nominal first)."""
        N = Uc.shape[0]
        Xcat = np.hstack(Xs)
        rows = np.hstack([Xcat[:N], U[:N], Uc])
        return np.concatenate([rows.reshape(-1), Xcat[N], U[N]])

    def unpack(self, w: np.ndarray, N: int, S: int, n: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inverse of :meth:`pack`: ``U (N+1, m)``, ``Uc (N, m)``, the states ``(N+1, S n)``."""
        s_blk = S * n + 2 * m
        body = w[: N * s_blk].reshape(N, s_blk)
        tail = w[N * s_blk :]
        Xcat = np.vstack([body[:, : S * n], tail[: S * n]])
        U = np.vstack([body[:, S * n : S * n + m], tail[S * n :]])
        return U, body[:, S * n + m :].copy(), Xcat


def _nlp(problem: TransitionProblem, N: int, nd: int, bounded: tuple[int, ...], opts: EnsembleOptions) -> _EnsembleNLP:
    """The built ensemble NLP of the problem's model structure, sizes, cost, bounded states and IPOPT options."""
    sys_ = problem.system
    ipopt = ipopt_options(opts.tol, opts.constr_viol_tol, opts.max_iter, opts.ipopt_options)
    _, cost_key = running_cost(problem)
    key = f"ens_nlp|{N}|{nd}|{bounded}|{cost_key}|{sorted((k, repr(v)) for k, v in ipopt.items())}"
    return sys_.kernel(key, lambda: _EnsembleNLP(problem, N, nd, bounded, ipopt))


def solve_ensemble(
    problem: TransitionProblem,
    params: np.ndarray,
    feedback: EnsembleFeedback | None,
    options: EnsembleOptions | None = None,
    *,
    guess: GuessLike | None = None,
) -> EnsembleTrajectory:
    """Solve the transition for the nominal model and the parameter draws ``params`` at once.

    Parameters
    ----------
    problem : TransitionProblem
        The nominal problem (its system's parameters are the nominal draw).
    params : array_like, shape (K, q)
        The draws' parameter vectors (in the order of ``problem.system.param_names``); ``K = 0``
        solves the nominal problem alone.
    feedback : EnsembleFeedback or None
        The draws' feedback and the weights of their cost; ``None`` only with ``K = 0`` or
        ``weight = 0``.
    options : EnsembleOptions, optional
    guess : str, callable or Trajectory, optional
        Overrides ``options.initial_guess`` and ``options.guess``.

    Returns
    -------
    EnsembleTrajectory
        The nominal trajectory (Hermite-Simpson reference; end conditions exact) with the draws.

    Raises
    ------
    ShapeError
        Draws of the wrong shape or non-positive parameters, feedback of another system's size.
    TransitionInfeasibleError, SolverError
        As :func:`~swingup.trajectory.nlp.run_ipopt`.
    """
    t_start = time.perf_counter()
    opts = options or EnsembleOptions()
    sys_ = problem.system
    n, m, q = sys_.n_states, sys_.n_inputs, int(sys_.p_sym.numel())
    P = np.asarray(params, dtype=float)
    if P.size == 0:
        P = np.zeros((0, q))
    if P.ndim != 2 or P.shape[1] != q or not np.all(np.isfinite(P)):
        raise ShapeError(f"the draws must be a (K, {q}) array of finite parameter values, got shape {P.shape}")
    positive = np.asarray(sys_.param_values) > 0
    if np.any(P[:, positive] <= 0):
        raise ShapeError("a draw has a parameter <= 0 that is positive in the model; draw within a fraction of the nominal values")
    nd = P.shape[0]
    if nd and feedback is None and opts.weight > 0:
        raise ShapeError("draws with a weight > 0 need the feedback and weights they run with (EnsembleFeedback)")
    if feedback is not None and feedback.K.shape[1:] != (m, n):
        raise ShapeError(f"the feedback gains must be ({m}, {n}) for this system, got {feedback.K.shape[1:]}")
    mesh = knot_mesh(problem, int(opts.n_intervals), opts.mesh)
    N = mesh.size - 1
    check_nlp_size(problem, N * (nd + 1))
    h = np.diff(mesh)
    bounded = tuple(sys_.state_index(k) for k in problem.state_bounds)
    nb = len(bounded)
    ng = n + nb
    S = nd + 1

    if guess is None:
        guess = opts.initial_guess if opts.initial_guess is not None else opts.guess
    X0, U0, Uc0 = initial_values(problem, mesh, guess)
    sx, su = variable_scales(problem, X0, np.vstack([U0, Uc0]))

    nlp = _nlp(problem, N, nd, bounded, opts)
    fb = feedback if feedback is not None else EnsembleFeedback(
        np.array([0.0, problem.T]), np.zeros((2, m, n)), np.eye(n), np.eye(m), np.eye(n)
    )
    gains = [fb.at(tq) for tq in (mesh[:-1], 0.5 * (mesh[:-1] + mesh[1:]), mesh[1:])]
    pp = nlp.parameters(h, sys_.param_values, P, gains, fb, sx, su, float(opts.weight))

    # bounds
    lbX, ubX, lbU, ubU = knot_bounds(problem, N + 1)
    ulo, uhi = input_bounds(problem)
    lbXd, ubXd = np.full((N + 1, n), -np.inf), np.full((N + 1, n), np.inf)
    for name, (lo, hi) in problem.state_bounds.items():
        i = sys_.state_index(name)
        lbXd[:, i], ubXd[:, i] = lo, hi
    lbXd[0] = ubXd[0] = problem.x0  # every draw starts at the nominal start; its end is free
    D = nlp.pack(np.tile(su, (N + 1, 1)), np.tile(su, (N, 1)), [np.tile(sx, (N + 1, 1))] * S)
    lbw = nlp.pack(lbU, np.tile(ulo, (N, 1)), [lbX] + [lbXd] * nd) / D
    ubw = nlp.pack(ubU, np.tile(uhi, (N, 1)), [ubX] + [ubXd] * nd) / D
    w0 = np.clip(nlp.pack(U0, Uc0, [X0] * S) / D, lbw, ubw)
    lbg = np.zeros((S, N, ng))
    ubg = np.zeros((S, N, ng))
    for j, name in enumerate(problem.state_bounds):
        lbg[:, :, n + j], ubg[:, :, n + j] = problem.state_bounds[name]
    sol = run_ipopt(
        nlp.solver, problem=problem, n_intervals=N, max_iter=opts.max_iter, method=f"ensemble ({nd} draws)",
        x0=w0, lbx=lbw, ubx=ubw, lbg=lbg.reshape(-1), ubg=ubg.reshape(-1), p=pp,
    )
    w = sol.x
    Us, Ucs, Xcat = nlp.unpack(w * D, N, S, n, m)
    Xs = Xcat[:, :n]
    draws = np.stack([Xcat[:, s * n : (s + 1) * n] for s in range(1, S)]) if nd else np.zeros((0, N + 1, n))
    Fk, _, Fcs, knot_defect = hs_midpoint_defects(sys_, mesh, Xs, Us, Ucs)
    ref = HermiteSimpsonReference(t=mesh, x=Xs, u=Us, f=Fk, f_mid=Fcs, u_mid=Ucs)
    stats = solve_stats(sol, t_start, float(np.max(np.abs(knot_defect))))
    nominal_cost, draw_cost = (np.asarray(v).reshape(-1) for v in nlp.costs(w, pp))
    log.info("ensemble: nominal cost %.6g, mean draw cost %.6g (%d draws)", nominal_cost[0], float(np.mean(draw_cost)) if nd else 0.0, nd)
    return EnsembleTrajectory(
        problem=problem, reference=ref, stats=stats, transcription="hermite_simpson", knots=mesh,
        params=P, draw_states=draws, draw_cost=draw_cost[:nd], nominal_cost=float(nominal_cost[0]),
    )
