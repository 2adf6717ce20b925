"""The 2-DOF controller: sign convention, angle wrapping, table lookup, hold after T, compiled twin."""

from __future__ import annotations

import numpy as np
import pytest

from swingup.control import TwoDofController
from swingup.control.tables import lookup_row
from swingup.errors import ShapeError
from swingup.lqr import equilibrium_lqr
from swingup.models import paper_pendulum
from swingup.simulation import simulate
from swingup.simulation.ideal import closed_loop_step_function

PAPER_Q = np.diag([10.0, 10.0, 50.0, 180.0])


def _toy(N: int = 5, T: float = 1.0) -> TwoDofController:
    """n = 3 (first state an angle), m = 2; every table distinct and linear in time."""
    t = np.linspace(0.0, T, N)
    x_ref = np.column_stack([0.1 * t, 1.0 + t, -t])
    u_ref = np.column_stack([np.cos(t), 2.0 * t])
    K = np.stack([np.array([[1.0, 2.0, 3.0], [-1.0, 0.5, 4.0]]) * (1.0 + tk) for tk in t])
    return TwoDofController(t, x_ref, u_ref, K, np.array([True, False, False]))


# ---------------------------------------------------------------------------------------- sign convention
def test_command_is_u_ref_plus_K_times_error() -> None:
    c = _toy()
    x = np.array([0.3, -0.2, 1.1])
    xr, ur, K = c.x_ref[2], c.u_ref[2], c.K[2]
    u = c(c.t[2], x)
    np.testing.assert_allclose(u, ur + K @ (x - xr), rtol=1e-14)
    assert u.shape == (2,)
    # K is (m, n): the second input uses the second row
    e = x - xr
    assert u[1] == pytest.approx(ur[1] + K[1, 0] * e[0] + K[1, 1] * e[1] + K[1, 2] * e[2], rel=1e-14)
    # on the reference the command is the feed-forward
    np.testing.assert_allclose(c(c.t[2], xr), ur, rtol=0, atol=1e-15)


def test_paper_gain_sign_pushes_the_cart_under_the_rod() -> None:
    sys1 = paper_pendulum()
    res = equilibrium_lqr(sys1, np.zeros(4), [0.0], PAPER_Q, 1.0)
    A, B = sys1.linearize(np.zeros(4), [0.0])
    # K = -R^-1 B^T S and A + B K is stable (u = K (x - x_ref))
    np.testing.assert_allclose(res.K, -(B.T @ res.S), rtol=1e-14)
    assert np.all(np.linalg.eigvals(A + B @ res.K).real < 0)
    # phi > 0 puts the rod's end at x - 2 l sin(phi) < x: the cart must accelerate toward -x
    t = np.array([0.0, 1.0])
    c = TwoDofController(t, np.zeros((2, 4)), np.zeros((2, 1)), np.repeat(res.K[None], 2, 0), sys1.angle_mask)
    assert c(0.5, np.array([0.05, 0.0, 0.0, 0.0]))[0] < 0


# ---------------------------------------------------------------------------------------- wrapping
@pytest.mark.parametrize(
    ("raw", "wrapped"),
    [
        (2 * np.pi - 0.1, -0.1),
        (-(2 * np.pi - 0.1), 0.1),
        (np.pi, np.pi),
        (-np.pi, np.pi),
        (3 * np.pi, np.pi),
        (4 * np.pi + 0.2, 0.2),
        (np.pi + 1e-9, -np.pi + 1e-9),
        (0.3, 0.3),
    ],
)
def test_angle_errors_wrap_to_minus_pi_pi(raw: float, wrapped: float) -> None:
    c = _toy()
    xr = c.x_ref[0]
    x = xr + np.array([raw, raw, 0.0])
    e = c.error(x, xr)
    assert e[0] == pytest.approx(wrapped, abs=1e-12)
    assert -np.pi < e[0] <= np.pi
    assert e[1] == pytest.approx(raw, rel=1e-15)  # not an angle: not wrapped
    # the command sees the wrapped error, in Python and in the compiled simulation step
    x_eq = xr + np.array([wrapped, raw, 0.0])
    np.testing.assert_allclose(c(0.0, x), c(0.0, x_eq), rtol=0, atol=1e-11)
    sys1 = paper_pendulum()
    step = closed_loop_step_function(sys1)
    K = np.array([[-3.0, 0.0, 0.0, 0.0]])
    _, u = step(np.array([raw, 0, 0, 0]), np.zeros(4), [0.5], K.T.reshape(-1), sys1.param_values, 1e-3, 1.0, [-np.inf], [np.inf])
    assert float(u) == pytest.approx(0.5 - 3.0 * wrapped, abs=1e-11)


# ---------------------------------------------------------------------------------------- lookup
def test_lookup_row_rule() -> None:
    assert lookup_row(0.0, 0.0, 0.25, 5) == (0, 0.0)
    assert lookup_row(-3.0, 0.0, 0.25, 5) == (0, 0.0)
    assert lookup_row(float("nan"), 0.0, 0.25, 5) == (0, 0.0)
    assert lookup_row(0.5, 0.0, 0.25, 5) == (2, 0.0)
    i, w = lookup_row(0.6, 0.0, 0.25, 5)
    assert i == 2 and w == pytest.approx(0.4, rel=1e-12)
    assert lookup_row(1.0, 0.0, 0.25, 5) == (4, 0.0)
    assert lookup_row(7.0, 0.0, 0.25, 5) == (4, 0.0)


def test_tables_interpolate_linearly_between_rows() -> None:
    c = _toy()
    t = 0.25 * 1 + 0.25 * 0.3  # 30 % of the way from row 1 to row 2
    xr, ur, K = c.tables_at(t)
    np.testing.assert_allclose(xr, 0.7 * c.x_ref[1] + 0.3 * c.x_ref[2], rtol=1e-13)
    np.testing.assert_allclose(ur, 0.7 * c.u_ref[1] + 0.3 * c.u_ref[2], rtol=1e-13)
    np.testing.assert_allclose(K, 0.7 * c.K[1] + 0.3 * c.K[2], rtol=1e-13)
    x = np.array([0.2, 0.0, 0.4])
    np.testing.assert_allclose(c(t, x), ur + K @ c.error(x, xr), rtol=1e-13)
    # the vectorised lookup agrees with the scalar one everywhere, grid points and outside included
    tq = np.concatenate([[-0.5, 0.0], np.linspace(0.0, 1.0, 37), [0.25, 1.0, 1.0 + 1e-9, 3.0]])
    Xs, Us, Ks = c.sample(tq)
    for k, tk in enumerate(tq):
        xr_k, ur_k, K_k = c.tables_at(tk)
        np.testing.assert_allclose(Xs[k], xr_k, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(Us[k], ur_k, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(Ks[k], K_k, rtol=1e-14, atol=1e-15)


def test_reference_and_gain_are_held_outside_the_grid() -> None:
    c = _toy()
    x = np.array([0.2, 0.0, 0.4])
    for t in (1.0, 1.5, 100.0):
        xr, ur, K = c.tables_at(t)
        np.testing.assert_array_equal(xr, c.x_ref[-1])
        np.testing.assert_array_equal(ur, c.u_ref[-1])
        np.testing.assert_array_equal(K, c.K[-1])
        np.testing.assert_allclose(c(t, x), c.u_ref[-1] + c.K[-1] @ c.error(x, c.x_ref[-1]), rtol=1e-14)
    for t in (-1.0, 0.0):
        np.testing.assert_array_equal(c.tables_at(t)[2], c.K[0])
    assert c.horizon == 1.0 and c.dt == 0.25 and c.n_states == 3 and c.n_inputs == 2


def test_gain_after_horizon_is_the_care_gain(paper_design) -> None:
    d = paper_design
    c = d.controller()
    care = equilibrium_lqr(d.system, d.case.problem.xT, [0.0], d.case.Q, d.case.R)
    np.testing.assert_allclose(d.gains.K[-1], care.K, rtol=1e-12)
    np.testing.assert_allclose(c.tables_at(2.0)[2], care.K, rtol=1e-12)
    np.testing.assert_allclose(c.tables_at(3.7)[2], care.K, rtol=1e-12)
    np.testing.assert_allclose(c.tables_at(3.7)[0], d.case.problem.xT, rtol=0, atol=1e-15)
    np.testing.assert_allclose(c.tables_at(3.7)[1], [0.0], rtol=0, atol=1e-15)
    # and the gains do vary along the swing-up
    assert np.max(np.abs(d.gains.K[0] - care.K)) > 1.0


def test_feed_forward_only_and_saturation() -> None:
    c = _toy()
    x = np.array([0.2, 5.0, -3.0])
    ff = TwoDofController(c.t, c.x_ref, c.u_ref, c.K, c.angle_mask, feedback=False)
    np.testing.assert_array_equal(ff(0.5, x), c.tables_at(0.5)[1])
    sat = TwoDofController(c.t, c.x_ref, c.u_ref, c.K, c.angle_mask, u_min=[-1.0, -2.0], u_max=[1.0, 2.0])
    raw = c(0.5, x)
    np.testing.assert_array_equal(sat(0.5, x), np.clip(raw, [-1.0, -2.0], [1.0, 2.0]))
    assert np.any(np.abs(raw) > [1.0, 2.0])  # the clip is active in this example


# ---------------------------------------------------------------------------------------- compiled twin
@pytest.mark.parametrize("u_max", [None, 5.0])
def test_simulation_controller_matches_python_controller(paper_design, u_max: float | None) -> None:
    d = paper_design
    lim = None if u_max is None else ([-u_max], [u_max])
    c = TwoDofController.from_schedule(d.gains, u_min=None if lim is None else lim[0], u_max=None if lim is None else lim[1])
    x0 = np.array([np.pi + 0.3, 1.0, 0.05, 0.0])  # off the reference, so the feedback term is active
    res = simulate(d.system, c, x0=x0, t_end=3.0)
    u_py = np.array([c(tk, xk) for tk, xk in zip(res.t, res.x, strict=True)])
    np.testing.assert_allclose(res.u, u_py, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(res.u[:, 0] - res.u_ref[:, 0])[100:]) > 0.5  # the feedback is doing work in this run
    xr, ur, _ = c.sample(res.t)
    np.testing.assert_array_equal(res.x_ref, xr)
    np.testing.assert_array_equal(res.u_ref, ur)
    if u_max is not None:
        assert np.max(np.abs(res.u)) == u_max  # the saturation is active, in both implementations


# ---------------------------------------------------------------------------------------- bad inputs
def test_bad_controller_tables() -> None:
    t = np.linspace(0.0, 1.0, 5)
    xr, ur, K, mask = np.zeros((5, 2)), np.zeros((5, 1)), np.zeros((5, 1, 2)), np.array([True, False])
    with pytest.raises(ShapeError, match="uniform, increasing time grid"):
        TwoDofController(np.array([0.0, 0.1, 0.3, 0.6, 1.0]), xr, ur, K, mask)
    with pytest.raises(ShapeError, match="at least 2 points"):
        TwoDofController(np.array([0.0]), xr[:1], ur[:1], K[:1], mask)
    with pytest.raises(ShapeError, match=r"K must have shape \(5, 1, 2\)"):
        TwoDofController(t, xr, ur, np.zeros((5, 2, 1)), mask)
    with pytest.raises(ShapeError, match=r"x_ref must have shape \(5, n\)"):
        TwoDofController(t, np.zeros((4, 2)), ur, K, mask)
    with pytest.raises(ShapeError, match=r"u_ref must have shape \(5, m\)"):
        TwoDofController(t, xr, np.zeros((3, 1)), K, mask)
    with pytest.raises(ShapeError, match="angle_mask must have 2 entries"):
        TwoDofController(t, xr, ur, K, np.array([True]))
    bad = K.copy()
    bad[2, 0, 1] = np.nan
    with pytest.raises(ShapeError, match="K contains NaN or Inf"):
        TwoDofController(t, xr, ur, bad, mask)
    with pytest.raises(ShapeError, match=r"u_min must have shape \(1,\)"):
        TwoDofController(t, xr, ur, K, mask, u_min=[-1.0, -1.0])
