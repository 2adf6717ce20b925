"""examples/triple_robust.toml: the recommended robust configuration of the triple preset.

Fast checks only (no trajectory solve, no Monte Carlo): the file loads, builds a valid case whose
planned track bound leaves the stated reserve before the physical track ends, and its apparatus
sections describe the standard rig and uncertainty that benchmarks/triple_robustness.py measures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swingup.analysis import STANDARD_UNCERTAINTY
from swingup.io import load_config, scenario_from_config, uncertainty_from_config
from swingup.pipeline import Case, get_case

FILE = Path(__file__).resolve().parents[1] / "examples" / "triple_robust.toml"
PHYSICAL_TRACK = 0.52  # m
PLANNED_TRACK = 0.35  # m
RESERVE = PHYSICAL_TRACK - PLANNED_TRACK  # 0.17 m, stated in the file's comments


@pytest.fixture(scope="module")
def cfg():
    return load_config(FILE)


@pytest.fixture(scope="module")
def case(cfg) -> Case:
    return cfg.to_case()


def test_builds_a_valid_triple_case(case: Case) -> None:
    base = get_case("triple")
    assert isinstance(case, Case)
    assert case.name == "triple_robust"
    assert case.system.state_names == base.system.state_names
    assert case.system.n_states == 8
    assert case.problem.T == pytest.approx(4.0)
    assert case.collocation.n_intervals == 600
    assert case.t_end == pytest.approx(case.problem.T + 2.0)
    assert case.dt == pytest.approx(1e-3)
    # the weights are positive definite diagonals of the right size
    assert case.Q.shape == (8, 8) and case.R.shape == (1, 1)
    assert np.all(np.diag(case.Q) > 0) and case.R[0, 0] > 0
    assert np.allclose(case.Q, np.diag(np.diag(case.Q)))
    # start hanging, end upright, at the centre of the track
    assert np.allclose(case.problem.x0[[0, 2, 4]], np.pi) and np.allclose(case.problem.xT, 0.0)


def test_planned_track_leaves_the_reserve(cfg, case: Case) -> None:
    lo, hi = case.problem.state_bounds["x"]
    assert (lo, hi) == pytest.approx((-PLANNED_TRACK, PLANNED_TRACK))
    # the physical track is set explicitly and does not shrink with the planning bound: every
    # simulation of the case (design model, apparatus, tuning) ends the track there
    assert case.track == pytest.approx(PHYSICAL_TRACK)
    assert case.track - hi == pytest.approx(RESERVE)
    assert RESERVE >= 0.15
    scenario = scenario_from_config(cfg, rig_defaults=True)
    assert scenario.track is None or scenario.track == pytest.approx(PHYSICAL_TRACK)


def test_rig_and_uncertainty_are_the_standard_ones(cfg) -> None:
    scenario = scenario_from_config(cfg, rig_defaults=True)
    assert scenario.drive.kind == "speed_loop" and scenario.drive.tau == pytest.approx(0.01)
    assert scenario.sensors.angle_counts == 2048
    assert scenario.sensors.cart_resolution == pytest.approx(1e-5)
    assert scenario.sensors.velocity == "backward"
    assert scenario.mismatch == {} and scenario.x0_offset == {}
    unc, runs, seed = uncertainty_from_config(cfg)
    assert unc == STANDARD_UNCERTAINTY
    assert (runs, seed) == (1000, 0)


def test_round_trip(cfg, case: Case) -> None:
    again = load_config(cfg.resolved(case).to_toml()).to_case()
    assert again.problem.state_bounds == case.problem.state_bounds
    assert np.allclose(again.Q, case.Q) and np.allclose(again.R, case.R)
    assert again.collocation.n_intervals == case.collocation.n_intervals
