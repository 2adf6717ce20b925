"""Monte Carlo robustness: Wilson interval, determinism, replay, Dask, CLI and config sections."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from swingup.analysis import Uncertainty, draw_specs, monte_carlo, replay, wilson_interval
from swingup.errors import ConfigError
from swingup.io import load_config
from swingup.simulation.apparatus import Scenario, Sensors, apparatus_for
from swingup.simulation.batch import run_batch


def test_wilson_interval_reference_values():
    # closed form at p = 1/2: centre 1/2, half-width z sqrt(n/4 + z^2/4) / (n + z^2)
    z = 1.959963984540054
    lo, hi = wilson_interval(50, 100)
    half = z * math.sqrt(100 / 4 + z * z / 4) / (100 + z * z)
    assert lo == pytest.approx(0.5 - half, rel=1e-12) and hi == pytest.approx(0.5 + half, rel=1e-12)
    lo, hi = wilson_interval(1000, 1000)
    assert hi == 1.0 and lo == pytest.approx(1000 / (1000 + z * z), rel=1e-12)
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and hi == pytest.approx(z * z / (20 + z * z), rel=1e-12)
    with pytest.raises(ConfigError):
        wilson_interval(3, 2)


def test_draws_follow_the_stated_distributions(paper_design):
    app = apparatus_for(paper_design, Scenario.paper_rig())
    unc = Uncertainty(param_rel=0.05, tau_range=(0.005, 0.02), angle_offset=0.01)
    specs = draw_specs(app, unc, 400, seed=7)
    P = np.array([s.params for s in specs]) / app.nominal_params
    names = app.plant.param_names
    varied = [i for i, k in enumerate(names) if k != "g"]
    assert np.all(np.abs(P[:, varied] - 1) <= 0.05 + 1e-12) and np.all(P[:, names.index("g")] == 1)
    assert np.max(np.abs(P[:, varied] - 1)) > 0.045  # the whole range is used
    taus = np.array([s.tau for s in specs])
    assert taus.min() >= 0.005 and taus.max() <= 0.02
    off = np.array([s.x0[0] - math.pi for s in specs])
    assert np.max(np.abs(off)) <= 0.01 and np.std(off) == pytest.approx(0.01 / math.sqrt(3), rel=0.15)
    again = draw_specs(app, unc, 400, seed=7)
    assert all(np.array_equal(a.params, b.params) and a.tau == b.tau for a, b in zip(specs, again, strict=True))


def test_batch_is_deterministic_for_a_seed_and_replayable(paper_design):
    sc = Scenario.paper_rig(sensors=Sensors.paper_rig(angle_noise=2e-4))
    mc1 = monte_carlo(paper_design, sc, runs=24, seed=3, workers=1)
    mc2 = monte_carlo(paper_design, sc, runs=24, seed=3, workers=2)
    for a, b in zip(mc1.summaries, mc2.summaries, strict=True):
        assert a.index == b.index and a.success == b.success
        np.testing.assert_array_equal(a.final_error, b.final_error)
    assert mc1.success_rate == 1.0
    worst = mc1.worst(1)[0]
    res = replay(paper_design, sc, mc1.uncertainty, 3, worst.index)
    np.testing.assert_array_equal(res.error[-1], worst.final_error)
    np.testing.assert_allclose(res.window_error(), worst.window_error)
    lo, hi = mc1.interval
    assert lo < 1.0 == hi


def test_report_write_and_failures(paper_design, tmp_path):
    sc = Scenario.paper_rig(tau=0.01, track=0.3)  # the swing-up needs about 0.31 m: every run hits the stop
    mc = monte_carlo(paper_design, sc, runs=8, seed=0)
    assert mc.successes == 0 and all(s.hit_stop for s in mc.summaries)
    assert not hasattr(mc, "write") and not hasattr(mc, "apparatus")  # results never write files, hold no live apparatus
    from swingup.viz import write_robust

    files = write_robust(mc, tmp_path, figures=True)
    rep = json.loads(files["summary"].read_text())
    assert rep["runs"] == 8 and rep["hit_stop"] == 8 and rep["wilson_interval"][0] == 0.0
    assert rep["worst"][0]["replay"].startswith("--seed 0 --replay")
    assert files["envelope"].stat().st_size > 0 and files["distributions"].stat().st_size > 0
    rows = files["runs"].read_text().splitlines()
    assert len(rows) == 9 and rows[0].startswith("index,seed,success")


def test_dask_matches_the_local_batch(paper_design):
    pytest.importorskip("dask.distributed", reason="dask is not installed (pip install 'swingup[dask]')")
    from swingup.simulation.batch import run_batch_dask

    app = apparatus_for(paper_design, Scenario.paper_rig())
    specs = draw_specs(app, Uncertainty(), 6, seed=2)
    local = run_batch(app, specs)
    remote = run_batch_dask(app, specs, "local", chunk=2)
    for a, b in zip(local, remote, strict=True):
        np.testing.assert_array_equal(a.final_error, b.final_error)


def test_config_sections_and_cli(tmp_path, capsys):
    from swingup.cli import main
    from swingup.io import scenario_from_config, uncertainty_from_config

    text = (
        'preset = "paper"\n[plant]\ntau = 0.015\nmismatch = {m1 = 0.02}\n[sensors]\nvelocity = "filtered"\n'
        "[scenario]\nx0_offset = {phi1 = 0.01}\n[scenario.uncertainty]\nruns = 6\nseed = 4\ntau_range = [0.01, 0.02]\n"
    )
    cfg = load_config(text)
    sc = scenario_from_config(cfg)
    assert sc.drive.kind == "speed_loop" and sc.drive.tau == 0.015 and sc.sensors.angle_counts == 2048
    assert sc.sensors.velocity == "filtered" and sc.mismatch == {"m1": 0.02}
    unc, runs, seed = uncertainty_from_config(cfg)
    assert (runs, seed, unc.tau_range) == (6, 4, (0.01, 0.02))
    with pytest.raises(ConfigError, match="unknown key"):
        load_config("[sensors]\ncounts = 5\n")
    with pytest.raises(ConfigError, match="unknown key"):
        load_config("[plant]\nspeed = 5\n")
    path = tmp_path / "exp.toml"
    path.write_text(text)
    out = tmp_path / "rob"
    assert main(["robust", str(path), "--out", str(out), "--workers", "1", "--worst", "1"]) == 0
    data = json.loads((out / "summary.json").read_text())
    assert data["runs"] == 6 and data["seed"] == 4 and data["scenario"]["sensors"]["velocity"] == "filtered"
    assert (out / "envelope.png").exists() and list(out.glob("worst_*.png"))
    assert main(["robust", str(path), "--out", str(out), "--replay", "2"]) == 0
    assert (out / "run_2.png").exists()
    assert "swing-ups" in capsys.readouterr().out
    assert main(["robust", str(path), "--out", str(out), "--replay", "6"]) == 2  # the batch has runs 0..5
    assert "--replay 6 is not a run of the batch (0 .. 5)" in capsys.readouterr().err


def test_robust_aware_writes_its_figures_and_design(tmp_path, capsys):
    from swingup.cli import main
    from swingup.io import load_design

    out = tmp_path / "aw"
    assert main(["robust", "--preset", "paper", "--runs", "8", "--aware", "--workers", "1", "--worst", "1", "--out", str(out)]) == 0
    assert (out / "envelope.png").stat().st_size > 1000 and list(out.glob("worst_*.png"))
    tables = load_design(out / "design.npz")
    assert tables.state_names[-1] == "vsp"
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "[plant]" in (out / "config.toml").read_text() or "preset" in (out / "config.toml").read_text()
    assert "Configuration" in html and "preset" in html  # the report carries the configuration


def test_a_blow_up_with_finite_numbers_counts_as_diverged():
    """A loop that blows up (rates of 1e200, still finite) is a divergence, not a track-end hit."""
    from swingup.simulation.apparatus import ApparatusResult
    from swingup.simulation.result import DIVERGENCE_BOUND

    assert DIVERGENCE_BOUND >= 1e6
    ok = np.zeros((5, 4))
    bad = ok.copy()
    bad[3, 1] = 1e200
    for x, expected in ((ok, False), (bad, True)):
        r = object.__new__(ApparatusResult)
        object.__setattr__(r, "x", x)
        object.__setattr__(r, "u", np.zeros((5, 1)))
        assert r.diverged is expected


def test_robust_report_states_the_success_rate_without_figures(tmp_path, capsys):
    from swingup.cli import main

    out = tmp_path / "nofig"
    assert main(["robust", "--runs", "12", "--seed", "3", "--workers", "1", "--no-figures", "--out", str(out)]) == 0
    data = json.loads((out / "summary.json").read_text())
    lo, hi = data["wilson_interval"]
    html = (out / "report.html").read_text(encoding="utf-8")
    assert not list(out.glob("*.png")) and '<img class="figure"' not in html
    headline = re.search(r'<p class="headline">(.*?)</p>', html).group(1)
    assert headline == (f"{data['successes']} of 12 runs swing up: {100 * data['success_rate']:.1f} % "
                        f"(95 % Wilson interval {100 * lo:.1f} to {100 * hi:.1f} %)")
    assert html.index('id="verdict"') < html.index("<nav>")
    assert "<h3>Final |error| over the runs</h3>" in html and "<td>rad/s</td>" in html  # the quantiles with units


def _identify_output(folder, parameters):
    """The files ``swingup identify`` writes that ``from`` reads (the summary with value and ci95)."""
    folder.mkdir()
    (folder / "identified.toml").write_text("[model]\n")
    params = {k: {"value": v, "stderr": h / 1.96, "ci95": [v - h, v + h], "nominal": v} for k, (v, h) in parameters.items()}
    (folder / "summary.json").write_text(json.dumps({"source": "swing.csv", "parameters": params}))


def test_uncertainty_from_identified_draws_inside_the_intervals(paper_design, tmp_path):
    from swingup.io import scenario_from_config, uncertainty_from_config

    J1, hJ, d1, hd, tau, ht = 7.5e-4, 2e-6, 4e-4, 3e-5, 0.013, 4e-4
    _identify_output(tmp_path / "ident", {"J1": (J1, hJ), "d1": (d1, hd), "tau": (tau, ht)})
    exp = tmp_path / "exp.toml"
    exp.write_text('preset = "paper"\n[scenario.uncertainty]\nparam_rel = 0.05\nfrom = "ident/identified.toml"\n')
    cfg = load_config(exp)
    unc, _, _ = uncertainty_from_config(cfg)
    app = apparatus_for(paper_design, scenario_from_config(cfg))
    specs = draw_specs(app, unc, 400, seed=5)
    names = app.plant.param_names
    P = np.array([s.params for s in specs])
    for k, c, h in (("J1", J1, hJ), ("d1", d1, hd)):
        v = P[:, names.index(k)]
        assert np.all(np.abs(v - c) <= h * (1 + 1e-12)) and np.max(np.abs(v - c)) > 0.9 * h
        assert np.mean(v) == pytest.approx(c, abs=0.1 * h)  # centred at the estimate
    taus = np.array([s.tau for s in specs])
    assert np.all(np.abs(taus - tau) <= ht * (1 + 1e-12)) and np.mean(taus) == pytest.approx(tau, abs=0.1 * ht)
    others = [i for i, k in enumerate(names) if k not in ("g", "J1", "d1")]
    rel = P[:, others] / app.nominal_params[others] - 1
    assert np.all(np.abs(rel) <= 0.05 + 1e-12) and np.max(np.abs(rel)) > 0.045  # the rest by param_rel
    assert "J1, d1, tau uniform in their identified intervals" in unc.describe() and "tau in [" not in unc.describe()
    # the draws of a batch without identified values are unchanged
    plain = draw_specs(app, Uncertainty(param_rel=0.05), 3, seed=5)
    assert all(np.array_equal(a.params, b.params) for a, b in zip(plain, draw_specs(app, Uncertainty(param_rel=0.05, identified={}), 3, seed=5), strict=True))


def test_uncertainty_from_identified_refuses_bad_files_and_names(paper_design, tmp_path):
    from swingup.io import uncertainty_from_config

    exp = tmp_path / "exp.toml"
    exp.write_text('preset = "paper"\n[scenario.uncertainty]\nfrom = "nowhere/identified.toml"\n')
    with pytest.raises(ConfigError, match=r"^\[scenario.uncertainty\] from: .*summary.json: no such file; name the folder") as err:
        uncertainty_from_config(load_config(exp))
    assert "\n" not in str(err.value)
    (tmp_path / "bad.json").write_text('{"parameters": {"J1": {"value": 1}}}')
    exp.write_text('preset = "paper"\n[scenario.uncertainty]\nfrom = "bad.json"\n')
    with pytest.raises(ConfigError, match="not the summary of swingup identify"):
        uncertainty_from_config(load_config(exp))
    with pytest.raises(ConfigError, match="unknown key 'from_file'"):
        load_config('[scenario.uncertainty]\nfrom_file = "x"\n')
    _identify_output(tmp_path / "other", {"Q7": (1.0, 0.1)})
    exp.write_text('preset = "paper"\n[scenario.uncertainty]\nfrom = "other"\n')
    unc, _, _ = uncertainty_from_config(load_config(exp))
    assert 'from = "other"' in load_config(exp).to_toml()  # written back under its TOML key
    assert load_config(load_config(exp).to_toml()).sections["scenario"].uncertainty.from_file == "other"
    app = apparatus_for(paper_design, Scenario.paper_rig())
    with pytest.raises(ConfigError, match="unknown parameter 'Q7' in the identified values; valid: .*J1"):
        draw_specs(app, unc, 2, seed=0)
    with pytest.raises(ConfigError, match=r"identified interval of d1, \[-1e-05, 3e-05\], reaches below 0"):
        Uncertainty(identified={"d1": (1e-5, 2e-5)})
