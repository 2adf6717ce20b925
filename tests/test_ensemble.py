"""The ensemble (scenario) transcription and the robust reference built on it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from swingup.analysis import STANDARD_UNCERTAINTY, Uncertainty, ensemble_draws, robust_reference
from swingup.errors import ConfigError, ShapeError
from swingup.trajectory import (
    CollocationOptions,
    EnsembleFeedback,
    EnsembleOptions,
    paper_problem,
    solve_ensemble,
    solve_transition,
)

N = 40  # intervals: the paper's swing-up on a coarse mesh keeps every solve well under a second


@pytest.fixture(scope="module")
def setting(paper_design):
    prob = paper_problem()
    fb = EnsembleFeedback.from_schedule(paper_design.gains)
    nominal = solve_transition(prob, CollocationOptions(n_intervals=N, path_bounds="points"))  # as the ensemble
    P = ensemble_draws(prob.system, STANDARD_UNCERTAINTY, 4, seed=0)
    return prob, fb, nominal, P


@pytest.fixture(scope="module")
def robust_solve(setting):
    prob, fb, nominal, P = setting
    return solve_ensemble(prob, P, fb, EnsembleOptions(n_intervals=N, weight=10.0), guess=nominal)


def _knots(traj):
    X, U = traj.evaluate(traj.knots)
    return X, U


def test_no_draws_is_the_nominal_solve(setting):
    prob, _, nominal, _ = setting
    ens = solve_ensemble(prob, np.zeros((0, prob.system.param_values.size)), None, EnsembleOptions(n_intervals=N))
    Xa, Ua = _knots(nominal)
    Xb, Ub = _knots(ens)
    assert np.max(np.abs(Xa - Xb)) < 1e-7 and np.max(np.abs(Ua - Ub)) < 1e-7
    assert ens.stats.objective == pytest.approx(nominal.stats.objective, rel=1e-9)
    assert ens.draw_states.shape == (0, N + 1, prob.n_states)


def test_zero_spread_draws_equal_the_nominal(setting):
    """Draws at the nominal parameters follow the nominal states: no error, no feedback, no cost."""
    prob, fb, nominal, _ = setting
    P = np.tile(prob.system.param_values, (2, 1))
    ens = solve_ensemble(prob, P, fb, EnsembleOptions(n_intervals=N, weight=10.0), guess=nominal)
    Xa, Ua = _knots(nominal)
    Xb, Ub = _knots(ens)
    assert np.max(np.abs(Ua - Ub)) < 1e-6
    assert np.max(np.abs(ens.draw_states - Xb[None])) < 1e-7
    assert np.max(ens.draw_cost) < 1e-10
    assert ens.stats.objective == pytest.approx(nominal.stats.objective, rel=1e-8)


def test_nominal_end_conditions_exact_and_draws_ends_free(setting, robust_solve):
    prob = setting[0]
    X, U = _knots(robust_solve)
    assert np.max(np.abs(X[0] - prob.x0)) < 1e-12 and np.max(np.abs(X[-1] - prob.xT)) < 1e-12
    assert np.max(np.abs(U[0])) < 1e-12 and np.max(np.abs(U[-1])) < 1e-12
    assert np.max(np.abs(robust_solve.draw_states[:, 0] - prob.x0)) < 1e-12
    assert np.min(np.abs(robust_solve.draw_states[:, -1] - prob.xT).max(axis=1)) > 1e-4  # softened, not met
    xi = prob.system.state_index("x")
    assert np.max(np.abs(robust_solve.draw_states[:, :, xi])) <= 0.5 + 1e-9


def test_the_penalty_trades_nominal_cost_for_the_draws(setting, robust_solve):
    prob, fb, nominal, P = setting
    base = solve_ensemble(prob, P, fb, EnsembleOptions(n_intervals=N, weight=0.0), guess=nominal)
    assert np.mean(robust_solve.draw_cost) < 0.7 * np.mean(base.draw_cost)
    assert robust_solve.nominal_cost > base.nominal_cost
    assert base.nominal_cost == pytest.approx(nominal.stats.objective, rel=1e-8)


def test_penalty_gradient_by_the_envelope_theorem(setting):
    """d J*/d weight equals the mean draw cost at the optimum (the constraints do not depend on the weight)."""
    prob, fb, nominal, P = setting
    w, dw = 5.0, 0.05
    sols = [solve_ensemble(prob, P, fb, EnsembleOptions(n_intervals=N, weight=v), guess=nominal) for v in (w - dw, w, w + dw)]
    slope = (sols[2].stats.objective - sols[0].stats.objective) / (2 * dw)
    assert slope == pytest.approx(float(np.mean(sols[1].draw_cost)), rel=1e-3)


def test_draw_cost_by_an_independent_quadrature(setting, robust_solve):
    """Each draw's cost from its states and the feedback, by Simpson's rule in numpy."""
    prob, fb, _, P = setting
    sys_ = prob.system
    t = robust_solve.knots
    h = np.diff(t)[:, None]
    X, U = _knots(robust_solve)
    ref = robust_solve.reference
    tc = 0.5 * (t[:-1] + t[1:])
    X0c = ref.evaluate(tc)[0]
    Uc = ref.u_mid
    for s, Xs in enumerate(robust_solve.draw_states):
        E = Xs - X
        V = np.einsum("kij,kj->ki", fb.at(t), E)
        F = sys_.f_many(Xs, U + V, P[s])
        Xc = 0.5 * (Xs[:-1] + Xs[1:]) + (F[:-1] - F[1:]) * (h / 8.0)
        Ec = Xc - X0c
        Vc = np.einsum("kij,kj->ki", fb.at(tc), Ec)

        def ell(e, v):
            return np.einsum("ki,ij,kj->k", e, fb.Q, e) + np.einsum("ki,ij,kj->k", v, fb.R, v)

        J = np.sum(h[:, 0] / 6.0 * (ell(E[:-1], V[:-1]) + 4 * ell(Ec, Vc) + ell(E[1:], V[1:]))) + E[-1] @ fb.S @ E[-1]
        assert robust_solve.draw_cost[s] == pytest.approx(J, rel=1e-8)
        assert Uc.shape == (N, 1)


def _closed_loop_error(prob, fb, P, traj):
    """The largest distance of a draw's knot states from its closed loop integrated by SciPy."""
    sys_ = prob.system
    ref = traj.reference
    errs = []
    for s, Xs in enumerate(traj.draw_states[:2]):  # an antithetic pair

        def rhs(t, x, s=s):
            xr, ur = ref.evaluate(np.array([t]))
            u = ur[0] + fb.at(np.array([t]))[0] @ (x - xr[0])
            return sys_.f_many(x[None], u[None], P[s])[0]

        sol = solve_ivp(rhs, (0.0, prob.T), prob.x0, t_eval=traj.knots, rtol=1e-9, atol=1e-9)
        errs.append(np.max(np.abs(sol.y.T - Xs)))
    return max(errs)


def test_draw_states_satisfy_their_own_closed_loop(setting, robust_solve):
    """Dense check: each draw integrated by SciPy in closed loop around the dense reference lands on its
    knots up to the collocation error, which falls at least 4x when the mesh is halved (order 3 or more)."""
    prob, fb, _, P = setting
    fine = solve_ensemble(prob, P, fb, EnsembleOptions(n_intervals=2 * N, weight=10.0), guess=robust_solve)
    e1, e2 = _closed_loop_error(prob, fb, P, robust_solve), _closed_loop_error(prob, fb, P, fine)
    spread = np.max(np.abs(fine.draw_states - _knots(fine)[0][None]))
    assert e2 < e1 / 4, (e1, e2)
    assert e2 < 0.02 * spread, (e2, spread)


def test_open_loop_feedback_is_zero(setting):
    fb = setting[1]
    assert np.all(fb.zero().K == 0) and np.array_equal(fb.zero().Q, fb.Q)
    assert fb.at(np.array([fb.t[3]]))[0] == pytest.approx(fb.K[3])


def test_ensemble_draws_are_antithetic_and_within_the_spread(paper_design):
    sys_ = paper_design.system
    P = ensemble_draws(sys_, Uncertainty(param_rel=0.05), 6, seed=3)
    p0 = sys_.param_values
    assert P.shape == (6, p0.size)
    np.testing.assert_allclose(P[0::2] + P[1::2], np.tile(2 * p0, (3, 1)), rtol=1e-14)
    rel = P / p0[None] - 1
    g = list(sys_.param_names).index("g")
    assert np.all(rel[:, g] == 0) and np.max(np.abs(rel)) <= 0.05
    assert np.min(np.abs(np.delete(rel, g, axis=1))) > 0
    np.testing.assert_array_equal(P, ensemble_draws(sys_, Uncertainty(param_rel=0.05), 6, seed=3))


def test_ensemble_draws_of_an_aware_model_draw_tau_in_its_range():
    from swingup.models import paper_pendulum, with_speed_loop

    sys_ = with_speed_loop(paper_pendulum(), 0.01)
    names = list(sys_.param_names)
    assert "tau" in names
    P = ensemble_draws(sys_, Uncertainty(tau_range=(0.005, 0.02)), 6, seed=1)
    tau = P[:, names.index("tau")]
    assert np.all((tau >= 0.005) & (tau <= 0.02))
    for a, b in zip(tau[0::2], tau[1::2], strict=True):  # a pair lies on both sides of the nominal, at one fraction
        assert (a - 0.01) * (b - 0.01) <= 0
        fa = (a - 0.01) / (0.01 if a > 0.01 else 0.005)
        fb = (b - 0.01) / (0.01 if b > 0.01 else 0.005)
        assert fa == pytest.approx(-fb, rel=1e-12)
    without = ensemble_draws(sys_, Uncertainty(tau_range=None), 2, seed=1)
    assert np.all(without[:, names.index("tau")] == 0.01)


@pytest.mark.parametrize("bad", [3, -2, 2.0, True])
def test_ensemble_draws_refuse_odd_counts(paper_design, bad):
    with pytest.raises(ConfigError, match="even number of draws"):
        ensemble_draws(paper_design.system, STANDARD_UNCERTAINTY, bad)


def test_bad_inputs_are_refused(setting):
    prob, fb, _, P = setting
    with pytest.raises(ShapeError, match=r"\(K, 6\)"):
        solve_ensemble(prob, P[:, :3], fb, EnsembleOptions(n_intervals=N))
    with pytest.raises(ShapeError, match="need the feedback"):
        solve_ensemble(prob, P, None, EnsembleOptions(n_intervals=N))
    with pytest.raises(ShapeError, match="weight must be a number >= 0"):
        EnsembleOptions(weight=-1.0)
    with pytest.raises(ShapeError, match="positive"):
        solve_ensemble(prob, -P, fb, EnsembleOptions(n_intervals=N))
    with pytest.raises(ShapeError, match="gains"):
        EnsembleFeedback(fb.t, fb.K[:-1], fb.Q, fb.R, fb.S)


def test_robust_reference_keeps_the_weights_and_swings_up(paper_design):
    res = robust_reference(paper_design, draws=2, weight=10.0, n_intervals=N, iterations=2)
    d = res.design
    np.testing.assert_array_equal(d.case.Q, paper_design.case.Q)
    np.testing.assert_array_equal(d.gains.R, paper_design.gains.R)
    assert d.trajectory is res.trajectories[-1] and len(res.trajectories) == 2
    assert d.simulate().success
    rep = res.report()
    assert rep["draws"] == 2 and len(rep["iterations"]) == 2
    with pytest.raises(ConfigError, match="iterations"):
        robust_reference(paper_design, iterations=0)


def test_ensemble_section_of_the_experiment_file():
    from swingup.io import load_config

    assert load_config('preset = "paper"\n').ensemble.options() is None
    assert load_config('preset = "paper"\n').ensemble.options(force=True) == {"draws": 4, "weight": 3.0}
    opts = load_config("[ensemble]\ndraws = 6\nn_intervals = 50\n").ensemble.options()
    assert opts == {"draws": 6, "weight": 3.0, "n_intervals": 50}
    assert load_config("[ensemble]\nenabled = true\n").ensemble.options() == {"draws": 4, "weight": 3.0}
    for text, msg in (
        ("[ensemble]\ndraws = 3\n", "even number >= 2"),
        ("[ensemble]\nweight = -1.0\n", "weight must be a number >= 0"),
        ("[ensemble]\niterations = 0\n", "iterations must be >= 1"),
        ("[ensemble]\nenabled = false\ndraws = 4\n", "remove them or the switch"),
        ("[ensemble]\ndrawz = 4\n", "unknown key"),
    ):
        with pytest.raises(ConfigError, match=msg):
            load_config(text).ensemble.options()


def test_cli_robust_with_the_ensemble_reference(tmp_path, capsys):
    from swingup.cli import main

    path = tmp_path / "exp.toml"
    path.write_text('preset = "paper"\n[scenario.uncertainty]\nruns = 4\n[ensemble]\ndraws = 2\nn_intervals = 40\n')
    out = tmp_path / "rob"
    assert main(["robust", str(path), "--out", str(out), "--workers", "1", "--worst", "0"]) == 0
    err = capsys.readouterr().err
    assert "ensemble reference (2 draws, weight 3)" in err and "mean draw cost" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 4 and summary["design"]["ensemble"]["draws"] == 2
    from swingup.io import load_config

    saved = load_config(out / "config.toml").ensemble  # the written configuration runs the same ensemble
    assert saved.options() == {"draws": 2, "weight": 3.0, "n_intervals": 40}


def test_cli_robust_ensemble_off_and_the_flag(tmp_path, capsys):
    from swingup.cli import main

    path = tmp_path / "exp.toml"
    path.write_text('preset = "paper"\n[scenario.uncertainty]\nruns = 2\n[ensemble]\nenabled = false\n')
    out = tmp_path / "rob"
    assert main(["robust", str(path), "--out", str(out), "--workers", "1", "--worst", "0"]) == 0
    assert "ensemble reference" not in capsys.readouterr().err
    assert json.loads((out / "summary.json").read_text())["design"]["ensemble"] is None
    out2 = tmp_path / "rob2"
    assert main(["robust", str(path), "--out", str(out2), "--workers", "1", "--worst", "0", "--ensemble"]) == 0
    assert "ensemble reference (4 draws, weight 3)" in capsys.readouterr().err
    assert json.loads((out2 / "summary.json").read_text())["design"]["ensemble"]["draws"] == 4


def test_robust_reference_on_an_actuator_aware_design_varies_tau():
    from swingup.pipeline import apparatus_design, get_case

    d = apparatus_design(get_case("paper"), aware=True, tau=0.01)
    res = robust_reference(d, STANDARD_UNCERTAINTY, draws=2, n_intervals=N)
    i = list(d.system.param_names).index("tau")
    assert res.params[0, i] != 0.01 and (res.params[0, i] - 0.01) * (res.params[1, i] - 0.01) < 0
    assert "vsp" in res.design.system.state_names and res.design.simulate().success
