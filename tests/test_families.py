"""Plant families: the registry, the encoders a family declares, parameters as data; what an input accelerates."""

from __future__ import annotations

import json

import pytest

from swingup.errors import ConfigError, ShapeError
from swingup.models import (
    FAMILIES,
    Encoder,
    System,
    double_pendulum,
    get_family,
    is_cart_pendulum,
    paper_pendulum,
    register_family,
    triple_pendulum,
    with_speed_loop,
)
from swingup.models.families import encoders_of, family_of, params_data
from swingup.models.families.cart_pendulum import FAMILY


def _oscillator(**kw) -> System:
    return System.from_callable(lambda x, u, p: [x[1], -x[0] + u[0]], states=["q", "dq"], inputs=["F"], **kw)


# ------------------------------------------------------------------------------ what an input accelerates
def test_the_cart_pendulum_input_accelerates_the_cart_speed():
    for plant in (paper_pendulum(), triple_pendulum()):
        assert plant.inputs[0].accelerates == "dx"
    # the speed-loop model's input is the set-point's rate: it accelerates no rate state
    assert with_speed_loop(paper_pendulum(), 0.01).inputs[0].accelerates is None


def test_accelerates_is_read_off_the_model_or_declared():
    integrator = System.from_callable(lambda x, u, p: [x[1], u[0]], states=["q", "dq"], inputs=["a"])
    assert integrator.inputs[0].accelerates == "dq"  # d/dt dq = a exactly
    assert _oscillator().inputs[0].accelerates is None  # -q + F: a force, not the rate's derivative
    assert _oscillator(accelerates={"F": "dq"}).inputs[0].accelerates == "dq"
    assert System.from_callable(lambda x, u, p: [x[1], u[0]], states=["q", "dq"], inputs=["a"], accelerates={"a": None}).inputs[
        0
    ].accelerates is None
    with pytest.raises(ShapeError, match="'q', which is not a rate state; rate states: dq"):
        _oscillator(accelerates={"F": "q"})
    with pytest.raises(ShapeError, match="accelerates names 'G', which is not an input"):
        _oscillator(accelerates={"G": "dq"})


def test_the_speed_loop_needs_an_input_that_accelerates_a_rate():
    with pytest.raises(ShapeError, match="accelerates none"):
        with_speed_loop(_oscillator(), 0.01)
    aug = with_speed_loop(_oscillator(accelerates={"F": "dq"}), 0.02)
    assert aug.f([0.0, 0.5, 1.5], [0.0]).tolist()[1] == pytest.approx(-0.0 + (1.5 - 0.5) / 0.02)


# ------------------------------------------------------------------------------------------- the registry
def test_the_cart_pendulum_is_a_registered_family():
    assert FAMILIES["cart_pendulum"] is FAMILY is get_family("cart_pendulum")
    assert family_of(double_pendulum()) is FAMILY and is_cart_pendulum(double_pendulum())
    assert is_cart_pendulum(with_speed_loop(double_pendulum(), 0.01))  # an augmented member stays one
    assert family_of(_oscillator()) is None and not is_cart_pendulum(_oscillator())
    with pytest.raises(ConfigError, match="unknown plant family 'nope'; valid: .*cart_pendulum"):
        get_family("nope")


def test_encoders_of_the_family_and_of_a_plant_of_no_family():
    layout = [(e.state, e.relative_to) for e in encoders_of(triple_pendulum())]
    assert layout == [("phi1", None), ("phi2", "phi1"), ("phi3", "phi2"), ("x", None)]
    plain = System.from_callable(
        lambda x, u, p: [x[1], u[0], x[3], -x[2]], states=["a", "da", "b", "db"], inputs=["u"], angles=["b"]
    )
    assert [(e.state, e.relative_to) for e in encoders_of(plain)] == [("a", None), ("b", None)]


def test_a_family_registered_outside_the_package():
    class Bench:
        name = "bench_test_family"

        def encoders(self, system):
            return (Encoder("dq"),)  # not a position: refused when asked

        def params_data(self, params):
            return {"stiffness": params["k"]}

        def from_params(self, data):
            return _oscillator(params={"k": data["stiffness"]}, info={"family": self.name})

    member = register_family(Bench())
    try:
        with pytest.raises(ConfigError, match="already registered"):
            register_family(Bench())
        plant = member.from_params({"stiffness": 2.5})
        assert family_of(plant) is member
        assert json.loads(plant.params_json()) == {"stiffness": 2.5}
        with pytest.raises(ShapeError, match="measures 'dq', which is not an angle or position state"):
            encoders_of(plant)
    finally:
        FAMILIES.pop(member.name)
    with pytest.raises(ConfigError, match="lacks encoders, params_data, from_params"):
        register_family(type("Half", (), {"name": "half"})())


def test_encoder_checks():
    with pytest.raises(ShapeError, match="relative to itself"):
        Encoder("phi1", relative_to="phi1")
    with pytest.raises(ShapeError, match="must be an identifier|identifier"):
        Encoder("phi 1")


# ------------------------------------------------------------------------------------- parameters as data
def test_parameters_as_json_come_from_the_family_and_rebuild_the_member():
    sys2 = double_pendulum()
    data = params_data(sys2)
    assert set(data) == {"g", "links"} and len(data["links"]) == 2
    assert json.loads(sys2.params_json()) == data
    again = FAMILY.from_params(data)
    assert again.structure_key == sys2.structure_key and again.params == sys2.params
    aug = with_speed_loop(sys2, 0.015)
    assert json.loads(aug.params_json()) == {**data, "tau": 0.015, "actuator": "speed_loop"}
    assert not any(callable(v) for v in sys2.info.values())  # the family is named, not stored
    assert json.loads(_oscillator(params={"k": 3.0}).params_json()) == {"k": 3.0}
