"""Discrete-time TV-LQR: the sampled linearisation, the recursion from the DARE, and the controller
applying one gain per sample."""

from __future__ import annotations

import numpy as np
import pytest

from swingup.errors import NotStabilizableError, ShapeError
from swingup.lqr import discrete_tvlqr, equilibrium_lqr, tvlqr
from swingup.lqr.discrete import dare, sampled_linearisation
from swingup.models import paper_pendulum
from swingup.pipeline import design, get_case
from swingup.simulation.ideal import closed_loop_step_function
from swingup.trajectory import SampledReference, ShootingOptions

Q = np.diag([10.0, 10.0, 50.0, 180.0])


@pytest.fixture(scope="module")
def ms_case():
    return get_case("paper").replace(transcription="multiple_shooting", collocation=ShootingOptions(n_intervals=200))


@pytest.fixture(scope="module")
def designs(ms_case):
    cont = design(ms_case)
    disc = design(ms_case.replace(discrete=True), trajectory=cont.trajectory)
    return cont, disc


def test_the_sampled_jacobians_are_those_of_the_simulation_step(designs) -> None:
    """A_k, B_k against central differences of the closed-loop simulation's own step (feedback off)."""
    d = designs[1]
    sys_ = d.system
    n = sys_.n_states
    step = closed_loop_step_function(sys_)
    k = 700
    x, u = d.gains.x_ref[k], d.gains.u_ref[k]
    A, B = sampled_linearisation(sys_, x[None], u[None], 1e-3)

    def nxt(xv: np.ndarray, uv: np.ndarray) -> np.ndarray:
        out = step(xv, xv, uv, np.zeros(n), sys_.param_values, 1e-3, 0.0, -1e9, 1e9)[0]
        return np.asarray(out).ravel()

    e = 1e-6
    fdA = np.column_stack([(nxt(x + e * v, u) - nxt(x - e * v, u)) / (2 * e) for v in np.eye(n)])
    fdB = ((nxt(x, u + e) - nxt(x, u - e)) / (2 * e))[:, None]
    np.testing.assert_allclose(A[0], fdA, atol=1e-8)
    np.testing.assert_allclose(B[0], fdB, atol=1e-8)
    # at the upright equilibrium the RK4 map and the matrix exponential agree to RK4's error
    Ar, Br = sampled_linearisation(sys_, np.zeros((1, n)), np.zeros((1, 1)), 1e-3)
    Ae, Be = sampled_linearisation(sys_, np.zeros((1, n)), np.zeros((1, 1)), 1e-3, discretisation="expm")
    np.testing.assert_allclose(Ar, Ae, atol=1e-10)
    np.testing.assert_allclose(Br, Be, atol=1e-10)


def test_the_recursion_is_the_optimal_cost_to_go(designs) -> None:
    """On the sampled linear model along the reference, the cost of the designed loop from e_0 is
    e_0^T P_0 e_0 (the defining property of the Riccati recursion; computed here by simulation)."""
    g = designs[1].gains
    A, B = sampled_linearisation(designs[1].system, g.x_ref, g.u_ref, 1e-3)
    e = np.array([0.05, -0.2, 0.02, 0.1])
    e0, cost = e.copy(), 0.0
    dt = 1e-3
    for k in range(g.t.size - 1):
        du = g.K[k] @ e
        cost += dt * (e @ g.Q @ e + du @ g.R @ du)
        e = A[k] @ e + B[k] @ du
    cost += e @ g.S @ e
    assert cost == pytest.approx(e0 @ g.P[0] @ e0, rel=1e-9)


def test_the_terminal_gain_is_the_dare_and_tends_to_the_care() -> None:
    sys_ = paper_pendulum()
    up = SampledReference(np.array([0.0, 0.5]), np.zeros((2, 4)), np.zeros((2, 1)))
    care = equilibrium_lqr(sys_, np.zeros(4), np.zeros(1), Q, np.eye(1))
    gaps = []
    for dt in (1e-3, 1e-4):
        g = discrete_tvlqr(sys_, up, Q, 1.0, dt=dt)
        S, K = g.info["dare"]["S"], g.info["dare"]["K"]
        A, B = sampled_linearisation(sys_, np.zeros((1, 4)), np.zeros((1, 1)), dt)
        Qd, Rd = Q * dt, np.eye(1) * dt
        res = A[0].T @ S @ A[0] - S - A[0].T @ S @ B[0] @ np.linalg.solve(Rd + B[0].T @ S @ B[0], B[0].T @ S @ A[0]) + Qd
        assert np.max(np.abs(res)) < 1e-9 * np.max(np.abs(S))
        assert np.all(np.abs(g.info["dare"]["eigenvalues"]) < 1.0)
        np.testing.assert_allclose(g.K, np.broadcast_to(K, g.K.shape), rtol=1e-9)  # P stays at S
        gaps.append(np.max(np.abs(K - care.K)) / np.max(np.abs(care.K)))
    assert gaps[1] < gaps[0] / 5  # O(dt)


def test_the_controller_applies_one_gain_per_sample(designs) -> None:
    """From a perturbed start, the command at every sample is u_ref,k + K_k (x_k - x_ref,k)."""
    d = designs[1]
    x0 = d.trajectory.problem.x0 + np.array([0.02, 0.0, 0.0, 0.0])
    run = d.simulate(x0=x0)
    g = d.gains
    N = g.t.size - 1
    err = run.x[:N] - g.x_ref[:N]
    expected = g.u_ref[:N, 0] + np.einsum("kj,kj->k", g.K[:N, 0, :], err)
    np.testing.assert_allclose(run.u[:N, 0], expected, rtol=0, atol=1e-9)
    assert run.success


def test_discrete_and_continuous_designs_both_swing_up(designs) -> None:
    cont, disc = designs
    assert disc.gains.method == "discrete" and cont.gains.method == "rk4"
    assert disc.gains.t.size == cont.gains.t.size == 2001
    rel = np.max(np.abs(disc.gains.K - cont.gains.K)) / np.max(np.abs(cont.gains.K))
    assert 1e-4 < rel < 0.1  # close (O(dt)), not the same design
    for d in designs:
        assert d.simulate().success


def test_bad_discrete_input_is_refused() -> None:
    sys_ = paper_pendulum()
    up = SampledReference(np.array([0.0, 0.5]), np.zeros((2, 4)), np.zeros((2, 1)))
    with pytest.raises(ShapeError, match=r"unknown discretisation 'zoh'; valid: rk4, expm"):
        tvlqr(sys_, up, Q, 1.0, discrete=True, discretisation="zoh")
    with pytest.raises(ShapeError, match=r"a discrete design is per controller sample"):
        tvlqr(sys_, up, Q, 1.0, discrete=True, t_grid=np.array([0.0, 0.1, 0.5]))
    with pytest.raises(NotStabilizableError, match=r"no stabilising solution|does not stabilise"):
        dare(np.eye(2) * 1.1, np.zeros((2, 1)), np.eye(2), np.eye(1))
