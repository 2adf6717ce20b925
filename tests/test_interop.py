"""python-control interop (swingup.interop): the closed loop of a plant and a controller built with
``control.interconnect`` and run by ``control.input_output_response`` is ``simulate()``'s, and
``equilibrium_lqr`` is ``control.lqr`` with the paper's sign."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from swingup.errors import ConfigError, ShapeError
from swingup.interop import to_control
from swingup.lqr import equilibrium_lqr
from swingup.models import double_pendulum, paper_pendulum

ct = pytest.importorskip("control")


def _loop(plant, ctrl, state_names):
    return ct.interconnect([plant, ctrl], inputs=[], outputs=list(state_names))


def test_the_sampled_closed_loop_is_simulates(paper_design):
    d = paper_design
    run = d.simulate()
    loop = _loop(to_control(d.system, dt=d.case.dt), to_control(d), d.system.state_names)
    assert loop.dt == d.case.dt
    resp = ct.input_output_response(loop, run.t, 0.0, d.gains.x_ref[0])
    np.testing.assert_allclose(resp.outputs.T, run.x, rtol=0, atol=1e-12)
    assert run.success  # the loop compared is the swing-up, not a run that fell over


def test_the_plants_parameters_are_python_control_parameters(paper_design):
    d = paper_design
    m1 = d.system.params["m1"]
    pv = [m1 * 1.2 if k == "m1" else v for k, v in d.system.params.items()]
    run = d.simulate(params=pv, t_end=2.0)
    loop = _loop(to_control(d.system, dt=d.case.dt), to_control(d), d.system.state_names)
    resp = ct.input_output_response(loop, run.t, 0.0, d.gains.x_ref[0], params={"m1": m1 * 1.2})
    np.testing.assert_allclose(resp.outputs.T, run.x, rtol=0, atol=1e-12)
    nominal = ct.input_output_response(loop, run.t, 0.0, d.gains.x_ref[0])
    assert np.max(np.abs(nominal.outputs.T - run.x)) > 1e-3  # the mass did change the run


def test_substeps_and_a_bare_controller(paper_design):
    from swingup.control import TwoDofController
    from swingup.simulation import simulate

    d = paper_design
    ctrl = TwoDofController.from_schedule(d.gains)
    run = simulate(d.system, ctrl, x0=d.gains.x_ref[0] + [0.05, 0, 0, 0], t_end=1.5, dt=d.case.dt, substeps=3)
    block = to_control(ctrl, state_names=d.system.state_names, input_names=d.system.input_names)
    loop = _loop(to_control(d.system, dt=d.case.dt, substeps=3), block, d.system.state_names)
    resp = ct.input_output_response(loop, run.t, 0.0, run.x[0])
    np.testing.assert_allclose(resp.outputs.T, run.x, rtol=0, atol=1e-12)


def test_a_loaded_design_file_and_its_plant(paper_design, tmp_path):
    from swingup.io import load_design, write_design

    d = paper_design
    tables = load_design(write_design(d, tmp_path, formats=["npz"])["npz"])
    run = tables.simulate(t_end=1.0)
    block = to_control(tables)
    assert block.input_labels == list(d.system.state_names) and block.output_labels == ["u"]
    loop = _loop(to_control(tables.plant(), dt=block.dt), block, d.system.state_names)
    resp = ct.input_output_response(loop, run.t, 0.0, tables.x_ref[0])
    np.testing.assert_allclose(resp.outputs.T, run.x, rtol=0, atol=1e-12)


def test_the_continuous_plant_and_the_continuous_loop(paper_design):
    d = paper_design
    plant = to_control(d.system)
    assert plant.isctime() and plant.state_labels == list(d.system.state_names)
    rng = np.random.default_rng(3)
    for _ in range(5):
        x, u = rng.normal(size=4), rng.normal(size=1)
        np.testing.assert_allclose(plant.dynamics(0.0, x, u), d.system.f(x, u), rtol=1e-14, atol=1e-14)
    # the law without the hold: O(dt) from the sampled loop, close but not equal
    run = d.simulate(t_end=1.0)
    loop = _loop(plant, to_control(d, dt=0), d.system.state_names)
    resp = ct.input_output_response(loop, run.t, 0.0, d.gains.x_ref[0], solve_ivp_kwargs={"max_step": d.case.dt})
    gap = np.max(np.abs(resp.outputs.T - run.x))
    assert 1e-9 < gap < 0.05


def test_mixed_timebases_are_refused_by_python_control(paper_design):
    d = paper_design
    with pytest.raises(ValueError, match="incompatible timebases"):
        _loop(to_control(d.system), to_control(d), d.system.state_names)


@pytest.mark.parametrize("make", [paper_pendulum, double_pendulum], ids=["paper", "double"])
def test_equilibrium_lqr_is_control_lqr(make):
    system = make()
    n = system.n_states
    Q, R = np.diag(np.linspace(1.0, 20.0, n)), np.eye(system.n_inputs) * 0.5
    ours = equilibrium_lqr(system, np.zeros(n), np.zeros(system.n_inputs), Q, R)
    A, B = system.linearize(np.zeros(n), np.zeros(system.n_inputs))
    K, S, E = ct.lqr(A, B, Q, R, method="scipy")
    np.testing.assert_allclose(ours.K, -K, rtol=1e-8, atol=1e-8)  # u = K x here, u = -K x there
    np.testing.assert_allclose(ours.S, S, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(np.sort_complex(ours.eigenvalues), np.sort_complex(E), rtol=1e-8, atol=1e-8)
    # and on the linearisation python-control takes of the continuous block
    lin = ct.linearize(to_control(system), np.zeros(n), np.zeros(system.n_inputs))
    np.testing.assert_allclose(lin.A, A, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(lin.B, B, rtol=1e-5, atol=1e-5)


def test_bad_arguments():
    with pytest.raises(ConfigError, match="to_control takes a System"):
        to_control("paper")
    with pytest.raises(ConfigError, match="dt must be 0"):
        to_control(paper_pendulum(), dt=-1e-3)
    with pytest.raises(ShapeError, match="substeps"):
        to_control(paper_pendulum(), dt=1e-3, substeps=0)


def test_bad_names(paper_design):
    from swingup.control import TwoDofController

    with pytest.raises(ConfigError, match="4 states and 1 inputs"):
        to_control(TwoDofController.from_schedule(paper_design.gains), state_names=["a", "b"])


def test_without_python_control(monkeypatch):
    monkeypatch.setitem(sys.modules, "control", None)
    with pytest.raises(ConfigError, match=r"pip install 'swingup\[control\]'"):
        to_control(paper_pendulum())
