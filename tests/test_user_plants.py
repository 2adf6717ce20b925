"""User-defined plants: multi-input systems through TV-LQR, the controller and the simulation."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from swingup.control import TwoDofController
from swingup.lqr import tvlqr
from swingup.models import System
from swingup.pipeline import Case, design
from swingup.simulation import simulate
from swingup.trajectory import CollocationOptions, RobustOptions, SampledReference, TransitionProblem


def _lti_system(A: np.ndarray, B: np.ndarray) -> System:
    n, m = B.shape

    def rhs(x, u, p):
        return ca.DM(A) @ x + ca.DM(B) @ u

    return System.from_callable(rhs, states=[f"s{i}" for i in range(n)], inputs=[f"u{j}" for j in range(m)], name="lti")


def _hamiltonian_riccati(A, B, Q, R, S, tau):
    """``P(T - tau)`` of the Riccati equation from the Hamiltonian flow: ``[X; Y] = e^{-H tau} [I; S]``."""
    n = A.shape[0]
    H = np.block([[A, -B @ np.linalg.solve(R, B.T)], [-Q, -A.T]])
    XY = expm(-H * tau) @ np.vstack([np.eye(n), S])
    return XY[n:] @ np.linalg.inv(XY[:n])


def test_multi_input_tvlqr_against_hamiltonian_and_scipy():
    A = np.array([[0.0, 1.0, 0.0, 0.0], [2.0, -0.1, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 3.0, -0.2]])
    B = np.array([[0.0, 0.0], [1.0, 0.3], [0.0, 0.0], [-0.5, 2.0]])
    Q = np.diag([30.0, 1.0, 20.0, 2.0])
    R = np.array([[0.05, 0.01], [0.01, 0.1]])
    S = np.diag([200.0, 5.0, 100.0, 5.0])
    sys_ = _lti_system(A, B)
    T = 2.0
    ref = SampledReference(np.array([0.0, T]), np.zeros((2, 4)), np.zeros((2, 2)))
    g = tvlqr(sys_, ref, Q, R, S=S, dt=1e-3)
    gs = tvlqr(sys_, ref, Q, R, S=S, t_grid=g.t[::100], method="scipy", rtol=1e-11)
    assert g.K.shape == (g.t.size, 2, 4)
    assert np.max(np.abs(g.K)) > 100.0
    for k in range(0, g.t.size, 250):
        P = _hamiltonian_riccati(A, B, Q, R, S, T - g.t[k])
        np.testing.assert_allclose(g.P[k], P, rtol=1e-7, atol=1e-7 * np.max(np.abs(P)))
        np.testing.assert_allclose(g.K[k], -np.linalg.solve(R, B.T @ P), rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(g.K[::100], gs.K, rtol=1e-7, atol=1e-7 * np.max(np.abs(gs.K)))


def test_multi_input_controller_and_simulation_match_a_python_loop():
    A = np.array([[0.0, 1.0], [4.0, 0.0]])
    B = np.array([[0.0, 0.0], [1.0, 0.5]])
    sys_ = _lti_system(A, B)
    ref = SampledReference(np.array([0.0, 1.0]), np.zeros((2, 2)), np.zeros((2, 2)))
    g = tvlqr(sys_, ref, np.diag([10.0, 1.0]), np.eye(2), dt=1e-2)
    ctrl = TwoDofController.from_schedule(g)
    res = simulate(sys_, ctrl, x0=[0.2, 0.0], t_end=3.0, dt=1e-2)
    # independent loop: controller call + RK4 with zero-order hold
    x = np.array([0.2, 0.0])
    f = lambda x, u: A @ x + B @ u  # noqa: E731
    for k in range(res.t.size - 1):
        u = ctrl(res.t[k], x)
        np.testing.assert_allclose(res.u[k], u, atol=1e-9)
        h = 1e-2
        k1 = f(x, u)
        k2 = f(x + h / 2 * k1, u)
        k3 = f(x + h / 2 * k2, u)
        k4 = f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(res.x[-1], x, atol=1e-9)
    assert np.max(np.abs(res.x[-1])) < 2e-2 * 0.2  # the feedback stabilises the unstable plant


def _two_link_arm() -> System:
    """A planar double pendulum with a motor at each joint (two inputs), angles from the top."""

    def rhs(x, u, p):
        th1, dth1, th2, dth2 = x[0], x[1], x[2], x[3]
        m, l1, lc, inertia, g, b = p["m"], p["l"], p["lc"], p["I"], p["g"], p["b"]
        c2 = ca.cos(th2)
        M11 = 2 * inertia + m * lc**2 + m * (l1**2 + lc**2 + 2 * l1 * lc * c2)
        M12 = inertia + m * (lc**2 + l1 * lc * c2)
        M22 = inertia + m * lc**2
        h = m * l1 * lc * ca.sin(th2)
        r1 = h * (2 * dth1 * dth2 + dth2**2) + g * ((m * lc + m * l1) * ca.sin(th1) + m * lc * ca.sin(th1 + th2)) + u[0] - b * dth1
        r2 = -h * dth1**2 + g * m * lc * ca.sin(th1 + th2) + u[1] - b * dth2
        det = M11 * M22 - M12**2
        return [dth1, (M22 * r1 - M12 * r2) / det, dth2, (M11 * r2 - M12 * r1) / det]

    params = {"m": 0.5, "l": 0.4, "lc": 0.2, "I": 0.5 * 0.4**2 / 12, "g": 9.81, "b": 0.01}
    return System.from_callable(
        rhs, states=["th1", "dth1", "th2", "dth2"], inputs=["tau1", "tau2"], params=params, angles=["th1", "th2"], name="arm2"
    )


@pytest.fixture(scope="module")
def arm_design():
    sys_ = _two_link_arm()
    prob = TransitionProblem(system=sys_, x0=[np.pi, 0, 0, 0], xT=[0, 0, 0, 0], T=1.5, u_bounds=([-3.0, -1.5], [3.0, 1.5]))
    case = Case(
        name="arm2", problem=prob, Q=np.diag([10.0, 1.0, 10.0, 1.0]), R=np.diag([1.0, 2.0]), t_end=3.5,
        collocation=CollocationOptions(n_intervals=60), robust=RobustOptions(),
    )
    return design(case)


def test_multi_input_swingup_pipeline(arm_design):
    d = arm_design
    assert d.case.track is None  # no state named x: no track check
    assert d.gains.K.shape[1:] == (2, 4)
    assert d.trajectory.report.met_tolerance
    U = d.trajectory.reference.u
    assert np.all(np.abs(U[:, 0]) <= 3.0 + 1e-6) and np.all(np.abs(U[:, 1]) <= 1.5 + 1e-6)
    closed, opened = d.simulate(), d.simulate(closed_loop=False)
    assert closed.success
    assert not opened.success
    # with a 10 % heavier plant the feedback still brings the arm up
    heavy = d.system.with_params(m=0.55)
    assert d.simulate(plant=heavy).success


def test_multi_input_design_exports_and_reloads(arm_design, tmp_path):
    """NPZ, CSV and MAT of a two-input design hold the same tables; the reloaded controller commands
    what the design's controller commands."""
    import csv

    import scipy.io

    from swingup.io import load_design, write_design

    paths = write_design(arm_design, tmp_path)
    npz = load_design(paths["npz"])
    assert npz.K.shape[1:] == (2, 4) and npz.u_ref.shape[1] == 2 and tuple(npz.input_names) == tuple(arm_design.system.input_names)
    mat = scipy.io.loadmat(paths["mat"])
    np.testing.assert_array_equal(mat["K"], npz.K)
    with open(paths["csv"], newline="") as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    names = arm_design.system.input_names
    assert f"K_{names[1]}_{arm_design.system.state_names[3]}" in head
    col = head.index(f"K_{names[1]}_{arm_design.system.state_names[3]}")
    np.testing.assert_allclose([float(r[col]) for r in rows[1:]], npz.K[:, 1, 3], rtol=1e-15)
    ctrl, ref = npz.controller(), arm_design.controller()
    rng = np.random.default_rng(0)
    for t in (0.0, 0.7, 1.5, 2.0):
        x = rng.normal(size=4)
        np.testing.assert_allclose(ctrl(t, x), ref(t, x), rtol=1e-14, atol=1e-14)
