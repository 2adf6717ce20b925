"""Region of attraction by simulation (swingup.analysis.roa, ``swingup robust --roa``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swingup.analysis import region_of_attraction
from swingup.errors import ConfigError
from swingup.simulation import SuccessCriteria
from swingup.simulation.apparatus import Scenario, apparatus_for
from swingup.simulation.result import state_tolerances


@pytest.fixture(scope="module")
def linear_case(paper_design):
    """The paper pendulum on the ideal drive with exact sensors, judged at its last sample with the
    design model's tolerances (1 mrad, 1 mm, 0.01 per second): for starts this small the closed loop is
    its linearisation, ``e(T) = e_nom + Phi e0``, and the largest level set has a closed form."""
    crit = SuccessCriteria.design()
    scenario = Scenario(criteria=crit)
    app = apparatus_for(paper_design, scenario)
    n = app.plant.n_states
    x0 = app.x0_with(np.zeros(n))
    x_end = app.controller.x_ref[-1, :n]
    h = 1e-4
    phi = np.zeros((n, n))
    for j in range(n):  # the closed loop's transition matrix, by central differences of the simulation
        ej = np.zeros(n)
        ej[j] = h
        phi[:, j] = (app.run(x0=x0 + ej).x[-1] - app.run(x0=x0 - ej).x[-1]) / (2 * h)
    e_nom = app.run(x0=x0).x[-1] - x_end
    P0 = 0.5 * (paper_design.gains.P[0] + paper_design.gains.P[0].T)
    tol = state_tolerances(app.plant.states, crit)
    # max over {e' P0 e <= rho} of |e_nom_i + (Phi e)_i| = |e_nom_i| + sqrt(rho (Phi P0^-1 Phi')_ii)
    M = phi @ np.linalg.inv(P0) @ phi.T
    rho_star = float(np.min((tol - np.abs(e_nom)) ** 2 / np.diag(M)))
    return scenario, rho_star


def test_linear_regime_estimate_is_bracketed_by_the_closed_form(paper_design, linear_case):
    scenario, rho_star = linear_case
    for seed in (1, 2):
        roa = region_of_attraction(paper_design, scenario, samples=100, seed=seed, box_points=0)
        assert roa.converged
        # an estimate by falsification lies above the true level (starts just outside fail) and near it
        assert rho_star * 0.98 <= roa.rho <= 2.0 * rho_star, (roa.rho, rho_star)


def test_level_set_uses_p0_of_the_riccati_solution_and_shrinks(paper_design):
    roa = region_of_attraction(paper_design, Scenario.paper_rig(), samples=30, seed=3, box_points=0)
    P = paper_design.gains.P[0]
    np.testing.assert_allclose(roa.P0, 0.5 * (P + P.T))
    np.testing.assert_allclose(roa.levels, np.einsum("ki,ij,kj->k", roa.errors, P, roa.errors), rtol=1e-10)
    assert np.all(np.diff(roa.history) <= 0) and roa.rho <= roa.rho_cap
    # every failed start lies on or outside the final set, every start inside it succeeded
    assert np.all(roa.levels[~roa.success] >= roa.rho)
    inside = roa.inside()
    assert inside.sum() >= roa.samples and roa.success[inside].all()
    # the funnel starts from the starts' own levels: V(0) recorded from the run equals e' P(0) e
    assert roa.funnel_rho[0] == pytest.approx(np.max(roa.levels[inside & roa.success]), rel=1e-9)
    assert roa.funnel_t.size == roa.funnel_rho.size and np.all(roa.funnel_rho > 0)


def test_success_is_monotone_in_rho_for_nested_sets(paper_design, linear_case):
    """Starts along the same directions, scaled: beyond the estimated level every direction fails
    further out, inside it every one succeeds (the level sets are nested)."""
    scenario, rho_star = linear_case
    roa = region_of_attraction(paper_design, scenario, samples=50, seed=4, box_points=0)
    app = apparatus_for(paper_design, scenario)
    x0 = app.x0_with(np.zeros(app.plant.n_states))
    rng = np.random.default_rng(0)
    L = np.linalg.cholesky(roa.P0)
    fails = []
    for scale in (0.25, 0.9, 4.0, 16.0):
        count = 0
        for _ in range(8):
            z = rng.standard_normal(L.shape[0])
            e = np.sqrt(scale * rho_star) * np.linalg.solve(L.T, z / np.linalg.norm(z))
            count += not app.run(x0=x0 + e).success
        fails.append(count)
    assert fails[0] == 0 and fails[1] == 0
    assert fails == sorted(fails) and fails[-1] > 0


def test_reproducible_by_seed_across_workers(paper_design):
    a = region_of_attraction(paper_design, Scenario.paper_rig(), samples=20, seed=5, box_points=3, workers=1)
    b = region_of_attraction(paper_design, Scenario.paper_rig(), samples=20, seed=5, box_points=3, workers=2)
    c = region_of_attraction(paper_design, Scenario.paper_rig(), samples=20, seed=6, box_points=0, workers=1)
    assert a.rho == b.rho and a.runs == b.runs
    np.testing.assert_array_equal(a.errors, b.errors)
    np.testing.assert_array_equal(a.box_plus, b.box_plus)
    np.testing.assert_array_equal(a.funnel_rho, b.funnel_rho)
    assert not np.array_equal(a.errors[: c.errors.shape[0]], c.errors[: a.errors.shape[0]])


def test_reproducible_on_dask_local(paper_design):
    pytest.importorskip("dask.distributed")
    a = region_of_attraction(paper_design, Scenario.paper_rig(), samples=10, seed=7, box_points=0, workers=1)
    b = region_of_attraction(paper_design, Scenario.paper_rig(), samples=10, seed=7, box_points=0, scheduler="local")
    assert a.rho == b.rho
    np.testing.assert_array_equal(a.funnel_rho, b.funnel_rho)


def test_box_per_state_bounds_the_axis_starts(paper_design):
    scenario = Scenario.paper_rig()
    roa = region_of_attraction(paper_design, scenario, samples=10, seed=8, box_points=6)
    app = apparatus_for(paper_design, scenario)
    n = app.plant.n_states
    x0 = app.x0_with(np.zeros(n))
    ix = app.plant.state_names.index("x")
    assert 0 < roa.box_plus[ix] < roa.box_cap[ix]  # the track limits the cart's start offset
    e = np.zeros(n)
    e[ix] = roa.box_plus[ix]
    assert app.run(x0=x0 + e, rng=np.random.default_rng(0)).success
    e[ix] = roa.box_cap[ix]
    assert not app.run(x0=x0 + e, rng=np.random.default_rng(0)).success
    # a failed axis start falsifies the level set as well: the first failing start along +x on the
    # documented grid (6 points geometric from cap/1000 to the cap, then 6 between the last success
    # and the first failure) bounds rho
    def fails(a):
        e[ix] = a
        return not app.run(x0=x0 + e).success

    grid = roa.box_cap[ix] * np.geomspace(1e-3, 1.0, 6)
    k = next(j for j, a in enumerate(grid) if fails(a))
    first = next((a for a in np.linspace(grid[k - 1], grid[k], 8)[1:-1] if fails(a)), grid[k])
    e[:] = 0.0
    e[ix] = first
    assert roa.box_plus[ix] < first and roa.rho <= float(e @ roa.P0 @ e)  # its level, as the search computes it


def test_aware_design_level_set_on_the_plant_errors():
    from swingup.pipeline import apparatus_design, get_case

    d = apparatus_design(get_case("paper"), aware=True, tau=0.01)
    roa = region_of_attraction(d, Scenario.paper_rig(), samples=10, seed=9, box_points=0)
    P = 0.5 * (d.gains.P[0] + d.gains.P[0].T)  # on (phi1, dphi1, x, dx, vsp)
    n = 4
    c = np.zeros(n)
    c[3] = 1.0  # the speed loop starts at the cart's rate: e_vsp = e_dx
    expected = P[:n, :n] + np.outer(P[:n, n], c) + np.outer(c, P[n, :n]) + P[n, n] * np.outer(c, c)
    np.testing.assert_allclose(roa.P0, expected, rtol=1e-12)
    inside = roa.inside() & roa.success
    assert roa.funnel_rho[0] == pytest.approx(np.max(roa.levels[inside]), rel=1e-9)


def test_nominal_start_that_fails_gives_an_empty_region(paper_design):
    roa = region_of_attraction(paper_design, Scenario.paper_rig(track=0.1), samples=10, seed=0)  # hits the stops
    assert roa.rho == 0.0 and roa.runs == 1 and not np.any(roa.box_plus)


def test_scenario_offset_is_refused(paper_design):
    with pytest.raises(ConfigError, match="x0_offset"):
        region_of_attraction(paper_design, Scenario.paper_rig(x0_offset={"x": 0.01}))


def test_bad_options_are_refused(paper_design):
    for kw, word in (({"samples": 0}, "samples"), ({"box_points": -1}, "box_points"), ({"validate": -2}, "validate"),
                     ({"bounds": {"angle": -1.0}}, "bound"), ({"bounds": {"speed": 1.0}}, "unknown ROA bound")):
        with pytest.raises(ConfigError, match=word):
            region_of_attraction(paper_design, Scenario.paper_rig(), **kw)


def test_cli_roa_writes_funnel_table_and_report(tmp_path, capsys):
    from swingup.cli import main

    out = tmp_path / "roa"
    rc = main(["robust", "--roa", "--preset", "paper", "--roa-samples", "10", "--roa-validate", "5", "--seed", "2",
               "--workers", "1", "--format", "png,svg", "--dpi", "60", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "level set e' P(0) e <" in text and "validation: " in text
    data = json.loads((out / "summary.json").read_text())
    assert data["samples"] == 10 and data["seed"] == 2 and data["validation"]["runs"] == 5
    assert set(data["box"]) == {"phi1", "dphi1", "x", "dx"}
    for name in ("funnel.png", "funnel.csv", "starts.csv", "report.html", "design.npz"):
        assert (out / name).is_file(), name
    assert (out / "funnel.svg").read_text().lstrip().startswith("<?xml")  # --format: the funnel in both formats
    from PIL import Image

    with Image.open(out / "funnel.png") as im:
        assert im.info["dpi"][0] == pytest.approx(60, abs=0.5)  # --dpi
    html = (out / "report.html").read_text()
    assert "region of attraction per state" in html and "funnel.png" in html
    rows = (out / "funnel.csv").read_text().splitlines()
    assert rows[0] == "t,rho" and len(rows) > 100


def test_cli_roa_refuses_replay(tmp_path):
    from swingup.cli import main

    rc = main(["robust", "--roa", "--replay", "1", "--out", str(tmp_path / "x")])
    assert rc == 2


def test_batch_measure_is_the_reduction_of_each_run(paper_design):
    from swingup.simulation.batch import RunSpec, run_batch

    app = apparatus_for(paper_design, Scenario.paper_rig())
    x0 = app.x0_with()
    specs = [RunSpec(index=i, seed=0, params=app.params_with(), tau=None, x0=x0 + 0.01 * i) for i in range(3)]

    def last_cart(record):  # a reduction of the record: the cart's position every 100 samples
        return np.asarray(record.x)[::100, 2]

    out = run_batch(app, specs, workers=2, measure=last_cart)
    for spec, summary in zip(specs, out, strict=True):
        np.testing.assert_array_equal(summary.measure, app.run(x0=spec.x0).x[::100, 2])
    assert run_batch(app, specs[:1])[0].measure is None


def test_cli_roa_aware_without_figures(tmp_path, capsys):
    from swingup.cli import main

    out = tmp_path / "aware"
    rc = main(["robust", "--roa", "--aware", "--preset", "paper", "--roa-samples", "5", "--roa-validate", "0", "--no-figures",
               "--workers", "1", "--out", str(out)])
    assert rc == 0 and "actuator-aware" in capsys.readouterr().out
    data = json.loads((out / "summary.json").read_text())
    assert data["design"]["aware"] and "vsp" in data["design"]["state_names"] and "validation" not in data
    assert not (out / "funnel.png").exists() and (out / "funnel.csv").is_file()


def test_level_measure_pickles_for_dask_workers(paper_design):
    import pickle

    from swingup.analysis.roa import LevelMeasure

    app = apparatus_for(paper_design, Scenario.paper_rig())
    P = np.repeat(paper_design.gains.P[:1], app.x_ref[::50].shape[0], axis=0)
    m = LevelMeasure(every=50, x_ref=np.array(app.x_ref[::50]), P=P, angles=np.array(app.controller.angle_mask), n=4)
    record = app.execute(app.run_inputs())
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(m))(record), m(record))
