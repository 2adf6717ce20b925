"""The apparatus simulator: drive models, encoders, velocity estimators, delay, disturbances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swingup.control import TwoDofController
from swingup.errors import ConfigError, ShapeError
from swingup.models import double_pendulum, paper_pendulum, with_speed_loop
from swingup.models.actuator import base_model
from swingup.pipeline import actuator_aware_case, design
from swingup.simulation.apparatus import (
    Apparatus,
    Disturbance,
    Drive,
    Scenario,
    Sensors,
    apparatus_for,
    run_sensors,
    simulate_apparatus,
)


def _constant_controller(system, u: float, T: float = 1.0, dt: float = 1e-3, x_ref=None) -> TwoDofController:
    N = int(round(T / dt)) + 1
    n = system.n_states
    xr = np.zeros((N, n)) if x_ref is None else np.repeat(np.asarray(x_ref, float)[None], N, 0)
    return TwoDofController(
        np.linspace(0.0, T, N), xr, np.full((N, 1), u), np.zeros((N, 1, n)), system.angle_mask, feedback=False
    )


# ------------------------------------------------------------------------------------------- drive


def test_ideal_drive_with_exact_sensors_is_the_model_in_the_loop(paper_design):
    res = simulate_apparatus(paper_design, Scenario())
    ref = paper_design.simulate()
    np.testing.assert_array_equal(res.x, ref.x)
    np.testing.assert_array_equal(res.u[:-1], ref.u[:-1])  # one run type: (M+1, m) commands everywhere
    assert res.success and not res.hit_stop


def test_speed_loop_with_small_tau_reproduces_the_ideal_plant(paper_design):
    ideal = simulate_apparatus(paper_design, Scenario())
    errs = []
    for tau in (1e-3, 1e-4):
        sc = Scenario(drive=Drive.speed_loop(tau), substeps=10)
        res = simulate_apparatus(paper_design, sc)
        errs.append(np.max(np.abs(res.x - ideal.x), axis=0))
    # the lag's effect is first order in tau: ten times smaller tau, about ten times smaller error
    assert np.all(errs[1] < errs[0] / 5)
    assert np.max(errs[1]) < 5e-3


def test_speed_loop_is_a_first_order_lag_of_the_integrated_command():
    plant = paper_pendulum()
    c, tau = 2.0, 0.01
    ctrl = _constant_controller(plant, c, x_ref=[math.pi, 0, 0, 0])
    app = Apparatus(plant, ctrl, Scenario(drive=Drive.speed_loop(tau)), track=None, t_end=0.5)
    res = app.run()
    t = res.t
    v_exact = c * (t - tau * (1.0 - np.exp(-t / tau)))  # tau v' + v = c t, v(0) = 0
    np.testing.assert_allclose(res.vsp, c * t, atol=1e-12)
    np.testing.assert_allclose(res.x[:, 3], v_exact, atol=1e-7)
    np.testing.assert_allclose(res.a[:-1], (res.vsp[:-1] - res.x[:-1, 3]) / tau, atol=1e-9)


def test_speed_and_acceleration_limits():
    plant = paper_pendulum()
    ctrl = _constant_controller(plant, 20.0, x_ref=[math.pi, 0, 0, 0])
    app = Apparatus(plant, ctrl, Scenario(drive=Drive.speed_loop(0.01, v_max=0.5, a_max=8.0)), track=None, t_end=0.5)
    res = app.run()
    assert np.max(np.abs(res.vsp)) <= 0.5 + 1e-12
    assert np.max(np.abs(res.a)) <= 8.0 + 1e-12
    assert res.x[-1, 3] == pytest.approx(0.5, abs=1e-3)  # the cart settles at the speed limit
    ideal = Apparatus(plant, ctrl, Scenario(drive=Drive(a_max=8.0)), track=None, t_end=0.5).run()
    assert np.max(np.abs(ideal.a)) == pytest.approx(8.0)


def test_track_end_is_a_hard_stop():
    plant = paper_pendulum()
    ctrl = _constant_controller(plant, 2.0, x_ref=[math.pi, 0, 0, 0])
    res = Apparatus(plant, ctrl, Scenario(), track=0.1, t_end=1.0).run()
    # x = t^2 (u = 2): the stop at 0.1 m is passed in the step ending after sqrt(0.1) s
    assert res.hit_stop and not res.success
    assert res.failed_at == pytest.approx(math.ceil(math.sqrt(0.1) / 1e-3) * 1e-3, abs=1.5e-3)
    k = int(round(res.failed_at / 1e-3))
    assert np.all(res.x[k:] == res.x[k])  # frozen after the hit


# ----------------------------------------------------------------------------------------- sensors


def test_quantisation_error_is_at_most_half_a_count():
    rng = np.random.default_rng(3)
    for plant in (paper_pendulum(), double_pendulum()):
        n = plant.n_states
        X = rng.uniform(-4, 4, size=(500, n))
        sens = Sensors(angle_counts=2048, cart_resolution=10e-6)
        Y = run_sensors(plant, sens, X, 1e-3)
        res = 2 * math.pi / 2048
        angles = [i for i, s in enumerate(plant.state_names) if s.startswith("phi")]
        rel_true = np.diff(np.column_stack([np.zeros(len(X)), X[:, angles]]), axis=1)
        rel_meas = np.diff(np.column_stack([np.zeros(len(X)), Y[:, angles]]), axis=1)
        assert np.max(np.abs(rel_meas - rel_true)) <= res / 2 + 1e-12  # every joint encoder
        assert np.max(np.abs(Y[:, n - 2] - X[:, n - 2])) <= 5e-6 + 1e-15  # the cart
        assert np.allclose(np.round(rel_meas / res), rel_meas / res, atol=1e-9)  # whole counts


def test_backward_difference_of_a_ramp_is_exact():
    plant = paper_pendulum()
    dt, M = 1e-3, 200
    t = np.arange(M) * dt
    X = np.column_stack([0.3 + 2.0 * t, np.zeros(M), -0.1 + 0.5 * t, np.zeros(M)])
    Y = run_sensors(plant, Sensors(velocity="backward"), X, dt)
    assert Y[0, 1] == 0.0 and Y[0, 3] == 0.0  # no previous sample yet
    np.testing.assert_allclose(Y[1:, 1], 2.0, rtol=1e-9)
    np.testing.assert_allclose(Y[1:, 3], 0.5, rtol=1e-9)
    np.testing.assert_array_equal(Y[:, 0], X[:, 0])


def test_filtered_difference_of_a_ramp_is_the_first_order_response():
    plant = paper_pendulum()
    dt, M, tf = 1e-3, 200, 0.005
    t = np.arange(M) * dt
    X = np.column_stack([2.0 * t, np.zeros(M), np.zeros(M), np.zeros(M)])
    Y = run_sensors(plant, Sensors(velocity="filtered", filter_tc=tf), X, dt)
    alpha = math.exp(-dt / tf)
    k = np.arange(M)
    np.testing.assert_allclose(Y[:, 1], 2.0 * (1.0 - alpha**k), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("velocity", ["backward", "filtered", "exact"])
def test_delay_shifts_by_exactly_k_samples(velocity):
    plant = double_pendulum()
    rng = np.random.default_rng(1)
    X = np.cumsum(rng.normal(size=(300, plant.n_states)) * 0.01, axis=0)
    sens = Sensors(angle_counts=4096, cart_resolution=1e-5, velocity=velocity)
    Y0 = run_sensors(plant, sens, X, 1e-3)
    for d in (1, 3):
        Yd = run_sensors(plant, Sensors(angle_counts=4096, cart_resolution=1e-5, velocity=velocity, delay=d), X, 1e-3)
        np.testing.assert_array_equal(Yd[d:], Y0[:-d])


def test_noise_has_the_stated_spread_and_is_reproducible():
    plant = paper_pendulum()
    X = np.zeros((20000, 4))
    sens = Sensors(angle_noise=1e-3, cart_noise=2e-5)
    Y1 = run_sensors(plant, sens, X, 1e-3, rng=np.random.default_rng(5))
    Y2 = run_sensors(plant, sens, X, 1e-3, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(Y1, Y2)
    assert np.std(Y1[:, 0]) == pytest.approx(1e-3, rel=0.03)
    assert np.std(Y1[:, 2]) == pytest.approx(2e-5, rel=0.03)


# ------------------------------------------------------------------------------ mismatch, pushes


def test_impulse_and_step_disturbances_on_the_cart():
    plant = paper_pendulum()
    ctrl = _constant_controller(plant, 0.0, x_ref=[math.pi, 0, 0, 0])
    t_end, t0 = 1.0, 0.25
    base = Apparatus(plant, ctrl, Scenario(), track=None, t_end=t_end).run()
    kick = Apparatus(plant, ctrl, Scenario(disturbances=(Disturbance("impulse", t0, "dx", 0.2),)), track=None, t_end=t_end).run()
    step = Apparatus(plant, ctrl, Scenario(disturbances=(Disturbance("step", t0, "dx", 1.5),)), track=None, t_end=t_end).run()
    assert kick.x[-1, 2] - base.x[-1, 2] == pytest.approx(0.2 * (t_end - t0), rel=1e-9)
    assert step.x[-1, 2] - base.x[-1, 2] == pytest.approx(1.5 * (t_end - t0) ** 2 / 2, rel=1e-9)
    with pytest.raises(ConfigError):
        Apparatus(plant, ctrl, Scenario(disturbances=(Disturbance("impulse", t0, "x", 1.0),)), track=None, t_end=t_end)


def test_mismatch_offset_and_validation(paper_design):
    app = apparatus_for(paper_design, Scenario(mismatch={"m1": 0.1, "a1": -0.05}, x0_offset={"phi1": 0.01}))
    p0 = paper_design.system.params
    p = dict(zip(app.plant.param_names, app.params_with(), strict=True))
    assert p["m1"] == pytest.approx(1.1 * p0["m1"]) and p["a1"] == pytest.approx(0.95 * p0["a1"])
    assert app.x0_with()[0] == pytest.approx(math.pi + 0.01)
    with pytest.raises(ConfigError):
        apparatus_for(paper_design, Scenario(mismatch={"nope": 0.1})).params_with()
    with pytest.raises(ConfigError):
        Drive(kind="hydraulic")
    with pytest.raises(ConfigError):
        Sensors(velocity="psychic")
    with pytest.raises(ConfigError):
        Sensors(delay=-1)


def test_paper_design_swings_up_on_the_paper_rig(paper_design):
    res = simulate_apparatus(paper_design, Scenario.paper_rig(tau=0.01))
    assert res.success
    est = res.metrics()["estimate_rms"]
    assert est["phi1"] < 2 * math.pi / 2048  # the encoder's error stays within a count
    assert est["dphi1"] > 0.1  # backward differences of 3 mrad counts are noisy


def test_a_run_that_ends_before_the_horizon_is_not_a_swing_up(paper_design):
    """Judged against the reference at t_end, a run of 1 s (the pendulum mid-swing) succeeded."""
    short = simulate_apparatus(paper_design, Scenario(t_end=1.0))
    assert np.max(np.abs(short.error[-500:])) < 0.01  # it tracks the reference within the tolerances...
    assert not short.success  # ...but it is not upright: the horizon is 2 s
    assert short.failure() == "not a swing-up: the run ended at t = 1 s, before the end of the horizon (T = 2 s)"
    at_T = simulate_apparatus(paper_design, Scenario(t_end=2.0))  # its last 0.5 s are still the swing
    assert not at_T.success and at_T.failure().startswith("over the last 0.5 s: phi1 ")
    assert simulate_apparatus(paper_design, Scenario(t_end=2.5)).success  # upright for the whole window


def test_the_monte_carlo_success_needs_the_horizon_and_the_end_state(paper_design):
    from swingup.analysis import Uncertainty, draw_specs
    from swingup.simulation.batch import run_batch, summarise

    for t_end, ok in ((1.0, False), (4.0, True)):
        app = apparatus_for(paper_design, Scenario(t_end=t_end))
        specs = draw_specs(app, Uncertainty(param_rel=0.0, tau_range=None, angle_offset=0.0), 2, seed=0)
        fast = run_batch(app, specs)
        assert [s.success for s in fast] == [ok, ok]
        full = summarise(app, specs[0], app.run(params=specs[0].params, x0=specs[0].x0))
        assert full.success == ok
        np.testing.assert_array_equal(full.window_error, fast[0].window_error)
        np.testing.assert_array_equal(full.final_error, fast[0].final_error)


# ------------------------------------------------------------------------------ actuator-aware


def test_speed_loop_model_and_aware_design(paper_design):
    sys1 = paper_pendulum()
    aug = with_speed_loop(sys1, 0.02)
    assert aug.state_names[-1] == "vsp" and aug.param_names[-1] == "tau"
    x = np.array([0.3, -0.2, 0.1, 0.4, 0.9])
    f_aug = aug.f(x, [1.7])
    f0 = sys1.f(x[:4], [(0.9 - 0.4) / 0.02])
    np.testing.assert_allclose(f_aug[:4], f0, rtol=1e-12)
    assert f_aug[4] == 1.7
    assert base_model(aug).params == sys1.params
    with pytest.raises(ShapeError):
        with_speed_loop(aug, 0.02)
    d_aware = design(actuator_aware_case(paper_design.case, 0.02))
    assert d_aware.gains.state_names[-1] == "vsp" and d_aware.gains.K.shape[2] == 5
    res = simulate_apparatus(d_aware, Scenario(drive=Drive.speed_loop(0.02)))
    assert res.success and res.ctrl_names[-1] == "vsp"
    np.testing.assert_array_equal(res.xhat[:-1, 4], res.vsp[:-1])  # the controller knows its set-point
    with pytest.raises(ConfigError):
        simulate_apparatus(d_aware, Scenario())  # a vsp design needs the speed loop


def test_disturbances_that_do_not_fit_fail_before_a_run():
    from swingup.errors import ConfigError
    from swingup.models import paper_pendulum
    from swingup.simulation.apparatus import Disturbance, Scenario

    sys1 = paper_pendulum()
    with pytest.raises(ConfigError, match=r"a disturbance acts on a velocity state \(dphi1, dx\), got 'phi1'"):
        Scenario(disturbances=(Disturbance("impulse", 1.0, "phi1", 0.3),)).check_names(sys1, 4.0)
    with pytest.raises(ConfigError, match=r"a disturbance at t = 10 s comes after the run ends \(t_end = 4 s\)"):
        Scenario(disturbances=(Disturbance("impulse", 10.0, "dphi1", 50.0),)).check_names(sys1, 4.0)
    Scenario(disturbances=(Disturbance("impulse", 1.0, "dx", 0.1),)).check_names(sys1, 4.0)  # fits
