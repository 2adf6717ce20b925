"""The ``kalman`` velocity estimator: convergence, noise against backward differences, bias, closed loop, options."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swingup.analysis import Uncertainty, monte_carlo
from swingup.errors import ConfigError, ShapeError
from swingup.io import load_config
from swingup.models import double_pendulum, paper_pendulum
from swingup.pipeline import actuator_aware_case, design
from swingup.simulation.apparatus import ESTIMATORS, Scenario, Sensors, apparatus_for, run_sensors, simulate_apparatus
from swingup.simulation.apparatus.estimators.kalman import KALMAN_VARIANCE_FLOOR, estimator_model


@pytest.fixture(scope="module")
def rig_runs(paper_design):
    """The paper design on the paper rig (tau = 10 ms, 2048 counts, 10 um), backward vs kalman."""
    return {
        vel: simulate_apparatus(paper_design, Scenario.paper_rig(tau=0.01, sensors=Sensors.paper_rig(velocity=vel)))
        for vel in ("backward", "kalman")
    }


def _rates(plant) -> list[int]:
    return [i for i, s in enumerate(plant.state_names) if s.startswith("d")]


# ------------------------------------------------------------------------------------ convergence


@pytest.mark.parametrize("delay", [0, 2])
def test_exact_measurements_converge_to_the_true_state(paper_design, delay):
    """Exact positions, a wrong start (rates 0 where the pendulum swings): the estimate reaches the truth."""
    sim = paper_design.simulate()
    k0 = 1200  # mid swing: the true rates are far from the filter's initial zeros
    X, U = sim.x[k0:], sim.u[k0:, 0]
    plant = paper_design.system
    assert np.max(np.abs(X[0, _rates(plant)])) > 1.0
    Y = run_sensors(plant, Sensors(velocity="kalman", delay=delay), X, paper_design.case.dt, u=U)
    err = np.abs(Y - X)
    assert np.max(err[0]) > 1.0  # it starts wrong by 12 rad/s ...
    e = np.max(err, axis=1)
    assert e[100] < 0.1 and e[500] < 1e-5  # ... the error decays exponentially (time constant ~40 ms) ...
    assert np.max(err[800:]) < 1e-8  # ... to the true state (with a delay too: it is predicted forward)


def test_exact_measurements_converge_on_the_double_pendulum():
    plant = double_pendulum()
    dt, m = 1e-3, 800
    rng = np.random.default_rng(0)
    U = np.repeat(rng.uniform(-3, 3, m // 100), 100)  # piecewise-constant pushes of the cart
    x = np.array([0.2, 1.5, -0.1, -2.0, 0.0, 0.3])
    X = np.empty((m, 6))
    f = plant.casadi_f
    p = plant.param_values
    for k in range(m):  # RK4 at the sample period: the filter's own discretisation
        X[k] = x
        k1 = np.asarray(f(x, U[k], p)).ravel()
        k2 = np.asarray(f(x + dt / 2 * k1, U[k], p)).ravel()
        k3 = np.asarray(f(x + dt / 2 * k2, U[k], p)).ravel()
        k4 = np.asarray(f(x + dt * k3, U[k], p)).ravel()
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    Y = run_sensors(plant, Sensors(velocity="kalman"), X, dt, u=U)
    err = np.abs(Y - X)
    assert np.max(err[0]) > 1.0 and np.max(err[600:]) < 1e-6


# -------------------------------------------------------------------------------- quantised runs


def test_rate_error_far_below_backward_differences(rig_runs):
    """On the paper rig the filter's rate errors are a small fraction of the backward difference's.

    Measured (seed 0): RMS error of dphi1 0.995 rad/s (backward) against 0.023 rad/s (kalman), of dx
    4.24 mm/s against 0.92 mm/s; the angle itself 1.15 mrad against 0.60 mrad (a count is 3.07 mrad).
    """
    bw = rig_runs["backward"].metrics()["estimate_rms"]
    kf = rig_runs["kalman"].metrics()["estimate_rms"]
    assert bw["dphi1"] > 0.5 and kf["dphi1"] < bw["dphi1"] / 20
    assert kf["dx"] < bw["dx"] / 3
    assert kf["phi1"] < bw["phi1"] < 2 * math.pi / 2048


def test_unbiased_on_a_constant_velocity_cart():
    """The pendulum hangs, the cart runs at a constant speed (an exact solution with u = 0)."""
    plant = paper_pendulum()
    dt, m, v = 1e-3, 3000, 0.1234
    t = np.arange(m) * dt
    X = np.column_stack([np.zeros(m), np.zeros(m), -0.2 + v * t, np.full(m, v)])
    sens = Sensors.paper_rig(velocity="kalman", cart_noise=2e-6)
    Y = run_sensors(plant, sens, X, dt, u=np.zeros(m), rng=np.random.default_rng(1))
    e = Y[1000:] - X[1000:]  # after the start (the filter starts at rest)
    assert abs(np.mean(e[:, 3])) < 1e-4 * v  # no bias in the cart speed
    assert np.sqrt(np.mean(e[:, 3] ** 2)) < 2e-3  # m/s; a backward difference of 10 um counts: ~4 mm/s
    # the cart's quantisation reaches the link through the model (a cart acceleration swings it): zero mean
    assert abs(np.mean(e[:, 1])) < 1e-4 and abs(np.mean(e[:, 0])) < 1e-6 and abs(np.mean(e[:, 2])) < 1e-7
    bw = run_sensors(plant, Sensors.paper_rig(cart_noise=2e-6), X, dt, rng=np.random.default_rng(1))
    assert np.sqrt(np.mean(e[:, 3] ** 2)) < 0.5 * np.sqrt(np.mean((bw[1000:, 3] - v) ** 2))


# ---------------------------------------------------------------------------------- closed loop


def test_paper_design_swings_up_on_the_paper_rig_with_the_filter(rig_runs):
    res = rig_runs["kalman"]
    assert res.success and not res.hit_stop
    assert res.metrics()["window_error"]["dphi1"] < 0.2


def test_aware_design_filters_on_the_speed_loop_model(paper_design):
    aware = design(actuator_aware_case(paper_design.case, 0.01))
    assert estimator_model(aware.system, Sensors(velocity="kalman")) == ("speed_loop", pytest.approx(0.01))
    assert estimator_model(paper_design.system, Sensors(velocity="kalman")) == ("accel", 1.0)
    assert estimator_model(paper_design.system, Sensors(velocity="kalman", kalman_tau=0.02)) == ("speed_loop", 0.02)
    sc = Scenario.paper_rig(tau=0.015, sensors=Sensors.paper_rig(velocity="kalman"))
    app = apparatus_for(aware, sc)
    model = app.estimator.model_drive(app.context)  # the filter's model: the design's speed loop, not the plant's 15 ms
    assert model.name == "speed_loop" and model.tau == pytest.approx(0.01)
    res = app.run(seed=0)
    assert res.success
    assert res.metrics()["estimate_rms"]["dphi1"] < 0.1


def test_monte_carlo_with_the_filter_is_deterministic(paper_design):
    sc = Scenario.paper_rig(sensors=Sensors.paper_rig(velocity="kalman", angle_noise=2e-4))
    unc = Uncertainty(param_rel=0.05, tau_range=(0.005, 0.02), angle_offset=0.01)
    a = monte_carlo(paper_design, sc, unc, runs=8, seed=5, workers=1)
    b = monte_carlo(paper_design, sc, unc, runs=8, seed=5, workers=2)
    assert a.success_rate == 1.0
    for x, y in zip(a.summaries, b.summaries, strict=True):
        np.testing.assert_array_equal(x.final_error, y.final_error)


def test_measurement_variance_is_the_quantisation_plus_the_noise(paper_design):
    app = apparatus_for(paper_design, Scenario.paper_rig(sensors=Sensors.paper_rig(velocity="kalman", angle_noise=1e-3)))
    values = app.estimator.values(app.context, app.dt)
    np.testing.assert_array_equal(values["p_est"], paper_design.system.param_values)  # the design's, not the plant's
    count = 2 * math.pi / 2048
    np.testing.assert_allclose(values["r"], [count**2 / 12 + 1e-6 + KALMAN_VARIANCE_FLOOR, 1e-10 / 12 + KALMAN_VARIANCE_FLOOR])
    s = Sensors(velocity="kalman")
    np.testing.assert_allclose(values["q"], [s.kalman_accel_angle, s.kalman_accel_cart])  # the link's; the cart's (unused)
    np.testing.assert_allclose(values["q_input"], [s.kalman_accel_cart])  # the cart's enters through the input


# -------------------------------------------------------------------------------------- options


def test_bad_options_are_rejected(paper_design):
    assert "kalman" in ESTIMATORS
    for bad in (0.0, -1.0, float("nan"), float("inf"), "fast"):
        with pytest.raises(ConfigError, match="kalman_accel_angle"):
            Sensors(velocity="kalman", kalman_accel_angle=bad)
        with pytest.raises(ConfigError, match="kalman_accel_cart"):
            Sensors(velocity="kalman", kalman_accel_cart=bad)
    with pytest.raises(ConfigError, match="kalman_tau"):
        Sensors(velocity="kalman", kalman_tau=0.0)
    with pytest.raises(ConfigError, match="speed_loop drive"):
        apparatus_for(paper_design, Scenario(sensors=Sensors(velocity="kalman", kalman_tau=0.01)))
    plant = paper_pendulum()
    X = np.zeros((10, 4))
    with pytest.raises(ConfigError, match="needs u"):
        run_sensors(plant, Sensors(velocity="kalman"), X, 1e-3)
    with pytest.raises(ConfigError, match="needs vsp"):
        run_sensors(plant, Sensors(velocity="kalman", kalman_tau=0.01), X, 1e-3, u=np.zeros(10))
    with pytest.raises(ShapeError, match="one entry per sample"):
        run_sensors(plant, Sensors(velocity="kalman"), X, 1e-3, u=np.zeros(9))


def test_config_section(paper_design):
    from swingup.io import scenario_from_config

    cfg = load_config('[sensors]\nvelocity = "kalman"\nkalman_accel_angle = 8.0\nkalman_accel_cart = 2\nkalman_tau = 0.012\n')
    s = scenario_from_config(cfg).sensors
    assert (s.velocity, s.kalman_accel_angle, s.kalman_accel_cart, s.kalman_tau) == ("kalman", 8.0, 2.0, 0.012)
    assert s.angle_counts == 2048  # the rest from the paper's rig
    with pytest.raises(ConfigError, match="unknown key"):
        load_config('[sensors]\nvelocity = "kalman"\nkalman_q = 1.0\n')
    with pytest.raises(ConfigError, match="kalman_accel_cart must be a positive number"):
        load_config('[sensors]\nvelocity = "kalman"\nkalman_accel_cart = -1.0\n')
    with pytest.raises(ConfigError, match="velocity"):
        load_config('[sensors]\nvelocity = "luenberger"\n')
    with pytest.raises(ConfigError, match='apply to velocity = "kalman" only'):
        scenario_from_config(load_config("[sensors]\nkalman_accel_angle = 8.0\n"))


def _steady_covariance_vs_dare(plant, sensors, dt=1e-3, steps=20000):
    """Run the filter's own compiled step at the upright equilibrium until its covariance settles, and
    solve the discrete algebraic Riccati equation of the same linear model and noises independently."""
    import scipy.linalg as sla

    from swingup.simulation.apparatus import input_values
    from swingup.simulation.apparatus.drives.ideal import IdealDrive
    from swingup.simulation.apparatus.loop import loop_spec, sensor_function

    n = plant.n_states
    spec = loop_spec(plant, n_ctrl=n, drive=IdealDrive(), sensors=sensors)
    ctx, est, enc = spec.context, spec.estimator, spec.encoders
    f = sensor_function(spec)
    res = enc.resolutions(sensors)
    vals = est.values(ctx, dt)
    r, q, q_in = vals["r"], vals["q"], vals["q_input"][0]
    x = np.zeros(n)
    y0 = enc.read(x, res)
    mem = np.concatenate([est.initial_memory(ctx, y0, x, np.zeros(0), vals)] + ([np.tile(y0, spec.delay)] if spec.delay else []))
    consts = {"dt": dt, "res": res}
    consts.update({f"est_{k}": v for k, v in vals.items()})
    args = input_values(f, {"x": x, "noise": np.zeros(enc.n), "u": 0.0, **consts}, 1)
    for _ in range(steps):
        mem, _xh = f(mem, *args)
        mem = np.asarray(mem).ravel()
    _, P = est.unpack(ctx, mem)
    A, B = plant.linearize(np.zeros(n), np.zeros(1))
    F = np.eye(n) + A * dt + (A * dt) @ (A * dt) / 2  # the filter's documented transition matrix
    g = B * dt + A @ B * dt * dt / 2
    Qd = q_in**2 * g @ g.T
    for j in range(enc.n - 1):  # every link; the cart's acceleration enters through the input
        gj = np.zeros((n, 1))
        gj[enc.positions[j]], gj[enc.rates[j]] = dt * dt / 2, dt
        Qd += q[j] ** 2 * gj @ gj.T
    H = np.zeros((enc.n, n))
    for j in range(enc.n):
        H[j, enc.positions[j]] = 1
        if 0 < j < enc.n - 1:
            H[j, enc.positions[j - 1]] = -1  # encoders read the relative joint angles
    R = np.diag(r)
    Pp = sla.solve_discrete_are(F.T, H.T, Qd, R)
    Ppost = Pp - Pp @ H.T @ np.linalg.solve(H @ Pp @ H.T + R, H @ Pp)
    return P, Ppost


@pytest.mark.parametrize("which", ["paper", "double_noisy"])
def test_the_filter_settles_on_the_discrete_riccati_solution(which):
    from swingup.models import double_pendulum, paper_pendulum

    if which == "paper":
        P, ref = _steady_covariance_vs_dare(paper_pendulum(), Sensors.paper_rig(velocity="kalman"))
    else:
        P, ref = _steady_covariance_vs_dare(
            double_pendulum(), Sensors.paper_rig(velocity="kalman", angle_noise=1e-3, cart_noise=1e-4)
        )
    assert np.max(np.abs(P - ref)) <= 1e-8 * np.max(np.abs(ref))
