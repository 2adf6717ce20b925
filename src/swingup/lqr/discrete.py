"""Finite-horizon, time-varying LQR in discrete time, for the sampled controller.

The controller applies ``u_k = u_ref,k + K_k (x_k - x_ref,k)`` at the samples ``t_k = k dt`` and holds
it over the period (zero-order hold). The plant seen from sample to sample is the map
``x_{k+1} = Phi(x_k, u_k)`` over one period; along the reference it is linearised,
``A_k = dPhi/dx``, ``B_k = dPhi/du`` at ``(x_ref,k, u_ref,k)``, and the gains are those of the discrete
Riccati recursion from ``P_N = S`` back to ``k = 0``:

    ``K_k = -(R_d + B_k^T P_{k+1} B_k)^-1 B_k^T P_{k+1} A_k``,
    ``P_k = Q_d + A_k^T P_{k+1} (A_k + B_k K_k)``,

with the per-sample weights ``Q_d = Q dt``, ``R_d = R dt`` (the sum of the sampled cost approximates
the integral of the continuous design, so ``P_k`` and ``K_k`` are comparable with ``P(t_k)`` and
``K(t_k)``). ``S`` defaults to the stabilising solution of the discrete algebraic Riccati equation
(DARE) at the end of the reference, so ``K_N`` is the infinite-horizon discrete gain.

**The discretisation.** ``discretisation="rk4"`` (the default) takes ``Phi`` as what the simulation
integrates: ``substeps`` classical Runge-Kutta steps of ``dt / substeps`` with the input held
(:func:`swingup.trajectory.transcription.multiple_shooting.sample_step_function`), and ``A_k, B_k``
are its exact Jacobians. Along a multiple-shooting reference (whose states at the samples *are*
``Phi`` applied to the previous sample) this is the exact linearisation of the model the reference
satisfies, with the input held as the controller holds it; it also carries the variation of the
Jacobians within the period. ``discretisation="expm"`` is the exact zero-order-hold discretisation of
the model linearised at the sample, ``[A_d B_d; 0 I] = expm([A B; 0 0] dt)`` with ``A, B`` frozen over
the period: exact for a linear time-invariant plant, but along the swing-up the Jacobians change
within a period and it ignores that. The two agree to O(dt^2) per step; the default is the first
because it is the linearisation of the same discrete model everything else uses.

A reference of any transcription works (it is evaluated at the samples), but only a
multiple-shooting reference at the controller's sample time satisfies ``x_ref,k+1 = Phi(x_ref,k,
u_ref,k)``; along another the design linearises at points that are not a solution of the sampled
model.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import casadi as ca
import numpy as np
import scipy.linalg as sla

from .._util.blas import single_thread_blas
from .._util.checks import check_weights
from .._util.grid import uniform_grid
from ..errors import NotStabilizableError, RiccatiBlowUpError, ShapeError
from ..models.system import System
from ..trajectory.reference import Reference
from ..trajectory.transcription.multiple_shooting import sample_step_function
from .care import LQRResult, equilibrium_lqr
from .riccati import GainSchedule

log = logging.getLogger(__name__)

DISCRETISATIONS = ("rk4", "expm")
"""How the sample map is linearised (see the module notes)."""


def _sample_jacobians(system: System, substeps: int) -> ca.Function:
    """``(x, u, p, dt) -> (A_d, B_d)``: the Jacobians of ``substeps`` RK4 steps over one sample."""
    step = sample_step_function(system, None, substeps)
    n, m, q = system.n_states, system.n_inputs, int(system.p_sym.numel())
    x, u, p, dt = ca.SX.sym("x", n), ca.SX.sym("u", m), ca.SX.sym("p", q), ca.SX.sym("dt")
    xn = step(x, u, p, dt)
    return ca.Function(f"dlqr_AB_{substeps}", [x, u, p, dt], [ca.jacobian(xn, x), ca.jacobian(xn, u)])


def sampled_linearisation(
    system: System,
    X: np.ndarray,
    U: np.ndarray,
    dt: float,
    *,
    p: np.ndarray | None = None,
    substeps: int = 1,
    discretisation: str = "rk4",
) -> tuple[np.ndarray, np.ndarray]:
    """The discrete-time ``A_k`` (N, n, n) and ``B_k`` (N, n, m) of one sample at the points ``X, U``.

    Raises
    ------
    ShapeError
        An unknown ``discretisation``, a ``dt`` that is not positive or ``substeps`` < 1.
    """
    if discretisation not in DISCRETISATIONS:
        raise ShapeError(f"unknown discretisation {discretisation!r}; valid: {', '.join(DISCRETISATIONS)}")
    if not dt > 0:
        raise ShapeError(f"dt must be positive, got {dt}")
    if int(substeps) != substeps or substeps < 1:
        raise ShapeError(f"substeps must be a whole number >= 1, got {substeps!r}")
    n, m = system.n_states, system.n_inputs
    pv = system.param_values if p is None else np.asarray(p, dtype=float).reshape(-1)
    N = X.shape[0]
    if discretisation == "rk4":
        fun = system.kernel(f"dlqr_AB_{int(substeps)}", lambda: _sample_jacobians(system, int(substeps)))
        A_all, B_all = fun.map(N)(X.T, U.T, pv, dt)
        A = np.asarray(A_all).reshape(n, N, n).transpose(1, 0, 2)  # [A_0 | A_1 | ...]
        B = np.asarray(B_all).reshape(n, N, m).transpose(1, 0, 2)
        return np.ascontiguousarray(A), np.ascontiguousarray(B)
    Ac, Bc = system.linearize_many(X, U, pv)
    A, B = np.empty((N, n, n)), np.empty((N, n, m))
    M = np.zeros((n + m, n + m))
    for k in range(N):
        M[:n, :n], M[:n, n:] = Ac[k], Bc[k]
        E = sla.expm(M * dt)
        A[k], B[k] = E[:n, :n], E[:n, n:]
    return A, B


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The stabilising DARE solution ``S`` and its gain ``K = -(R + B^T S B)^-1 B^T S A`` (``u = K x``).

    Raises
    ------
    NotStabilizableError
        No stabilising solution (the pair is not stabilisable or the weights are degenerate).
    """
    try:
        S = sla.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise NotStabilizableError(
            f"the discrete Riccati equation at the end of the reference has no stabilising solution ({exc}); "
            "the end state must be a stabilisable equilibrium: check Q, R and the reference's end"
        ) from None
    S = 0.5 * (S + S.T)
    K = -np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
    if np.max(np.abs(np.linalg.eigvals(A + B @ K))) >= 1.0:
        raise NotStabilizableError("the discrete LQR at the end of the reference does not stabilise it; check Q, R and the end state")
    return S, K


def discrete_riccati(
    A: np.ndarray, B: np.ndarray, Qd: np.ndarray, Rd: np.ndarray, S: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The backward recursion from ``P_N = S`` over ``A, B`` of ``N + 1`` samples; ``(P, K)`` with
    ``P`` (N+1, n, n) and ``K`` (N+1, m, n), ``K_N`` the gain of ``S`` at the last sample."""
    N1, n, m = A.shape[0], A.shape[1], B.shape[2]
    P = np.empty((N1, n, n))
    K = np.empty((N1, m, n))
    P[-1] = S
    for k in range(N1 - 1, -1, -1):
        Pn = P[k] if k == N1 - 1 else P[k + 1]
        Ak, Bk = A[k], B[k]
        PB = Pn @ Bk
        K[k] = -np.linalg.solve(Rd + Bk.T @ PB, PB.T @ Ak)
        if k < N1 - 1:
            Pk = Qd + Ak.T @ Pn @ (Ak + Bk @ K[k])
            P[k] = 0.5 * (Pk + Pk.T)
    return P, K


def discrete_tvlqr(
    system: System,
    reference: Reference,
    Q: object,
    R: object,
    S: object | None = None,
    *,
    dt: float = 1e-3,
    t_grid: np.ndarray | None = None,
    substeps: int = 1,
    discretisation: str = "rk4",
    p: object | None = None,
) -> GainSchedule:
    """Discrete-time finite-horizon LQR gains along a reference, one per controller sample.

    Parameters
    ----------
    system : System
    reference : Reference
        Evaluated at the samples ``k dt`` (the input right-continuous: a held input's value on the
        period that starts there).
    Q, R : array_like
        The continuous-time weights (as :func:`swingup.lqr.tvlqr`); the recursion uses ``Q dt``, ``R dt``.
    S : array_like (n, n), optional
        ``P_N``; default: the DARE solution at the end of the reference.
    dt : float
        The controller's sample time; the horizon must be a whole number of samples.
    t_grid : ndarray, optional
        Accepted only when it is the uniform grid of ``dt`` (a discrete design is per sample).
    substeps : int
        Runge-Kutta steps per sample of ``discretisation="rk4"`` (as the simulation's ``substeps``).
    discretisation : {"rk4", "expm"}
        See the module notes.
    p : array_like, optional
        Model parameters.

    Returns
    -------
    GainSchedule
        On the sample grid, ``method = "discrete"``; ``terminal`` is the continuous CARE design at
        the end (as for the continuous schedule, for the reports), ``info["dare"]`` the DARE's ``S``,
        ``K`` and closed-loop eigenvalues (``|z| < 1``).

    Examples
    --------
    >>> import numpy as np
    >>> from swingup.models import paper_pendulum
    >>> from swingup.trajectory import SampledReference
    >>> up = SampledReference(np.array([0.0, 1.0]), np.zeros((2, 4)), np.zeros((2, 1)))
    >>> g = discrete_tvlqr(paper_pendulum(), up, np.diag([10, 10, 50, 180]), 1.0)
    >>> bool(np.allclose(g.K[0], g.info["dare"]["K"], rtol=1e-8))   # at an equilibrium P stays at S
    True
    """
    t0 = time.perf_counter()
    n, m = system.n_states, system.n_inputs
    T = float(reference.horizon)
    t_out = uniform_grid(T, dt)
    if t_grid is not None:
        tg = np.asarray(t_grid, dtype=float)
        if tg.shape != t_out.shape or np.max(np.abs(tg - t_out)) > 1e-9 * max(1.0, T):
            raise ShapeError("a discrete design is per controller sample: give dt, not a t_grid other than its grid")
    with single_thread_blas():
        Qa, Ra = check_weights(Q, R, n, m)
        pv = system.param_values if p is None else np.asarray(p, dtype=float).reshape(-1)
        X, U = reference.evaluate(t_out)
        A, B = sampled_linearisation(system, X, U, dt, p=pv, substeps=substeps, discretisation=discretisation)
        Qd, Rd = Qa * dt, Ra * dt
        S_dare, K_dare = dare(A[-1], B[-1], Qd, Rd)
        terminal: LQRResult = equilibrium_lqr(system, X[-1], U[-1], Qa, Ra, pv)
        if S is None:
            Sa = S_dare
        else:
            Sa, _ = check_weights(S, Ra, n, m, q_name="S")
        P, K = discrete_riccati(A, B, Qd, Rd, Sa)
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(K))):
        raise RiccatiBlowUpError(
            "the discrete Riccati recursion blew up (NaN/Inf): the reference may pass through an uncontrollable "
            "region with a large Q/R ratio; reduce Q or increase R"
        )
    info: dict[str, Any] = {
        "dt": float(dt),
        "substeps": int(substeps),
        "discretisation": discretisation,
        "dare": {"S": S_dare, "K": K_dare, "eigenvalues": np.linalg.eigvals(A[-1] + B[-1] @ K_dare)},
    }
    log.debug("discrete TV-LQR: %d samples of %g s (%s)", t_out.size, dt, discretisation)
    return GainSchedule(
        t=t_out,
        K=K,
        P=P,
        x_ref=X,
        u_ref=U,
        Q=Qa,
        R=Ra,
        S=Sa,
        states=system.states,
        inputs=system.inputs,
        terminal=terminal,
        compute_time=time.perf_counter() - t0,
        method="discrete",
        info=info,
    )
