"""Weight tuning: the cost of eq. (23), the fast evaluator, failures, the search, backends, CLI."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from swingup.errors import ConfigError, WeightError
from swingup.io import ExperimentConfig
from swingup.lqr import tvlqr
from swingup.pipeline import design, get_case
from swingup.tuning import CostDefinition, Evaluator, SearchOptions, TuningScenario, scenario_set, table_1, tune
from swingup.tuning.cost import closed_loop_cost, mean_parts
from swingup.tuning.evaluator import dumps, loads
from swingup.tuning.search import WeightSpace, weight_names

SMALL = SearchOptions(n_trial=16, n_local=2, local_maxfev=40)


@pytest.fixture(scope="module")
def paper_grid_design():
    """The paper's case tracking the paper's own 10 ms grid (the scenario of its Table 1)."""
    return design(get_case("paper").replace(reference="paper"))


@pytest.fixture(scope="module")
def paper_grid_eval(paper_grid_design):
    return Evaluator(paper_grid_design)


# ---------------------------------------------------------------------------------------------- cost
def test_cost_definition_by_hand(paper_grid_design):
    res = paper_grid_design.simulate()
    assert res.t.size == 4001 and res.t[0] == 0.0 and res.t[-1] == pytest.approx(4.0)
    e = res.x - res.x_ref
    e[:, 0] = (e[:, 0] + np.pi) % (2 * np.pi) - np.pi
    ufb = res.u - res.u_ref
    w = 1e-4
    expected_track = {k: float(np.sum(e[:, i] ** 2)) for i, k in enumerate(res.state_names)}
    parts = closed_loop_cost(res, CostDefinition(w))
    for k, v in expected_track.items():
        assert parts.tracking[k] == pytest.approx(v, rel=1e-12)
    assert parts.energy == pytest.approx(w * float(np.sum(ufb**2)), rel=1e-12)
    assert parts.J == pytest.approx(sum(expected_track.values()) + w * float(np.sum(ufb**2)), rel=1e-12)
    total = closed_loop_cost(res, CostDefinition(w, feedback_only=False))
    assert total.energy == pytest.approx(w * float(np.sum(res.u**2)), rel=1e-12)
    # the feed-forward dominates the total command's energy: this is why the feedback part is used
    assert total.energy > 100 * parts.J
    with pytest.raises(ValueError):
        CostDefinition(-1.0)


def test_mean_parts_weighted():
    from swingup.tuning.cost import CostParts

    p1 = CostParts({"x": 1.0, "dx": 2.0}, 3.0)
    p2 = CostParts({"x": 3.0, "dx": 6.0}, 1.0)
    m = mean_parts([p1, p2], [1.0, 3.0])
    assert m.tracking == {"x": 2.5, "dx": 5.0} and m.energy == 1.5
    assert m.J == pytest.approx(0.25 * p1.J + 0.75 * p2.J)


# ---------------------------------------------------------------------------------------------- evaluator
def test_fast_gains_equal_tvlqr(paper_grid_design, paper_grid_eval):
    Q, R = np.diag([30.0, 5.0, 80.0, 20.0]), np.array([[0.3]])
    g = paper_grid_eval.gains(Q, R)
    ref = tvlqr(paper_grid_design.system, paper_grid_design.reference, Q, R, dt=paper_grid_design.case.dt, max_step=paper_grid_design.case.max_step)
    np.testing.assert_allclose(g.P, ref.P, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(g.K, ref.K, rtol=1e-11, atol=1e-11)


def test_evaluation_matches_design_pipeline(paper_grid_design, paper_grid_eval):
    Q, R = np.diag([20.0, 40.0, 100.0, 50.0]), np.array([[0.5]])
    e = paper_grid_eval.evaluate(Q, R)
    res = paper_grid_design.with_weights(Q, R).simulate()
    assert e.failure is None and e.success and res.success
    assert e.J == pytest.approx(res.cost(1e-4, feedback_only=True), rel=1e-9)
    assert e.parts.as_dict() == pytest.approx(res.cost_parts(1e-4, feedback_only=True), rel=1e-9)


def test_failures_get_a_finite_penalty(paper_grid_design):
    ev = Evaluator(paper_grid_design, penalty=123.0)
    # no weight on the unstable pendulum mode: (A, Q) not detectable -> CARE failure
    e = ev.evaluate(np.diag([0.0, 0.0, 1.0, 1.0]), np.array([[1.0]]))
    assert (e.failure, e.J, e.parts) == ("care", 123.0, None)
    # very high gains on a 1 ms zero-order hold: the closed loop diverges
    e = ev.evaluate(np.diag([1000.0, 1000.0, 5000.0, 18000.0]), np.array([[0.01]]))
    assert e.failure in ("diverged", "track", "no-swing-up") and e.J == 123.0
    # a huge Q / R ratio: the explicit backward sweep is unstable at its step and blows up
    e = ev.evaluate(np.diag([1e4, 1e4, 5e4, 18e4]), np.array([[1e-3]]))
    assert (e.failure, e.J) == ("riccati", 123.0)
    with pytest.raises(WeightError):
        ev.evaluate(np.diag([1.0, 1.0, 1.0, 1.0]), np.array([[-1.0]]))
    with pytest.raises(ConfigError):
        Evaluator(paper_grid_design, penalty=float("inf"))


def test_scenarios_average_and_differ(paper_grid_design):
    scen = scenario_set("robust")
    ev = Evaluator(paper_grid_design, scen)
    Q, R = paper_grid_design.case.Q, paper_grid_design.case.R
    e = ev.evaluate(Q, R)
    singles = [Evaluator(paper_grid_design, [s]).evaluate(Q, R).J for s in scen]
    assert len(set(singles)) == 3
    assert e.J == pytest.approx(np.mean(singles), rel=1e-12)
    # the offset scenario starts off the reference
    res = ev.simulate(ev.gains(Q, R), 1)
    np.testing.assert_allclose(res.x[0] - res.x_ref[0], [0.05, 0.0, 0.01, 0.0], atol=1e-15)
    with pytest.raises(ConfigError):
        Evaluator(paper_grid_design, [TuningScenario("bad", param_scale={"nope": 1.1})])
    with pytest.raises(ConfigError):
        TuningScenario("bad", weight=0.0)


def _recording_simulator(plant, controller, x0, **kw):
    from swingup.simulation import simulate

    res = simulate(plant, controller, x0, **kw)
    res.info["hook"] = True
    return res


def test_simulator_hook(paper_grid_design):
    ev = Evaluator(paper_grid_design, [TuningScenario("hooked", simulator=_recording_simulator)])
    res = ev.simulate(ev.gains(paper_grid_design.case.Q, paper_grid_design.case.R), 0)
    assert res.info.get("hook") is True
    assert ev.evaluate(paper_grid_design.case.Q, paper_grid_design.case.R).J == pytest.approx(
        Evaluator(paper_grid_design).evaluate(paper_grid_design.case.Q, paper_grid_design.case.R).J, rel=1e-12
    )


def test_evaluator_round_trip(paper_grid_design, paper_grid_eval):
    ev2 = Evaluator.from_bytes(paper_grid_eval.to_bytes())
    Q, R = np.diag([15.0, 8.0, 60.0, 100.0]), np.array([[2.0]])
    assert ev2.evaluate(Q, R).J == paper_grid_eval.evaluate(Q, R).J
    sys2 = loads(dumps(paper_grid_design.system))
    np.testing.assert_array_equal(sys2.f([0.3, 0.1, 0.0, 0.0], [1.0]), paper_grid_design.system.f([0.3, 0.1, 0.0, 0.0], [1.0]))


# ---------------------------------------------------------------------------------------------- space
def test_weight_space():
    assert weight_names(4, 1) == ("q11", "q22", "q33", "q44", "R")
    assert weight_names(2, 2) == ("q11", "q22", "r11", "r22")
    Q0, R0 = np.diag([10.0, 10.0, 50.0, 180.0]), np.array([[1.0]])
    sp = WeightSpace.build(Q0, R0, "fixed-R")
    assert sp.free == ("q11", "q22", "q33", "q44")
    np.testing.assert_allclose(sp.lower, [0.1, 0.1, 0.5, 1.8])
    np.testing.assert_allclose(sp.upper, [100, 100, 500, 1800])
    Q, R = sp.weights(sp.x0())
    np.testing.assert_allclose(np.diag(Q), np.diag(Q0))
    assert R[0, 0] == 1.0
    sp = WeightSpace.build(Q0, R0, ["R", "q11"], upper=5.0)
    assert sp.free == ("q11", "R")
    Q, R = sp.weights(np.log10([50.0, 0.5]))
    np.testing.assert_allclose(np.diag(Q), [50, 10, 50, 180])
    assert R[0, 0] == pytest.approx(0.5)
    Q, _ = sp.weights(np.array([9.0, 0.0]))  # clipped to the bound
    assert Q[0, 0] == pytest.approx(50.0)
    for bad in (["q55"], [], ["q11", "q11"], "some"):
        with pytest.raises(ConfigError):
            WeightSpace.build(Q0, R0, bad)
    with pytest.raises(ConfigError):
        WeightSpace.build(np.diag([0.0, 1.0, 1.0, 1.0]), R0, "all")
    with pytest.raises(ConfigError):
        WeightSpace.build(Q0, R0, "all", lower=2.0, upper=1.0)


# ---------------------------------------------------------------------------------------------- search
def test_paper_table_1(paper_grid_design, tmp_path):
    """The issue's requirement on the paper's scenario, with a small search."""
    opts = SearchOptions(n_trial=32, n_local=2, local_maxfev=60)
    tab = table_1(paper_grid_design, options=opts, workers=1)
    J0 = tab.initial.J
    by = {r.variant: r for r in tab.results}
    assert by["all"].J <= 0.7 * J0
    assert by["all"].J <= by["fixed-R"].J <= J0
    assert by["fixed-R"].diagonal[4] == 1.0
    for r in tab.results:
        assert r.success
        assert r.evaluations == r.history.size and r.history[0] == J0
        assert r.J == pytest.approx(r.history.min(), rel=1e-12)
        assert np.all(np.diff(r.best_history) <= 0)
        # the reported weights reproduce the reported cost through the ordinary pipeline
        res = paper_grid_design.with_weights(r.Q, r.R).simulate()
        assert res.success and res.cost(1e-4, feedback_only=True) == pytest.approx(r.J, rel=1e-9)
    # what each weight weighs, as the plant declares it
    from swingup.viz.tuning import weights_text, write_table_md

    expected = ("Weights: q11 on phi1 (angle of link 1, rad), q22 on dphi1 (rate of link 1, rad/s), q33 on x (cart position, m), "
                "q44 on dx (cart speed, m/s), R on u (cart acceleration, m/s^2).")
    assert weights_text(tab) == expected
    assert expected in write_table_md(tab, tmp_path / "table.md").read_text(encoding="utf-8")


def test_de_method_and_determinism(paper_grid_design):
    opts = SearchOptions(method="de", maxiter=2, popsize=4, seed=3)
    a = tune(paper_grid_design, "fixed-R", options=opts, workers=1)
    b = tune(paper_grid_design, "fixed-R", options=opts, workers=1)
    np.testing.assert_array_equal(a.history, b.history)
    np.testing.assert_array_equal(a.diagonal, b.diagonal)
    assert a.evaluations == 1 + 4 * 4 * 3  # initial + population 16 x (1 + 2 generations)
    assert a.J <= a.history[0]


def test_failures_are_counted(paper_grid_design):
    # bounds far into the high-gain region where the 1 ms loop diverges
    opts = SearchOptions(n_trial=16, n_local=1, local_maxfev=20, bounds={"R": (1e-6, 1.0)})
    r = tune(paper_grid_design, ["R"], options=opts, workers=1)
    assert sum(r.failures.values()) > 0
    assert np.all(np.isfinite(r.history))
    assert r.history.max() == pytest.approx(10.0 * r.history[0])  # the penalty: 10 x J(initial)
    assert r.success


def test_dask_local_cluster_matches_serial(paper_grid_design):
    distributed = pytest.importorskip("distributed")
    local = tune(paper_grid_design, "all", options=SMALL, workers=1)
    cluster_options = dict(n_workers=2, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1", dashboard_address=None)
    with distributed.LocalCluster(**cluster_options) as cluster, distributed.Client(cluster) as client:
        remote = tune(paper_grid_design, "all", options=SMALL, scheduler=cluster.scheduler_address)
        assert remote.evaluations == local.evaluations
        np.testing.assert_array_equal(remote.history, local.history)
        np.testing.assert_array_equal(remote.diagonal, local.diagonal)
        assert remote.J == local.J
        assert client.status == "running"


def test_process_pool_matches_serial(paper_grid_design):
    opts = SearchOptions(method="de", maxiter=1, popsize=3, seed=1)
    local = tune(paper_grid_design, "all", options=opts, workers=1)
    pooled = tune(paper_grid_design, "all", options=opts, workers=2)
    np.testing.assert_array_equal(pooled.history, local.history)
    np.testing.assert_array_equal(pooled.diagonal, local.diagonal)


def test_double_pendulum_q_of_size_6():
    d = design(get_case("double").replace(reference="paper"))
    r = tune(d, "all", options=SearchOptions(n_trial=8, n_local=1, local_maxfev=15), workers=1)
    assert r.Q.shape == (6, 6) and r.R.shape == (1, 1)
    assert r.names == ("q11", "q22", "q33", "q44", "q55", "q66", "R")
    assert r.J <= r.history[0] and r.success


# ---------------------------------------------------------------------------------------------- config + CLI
def test_tuning_config_section():
    cfg = ExperimentConfig.from_dict({"preset": "paper", "tuning": {"variants": ["fixed-R"], "mismatch": {"a1": 1.1}}})
    assert cfg.tuning.variants == ("fixed-R",) and cfg.tuning.mismatch == {"a1": 1.1}
    assert cfg.tuning.method == "multistart" and cfg.tuning.reference == "paper"
    with pytest.raises(ConfigError):
        ExperimentConfig.from_dict({"preset": "paper", "tuning": {"variants": ["most"]}})
    with pytest.raises(ConfigError):
        ExperimentConfig.from_dict({"preset": "paper", "tuning": {"lower": 5.0, "upper": 1.0}})


def test_cli_tune(tmp_path):
    from swingup.cli import main

    cfg = tmp_path / "small.toml"
    cfg.write_text('preset = "paper"\n[tuning]\nn_trial = 8\nn_local = 1\nlocal_maxfev = 10\n', encoding="utf-8")
    out = tmp_path / "tuning"
    code = main(["tune", str(cfg), "--variant", "fixed-R", "--workers", "1", "--seed", "2", "--out", str(out), "--no-export"])
    assert code == 0
    for f in ("table.csv", "table.md", "convergence.png", "summary.json", "report.html"):
        assert (out / f).is_file()
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "data:image/png;base64," in html and "fixed-R" in html  # the plot and the table inside
    summary = json.loads((out / "summary.json").read_text())
    J0, J1 = summary["table"][0]["J"], summary["table"][1]["J"]
    # the verdict first: J before and after; Table 1 as an HTML table with the units of what each weight weighs
    assert html.index('id="verdict"') < html.index('id="figures"') < html.index('id="results"')
    assert f"J {J0:.4g} -&gt; {J1:.4g}, {J1 / J0:.3f} of the initial; the tuned design swings up" in html
    table = re.search(r'<table class="result table1">(.*?)</table>', html).group(1)
    assert "q11<br><span class=\"unit\">on phi1 (rad)</span>" in table and "on x (m)" in table and "on u (m/s^2)" in table
    assert "<th>Σ e² of dphi1<br><span class=\"unit\">(rad/s)²</span></th>" in table
    assert table.count("<tr>") == 3 and "<td>fixed-R</td>" in table  # the header, the initial and the tuned row
    assert "|---|" not in html  # no Markdown left in the page
    rows = (out / "table.csv").read_text().splitlines()
    assert rows[0].startswith("variant,q11,q22,q33,q44,R,J,J_ratio,track_phi1")
    assert [r.split(",")[0] for r in rows[1:]] == ["initial", "fixed-R"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reference"] == "paper" and summary["tuned_swings_up"] is True
    assert summary["table"][1]["J"] <= summary["table"][0]["J"]


def test_triple_pendulum_q_of_size_8(triple_design):
    d = triple_design
    r = tune(d, "fixed-R", options=SearchOptions(n_trial=4, n_local=1, local_maxfev=6), workers=1)
    assert r.Q.shape == (8, 8) and r.free == tuple(f"q{i}{i}" for i in range(1, 9))
    assert r.J <= r.history[0] and r.success
    assert d.with_weights(r.Q, r.R).simulate().cost(1e-4, feedback_only=True) == pytest.approx(r.J, rel=1e-9)


def test_tuning_on_the_paper_rig_scenario(paper_design):
    """The "rig" set scores a candidate on the speed loop and the encoders too; the search improves
    that cost, and the rig run is the apparatus's own (the controller sees only the sensors)."""
    from swingup.simulation.apparatus import Scenario as RigScenario
    from swingup.simulation.apparatus import apparatus_for
    from swingup.tuning import scenario_set

    d = paper_design
    ev = Evaluator(d, scenario_set("rig"))
    e0 = ev.evaluate(d.case.Q, d.case.R)
    assert e0.failure is None and e0.success
    rig = ev.simulate(ev.gains(d.case.Q, d.case.R), 1)
    direct = apparatus_for(d, RigScenario.paper_rig()).run(seed=0)
    np.testing.assert_allclose(rig.x, direct.x, rtol=0, atol=1e-12)
    r = tune(d, "fixed-R", scenarios=scenario_set("rig"), options=SearchOptions(n_trial=8, n_local=1, local_maxfev=8), workers=1)
    assert r.J <= e0.J and r.success


def test_cli_tune_exports_the_tuned_design_like_run(tmp_path):
    from swingup.cli import main
    from swingup.io import load_config, load_design

    cfg = tmp_path / "small.toml"
    cfg.write_text('preset = "paper"\n[tuning]\nn_trial = 6\nn_local = 1\nlocal_maxfev = 6\n', encoding="utf-8")
    out = tmp_path / "tuning"
    assert main(["tune", str(cfg), "--variant", "fixed-R", "--workers", "1", "--out", str(out)]) == 0
    for f in ("design.npz", "design.csv", "design.mat", "fig7_8_reference.png", "fig9_open_vs_closed.png",
              "fig10_tracking.png", "gains.png", "config.toml", "report.html"):
        assert (out / f).is_file(), f
    summary = json.loads((out / "summary.json").read_text())
    tuned = load_design(out / "design.npz")
    best = summary["table"][-1]
    assert np.diag(tuned.Q).tolist() == pytest.approx([best[k] for k in ("q11", "q22", "q33", "q44")], rel=1e-3)
    # the written configuration redoes the tuned design
    again = load_config(out / "config.toml").to_case()
    np.testing.assert_allclose(np.diag(again.Q), np.diag(tuned.Q), rtol=1e-12)
