"""FMI 2.0 co-simulation FMUs of a design, checked with FMPy: each validates, the controller FMU
computes the Python controller's command, and the closed loop of the controller and plant FMUs is
the closed loop of :func:`swingup.simulation.simulate` (measured: 5e-15 in the states)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swingup import load_design, write_design
from swingup.cli import main
from swingup.codegen import find_c_compiler
from swingup.io import write_controller_fmu, write_plant_fmu
from swingup.io.tables import design_tables
from swingup.simulation import SuccessCriteria, simulate
from swingup.simulation.apparatus import DRIVES, EncoderModel, Scenario, Sensors, simulate_apparatus

SpeedLoop = DRIVES["speed_loop"]

fmpy = pytest.importorskip("fmpy", reason="FMPy (the dev extra) checks the FMUs")
pytestmark = pytest.mark.skipif(not find_c_compiler(), reason="no C compiler")

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

TOL = 1e-9


@pytest.fixture(scope="module")
def fmus(paper, tmp_path_factory):
    out = tmp_path_factory.mktemp("fmu")
    ctrl = write_controller_fmu(design_tables(paper), out / "controller.fmu", u_min=[-25.0], u_max=[25.0])
    plant = write_plant_fmu(paper.system, out / "plant.fmu", x0=paper.gains.x_ref[0])
    return ctrl, plant


class Slave:
    """An FMU instantiated, set up and initialised with FMPy's low-level API (``start``: values set before)."""

    def __init__(self, path, start=None):
        md = read_model_description(str(path))
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName="test")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        if start:
            self.set(start)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def set(self, values):
        self.fmu.setReal([self.vr[k] for k in values], [float(v) for v in values.values()])

    def get(self, names):
        return np.array(self.fmu.getReal([self.vr[k] for k in names]))


def test_the_fmus_validate_and_describe_their_variables(fmus, paper):
    for f in fmus:
        assert validate_fmu(str(f.path)) == []
        md = read_model_description(str(f.path), validate=True)
        assert md.fmiVersion == "2.0" and md.coSimulation.modelIdentifier == f.model_identifier
        assert fmpy.platform in fmpy.supported_platforms(str(f.path))
    ctrl, plant = fmus
    assert ctrl.inputs == paper.system.state_names and ctrl.outputs == ("u",)
    assert ctrl.parameters == ("u_min_u", "u_max_u", "du_max") and ctrl.step == 1e-3
    assert plant.inputs == ("u",) and plant.outputs == paper.system.state_names
    md = read_model_description(str(ctrl.path))
    params = {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter"}
    assert params == {"u_min_u": -25.0, "u_max_u": 25.0, "du_max": 0.0}


def test_controller_fmu_is_the_python_controller(fmus, paper):
    """Fed what the controller saw on the paper's rig (backward differences of the encoders: |u| up to 70)."""
    ctrl = paper.controller(saturate=True)
    run = simulate_apparatus(paper, Scenario.paper_rig(tau=0.01))
    c = Slave(fmus[0].path)
    names = paper.system.state_names
    worst, U = 0.0, []
    for k in range(run.t.size - 1):
        c.set(dict(zip(names, run.xhat[k], strict=True)))
        u = c.get(["u"])
        U.append(u[0])
        worst = max(worst, float(np.max(np.abs(u - ctrl(run.t[k], run.xhat[k])))))
        c.fmu.doStep(run.t[k], 1e-3)
    assert worst <= TOL
    assert np.max(np.abs(U)) == 25.0 and np.max(np.abs(run.u)) > 25.0  # the saturation was active


def test_closed_loop_of_the_two_fmus_is_simulate(fmus, paper):
    c, p = Slave(fmus[0].path), Slave(fmus[1].path)
    names = paper.system.state_names
    N, h = 4000, 1e-3
    X, U = np.zeros((N + 1, 4)), np.zeros(N)
    for k in range(N):
        X[k] = p.get(names)
        c.set(dict(zip(names, X[k], strict=True)))
        U[k] = c.get(["u"])[0]
        p.set({"u": U[k]})
        c.fmu.doStep(k * h, h)
        p.fmu.doStep(k * h, h)
    X[N] = p.get(names)
    ref = simulate(paper.system, paper.controller(saturate=True), t_end=4.0, criteria=SuccessCriteria(track=paper.case.track))
    assert ref.success
    assert np.max(np.abs(X - ref.x)) <= TOL
    assert np.max(np.abs(U - ref.u[:-1, 0])) <= TOL


def test_saturation_and_rate_limit_are_parameters(fmus, paper):
    c = Slave(fmus[0].path, start={"u_max_u": 5.0, "u_min_u": -5.0, "du_max": 1000.0})
    x = paper.gains.x_ref[0] + np.array([0.3, 0.0, 0.0, 0.0])
    c.set(dict(zip(paper.system.state_names, x, strict=True)))
    u0 = c.get(["u"])[0]
    assert abs(u0) == 1.0  # the rate limit from 0: 1000 /s * 1 ms
    raw = paper.controller()(0.0, x)[0]
    assert abs(raw) > 5.0
    for k in range(10):
        c.fmu.doStep(k * 1e-3, 1e-3)
    assert abs(c.get(["u"])[0]) == 5.0  # the saturation, reached after five periods of the rate limit


def test_fmpy_simulates_the_controller_fmu(fmus, paper):
    x0 = paper.gains.x_ref[0]
    signals = np.array([(0.0, *x0), (0.01, *x0)], dtype=[("time", float)] + [(s, float) for s in paper.system.state_names])
    res = fmpy.simulate_fmu(str(fmus[0].path), stop_time=0.01, output_interval=1e-3, input=signals, output=["u"])
    np.testing.assert_allclose(res["u"][0], paper.controller(saturate=True)(0.0, x0)[0], rtol=0, atol=TOL)


def test_estimator_fmu_reads_encoders(paper, tmp_path):
    """The controller FMU with the rig-side Kalman filter: readings in, the apparatus's command out."""
    from swingup.io import rig_estimator

    sensors = Sensors.paper_rig(velocity="kalman")
    run = simulate_apparatus(paper, Scenario(drive=SpeedLoop(tau=0.01), sensors=sensors))
    est = rig_estimator(paper.system, sensors, n_ctrl=4, period=1e-3)
    f = write_controller_fmu(design_tables(paper), tmp_path / "kalman.fmu", estimator=est)
    assert validate_fmu(str(f.path)) == []
    assert f.inputs == ("phi1_reading", "x_reading") and f.outputs == ("u", "phi1_hat", "dphi1_hat", "x_hat", "dx_hat")
    enc = EncoderModel(paper.system)
    Y = enc.read(run.x, enc.resolutions(sensors))
    c = Slave(f.path)
    worst = 0.0
    for k in range(run.t.size - 1):
        c.set({"phi1_reading": Y[k, 0], "x_reading": Y[k, 1]})
        worst = max(worst, abs(c.get(["u"])[0] - run.u[k, 0]) / (1.0 + abs(run.u[k, 0])))
        c.fmu.doStep(run.t[k], 1e-3)
    assert worst <= 1e-12


def test_export_command_writes_fmus_and_the_estimator_of_the_design(paper, tmp_path, capsys):
    npz = write_design(paper, tmp_path / "d", formats=["npz"], sensors=Sensors.paper_rig(velocity="filtered"))["npz"]
    assert load_design(npz, verify=False).sensors.velocity == "filtered"
    cfmu, pfmu, cdir = tmp_path / "c.fmu", tmp_path / "p.fmu", tmp_path / "c"
    code = main(["export", str(npz), "--fmu", str(cfmu), "--plant-fmu", str(pfmu), "--speed-loop", "0.01", "--c", str(cdir), "--du-max", "500"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "estimator: filtered from the readings of phi1, x" in out and "rate limit 500 per s" in out
    assert validate_fmu(str(cfmu)) == [] and validate_fmu(str(pfmu)) == []
    assert (cdir / "swingup_estimator.c").is_file() and "SWINGUP_ESTIMATOR_FILTERED" in (cdir / "swingup_controller.h").read_text()
    pmd = read_model_description(str(pfmu))
    assert [v.name for v in pmd.modelVariables if v.causality == "output"] == [*paper.system.state_names, "vsp"]
    assert main(["export", str(npz), "--fmu", str(tmp_path / "plain.fmu"), "--estimator", "none"]) == 0
    assert "none (the measured state is the input)" in capsys.readouterr().out
    assert main(["export", str(npz)]) == 2
    assert "nothing to export" in capsys.readouterr().err
    assert json.loads(json.dumps(read_model_description(str(cfmu)).guid)) is not None
