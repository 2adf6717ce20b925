"""The MuJoCo plant against the project's own speed-loop model, N = 1, 2, 3."""

from __future__ import annotations

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="the mujoco package is not installed (pip install 'swingup[mujoco]')")

from swingup.models import double_pendulum, paper_pendulum, triple_pendulum, with_speed_loop  # noqa: E402
from swingup.simulation.apparatus import Disturbance, Drive, Scenario, simulate_apparatus  # noqa: E402
from swingup.simulation.backends.mujoco import MujocoPlant, mjcf, simulate_mujoco  # noqa: E402


def _rk4_run(system, x0, u_of_k, h, dt, steps):
    x = np.asarray(x0, float)
    out = [x.copy()]
    for k in range(steps):
        u = [u_of_k(k)]
        for _ in range(int(round(dt / h))):
            k1 = system.f(x, u)
            k2 = system.f(x + h / 2 * k1, u)
            k3 = system.f(x + h / 2 * k2, u)
            k4 = system.f(x + h * k3, u)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x.copy())
    return np.array(out)


@pytest.mark.parametrize("factory", [paper_pendulum, double_pendulum, triple_pendulum])
def test_mujoco_matches_the_speed_loop_model_under_the_same_input(factory):
    sys_ = factory()
    N = int(sys_.info["n_links"])
    n = sys_.n_states
    tau, h, dt, steps = 0.02, 1e-4, 1e-3, 300
    x0 = np.zeros(n)
    x0[0 : 2 * N : 2] = np.pi - 0.3 * np.arange(1, N + 1)
    x0[1] = 0.5
    u_of_k = lambda k: 3.0 * np.sin(8.0 * k * dt)  # noqa: E731
    ref = _rk4_run(with_speed_loop(sys_, tau), np.append(x0, 0.0), u_of_k, h, dt, steps)
    mp = MujocoPlant(sys_, tau=tau, timestep=h)
    mp.set_state(x0, vsp=0.0)
    np.testing.assert_allclose(mp.state(), x0, atol=1e-15)
    got = [mp.state()]
    for k in range(steps):
        mp.step(u_of_k(k), dt)
        got.append(mp.state())
    got = np.array(got)
    # the only modelling difference is the pendulum's reaction on the 1e6 kg cart
    assert np.max(np.abs(got - ref[:, :n])) < 1e-6
    assert abs(mp.vsp - ref[-1, n]) < 1e-12
    assert np.max(np.abs(ref[:, n - 1])) > 0.1  # the cart did move


def test_mjcf_uses_the_model_parameters():
    sys_ = double_pendulum()
    text = mjcf(sys_.params, tau=0.05)
    model = mujoco.MjModel.from_xml_string(text)
    assert model.nq == 3 and model.nu == 1 and model.na == 1
    np.testing.assert_allclose(model.body_mass[2:], [0.1, 0.1])
    np.testing.assert_allclose(model.dof_damping[1:], [1e-4, 1e-4])


def test_paper_design_on_mujoco(paper_design):
    d = paper_design
    sc = Scenario(drive=Drive.speed_loop(0.01), disturbances=(Disturbance("impulse", 3.0, "dphi1", 0.3),))
    own = simulate_apparatus(d, sc)
    mj = simulate_mujoco(d, sc)
    assert mj.success and own.success
    assert np.max(np.abs(mj.x - own.x)) < 1e-5
    rig = simulate_mujoco(d, Scenario.paper_rig(0.01))
    assert rig.success
