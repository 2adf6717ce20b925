"""The extension points of the apparatus, each proved by a member defined here and run end to end:
a toy drive, a toy velocity estimator, a plant family that is not a cart pendulum (its own encoders, a
drive on its input) and a toy plant backend; and the contract every registered member keeps."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np
import pytest

from swingup.control import TwoDofController
from swingup.errors import ConfigError, ShapeError
from swingup.io import load_config, refresh_apparatus_sections, scenario_from_config
from swingup.lqr import equilibrium_lqr
from swingup.models import FAMILIES, Encoder, System, paper_pendulum, register_family, with_speed_loop
from swingup.simulation.apparatus import (
    BACKENDS,
    DRIVES,
    ESTIMATORS,
    Apparatus,
    CompiledBackend,
    Drive,
    Estimator,
    PlantBackend,
    Scenario,
    Sensors,
    assemble_state,
    get_backend,
    register_backend,
    register_drive,
    register_estimator,
    run_sensors,
    simulate_apparatus,
)


def _constant_controller(system, u: float, T: float = 1.0, dt: float = 1e-3, x_ref=None) -> TwoDofController:
    N = int(round(T / dt)) + 1
    n = system.n_states
    xr = np.zeros((N, n)) if x_ref is None else np.repeat(np.asarray(x_ref, float)[None], N, 0)
    return TwoDofController(np.linspace(0.0, T, N), xr, np.full((N, 1), u), np.zeros((N, 1, n)), system.angle_mask, feedback=False)


def _rk4(f, x, h):
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@pytest.fixture
def registered():
    """Register members for a test and take them out again (and the TOML keys they brought)."""
    added: list[tuple[dict, str]] = []

    def add(registry: dict, register, cls):
        register(cls)
        added.append((registry, cls.name))
        refresh_apparatus_sections()
        return cls

    yield add
    for registry, name in added:
        registry.pop(name, None)
    refresh_apparatus_sections()


# ------------------------------------------------------------------------------------------ a drive


@dataclass(frozen=True)
class LaggedDrive(Drive):
    """The command reaches the plant through a first-order lag: ``a' = (u - a) / lag``."""

    name: ClassVar[str] = "lagged"
    memory: ClassVar[tuple[str, ...]] = ("a_lag",)

    lag: float = 0.002

    def __post_init__(self) -> None:
        if not self.lag > 0:
            raise ConfigError(f"lag must be positive, got {self.lag}")

    def rhs(self, rate: Any, memory: Any, u: Any, p: Any) -> tuple[Any, Any]:
        return ca.vertcat(memory[0]), ca.vertcat((u[0] - memory[0]) / p["lag"])


def test_a_drive_defined_outside_the_package(paper, registered):
    registered(DRIVES, register_drive, LaggedDrive)
    plant = paper_pendulum()
    c, lag = 2.0, 0.02
    ctrl = _constant_controller(plant, c, x_ref=[math.pi, 0, 0, 0])
    res = Apparatus(plant, ctrl, Scenario(drive=Drive(kind="lagged", lag=lag), substeps=4), track=None, t_end=0.5).run()
    t = res.t
    np.testing.assert_allclose(res.a[:-1], c * (1 - np.exp(-t[:-1] / lag)), atol=1e-7)  # the lag's step response
    assert res.drive_names == ("a_lag",) and res.vsp is None
    np.testing.assert_allclose(res.x[:, 3], c * (t - lag * (1 - np.exp(-t / lag))), atol=1e-6)  # its integral, the cart speed
    # the design swings up through a short lag, and the lag's effect shrinks with it (first order)
    ideal = simulate_apparatus(paper, Scenario())
    errs = [np.max(np.abs(simulate_apparatus(paper, Scenario(drive=LaggedDrive(lag=lg), substeps=4)).x - ideal.x)) for lg in (1e-3, 1e-4)]
    assert errs[1] < errs[0] / 5 and errs[1] < 5e-3
    # selected by name in a TOML file, its keys from its own dataclass
    cfg = load_config('[plant]\ndrive = "lagged"\nlag = 0.004\n')
    sc = scenario_from_config(cfg)
    assert sc.drive == LaggedDrive(lag=0.004)
    assert simulate_apparatus(paper, sc.replace(sensors=Sensors(), substeps=4)).success
    with pytest.raises(ConfigError, match="lag must be positive"):
        load_config('[plant]\ndrive = "lagged"\nlag = -1.0\n')
    with pytest.raises(ConfigError, match=r'\[plant\] tau apply to drive = "speed_loop" only \(drive is .lagged.\)'):
        scenario_from_config(load_config('[plant]\ndrive = "lagged"\ntau = 0.01\n'))
    with pytest.raises(ConfigError, match="unknown key 'lagg' in \\[plant\\]; valid keys: .*lag"):
        load_config('[plant]\nlagg = 0.01\n')


# ------------------------------------------------------------------------------------- an estimator


@dataclass(frozen=True)
class SecondOrderDifference(Estimator):
    """The second-order backward difference ``(3 y_k - 4 y_{k-1} + y_{k-2}) / (2 dt)``, exact for parabolas."""

    name: ClassVar[str] = "bdf2"

    def memory_size(self, ctx):
        return 2 * ctx.encoders.n

    def initial_memory(self, ctx, y0, x0, drive0, values):
        return np.concatenate([y0, y0])

    def update(self, ctx, memory, y, rates, dt, p):
        nq = ctx.encoders.n
        y1, y2 = memory[0:nq], memory[nq : 2 * nq]
        return assemble_state(ctx, y, (3 * y - 4 * y1 + y2) / (2 * dt)), ca.vertcat(y, y1)


def test_an_estimator_defined_outside_the_package(paper, registered):
    registered(ESTIMATORS, register_estimator, SecondOrderDifference)
    plant = paper_pendulum()
    dt, M = 1e-3, 300
    t = np.arange(M) * dt
    X = np.column_stack([1.0 + 3.0 * t**2, np.zeros(M), 0.2 * t - t**2, np.zeros(M)])
    Y = run_sensors(plant, Sensors(velocity="bdf2"), X, dt)
    np.testing.assert_allclose(Y[2:, 1], 6.0 * t[2:], rtol=1e-9, atol=1e-9)  # exact on a parabola
    np.testing.assert_allclose(Y[2:, 3], 0.2 - 2.0 * t[2:], rtol=1e-9, atol=1e-9)
    backward = run_sensors(plant, Sensors(velocity="backward"), X, dt)
    assert np.max(np.abs(backward[2:, 1] - 6.0 * t[2:])) == pytest.approx(3.0 * dt, rel=1e-6)  # half a step behind
    # on the apparatus with fine encoders, through the TOML key
    sc = scenario_from_config(load_config('[sensors]\nvelocity = "bdf2"\nangle_counts = 65536\ncart_resolution = 1e-7\n'))
    assert isinstance(sc.sensors.estimator, SecondOrderDifference)
    res = simulate_apparatus(paper, sc)
    bw = simulate_apparatus(paper, sc.replace(sensors=sc.sensors.replace(velocity="backward")))
    assert res.success and bw.success
    # the cart's smooth motion through a fine encoder: without the half-step lag of a backward difference
    # (measured 7.5e-5 m/s against 1.05e-3 m/s RMS)
    assert res.metrics()["estimate_rms"]["dx"] < bw.metrics()["estimate_rms"]["dx"] / 5


# ----------------------------------------------------------------------------- a family, not a cart


def _rotary_rhs(x, u, p):
    """An arm turned by a velocity-controlled motor (``u``: the arm's angular acceleration), a pendulum at its tip."""
    th, dth, al, dal = x[0], x[1], x[2], x[3]
    ax = p["r"] * (u[0] * ca.cos(th) - dth**2 * ca.sin(th))  # acceleration of the tip at (r sin th, r cos th)
    ay = -p["r"] * (u[0] * ca.sin(th) + dth**2 * ca.cos(th))
    return [dth, u[0], dal, (p["g"] * ca.sin(al) - ax * ca.cos(al) + ay * ca.sin(al)) / p["l"]]


class RotaryArmFamily:
    """The pendulum's encoder sits on the arm: it reads the pendulum relative to the arm."""

    name = "rotary_arm_test"

    def encoders(self, system):
        return (Encoder("theta"), Encoder("alpha", relative_to="theta"))

    def params_data(self, params):
        return {"arm": params["r"], "pendulum": params["l"], "g": params["g"]}

    def from_params(self, data):
        return rotary_arm(r=data["arm"], l=data["pendulum"], g=data["g"])


def rotary_arm(r: float = 0.2, l: float = 0.3, g: float = 9.81) -> System:  # noqa: E741 - the pendulum's length
    return System.from_callable(
        _rotary_rhs, states=["theta", "dtheta", "alpha", "dalpha"], inputs=["u"], params={"r": r, "l": l, "g": g},
        angles=["theta", "alpha"], name="rotary_arm", info={"family": RotaryArmFamily.name},
    )


@pytest.fixture
def rotary():
    member = register_family(RotaryArmFamily())
    yield rotary_arm()
    FAMILIES.pop(member.name)


def test_a_plant_family_that_is_not_a_cart_pendulum(rotary):
    plant = rotary
    assert plant.inputs[0].accelerates == "dtheta"  # read off the model: d/dt dtheta = u
    # its own encoders: the pendulum's reads alpha - theta, in whole counts
    sens = Sensors(angle_counts=4096)
    X = np.random.default_rng(2).uniform(-3, 3, size=(400, 4))
    Y = run_sensors(plant, sens, X, 1e-3)
    count = 2 * math.pi / 4096
    rel = (Y[:, 2] - Y[:, 0]) / count
    np.testing.assert_allclose(rel, np.round(rel), atol=1e-9)
    assert np.max(np.abs((Y[:, 2] - Y[:, 0]) - (X[:, 2] - X[:, 0]))) <= count / 2 + 1e-12
    assert np.max(np.abs(Y[:, 2] - X[:, 2])) > count / 2  # two roundings add up: not one absolute encoder
    # a speed loop on its input, an LQR designed on the speed-loop model (with vsp), quantised encoders
    tau = 0.01
    aug = with_speed_loop(plant, tau)
    K = equilibrium_lqr(aug, np.zeros(5), [0.0], np.diag([100.0, 10.0, 100.0, 1.0, 1.0]), 1.0).K
    N = 1001
    ctrl = TwoDofController(np.linspace(0.0, 1.0, N), np.zeros((N, 5)), np.zeros((N, 1)), np.repeat(K[None], N, 0), aug.angle_mask)
    sc = Scenario.paper_rig(tau=tau, sensors=Sensors(angle_counts=4096, velocity="backward"), x0_offset={"alpha": 0.1})
    res = Apparatus(aug, ctrl, sc, track=None, t_end=3.0).run()
    assert res.success, res.failure()
    assert res.ctrl_names == ("theta", "dtheta", "alpha", "dalpha", "vsp") and abs(res.x[0, 2] - 0.1) < 1e-12
    assert abs(res.x[-1, 2]) < 0.01 and res.track_use == 0.0  # it caught the pendulum 0.1 rad off; no track


# ---------------------------------------------------------------------------------------- a backend


@dataclass(frozen=True)
class JointFriction(CompiledBackend):
    """The project's model with viscous friction ``-viscous * dphi1`` on the first joint."""

    name: ClassVar[str] = "joint_friction"

    viscous: float = 0.0

    def plant_rhs(self, plant, x, a, p):
        extra = ca.SX.zeros(plant.n_states)
        extra[plant.state_index("dphi1")] = -self.viscous * x[plant.state_index("dphi1")]
        return plant.casadi_f(x, a, p) + extra


def test_a_plant_backend_defined_outside_the_package(paper, registered):
    registered(BACKENDS, register_backend, JointFriction)
    plant = paper_pendulum()
    ctrl = _constant_controller(plant, 0.0, x_ref=[math.pi, 0, 0, 0])
    sc = Scenario(x0_offset={"phi1": 0.3}, engine=JointFriction(viscous=0.5))
    res = Apparatus(plant, ctrl, sc, track=None, t_end=1.0).run()
    # an independent RK4 of the damped pendulum
    x = np.array([math.pi + 0.3, 0.0, 0.0, 0.0])
    for _ in range(1000):
        x = _rk4(lambda y: plant.f(y, [0.0]) + np.array([0.0, -0.5 * y[1], 0.0, 0.0]), x, 1e-3)
    np.testing.assert_allclose(res.x[-1], x, rtol=0, atol=1e-10)
    free = Apparatus(plant, ctrl, sc.replace(engine="own"), track=None, t_end=1.0).run()
    assert abs(free.x[-1, 0] - res.x[-1, 0]) > 1e-3  # the friction mattered
    # by name, with its key, in a TOML file; the design still swings up against a little friction
    cfg = load_config('[plant]\nengine = "joint_friction"\nviscous = 0.001\n')
    sc2 = scenario_from_config(cfg)
    assert sc2.backend == JointFriction(viscous=0.001)
    assert simulate_apparatus(paper, sc2).success


# ----------------------------------------------------------------------------------- the contract


def test_every_registered_member_keeps_the_contract(paper):
    for name, cls in DRIVES.items():
        d = cls()
        assert d.name == name == d.kind and dataclasses.is_dataclass(d)
        assert set(d.parameters()) == {f.name for f in dataclasses.fields(cls)}
        assert all(isinstance(m, str) for m in d.memory)
    for name, cls in ESTIMATORS.items():
        e = cls()
        assert e.name == name and dataclasses.is_dataclass(e)
        res = simulate_apparatus(paper, Scenario.paper_rig(sensors=Sensors.paper_rig(velocity=name)))
        assert res.success, (name, res.failure())
    for name in BACKENDS:
        assert get_backend(name).name == name


def test_registries_refuse_what_does_not_fit():
    class NotFrozen(Drive):
        name = "not_frozen"

        def rhs(self, rate, memory, u, p):  # pragma: no cover - never built
            return u, memory

    with pytest.raises(ConfigError, match="must be a frozen dataclass"):
        register_drive(NotFrozen)

    @dataclass(frozen=True)
    class NoDefault(Drive):
        name: ClassVar[str] = "no_default"
        gain: float

        def rhs(self, rate, memory, u, p):  # pragma: no cover - never built
            return u, memory

    with pytest.raises(ConfigError, match="gain has none"):
        register_drive(NoDefault)
    with pytest.raises(ConfigError, match="already registered"):
        register_drive(dataclasses.make_dataclass("Other", [], bases=(DRIVES["ideal"],), frozen=True))
    with pytest.raises(ConfigError, match="a plant backend is a subclass of PlantBackend"):
        register_backend(int)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown drive 'hydraulic'; valid: ideal, speed_loop"):
        Drive(kind="hydraulic")
    with pytest.raises(ConfigError, match="the drive 'ideal' has no parameter 'tau'; its parameters: v_max, a_max"):
        Drive(kind="ideal", tau=0.01)
    with pytest.raises(ConfigError, match="unknown velocity estimator 'psychic'; valid: exact, backward, filtered, kalman"):
        Sensors(velocity="psychic")
    with pytest.raises(ConfigError, match="unknown plant engine 'bullet'; valid: own, mujoco"):
        Scenario(engine="bullet")
    assert isinstance(get_backend("own"), PlantBackend)


def test_a_plant_the_apparatus_cannot_instrument_is_refused():
    torque = System.from_callable(lambda x, u, p: [x[1], -x[0] + u[0]], states=["q", "dq"], inputs=["F"])
    ctrl = _constant_controller(torque, 0.0)
    with pytest.raises(ConfigError, match="the 'speed_loop' drive acts on the rate the plant's input accelerates"):
        Apparatus(torque, ctrl, Scenario(drive=Drive.speed_loop()), track=None, t_end=0.5)
    res = Apparatus(torque, ctrl, Scenario(sensors=Sensors(cart_resolution=1e-3)), track=None, t_end=0.5).run()  # the ideal drive serves it
    assert res.x.shape == (501, 2)
    first_order = System.from_callable(lambda x, u, p: [-x[0] + u[0], x[0]], states=["a", "b"], inputs=["u"], kinds={"a": "other"})
    with pytest.raises(ShapeError, match="has no rate state|neither"):
        Apparatus(first_order, _constant_controller(first_order, 0.0), Scenario(), track=None, t_end=0.5)
