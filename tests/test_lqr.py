"""Infinite-horizon LQR (CARE): closed forms, scipy, the Hamiltonian stable subspace, error paths."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from swingup.errors import NotStabilizableError, NumericalError, ShapeError, WeightError
from swingup.lqr import equilibrium_lqr, lqr
from swingup.lqr.care import _care_schur, is_stabilizable
from swingup.models import paper_pendulum

PAPER_Q = np.diag([10.0, 10.0, 50.0, 180.0])


def _hamiltonian_care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Stabilising CARE solution from the stable eigenvectors of the Hamiltonian (independent method).

    ``H = [[A, -B R^-1 B^T], [-Q, -A^T]]``; with ``[U1; U2]`` spanning its stable invariant subspace,
    ``S = U2 U1^-1``, and the closed-loop eigenvalues are the stable eigenvalues of ``H``.
    """
    n = A.shape[0]
    H = np.block([[A, -B @ np.linalg.solve(R, B.T)], [-Q, -A.T]])
    w, V = np.linalg.eig(H)
    stable = np.argsort(w.real)[:n]
    U1, U2 = V[:n, stable], V[n:, stable]
    S = np.real(U2 @ np.linalg.inv(U1))
    return 0.5 * (S + S.T), w[stable]


def _pbh_margin(A: np.ndarray, B: np.ndarray) -> float:
    """Smallest singular value of ``[A - lambda I, B]`` over the eigenvalues: distance to uncontrollability."""
    n = A.shape[0]
    return min(
        float(np.linalg.svd(np.hstack([A - lam * np.eye(n), B.astype(complex)]), compute_uv=False)[-1])
        for lam in np.linalg.eigvals(A)
    )


def _same_spectrum(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    a, b = list(np.asarray(a)), list(np.asarray(b))
    for z in a:
        d = [abs(z - y) for y in b]
        j = int(np.argmin(d))
        if d[j] > tol * max(1.0, abs(z)):
            return False
        b.pop(j)
    return not b


# ---------------------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize(
    ("a", "b", "q", "r"), [(0.0, 1.0, 4.0, 1.0), (0.0, 1.0, 3.0, 0.2), (1.5, 0.7, 2.0, 0.5), (-2.0, 3.0, 0.3, 4.0)]
)
def test_scalar_care_closed_form(a: float, b: float, q: float, r: float) -> None:
    res = lqr([[a]], [[b]], [[q]], [[r]])
    # 2 a s - b^2 s^2 / r + q = 0, positive root
    s = r * (a + np.sqrt(a**2 + b**2 * q / r)) / b**2
    assert res.S[0, 0] == pytest.approx(s, rel=1e-12)
    assert res.K[0, 0] == pytest.approx(-b * s / r, rel=1e-12)
    assert res.eigenvalues[0].real == pytest.approx(-np.sqrt(a**2 + b**2 * q / r), rel=1e-12)
    if a == 0.0 and b == 1.0:
        assert res.S[0, 0] == pytest.approx(np.sqrt(q * r), rel=1e-12)  # S = sqrt(Q R)
        assert res.K[0, 0] == pytest.approx(-np.sqrt(q / r), rel=1e-12)
    assert res.residual < 1e-13


@pytest.mark.parametrize(("q1", "q2", "r"), [(1.0, 1.0, 1.0), (10.0, 0.0, 0.1), (0.5, 3.0, 2.0)])
def test_double_integrator_care_closed_form(q1: float, q2: float, r: float) -> None:
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    res = lqr(A, B, [q1, q2], r)  # vector Q is the diagonal, scalar R
    s2 = np.sqrt(q1 * r)
    s3 = np.sqrt(r * (q2 + 2 * s2))
    s1 = s2 * s3 / r
    np.testing.assert_allclose(res.S, [[s1, s2], [s2, s3]], rtol=1e-12)
    np.testing.assert_allclose(res.K, [[-s2 / r, -s3 / r]], rtol=1e-12)
    # closed loop lambda^2 + (s3/r) lambda + s2/r = 0
    np.testing.assert_allclose(np.sort(np.poly(res.eigenvalues).real), np.sort([1.0, s3 / r, s2 / r]), rtol=1e-12)


def test_uncontrollable_but_stable_mode_closed_form() -> None:
    # x1' = -x1 (no input), x2' = x2 + u; Q = I, R = 1: S = diag(1/2, 1 + sqrt 2)
    res = lqr(np.diag([-1.0, 1.0]), [[0.0], [1.0]], np.eye(2), 1.0)
    np.testing.assert_allclose(res.S, np.diag([0.5, 1.0 + np.sqrt(2.0)]), rtol=1e-12, atol=1e-12)
    assert is_stabilizable(np.diag([-1.0, 1.0]), np.array([[0.0], [1.0]]))


# ---------------------------------------------------------------------------------------- random systems
@settings(max_examples=30, deadline=None, derandomize=True)
@given(n=st.integers(1, 5), m=st.integers(1, 3), seed=st.integers(0, 2**31 - 1))
def test_care_random_systems_against_scipy_and_hamiltonian(n: int, m: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, m))
    C = rng.normal(size=(n, n))
    Q = C.T @ C + 0.1 * np.eye(n)
    D = rng.normal(size=(m, m))
    R = D @ D.T + 0.5 * np.eye(m)
    # keep away from nearly uncontrollable pairs, where every method loses digits with the conditioning
    assume(_pbh_margin(A, B) > 0.05)
    res = lqr(A, B, Q, R)
    S_scipy = sla.solve_continuous_are(A, B, Q, R)
    S_ham, lam_ham = _hamiltonian_care(A, B, Q, R)
    scale = np.linalg.norm(S_scipy)
    assert np.linalg.norm(res.S - S_scipy) <= 1e-10 * scale
    assert np.linalg.norm(res.S - S_ham) <= 1e-7 * scale
    np.testing.assert_allclose(res.K, -np.linalg.solve(R, B.T @ res.S), rtol=1e-12, atol=1e-12 * scale)
    assert res.residual < 1e-9
    assert np.all(res.eigenvalues.real < 0)
    assert _same_spectrum(res.eigenvalues, lam_ham, 1e-6)
    # the cost-to-go identity: S solves the closed-loop Lyapunov equation with Q + K^T R K
    Acl = A + B @ res.K
    S_lyap = sla.solve_continuous_lyapunov(Acl.T, -(Q + res.K.T @ R @ res.K))
    assert np.linalg.norm(res.S - S_lyap) <= 1e-7 * scale
    np.testing.assert_allclose(res.S, res.S.T, rtol=0, atol=1e-14 * scale)
    assert np.min(np.linalg.eigvalsh(res.S)) > 0


def test_multi_input_care() -> None:
    rng = np.random.default_rng(11)
    A = rng.normal(size=(4, 4)) + np.diag([1.0, 0.5, 0.0, -0.5])
    B = rng.normal(size=(4, 2))
    Q = np.diag([1.0, 2.0, 3.0, 4.0])
    R = np.array([[2.0, 0.3], [0.3, 1.0]])
    res = lqr(A, B, Q, R)
    assert res.K.shape == (2, 4) and res.S.shape == (4, 4) and res.eigenvalues.shape == (4,)
    S_ham, lam_ham = _hamiltonian_care(A, B, Q, R)
    np.testing.assert_allclose(res.S, S_ham, rtol=1e-9, atol=1e-9 * np.linalg.norm(S_ham))
    np.testing.assert_allclose(res.S, sla.solve_continuous_are(A, B, Q, R), rtol=1e-11)
    assert _same_spectrum(res.eigenvalues, lam_ham, 1e-8)
    assert res.residual < 1e-12


def test_paper_upright_care() -> None:
    sys1 = paper_pendulum()
    res = equilibrium_lqr(sys1, np.zeros(4), [0.0], PAPER_Q, 1.0)
    A, B = sys1.linearize(np.zeros(4), [0.0])
    S_ham, lam_ham = _hamiltonian_care(A, B, PAPER_Q, np.eye(1))
    np.testing.assert_allclose(res.S, S_ham, rtol=1e-9)
    assert _same_spectrum(res.eigenvalues, lam_ham, 1e-8)
    assert np.all(res.eigenvalues.real < 0)
    assert res.residual < 1e-12
    np.testing.assert_allclose(res.A, A)
    np.testing.assert_allclose(res.B, B)


# ---------------------------------------------------------------------------------------- error paths
def test_unstabilisable_pair_is_rejected() -> None:
    # unstable mode x1' = x1 that the input cannot reach
    A = np.diag([1.0, -1.0])
    B = np.array([[0.0], [1.0]])
    assert not is_stabilizable(A, B)
    with pytest.raises(NotStabilizableError, match=r"pair \(A, B\) is not stabilisable"):
        lqr(A, B, np.eye(2), 1.0)
    # a marginal (integrator) mode without input is not stabilisable either
    with pytest.raises(NotStabilizableError, match="not stabilisable"):
        lqr(np.diag([0.0, -1.0]), B, np.eye(2), 1.0)


def test_non_detectable_weight_is_rejected() -> None:
    # the unstable mode x1 has no weight in Q
    A = np.diag([1.0, -1.0])
    B = np.array([[1.0], [1.0]])
    with pytest.raises(NotStabilizableError, match=r"pair \(A, Q\) is not detectable"):
        lqr(A, B, np.diag([0.0, 1.0]), 1.0)
    # double integrator with Q = 0: both marginal modes are undetectable
    with pytest.raises(NotStabilizableError, match="not detectable"):
        lqr([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], np.zeros((2, 2)), 1.0)


def test_a_huge_weight_is_too_large_not_undetectable() -> None:
    """Scaling a weight does not change which modes it observes: one huge entry of Q leaves (A, Q)
    detectable, and the failure is that of double precision, which the message says."""
    A, B = paper_pendulum().linearize(np.zeros(4), [0.0])
    assert is_stabilizable(A.T, np.diag([1e150, 3.0, 7.0, 13.0]))  # Q^(1/2) of diag(1e300, 10, 50, 180)
    for Q in (np.diag([1e300, 10.0, 50.0, 180.0]), np.diag([10.0, 10.0, 50.0, 1e300]), 1e300 * np.eye(4)):
        with pytest.raises(WeightError, match=r"the weights are too large or too badly scaled for the algebraic Riccati equation"):
            lqr(A, B, Q, 1.0)
    with pytest.raises(WeightError, match=r"Q from 10 to 1e\+300, R from 1 to 1, .*divide both by the same factor"):
        lqr(A, B, np.diag([1e300, 10.0, 50.0, 180.0]), 1.0)


def test_an_inaccurate_solution_is_not_returned() -> None:
    """A tiny R makes the equation too badly conditioned to solve accurately: refused, not returned
    (it came back with a residual of 2.5e-2); the advice holds: the gain depends only on Q / R."""
    A, B = paper_pendulum().linearize(np.zeros(4), [0.0])
    with pytest.raises(WeightError, match=r"relative residual of .*R from 1e-14 to 1e-14"):
        lqr(A, B, PAPER_Q, 1e-14)
    np.testing.assert_allclose(lqr(A, B, PAPER_Q, 1.0).K, lqr(A, B, 1e6 * PAPER_Q, 1e6).K, rtol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"A": np.zeros((2, 3))}, ShapeError, r"A must be square, got shape \(2, 3\)"),
        ({"B": np.zeros((3, 1))}, ShapeError, r"B must have shape \(2, m\)"),
        ({"Q": np.eye(3)}, ShapeError, r"Q must have shape \(2, 2\)"),
        ({"R": np.eye(2)}, ShapeError, r"R must have shape \(1, 1\)"),
        ({"Q": [[1.0, 0.5], [0.0, 1.0]]}, WeightError, "Q must be symmetric"),
        ({"Q": np.diag([1.0, -1.0])}, WeightError, "Q must be positive semi-definite; its smallest eigenvalue is -1"),
        ({"R": 0.0}, WeightError, "R must be positive definite"),
        ({"R": -1.0}, WeightError, "R must be positive definite"),
        ({"A": [[np.nan, 1.0], [0.0, 0.0]]}, NumericalError, "A contains NaN"),
        ({"Q": [[np.nan, 0.0], [0.0, 1.0]]}, NumericalError, "Q contains NaN"),
    ],
)
def test_bad_lqr_inputs(kwargs: dict, error: type, match: str) -> None:
    data = {"A": [[0.0, 1.0], [0.0, 0.0]], "B": [[0.0], [1.0]], "Q": np.eye(2), "R": 1.0}
    data.update(kwargs)
    with pytest.raises(error, match=match):
        lqr(data["A"], data["B"], data["Q"], data["R"])


def test_bad_multi_input_weight() -> None:
    A, B = np.zeros((2, 2)), np.eye(2)
    with pytest.raises(WeightError, match="R must be symmetric"):
        lqr(A, B, np.eye(2), [[1.0, 0.5], [0.0, 1.0]])
    with pytest.raises(WeightError, match="R must be positive definite"):
        lqr(A, B, np.eye(2), np.diag([1.0, 0.0]))


def test_equilibrium_lqr_needs_an_equilibrium() -> None:
    sys1 = paper_pendulum()
    with pytest.raises(ShapeError, match=r"\(x_eq, u_eq\) is not an equilibrium"):
        equilibrium_lqr(sys1, [0.3, 0.0, 0.0, 0.0], [0.0], PAPER_Q, 1.0)
    with pytest.raises(ShapeError, match=r"x_eq must have shape \(4,\)"):
        equilibrium_lqr(sys1, [0.0, 0.0, 0.0], [0.0], PAPER_Q, 1.0)
    with pytest.raises(ShapeError, match=r"Q must have shape \(4, 4\)"):
        equilibrium_lqr(sys1, np.zeros(4), [0.0], np.eye(3), 1.0)


# ------------------------------------------------------------------------- the fast Hamiltonian-Schur path
def test_fast_care_agrees_with_scipy_on_the_presets(paper_design, double_design, triple_design) -> None:
    """The ordered Schur form of the Hamiltonian with one Newton step (what ``lqr`` solves first)
    against SciPy's balanced generalised solver, at the upright end of each preset's swing-up."""
    for d in (paper_design, double_design, triple_design):
        T = float(d.reference.horizon)
        X, U = d.reference.evaluate(np.array([T]))
        A, B = d.system.linearize(X[0], U[0])
        Q, R = np.asarray(d.case.Q, dtype=float), np.atleast_2d(d.case.R)
        S = _care_schur(A, B, Q, R)
        assert S is not None, d.system.name
        S_ref = sla.solve_continuous_are(A, B, Q, R)
        assert np.linalg.norm(S - S_ref) <= 1e-12 * np.linalg.norm(S_ref), d.system.name
        np.testing.assert_array_equal(S, S.T)
        np.testing.assert_array_equal(lqr(A, B, Q, R).S, S)  # lqr returns it


def test_fast_care_random_stabilisable_systems_against_scipy() -> None:
    """Random systems of 1 to 12 states and 1 to 3 inputs away from uncontrollability: where the fast
    path keeps its result (its residual below FAST_RESIDUAL_TOL) it agrees with SciPy to 1e-12; where
    it does not, ``lqr`` returns SciPy's solution itself."""
    kept = 0
    for seed in range(60):
        rng = np.random.default_rng(seed)
        n, m = 1 + seed % 12, 1 + seed % 3
        A, B = rng.normal(size=(n, n)), rng.normal(size=(n, m))
        C, D = rng.normal(size=(n, n)), rng.normal(size=(m, m))
        Q, R = C.T @ C + 0.1 * np.eye(n), D @ D.T + 0.5 * np.eye(m)
        if _pbh_margin(A, B) <= 0.05:
            continue
        S_ref = sla.solve_continuous_are(A, B, Q, R)
        S = _care_schur(A, B, Q, R)
        if S is None:
            np.testing.assert_array_equal(lqr(A, B, Q, R).S, 0.5 * (S_ref + S_ref.T))
            continue
        kept += 1
        assert np.linalg.norm(S - S_ref) <= 1e-12 * np.linalg.norm(S_ref), (seed, n, m)
    assert kept >= 45  # 53 of the 57 systems tried (4 fall back)


def test_badly_scaled_weights_fall_back_to_scipy() -> None:
    """Weights 1e6 times too large with a tiny R: the fast path's residual is above its bound, so
    ``lqr`` solves with SciPy's balanced solver, bit for bit its (symmetrised) solution."""
    A, B = paper_pendulum().linearize(np.zeros(4), [0.0])
    Q, R = 1e6 * PAPER_Q, np.array([[1e-6]])
    assert _care_schur(A, B, Q, R) is None
    S_ref = sla.solve_continuous_are(A, B, Q, R)
    np.testing.assert_array_equal(lqr(A, B, Q, R).S, 0.5 * (S_ref + S_ref.T))


def test_a_definite_q_makes_every_pair_detectable_as_the_pbh_test_says() -> None:
    """``lqr`` skips the detectability test when ``Q`` is definite (and ``||A|| < 1e8``): the PBH test
    on the dual passes then for any ``A``, unstable, with marginal or repeated modes, and for ``Q``
    as badly conditioned as 1e-14 (its columns are normalised)."""
    from swingup.lqr.care import is_stabilizable

    rng = np.random.default_rng(11)
    for n in (1, 2, 4, 8, 12):
        for _ in range(40):
            A = rng.normal(size=(n, n)) * rng.uniform(0.01, 1e3)
            if rng.uniform() < 0.3:
                A = np.diag(np.repeat(rng.normal(size=1), n))  # one repeated mode
            U, _ = np.linalg.qr(rng.normal(size=(n, n)))
            Q = U @ np.diag(10.0 ** rng.uniform(-14, 2, size=n)) @ U.T
            Q = 0.5 * (Q + Q.T)
            w, V = np.linalg.eigh(Q)
            if not np.all(w > 0):
                continue
            Ch = (V * np.sqrt(w)).T
            assert is_stabilizable(A.T, Ch.T)
