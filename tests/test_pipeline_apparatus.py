"""The apparatus stage in the pipeline layer: a configuration's setup, the checks, the design, one run."""

from __future__ import annotations

import numpy as np
import pytest

from swingup.errors import ConfigError, ResourceLimitError
from swingup.io import apparatus_requested, apparatus_setup, load_config
from swingup.models import actuator
from swingup.pipeline import (
    ApparatusSetup,
    actuator_aware_case,
    apparatus_design,
    check_apparatus,
    get_case,
    run_on_apparatus,
)
from swingup.simulation.apparatus import Scenario


def test_the_setup_of_a_configuration():
    cfg = load_config('[plant]\ntau = 0.02\ndesign = "aware"\n[sensors]\nvelocity = "filtered"\n')
    setup = apparatus_setup(cfg)
    assert (setup.engine, setup.aware, setup.design_tau) == ("own", True, 0.02)
    assert setup.scenario.drive.tau == 0.02 and setup.scenario.sensors.velocity == "filtered"
    # the arguments win over the file
    over = apparatus_setup(cfg, engine="mujoco", aware=False, design_tau=0.03)
    assert (over.engine, over.aware, over.design_tau) == ("mujoco", False, 0.03)
    # without [plant]: the paper's rig, a plain design, a 10 ms design model
    plain = apparatus_setup(load_config(""))
    assert (plain.engine, plain.aware, plain.design_tau) == ("own", False, 0.01)
    assert plain.scenario.drive.kind == "speed_loop" and plain.scenario.sensors.angle_counts == 2048


def test_when_a_run_asks_for_the_apparatus():
    assert not apparatus_requested(load_config(""))
    assert apparatus_requested(load_config(""), "own")
    assert apparatus_requested(load_config("[sensors]\ndelay = 1\n"))
    assert apparatus_requested(load_config('[plant]\nengine = "own"\n'))


def test_setup_values_are_checked():
    with pytest.raises(ConfigError, match=r"unknown plant engine 'bullet'; valid: own, mujoco"):
        ApparatusSetup(Scenario(engine="bullet"))
    with pytest.raises(ConfigError, match=r"time constant must be a positive number of seconds, got 0"):
        ApparatusSetup(Scenario(), design_tau=0)
    assert ApparatusSetup(Scenario(engine="mujoco")).engine == "mujoco"


def test_the_checks_come_before_any_work():
    case = get_case("paper")
    check_apparatus(case, Scenario.paper_rig(), runs=10)
    with pytest.raises(ConfigError, match=r"unknown state 'nope' in the initial offset"):
        check_apparatus(case, Scenario(x0_offset={"nope": 0.1}))
    with pytest.raises(ResourceLimitError, match="limit"):
        check_apparatus(case, Scenario.paper_rig(), runs=10**9)


def test_the_design_on_the_apparatus(paper):
    case = paper.case
    assert apparatus_design(case, plain=paper) is paper  # a plain design is the one made already
    aware = apparatus_design(case, aware=True, tau=0.02, plain=paper)
    assert aware.system.state_names == (*case.system.state_names, "vsp")
    assert aware.system.params["tau"] == 0.02 and aware.case.name == "paper_aware"
    res = run_on_apparatus(aware, Scenario.paper_rig())
    assert res.success


def test_the_aware_case_lives_in_the_pipeline():
    assert not hasattr(actuator, "actuator_aware_case")  # models augments a System only
    case = get_case("paper")
    aware = actuator_aware_case(case, 0.01, q_vsp=3.0)
    np.testing.assert_array_equal(aware.Q[:4, :4], case.Q)
    assert aware.Q[4, 4] == 3.0 and aware.problem.x0[-1] == 0.0 and aware.problem.xT[-1] == 0.0
    assert actuator_aware_case(case, 0.01).Q[4, 4] == case.Q[3, 3]  # default: the weight of dx
