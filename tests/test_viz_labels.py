"""Figure labels from what the states and inputs declare (swingup.viz.labels), and the real-time figure."""

from __future__ import annotations

import pytest

from rig_sim import sim_client, sim_pair
from swingup.models import InputInfo, StateInfo, paper_pendulum, with_speed_loop
from swingup.rig import ApparatusModel
from swingup.viz.labels import error_indices, gain_unit, input_labels, plot_indices, state_labels, unit_text


@pytest.mark.parametrize(
    ("inp", "state", "unit"),
    [
        ("m/s^2", "rad", "(m/s$^2$)/rad"),
        ("m/s^2", "rad/s", "(m/s$^2$)/(rad/s)"),
        ("m/s^2", "m", "1/s$^2$"),  # a base unit that cancels is cancelled
        ("m/s^2", "m/s", "1/s"),
        ("N", "m", "N/m"),
        ("N m", "rad/s", "(N m)/(rad/s)"),
        ("kg m^2/s", "rad/s", "kg m$^2$/rad"),
        ("N", "", ""),  # unknown: no unit
        ("", "m", ""),
    ],
)
def test_gain_units_are_the_inputs_per_the_states(inp, state, unit):
    assert gain_unit(inp, state) == unit


def test_unit_text_typesets_exponents_and_escapes_dollars():
    assert unit_text("m/s^2") == "m/s$^2$" and unit_text("s^-1") == "s$^{-1}$" and unit_text("m^{-2}") == "m$^{-2}$"
    assert unit_text("USD $") == r"USD \$"


def test_labels_of_the_family_and_of_the_speed_loop():
    labels = state_labels(with_speed_loop(paper_pendulum(), 0.01).states)
    assert [lab.axis for lab in labels] == [
        r"$\varphi_{1}$ (rad)", r"$\dot\varphi_{1}$ (rad/s)", "$x$ (m)", r"$\dot x$ (m/s)", r"$v_{\mathrm{sp}}$ (m/s)",
    ]
    assert [lab.reference for lab in labels] == [
        r"$\varphi_{1,\mathrm{ref}}$", r"$\dot\varphi_{1,\mathrm{ref}}$", r"$x_{\mathrm{ref}}$", r"$\dot x_{\mathrm{ref}}$",
        r"$v_{\mathrm{sp},\mathrm{ref}}$",
    ]
    assert labels[0].description == "angle of link 1"
    (u,) = input_labels(with_speed_loop(paper_pendulum(), 0.01).inputs)
    assert u.axis == r"$\dot v_{\mathrm{sp}}$ (m/s$^2$)" and u.description == "set-point rate"
    assert input_labels(["tau"])[0].axis == r"$\mathrm{tau}$"  # a bare name declares nothing


def test_a_declared_symbol_mathtext_cannot_typeset_is_replaced_by_the_name():
    (lab,) = state_labels([StateInfo("my_q", "position", "m", symbol=r"\frac{")])
    assert lab.axis == r"$\mathrm{my\_q}$ (m)" and lab.reference == r"$\mathrm{my\_q}_{\mathrm{ref}}$"
    (ok,) = input_labels([InputInfo("T", "N m", "torque", symbol=r"\tau")])
    assert ok.axis == r"$\tau$ (N m)"


def test_which_states_a_figure_shows_follows_the_kinds():
    states = [StateInfo("a", "position"), StateInfo("b", "angle"), StateInfo("db", "rate", rate_of="b"), StateInfo("c", "position")]
    assert plot_indices(states) == [1] and error_indices(states) == [1, 0, 3]
    assert plot_indices(states[2:3] + states[3:]) == [1] and plot_indices([StateInfo("v", "other")]) == [0]


def test_the_real_time_figure_labels_the_plant(paper_design, tmp_path):
    from swingup.viz.realtime import states_figure

    d = paper_design
    clock, net, _ = sim_pair(d.system, apparatus=ApparatusModel())
    with sim_client(clock, net) as client:
        res = client.run(d.controller(), states=d.system.states, input_names=d.system.input_names, track=d.case.track, t_end=0.05)
    fig = states_figure(res)
    assert [ax.get_ylabel() for ax in fig.axes[:4]] == [r"$\varphi_{1}$ (rad)", r"$\dot\varphi_{1}$ (rad/s)", "$x$ (m)", r"$\dot x$ (m/s)"]
    # the run records its inputs' names only: the input is labelled with its name
    assert fig.axes[4].get_ylabel() == r"$\mathrm{u}$"
    fig.canvas.draw()
