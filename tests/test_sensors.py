"""One encoder model: the compiled apparatus, its numbers, the simulated rig and MuJoCo read the same encoders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swingup.models import double_pendulum, triple_pendulum
from swingup.rig import ApparatusModel
from swingup.rig.server import RigPlant
from swingup.simulation.apparatus import EncoderModel, Scenario, Sensors, apparatus_for, run_sensors


def test_the_compiled_loop_and_the_numbers_read_alike(paper_design):
    """The readings inside the compiled step and those of EncoderModel.read agree to the last bit."""
    d = paper_design
    sc = Scenario.paper_rig(sensors=Sensors.paper_rig(velocity="exact"))
    app = apparatus_for(d, sc)
    res = app.run()
    enc = app.encoders
    y = enc.read(res.x[:-1], app.resolutions())
    np.testing.assert_array_equal(res.xhat[:-1][:, list(enc.positions)], y)


@pytest.mark.parametrize("factory", [double_pendulum, triple_pendulum])
def test_joint_encoders_read_relative_angles_summed_back(factory):
    plant = factory()
    enc = EncoderModel(plant)
    sens = Sensors(angle_counts=1000, cart_resolution=1e-4)
    X = np.random.default_rng(4).uniform(-2, 2, size=(300, plant.n_states))
    Y = enc.read(X, enc.resolutions(sens))
    q = 2 * math.pi / 1000
    angles = list(enc.positions[:-1])
    rel = np.diff(np.column_stack([np.zeros(len(X)), Y[:, : len(angles)]]), axis=1)
    true_rel = np.diff(np.column_stack([np.zeros(len(X)), X[:, angles]]), axis=1)
    np.testing.assert_allclose(rel / q, np.round(true_rel / q), atol=1e-9)  # every joint to its nearest count
    np.testing.assert_allclose(Y[:, -1], np.round(X[:, -2] / 1e-4) * 1e-4, rtol=0, atol=1e-15)  # the cart
    one = enc.read(X[7], enc.resolutions(sens))
    np.testing.assert_array_equal(one, Y[7])  # one state or rows: the same function


def test_the_rig_reads_the_apparatus_encoders(paper_design):
    d = paper_design
    plant = RigPlant(d.system, ApparatusModel(sensors=Sensors.paper_rig(velocity="exact")))
    x0 = np.array([math.pi - 0.123456, 0.4, 0.0123456, -0.2])
    plant.reset(x0, 0.0)
    y = plant.measure(0.0)
    ref = run_sensors(d.system, Sensors.paper_rig(velocity="exact"), x0[None], 1e-3)[0]
    np.testing.assert_array_equal(y, ref)
    assert abs(y[0] - x0[0]) > 0 and abs(y[0] - x0[0]) <= math.pi / 2048  # quantised to the nearest count


def test_mujoco_reads_the_apparatus_encoders(paper_design):
    pytest.importorskip("mujoco", reason="the mujoco package is not installed (pip install 'swingup[mujoco]')")
    from swingup.simulation.backends.mujoco import MujocoBackend

    d = paper_design
    sc = Scenario.paper_rig(0.01, sensors=Sensors.paper_rig(velocity="exact"), x0_offset={"phi1": 0.0123})
    own = apparatus_for(d, sc).run()
    mj = apparatus_for(d, sc.replace(engine=MujocoBackend())).run()
    np.testing.assert_array_equal(mj.xhat[0], own.xhat[0])  # the same reading of the same start
    enc = EncoderModel(d.system)
    np.testing.assert_array_equal(mj.xhat[:-1][:, list(enc.positions)], enc.read(mj.x[:-1], enc.resolutions(sc.sensors)))
    assert mj.info["plant"] == "mujoco" and mj.success
