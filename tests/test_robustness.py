"""The robustness score on common draws and the multi-start criterion ``robust``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swingup.analysis import (
    STANDARD_UNCERTAINTY,
    RobustCriterion,
    Uncertainty,
    draw_specs,
    monte_carlo,
    robustness_score,
    score_of,
    wilson_interval,
)
from swingup.analysis.robustness import SCORE_SEED
from swingup.errors import ConfigError
from swingup.simulation.apparatus import Scenario, apparatus_for
from swingup.trajectory import CRITERIA, LocalOptimum
from swingup.trajectory.multistart import get_criterion

RIG = Scenario.paper_rig()


def _optimum(traj, objective):
    return LocalOptimum(objective=objective, peak_input=0.0, peak_rates=(), rate_names=(), track_use=None, largest_gain=None,
                        starts=("hand",), iterations=0, trajectory=traj)


@pytest.fixture(scope="module")
def tight_case(paper):
    """The paper's case on a track that ends at 0.31 m: its reference peaks at |x| = 0.307 m, which
    leaves 3 mm for the tracking error of a mismatched plant."""
    return paper.case.replace(problem=paper.case.problem.replace(state_bounds={"x": (-0.31, 0.31)}), track_margin=0.0)


@pytest.fixture(scope="module")
def reserved_trajectory(tight_case):
    """The paper's transition planned within |x| <= 0.22 m: a 9 cm reserve before the track's end."""
    from swingup.trajectory import solve_robust

    return solve_robust(tight_case.problem.replace(state_bounds={"x": (-0.22, 0.22)}), tight_case.collocation)


def test_common_draws_are_the_same_for_two_candidates(paper):
    """Two candidates (other weights, so other gains) see the same plants, time constants and starts."""
    other = paper.with_weights(paper.case.Q * 10.0, paper.case.R)
    assert not np.allclose(other.gains.K, paper.gains.K)
    a = draw_specs(apparatus_for(paper, RIG), STANDARD_UNCERTAINTY, 30, SCORE_SEED)
    b = draw_specs(apparatus_for(other, RIG), STANDARD_UNCERTAINTY, 30, SCORE_SEED)
    for sa, sb in zip(a, b, strict=True):
        np.testing.assert_array_equal(sa.params, sb.params)
        np.testing.assert_array_equal(sa.x0, sb.x0)
        assert sa.tau == sb.tau
    # and the draws do vary between runs (a check that could not fail otherwise)
    assert len({s.tau for s in a}) == 30
    assert len({tuple(s.params) for s in a}) == 30


def test_score_is_the_monte_carlo_of_the_same_seed(paper):
    unc = Uncertainty(param_rel=0.3)  # enough mismatch for some runs to fail
    s = robustness_score(paper, RIG, unc, runs=40, seed=5)
    mc = monte_carlo(paper, RIG, unc, runs=40, seed=5)
    ok = [r for r in mc.summaries if r.success]
    assert 0 < len(ok) < 40, "the check needs successes and failures"
    assert (s.runs, s.successes, s.seed) == (40, len(ok), 5)
    assert s.interval == wilson_interval(len(ok), 40)
    assert s.mean_cost == pytest.approx(np.mean([r.score for r in ok]), rel=1e-12)
    assert s.p90_cost == pytest.approx(np.quantile([r.score for r in ok], 0.9), rel=1e-12)
    failed = [r for r in mc.summaries if not r.success]
    assert sum(s.failures.values()) == len(failed)
    assert s.failures["track_end"] == sum(r.hit_stop for r in failed)
    assert s == score_of(mc)


def test_score_key_orders_success_first_then_cost():
    from swingup.analysis import RobustnessScore

    def score(successes, cost):
        return RobustnessScore(runs=100, successes=successes, interval=(0.0, 1.0), mean_cost=cost, p90_cost=cost)

    # one more success beats any cost; at equal success the lower cost wins; no success is worst
    assert score(91, 1e9).key < score(90, 0.0).key
    assert score(90, 0.1).key < score(90, 0.2).key
    assert score(1, 0.5).key < score(0, math.inf).key
    assert score(0, math.inf).key == pytest.approx(1.0 + 1.0 / 101)


def test_reproducible_by_seed_with_threads_and_dask(paper):
    unc = Uncertainty(param_rel=0.3)
    base = robustness_score(paper, RIG, unc, runs=24, seed=3)
    assert robustness_score(paper, RIG, unc, runs=24, seed=3, workers=2) == base
    assert robustness_score(paper, RIG, unc, runs=24, seed=3, lanes=False) == base
    assert robustness_score(paper, RIG, unc, runs=24, seed=3, scheduler="local") == base
    assert robustness_score(paper, RIG, unc, runs=24, seed=4) != base


def test_criterion_keeps_the_more_robust_of_two_candidates(tight_case, paper, reserved_trajectory):
    """The paper's reference comes within 3 mm of the track's end; the other one keeps 9 cm. By
    objective the first is better; under the standard mismatch it hits the track's end, and
    ``robust`` keeps the other."""
    full = _optimum(paper.trajectory, paper.trajectory.stats.objective)
    reserved = _optimum(reserved_trajectory, reserved_trajectory.stats.objective)
    assert full.objective < reserved.objective
    crit = RobustCriterion(scenario=RIG, runs=60).for_case(tight_case)
    s_full, s_res = crit.score(full), crit.score(reserved)
    assert s_full.failures["track_end"] > 0
    assert s_res.success_rate > s_full.success_rate
    optima = [full, reserved]
    assert int(np.argmin([CRITERIA["objective"](o) for o in optima])) == 0
    assert int(np.argmin([crit(o) for o in optima])) == 1
    assert crit.details(reserved)["robust_success"] == s_res.success_rate


def test_criterion_reports_progress_and_scores_each_optimum_once(paper):
    done = []
    crit = RobustCriterion(scenario=RIG, runs=12, progress=done.append).for_case(paper.case)
    o = _optimum(paper.trajectory, 1.0)
    first = crit(o)
    assert sum(done) == 12
    assert crit(o) == first and sum(done) == 12  # remembered, not run again


def test_the_registered_criterion_needs_the_case(paper):
    crit = get_criterion("robust")
    assert isinstance(crit, RobustCriterion)
    with pytest.raises(ConfigError, match="needs the case"):
        crit(_optimum(paper.trajectory, 1.0))
    with pytest.raises(ConfigError, match="runs of the robustness score"):
        RobustCriterion(runs=0)


def test_multistart_through_the_design_reports_each_score():
    """``criterion = "robust"`` in a file: the design binds the case, every optimum is scored on the
    file's apparatus, the table and the rows show it, the kept one has the lowest score."""
    from swingup.io import load_config
    from swingup.pipeline import design

    cfg = load_config(
        'preset = "paper"\n[trajectory]\ncriterion = "robust"\nguesses = ["linear", "rest"]\nrobust_runs = 20\nrobust_seed = 2\n'
        "[sensors]\nangle_counts = 4096\n"
    )
    crit = cfg.to_case().robust.multistart.criterion
    assert isinstance(crit, RobustCriterion)
    assert (crit.runs, crit.seed, crit.scenario.sensors.angle_counts) == (20, 2, 4096)
    d = design(cfg.to_case())
    ms = d.trajectory.report.multistart
    assert ms.criterion == "robust"
    assert len(ms.scores) == len(ms.optima) == len(ms.details)
    assert ms.best == int(np.argmin(ms.scores))
    rows = ms.rows()
    assert all(r["robust_runs"] == 20 and r["robust_seed"] == 2 for r in rows)
    assert "robust success" in ms.table()


def test_robust_keys_need_the_robust_criterion():
    from swingup.io import load_config

    with pytest.raises(ConfigError, match="robust_runs"):
        load_config('preset = "paper"\n[trajectory]\nrobust_runs = 20\n').to_case()


# ------------------------------------------------------------------ the defaults of swingup robust --preset
def _robust_args(*argv):
    from swingup.cli import build_parser

    return build_parser().parse_args(["robust", *argv])


def test_robust_preset_is_the_apparatus_design_and_plain_preset_the_old_one():
    from swingup.cli.robust import _experiment
    from swingup.io import ROBUST_PRESETS, robust_preset_config

    cfg = _experiment(_robust_args("--preset", "triple"))
    assert cfg == robust_preset_config("triple")
    case = cfg.to_case()
    assert case.name == "triple" and case.problem.T == 4.0 and case.problem.state_bounds["x"] == (-0.30, 0.30)
    assert isinstance(case.robust.multistart.criterion, RobustCriterion)
    assert case.track == pytest.approx(0.52)
    assert case.collocation.path_bounds == "points"
    plain = _experiment(_robust_args("--preset", "triple", "--plain-preset")).to_case()
    assert plain.problem.T == 3.0 and not isinstance(plain.robust.multistart.criterion, RobustCriterion)
    # a preset without an entry is tested as swingup run designs it
    assert "double" not in ROBUST_PRESETS
    assert _experiment(_robust_args("--preset", "double")).to_case().problem.T == 2.5
    with pytest.raises(ConfigError, match="--plain-preset"):
        _experiment(_robust_args("--plain-preset"))


def test_swingup_robust_shows_each_optimum_score(tmp_path, monkeypatch, capsys):
    """The multi-start's optima with their robust scores reach summary.json and the HTML report."""
    import json

    from swingup.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "case.toml").write_text(
        'preset = "paper"\n[trajectory]\ncriterion = "robust"\nguesses = ["linear", "rest"]\nrobust_runs = 10\n', encoding="utf-8"
    )
    assert main(["robust", "case.toml", "--runs", "10", "--no-figures", "--workers", "1", "--out", "o"]) == 0
    data = json.loads((tmp_path / "o" / "summary.json").read_text(encoding="utf-8"))
    optima = data["multistart"]["optima"]
    assert data["multistart"]["criterion"] == "robust"
    assert optima and all(r["robust_runs"] == 10 and 0 <= r["robust_success"] <= 1 for r in optima)
    assert sum(r["kept"] for r in optima) == 1
    html = (tmp_path / "o" / "report.html").read_text(encoding="utf-8")
    assert "Local optima" in html and "robust_success" in html
    capsys.readouterr()


def test_the_triple_default_is_scored_on_the_standard_rig_and_uncertainty():
    from swingup.io import robust_preset_config

    crit = robust_preset_config("triple").to_case().robust.multistart.criterion
    s = crit.scenario.sensors  # the encoders of the rig, the rates from the file's Kalman filter
    assert (s.angle_counts, s.cart_resolution, s.velocity) == (2048, 1e-5, "kalman")
    assert (s.estimator.kalman_accel_angle, s.estimator.kalman_accel_cart) == (0.5, 100.0)
    assert crit.scenario.drive.name == "speed_loop" and crit.scenario.drive.tau == pytest.approx(0.01)
    assert crit.uncertainty == STANDARD_UNCERTAINTY
    assert (crit.runs, crit.seed) == (200, SCORE_SEED)


def test_the_ablation_rows_are_valid_experiments(monkeypatch):
    """benchmarks/robust_ablation.py: every row's file builds a case (no solve), each ingredient on its own."""
    import importlib.util
    import sys
    from pathlib import Path

    from swingup.io import ROBUST_PRESETS, load_config

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    sys.path.insert(0, str(bench))
    try:
        spec = importlib.util.spec_from_file_location("robust_ablation", bench / "robust_ablation.py")
        mod = importlib.util.module_from_spec(spec)
        monkeypatch.setitem(sys.modules, "robust_ablation", mod)  # its dataclass looks its module up
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(bench))
    cases = {}
    for row in mod.rows("triple"):
        text = ROBUST_PRESETS["triple"] if row.toml == "@all" else row.toml
        cases[row.label] = load_config(text).to_case()
    preset = cases["preset"]
    assert preset.problem.T == 3.0 and not isinstance(preset.robust.multistart.criterion, RobustCriterion)
    assert cases["+ horizon and mesh (T 4 s, 600 intervals)"].problem.T == 4.0
    reserve = cases["+ track reserve (0.30 m planned, stops at 0.52 m)"]
    assert reserve.problem.state_bounds["x"] == (-0.30, 0.30) and reserve.track == pytest.approx(0.52)
    assert cases["+ weights of the robust design"].R[0, 0] == pytest.approx(9.14)
    assert isinstance(cases["+ robust criterion over the multi-start"].robust.multistart.criterion, RobustCriterion)
    assert cases["all but the robust criterion (the cheapest optimum kept)"].robust.multistart.criterion == "objective"
    assert [r.label for r in mod.rows("double")][0].startswith("preset")
    # the filter's rows: its [sensors] on the preset; the default before it (backward differences
    # scored by its criterion, the cart weights tuned for them)
    from swingup.io import apparatus_setup

    label = "+ Kalman filter of the robust design"
    row = next(r for r in mod.rows("triple") if r.label == label)
    est = apparatus_setup(load_config(row.toml)).scenario.sensors.estimator
    assert (est.name, est.kalman_accel_angle, est.kalman_accel_cart) == ("kalman", 0.5, 100.0)
    assert cases[label].problem.T == 3.0
    former = next(r for r in mod.rows("triple") if r.label.startswith("all but the Kalman filter and"))
    cfg = load_config(former.toml)
    assert apparatus_setup(cfg).scenario.sensors.velocity == "backward"
    assert cfg.to_case().robust.multistart.criterion.scenario.sensors.velocity == "backward"
    assert np.diag(cfg.to_case().Q)[-2:].tolist() == [110.0, 4.03]
    assert np.diag(cases["all (the default of swingup robust)"].Q)[-2:].tolist() == [1100.0, 23.0]
    defaults = mod._scenario(apparatus_setup(load_config(ROBUST_PRESETS["triple"])).scenario, mod.Row("x", "@all", velocity="kalman-defaults"))
    assert (defaults.sensors.estimator.kalman_accel_angle, defaults.sensors.estimator.kalman_accel_cart) == (5.0, 1.0)


def test_the_limit_study_rows_are_valid_scenarios(triple_design):
    """benchmarks/robust_limit.py: every row's sensors and uncertainty build; the upright weights keep
    the gains continuous at the horizon (the sweep's terminal gain is the stabilising LQR's)."""
    import importlib.util
    import sys
    from dataclasses import replace
    from pathlib import Path

    from swingup.simulation.apparatus import Sensors

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    sys.path.insert(0, str(bench))
    try:
        spec = importlib.util.spec_from_file_location("robust_limit", bench / "robust_limit.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["robust_limit"] = mod  # its dataclass looks its module up
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(bench))
        sys.modules.pop("robust_limit", None)
    n = triple_design.system.n_states
    table = mod.rows(n)
    assert len({r.label for r in table}) == len(table)
    from swingup.io import apparatus_setup, load_config

    scenarios = {k: apparatus_setup(load_config(t)).scenario for k, t in mod.experiments().items()}
    assert scenarios["backward"].sensors.velocity == "backward" and scenarios["filter"].sensors.velocity == "kalman"
    assert {r.design for r in table} == {"backward", "filter"}
    for row in table:
        kw = dict(row.sensors)
        s = Sensors() if kw.pop("exact", False) else scenarios[row.design].sensors.replace(**kw)
        assert s.velocity in ("backward", "kalman", "exact")
        if row.sensors.get("velocity") == "kalman":  # a new estimator starts from its defaults
            assert s.estimator.kalman_accel_angle == 5.0
        replace(STANDARD_UNCERTAINTY, **row.uncertainty)
        if row.upright_q is not None:
            assert len(row.upright_q) == n
            d = mod._with_upright_weights(triple_design, row.upright_q)
            np.testing.assert_allclose(d.gains.K[-1], d.terminal.K, rtol=1e-9, atol=1e-9)
            assert not np.allclose(d.terminal.K, triple_design.terminal.K, rtol=1e-6)
