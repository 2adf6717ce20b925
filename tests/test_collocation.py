"""Hermite-Simpson collocation on the paper problem: constraints, dense interpolant, convergence order."""

from __future__ import annotations

import re

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from swingup.errors import ConfigError, NumericalError, ShapeError, SolverError, TransitionInfeasibleError
from swingup.models import System, paper_pendulum
from swingup.trajectory import (
    CollocationOptions,
    HermiteSimpsonReference,
    SampledReference,
    Trajectory,
    TransitionProblem,
    get_transcription,
    paper_problem,
    solve_transition,
)
from swingup.trajectory.refine import DefectReport, dense_defect_report, subdivide_options

MESHES = (25, 50, 100, 200)


@pytest.fixture(scope="module")
def problem() -> TransitionProblem:
    return paper_problem()


@pytest.fixture(scope="module")
def solutions(problem):
    """The paper problem on four uniform meshes (N = 100 is the default one)."""
    return {N: solve_transition(problem, CollocationOptions(n_intervals=N)) for N in MESHES}


@pytest.fixture(scope="module")
def traj(solutions):
    return solutions[100]


def _forward(problem: TransitionProblem, ref: HermiteSimpsonReference) -> np.ndarray:
    """Integrate the plant under the dense u_ref with DOP853, interval by interval (u_ref kinks at knots)."""
    sys_ = problem.system
    x = problem.x0.copy()
    for a, b in zip(ref.t[:-1], ref.t[1:], strict=True):
        sol = solve_ivp(
            lambda t, y: sys_.f(y, ref.evaluate(np.array([t]))[1][0]), (a, b), x, method="DOP853", rtol=1e-12, atol=1e-12
        )
        x = sol.y[:, -1]
    return x


# ---------------------------------------------------------------------------------------- the solution
def test_solver_statistics(traj) -> None:
    st = traj.stats
    assert st.success and st.status == "Solve_Succeeded"
    assert st.iterations > 0 and st.solve_time > 0 and st.total_time >= st.solve_time
    assert st.max_knot_defect < 1e-10
    assert traj.horizon == 2.0 and traj.knots.size == 101


def test_boundary_conditions_are_met_exactly(traj, problem) -> None:
    ref = traj.reference
    np.testing.assert_array_equal(ref.x[0], problem.x0)
    np.testing.assert_array_equal(ref.x[-1], problem.xT)
    np.testing.assert_array_equal(ref.u[0], [0.0])
    np.testing.assert_array_equal(ref.u[-1], [0.0])
    # the interpolant reproduces them up to the rounding of its cubic at s = 1, and holds them outside [0, T]
    for times in ([0.0, 2.0], [-1.0, 3.0]):
        X, U = traj.evaluate(times)
        np.testing.assert_allclose(X, [problem.x0, problem.xT], rtol=0, atol=1e-15)
        np.testing.assert_allclose(U, [[0.0], [0.0]], rtol=0, atol=1e-15)


def test_bounds_hold_at_knots_and_midpoints(traj) -> None:
    ref = traj.reference
    tol = 1e-8
    assert np.all(np.abs(ref.u) <= 25.0 + tol) and np.all(np.abs(ref.u_mid) <= 25.0 + tol)
    assert np.all(np.abs(ref.x[:, 2]) <= 0.5 + tol)
    h = np.diff(ref.t)[:, None]
    Xc = 0.5 * (ref.x[:-1] + ref.x[1:]) + h / 8 * (ref.f[:-1] - ref.f[1:])
    assert np.all(np.abs(Xc[:, 2]) <= 0.5 + tol)
    # the dense interpolant between the nodes stays within the bounds up to the interpolation error
    _, X, U = traj.sample(1e-3)
    assert np.max(np.abs(X[:, 2])) <= 0.5 + 1e-6 and np.max(np.abs(U)) <= 25.0 + 1e-6


def test_knot_defect_recomputed_independently(traj, problem) -> None:
    sys_ = problem.system
    ref = traj.reference
    h = np.diff(ref.t)[:, None]
    F = np.array([sys_.f(x, u) for x, u in zip(ref.x, ref.u, strict=True)])
    np.testing.assert_allclose(ref.f, F, rtol=1e-14, atol=1e-14)
    Xc = 0.5 * (ref.x[:-1] + ref.x[1:]) + h / 8 * (F[:-1] - F[1:])
    Fc = np.array([sys_.f(x, u) for x, u in zip(Xc, ref.u_mid, strict=True)])
    np.testing.assert_allclose(ref.f_mid, Fc, rtol=1e-13, atol=1e-13)
    defect = ref.x[1:] - ref.x[:-1] - h / 6 * (F[:-1] + 4 * Fc + F[1:])
    assert np.max(np.abs(defect)) < 1e-10
    assert np.max(np.abs(defect)) == pytest.approx(traj.stats.max_knot_defect, abs=1e-13)
    # the objective is Simpson's rule of u^2 on the knots and midpoints
    simpson = np.sum(h[:, 0] / 6 * (ref.u[:-1, 0] ** 2 + 4 * ref.u_mid[:, 0] ** 2 + ref.u[1:, 0] ** 2))
    assert traj.stats.objective == pytest.approx(simpson, rel=1e-10)


# ---------------------------------------------------------------------------------------- dense interpolant
def test_dense_interpolant_is_consistent_with_the_transcription(traj, problem) -> None:
    ref = traj.reference
    sys_ = problem.system
    tk = ref.t
    # passes through the knots, with derivative f(x_k, u_k) there
    X, U = ref.evaluate(tk)
    np.testing.assert_allclose(X, ref.x, rtol=0, atol=1e-14)
    np.testing.assert_allclose(U, ref.u, rtol=0, atol=1e-14)
    np.testing.assert_allclose(ref.derivative(tk), sys_.f_many(ref.x, ref.u), rtol=1e-12, atol=1e-12)
    # continuous and C1 at the interior knots: on both sides x(t_k +- d) = x_k +- d f_k + O(d^2)
    # (a jump of the value or of the slope would show up as an error of order 1 or d)
    d = 1e-6
    inner, xk, fk = tk[1:-1], ref.x[1:-1], ref.f[1:-1]
    XL, UL = ref.evaluate(inner - d)
    XR, UR = ref.evaluate(inner + d)
    assert np.max(np.abs(XL - (xk - d * fk))) < 1e-8
    assert np.max(np.abs(XR - (xk + d * fk))) < 1e-8
    uk = ref.u[1:-1]
    assert max(np.max(np.abs(UL - uk)), np.max(np.abs(UR - uk))) < 2e-4  # continuous input (|u'| < 100)
    # one-sided slopes just left and right of the knots (|x''| < 1e3, so a 1e-12 offset moves them by < 1e-9)
    e = 1e-12
    DL, DR = ref.derivative(inner - e), ref.derivative(inner + e)
    assert np.max(np.abs(DL - fk)) < 1e-8 and np.max(np.abs(DR - fk)) < 1e-8
    # at the midpoints: the Hermite midpoint state, the midpoint input and the midpoint dynamics
    h = np.diff(tk)[:, None]
    tm = 0.5 * (tk[:-1] + tk[1:])
    Xm, Um = ref.evaluate(tm)
    np.testing.assert_allclose(Xm, 0.5 * (ref.x[:-1] + ref.x[1:]) + h / 8 * (ref.f[:-1] - ref.f[1:]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(Um, ref.u_mid, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.derivative(tm), ref.f_mid, rtol=0, atol=1e-12)
    # derivative() is the time derivative of evaluate() (central differences of the cubic)
    t = np.linspace(0.013, 1.987, 97)
    e = 1e-6
    fd = (ref.evaluate(t + e)[0] - ref.evaluate(t - e)[0]) / (2 * e)
    np.testing.assert_allclose(ref.derivative(t), fd, rtol=0, atol=1e-6)


def test_dense_defect_shrinks_at_third_order(solutions) -> None:
    """On each interval x_ref' is the quadratic through f_k, f_c, f_{k+1}; the residual ``x_ref' - f(x_ref, u_ref)``
    is then the interpolation error of a quadratic through three points of a smooth function (and ``u_ref``
    is likewise a three-point quadratic), so it is O(h^3). The paper solution keeps every bound inactive
    (|u| <= 7, |x| <= 0.31), so the optimal control is smooth and the order is not reduced by kinks.
    Observed (max over the states): 3.07, 2.82, 2.98 for N = 25 -> 50 -> 100 -> 200."""
    defects = np.array([np.max(solutions[N].dense_defect(1e-4)) for N in MESHES])
    orders = np.log2(defects[:-1] / defects[1:])
    assert np.all((orders > 2.5) & (orders < 3.5)), orders
    assert orders[-1] == pytest.approx(3.0, abs=0.15)
    slope = -np.polyfit(np.log(MESHES), np.log(defects), 1)[0]
    assert slope == pytest.approx(3.0, abs=0.3)
    assert defects[2] < 0.05  # the default mesh


def test_forward_simulation_of_dense_input_converges_at_fourth_order(solutions, problem) -> None:
    """Hermite-Simpson is a 4th-order method: integrating the plant under u_ref (DOP853, tol 1e-12) lands at
    x_ref(T) with an error O(h^4); observed ratios 17.5, 15.9, 16.0. The cart states are exact up to
    rounding, because x4' = u with u_ref a quadratic per interval is integrated exactly by Simpson's rule."""
    errs = []
    for N in MESHES:
        xT = _forward(problem, solutions[N].reference)
        dev = xT - problem.xT
        assert np.max(np.abs(dev[2:])) < 1e-10
        errs.append(np.max(np.abs(dev)))
    errs = np.array(errs)
    orders = np.log2(errs[:-1] / errs[1:])
    assert np.all(orders > 3.5) and np.all(orders < 4.5), orders
    assert errs[-1] < 2e-4


def test_objective_converges(solutions) -> None:
    J = np.array([solutions[N].stats.objective for N in MESHES])
    d = np.abs(np.diff(J))
    assert np.all(d[1:] < d[:-1] / 8)  # 4th order: successive differences shrink by about 16


# ---------------------------------------------------------------------------------------- the paper reference
def test_paper_reference_samples_every_10ms_and_is_linear_between(traj) -> None:
    pref = traj.paper_reference()
    assert isinstance(pref, SampledReference)
    np.testing.assert_allclose(pref.t, np.arange(201) * 0.01, rtol=0, atol=1e-15)
    Xs, Us = traj.evaluate(pref.t)
    np.testing.assert_array_equal(pref.x, Xs)
    np.testing.assert_array_equal(pref.u, Us)
    np.testing.assert_array_equal(pref.breakpoints, pref.t)
    assert pref.horizon == 2.0
    # exact at the sample times
    X, U = pref.evaluate(pref.t)
    np.testing.assert_array_equal(X, pref.x)
    np.testing.assert_array_equal(U, pref.u)
    # linear in between: midpoints are the averages, 3 ms after a sample is 0.7 / 0.3
    Xm, Um = pref.evaluate(pref.t[:-1] + 0.005)
    np.testing.assert_allclose(Xm, 0.5 * (pref.x[:-1] + pref.x[1:]), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Um, 0.5 * (pref.u[:-1] + pref.u[1:]), rtol=1e-12, atol=1e-14)
    X3, _ = pref.evaluate(pref.t[:-1] + 0.003)
    np.testing.assert_allclose(X3, 0.7 * pref.x[:-1] + 0.3 * pref.x[1:], rtol=1e-10, atol=1e-13)
    # ... and therefore not the dense interpolant: the chord misses the curve by about h^2 x'' / 8
    assert np.max(np.abs(Xm - traj.evaluate(pref.t[:-1] + 0.005)[0])) > 1e-4
    # another sample spacing
    coarse = traj.paper_reference(0.05)
    assert coarse.t.size == 41


@pytest.mark.parametrize("bounds", [{"track": 0.25}, {"u_max": 6.5}, {"track": 0.25, "u_max": 6.5}])
def test_active_bounds_are_respected(traj, bounds: dict) -> None:
    """Tighter than the free solution (|x| <= 0.31, |u| <= 7): the bounds become active and hold at the nodes,
    and the optimum cannot be cheaper than the less constrained one (bounded at the nodes: the
    interpolant between them is tests/test_path_bounds.py's)."""
    t = solve_transition(paper_problem(**bounds), CollocationOptions(path_bounds="points"))
    ref = t.reference
    h = np.diff(ref.t)[:, None]
    Xc = 0.5 * (ref.x[:-1] + ref.x[1:]) + h / 8 * (ref.f[:-1] - ref.f[1:])
    x_nodes = np.concatenate([ref.x[:, 2], Xc[:, 2]])
    u_nodes = np.concatenate([ref.u[:, 0], ref.u_mid[:, 0]])
    track, u_max = bounds.get("track", 0.5), bounds.get("u_max", 25.0)
    assert np.max(np.abs(x_nodes)) <= track + 1e-8 and np.max(np.abs(u_nodes)) <= u_max + 1e-8
    if "track" in bounds:
        assert np.max(np.abs(x_nodes)) > track - 1e-6
    if "u_max" in bounds:
        assert np.max(np.abs(u_nodes)) > u_max - 1e-6
    assert t.stats.objective > traj.stats.objective
    assert t.stats.max_knot_defect < 1e-10
    np.testing.assert_array_equal(ref.x[-1], np.zeros(4))


# ---------------------------------------------------------------------------------------- options
def test_cost_scaling_leaves_the_minimiser_unchanged(traj, problem) -> None:
    doubled = problem.replace(running_cost=lambda x, u, p: 2.0 * ca.sumsqr(u))
    t2 = solve_transition(doubled)
    assert t2.stats.objective == pytest.approx(2.0 * traj.stats.objective, rel=1e-8)
    np.testing.assert_allclose(t2.reference.x, traj.reference.x, rtol=0, atol=1e-6)


def test_initial_guess_and_nonuniform_mesh(solutions, problem) -> None:
    warm = solve_transition(problem, CollocationOptions(n_intervals=200, initial_guess=solutions[100]))
    np.testing.assert_allclose(warm.reference.x, solutions[200].reference.x, rtol=0, atol=1e-6)
    s = np.linspace(0.0, 1.0, 101)
    mesh = 2.0 * (s - 0.15 * np.sin(2 * np.pi * s) / (2 * np.pi))  # increasing, denser at both ends
    nu = solve_transition(problem, CollocationOptions(mesh=mesh))
    np.testing.assert_allclose(nu.knots, mesh, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(nu.reference.x[-1], problem.xT)
    assert nu.stats.max_knot_defect < 1e-10
    assert nu.stats.objective == pytest.approx(solutions[200].stats.objective, rel=1e-3)


# ---------------------------------------------------------------------------------------- error paths
def test_too_short_horizon_is_infeasible() -> None:
    with pytest.raises(TransitionInfeasibleError, match=r"no feasible transition found .* T = 0\.2 s, u in \[-25; 25\], x in \[-0\.5, 0\.5\]") as exc:
        solve_transition(paper_problem(T=0.2))
    assert "horizon may be too short for the input and track bounds" in str(exc.value)


def test_a_start_that_stays_in_the_restoration_phase_stops_early() -> None:
    from swingup.pipeline import get_case
    from swingup.pipeline.core import CHAIN_IPOPT

    # infeasible: IPOPT says so after 381 iterations; the chains' option stops it after 25 in restoration
    with pytest.raises(SolverError, match=r"IPOPT stopped in its restoration phase after (\d+) iterations .* T = 0\.2 s") as exc:
        solve_transition(paper_problem(T=0.2), CollocationOptions(ipopt_options=CHAIN_IPOPT))
    assert "start from another guess" in str(exc.value)
    assert int(re.search(r"after (\d+) iterations", str(exc.value)).group(1)) < 100
    quintuple = get_case("quintuple")  # the chains take it, and one swing pattern in their retries
    assert quintuple.collocation.ipopt_options == CHAIN_IPOPT and quintuple.robust.swing_seeds == 1


def test_iteration_limit_is_a_solver_error(problem) -> None:
    with pytest.raises(SolverError, match=r"IPOPT reached its iteration limit \(3 iterations\)"):
        solve_transition(problem, CollocationOptions(n_intervals=30, max_iter=3))


def test_bad_problem_inputs(problem) -> None:
    sys1 = problem.system
    up, down = np.zeros(4), np.array([np.pi, 0.0, 0.0, 0.0])
    track = {"x": (-0.5, 0.5)}
    with pytest.raises(TransitionInfeasibleError, match=r"the start state has x = 0\.7, outside its bounds \[-0\.5, 0\.5\]"):
        TransitionProblem(sys1, [np.pi, 0.0, 0.7, 0.0], up, 2.0, state_bounds=track)
    with pytest.raises(TransitionInfeasibleError, match=r"the end state has x = -0\.6"):
        TransitionProblem(sys1, down, [0.0, 0.0, -0.6, 0.0], 2.0, state_bounds=track)
    with pytest.raises(ShapeError, match="unknown state 'y'; valid names: phi1, dphi1, x, dx"):
        TransitionProblem(sys1, down, up, 2.0, state_bounds={"y": (-1.0, 1.0)})
    with pytest.raises(ShapeError, match="state bound on 'x' needs lower < upper"):
        TransitionProblem(sys1, down, up, 2.0, state_bounds={"x": (0.5, -0.5)})
    with pytest.raises(NumericalError, match="x0 contains NaN"):
        TransitionProblem(sys1, [np.nan, 0.0, 0.0, 0.0], up, 2.0)
    with pytest.raises(ShapeError, match=r"x0 must have shape \(4,\), got \(3,\)"):
        TransitionProblem(sys1, [np.pi, 0.0, 0.0], up, 2.0)
    with pytest.raises(ShapeError, match=r"xT must have shape \(4,\)"):
        TransitionProblem(sys1, down, np.zeros(5), 2.0)
    for T in (0.0, -1.0, np.nan):
        with pytest.raises(ShapeError, match="the horizon T must be a positive number of seconds"):
            TransitionProblem(sys1, down, up, T)
    with pytest.raises(ShapeError, match="u_bounds need lower < upper"):
        TransitionProblem(sys1, down, up, 2.0, u_bounds=(5.0, -5.0))
    with pytest.raises(ShapeError, match="u_bounds contain NaN"):
        TransitionProblem(sys1, down, up, 2.0, u_bounds=(np.nan, 25.0))
    with pytest.raises(ShapeError, match=r"u_bounds must be \(lower, upper\), each a number or 1 numbers"):
        TransitionProblem(sys1, down, up, 2.0, u_bounds=([-1.0, -2.0], [1.0, 2.0]))
    with pytest.raises(TransitionInfeasibleError, match=r"u0 = \[30\.\] lies outside the input bounds"):
        TransitionProblem(sys1, down, up, 2.0, u0=[30.0], u_bounds=(-25.0, 25.0))
    with pytest.raises(ShapeError, match=r"u0 must have shape \(1,\)"):
        TransitionProblem(sys1, down, up, 2.0, u0=[0.0, 0.0])


def test_bad_collocation_options(problem) -> None:
    with pytest.raises(ShapeError, match="n_intervals must be at least 2"):
        CollocationOptions(n_intervals=1)
    with pytest.raises(ShapeError, match="max_iter must be positive"):
        CollocationOptions(max_iter=0)
    with pytest.raises(ShapeError, match=r"the mesh must run from 0 to T = 2\.0"):
        solve_transition(problem, CollocationOptions(mesh=np.linspace(0.0, 1.0, 11)))
    with pytest.raises(ShapeError, match="the mesh must be increasing"):
        solve_transition(problem, CollocationOptions(mesh=np.array([0.0, 1.5, 1.0, 2.0])))
    other = System.from_callable(lambda x, u, p: [x[1], u[0]], states=["q", "dq"], inputs=["F"])
    with pytest.raises(ShapeError, match="paper_problem is defined for the cart-pendulum family"):
        paper_problem(other)
    assert paper_pendulum().n_states == problem.n_states  # the default problem uses the paper preset


# ---------------------------------------------------------------------------------------------- as a registered transcription
def test_hermite_simpson_is_the_registered_member(traj, problem) -> None:
    member = get_transcription("hermite_simpson")
    assert member.options_type is CollocationOptions and set(member.guesses) == {"linear", "smooth", "swing", "rest"}
    assert traj.transcription == "hermite_simpson" and isinstance(traj.reference, HermiteSimpsonReference)
    np.testing.assert_array_equal(traj.knots, traj.reference.t)
    again = member.solve(problem)  # the same NLP (cached), the same numbers as solve_transition
    assert again.stats.objective == traj.stats.objective and again.stats.iterations == traj.stats.iterations


def test_guess_argument_overrides_the_options(solutions, problem) -> None:
    opts = CollocationOptions(n_intervals=200, initial_guess=solutions[100])
    via_options = solve_transition(problem, opts)
    via_argument = solve_transition(problem, CollocationOptions(n_intervals=200, guess="smooth"), guess=solutions[100])
    np.testing.assert_array_equal(via_argument.reference.x, via_options.reference.x)
    assert via_argument.stats.iterations == via_options.stats.iterations
    other = System.from_callable(lambda x, u, p: [x[1], u[0]], states=["q", "dq"], inputs=["F"])
    small = solve_transition(TransitionProblem(other, [0.0, 0.0], [1.0, 0.0], 2.0), CollocationOptions(n_intervals=10))
    with pytest.raises(ShapeError, match=r"the initial guess has 2 states / 1 inputs, the problem 4 / 1: pass a trajectory of the same system"):
        solve_transition(problem, guess=small)
    with pytest.raises(ConfigError, match=r"a guess is a name \(linear, smooth, swing, rest\), a function .* or a Trajectory, got int"):
        solve_transition(problem, guess=3)


def test_the_interpolant_is_held_outside_the_horizon(traj, problem) -> None:
    ref = traj.reference
    np.testing.assert_array_equal(ref.derivative(np.array([-0.5, 2.5])), np.zeros((2, 4)))
    np.testing.assert_allclose(ref.derivative(np.array([0.0, 2.0])), problem.system.f_many(ref.x[[0, -1]], ref.u[[0, -1]]), atol=1e-12)


def test_refinement_stops_at_the_smallest_step(problem) -> None:
    fine = np.linspace(0.0, 2.0, 5001)  # 0.4 ms steps: parts of at least 0.25 ms leave them whole
    ref = SampledReference(t=fine, x=np.zeros((fine.size, 4)), u=np.zeros((fine.size, 1)))
    traj = Trajectory(problem=problem, reference=ref, stats=None)  # type: ignore[arg-type]
    report = dense_defect_report(traj)
    assert subdivide_options(traj, CollocationOptions(), report, 1e-9) is None
    coarse = Trajectory(problem=problem, reference=SampledReference(t=fine[::500], x=np.zeros((11, 4)), u=np.zeros((11, 1))), stats=None)  # type: ignore[arg-type]
    finer = subdivide_options(coarse, CollocationOptions(n_intervals=10), dense_defect_report(coarse), 1.0)
    np.testing.assert_allclose(finer.mesh, np.linspace(0.0, 2.0, 21), rtol=0, atol=1e-15)


def test_hermite_simpson_refines_by_its_defect_order(problem) -> None:
    t = np.linspace(0.0, 2.0, 11)
    coarse = Trajectory(problem=problem, reference=SampledReference(t=t, x=np.zeros((11, 4)), u=np.zeros((11, 1))), stats=None)  # type: ignore[arg-type]
    e = np.full(10, 3.0e-2)
    report = DefectReport(absolute=np.zeros(4), scale=np.ones(4), relative=np.zeros(4), per_interval=e, max_relative=3.0e-2)
    # 30 times the tolerance at order 3, aiming at half of it: (60)^(1/3) = 3.9, so 4 parts (halving: 3)
    finer = get_transcription("hermite_simpson").refine(coarse, CollocationOptions(n_intervals=10), report, 1e-3)
    np.testing.assert_allclose(finer.mesh, np.linspace(0.0, 2.0, 41), rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------------------------- warm starts
def test_multipliers_are_carried_to_a_finer_mesh() -> None:
    from swingup.trajectory.transcription.hermite_simpson import HSMultipliers

    # two intervals of 1 s and 2 s, one state: each interval's rows are its defect, then one path row
    old = HSMultipliers(
        t=np.array([0.0, 1.0, 3.0]),
        x=np.array([[1.0], [3.0], [2.0]]),  # a density of 2 per second: knot weights 0.5, 1.5, 1
        u=np.array([[0.5], [1.5], [1.0]]),  # a density of 1
        uc=np.array([[4.0], [8.0]]),  # 4 per second
        rows=np.array([[10.0, 4.0], [20.0, 6.0]]),
    )
    new = old.on_mesh(np.array([0.0, 0.5, 1.0, 2.0, 3.0]), 1)  # each interval halved
    # knot weights 0.25, 0.5, 0.75, 1, 0.5 times the densities
    np.testing.assert_allclose(new.x[:, 0], [0.5, 1.0, 1.5, 2.0, 1.0], rtol=1e-15)
    np.testing.assert_allclose(new.u[:, 0], [0.25, 0.5, 0.75, 1.0, 0.5], rtol=1e-15)
    np.testing.assert_allclose(new.uc[:, 0], [2.0, 2.0, 4.0, 4.0], rtol=1e-15)
    # a defect's multiplier (the costate) is kept, a path row's halves with its interval
    np.testing.assert_allclose(new.rows, [[10.0, 2.0], [10.0, 2.0], [20.0, 3.0], [20.0, 3.0]], rtol=1e-15)


def test_a_solve_from_its_own_solution_starts_warm(traj, problem) -> None:
    assert traj.duals is not None
    warm = solve_transition(problem, CollocationOptions(), guess=traj)
    cold = solve_transition(problem, CollocationOptions(warm_start=False), guess=traj)
    assert warm.stats.iterations <= 2 < cold.stats.iterations
    assert warm.stats.objective == pytest.approx(traj.stats.objective, rel=1e-10)
    # another horizon: the multipliers do not apply, the start is cold whatever the option says
    longer = problem.replace(T=2.5)
    np.testing.assert_equal(
        solve_transition(longer, CollocationOptions(), guess=traj).stats.iterations,
        solve_transition(longer, CollocationOptions(warm_start=False), guess=traj).stats.iterations,
    )


def test_a_refinement_pass_starts_warm_in_the_same_optimum() -> None:
    from swingup.trajectory import RetryOptions, solve_robust

    p = paper_problem(u_max=6.5)  # the input bound active: a cold start leaves it and comes back
    runs = {
        w: solve_robust(p, CollocationOptions(n_intervals=50, warm_start=w), RetryOptions(defect_tol=1e-3)) for w in (True, False)
    }
    passes = {w: [a.iterations for a in r.attempts if a.stage == "refine"] for w, r in runs.items()}
    assert len(passes[True]) == len(passes[False]) >= 1
    assert sum(passes[True]) < sum(passes[False]) / 2
    assert runs[True].report.met_tolerance and runs[True].duals is not None
    assert runs[True].stats.objective == pytest.approx(runs[False].stats.objective, rel=1e-8)


def test_the_assembly_patterns_match_casadis_triplets() -> None:
    from swingup.trajectory.nlp import sparsity_triplet, sum_matrix

    rng = np.random.default_rng(3)
    rows, cols = rng.integers(0, 40, 500), rng.integers(0, 30, 500)  # with repeated entries
    sp, mapping = sparsity_triplet(40, 30, rows, cols)
    ref = ca.Sparsity.triplet(40, 30, [int(v) for v in rows], [int(v) for v in cols], True)
    assert sp == ref[0] and sp.nnz() < 500
    np.testing.assert_array_equal(mapping, np.asarray(ref[1]))
    targets = rng.integers(0, 12, 50)
    M = sum_matrix(12, targets)
    v = rng.standard_normal(50)
    expected = np.zeros(12)
    np.add.at(expected, targets, v)
    np.testing.assert_allclose(np.asarray(ca.mtimes(M, ca.DM(v))).reshape(-1), expected, rtol=1e-15, atol=1e-15)
