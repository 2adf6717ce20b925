"""Monte Carlo in lanes: several runs per compiled call, every run's numbers those of the run alone."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest

from swingup.analysis import Uncertainty, draw_specs
from swingup.codegen import StepLoop
from swingup.codegen.lanes import ISAS, LaneLoop, cpu_isa, lane_source
from swingup.errors import ConfigError, ShapeError
from swingup.simulation.apparatus import Scenario, Sensors, apparatus_for, input_values
from swingup.simulation.batch import run_batch

ESTIMATORS = ("exact", "backward", "filtered", "kalman")


def _same(a: object, b: object) -> bool:
    """Every field of two summaries equal to the last bit (NaN where NaN; a field that is None in both)."""

    def same(x: object, y: object) -> bool:
        if x is None or y is None:
            return x is y
        return np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)

    return all(same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))  # type: ignore[arg-type]


def _isas() -> list[str]:
    """The portable lanes and the widest this machine runs (and AVX2 between them where the CPU has it)."""
    best = cpu_isa()
    order = list(ISAS)  # widest first
    return order[order.index(best) :]


def _compiled_or_skip(loop: LaneLoop) -> None:
    if not loop.compiled:
        pytest.skip("no C compiler: the lanes are not built (runs go one at a time)")


@pytest.mark.parametrize("velocity", ESTIMATORS)
def test_batch_in_lanes_is_bit_identical_to_one_at_a_time(paper_design, velocity):
    # the rig with encoder noise (per-run noise in every lane), the standard draws (per-run parameters and tau)
    sensors = Sensors.paper_rig().replace(velocity=velocity, angle_noise=2e-3, cart_noise=2e-5)
    app = apparatus_for(paper_design, Scenario.paper_rig(sensors=sensors, t_end=1.5))
    width = app.backend.lane_width(app)
    if width == 0:
        pytest.skip("no C compiler: the lanes are not built (runs go one at a time)")
    specs = draw_specs(app, Uncertainty(), 2 * width + 3, seed=5)  # two whole vectors and a padded one
    alone = run_batch(app, specs, lanes=False)
    lanes = run_batch(app, specs, lanes=True, workers=2)
    assert [s.index for s in lanes] == [s.index for s in alone]
    assert all(_same(a, b) for a, b in zip(alone, lanes, strict=True))
    assert len({float(s.final_error[0]) for s in lanes}) > 1  # the runs differ from each other


def test_batch_in_lanes_with_a_failing_run_is_bit_identical(paper_design):
    # a short track: some runs hit it, their state freezes at different steps in different lanes
    app = apparatus_for(paper_design, Scenario.paper_rig(track=0.309))
    if app.backend.lane_width(app) == 0:
        pytest.skip("no C compiler")
    specs = draw_specs(app, Uncertainty(param_rel=0.2), 12, seed=0)
    alone = run_batch(app, specs, lanes=False)
    lanes = run_batch(app, specs)
    assert any(s.hit_stop for s in alone) and not all(s.hit_stop for s in alone)
    assert all(_same(a, b) for a, b in zip(alone, lanes, strict=True))


@pytest.mark.parametrize("isa", _isas())
def test_every_instruction_set_matches_the_step_loop(paper_design, isa):
    app = apparatus_for(paper_design, Scenario.paper_rig(sensors=Sensors.paper_rig().replace(angle_noise=1e-3)))
    step = app.backend.loop(app).step
    lanes = LaneLoop(step, isa=isa)
    _compiled_or_skip(lanes)
    specs = draw_specs(app, Uncertainty(), 5, seed=3)
    ris = [app.run_inputs(params=s.params, tau=s.tau, x0=s.x0, rng=np.random.default_rng(s.index)) for s in specs]
    names = step.name_in()[1:]
    per_lane = [n in ("p", "drive_tau", "exo") for n in names]
    values = []
    for name, lane in zip(names, per_lane, strict=True):
        vals = [{**app.tables, "exo": app.exo_array(ri), **ri.values}[name] for ri in ris]
        values.append(np.stack([np.asarray(v, dtype=float) for v in vals]) if lane else np.asarray(vals[0], dtype=float))
    S0 = np.stack([ri.S0 for ri in ris])
    final, rec, kept = lanes(S0, values, per_lane, app.n_steps, record=range(app.layout.size), outputs=[1, 2, 3])
    one = StepLoop(step)
    for i, ri in enumerate(ris):
        values_i = {**app.tables, "exo": app.exo_array(ri), **ri.values}
        fin, states, outs = one(ri.S0, input_values(step, values_i, 1), app.n_steps)
        np.testing.assert_array_equal(final[i], fin)
        np.testing.assert_array_equal(rec[i], states)
        for j in (1, 2, 3):
            np.testing.assert_array_equal(kept[j][i], outs[j - 1])


def _ops_function() -> ca.Function:
    """A step that uses every operation the lanes write, on special values too."""
    s = ca.SX.sym("s", 3)
    v = ca.SX.sym("v", 4)
    a, b = v[0], v[1]
    parts = [
        a + b, a - b, a * b, a / b, -a, 2 * a, a * a, 1 / a, ca.sqrt(ca.fabs(a)), ca.fabs(b), ca.sign(a),
        # sin and cos of a, and of b: computed in pairs
        ca.sin(a), ca.cos(b), ca.tan(a), ca.cos(a) * ca.sin(b), ca.atan(b), ca.atan2(a, b), ca.exp(-ca.fabs(a)), ca.log(1 + a * a),
        ca.floor(a), ca.ceil(b), ca.fmin(a, b), ca.fmax(a, b), ca.power(ca.fabs(a), b), ca.power(a, 3),
        a < b, a <= b, a == b, a != b, ca.logic_not(a), ca.logic_and(a, b), ca.logic_or(a, b),
        ca.if_else(a > b, a, b), ca.fmod(a, 0.7), ca.copysign(a, b), ca.tanh(a), ca.erf(b), ca.inf * a,
        a * (1.0 / 3.0), b + 0.30000000000000004, a * 1e-300 * 1e-10, 5e-324 + b,  # constants to the last bit
        a / 2.0, b / -0.25, a / 3.0, (a * 1e-300) / 2.0**-1000, (b * 1e-300) / 2.0**1000,  # by powers of two: multiplied
    ]
    acc = ca.vertcat(*parts)
    s_next = ca.vertcat(s[1], s[2], ca.sum1(ca.if_else(ca.fabs(acc) < 1e6, acc, 0)) * 1e-3 + s[0] * v[2] + v[3])
    return ca.Function("ops_lanes_probe", [s, v], [s_next, acc])


@pytest.mark.parametrize("isa", _isas())
def test_every_operation_is_bit_identical_on_special_values(isa):
    fun = _ops_function()
    lanes = LaneLoop(fun, isa=isa)
    _compiled_or_skip(lanes)
    special = [0.0, -0.0, 1.0, -1.5, 0.5, 1e-310, -3.0, np.inf, -np.inf, np.nan, 2.0, 7.25]
    rng = np.random.default_rng(0)
    n_lanes, n_steps = 11, 6
    V = np.empty((n_lanes, n_steps, 4))
    for i in range(n_lanes):
        V[i, :, 0] = rng.choice(special, n_steps)
        V[i, :, 1] = rng.choice(special, n_steps)
        V[i, :, 2:] = rng.uniform(-1, 1, (n_steps, 2))
    S0 = rng.uniform(-1, 1, (n_lanes, 3))
    final, rec, kept = lanes(S0, [V], [True], n_steps, record=[0, 1, 2], outputs=[1])
    one = StepLoop(fun)
    for i in range(n_lanes):
        fin, states, outs = one(S0[i], [V[i]], n_steps)
        assert np.array_equal(final[i], fin, equal_nan=True)
        assert np.array_equal(rec[i], states, equal_nan=True)
        assert np.array_equal(kept[1][i].view(np.int64), outs[0].view(np.int64))  # the bits, signed zeros too


def test_shared_inputs_and_lane_padding():
    s = ca.SX.sym("s", 2)
    k = ca.SX.sym("k", 1)
    c = ca.SX.sym("c", 1)
    fun = ca.Function("pad_lanes_probe", [s, k, c], [ca.vertcat(s[1], s[0] * k + c), s[0]])
    lanes = LaneLoop(fun, isa="portable")
    _compiled_or_skip(lanes)
    S0 = np.arange(6.0).reshape(3, 2)  # 3 lanes in vectors of 2: one padded
    K = np.linspace(0.5, 1.5, 4)[:, None]  # shared, per step
    final, rec, kept = lanes(S0, [K, np.array([1.0, 2.0, 3.0])], [False, True], 4, outputs=[1])
    assert rec.shape == (3, 4, 0) and kept[1].shape == (3, 4, 1)
    for i in range(3):
        fin, _, outs = StepLoop(fun)(S0[i], [K, np.array([1.0 + i])], 4)
        np.testing.assert_array_equal(final[i], fin)
        np.testing.assert_array_equal(kept[1][i], outs[0])
    with pytest.raises(ShapeError, match="per-lane input 1"):
        lanes(S0, [np.zeros((2, 4, 1)), np.zeros(3)], [True, True], 4)
    with pytest.raises(ShapeError, match="shared input 2"):
        lanes(S0, [K, np.zeros(3)], [False, False], 4)
    with pytest.raises(ShapeError, match="recorded state indices"):
        lanes(S0, [K, np.zeros(3)], [False, True], 4, record=[2])
    with pytest.raises(ShapeError, match="unknown lane instruction set"):
        LaneLoop(fun, isa="sse9")


def test_a_function_without_lane_form_runs_one_at_a_time(paper_design, monkeypatch):
    x = ca.MX.sym("x", 2)
    assert lane_source(ca.Function("mx_probe", [x], [2 * x]), "probe", "portable") is None
    assert not LaneLoop(ca.Function("mx_probe", [x], [2 * x]), isa="portable").compiled
    # a backend without lanes: the batch goes one run at a time, same results
    app = apparatus_for(paper_design, Scenario.paper_rig(t_end=1.0))
    specs = draw_specs(app, Uncertainty(), 3, seed=1)
    expected = run_batch(app, specs, lanes=False)
    monkeypatch.setattr(type(app.backend), "lane_width", lambda self, apparatus: 0)
    assert all(_same(a, b) for a, b in zip(expected, run_batch(app, specs), strict=True))
    with pytest.raises(ConfigError, match="one run at a time"):
        super(type(app.backend), app.backend).execute_lanes(app, [])


def test_lanes_only_where_they_are_exact(paper_design, monkeypatch):
    import swingup.simulation.backends.compiled as compiled

    app = apparatus_for(paper_design, Scenario.paper_rig(t_end=1.0))
    monkeypatch.setattr(compiled, "lanes_exact", lambda: False)
    assert app.backend.lane_width(app) == 0


def test_the_memory_check_counts_a_vector_of_lanes(paper_design):
    from swingup.errors import ResourceLimitError
    from swingup.simulation.batch import MAX_LANES, _lane_chunk, check_batch_size

    noisy = Sensors.paper_rig().replace(angle_noise=1e-3)
    scenario = Scenario.paper_rig(sensors=noisy)
    app = apparatus_for(paper_design, scenario)
    n, m = app.plant.n_states, app.n_steps
    # by hand: a run in lanes keeps its states and command twice and its per-step noise twice (at most 3 n a step)
    lane_run = 8.0 * (m + 1) * (2 * (n + 1) + 2 * 3 * n)
    vector = MAX_LANES * lane_run
    kw = {"n_steps": m, "n_ctrl": app.n_ctrl, "workers": 1}
    check_batch_size(app.plant, scenario, 1, max_bytes=vector + 64 * 1024, **kw)
    with pytest.raises(ResourceLimitError, match="the batch"):
        check_batch_size(app.plant, scenario, 1, max_bytes=vector, **kw)
    # a call of the lanes holds whole vectors within that allowance, and leaves work for every worker
    chunk = _lane_chunk(app, 8, 1000, 2)
    assert chunk % 8 == 0 and chunk * lane_run <= max(vector, 8 * lane_run)
    assert _lane_chunk(app, 8, 20, 2) == 8


def test_sin_and_cos_of_one_value_are_computed_together_and_divisions_by_powers_of_two_multiplied():
    src = lane_source(_ops_function(), "probe", "portable")
    assert src is not None
    # a and b each have a sin and a cos: two pairs, each one loop over the lanes, no lone sin or cos of them
    assert src.count("sw_sincos(v") == 2
    assert "sw_sin(" not in src and "sw_cos(" not in src
    # the divisions by powers of two are multiplications by their reciprocals, the one by 3 stays
    assert src.count(" / sw_b(") == 0 and src.count(" / v") >= 2
    assert "* sw_b(0.5)" in src and "* sw_b(-4.0)" in src


@pytest.mark.parametrize("isa", _isas())
def test_fmin_and_fmax_on_ties_and_nans_match_the_library(isa):
    s = ca.SX.sym("s", 1)
    v = ca.SX.sym("v", 2)
    fun = ca.Function("minmax_lanes_probe", [s, v], [s, ca.vertcat(ca.fmin(v[0], v[1]), ca.fmax(v[0], v[1]))])
    lanes = LaneLoop(fun, isa=isa)
    _compiled_or_skip(lanes)
    # (the sign of fmin(+0, -0) is left open by C, and compilers take either operand: not compared)
    pairs = [(0.0, 0.0), (-0.0, -0.0), (np.nan, 1.0), (1.0, np.nan), (np.nan, np.nan), (np.inf, np.inf),
             (2.0, 2.0), (-1.0, 3.0), (3.0, -1.0), (-np.inf, np.nan), (5e-324, -0.0), (-np.inf, np.inf)]
    V = np.array(pairs)[:, None, :]  # a lane per pair, one step
    _, _, kept = lanes(np.zeros((len(pairs), 1)), [V], [True], 1, outputs=[1])
    one = StepLoop(fun)
    for i in range(len(pairs)):
        _, _, outs = one(np.zeros(1), [V[i]], 1)
        assert np.array_equal(kept[1][i].view(np.int64), outs[0].view(np.int64)), pairs[i]


def test_the_start_row_and_the_layout_of_what_the_lanes_return():
    s = ca.SX.sym("s", 2)
    c = ca.SX.sym("c", 1)
    fun = ca.Function("start_lanes_probe", [s, c], [ca.vertcat(s[1] + c, s[0] * 0.5), ca.vertcat(s[0], -s[1])])
    lanes = LaneLoop(fun, isa="portable")
    _compiled_or_skip(lanes)
    S0 = np.arange(10.0).reshape(5, 2)  # 5 lanes: a padded vector
    C = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    final, rec, kept = lanes(S0, [C], [True], 3, record=[1, 0], outputs=[1])
    final2, rec2, _ = lanes(S0, [C], [True], 3, record=[1, 0], start=True)
    assert rec.shape == (5, 3, 2) and rec2.shape == (5, 4, 2) and kept[1].shape == (5, 3, 2)
    np.testing.assert_array_equal(rec2[:, 0], S0[:, [1, 0]])  # the state at step 0, in the recorded order
    np.testing.assert_array_equal(rec2[:, 1:], rec)
    np.testing.assert_array_equal(final2, final)
    for i in range(5):
        fin, states, outs = StepLoop(fun)(S0[i], [C[i : i + 1]], 3)
        np.testing.assert_array_equal(final[i], fin)
        np.testing.assert_array_equal(rec[i], states[:, [1, 0]])
        np.testing.assert_array_equal(kept[1][i], outs[0])


@pytest.mark.parametrize("isa", _isas())
def test_the_peaks_kept_in_the_loop_are_the_largest_magnitudes(isa):
    s = ca.SX.sym("s", 2)
    c = ca.SX.sym("c", 1)
    # s0 follows the per-step input (NaN or infinite at some steps in some lanes), s1 grows; the output is -2 s0
    fun = ca.Function("peak_lanes_probe", [s, c], [ca.vertcat(c, s[1] * -1.5 + 0.25), -2 * s[0]])
    lanes = LaneLoop(fun, isa=isa)
    _compiled_or_skip(lanes)
    rng = np.random.default_rng(2)
    n_lanes, n_steps = 11, 7
    C = rng.uniform(-3, 3, (n_lanes, n_steps, 1))
    C[1, 2, 0] = np.nan  # NaN, then finite values again: the peak stays NaN
    C[2, 6, 0] = np.nan  # NaN at the last step
    C[3, 0, 0] = -np.inf
    C[4] = -0.0
    peaks: dict = {}
    _, rec, kept = lanes(rng.uniform(-1, 1, (n_lanes, 2)), [C], [True], n_steps, record=[1, 0], outputs=[1], peaks=peaks)
    assert peaks["record"].shape == (n_lanes, 2) and peaks[1].shape == (n_lanes, 1)
    np.testing.assert_array_equal(peaks["record"], np.max(np.abs(rec), axis=1))
    np.testing.assert_array_equal(peaks[1], np.max(np.abs(kept[1]), axis=1))
    assert np.isnan(peaks["record"][1, 1]) and np.isnan(peaks["record"][2, 1]) and peaks[1][3, 0] == np.inf
    assert peaks["record"][4, 1] == 0.0 and not np.signbit(peaks["record"][4, 1])
    with pytest.raises(ShapeError, match="peaks"):
        lanes(np.zeros((2, 2)), [C[:2]], [True], n_steps, record=[0, 1, 0], peaks={})
