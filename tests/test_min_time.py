"""Minimum-time transitions, free start inputs, and the [problem]/[trajectory] keys of them and of the multi-start."""

import numpy as np
import pytest

from swingup.errors import ConfigError, TransitionInfeasibleError
from swingup.io import load_config
from swingup.trajectory import CollocationOptions, MinTimeOptions, paper_problem, solve_min_time, solve_transition

COARSE = CollocationOptions(n_intervals=40)  # 50 ms on the paper's 2 s: a coarse, fast mesh


@pytest.fixture(scope="module")
def coarse_min():
    return solve_min_time(paper_problem(), COARSE, MinTimeOptions(T_bounds=(0.5, 3.0), dt=0.05))


def test_min_time_is_feasible_and_one_grid_step_above_an_infeasible_horizon(coarse_min):
    res = coarse_min
    assert res.T_infeasible is not None and res.T - res.T_infeasible == pytest.approx(0.05)
    assert res.trajectory.horizon == pytest.approx(res.T)
    # the kept solution meets the bounds on the whole interpolant (path_bounds = "hull": with
    # "points" its quadratic input passed 25 m/s^2 between the knots, 26.8 at this mesh) and the
    # boundary conditions
    _, X, U = res.trajectory.sample(1e-3)
    assert np.max(np.abs(U)) <= 25 + 1e-9 and np.max(np.abs(X[:, 2])) <= 0.5 + 1e-9
    assert np.max(np.abs(U)) > 24.9  # a minimum-time input rides its bound
    np.testing.assert_allclose(X[-1], np.zeros(4), atol=1e-8)
    # every probe below T failed; the search started at the problem's horizon (2 s) and went down
    assert all(not p.success for p in res.probes if p.T < res.T - 1e-9)
    assert res.probes[0].T == 2.0 and res.probes[0].stage == "start" and res.probes[0].success
    assert any(p.T == res.T and p.success for p in res.probes)
    # the objective is T plus the small energy term, the energy the integral of u^2 at T
    assert res.objective == pytest.approx(res.T + 1e-3 * res.energy / 25**2)
    assert res.energy == pytest.approx(res.trajectory.stats.objective)
    assert res.total_iterations == sum(p.iterations for p in res.probes)


def test_the_infeasible_neighbour_fails_from_every_start(coarse_min):
    T = coarse_min.T_infeasible
    prob = paper_problem(T=T)
    opts = CollocationOptions(n_intervals=int(round(T / 0.05)), max_iter=300)
    for g in ("smooth", "swing", "linear"):
        with pytest.raises(Exception):  # noqa: B017, PT011 - infeasible or not converged: any solver error
            solve_transition(prob, opts, guess=g)


def test_min_time_at_the_lower_bound_and_beyond_the_upper():
    res = solve_min_time(paper_problem(), COARSE, MinTimeOptions(T_bounds=(1.5, 3.0), dt=0.05))
    assert res.T == pytest.approx(1.5) and res.T_infeasible is None
    with pytest.raises(TransitionInfeasibleError, match="raise T_max"):
        solve_min_time(paper_problem(), COARSE, MinTimeOptions(T_bounds=(0.2, 0.4), dt=0.05, guesses=("smooth",), max_iter=50))


def test_bad_min_time_options_are_refused():
    with pytest.raises(ConfigError, match="0 < T_min < T_max"):
        MinTimeOptions(T_bounds=(2.0, 1.0))
    with pytest.raises(ConfigError, match="energy_weight"):
        MinTimeOptions(energy_weight=-1.0)
    with pytest.raises(ConfigError, match="closer than one grid step"):
        MinTimeOptions(T_bounds=(1.0, 1.0005))
    with pytest.raises(ConfigError, match="shrink"):
        MinTimeOptions(shrink=1.0)


def test_free_start_leaves_u0_free_and_keeps_the_end_input():
    from swingup.models import double_pendulum

    fixed = paper_problem(double_pendulum(), T=2.5)
    free = paper_problem(double_pendulum(), T=2.5, free_start=True)
    assert free.u0 is None and np.array_equal(free.uT, [0.0]) and np.array_equal(fixed.u0, [0.0])
    opts = CollocationOptions(n_intervals=125)
    a = solve_transition(fixed, opts, guess="smooth")
    b = solve_transition(free, opts, guess="smooth")
    ua, ub = a.evaluate(np.array([0.0, 1e-6]))[1][:, 0], b.evaluate(np.array([0.0, 1e-6]))[1][:, 0]
    assert ua[0] == 0.0 and abs(ub[0]) > 1.0  # the optimum wants a jump at t = 0
    # the ramp inside the first interval: steep with u(0) = 0, an order of magnitude less when free
    assert abs(ua[1] - ua[0]) / 1e-6 > 10 * abs(ub[1] - ub[0]) / 1e-6
    assert b.stats.objective < a.stats.objective
    assert b.evaluate(np.array([2.5]))[1][0, 0] == pytest.approx(0.0, abs=1e-12)


def test_config_keys_of_min_time_free_start_and_multistart(monkeypatch, coarse_min):
    cfg = load_config('preset = "double"\n[problem]\nfree_start = false\n')
    assert np.array_equal(cfg.to_case().problem.u0, [0.0])
    assert load_config('preset = "double"\n').to_case().problem.u0 is None
    assert np.array_equal(load_config("").to_case().problem.u0, [0.0])  # the paper's case keeps u(0) = 0
    case = load_config('[trajectory]\nguesses = ["linear", "rest"]\nworkers = 1\n').to_case()
    assert case.robust.multistart.guesses == ("linear", "rest")
    assert load_config('preset = "double"\n[trajectory]\nmultistart = false\n').to_case().robust.multistart is None
    assert load_config('preset = "double"\n').to_case().robust.multistart.guesses == ("linear", "smooth", "swing")
    for text, msg in (
        ('[problem]\nT = "max"\n', r"\[problem\] T must be"),
        ("[problem]\nT_bounds = [1.0, 2.0]\n", r'T_bounds and min_time_energy belong to T = "min"'),
        ('[problem]\nT = "min"\nT_bounds = [2.0, 1.0]\n', r"T_bounds need 0 < T_min < T_max"),
        ('[trajectory]\nmultistart = false\nworkers = 2\n', r"multistart = false with workers"),
        ('[trajectory]\ncriterion = "cheapest"\n', r"\[trajectory\] unknown multi-start criterion 'cheapest'"),
        ('[trajectory]\nguesses = ["wobbly"]\n', r"\[trajectory\] unknown multi-start guesses"),
    ):
        with pytest.raises(ConfigError, match=msg):
            load_config(text).to_case()
    # T = "min" runs the search when the case is built, on the controller's grid, and starts the case from it
    import swingup.trajectory as traj_pkg

    seen = {}
    real = traj_pkg.solve_min_time

    def spy(problem, options, mt, *, transcription):
        seen["mt"] = mt
        return real(problem, COARSE, MinTimeOptions(T_bounds=(0.5, 3.0), dt=0.05), transcription=transcription)

    monkeypatch.setattr(traj_pkg, "solve_min_time", spy)
    case = load_config('[problem]\nT = "min"\nT_bounds = [1.0, 2.0]\nmin_time_energy = 0.01\n').to_case()
    assert seen["mt"].T_bounds == (1.0, 2.0) and seen["mt"].energy_weight == 0.01 and seen["mt"].dt == 1e-3
    assert seen["mt"].interval == pytest.approx(0.02)  # the preset's mesh step
    T = coarse_min.T  # the search's result becomes the case's horizon, on the preset's mesh step
    assert case.problem.T == pytest.approx(T) and case.collocation.n_intervals == round(T / 0.02)
    assert case.collocation.initial_guess.horizon == pytest.approx(T) and case.t_end == pytest.approx(T + 2.0)
    written = load_config("[problem]\nT = 2.0\n").resolved(case).to_toml()
    assert f"T = {T:g}" in written and "free_start = false" in written
