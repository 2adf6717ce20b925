"""Infinite-horizon LQR from the continuous algebraic Riccati equation (MATLAB's ``care``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .._util.checks import as_matrix, as_vector, check_weights
from ..errors import NotStabilizableError, ShapeError, WeightError
from ..models.system import System


@dataclass(frozen=True, eq=False)
class LQRResult:
    """An infinite-horizon LQR design.

    Attributes
    ----------
    K : ndarray, shape (m, n)
        Gain with the paper's sign, ``u = K x`` (``K = -R^-1 B^T S``).
    S : ndarray, shape (n, n)
        Stabilising solution of ``A^T S + S A - S B R^-1 B^T S + Q = 0``.
    eigenvalues : ndarray, shape (n,)
        Eigenvalues of the closed loop ``A + B K``.
    A, B, Q, R : ndarray
        The data of the design.
    """

    K: np.ndarray
    S: np.ndarray
    eigenvalues: np.ndarray
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray

    @property
    def residual(self) -> float:
        """Relative residual of the algebraic Riccati equation."""
        A, B, Q, R, S = self.A, self.B, self.Q, self.R, self.S
        res = A.T @ S + S @ A - S @ B @ np.linalg.solve(R, B.T @ S) + Q
        return float(np.linalg.norm(res)) / max(1.0, float(np.linalg.norm(Q)), float(np.linalg.norm(A.T @ S)))


def is_stabilizable(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> bool:
    """PBH test: ``rank [A - lambda I, B] = n`` for every eigenvalue with ``Re(lambda) >= 0``.

    The columns of ``B`` are normalised first (scaling an input does not change which modes it
    reaches), so that one very large column does not hide the others from the rank test.
    """
    n = A.shape[0]
    norms = np.linalg.norm(B, axis=0)
    B = B[:, norms > 0] / norms[norms > 0]
    scale = max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(B, 2)) if B.size else 0.0)
    for lam in np.linalg.eigvals(A):
        if lam.real >= -tol * scale:
            M = np.hstack([A - lam * np.eye(n), B.astype(complex)])
            sv = np.linalg.svd(M, compute_uv=False)
            if sv[-1] <= tol * scale * 10:
                return False
    return True


def lqr(A: object, B: object, Q: object, R: object) -> LQRResult:
    """Infinite-horizon LQR of ``xdot = A x + B u`` with cost ``int x^T Q x + u^T R u dt``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    Q : array_like, shape (n, n) or (n,)
        Symmetric positive semi-definite (a vector is taken as the diagonal).
    R : array_like, shape (m, m), (m,) or scalar
        Symmetric positive definite.

    Returns
    -------
    LQRResult

    Raises
    ------
    WeightError
        ``Q`` not symmetric PSD or ``R`` not PD; or weights so large or badly scaled that the equation
        cannot be solved in double precision (residual above :data:`RESIDUAL_TOL`).
    NotStabilizableError
        ``(A, B)`` not stabilisable or ``(A, Q)`` not detectable (no stabilising solution).

    Notes
    -----
    The equation is solved from the ordered real Schur form of the Hamiltonian with one Newton step
    (Laub's method, refined); when that result's residual is above :data:`FAST_RESIDUAL_TOL` (badly
    scaled data), SciPy's balanced ``solve_continuous_are`` solves it instead.

    Examples
    --------
    >>> res = lqr([[0.0]], [[1.0]], [[4.0]], [[1.0]])   # scalar: S = sqrt(Q R)
    >>> round(float(res.S[0, 0]), 12), round(float(res.K[0, 0]), 12)
    (2.0, -2.0)
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ShapeError(f"A must be square, got shape {A.shape}")
    n = A.shape[0]
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(n, -1)
    if B.ndim != 2 or B.shape[0] != n:
        raise ShapeError(f"B must have shape ({n}, m), got {B.shape}")
    m = B.shape[1]
    A = as_matrix(A, (n, n), "A")
    B = as_matrix(B, (n, m), "B")
    Qa, Ra = check_weights(Q, R, n, m)
    return _lqr(A, B, Qa, Ra)


def _lqr(A: np.ndarray, B: np.ndarray, Qa: np.ndarray, Ra: np.ndarray) -> LQRResult:
    """:func:`lqr` of finite ``A`` (n, n), ``B`` (n, m) and weights checked by :func:`check_weights`."""
    if not is_stabilizable(A, B):
        raise NotStabilizableError(
            "the pair (A, B) is not stabilisable: an unstable or marginal mode cannot be moved by the input; "
            "check the linearisation point and the input matrix"
        )
    # detectability of (A, Q^(1/2)): PBH on the dual. With Q definite its columns, normalised, are
    # orthonormal, so every [A^T - lambda I, Q^(1/2)] has singular values of at least 1, above the
    # test's threshold while ||A|| < 1e8: it passes, and is skipped
    w, V = np.linalg.eigh(Qa)
    Ch = (V * np.sqrt(np.clip(w, 0.0, None))).T
    if not (np.all(w > 0.0) and float(np.linalg.norm(A)) < 1e8) and not is_stabilizable(A.T, Ch.T):
        raise NotStabilizableError(
            "the pair (A, Q) is not detectable: an unstable or marginal mode has no weight in Q, so no "
            "stabilising LQR solution exists; give that state (or a combination) a positive weight"
        )
    # (A, B) stabilisable and (A, Q) detectable: a stabilising solution exists, and a failure from here
    # on is one of double precision, from data (in practice: weights) that are too badly scaled
    S = _care_schur(A, B, Qa, Ra)
    fast = S is not None  # its residual is below FAST_RESIDUAL_TOL
    if S is None:
        try:
            with np.errstate(all="ignore"):
                S = sla.solve_continuous_are(A, B, Qa, Ra)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise _badly_scaled(A, B, Qa, Ra, f"the solver failed: {str(exc).rstrip('.')}") from exc
        S = 0.5 * (S + S.T)
    if not np.all(np.isfinite(S)):
        raise _badly_scaled(A, B, Qa, Ra, "its solution contains NaN or Inf")
    K = -np.linalg.solve(Ra, B.T @ S)
    eig = np.linalg.eigvals(A + B @ K)
    result = LQRResult(K=K, S=S, eigenvalues=eig, A=A, B=B, Q=Qa, R=Ra)
    if np.max(eig.real) >= 0:
        raise _badly_scaled(A, B, Qa, Ra, f"its solution leaves a closed-loop eigenvalue with real part {np.max(eig.real):.3g}")
    if not fast and not result.residual <= RESIDUAL_TOL:
        raise _badly_scaled(A, B, Qa, Ra, f"its solution has a relative residual of {result.residual:.1e}")
    return result


FAST_RESIDUAL_TOL = 1e-13
"""The relative residual (:attr:`LQRResult.residual`) below which :func:`lqr` keeps the solution of
the Hamiltonian's ordered Schur form (:func:`_care_schur`); above it, SciPy's balanced solver runs."""


def _care_schur(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray | None:
    """The stabilising solution from the ordered real Schur form of the Hamiltonian, or ``None``.

    ``H = [[A, -B R^-1 B^T], [-Q, -A^T]]`` has ``n`` eigenvalues in the open left half plane when a
    stabilising solution exists; with the Schur vectors of that invariant subspace ``[U1; U2]``,
    ``S = U2 U1^-1`` (Laub's method), then refined by one Newton (Kleinman) step, a Lyapunov
    equation of the closed loop. It is the method of SciPy's ``solve_continuous_are`` without its
    balancing and its generalised (QZ) form, which cost most of its time for a few states; the
    Newton step restores the accuracy they give (relative residual 1e-15 on the presets, against
    1e-13 to 1e-10 without it). The result is kept only when its residual is below
    :data:`FAST_RESIDUAL_TOL` (``None`` otherwise: the caller runs SciPy's).
    """
    n = A.shape[0]
    try:
        G = B @ np.linalg.solve(R, B.T)
        H = np.block([[A, -G], [-Q, -A.T]])
        with np.errstate(all="ignore"):
            _, Z, sdim = sla.schur(H, output="real", sort="lhp", check_finite=False)
            if sdim != n:
                return None
            U1, U2 = Z[:n, :n], Z[n:, :n]
            S = np.linalg.solve(U1.T, U2.T).T
            S = 0.5 * (S + S.T)
            # one Newton (Kleinman) step: (A - G S)^T X + X (A - G S) = -residual(S), S + X
            X = sla.solve_continuous_lyapunov((A - G @ S).T, -(A.T @ S + S @ A - S @ G @ S + Q))
            S = S + 0.5 * (X + X.T)
            if not np.all(np.isfinite(S)):
                return None
            res = A.T @ S + S @ A - S @ G @ S + Q
            scale = max(1.0, float(np.linalg.norm(Q)), float(np.linalg.norm(A.T @ S)))
            ok = float(np.linalg.norm(res)) / scale <= FAST_RESIDUAL_TOL
    except (np.linalg.LinAlgError, ValueError):
        return None
    return S if ok else None


RESIDUAL_TOL = 1e-6
"""The largest relative residual of the algebraic Riccati equation (:attr:`LQRResult.residual`) that
:func:`lqr` accepts; well-scaled weights give 1e-12 or less."""


def _badly_scaled(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, what: str) -> WeightError:
    """The error for a Riccati equation that has a stabilising solution but cannot be solved accurately."""
    q = np.abs(np.linalg.eigvalsh(Q))
    r = np.abs(np.linalg.eigvalsh(R))
    q_pos = q[q > 0]
    return WeightError(
        "the weights are too large or too badly scaled for the algebraic Riccati equation in double precision "
        f"({what}; Q from {q_pos.min() if q_pos.size else 0.0:.3g} to {q.max():.3g}, R from {r.min():.3g} to {r.max():.3g}, "
        f"|A| = {np.linalg.norm(A, 2):.3g}, |B| = {np.linalg.norm(B, 2):.3g}): bring Q and R to moderate values "
        "(the gain depends only on their ratio, so divide both by the same factor) and keep the entries of each "
        "within about 1e8 of one another"
    )


def equilibrium_lqr(system: System, x_eq: object, u_eq: object, Q: object, R: object, p: object | None = None) -> LQRResult:
    """LQR of ``system`` linearised at ``(x_eq, u_eq)`` (the paper's ``care(A0, B0, Q, R)``).

    Raises
    ------
    ShapeError
        If ``(x_eq, u_eq)`` is not an equilibrium (``|f| > 1e-8``).
    """
    A, B = _linearised_at_equilibrium(system, x_eq, u_eq, p)
    return lqr(A, B, Q, R)


def _linearised_at_equilibrium(system: System, x_eq: object, u_eq: object, p: object | None) -> tuple[np.ndarray, np.ndarray]:
    """``A, B`` of ``system`` at ``(x_eq, u_eq)``, which must be an equilibrium (see :func:`equilibrium_lqr`)."""
    x_eq = as_vector(x_eq, system.n_states, "x_eq")
    u_eq = as_vector(u_eq, system.n_inputs, "u_eq")
    fx = system.f(x_eq, u_eq, p)
    if np.max(np.abs(fx)) > 1e-8:
        raise ShapeError(f"(x_eq, u_eq) is not an equilibrium: f = {fx}; use an end state at rest")
    return system.linearize(x_eq, u_eq, p)


def _equilibrium_lqr(system: System, x_eq: object, u_eq: object, Qa: np.ndarray, Ra: np.ndarray, p: object | None) -> LQRResult:
    """:func:`equilibrium_lqr` with weights already checked by :func:`check_weights` (not again)."""
    A, B = _linearised_at_equilibrium(system, x_eq, u_eq, p)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        return lqr(A, B, Qa, Ra)  # its message
    return _lqr(A, B, Qa, Ra)
