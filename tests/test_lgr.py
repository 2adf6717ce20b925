"""The Legendre-Gauss-Radau transcription: nodes, matrices, convergence and hp refinement."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.polynomial import legendre as npleg

from swingup import paper_pendulum
from swingup.errors import ShapeError
from swingup.trajectory import (
    LGROptions,
    LGRReference,
    RetryOptions,
    TransitionProblem,
    get_transcription,
    paper_problem,
    solve_robust,
)
from swingup.trajectory.refine import dense_defect_report
from swingup.trajectory.transcription.lgr import (
    hp_refine,
    lgr_differentiation_matrix,
    lgr_nodes,
    lgr_support,
)


@pytest.mark.parametrize("N", [1, 2, 3, 5, 8, 12, 20])
def test_lgr_nodes_are_the_roots_of_p_n_minus_1_plus_p_n_and_weights_integrate_exactly(N):
    tau, w = lgr_nodes(N)
    assert tau[0] == -1.0 and np.all(np.diff(tau) > 0) and tau[-1] < 1.0
    # P_{N-1} + P_N vanishes at every node (closed form of the LGR points)
    c = np.zeros(N + 1)
    c[N - 1] = c[N] = 1.0
    assert np.max(np.abs(npleg.legval(tau, c))) < 1e-12
    # closed-form weights: w_1 = 2 / N^2, w_i = (1 - tau_i) / (N^2 P_{N-1}(tau_i)^2)
    pn1 = npleg.legval(tau, np.eye(N)[N - 1])
    closed = (1.0 - tau) / (N**2 * pn1**2)
    closed[0] = 2.0 / N**2
    np.testing.assert_allclose(w, closed, rtol=1e-12, atol=1e-15)
    # exact for monomials up to degree 2N - 2: int_{-1}^{1} t^k dt = (1 - (-1)^(k+1)) / (k + 1)
    for k in range(2 * N - 1):
        assert abs(np.sum(w * tau**k) - (1 - (-1) ** (k + 1)) / (k + 1)) < 1e-13


@pytest.mark.parametrize("N", [2, 3, 4, 7, 10, 15])
def test_differentiation_matrix_is_exact_on_polynomials_up_to_degree_n(N):
    s = lgr_support(N)
    D = lgr_differentiation_matrix(N)
    assert D.shape == (N, N + 1)
    np.testing.assert_allclose(D.sum(axis=1), 0.0, atol=1e-12)  # constants
    for k in range(1, N + 1):  # d/dt t^k = k t^(k-1) at the collocation points
        np.testing.assert_allclose(D @ s**k, k * s[:-1] ** (k - 1), atol=1e-10 * N**2)
    # and not on degree N + 1 (the polynomial has degree N)
    assert np.max(np.abs(D @ s ** (N + 1) - (N + 1) * s[:-1] ** N)) > 1e-6


def test_bad_degrees_are_refused():
    with pytest.raises(ShapeError, match="degree"):
        LGROptions(degree=2, min_degree=3)
    with pytest.raises(ShapeError, match="one per interval"):
        get_transcription("lgr").solve(paper_problem(), LGROptions(n_intervals=4, degrees=(3, 3)))
    with pytest.raises(ShapeError, match="number of LGR points"):
        lgr_nodes(0)


def _smooth_problem() -> TransitionProblem:
    """The paper's pendulum, hanging, moved by 0.2 m in 1 s, inputs free at the ends and no bound
    active: an analytic optimum."""
    sys_ = paper_pendulum()
    x0 = np.array([np.pi, 0.0, 0.0, 0.0])
    return TransitionProblem(system=sys_, x0=x0, xT=x0 + [0.0, 0.0, 0.2, 0.0], T=1.0, u0=None, uT=None)


def test_dense_defect_converges_exponentially_with_the_degree_on_a_smooth_problem():
    member = get_transcription("lgr")
    prob = _smooth_problem()
    defects, objectives = [], []
    for N in (5, 7, 9, 11, 13):
        tr = member.solve(prob, LGROptions(n_intervals=4, degree=N, min_degree=3, max_degree=13, scaling=False))
        defects.append(dense_defect_report(tr).max_relative)
        objectives.append(tr.stats.objective)
    d = np.array(defects)
    # each two degrees more gains at least a factor 20: a geometric (spectral) rate, not a power of h
    assert np.all(d[1:] < d[:-1] / 20), d
    assert d[-1] < 1e-7
    assert abs(objectives[-1] - objectives[-2]) < 1e-8 * abs(objectives[-1])


def test_reference_boundaries_interpolation_and_protocol():
    member = get_transcription("lgr")
    prob = paper_problem()
    tr = member.solve(prob, LGROptions(n_intervals=12, degree=6))
    ref = tr.reference
    assert isinstance(ref, LGRReference) and tr.transcription == "lgr"
    X, U = ref.evaluate(np.array([0.0, prob.T]))
    np.testing.assert_array_equal(X[0], prob.x0)
    np.testing.assert_array_equal(X[1], prob.xT)
    np.testing.assert_array_equal(U[:, 0], [0.0, 0.0])
    assert ref.horizon == prob.T and np.array_equal(ref.breakpoints, tr.knots)
    # held outside [0, T], derivative zero there
    Xo, _ = ref.evaluate(np.array([-1.0, prob.T + 1.0]))
    np.testing.assert_array_equal(Xo, X)
    np.testing.assert_array_equal(ref.derivative(np.array([-1.0, prob.T + 1.0])), 0.0)
    # the derivative is the derivative of the evaluated state (central differences inside intervals)
    t = np.linspace(0.05, prob.T - 0.05, 37)
    t = t[np.min(np.abs(t[:, None] - tr.knots[None, :]), axis=1) > 1e-4]  # not across a knot
    e = 1e-6
    fd = (ref.evaluate(t + e)[0] - ref.evaluate(t - e)[0]) / (2 * e)
    np.testing.assert_allclose(ref.derivative(t), fd, atol=1e-5 * np.max(np.abs(fd)))
    # the knot defect is what the solver saw, and the track bound holds on the 1 ms grid
    assert tr.stats.max_knot_defect < 1e-8
    _, Xs, Us = tr.sample(1e-3)
    assert np.max(np.abs(Xs[:, prob.system.state_index("x")])) <= 0.5 + 1e-3
    assert np.max(np.abs(Us)) <= 25.0 + 1e-6


def test_objective_agrees_with_hermite_simpson_on_the_paper_case():
    prob = paper_problem()
    ro = RetryOptions(defect_tol=1e-3)
    lgr = solve_robust(prob, LGROptions(n_intervals=16, degree=5), ro, transcription="lgr")
    hs = solve_robust(prob, None, ro)
    assert lgr.report.met_tolerance and hs.report.met_tolerance
    assert abs(lgr.stats.objective - hs.stats.objective) < 1e-3 * hs.stats.objective


def test_hp_refinement_splits_where_the_track_bound_becomes_active_and_raises_the_degree_elsewhere():
    member = get_transcription("lgr")
    prob = paper_problem(track=0.25)  # the paper's swing-up uses 0.3 m of the track: bound it below that
    opts = LGROptions(n_intervals=8, degree=5, path_bounds="points")  # the bound active at the points themselves
    tr = member.solve(prob, opts)
    ref = tr.reference
    i = prob.system.state_index("x")
    rep = dense_defect_report(tr)
    tol = 1e-4
    new = hp_refine(tr, opts, rep, tol)
    assert new is not None and new.degrees is not None
    # the intervals where the track bound is active at some points but not at all of them
    switching = []
    for k in range(ref.knots.size - 1):
        a, N = ref._start[k], ref.degrees[k]
        act = np.abs(np.abs(ref.x[a : a + N + 1, i]) - 0.25) <= 1e-6
        if act.any() and not act.all() and rep.per_interval[k] > tol:
            switching.append(k)
    assert switching, "the optimum uses the track bound"
    for k in switching:  # split inside the interval, at the switch
        inside = new.mesh[(new.mesh > ref.knots[k] + 1e-9) & (new.mesh < ref.knots[k + 1] - 1e-9)]
        assert inside.size == 1
    # a failing interval without a switch keeps its boundaries and gets a higher degree
    smooth = [k for k in range(ref.knots.size - 1) if rep.per_interval[k] > tol and k not in switching]
    assert smooth
    for k in smooth:
        j = int(np.flatnonzero(np.isclose(new.mesh, ref.knots[k]))[0])
        if np.isclose(new.mesh[j + 1], ref.knots[k + 1]):
            assert new.degrees[j] > ref.degrees[k]
        else:  # the degree would pass max_degree: split into equal parts of min_degree
            assert all(d == new.min_degree for d in new.degrees[j : j + 2])
    # an interval that meets the tolerance is kept as it is
    ok = [k for k in range(ref.knots.size - 1) if rep.per_interval[k] <= tol]
    for k in ok:
        j = int(np.flatnonzero(np.isclose(new.mesh, ref.knots[k]))[0])
        assert np.isclose(new.mesh[j + 1], ref.knots[k + 1]) and new.degrees[j] == ref.degrees[k]


def test_hp_refinement_reaches_the_tolerance_with_fewer_points_than_a_uniform_mesh():
    prob = paper_problem()
    tr = solve_robust(prob, LGROptions(n_intervals=8, degree=4), RetryOptions(defect_tol=1e-3, max_refinements=8), transcription="lgr")
    assert tr.report.met_tolerance
    assert any(a.stage == "refine" for a in tr.attempts)
    points = sum(tr.reference.degrees)
    # the uniform mesh of the same degree and as many points does not meet it
    K = points // 4
    uni = get_transcription("lgr").solve(prob, LGROptions(n_intervals=K, degree=4))
    assert dense_defect_report(uni).max_relative > 1e-3
