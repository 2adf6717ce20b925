"""Multiple shooting at the controller's sample time: the reference is the model's own zero-order-hold
response, the options are checked, fatrop solves the same NLP, and the method is selected from
TOML and the command line. (The tests every transcription passes are in test_transcriptions.py.)"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swingup.cli import main
from swingup.errors import ConfigError, ResourceLimitError, ShapeError
from swingup.io import load_config
from swingup.pipeline import design, get_case
from swingup.simulation import simulate
from swingup.trajectory import ShootingOptions, get_transcription, paper_problem
from swingup.trajectory.transcription import multiple_shooting as ms


@pytest.fixture(scope="module")
def ms_design():
    case = get_case("paper").replace(transcription="multiple_shooting", collocation=ShootingOptions(n_intervals=200))
    return design(case)


def test_the_feed_forward_reproduces_the_reference_at_every_sample(ms_design, paper_design) -> None:
    """Open loop on the design model: the states at the 1 ms samples are the reference's to rounding
    (the Hermite-Simpson reference, tracked the same way, drifts: the check can fail)."""
    for d, bound in ((ms_design, 1e-10), (paper_design, None)):
        run = d.simulate(closed_loop=False, t_end=d.case.problem.T)
        t, X, _ = d.trajectory.sample(d.case.dt)
        err = np.max(np.abs(run.x[: t.size] - X))
        if bound is None:
            assert err > 1e-6
        else:
            assert err < bound
    assert ms_design.simulate().success


@pytest.fixture(scope="module")
def foh_design():
    opts = ShootingOptions(n_intervals=200, input_hold="foh")
    return design(get_case("paper").replace(transcription="multiple_shooting", collocation=opts))


def test_the_first_order_hold_feed_forward_reproduces_the_reference_at_every_sample(foh_design, ms_design) -> None:
    """The controller looks the reference up at each sample and holds the command (the simulation's
    plant step): the first-order-hold reference, whose commands are held per sample, is its response
    to rounding; and the input runs on the line between the knots (10 ms apart)."""
    d = foh_design
    run = d.simulate(closed_loop=False, t_end=d.case.problem.T)
    t, X, U = d.trajectory.sample(d.case.dt)
    assert np.max(np.abs(run.x[: t.size] - X)) < 1e-10
    assert d.simulate().success
    knots = U[::10]  # the knot inputs, the samples on the line between them
    line = knots[:-1, None, :] + (np.arange(10) / 10.0)[None, :, None] * (knots[1:] - knots[:-1])[:, None, :]
    np.testing.assert_allclose(U[:-1], line.reshape(-1, 1), rtol=0, atol=1e-12)
    assert np.max(np.abs(np.diff(U[:-1, 0]))) < 0.5 * np.max(np.abs(np.diff(ms_design.trajectory.sample(1e-3)[2][:-1, 0])))
    assert U[0, 0] == 0.0 and U[-1, 0] == 0.0  # u0 at the first knot, uT at the last
    # the input changes at every sample: the reference's breakpoints are the samples
    np.testing.assert_allclose(d.trajectory.reference.breakpoints, t, atol=1e-12)
    # linear between 10 ms knots the optimum is the continuous one's to 1e-5; held over 10 ms 7e-4 above
    assert d.trajectory.stats.objective < ms_design.trajectory.stats.objective
    assert d.trajectory.stats.objective == pytest.approx(17.512724, rel=1e-5)


def test_the_held_input_is_constant_over_its_samples(ms_design) -> None:
    traj = ms_design.trajectory
    t, _, U = traj.sample(1e-3)
    held = U[:-1].reshape(200, 10)  # 200 intervals of 10 samples
    np.testing.assert_array_equal(held, held[:, :1] * np.ones((1, 10)))
    assert U[-1, 0] == 0.0 and U[0, 0] == 0.0  # uT from T on, u0 the first held input
    assert np.ptp(held[:, 0]) > 1.0


def test_the_options_are_checked() -> None:
    prob = paper_problem()
    member = get_transcription("multiple_shooting")
    with pytest.raises(ConfigError, match=r"T / n_intervals = 0.0\d+ s is not a whole number of samples of 0.001 s"):
        member.solve(prob, ShootingOptions(n_intervals=300))
    with pytest.raises(ConfigError, match=r"unknown solver 'snopt' for multiple shooting; valid: ipopt, fatrop"):
        ShootingOptions(solver="snopt")
    with pytest.raises(ShapeError, match=r"substeps must be a whole number >= 1"):
        ShootingOptions(substeps=0)
    with pytest.raises(ShapeError, match=r"sample_time must be a positive number"):
        ShootingOptions(sample_time=0.0)
    with pytest.raises(ConfigError, match=r"unknown input_hold 'linear' for multiple shooting; valid: zoh, foh"):
        ShootingOptions(input_hold="linear")
    with pytest.raises(ConfigError, match=r"fatrop needs the stage form .* use input_hold = 'zoh' with it"):
        ShootingOptions(input_hold="foh", solver="fatrop")
    with pytest.raises(ResourceLimitError, match=r"the multiple-shooting optimisation \(2e\+08 samples of 4 states\) would need about 1.16 TiB"):
        member.solve(prob, ShootingOptions(n_intervals=2, sample_time=1e-8))
    mesh = np.concatenate([np.linspace(0.0, 1.0, 11), np.linspace(1.0, 2.0, 21)[1:]])
    with pytest.raises(ConfigError, match=r"multiple shooting needs a uniform mesh"):
        member.solve(prob, ShootingOptions(mesh=mesh))


def test_refinement_halves_the_integration_step(ms_design) -> None:
    member = get_transcription("multiple_shooting")
    opts = ShootingOptions(n_intervals=200)
    finer = member.refine(ms_design.trajectory, opts, None, 1e-3)  # type: ignore[arg-type]
    assert finer.substeps == 2 and finer.initial_guess is ms_design.trajectory
    assert member.refine(ms_design.trajectory, dataclasses.replace(opts, substeps=16), None, 1e-3) is None  # type: ignore[arg-type]


def test_fatrop_detects_the_stages_and_solves_the_same_nlp() -> None:
    prob = paper_problem()
    opts = ShootingOptions(n_intervals=200, solver="fatrop")
    traj = get_transcription("multiple_shooting").solve(prob, opts)
    st = ms._nlp(prob, 200, 10, opts).solver.stats()
    assert list(st["nx"]) == [4] * 201 and list(st["nu"]) == [1] * 200 + [0]
    assert traj.stats.success and traj.stats.max_knot_defect < 1e-8
    X, U = traj.evaluate(np.array([0.0, 2.0]))
    np.testing.assert_allclose(X, [prob.x0, prob.xT], atol=1e-12)
    _, Xs, Us = traj.sample(1e-3)
    assert np.max(np.abs(Xs[:, 2])) <= 0.5 + 1e-9 and np.max(np.abs(Us)) <= 25.0 + 1e-9
    # its optimum is a local optimum of the same problem: IPOPT started there stays there
    again = get_transcription("multiple_shooting").solve(prob, dataclasses.replace(opts, solver="ipopt"), guess=traj)
    assert again.stats.objective == pytest.approx(traj.stats.objective, rel=1e-6)


@pytest.mark.slow
def test_toml_and_the_command_line_select_it(tmp_path, monkeypatch) -> None:
    cfg = load_config(
        'preset = "paper"\n[problem]\ntranscription = "multiple_shooting"\n'
        'transcription_options = {substeps = 2, solver = "fatrop"}\n[lqr]\ndiscrete = true\n'
    )
    case = cfg.to_case()
    assert case.transcription == "multiple_shooting" and case.discrete
    assert case.collocation == ShootingOptions(n_intervals=100, substeps=2, solver="fatrop")
    again = load_config(cfg.resolved(case).to_toml()).to_case()
    assert again.collocation == case.collocation and again.discrete
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "ms.toml"
    path.write_text('[output]\nformats = ["npz"]\nanimation = false\n')
    assert main(["run", str(path), "--transcription", "multiple_shooting", "--discrete-lqr"]) == 0
    saved = load_config(tmp_path / "out" / "ms" / "config.toml")
    assert saved.problem.transcription == "multiple_shooting" and saved.lqr.discrete is True


def test_the_closed_loop_integrates_with_the_references_substeps() -> None:
    """A reference integrated with 2 Runge-Kutta steps per sample (as the refinement makes it) is
    simulated with 2: the feed-forward reproduces it at every sample to rounding (with one step per
    sample it drifts by the integrators' difference: 5.9e-9 rad/s measured, at 1 ms RK4 is accurate)."""
    opts = ShootingOptions(n_intervals=400, substeps=2)  # 5 samples per interval: small kernels
    d = design(get_case("paper").replace(transcription="multiple_shooting", collocation=opts))
    assert d.trajectory.reference.substeps == 2 and d.trajectory.reference.sample_time == d.case.dt
    t, X, _ = d.trajectory.sample(d.case.dt)
    run = d.simulate(closed_loop=False, t_end=d.case.problem.T)
    assert np.max(np.abs(run.x[: t.size] - X)) < 1e-10
    one = simulate(d.system, d.controller(feedback=False), t_end=d.case.problem.T, dt=d.case.dt)
    assert np.max(np.abs(one.x[: t.size] - X)) > 1e-9
