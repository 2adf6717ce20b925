"""Checks of the literal baseline (benchmarks/baseline.py) against references derivable by hand."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import baseline as bl  # noqa: E402

L, B_FRIC, G = 0.15, 0.07, 9.81
Q_PAPER = np.diag([10.0, 10.0, 50.0, 180.0])
R_PAPER = 1.0


def constant_reference(t_end: float, x1: float = 0.0, u: float = 0.0, dt: float = 0.01) -> bl.PaperReference:
    t = np.arange(int(round(t_end / dt)) + 1) * dt
    z = np.zeros_like(t)
    return bl.PaperReference(t=t, x1=z + x1, x2=z, x3=z, x4=z, u=z + u)


def upright_care():
    ref = constant_reference(1.0)
    A0, B0 = bl.getlinsys(0.0, ref, L, B_FRIC, G)
    return A0, B0, *bl.baseline_care(A0, B0, Q_PAPER, R_PAPER)


def test_getlinsys_matches_listing():
    ref = constant_reference(1.0, x1=0.3, u=2.0)
    A, B = bl.getlinsys(0.5, ref, L, B_FRIC, G)
    a21 = 0.75 * G / L * np.cos(0.3) - 0.75 / L * 2.0 * np.sin(0.3)
    A_expected = np.array([[0, 1, 0, 0], [a21, -B_FRIC, 0, 0], [0, 0, 0, 1], [0, 0, 0, 0]], dtype=float)
    B_expected = np.array([[0.0], [0.75 / L * np.cos(0.3)], [0.0], [1.0]])
    np.testing.assert_allclose(A, A_expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(B, B_expected, rtol=0, atol=1e-14)
    # interp1 between grid points: the linear midpoint of the reference
    ref2 = bl.PaperReference(t=[0.0, 1.0], x1=[0.0, 0.2], x2=[0, 0], x3=[0, 0], x4=[0, 0], u=[0.0, 4.0])
    A2, B2 = bl.getlinsys(0.5, ref2, L, B_FRIC, G)
    assert A2[1, 0] == pytest.approx(0.75 * G / L * np.cos(0.1) - 0.75 / L * 2.0 * np.sin(0.1), rel=1e-14)
    assert B2[1, 0] == pytest.approx(0.75 / L * np.cos(0.1), rel=1e-14)


def test_riccati_equation_hand_value_symmetric():
    # P = I, R = 1: dZ = -(A + A' - B B' + Q), entries written out by hand
    x1, u = 0.3, 1.0
    ref = constant_reference(1.0, x1=x1, u=u)
    a21 = 0.75 * G / L * np.cos(x1) - 0.75 / L * u * np.sin(x1)
    c = 0.75 / L * np.cos(x1)
    q = np.array([1.0, 2.0, 3.0, 4.0])
    expected = -np.array(
        [
            [q[0], 1 + a21, 0, 0],
            [1 + a21, -2 * B_FRIC - c**2 + q[1], 0, -c],
            [0, 0, q[2], 1],
            [0, -c, 1, -1 + q[3]],
        ]
    )
    dP = bl.riccati_equation(0.2, np.eye(4).reshape(16), ref, np.diag(q), 1.0, L, B_FRIC, G)
    assert dP.shape == (16,)
    np.testing.assert_allclose(dP, expected.reshape(16, order="F"), rtol=0, atol=1e-12)


def test_riccati_equation_column_major_order():
    # Non-symmetric P: the linear part in vec (column-major) form is
    # vec(Z A + A' Z) = (A' kron I + I kron A') vec(Z); quadratic term with Z = vec^-1(p)
    ref = constant_reference(1.0, x1=-0.7, u=0.5)
    A, B = bl.getlinsys(0.0, ref, L, B_FRIC, G)
    p = np.arange(1.0, 17.0)
    Z = np.empty((4, 4))
    for j in range(4):  # column j of Z is p[4j:4j+4]
        Z[:, j] = p[4 * j : 4 * j + 4]
    R = 2.5
    Q = np.diag([1.0, 0.5, 2.0, 3.0])
    I4 = np.eye(4)
    lin = (np.kron(A.T, I4) + np.kron(I4, A.T)) @ p
    quad = (Z @ B @ B.T @ Z / R).T.reshape(16)  # transpose + C-order = column-major
    expected = -(lin - quad + Q.T.reshape(16))
    dP = bl.riccati_equation(0.0, p, ref, Q, R, L, B_FRIC, G)
    np.testing.assert_allclose(dP, expected, rtol=1e-13, atol=1e-10)


def test_care_residual_and_stability():
    A0, B0, P, K, eig = upright_care()
    residual = A0.T @ P + P @ A0 - P @ B0 @ B0.T @ P / R_PAPER + Q_PAPER
    assert np.max(np.abs(residual)) < 1e-8 * np.max(np.abs(P))
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-9 * np.max(np.abs(P)))
    assert np.all(np.linalg.eigvalsh(0.5 * (P + P.T)) > 0)
    np.testing.assert_allclose(K, -(B0.T @ P) / R_PAPER, rtol=1e-14)
    assert K.shape == (1, 4)
    assert np.all(eig.real < 0)
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.linalg.eigvals(A0 + B0 @ K)))
    # the open-loop upright position is unstable
    assert np.max(np.linalg.eigvals(A0).real) > 0


def test_matlab_colon_grid():
    g = bl.matlab_colon(0.3, -0.1, 0.0)  # (0.3 - 0) / 0.1 = 2.9999999999999996 in floating point
    assert g.shape == (4,)
    assert g[0] == 0.3 and g[-1] == 0.0
    g = bl.matlab_colon(2.0, -0.001, 0.0)
    assert g.shape == (2001,) and g[0] == 2.0 and g[-1] == 0.0
    g = bl.matlab_colon(1.0, -0.3, 0.0)  # non-integer ratio: stops at 0.1 as MATLAB does
    np.testing.assert_allclose(g, [1.0, 0.7, 0.4, 0.1])


def test_tvlqr_constant_upright_stays_at_care():
    _, _, S, K_care, _ = upright_care()
    ref = constant_reference(1.0)
    t, P, K = bl.baseline_tvlqr(ref, Q_PAPER, R_PAPER, S, 0.0, 0.5, dt=0.001, l=L, b=B_FRIC, g=G)
    assert t.shape == (501,) and P.shape == (501, 4, 4) and K.shape == (501, 4)
    assert t[0] == 0.0 and t[-1] == 0.5 and np.all(np.diff(t) > 0)
    np.testing.assert_allclose(P, np.broadcast_to(S, P.shape), rtol=0, atol=1e-6 * np.max(np.abs(S)))
    np.testing.assert_allclose(K, np.broadcast_to(K_care[0], K.shape), rtol=0, atol=1e-6 * np.max(np.abs(K_care)))


def test_tvlqr_long_horizon_converges_to_care_of_operating_point():
    # Constant (non-upright) operating point, P(tf) = 0: going backward P(t) tends to the
    # stabilising CARE solution of that linearisation (the slowest closed-loop mode is about
    # -0.53 1/s, so the error decays like exp(-1.05 t): 12 s is enough for 1e-4).
    ref = constant_reference(12.0, x1=0.3, u=0.0)
    A, B = bl.getlinsys(0.0, ref, L, B_FRIC, G)
    P_care, K_care, eig = bl.baseline_care(A, B, Q_PAPER, R_PAPER)
    t, P, K = bl.baseline_tvlqr(ref, Q_PAPER, R_PAPER, np.zeros((4, 4)), 0.0, 12.0, dt=0.01, l=L, b=B_FRIC, g=G)
    np.testing.assert_allclose(P[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(P[0], P_care, rtol=1e-4, atol=1e-4 * np.max(np.abs(P_care)))
    np.testing.assert_allclose(K[0], K_care[0], rtol=1e-4, atol=1e-4 * np.max(np.abs(K_care)))


def test_plant_rhs_eq_19_22():
    x = np.array([0.4, -1.2, 0.3, 0.8])
    u = 1.5
    dx = bl.plant_rhs(x, u, L, B_FRIC, G)
    expected = [
        -1.2,
        0.75 * G / L * np.sin(0.4) + 0.75 / L * u * np.cos(0.4) - B_FRIC * -1.2,
        0.8,
        1.5,
    ]
    np.testing.assert_allclose(dx, expected, rtol=1e-15)


def test_controller_step_wraps_angle_and_holds_after_horizon():
    ref = bl.PaperReference(t=[0.0, 1.0], x1=[np.pi, 0.0], x2=[0, 0], x3=[0, 0.5], x4=[0, 0], u=[1.0, 0.0])
    t_table = np.array([0.0, 1.0])
    K_table = np.array([[1.0, 0.0, 0.0, 0.0], [2.0, 3.0, 4.0, 5.0]])
    # at t = 0: x_ref = (pi, 0, 0, 0), u_ref = 1, K = (1, 0, 0, 0); x1 = -pi + 0.1 is 0.1 past pi
    u = bl.baseline_controller_step(0.0, np.array([-np.pi + 0.1, 0, 0, 0]), ref, t_table, K_table)
    assert u == pytest.approx(1.0 + 0.1, abs=1e-12)
    # after the horizon the last reference and the last gains hold
    x = np.array([0.2, 0.1, 0.6, -0.1])
    u = bl.baseline_controller_step(5.0, x, ref, t_table, K_table)
    assert u == pytest.approx(2.0 * 0.2 + 3.0 * 0.1 + 4.0 * 0.1 + 5.0 * -0.1, abs=1e-12)
    assert bl.baseline_controller_step(0.5, x, ref, t_table, K_table, closed_loop=False) == pytest.approx(0.5)


def test_simulate_closed_loop_converges_open_loop_diverges():
    _, _, _, K_care, _ = upright_care()
    ref = constant_reference(1.0)
    t_table = np.array([0.0, 1.0])
    K_table = np.vstack([K_care, K_care])
    x0 = np.array([0.05, 0.0, 0.0, 0.0])
    # slowest closed-loop mode about -0.53 1/s (cart position): 12 s brings the state below 1e-3
    out = bl.baseline_simulate(ref, t_table, K_table, x0, 12.0, dt=1e-3, closed_loop=True, l=L, b=B_FRIC, g=G)
    assert out["t"].shape == (12001,) and out["x"].shape == (12001, 4) and out["u"].shape == (12000,)
    assert out["t"][-1] == pytest.approx(12.0)
    np.testing.assert_array_equal(out["x"][0], x0)
    assert np.max(np.abs(out["x"][-1])) < 1e-3
    assert np.max(np.abs(out["x"][-1])) < 0.1 * np.max(np.abs(out["x"][4000]))
    assert np.max(np.abs(out["x"][:, 0])) < 0.1
    out_ol = bl.baseline_simulate(ref, t_table, K_table, x0, 2.0, dt=1e-3, closed_loop=False, l=L, b=B_FRIC, g=G)
    np.testing.assert_array_equal(out_ol["u"], 0.0)
    assert np.max(np.abs(out_ol["x"][:, 0])) > 1.0


def test_simulate_rk4_matches_zoh_discretisation():
    # For a tiny state the plant is linear, x' = A0 x + B0 u, with u held over each step (zero-order
    # hold): exactly x_{k+1} = (Ad + Bd K) x_k with [[Ad, Bd], [0, I]] = expm([[A0, B0], [0, 0]] dt).
    # One RK4 step of the linear part is exact to O(dt^5), so the two agree to high accuracy.
    from scipy.linalg import expm

    A0, B0, _, K_care, _ = upright_care()
    dt = 1e-3
    ref = constant_reference(1.0)
    x0 = np.array([1e-6, 0.0, 0.0, 0.0])
    out = bl.baseline_simulate(ref, [0.0, 1.0], np.vstack([K_care, K_care]), x0, 0.5, dt=dt, l=L, b=B_FRIC, g=G)
    M = np.zeros((5, 5))
    M[:4, :4] = A0
    M[:4, 4:] = B0
    E = expm(M * dt)
    Phi = E[:4, :4] + E[:4, 4:] @ K_care
    x = x0.copy()
    for _ in range(500):
        x = Phi @ x
    np.testing.assert_allclose(out["x"][-1], x, rtol=0, atol=1e-6 * 1e-6)


def test_tvlqr_time_varying_reference_accuracy_and_gain_loop():
    # A smooth swing-like reference (angle from pi to 0 in 2 s); the default RK45 result agrees
    # with a tight DOP853 solution, P stays symmetric, and K is -inv(R) B(t)' P(t) row by row.
    t = np.arange(201) * 0.01
    x1 = 0.5 * np.pi * (1.0 + np.cos(np.pi * t / 2.0))
    x2 = -0.25 * np.pi**2 * np.sin(np.pi * t / 2.0)
    z = np.zeros_like(t)
    ref = bl.PaperReference(t=t, x1=x1, x2=x2, x3=z, x4=z, u=3.0 * np.sin(np.pi * t))
    _, _, S, _, _ = upright_care()
    R = 0.5
    tt, P, K = bl.baseline_tvlqr(ref, Q_PAPER, R, S, 0.0, 2.0, l=L, b=B_FRIC, g=G)
    _, P_ref, _ = bl.baseline_tvlqr(ref, Q_PAPER, R, S, 0.0, 2.0, rtol=1e-11, atol=1e-11, method="DOP853",
                                    l=L, b=B_FRIC, g=G)
    assert tt.shape == (2001,) and tt[0] == 0.0 and tt[-1] == 2.0
    np.testing.assert_allclose(P[-1], S, rtol=0, atol=1e-12 * np.max(np.abs(S)))
    np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-5 * np.max(np.abs(P_ref)))
    np.testing.assert_allclose(P, np.transpose(P, (0, 2, 1)), rtol=0, atol=1e-8 * np.max(np.abs(P)))
    for k in (0, 777, 2000):
        _, Bk = bl.getlinsys(tt[k], ref, L, B_FRIC, G)
        np.testing.assert_allclose(K[k], -(Bk.T @ P[k])[0] / R, rtol=1e-14, atol=1e-12)
