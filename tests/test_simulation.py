"""Model-in-the-loop simulation: the paper's Fig. 9, success logic, RK4 accuracy, compiled vs VM loops."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from swingup.codegen import StepLoop, compiler_available
from swingup.control import TwoDofController
from swingup.errors import NumericalError, ShapeError
from swingup.lqr import tvlqr
from swingup.models import double_pendulum, paper_pendulum
from swingup.pipeline import design, get_case
from swingup.simulation import SimulationResult, SuccessCriteria, simulate
from swingup.simulation.ideal import closed_loop_step_function
from swingup.trajectory import paper_problem

NAMES = ("phi1", "dphi1", "x", "dx")


@pytest.fixture(scope="module")
def traj(paper_trajectory):
    return paper_trajectory


@pytest.fixture(scope="module")
def designs(traj):
    """The paper case tracking the dense interpolant and the paper's 10 ms linear grid."""
    return {mode: design(get_case("paper").replace(reference=mode), trajectory=traj) for mode in ("dense", "paper")}


def _result(x: np.ndarray, *, u: np.ndarray | None = None, u_ref: np.ndarray | None = None, track: float | None = None) -> SimulationResult:
    x = np.asarray(x, dtype=float)
    M = x.shape[0]
    return SimulationResult(
        t=np.arange(M) * 1e-3,
        x=x,
        u=np.zeros((M, 1)) if u is None else u,
        x_ref=np.zeros((M, 4)),
        u_ref=np.zeros((M, 1)) if u_ref is None else u_ref,
        closed_loop=True,
        states=paper_pendulum().states,
        inputs=paper_pendulum().inputs,
        criteria=SuccessCriteria(track=track),
    )


# ---------------------------------------------------------------------------------------- the paper's Fig. 9
@pytest.mark.parametrize("mode", ["dense", "paper"])
def test_closed_loop_ends_upright_and_open_loop_does_not(designs, mode: str) -> None:
    d = designs[mode]
    assert d.case.reference == mode
    closed = d.simulate()
    assert closed.t[-1] == pytest.approx(4.0) and closed.x.shape == (4001, 4) and closed.u.shape == (4001, 1)
    phi_end = closed.final_error[0]
    assert abs(phi_end) < 1e-3 and abs(closed.x[-1, 2]) < 1e-3  # observed ~5e-6 rad and ~2e-4 m
    assert closed.success and not closed.left_track and not closed.diverged
    assert np.max(np.abs(closed.x[:, 2])) <= d.case.track
    opened = d.simulate(closed_loop=False)
    assert not opened.closed_loop
    assert abs(opened.final_error[0]) > 0.1  # the rod falls without feedback (observed 0.55 / 0.86 rad)
    assert not opened.success
    np.testing.assert_array_equal(opened.u, opened.u_ref)  # feed-forward only


def test_paper_grid_reference_is_not_dynamically_consistent(designs) -> None:
    """The 10 ms linear grid misses the dynamics between samples: its open loop strays further."""
    dense, paper = (designs[k].simulate(closed_loop=False) for k in ("dense", "paper"))
    assert abs(paper.final_error[2]) > 10 * abs(dense.final_error[2])
    assert designs["paper"].reference.breakpoints.size == 201


def test_reference_is_held_after_the_horizon(designs) -> None:
    d = designs["dense"]
    res = d.simulate()
    after = res.t >= 2.0
    np.testing.assert_allclose(res.x_ref[after], np.broadcast_to(d.gains.x_ref[-1], res.x_ref[after].shape), rtol=0, atol=0)
    np.testing.assert_array_equal(res.u_ref[after], np.broadcast_to(d.gains.u_ref[-1], res.u_ref[after].shape))


def test_cost_of_a_run_follows_eq23(designs) -> None:
    res = designs["dense"].simulate()
    e = res.x - res.x_ref
    e[:, 0] = np.angle(np.exp(1j * e[:, 0]))  # wrapped angle error, computed another way
    w = 1e-4
    J = np.sum(e**2) + w * np.sum(res.u**2)
    assert res.cost(w, feedback_only=False) == pytest.approx(J, rel=1e-12)
    parts = res.cost_parts(w)
    assert set(parts) == set(NAMES) | {"energy"}
    assert sum(parts.values()) == pytest.approx(res.cost(w), rel=1e-14)
    J_fb = np.sum(e**2) + w * np.sum((res.u - res.u_ref) ** 2)
    assert res.cost(w) == pytest.approx(J_fb, rel=1e-12)  # the default: energy of the feedback part
    m = res.metrics(w)
    assert m["success"] is True and m["cost_J"] == pytest.approx(J_fb, rel=1e-12)
    assert m["cost_J_total_u"] == pytest.approx(J, rel=1e-12)
    np.testing.assert_allclose(list(m["final_error"].values()), res.final_error, rtol=0, atol=0)
    np.testing.assert_allclose(res.max_tracking_error, np.max(np.abs(e), axis=0), rtol=1e-12, atol=1e-15)


# ---------------------------------------------------------------------------------------- success logic
def test_success_flag_tolerances() -> None:
    base = np.zeros((3, 4))
    assert _result(base).success

    def final(err: list[float]) -> SimulationResult:
        x = base.copy()
        x[-1] = err
        return _result(x)

    assert final([5e-4, 0, 0, 0]).success and not final([2e-3, 0, 0, 0]).success  # angle: 1e-3 rad
    assert final([2 * np.pi - 1e-4, 0, 0, 0]).success  # wrapped: -1e-4 rad
    assert final([0, 0, 5e-4, 0]).success and not final([0, 0, 2e-3, 0]).success  # position: 1e-3 m
    assert final([0, 5e-3, 0, 5e-3]).success  # rates: 1e-2
    assert not final([0, 2e-2, 0, 0]).success and not final([0, 0, 0, 2e-2]).success
    # only the final state counts for the tolerances
    x = base.copy()
    x[1] = [0.5, 3.0, 0.2, 1.0]
    assert _result(x).success


def test_leaving_the_track_fails() -> None:
    x = np.zeros((3, 4))
    x[1, 2] = 0.6
    assert _result(x, track=0.52).left_track and not _result(x, track=0.52).success
    assert not _result(x).left_track  # no track given
    x[1, 2] = -0.52  # on the end of the track is still on it
    assert not _result(x, track=0.52).left_track


def test_diverged_run() -> None:
    x = np.zeros((3, 4))
    x[2, 1] = np.nan
    res = _result(x)
    assert res.diverged and not res.success
    assert res.cost() == np.inf and all(v == np.inf for v in res.cost_parts().values())
    assert np.all(res.max_tracking_error == np.inf)
    u = np.zeros((3, 1))
    u[1] = np.inf
    assert _result(np.zeros((3, 4)), u=u).diverged


def test_unstable_feedback_diverges_in_simulation() -> None:
    sys1 = paper_pendulum()
    t = np.linspace(0.0, 1.0, 11)
    K = np.zeros((11, 1, 4))
    K[:, 0, 3] = 1e3  # dx' = u = 1000 dx: overflows within a second
    c = TwoDofController(t, np.zeros((11, 4)), np.zeros((11, 1)), K, sys1.angle_mask)
    res = simulate(sys1, c, x0=[0.0, 0.0, 0.0, 1e-3], t_end=2.0)
    assert res.diverged and not res.success and res.cost() == np.inf
    assert res.metrics()["max_abs_u"] == np.inf


# ---------------------------------------------------------------------------------------- integrator accuracy
def test_rk4_plant_integration_against_dop853() -> None:
    """Zero-order hold + classical RK4: compare with DOP853 (tol 1e-12) under the same held inputs.

    Observed at a 10 ms step: 4.4e-6 with one RK4 step per period, 2.8e-7 with two (order 3.97)."""
    sys1 = paper_pendulum()
    ts = np.linspace(0.0, 2.0, 2001)
    U = (8 * np.sin(3 * np.pi * ts) * np.exp(-ts))[:, None]
    X = np.zeros((2001, 4))
    X[:, 0] = np.pi
    c = TwoDofController(ts, X, U, np.zeros((2001, 1, 4)), sys1.angle_mask, feedback=False)
    x0 = [np.pi - 0.5, 0.3, 0.0, 0.0]
    runs = {s: simulate(sys1, c, x0=x0, t_end=2.0, dt=0.01, substeps=s) for s in (1, 2)}
    r = runs[1]
    np.testing.assert_array_equal(runs[2].u, r.u)  # open loop: the same held inputs
    ref = [r.x[0]]
    for k in range(r.t.size - 1):
        uk = r.u[k]
        sol = solve_ivp(lambda t, y, uk=uk: sys1.f(y, uk), (r.t[k], r.t[k + 1]), ref[-1], method="DOP853", rtol=1e-12, atol=1e-12)
        ref.append(sol.y[:, -1])
    ref = np.array(ref)
    e1, e2 = (np.max(np.abs(runs[s].x - ref)) for s in (1, 2))
    assert e1 < 1e-5
    assert 3.7 < np.log2(e1 / e2) < 4.3


# ---------------------------------------------------------------------------------------- compiled vs VM
@pytest.mark.skipif(not compiler_available(), reason="needs a C compiler for the compiled loop")
def test_compiled_step_loop_equals_casadi_vm(designs) -> None:
    d = designs["dense"]
    sys1 = d.system
    fn = closed_loop_step_function(sys1)
    compiled, vm = StepLoop(fn), StepLoop(fn, compile=False)
    assert compiled.compiled and not vm.compiled
    c = d.controller()
    t = np.arange(3001) * 1e-3
    xr, ur, K = c.sample(t)
    Kf = K.transpose(0, 2, 1).reshape(t.size, 4)
    x0 = np.array([np.pi + 0.2, 0.5, 0.0, 0.0])
    args = [xr[:-1], ur[:-1], Kf[:-1], sys1.param_values, 1e-3, 1.0, [-np.inf], [np.inf]]
    f1, s1, (u1,) = compiled(x0, args, 3000)
    f2, s2, (u2,) = vm(x0, args, 3000)
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(u1, u2)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(f1, s1[-1])
    # the loop is what simulate() runs
    res = simulate(sys1, c, x0=x0, t_end=3.0)
    np.testing.assert_array_equal(res.x[1:], s1)
    np.testing.assert_array_equal(res.u[:-1], u1)


@pytest.mark.skipif(not compiler_available(), reason="needs a C compiler for the compiled loop")
def test_pipeline_without_compiler_gives_identical_results(designs, monkeypatch: pytest.MonkeyPatch) -> None:
    d = designs["dense"]
    x0 = [np.pi + 0.1, 0.0, 0.0, 0.0]
    g_c = d.gains
    r_c = simulate(d.system, d.controller(), x0=x0)
    monkeypatch.setenv("SWINGUP_NO_COMPILE", "1")
    fresh = paper_pendulum()  # a new model object: its loops are built anew, now in CasADi's VM
    g_v = tvlqr(fresh, d.reference, d.case.Q, d.case.R)
    r_v = simulate(fresh, TwoDofController.from_schedule(g_v), x0=x0)
    np.testing.assert_array_equal(g_v.P, g_c.P)
    np.testing.assert_array_equal(g_v.K, g_c.K)
    np.testing.assert_array_equal(r_v.x, r_c.x)
    np.testing.assert_array_equal(r_v.u, r_c.u)


# ---------------------------------------------------------------------------------------- parameters, errors
def test_plant_parameters_override(designs) -> None:
    d = designs["dense"]
    light = d.system.with_params(g=9.0)
    a = simulate(d.system, d.controller(), params=light.param_values)
    b = simulate(light, d.controller())
    np.testing.assert_array_equal(a.x, b.x)
    assert not np.array_equal(a.x, d.simulate().x)
    assert abs(a.final_error[0]) < 1e-2  # the feedback still brings the rod up with an 8 % error in g


def test_bad_simulation_inputs(designs) -> None:
    d = designs["dense"]
    c = d.controller()
    sys1 = d.system
    with pytest.raises(ShapeError, match=r"x0 must have shape \(4,\), got \(3,\)"):
        simulate(sys1, c, x0=[np.pi, 0.0, 0.0])
    with pytest.raises(NumericalError, match="x0 contains NaN"):
        simulate(sys1, c, x0=[np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="the controller is for 4 states / 1 inputs, the plant has 6 / 1"):
        simulate(double_pendulum(), c)
    with pytest.raises(ShapeError, match="substeps must be a whole number >= 1"):
        simulate(sys1, c, substeps=0)
    with pytest.raises(ShapeError, match=r"substeps must be a whole number >= 1 \(RK4 steps per control period\), got 1.5"):
        simulate(sys1, c, substeps=1.5)
    with pytest.raises(ShapeError, match=r"^t_end must be a positive number of seconds, got -4.0$"):
        simulate(sys1, c, t_end=-4)
    with pytest.raises(ShapeError, match=r"t_end \(1.0005 s\) is not a whole number of dt = 0.001 s"):
        simulate(sys1, c, t_end=1.0005)
    with pytest.raises(ShapeError, match=r"params must have shape \(6,\), got \(3,\)"):
        simulate(sys1, c, params=np.ones(3))
    with pytest.raises(ShapeError, match="dt must be a positive number of seconds, got 0.0"):
        simulate(sys1, c, dt=0.0)


def test_case_checks_its_grids_and_track_before_solving() -> None:
    """A case whose grids do not fit, or with an off-centre track, fails at once with what to change."""
    from swingup.errors import ConfigError
    from swingup.pipeline import get_case

    base = get_case("paper")
    with pytest.raises(ConfigError, match=r"the horizon T \(2.005 s\) is not a whole number of paper_sample_dt = 0.01 s"):
        base.replace(problem=paper_problem(T=2.005), reference="paper", t_end=4.0)
    with pytest.raises(ConfigError, match=r"t_end \(4.0005 s\) is not a whole number of dt = 0.001 s"):
        base.replace(t_end=4.0005)
    off_centre = base.problem.replace(state_bounds={"x": (-0.2, 0.6)})
    with pytest.raises(ConfigError, match=r"track bound on x must be symmetric.*\[-0.2, 0.6\]"):
        base.replace(problem=off_centre)
    # the dense reference has no 10 ms grid: any horizon on the 1 ms grid is fine
    assert base.replace(problem=paper_problem(T=2.005)).problem.T == 2.005


def test_success_criteria_are_checked_and_blow_ups_diverge() -> None:
    from swingup.simulation.result import DIVERGENCE_BOUND

    for bad in ({"angle_tol": -1.0}, {"rate_tol": 0.0}, {"position_tol": np.nan}, {"track": -0.5}):
        with pytest.raises(ShapeError, match="must be a positive"):
            SuccessCriteria(**bad)
    t = np.linspace(0.0, 1.0, 5)
    x = np.zeros((5, 4))
    x[2, 1] = 10 * DIVERGENCE_BOUND  # finite, but a blow-up
    res = SimulationResult(t, x, np.zeros((5, 1)), np.zeros((5, 4)), np.zeros((5, 1)), True, paper_pendulum().states, paper_pendulum().inputs)
    assert res.diverged and not res.success
