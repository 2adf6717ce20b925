"""Memory and work limits: every place that allocates per-step arrays refuses, from the sizes alone,
a request over the limit, with the estimate, the limit and what to change.

The limits are lowered here (``resource_limits``) so that small, fast requests cross them; the
estimates are checked against independent counts (the arrays a run really returns, the operations
of a really built step function).
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from swingup import resource_limits
from swingup._util.limits import (
    DEFAULT_MAX_BYTES,
    DEFAULT_MAX_STEPS,
    check_budget,
    current_limit,
    format_bytes,
    linear_ops,
)
from swingup.errors import ConfigError, ResourceLimitError


# ------------------------------------------------------------------------------------------ the helper
def test_check_budget_says_the_estimate_the_limit_and_what_to_change():
    check_budget("a grid (10 points)", 80, "use fewer points")  # under the limit: nothing
    with pytest.raises(ResourceLimitError) as info:
        check_budget("a grid (1e+10 points)", 8e10, "use fewer points")
    assert str(info.value) == (
        "a grid (1e+10 points) would need about 74.5 GiB, more than the limit of 2 GiB; use fewer points, "
        "or lift the limit (max_bytes=..., or --allow-large on the command line)"
    )
    with pytest.raises(ResourceLimitError, match=r"about 2e\+09 integrator steps, more than the limit of 1e\+09 integrator steps; .*max_steps="):
        check_budget("a run", 2e9, "shorten it", kind="work")
    with pytest.raises(ResourceLimitError, match="limit of 100 bytes"):
        check_budget("a grid", 101, "use fewer points", limit=100)
    assert isinstance(ResourceLimitError("x"), ValueError)


def test_resource_limits_set_and_restore_the_limits():
    assert current_limit("memory") == DEFAULT_MAX_BYTES and current_limit("work") == DEFAULT_MAX_STEPS
    with resource_limits(max_bytes=1000):
        assert current_limit("memory") == 1000 and current_limit("work") == DEFAULT_MAX_STEPS
        with resource_limits(max_steps=math.inf):
            assert current_limit("memory") == 1000 and current_limit("work") == math.inf
            check_budget("many steps", 1e300, "-", kind="work")
        with pytest.raises(ResourceLimitError):
            check_budget("a kilobyte", 1024, "-")
    assert current_limit("memory") == DEFAULT_MAX_BYTES
    assert current_limit("memory", 5.0) == 5.0  # an explicit limit wins over the one in force
    for bad in (0, -1, float("nan"), "2 GiB", True):
        with pytest.raises(ConfigError, match="must be a positive number"), resource_limits(max_bytes=bad):
            pass


def test_format_bytes():
    assert [format_bytes(v) for v in (512, 2048, 3 * 1024**2, 7.45 * 1024**3, 2.0**80)] == [
        "512 bytes", "2 KiB", "3 MiB", "7.45 GiB", "1.21e+24 bytes",
    ]


def test_linear_ops_predicts_the_size_of_a_real_step_function(paper):
    """The compiled steps unroll their substeps and the delay: the size at large sizes follows from
    builds at the smallest ones (compared with the real build)."""
    from swingup.simulation.apparatus.loop import apparatus_step_function
    from swingup.simulation.ideal import closed_loop_step_function

    system = paper.system

    def sim(substeps):
        return closed_loop_step_function(system, substeps).n_instructions()

    for substeps in (9, 40):
        real = sim(substeps)
        assert real <= linear_ops(sim, {"substeps": 1}, {"substeps": substeps}) <= 1.02 * real
    for velocity in ("backward", "kalman"):

        def app(delay, substeps, velocity=velocity):
            return apparatus_step_function(
                system, n_ctrl=4, drive="speed_loop", velocity=velocity, delay=delay, substeps=substeps
            ).n_instructions()

        for delay, substeps in ((7, 4), (40, 1), (1, 30)):
            real = app(delay, substeps)
            assert real <= linear_ops(app, {"delay": 0, "substeps": 1}, {"delay": delay, "substeps": substeps}) <= 1.02 * real


# ------------------------------------------------------------------------------------------ the places
def test_a_grid_is_refused_before_it_is_built():
    from swingup._util.grid import grid_steps, uniform_grid

    assert grid_steps(1e7, 1e-3) == 10**10  # counted, not built
    with resource_limits(max_bytes=10_000):
        assert uniform_grid(1.0, 1e-3).size == 1001  # 8 kB
        with pytest.raises(ResourceLimitError, match=r"the grid of t_end \(2 s\) at dt = 0.001 s \(2001 points\) would need about 15.6 KiB"):
            uniform_grid(2.0, 1e-3, what="t_end", step="dt")
    with pytest.raises(ResourceLimitError, match=r"\(1e\+10 points\) would need about 74.5 GiB"):
        uniform_grid(1e7, 1e-3)


def test_simulate_checks_memory_and_work_from_its_sizes(paper):
    from swingup.simulation import simulate

    c = paper.controller()
    res = simulate(paper.system, c, t_end=4.0, substeps=3, max_steps=12_000)  # 4000 steps x 3: at the limit
    # the estimate covers what the run returns (t, x, u, x_ref, u_ref) with room for its work arrays
    returned = sum(a.nbytes for a in (res.t, res.x, res.u, res.x_ref, res.u_ref))
    from swingup.simulation.ideal import check_simulation_size

    with pytest.raises(ResourceLimitError) as info:
        check_simulation_size(4, 1, t_end=4.0, dt=1e-3, max_bytes=returned)
    assert "the simulation (t_end = 4 s at dt = 0.001 s, 4000 steps of 4 states)" in str(info.value)
    with pytest.raises(ResourceLimitError, match=r"4000 steps x 4 substeps\) would need about 16000 integrator steps"):
        simulate(paper.system, c, t_end=4.0, substeps=4, max_steps=12_000)
    with pytest.raises(ResourceLimitError, match=r"1e\+10 steps of 4 states\) would need about 2.4 TiB"):
        simulate(paper.system, c, t_end=1e7)
    with pytest.raises(ResourceLimitError, match=r"1000000000 substeps"):
        simulate(paper.system, c, substeps=10**9)
    with resource_limits(max_bytes=math.inf, max_steps=math.inf):  # lifted: the same run goes through
        assert simulate(paper.system, c, t_end=4.0, substeps=4, max_steps=None).success


def test_simulate_refuses_a_compiled_step_too_large_to_build(paper):
    from swingup.simulation import simulate

    with pytest.raises(ResourceLimitError, match=r"the compiled step of 5000 substeps \(about \d+ operations\).*lower substeps"):
        simulate(paper.system, paper.controller(), t_end=2.0, substeps=5000, max_steps=math.inf)


def test_apparatus_refuses_a_delay_longer_than_the_run_and_a_run_over_the_limits(paper):
    from swingup.simulation.apparatus import Scenario, simulate_apparatus

    rig = Scenario.paper_rig()
    for delay, shown in ((4000, "4000"), (10**8, "1e+08")):
        bad = rig.replace(sensors=dataclasses.replace(rig.sensors, delay=delay))
        with pytest.raises(ConfigError, match=re.escape(f"a measurement delay of {shown} samples is not shorter than the run (4000 samples)")):
            simulate_apparatus(paper, bad)
    with pytest.raises(ResourceLimitError, match=r"the apparatus run \(4000 steps x 1000000000 substeps\) would need about 4e\+12 integrator steps"):
        simulate_apparatus(paper, rig.replace(substeps=10**9))
    long = rig.replace(sensors=dataclasses.replace(rig.sensors, delay=1000))
    with pytest.raises(ResourceLimitError, match=r"a carried state of 2009 values with the delay of 1000 samples\) would need about 124 MiB"):
        simulate_apparatus(paper, long, max_bytes=100 * 1024**2)


def test_the_compiled_apparatus_step_is_checked_before_it_is_built(paper):
    from swingup.simulation.apparatus import Scenario
    from swingup.simulation.apparatus.loop import check_apparatus_size

    rig = Scenario.paper_rig()
    kalman = rig.replace(sensors=dataclasses.replace(rig.sensors, velocity="kalman", delay=300))
    # under the memory limit as a run, over it as a compiled step (about 33,000 operations, 190 MiB to compile)
    check_apparatus_size(paper.system, kalman, n_ctrl=4, n_steps=4000, kernel=False, max_bytes=100 * 1024**2)
    step = r"the compiled step of the apparatus \(delay 300 samples, 1 substeps, kalman velocities: about \d+ operations\)"
    with pytest.raises(ResourceLimitError, match=step):
        check_apparatus_size(paper.system, kalman, n_ctrl=4, n_steps=4000, max_bytes=100 * 1024**2)


def test_the_riccati_sweep_and_the_mesh_are_checked_before_they_are_built(paper):
    from swingup.lqr import tvlqr
    from swingup.trajectory import CollocationOptions, solve_transition

    case = paper.case
    sweep = r"the Riccati sweep \(T = 2 s in 6000 steps and 2001 output times, 4 states\)"
    # the 2001-point output grid fits, the 6000-step sweep does not
    with resource_limits(max_bytes=1e6), pytest.raises(ResourceLimitError, match=sweep):
        tvlqr(paper.system, paper.reference, case.Q, case.R, dt=case.dt)
    with pytest.raises(ResourceLimitError, match=r"the trajectory optimisation \(9.22e\+18 mesh intervals of 4 states and 1 inputs\)"):
        solve_transition(case.problem, CollocationOptions(n_intervals=2**63 - 1))


def test_a_batch_is_refused_before_its_runs_are_drawn(paper):
    from swingup.analysis import monte_carlo
    from swingup.simulation.apparatus import Scenario

    rig = Scenario.paper_rig()
    with pytest.raises(ResourceLimitError, match=r"the batch \(1e\+08 runs of 4000 steps, 1 at a time\) would need about \d+ GiB"):
        monte_carlo(paper, rig, runs=10**8)
    with pytest.raises(ResourceLimitError, match=r"the batch \(300 runs of 4000 steps x 1 substeps\) would need about 1.2e\+06 integrator steps"):
        monte_carlo(paper, rig, runs=300, max_steps=1e6)
    for kwargs, match in (
        ({"runs": 0}, "runs must be a whole number >= 1, got 0"),
        ({"runs": 2.5}, "runs must be a whole number >= 1, got 2.5"),
        ({"runs": True}, "runs must be a whole number >= 1, got True"),
        ({"runs": 2, "seed": -1}, "the seed must be a whole number >= 0, got -1"),
        ({"runs": 2, "scheduler": "tcp://host"}, "scheduler address 'tcp://host' has no port"),
    ):
        with pytest.raises(ConfigError, match=re.escape(match)):
            monte_carlo(paper, rig, **kwargs)
    assert monte_carlo(paper, rig, runs=3, seed=2).runs == 3


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("local", None),
        ("tcp://10.0.0.5:8786", None),
        ("10.0.0.5:8786", None),
        ("tls://scheduler.example.org:8786", None),
        ("[::1]:8786", None),
        ("10.0.0.5", "has no port"),
        ("tcp://host:port", "the port 'port' is not a number from 1 to 65535"),
        ("host:0", "the port '0' is not a number from 1 to 65535"),
        ("host:70000", "the port '70000' is not a number from 1 to 65535"),
        ("http://host:8786", "unknown protocol 'http' (valid: tcp, tls, ucx, ws, wss)"),
        ("a b:8786", "'a b' is not a host name or address"),
        ("tcp://:8786", "'' is not a host name or address"),
    ],
)
def test_scheduler_addresses(address, message):
    from swingup.simulation.batch import check_scheduler_address

    if message is None:
        assert check_scheduler_address(address) == address
    else:
        with pytest.raises(ConfigError, match=re.escape(message)):
            check_scheduler_address(address)


def test_the_estimates_of_a_run_cover_what_it_allocates(paper):
    """The apparatus estimate is not below what one recorded run really holds, nor ten times above."""
    from swingup.simulation.apparatus import Scenario, apparatus_for

    app = apparatus_for(paper, Scenario.paper_rig())
    res = app.run(seed=0)
    held = sum(np.asarray(getattr(res, k)).nbytes for k in ("t", "x", "vsp", "xhat", "u", "a", "x_ref"))
    from swingup.simulation.apparatus.loop import check_apparatus_size

    check_apparatus_size(app.plant, app.scenario, n_ctrl=app.n_ctrl, n_steps=app.n_steps, kernel=False, max_bytes=10 * held)
    with pytest.raises(ResourceLimitError):
        check_apparatus_size(app.plant, app.scenario, n_ctrl=app.n_ctrl, n_steps=app.n_steps, kernel=False, max_bytes=held)
