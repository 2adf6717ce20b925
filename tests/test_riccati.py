"""Finite-horizon TV-LQR: closed forms, the Hamiltonian matrix exponential, convergence to CARE, RK4 order."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp

from swingup.errors import NotStabilizableError, ShapeError, WeightError
from swingup.lqr import equilibrium_lqr, tvlqr
from swingup.lqr.riccati import riccati_rhs
from swingup.models import System, paper_pendulum
from swingup.trajectory import SampledReference

PAPER_Q = np.diag([10.0, 10.0, 50.0, 180.0])
METHODS = ("rk4", "scipy")


def _rest_reference(n: int, m: int, T: float) -> SampledReference:
    return SampledReference(np.array([0.0, T]), np.zeros((2, n)), np.zeros((2, m)))


def _linear_system(A: np.ndarray, B: np.ndarray) -> System:
    A_dm, B_dm = ca.DM(A), ca.DM(B)
    n, m = B.shape
    return System.from_callable(
        lambda x, u, p: ca.mtimes(A_dm, x) + ca.mtimes(B_dm, u),
        states=[f"x{i}" for i in range(n)],
        inputs=[f"u{j}" for j in range(m)],
        name="lti",
    )


def _hamiltonian_P(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray, T: float) -> np.ndarray:
    """``P(t) = Y X^-1`` with ``[X; Y](t) = expm(H (t - T)) [I; S]``, ``H = [[A, -B R^-1 B^T], [-Q, -A^T]]``.

    (``d/dt [X; Y] = H [X; Y]`` makes ``Y X^-1`` satisfy ``-P' = A^T P + P A - P B R^-1 B^T P + Q``.)
    """
    n = A.shape[0]
    H = np.block([[A, -B @ np.linalg.solve(R, B.T)], [-Q, -A.T]])
    out = np.zeros((t.size, n, n))
    IS = np.vstack([np.eye(n), S])
    for k, tk in enumerate(t):
        XY = sla.expm(H * (tk - T)) @ IS
        out[k] = np.linalg.solve(XY[:n].T, XY[n:].T).T  # Y X^-1
    return 0.5 * (out + out.transpose(0, 2, 1))


def _scalar_closed_form(a: float, b: float, q: float, r: float, s: float, tau: np.ndarray) -> np.ndarray:
    """``dp/dtau = 2 a p - (b^2/r) p^2 + q``, ``p(0) = s`` (``tau = T - t``).

    With ``beta = b^2/r`` and ``gamma = sqrt(a^2 + beta q)``: ``p = (a + gamma tanh(gamma tau + theta)) / beta``
    when ``|beta s - a| < gamma``, and ``coth`` in place of ``tanh`` when ``|beta s - a| > gamma``.
    """
    beta = b**2 / r
    gamma = np.sqrt(a**2 + beta * q)
    z = (beta * s - a) / gamma
    if abs(z) < 1:
        return (a + gamma * np.tanh(gamma * tau + np.arctanh(z))) / beta
    theta = 0.5 * np.log((z + 1) / (z - 1))  # arccoth
    return (a + gamma / np.tanh(gamma * tau + theta)) / beta


@pytest.fixture(scope="module")
def paper_reference_solution(paper_trajectory):
    """The paper's TV-LQR along the dense reference by DOP853 at rtol 1e-11 (the accuracy reference)."""
    return tvlqr(paper_pendulum(), paper_trajectory.reference, PAPER_Q, 1.0, method="scipy")


# ---------------------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(
    ("a", "b", "q", "r", "s_over_care"),
    [
        (0.7, 1.3, 2.0, 0.5, 0.0),  # tanh branch, from below
        (0.7, 1.3, 2.0, 0.5, 0.5),  # tanh branch
        (0.7, 1.3, 2.0, 0.5, 4.0),  # coth branch, from above
        (-1.0, 0.8, 1.0, 2.0, 3.0),  # stable plant, coth branch
    ],
)
def test_scalar_finite_horizon_closed_form(method: str, a: float, b: float, q: float, r: float, s_over_care: float) -> None:
    T = 1.5
    sys_ = System.from_callable(
        lambda x, u, p: [p["a"] * x[0] + p["b"] * u[0]], states=["x"], inputs=["u"], params={"a": a, "b": b}
    )
    p_care = r * (a + np.sqrt(a**2 + b**2 * q / r)) / b**2
    s = s_over_care * p_care
    g = tvlqr(sys_, _rest_reference(1, 1, T), [[q]], [[r]], S=[[s]], method=method)
    p_ref = _scalar_closed_form(a, b, q, r, s, T - g.t)
    assert g.t.size == 1501 and g.P.shape == (1501, 1, 1) and g.K.shape == (1501, 1, 1)
    np.testing.assert_allclose(g.P[:, 0, 0], p_ref, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(g.K[:, 0, 0], -b * p_ref / r, rtol=1e-8, atol=1e-12)
    assert g.P[-1, 0, 0] == s  # the terminal condition is imposed exactly
    assert g.terminal is None and g.method == method


@pytest.mark.parametrize("method", METHODS)
def test_double_integrator_against_hamiltonian_expm(method: str) -> None:
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    Q, R = np.diag([1.0, 0.5]), np.array([[0.2]])
    S = np.array([[3.0, -0.5], [-0.5, 0.25]])
    T = 3.0
    g = tvlqr(_linear_system(A, B), _rest_reference(2, 1, T), Q, R, S=S, method=method, dt=0.01)
    P_ref = _hamiltonian_P(A, B, Q, R, S, g.t, T)
    scale = np.max(np.abs(P_ref), axis=(1, 2))[:, None, None]
    assert np.max(np.abs(g.P - P_ref) / scale) < 1e-8
    K_ref = -np.einsum("ij,kj,tkl->til", np.linalg.inv(R), B, P_ref)
    assert np.max(np.abs(g.K - K_ref)) < 1e-8 * np.max(np.abs(K_ref))


@pytest.mark.parametrize("method", METHODS)
def test_multi_input_lti_against_hamiltonian_expm(method: str) -> None:
    rng = np.random.default_rng(5)
    A = rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 2))
    Q = np.diag([2.0, 1.0, 0.5])
    R = np.array([[1.0, 0.2], [0.2, 0.5]])
    S = np.eye(3)
    T = 2.0
    g = tvlqr(_linear_system(A, B), _rest_reference(3, 2, T), Q, R, S=S, method=method, dt=0.01)
    P_ref = _hamiltonian_P(A, B, Q, R, S, g.t, T)
    assert g.K.shape == (201, 2, 3)
    assert np.max(np.abs(g.P - P_ref)) < 1e-8 * np.max(np.abs(P_ref))
    K_ref = -np.einsum("ij,kj,tkl->til", np.linalg.inv(R), B, P_ref)
    assert np.max(np.abs(g.K - K_ref)) < 1e-8 * np.max(np.abs(K_ref))


def _ltv_parts():
    """A nonlinear 3-state, 2-input plant and a moving sampled reference: A(t), B(t) vary along it."""

    def rhs(x, u, p):
        return [
            x[1] + ca.sin(x[0]) * u[0],
            x[2] - x[0] * x[1] + u[1],
            -x[2] + ca.cos(x[1]) * u[0] + x[0] * u[1],
        ]

    sys_ = System.from_callable(rhs, states=["a", "b", "c"], inputs=["u", "v"])
    ts = np.linspace(0.0, 1.5, 7)
    X = np.column_stack([np.sin(2 * ts), np.cos(ts), 0.5 * ts])
    U = np.column_stack([np.cos(3 * ts), ts - 0.5])

    def jac(t: float) -> tuple[np.ndarray, np.ndarray]:  # hand-written Jacobians on the interpolated reference
        x = [np.interp(t, ts, X[:, j]) for j in range(3)]
        u = [np.interp(t, ts, U[:, j]) for j in range(2)]
        A = np.array(
            [
                [np.cos(x[0]) * u[0], 1.0, 0.0],
                [-x[1], -x[0], 1.0],
                [u[1], -np.sin(x[1]) * u[0], -1.0],
            ]
        )
        B = np.array([[np.sin(x[0]), 0.0], [0.0, 1.0], [np.cos(x[1]), x[0]]])
        return A, B

    return sys_, SampledReference(ts, X, U), jac


def test_multi_input_ltv_rk4_against_scipy_and_independent_integration() -> None:
    sys_, ref, jac = _ltv_parts()
    Q = np.diag([1.0, 2.0, 3.0])
    R = np.array([[0.5, 0.1], [0.1, 1.0]])
    S = np.diag([1.0, 0.0, 2.0])
    g_rk4 = tvlqr(sys_, ref, Q, R, S=S)
    g_sp = tvlqr(sys_, ref, Q, R, S=S, method="scipy")
    scale = np.max(np.abs(g_sp.P))
    assert np.max(np.abs(g_rk4.P - g_sp.P)) < 1e-8 * scale
    assert np.max(np.abs(g_rk4.K - g_sp.K)) < 1e-8 * np.max(np.abs(g_sp.K))

    # independent: hand-coded Jacobians, DOP853 piece by piece between the samples
    def rhs(t, y):
        A, B = jac(t)
        return riccati_rhs(y.reshape(3, 3), A, B, Q, R).reshape(-1)

    y = S.reshape(-1)
    P_at = {1.5: S}
    for hi, lo in zip(ref.t[::-1][:-1], ref.t[::-1][1:], strict=True):
        sol = solve_ivp(rhs, (hi, lo), y, method="DOP853", rtol=1e-12, atol=1e-14)
        y = sol.y[:, -1]
        P_at[round(lo, 12)] = y.reshape(3, 3)
    for tk, Pk in P_at.items():
        i = int(round(tk / 1e-3))
        assert np.max(np.abs(g_rk4.P[i] - Pk)) < 1e-8 * scale
    # K = -R^-1 B(t)^T P(t) with the hand-written B at a few times
    for i in (0, 333, 1000, 1499):
        _, B = jac(g_rk4.t[i])
        np.testing.assert_allclose(g_rk4.K[i], -np.linalg.solve(R, B.T @ g_rk4.P[i]), rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------------------- long horizon -> CARE
@pytest.mark.parametrize("terminal", ["zero", "large"])
def test_long_horizon_converges_to_care(terminal: str) -> None:
    sys1 = paper_pendulum()
    care = equilibrium_lqr(sys1, np.zeros(4), [0.0], PAPER_Q, 1.0)
    S = np.zeros((4, 4)) if terminal == "zero" else 5.0 * care.S + np.eye(4)
    T = 30.0
    g = tvlqr(sys1, _rest_reference(4, 1, T), PAPER_Q, 1.0, S=S, t_grid=np.linspace(0.0, T, 301))
    # P - S_care decays like exp(2 Re(lambda_slowest) (T - t)); the slowest closed-loop pole is at about -0.53
    rate = 2 * np.max(care.eigenvalues.real)
    dev = np.max(np.abs(g.K - care.K), axis=(1, 2)) / np.max(np.abs(care.K))
    assert dev[0] < 1e-8
    np.testing.assert_allclose(g.P[0], care.S, rtol=1e-8, atol=1e-8 * np.max(np.abs(care.S)))
    # the deviation decays backward in time at the slowest closed-loop rate (observed over tau = 10 .. 20 s)
    i10, i20 = 200, 100  # t = 20 s and t = 10 s, tau = 10 s and 20 s
    observed = np.log(dev[i10] / dev[i20]) / 10.0
    assert observed == pytest.approx(-rate, rel=0.01)  # observed 1.05497 vs 1.05497


def test_upright_equilibrium_with_care_terminal_stays_put() -> None:
    sys1 = paper_pendulum()
    g = tvlqr(sys1, _rest_reference(4, 1, 2.0), PAPER_Q, 1.0)
    assert g.terminal is not None
    np.testing.assert_allclose(g.P, np.broadcast_to(g.terminal.S, g.P.shape), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(g.K[-1], g.terminal.K, rtol=1e-13)


# ---------------------------------------------------------------------------------------- paper trajectory
def test_paper_tvlqr_rk4_against_dop853(paper_trajectory, paper_reference_solution) -> None:
    ref_sol = paper_reference_solution
    g = tvlqr(paper_pendulum(), paper_trajectory.reference, PAPER_Q, 1.0)
    rel_K = np.max(np.abs(g.K - ref_sol.K)) / np.max(np.abs(ref_sol.K))
    rel_P = np.max(np.abs(g.P - ref_sol.P)) / np.max(np.abs(ref_sol.P))
    assert rel_K < 1e-8 and rel_P < 1e-8
    # P(T) = S_care, K(T) = K_inf, P symmetric positive semi-definite throughout
    np.testing.assert_array_equal(g.P[-1], g.terminal.S)
    np.testing.assert_allclose(g.K[-1], g.terminal.K, rtol=1e-12)
    np.testing.assert_array_equal(g.P, g.P.transpose(0, 2, 1))
    assert np.min(np.linalg.eigvalsh(g.P)) > -1e-9 * np.max(np.abs(g.P))
    # K = -R^-1 B(t)^T P(t) with B on the reference
    _, B = paper_pendulum().linearize_many(g.x_ref, g.u_ref)
    np.testing.assert_allclose(g.K, -np.einsum("tkj,tkl->tjl", B, g.P), rtol=1e-12, atol=1e-12)
    x_ref, u_ref = paper_trajectory.reference.evaluate(g.t)
    np.testing.assert_array_equal(g.x_ref, x_ref)
    np.testing.assert_array_equal(g.u_ref, u_ref)


def test_rk4_sweep_is_fourth_order(paper_trajectory, paper_reference_solution) -> None:
    ref_sol = paper_reference_solution
    errs = []
    for h in (1e-3, 5e-4):
        g = tvlqr(paper_pendulum(), paper_trajectory.reference, PAPER_Q, 1.0, max_step=h)
        errs.append(np.max(np.abs(g.K - ref_sol.K)) / np.max(np.abs(ref_sol.K)))
    order = np.log2(errs[0] / errs[1])
    # observed about 4.0 (1.5e-7 -> 9e-9)
    assert 3.7 < order < 4.3


def test_custom_output_grid_and_gain_lookup(paper_trajectory) -> None:
    sys1 = paper_pendulum()
    fine = tvlqr(sys1, paper_trajectory.reference, PAPER_Q, 1.0)
    grid = np.concatenate([np.linspace(0.0, 1.0, 11), np.linspace(1.25, 2.0, 4)])
    g = tvlqr(sys1, paper_trajectory.reference, PAPER_Q, 1.0, t_grid=grid)
    idx = np.rint(grid / 1e-3).astype(int)
    np.testing.assert_allclose(g.K, fine.K[idx], rtol=1e-8, atol=1e-8 * np.max(np.abs(fine.K)))
    # gain_at interpolates linearly on the grid and holds outside it
    k = 700
    np.testing.assert_allclose(fine.gain_at(fine.t[k] + 2.5e-4), 0.75 * fine.K[k] + 0.25 * fine.K[k + 1], rtol=1e-12)
    np.testing.assert_array_equal(fine.gain_at(5.0), fine.K[-1])
    np.testing.assert_array_equal(fine.gain_at(-1.0), fine.K[0])
    assert fine.horizon == pytest.approx(2.0) and fine.dt == pytest.approx(1e-3)


# ---------------------------------------------------------------------------------------- error paths
def test_bad_tvlqr_inputs() -> None:
    sys1 = paper_pendulum()
    up = _rest_reference(4, 1, 2.0)
    with pytest.raises(ShapeError, match="unknown Riccati method 'euler'; valid: rk4, scipy"):
        tvlqr(sys1, up, PAPER_Q, 1.0, method="euler")
    with pytest.raises(ShapeError, match=r"Q must have shape \(4, 4\)"):
        tvlqr(sys1, up, np.eye(3), 1.0)
    with pytest.raises(WeightError, match="Q must be positive semi-definite"):
        tvlqr(sys1, up, -PAPER_Q, 1.0)
    with pytest.raises(WeightError, match="R must be positive definite"):
        tvlqr(sys1, up, PAPER_Q, 0.0)
    with pytest.raises(WeightError, match="S must be symmetric"):
        tvlqr(sys1, up, PAPER_Q, 1.0, S=np.triu(np.ones((4, 4))))
    with pytest.raises(WeightError, match="S must be positive semi-definite"):
        tvlqr(sys1, up, PAPER_Q, 1.0, S=-np.eye(4))
    with pytest.raises(ShapeError, match=r"S must have shape \(4, 4\)"):
        tvlqr(sys1, up, PAPER_Q, 1.0, S=np.eye(2))
    with pytest.raises(ShapeError, match=r"not a whole number of step = 0.003 s"):
        tvlqr(sys1, up, PAPER_Q, 1.0, dt=0.003)
    with pytest.raises(ShapeError, match="t_grid must run from 0 to the reference horizon 2.0"):
        tvlqr(sys1, up, PAPER_Q, 1.0, t_grid=np.linspace(0.0, 1.0, 5))
    with pytest.raises(ShapeError, match="max_step must be positive"):
        tvlqr(sys1, up, PAPER_Q, 1.0, max_step=0.0)
    tilted = SampledReference(np.array([0.0, 2.0]), np.array([[0.0, 0, 0, 0], [0.2, 0, 0, 0]]), np.zeros((2, 1)))
    with pytest.raises(ShapeError, match="is not an equilibrium"):
        tvlqr(sys1, tilted, PAPER_Q, 1.0)
    frozen = System.from_callable(lambda x, u, p: [x[0] + 0 * u[0]], states=["x"], inputs=["u"])
    with pytest.raises(NotStabilizableError, match="not stabilisable"):
        tvlqr(frozen, _rest_reference(1, 1, 1.0), [[1.0]], 1.0)


def test_a_node_where_the_input_jumps_is_taken_twice_each_copy_from_its_side():
    """The sweep shares a node's Jacobians between the steps beside it; at a jump of the input each
    step must see its own side: the node is copied (a step of length 0) and each copy gets its limit."""
    from swingup.lqr.riccati import _split_jumps

    class Step:  # x = t, u = 0 before 0.5 and 1 from 0.5 on
        def evaluate(self, t):
            t = np.atleast_1d(np.asarray(t, dtype=float))
            return t[:, None].copy(), (t >= 0.5).astype(float)[:, None]

    nodes = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    t_out = np.array([0.0, 0.5, 1.0])
    new, idx, sides = _split_jumps(Step(), nodes, np.array([0.0, 0.5, 1.0]), t_out)
    np.testing.assert_array_equal(new, [0.0, 0.25, 0.5, 0.5, 0.75, 1.0])
    assert sorted(sides) == [2, 3]
    assert sides[2][1][0] == 0.0 and sides[3][1][0] == 1.0  # left limit, right limit
    np.testing.assert_array_equal(new[idx], t_out)
    # a continuous input (a breakpoint of the derivatives only) leaves the nodes as they were
    class Ramp(Step):
        def evaluate(self, t):
            t = np.atleast_1d(np.asarray(t, dtype=float))
            return t[:, None].copy(), np.abs(t - 0.5)[:, None]

    same, idx2, none = _split_jumps(Ramp(), nodes, np.array([0.5]), t_out)
    np.testing.assert_array_equal(same, nodes)
    assert none == {} and np.array_equal(same[idx2], t_out)


def test_the_tvlqr_evaluates_the_reference_twice_with_the_same_gains(triple_design) -> None:
    """A piecewise-polynomial reference costs a fixed time per evaluation (it visits its intervals):
    the end point, the step's samples and the breakpoints' sides are taken in one call, the sweep's
    nodes in another; the gains are those of the one-call-per-use path."""
    from swingup.lqr import RiccatiSweep
    from swingup.lqr.riccati import _gains

    ref = triple_design.reference
    system, Q, R = triple_design.system, triple_design.case.Q, triple_design.case.R

    class Counting:
        calls = 0
        horizon, breakpoints = ref.horizon, ref.breakpoints

        def evaluate(self, t):
            Counting.calls += 1
            return ref.evaluate(t)

    g = tvlqr(system, Counting(), Q, R)
    assert Counting.calls == 2
    g_step = tvlqr(system, Counting(), Q, R, max_step=2e-4)  # a given step: no samples for it
    assert Counting.calls == 4
    # the same design from the reference's own calls, one per use
    T, pv = float(ref.horizon), system.param_values
    xT, uT = (v[-1] for v in ref.evaluate(np.array([T])))
    S = equilibrium_lqr(system, xT, uT, Q, R, pv).S
    Rinv = np.linalg.inv(np.atleast_2d(R))
    for gain, step in ((g, None), (g_step, 2e-4)):
        sweep = RiccatiSweep(system, ref, g.t, max_step=step, p=pv)
        assert sweep.max_step == gain.info["max_step"] and sweep.n_steps == gain.info["steps"]
        P = sweep.solve(S, np.asarray(Q, dtype=float), Rinv)
        np.testing.assert_array_equal(P, gain.P)
        K = _gains(system, P, sweep.x_ref, sweep.u_ref, pv, Rinv, symmetric=True)
        np.testing.assert_array_equal(K, gain.K)


def test_the_default_steps_jacobians_are_the_models(paper_design, double_design) -> None:
    """Compiled (a loop of their own below 5 states, the sweep's library from 5 on), the Jacobians
    of the default step are bit for bit those of System.linearize_many."""
    from swingup.lqr.riccati import _state_jacobians, _step_samples

    for d in (paper_design, double_design):
        X, U = d.reference.evaluate(_step_samples(float(d.reference.horizon)))
        np.testing.assert_array_equal(_state_jacobians(d.system, X, U, d.system.param_values), d.system.linearize_many(X, U)[0])


def test_largest_spectral_radius_is_that_of_all_eigenvalues(paper_design, double_design, triple_design) -> None:
    """The default step's spectral radius from a few eigenvalue problems (a norm bound prunes the
    rest) is bit for bit the largest of all the eigenvalues: on the presets' references, on random
    stacks, and on diagonal matrices, where the bound is exact."""
    from swingup.lqr.riccati import _step_samples, largest_spectral_radius

    def every(A):
        return float(np.max(np.abs(np.linalg.eigvals(A))))

    for d in (paper_design, double_design, triple_design):
        X, U = d.reference.evaluate(_step_samples(float(d.reference.horizon)))
        A, _ = d.system.linearize_many(X, U)
        assert largest_spectral_radius(A) == every(A)
    rng = np.random.default_rng(3)
    for n in (1, 2, 5, 9):
        A = rng.normal(size=(200, n, n)) * rng.uniform(0.1, 10.0, size=(200, 1, 1))
        assert largest_spectral_radius(A) == every(A)
        assert largest_spectral_radius(A, chunk=1) == every(A)
        D = np.zeros((50, n, n))
        D[:, np.arange(n), np.arange(n)] = rng.normal(size=(50, n))
        assert largest_spectral_radius(D) == every(D)
    assert largest_spectral_radius(np.zeros((3, 4, 4))) == 0.0
    with pytest.raises(np.linalg.LinAlgError):  # NaN: as the eigenvalues of all of them
        largest_spectral_radius(np.full((2, 3, 3), np.nan))


def test_the_package_does_not_import_the_ode_solvers() -> None:
    """scipy.integrate (about 0.1 s of the command line's start) is imported only by the
    method="scipy" check of tvlqr, when it runs."""
    import subprocess
    import sys

    code = "import sys, swingup.cli, swingup.lqr; sys.exit('scipy.integrate' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False, timeout=60).returncode == 0


def test_spectral_radius_bounds_bound_and_approach_the_spectral_radius(paper_design, double_design, triple_design) -> None:
    """``||A^64||_F^(1/64)`` is above every spectral radius and within 10 % of it on the presets'
    references; a matrix below ``floor`` early keeps a bound below it; powers that vanish give 0; a
    non-finite Jacobian is refused."""
    from swingup.errors import NumericalError
    from swingup.lqr.riccati import _step_samples, spectral_radius_bounds

    for d in (paper_design, double_design, triple_design):
        X, U = d.reference.evaluate(_step_samples(float(d.reference.horizon)))
        A, _ = d.system.linearize_many(X, U)
        rho = np.max(np.abs(np.linalg.eigvals(A)), axis=1)
        bound = spectral_radius_bounds(A)
        assert np.all(bound >= rho) and np.max(bound / rho) < 1.1
    rng = np.random.default_rng(4)
    A = rng.normal(size=(300, 6, 6)) * rng.uniform(0.1, 100.0, size=(300, 1, 1))
    rho = np.max(np.abs(np.linalg.eigvals(A)), axis=1)
    full = spectral_radius_bounds(A)
    early = spectral_radius_bounds(A, floor=float(np.median(rho)))
    assert np.all(full >= rho) and np.all(early >= rho)
    stopped = early != full
    assert 0 < np.sum(stopped) < A.shape[0] and np.all(early[stopped] <= np.median(rho))
    nil = np.zeros((2, 3, 3))
    nil[0, 0, 1] = nil[0, 1, 2] = 5.0  # nilpotent: A^4 = 0
    np.testing.assert_array_equal(spectral_radius_bounds(nil), [0.0, 0.0])
    np.testing.assert_allclose(spectral_radius_bounds(np.diag([1e100, 2.0])[None]), [1e100], rtol=1e-10)  # no overflow
    A[7, 2, 3] = np.nan
    with pytest.raises(NumericalError, match="not finite .* sample 7"):
        spectral_radius_bounds(A)


def test_step_rule_bounds_by_the_samples_around_each_interval() -> None:
    """An interval's step is ``min(cap, STEP_TIMES_RHO / r)`` with ``r`` the largest ``rho`` of the
    samples from the one at or before its start to the one at or after its end."""
    from swingup.lqr.riccati import STEP_TIMES_RHO, StepRule

    rule = StepRule(t0=0.0, ds=1.0, rho=np.array([10.0, 0.0, 0.0, 80.0, 40.0, 0.0]), cap=1e-3)
    pts = np.array([0.0, 0.5, 1.0, 1.5, 2.2, 4.0, 4.5, 5.0])
    # samples [0, 1], [0, 1], [1, 2], [2, 3], [2, 4], [4, 5], [4, 5]
    r = np.array([10.0, 10.0, 0.0, 80.0, 80.0, 40.0, 40.0])
    expected = np.where(r > 0, np.minimum(1e-3, STEP_TIMES_RHO / np.where(r > 0, r, 1.0)), 1e-3)
    np.testing.assert_array_equal(rule.bounds(pts), expected)
    assert rule.bounds(pts)[2] == 1e-3  # no stiffness: the cap


def test_default_steps_follow_the_stiffness_along_the_triple(triple_design) -> None:
    """Every step of the default rule is at most ``STEP_TIMES_RHO / rho`` for the exact spectral radius
    at the samples around it, and at most the cap; the rule takes fewer steps than a uniform step
    of the stiffest sample's size (:func:`default_max_step`), at gains within 1e-8 of it."""
    from swingup.lqr import RiccatiSweep
    from swingup.lqr.riccati import MAX_STEP_CAP, STEP_TIMES_RHO, _step_samples, default_max_step

    d = triple_design
    ref, system, pv = d.reference, d.system, d.system.param_values
    T = float(ref.horizon)
    ts = _step_samples(T)
    A, _ = system.linearize_many(*ref.evaluate(ts))
    rho = np.max(np.abs(np.linalg.eigvals(A)), axis=1)
    sweep = RiccatiSweep(system, ref, d.gains.t, p=pv)
    h = sweep._h_fwd
    nodes = np.concatenate([[0.0], np.cumsum(h)])
    ds = ts[1] - ts[0]
    for k in np.flatnonzero(h > 0):
        i0, i1 = int(np.floor(nodes[k] / ds + 1e-9)), int(np.ceil(nodes[k + 1] / ds - 1e-9))
        assert h[k] * np.max(rho[i0 : i1 + 1]) <= STEP_TIMES_RHO * (1 + 1e-6)
    assert np.max(h) <= MAX_STEP_CAP * (1 + 1e-9) and np.min(h[h > 0]) < 0.6 * MAX_STEP_CAP
    uniform = RiccatiSweep(system, ref, d.gains.t, max_step=default_max_step(system, ref, pv), p=pv)
    assert sweep.n_steps < 0.7 * uniform.n_steps
    S, Q, Rinv = d.gains.S, np.asarray(d.case.Q, dtype=float), np.linalg.inv(np.atleast_2d(d.case.R))
    K_rule = d.gains.K
    K_uni = tvlqr(system, ref, d.case.Q, d.case.R, S=S, max_step=default_max_step(system, ref, pv)).K
    assert np.max(np.abs(K_rule - K_uni) / np.max(np.abs(K_uni), axis=0)) < 1e-8
    np.testing.assert_array_equal(sweep.solve(S, Q, Rinv), d.gains.P)


def test_the_default_step_follows_a_closed_loop_stiffer_than_the_model(triple_design, monkeypatch):
    """Heavy state weights make the closed loop A - B K far faster than A: the default sweep sees it
    (a second sweep on the closed loop's steps) and keeps its gains within 1e-8 of a sweep at a tenth
    of its step, where the rule on A alone is 4e-8 off."""
    import swingup.lqr.riccati as rr

    d = triple_design
    Q = d.case.Q * 100.0

    def error(g):
        fine = tvlqr(d.system, d.reference, Q, d.case.R, dt=d.case.dt, max_step=g.info["max_step"] / 10)
        scale = np.max(np.abs(fine.K), axis=0, keepdims=True)
        return float(np.max(np.abs(g.K - fine.K) / np.where(scale > 0, scale, 1.0)))

    g = tvlqr(d.system, d.reference, Q, d.case.R, dt=d.case.dt)
    monkeypatch.setattr(rr, "CLOSED_LOOP_SLACK", math.inf)
    g_model = tvlqr(d.system, d.reference, Q, d.case.R, dt=d.case.dt)
    assert g.info["steps"] > 2 * g_model.info["steps"]
    assert error(g) < 1e-8 < error(g_model)
    # at the preset's own weights the closed loop needs no second sweep
    monkeypatch.setattr(rr, "CLOSED_LOOP_SLACK", 2.5)
    own = tvlqr(d.system, d.reference, d.case.Q, d.case.R, dt=d.case.dt)
    monkeypatch.setattr(rr, "CLOSED_LOOP_SLACK", math.inf)
    assert tvlqr(d.system, d.reference, d.case.Q, d.case.R, dt=d.case.dt).info["steps"] == own.info["steps"]
