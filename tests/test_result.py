"""One closed-loop run type with one success definition: read-only arrays, the reference's end state,
the end of the horizon, the final window; the same judgement for every simulator and the real-time loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig_sim import sim_client, sim_pair
from swingup.analysis import Uncertainty, draw_specs
from swingup.models import paper_pendulum
from swingup.rig import ApparatusModel
from swingup.simulation import ApparatusCriteria, ClosedLoopRun, SimulationResult, SuccessCriteria, judge, simulate
from swingup.simulation.apparatus import ApparatusResult, Scenario, Sensors, apparatus_for, simulate_apparatus
from swingup.simulation.batch import noise_rng, run_batch, summarise
from swingup.simulation.result import state_tolerances


def _run(x, x_ref, *, t=None, criteria=None, horizon=None, **kw) -> ClosedLoopRun:
    x = np.asarray(x, dtype=float)
    M = x.shape[0]
    plant = paper_pendulum()
    return ClosedLoopRun(
        np.arange(M) * 1e-3 if t is None else t, x, np.zeros((M, 1)), np.asarray(x_ref, dtype=float), np.zeros((M, 1)), True,
        plant.states, plant.inputs, criteria or SuccessCriteria(), horizon=horizon, **kw,
    )


def test_every_simulator_returns_the_one_type_with_read_only_arrays(paper):
    assert SimulationResult is ClosedLoopRun is ApparatusResult
    assert ApparatusCriteria() == SuccessCriteria.apparatus() and type(ApparatusCriteria()) is SuccessCriteria
    runs = [paper.simulate(), simulate_apparatus(paper, Scenario.paper_rig())]
    for run in runs:
        assert isinstance(run, ClosedLoopRun) and run.success
        for name in ("t", "x", "u", "x_ref", "u_ref", "x_end"):
            arr = getattr(run, name)
            assert not arr.flags.writeable, name
            with pytest.raises(ValueError, match="read-only"):
                arr[..., 0] = 1.0
        assert run.u.shape == (run.t.size, 1) and run.horizon == paper.case.problem.T
        assert run.states == paper.system.states and run.inputs == paper.system.inputs
    app = runs[1]
    assert not app.xhat.flags.writeable and not app.applied.flags.writeable and app.vsp is not None


def test_a_run_that_ends_before_the_horizon_is_no_swing_up(paper):
    """It tracks its reference (at t = 1 s the error is far within the tolerances), but it is not upright."""
    crit = ApparatusCriteria(window=0.0)
    short = simulate(paper.system, paper.controller(), t_end=1.0, criteria=crit)
    assert np.all(np.abs(short.error[-1]) < state_tolerances(short.states, crit) / 10)  # following the reference...
    out = short.outcome()
    assert not out.success and not out.reached_horizon and out.score == math.inf
    assert out.reason == "not a swing-up: the run ended at t = 1 s, before the end of the horizon (T = 2 s)"
    assert abs(short.final_error[0]) > 1.0  # ...but the end state is upright and the pendulum is not yet


def test_errors_are_judged_against_the_end_state_over_the_window():
    """Perfect tracking of a reference that still moves inside the window is not "at the end"."""
    t = np.arange(501) * 1e-3
    x_ref = np.zeros((501, 4))
    x_ref[:, 0] = 0.2 * (1 - t / 0.5)  # the reference reaches the end state (upright) at the last sample
    run = _run(x_ref, x_ref, t=t, horizon=0.5, criteria=SuccessCriteria.apparatus(window=0.2))
    assert np.all(run.error == 0.0)
    out = run.outcome()
    assert not out.success and out.reason.startswith("over the last 0.2 s: phi1 0.08 > 0.05")
    assert out.window_error[0] == pytest.approx(0.08) and out.score == pytest.approx(0.08 / 0.05)
    # window 0 is the last sample only
    assert _run(x_ref, x_ref, t=t, horizon=0.5, criteria=SuccessCriteria.apparatus(window=0.0)).success


def test_the_failure_reasons_in_order():
    x = np.zeros((5, 4))
    assert _run(x, x).success and _run(x, x).failure() is None
    blown = x.copy()
    blown[2, 1] = np.nan
    assert _run(blown, x).failure() == "the loop diverged"
    assert _run(x, x, failed_at=0.003).failure() == "the run hit a track end at t = 0.003 s"
    off = x.copy()
    off[1, 2] = 0.6
    assert _run(off, x, criteria=SuccessCriteria(track=0.5)).failure() == "a position state left the track |x| <= 0.5"
    assert _run(x, x, stop_reason="safe stop").failure() == "the run was stopped early: safe stop"
    late = x.copy()
    late[-1, 1] = 0.5
    assert _run(late, x).failure() == "at the end: dphi1 0.5 > 0.01"


def test_criteria_presets_and_checks():
    assert SuccessCriteria.design() == SuccessCriteria() and SuccessCriteria().window == 0.0
    rig = SuccessCriteria.rig()
    assert (rig.angle_tol, rig.window, rig.rate_smoothing) == (0.05, 0.5, 0.02)
    assert ApparatusCriteria(angle_tol=0.1).replace(window=1.0) == SuccessCriteria(0.1, 0.05, 0.5, window=1.0)
    for bad in ({"window": -1.0}, {"rate_smoothing": math.nan}, {"angle_tol": 0.0}):
        with pytest.raises(ValueError, match="SuccessCriteria"):
            SuccessCriteria(**bad)


def test_rate_smoothing_averages_the_rates_before_the_window():
    t = np.arange(101) * 1e-3
    x = np.zeros((101, 4))
    x[::10, 1] = 2.0  # one-sample spikes of a backward difference: 2 rad/s every 10 ms, 0.2 on average
    crit = SuccessCriteria.apparatus(window=0.05)
    assert _run(x, x * 0, t=t, criteria=crit).window_error()[1] == 2.0
    smooth = _run(x, x * 0, t=t, criteria=crit.replace(rate_smoothing=0.02)).window_error()[1]
    assert smooth == pytest.approx(0.2)


def test_the_batch_judges_like_the_full_run(paper):
    """The batch's fast summary reads only the final window, with the same judgement (also a failing batch)."""
    for sc in (Scenario.paper_rig(sensors=Sensors.paper_rig(angle_noise=1e-3)), Scenario.paper_rig(track=0.3)):
        app = apparatus_for(paper, sc)
        specs = draw_specs(app, Uncertainty(), 4, seed=1)
        fast = run_batch(app, specs)
        for s, spec in zip(fast, specs, strict=True):
            full = summarise(app, spec, app.run(params=spec.params, tau=spec.tau, x0=spec.x0, rng=noise_rng(1, spec.index)))
            assert (s.success, s.hit_stop, s.diverged) == (full.success, full.hit_stop, full.diverged)
            np.testing.assert_array_equal(s.failed_at, full.failed_at)  # NaN: no stop
            np.testing.assert_array_equal(s.window_error, full.window_error)
            np.testing.assert_array_equal(s.final_error, full.final_error)
            assert s.score == full.score


def test_judge_on_the_window_rows_alone():
    t = np.arange(11) * 0.1
    x = np.zeros((11, 4))
    x[:9, 0] = 1.0  # far off before the window of the last 0.15 s
    states = paper_pendulum().states
    crit = SuccessCriteria.apparatus(window=0.15)
    whole = judge(t=t, x=x, x_end=np.zeros(4), states=states, criteria=crit, diverged=False, horizon=1.0)
    tail = judge(t=t[8:], x=x[8:], x_end=np.zeros(4), states=states, criteria=crit, diverged=False, horizon=1.0)
    assert whole.success and tail.success and whole.score == tail.score == 0.0


def test_the_real_time_loop_records_into_the_one_type(paper):
    clock, net, _srv = sim_pair(paper.system, apparatus=ApparatusModel())
    with sim_client(clock, net) as client:
        res = client.run(paper.controller(), states=paper.system.states, input_names=paper.system.input_names, t_end=1.0)
    assert res.completed and isinstance(res.run, ClosedLoopRun) and not res.run.x.flags.writeable
    assert res.run.criteria == SuccessCriteria.rig() and res.run.horizon == paper.case.problem.T
    assert not res.success  # it ran as planned, but stopped before the end of the horizon: no swing-up
    assert "before the end of the horizon" in res.failure()
    assert res.summary()["success"] is False


def test_window_errors_of_many_runs_are_those_of_each_run_alone():
    from swingup.simulation.result import window_errors

    rng = np.random.default_rng(4)
    t = np.arange(60) * 1e-3
    runs = rng.normal(0.0, 0.02, (5, 60, 4))
    runs[1, :, 0] += 2 * np.pi  # a wrapped angle
    runs[2, 50, 3] = np.nan  # not finite inside the window: inf
    runs[3, 5, 1] = np.inf  # before the window: not read
    states = paper_pendulum().states
    x_end = np.array([0.0, 0.01, 0.0, -0.01])
    for crit in (SuccessCriteria.apparatus(window=0.02), SuccessCriteria.rig(window=0.02, rate_smoothing=0.004)):
        many = window_errors(t, runs, x_end, states, crit, 1e-3)
        assert many.shape == (5, 4)
        for i in range(5):
            alone = judge(t=t, x=runs[i], x_end=x_end, states=states, criteria=crit, diverged=False, dt=1e-3).window_error
            np.testing.assert_array_equal(many[i], alone)
            np.testing.assert_array_equal(window_errors(t, runs[i], x_end, states, crit, 1e-3), alone)
        assert np.all(np.isinf(many[2])) and np.all(np.isfinite(many[3]))
