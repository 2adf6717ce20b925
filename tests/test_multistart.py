"""Multi-start (every local optimum, the best kept), the rest guess and the lead-in of long horizons."""

import json

import numpy as np
import pytest

from swingup.errors import ConfigError, SolverError
from swingup.trajectory import (
    CRITERIA,
    CollocationOptions,
    MultiStartOptions,
    RetryOptions,
    paper_problem,
    register_criterion,
    solve_robust,
    solve_transition,
)
from swingup.trajectory.guesses import delayed_guess, initial_values, rest_guess


def _multi(problem, ms, opts=None):
    return solve_robust(problem, opts or CollocationOptions(n_intervals=100), RetryOptions(multistart=ms))


def test_multistart_keeps_the_cheapest_of_all_optima_found():
    prob = paper_problem()
    traj = _multi(prob, MultiStartOptions(guesses=("linear", "rest")))
    ms = traj.report.multistart
    # two distinct optima: linear lands in 17.51, rest in the 7 % cheaper 16.37 (the numbers)
    objs = [o.objective for o in ms.optima]
    assert len(objs) == 2 and objs == sorted(objs)
    assert objs[0] == pytest.approx(16.373, abs=2e-3) and objs[1] == pytest.approx(17.51, abs=1e-2)
    assert ms.kept.starts == ("rest",) and traj.stats.objective == pytest.approx(objs[0])
    alone = solve_transition(prob, CollocationOptions(n_intervals=100), guess="linear")
    assert alone.stats.objective == pytest.approx(objs[1], rel=1e-8)
    # every optimum is measured on the 1 ms grid
    t = np.arange(0, 2.0 + 5e-4, 1e-3)
    for o in ms.optima:
        X, U = o.trajectory.evaluate(t)
        assert o.peak_input == pytest.approx(np.max(np.abs(U)))
        assert o.track_use == pytest.approx(np.max(np.abs(X[:, 2])) / 0.5)  # states phi1, dphi1, x, dx
        assert o.peak_rates == pytest.approx(tuple(np.max(np.abs(X[:, j])) for j in (1, 3)))
        assert o.largest_gain is None
    table = ms.table()
    assert table.count("\n| ") == 3 and "| * |" in table and "rest" in table
    assert [a.stage for a in traj.attempts[:2]] == ["multistart", "multistart"]
    assert "2 local optima" in ms.summary()


def test_the_criterion_is_pluggable():
    prob = paper_problem()

    def costliest(o):
        return -o.objective

    traj = _multi(prob, MultiStartOptions(guesses=("linear", "rest"), criterion=costliest))
    assert traj.report.multistart.kept.starts == ("linear",)
    assert traj.stats.objective == pytest.approx(17.51, abs=1e-2)
    assert traj.report.multistart.criterion == "costliest"
    register_criterion("test_costliest", costliest, replace=True)
    try:
        again = _multi(prob, MultiStartOptions(guesses=("linear", "rest"), criterion="test_costliest"))
        assert again.report.multistart.kept.starts == ("linear",)
    finally:
        CRITERIA.pop("test_costliest")
    with pytest.raises(ConfigError, match="unknown multi-start criterion 'nope'"):
        MultiStartOptions(criterion="nope")
    with pytest.raises(ConfigError, match="needs the gains"):
        _multi(prob, MultiStartOptions(guesses=("linear",), criterion="largest_gain"))


def test_the_gain_function_fills_the_table_and_the_largest_gain_criterion():
    prob = paper_problem()
    ms = MultiStartOptions(guesses=("linear", "rest"), criterion="largest_gain")
    gains = {}

    def gain(traj):
        g = 100.0 + traj.stats.objective  # a stand-in: larger for the costlier optimum
        gains[traj.stats.objective] = g
        return g

    traj = solve_robust(prob, CollocationOptions(n_intervals=100), RetryOptions(multistart=ms), gain=gain)
    rep = traj.report.multistart
    assert len(gains) == 2 and [o.largest_gain for o in rep.optima] == [gains[o.objective] for o in rep.optima]
    assert rep.kept.objective == min(gains)


def test_horizon_starts_and_sign_patterns_are_starts():
    ms = MultiStartOptions(guesses=("smooth", "swing"), swing_seeds=3, horizons=(0.75, 1.25))
    labels = [s[0] for s in ms.starts()]
    assert labels == ["smooth", "swing seed=0", "swing seed=1", "swing seed=2", "T x0.75", "T x1.25"]
    traj = _multi(paper_problem(), MultiStartOptions(guesses=(), horizons=(1.25,)))
    (start,) = traj.report.multistart.starts
    assert start.success and start.label == "T x1.25" and traj.horizon == 2.0


def test_processes_find_the_same_optima_as_serial():
    prob = paper_problem()
    serial = _multi(prob, MultiStartOptions(guesses=("linear", "rest"), workers=1)).report.multistart
    pooled = _multi(prob, MultiStartOptions(guesses=("linear", "rest"), workers=2)).report.multistart
    assert "2 local processes" in pooled.backend and "serial" in serial.backend
    np.testing.assert_allclose([o.objective for o in pooled.optima], [o.objective for o in serial.optima], rtol=1e-9)
    np.testing.assert_allclose(pooled.kept.trajectory.reference.x, serial.kept.trajectory.reference.x, atol=1e-9)
    assert pooled.kept.trajectory.problem is prob
    # the optima travel with their multipliers, from which the refinement starts warm
    for o in pooled.optima:
        np.testing.assert_allclose(o.trajectory.duals.rows, next(s for s in serial.optima if s.starts == o.starts).trajectory.duals.rows, atol=1e-6)


def test_bad_multistart_options_are_refused():
    with pytest.raises(ConfigError, match="unknown multi-start guesses"):
        MultiStartOptions(guesses=("wobbly",))
    with pytest.raises(ConfigError, match="factors of T"):
        MultiStartOptions(horizons=(1.0,))
    with pytest.raises(ConfigError, match="workers"):
        MultiStartOptions(workers=0)
    with pytest.raises(ConfigError, match="no start"):
        MultiStartOptions(guesses=())
    with pytest.raises(ConfigError, match="has no port"):
        MultiStartOptions(scheduler="10.0.0.5")
    with pytest.raises(ConfigError, match="multistart must be MultiStartOptions"):
        RetryOptions(multistart="yes")


def test_no_start_converging_falls_back_and_then_raises():
    prob = paper_problem(T=0.3)  # far too short for the bounds
    with pytest.raises(SolverError, match="no attempt converged"):
        solve_robust(
            prob, CollocationOptions(n_intervals=20),
            RetryOptions(multistart=MultiStartOptions(guesses=("linear",), max_iter=30), continuation_T=(), short_horizon=None),
        )


def test_the_double_preset_keeps_the_cheaper_optimum(double_design):
    rep = double_design.trajectory.report.multistart
    # the finest solves of this swing-up (Hermite-Simpson, 1500 intervals) end at 24.369; the former
    # coarse LGR multi-start led to the neighbouring optimum 24.98
    assert double_design.trajectory.stats.objective <= 24.5
    assert rep.kept.objective == min(o.objective for o in rep.optima)
    assert rep.kept.starts[0] in ("smooth", "swing seed=0")
    assert all(o.largest_gain is not None for o in rep.optima)
    assert rep.kept.largest_gain == pytest.approx(164, rel=0.01)


def test_the_triple_preset_keeps_the_cheaper_optimum(triple_design):
    # the finest solve of it (Hermite-Simpson, 900 intervals) ends at 31.873; the former default (hp-LGR
    # from the smooth guess alone) ended at 40.65 with a largest gain of 1215
    traj = triple_design.trajectory
    rep = traj.report.multistart
    assert rep is not None and len(rep.optima) >= 2
    assert traj.stats.objective <= 32.0 and rep.kept.objective == min(o.objective for o in rep.optima)
    assert rep.kept.largest_gain is not None and rep.kept.largest_gain < 1000


def test_rest_guess_is_the_start_state_everywhere():
    prob = paper_problem()
    mesh = np.linspace(0, 2, 11)
    X, U, Uc = initial_values(prob, mesh, "rest")
    np.testing.assert_array_equal(X[:-1], np.tile(prob.x0, (10, 1)))
    np.testing.assert_array_equal(X[-1], prob.xT)
    assert not U.any() and not Uc.any()
    assert rest_guess(prob, mesh)[0].shape == (11, 4)


def test_delayed_guess_waits_at_rest_then_runs_the_short_solution():
    short = solve_transition(paper_problem(), CollocationOptions(n_intervals=50))
    long_ = paper_problem(T=8.0)
    mesh = np.linspace(0, 8, 401)
    X, U, _ = initial_values(long_, mesh, delayed_guess(short))
    before = mesh <= 6.0
    np.testing.assert_allclose(X[before], np.tile(long_.x0, (before.sum(), 1)), atol=1e-12)
    assert not np.any(U[before])
    Xs, Us = short.evaluate(mesh[~before] - 6.0)
    np.testing.assert_allclose(X[~before], Xs)
    np.testing.assert_allclose(U[~before], Us)


def test_a_long_horizon_starts_from_a_lead_in_and_converges_fast():
    traj = solve_robust(paper_problem(T=8.0), CollocationOptions(n_intervals=400))
    assert [a.stage for a in traj.attempts] == ["lead_in", "lead_in"]
    assert traj.report.total_iterations <= 60
    # the linear guess alone: more than three times the iterations, and a costlier optimum
    alone = solve_transition(paper_problem(T=8.0), CollocationOptions(n_intervals=400), guess="linear")
    assert alone.stats.iterations > 3 * traj.report.total_iterations
    assert traj.stats.objective < alone.stats.objective
    at_4 = CollocationOptions(n_intervals=100)
    assert solve_robust(paper_problem(T=4.0), at_4).attempts[0].stage == "lead_in"  # T >= 2 short_horizon
    assert solve_robust(paper_problem(T=4.0), at_4, RetryOptions(short_horizon=None)).attempts[0].stage == "guess"
    assert solve_robust(paper_problem(T=3.9), at_4).attempts[0].stage == "guess"
    with pytest.raises(ConfigError, match="short_horizon"):
        RetryOptions(short_horizon=0.0)


def test_the_command_line_prints_and_reports_every_local_optimum(tmp_path, monkeypatch, capsys):
    from swingup.cli import main

    monkeypatch.chdir(tmp_path)
    path = tmp_path / "ms.toml"
    path.write_text('[trajectory]\nguesses = ["linear", "rest"]\n[output]\nformats = ["npz"]\nanimation = false\n')
    assert main(["run", str(path), "--multistart", "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    assert "multi-start: 2 starts (2 converged)" in printed and "| * | 16.373" in printed
    out = tmp_path / "out" / "ms"
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["multistart"]["optima"]
    assert [r["kept"] for r in rows] == [True, False] and rows[0]["starts"] == "rest"
    assert rows[0]["largest_gain"] == pytest.approx(summary["tvlqr"]["max_abs_K"], rel=1e-9)
    assert summary["trajectory"]["objective"] == pytest.approx(rows[0]["objective"])
    html = (out / "report.html").read_text()
    assert 'id="optima"' in html and "Local optima" in html and "largest_gain" in html
    assert main(["run", str(path), "--workers", "2", "--out", str(tmp_path / "o")]) == 2
    assert "--workers sets the processes of the multi-start: add --multistart" in capsys.readouterr().err


def test_a_dask_cluster_finds_the_same_optima_as_serial():
    distributed = pytest.importorskip("distributed")
    prob = paper_problem()
    serial = _multi(prob, MultiStartOptions(guesses=("linear", "rest"))).report.multistart
    cluster_options = dict(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None)
    with distributed.LocalCluster(**cluster_options) as cluster:
        remote = _multi(prob, MultiStartOptions(guesses=("linear", "rest"), scheduler=cluster.scheduler_address)).report.multistart
    assert "Dask cluster" in remote.backend
    np.testing.assert_allclose([o.objective for o in remote.optima], [o.objective for o in serial.optima], rtol=1e-9)
    assert [o.starts for o in remote.optima] == [o.starts for o in serial.optima]
