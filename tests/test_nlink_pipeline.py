"""Double and triple pendulum through the whole pipeline: robust collocation, TV-LQR, closed loop."""

from __future__ import annotations

import numpy as np
import pytest

from swingup.errors import ConfigError, SolverError
from swingup.lqr import tvlqr
from swingup.models import double_pendulum
from swingup.pipeline import Case, design, get_case
from swingup.trajectory import CollocationOptions, RobustOptions, RobustTrajectory, solve_robust, solve_transition
from swingup.trajectory.guesses import GUESSES, rate_pairs
from swingup.trajectory.refine import MAX_PARTS, dense_defect_report, refine_mesh
from swingup.trajectory.transitions import equilibrium_transition, link_state


@pytest.mark.slow
@pytest.mark.parametrize("name", ["double", "triple"])
def test_swingup_closed_loop_succeeds_open_loop_fails(name, request):
    d = request.getfixturevalue(f"{name}_design")
    traj = d.trajectory
    assert isinstance(traj, RobustTrajectory)
    rep = traj.report
    assert rep.met_tolerance and rep.defect.max_relative <= rep.defect_tol
    # the dense reference check is independent of the report: recompute it
    assert dense_defect_report(traj).max_relative == pytest.approx(rep.defect.max_relative)
    assert traj.stats.max_knot_defect < 1e-8
    closed = d.simulate()
    opened = d.simulate(closed_loop=False)
    assert closed.success
    assert not opened.success
    # upright at the end: every link angle within 1 mrad of 0 (mod 2 pi)
    n_links = int(d.system.info["n_links"])
    ang = np.angle(np.exp(1j * closed.x[-1, [2 * i for i in range(n_links)]]))
    assert np.all(np.abs(ang) < 1e-3)


@pytest.mark.parametrize("name", ["double", "triple"])
def test_riccati_rk4_matches_scipy_with_large_gains(name, request):
    d = request.getfixturevalue(f"{name}_design")
    g = d.gains
    assert np.max(np.abs(g.K)) > 100.0  # gains in the hundreds (thousands for the triple)
    # an independent integrator (DOP853, piecewise between the reference's breakpoints)
    ref = tvlqr(d.system, d.reference, d.case.Q, d.case.R, S=g.S, t_grid=g.t[::50], method="scipy", rtol=1e-10)
    K = g.K[::50]
    assert np.max(np.abs(K - ref.K)) / np.max(np.abs(ref.K)) < 1e-6
    # and the accuracy the issue asks for: each gain component, relative to its own largest magnitude,
    # against the same sweep at a tenth of the step (4th order: 1e-4 of the error)
    fine = tvlqr(d.system, d.reference, d.case.Q, d.case.R, S=g.S, max_step=g.info.get("max_step", 2.5e-4) / 10)
    assert np.max(np.abs(g.K - fine.K) / np.max(np.abs(fine.K), axis=0)) < 1e-8


def test_attempts_are_reported_and_cached_solver_reused(double_design):
    case = get_case("double")
    again = solve_robust(case.problem, case.collocation, case.robust, transcription=case.transcription)
    starts = [a for a in again.attempts if a.stage == "multistart"]
    assert [a.detail for a in starts] == ["linear", "smooth", "swing seed=0"]
    assert any(a.success and a.iterations > 0 for a in starts)
    np.testing.assert_allclose(again.reference.x, double_design.trajectory.reference.x, atol=1e-8)
    assert "multistart[linear]" in again.report.summary()


def test_other_transitions_by_start_and_end_states():
    sys2 = double_pendulum()
    Q = np.diag([10.0, 1.0, 10.0, 1.0, 50.0, 1.0])
    for start, end, T in [(("up", "down"), "up", 2.0), ("up", "down", 2.5)]:
        prob = equilibrium_transition(sys2, start, end, T=T)
        case = Case(
            name="t", problem=prob, Q=Q, R=np.eye(1), t_end=T + 2.0,
            collocation=CollocationOptions(n_intervals=int(round(T / 0.02))), robust=RobustOptions(),
        )
        d = design(case)
        np.testing.assert_allclose(d.trajectory.reference.x[0], link_state(sys2, start))
        np.testing.assert_allclose(d.trajectory.reference.x[-1], link_state(sys2, end))
        assert d.trajectory.report.met_tolerance
        assert d.simulate().success
        assert not d.simulate(closed_loop=False).success


def test_all_attempts_failing_raises_with_listing():
    # 0.3 s is far too short for a swing-up with |u| <= 25: every attempt fails
    prob = equilibrium_transition(double_pendulum(), "down", "up", T=0.3)
    ro = RobustOptions(guesses=("linear",), swing_seeds=0, continuation_T=(1.2,), max_iter=30)
    with pytest.raises(SolverError, match=r"(?s)no attempt converged.*guess\[linear\].*continuation_T"):
        solve_robust(prob, CollocationOptions(n_intervals=20), ro)


def test_refine_mesh_subdivides_uniformly():
    mesh = np.linspace(0.0, 1.0, 5)
    out = refine_mesh(mesh, np.array([0.0, 0.2, 0.0, 0.0]), tol=0.1)
    np.testing.assert_allclose(out, np.linspace(0.0, 1.0, 9))
    out3 = refine_mesh(mesh, np.array([0.0, 0.5, 0.0, 0.0]), tol=0.1)
    assert out3.size == 13


def test_refine_mesh_by_the_defect_order_meets_the_tolerance_in_one_pass():
    mesh = np.linspace(0.0, 1.0, 5)
    e = np.array([0.0, 3.0e-2, 0.0, 0.0])
    # aiming at tol / 2 with a defect falling as h^3: 3 parts leave 2 * 30 / 27 > 1, 4 parts 60 / 64 < 1;
    # the intervals without a defect stay whole
    expected = np.concatenate([[0.0], 0.25 + 0.25 * np.arange(5) / 4, [0.75, 1.0]])
    np.testing.assert_allclose(refine_mesh(mesh, e, tol=1e-3, order=3), expected)
    assert refine_mesh(mesh, e, tol=1e-3).size == 13  # without the order: every interval in 3 parts
    # each interval by its own defect: 5e-3 -> ceil(10^(1/3)) = 3 parts, 6e-4 -> ceil(1.2^(1/3)) = 2,
    # 4e-4 (within tol / 2) stays whole, NaN and 1e3 -> MAX_PARTS
    sizes = np.diff(refine_mesh(mesh, np.array([5e-3, 6e-4, 4e-4, np.nan]), tol=1e-3, order=3))
    np.testing.assert_allclose(sizes, np.repeat([0.25 / 3, 0.125, 0.25, 0.25 / MAX_PARTS], [3, 2, 1, MAX_PARTS]))
    assert refine_mesh(mesh, np.array([0.0, 1e3, 0.0, 0.0]), tol=1e-3, order=3).size == 4 + MAX_PARTS


def test_a_graded_refinement_splits_the_neighbours_too():
    mesh = np.linspace(0.0, 5.0, 6)
    e = np.array([0.0, 0.0, 1e3, 0.0, 0.0])  # the middle interval into MAX_PARTS = 6, the others whole
    assert refine_mesh(mesh, e, tol=1e-3, order=3).size == 5 + MAX_PARTS
    # steps within a factor 2 of their neighbours: 1/6 beside 1 -> 3 parts (1/3), then 2 (1/2), then stop
    expected = np.concatenate([np.linspace(0.0, 1.0, 3), np.linspace(1.0, 2.0, 4)[1:], np.linspace(2.0, 3.0, 7)[1:],
                               np.linspace(3.0, 4.0, 4)[1:], np.linspace(4.0, 5.0, 3)[1:]])
    np.testing.assert_allclose(refine_mesh(mesh, e, tol=1e-3, order=3, grade=2.0), expected, rtol=0, atol=1e-15)
    with pytest.raises(ConfigError, match="grade must exceed 1"):
        refine_mesh(mesh, e, tol=1e-3, order=3, grade=1.0)


def test_guesses_keep_boundaries_and_rates_are_consistent():
    prob = equilibrium_transition(double_pendulum(), "down", "up", T=2.0)
    mesh = np.linspace(0.0, 2.0, 201)
    assert rate_pairs(prob.system) == [(0, 1), (2, 3), (4, 5)]
    for name, g in GUESSES.items():
        X, U, Uc = g(prob, mesh)
        np.testing.assert_allclose(X[0], prob.x0)
        np.testing.assert_allclose(X[-1], prob.xT)
        assert U.shape == (201, 1) and Uc.shape == (200, 1)
        if name != "linear":  # rates are the derivative of the positions
            dphi = np.gradient(X[:, 0], mesh)
            assert np.max(np.abs(dphi - X[:, 1])[5:-5]) < 2e-2 * max(1.0, np.max(np.abs(X[:, 1])))


def test_bad_options_raise():
    with pytest.raises(ConfigError, match="unknown guesses"):
        RobustOptions(guesses=("nope",))
    with pytest.raises(ConfigError, match="exceed 1"):
        RobustOptions(continuation_T=(0.5,))
    with pytest.raises(ConfigError, match="up, down"):
        link_state(double_pendulum(), ("up", "sideways"))
    with pytest.raises(ConfigError, match="same equilibrium"):
        equilibrium_transition(double_pendulum(), "up", "up")


def test_scaled_and_unscaled_solutions_satisfy_the_same_problem():
    prob = equilibrium_transition(double_pendulum(), ("up", "down"), "up", T=2.0)
    a = solve_transition(prob, CollocationOptions(n_intervals=60))
    b = solve_transition(prob, CollocationOptions(n_intervals=60, scaling=False, initial_guess=a))
    assert a.stats.max_knot_defect < 1e-8 and b.stats.max_knot_defect < 1e-8
    # started from a's optimum, the unscaled solve stays at it
    assert b.stats.objective == pytest.approx(a.stats.objective, rel=1e-6)
