"""The built-in cases: chains of any length, through the API, the experiment files and the command
line, with references that meet the dense-defect bar by default."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from swingup.cli._common import add_preset_options, load_experiment
from swingup.errors import ConfigError, ShapeError
from swingup.io import ExperimentConfig, load_config
from swingup.models.families.presets import chain_pendulum
from swingup.pipeline import CASES, get_case
from swingup.pipeline.core import DEFECT_TOL, chain_horizon
from swingup.trajectory.refine import dense_defect_report


def test_the_chain_presets_by_name_and_by_number_of_links():
    assert {"paper", "double", "triple", "quadruple", "quintuple", "chain"} <= set(CASES)
    for name, links in (("double", 2), ("triple", 3), ("quadruple", 4), ("quintuple", 5)):
        case = get_case(name)
        assert case.name == name and case.system.info["n_links"] == links
        assert case.system.n_states == 2 * links + 2 and case.Q.shape == (2 * links + 2,) * 2
        assert case.problem.T == chain_horizon(links) == 1.5 + 0.5 * links
        assert case.transcription == "hermite_simpson"
        assert case.robust is not None and case.robust.defect_tol == DEFECT_TOL == 1e-3
        assert get_case(name, links=links).system.n_states == case.system.n_states
    six = get_case("chain", links=6)
    assert six.name == "chain6" and six.system.n_states == 14 and six.problem.T == 4.5
    assert six.collocation.n_intervals > get_case("quintuple").collocation.n_intervals  # a longer horizon
    assert get_case("chain").system.info["n_links"] == 4
    # the same plant as the named preset
    np.testing.assert_array_equal(get_case("chain", links=3).system.param_values, get_case("triple").system.param_values)


def test_bad_numbers_of_links_are_refused():
    with pytest.raises(ConfigError, match=r"preset 'triple' has 3 links, not 4; use preset chain"):
        get_case("triple", links=4)
    with pytest.raises(ConfigError, match=r"a chain preset has 2 to 8 links, got 1"):
        get_case("chain", links=1)
    with pytest.raises(ConfigError, match=r"got 9"):
        get_case("chain", links=9)
    with pytest.raises(ShapeError, match=r"a chain has 1 to 8 links, got 2.5"):
        chain_pendulum(2.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"links must be a whole number from 2 to 8, got 0"):
        ExperimentConfig(preset="chain", links=0)


def test_experiment_files_name_the_chains(tmp_path):
    cfg = load_config('preset = "chain"\nlinks = 5\n[problem]\nT = 4.5\n')
    case = cfg.to_case()
    assert case.system.info["n_links"] == 5 and case.problem.T == 4.5 and case.name == "quintuple"
    assert case.transcription == "hermite_simpson"
    # written back and read again: the same experiment
    path = cfg.write_toml(tmp_path / "c.toml")
    again = load_config(path)
    assert again.links == 5 and again.to_dict() == cfg.to_dict()
    assert load_config('preset = "quadruple"').to_case().system.n_states == 10
    with pytest.raises(ConfigError, match=r"links must be"):
        load_config('preset = "chain"\nlinks = "six"\n')
    # the resolved configuration of a case records its method, options and tolerance
    resolved = load_config('preset = "double"').resolved()
    assert resolved.problem.transcription == "hermite_simpson" and resolved.problem.defect_tol == 1e-3
    # [problem] defect_tol sets the refinement's tolerance; the paper's case then refines too
    assert load_config('preset = "triple"\n[problem]\ndefect_tol = 0.05').to_case().robust.defect_tol == 0.05
    paper = load_config('[problem]\ndefect_tol = 1e-4').to_case()
    assert paper.robust is not None and paper.robust.defect_tol == 1e-4
    # the paper's case goes through the retries (the lead-in of long horizons) at their default tolerance
    assert load_config("").to_case().robust.defect_tol == 5e-2
    with pytest.raises(ConfigError, match=r"defect_tol"):
        load_config('[problem]\ndefect_tol = -1')


def test_the_command_line_takes_preset_chain_and_links(tmp_path):
    p = argparse.ArgumentParser()
    p.add_argument("config", nargs="?")
    add_preset_options(p)
    cfg = load_experiment(p.parse_args(["--preset", "chain", "--links", "6"]))
    assert cfg.preset == "chain" and cfg.links == 6 and cfg.case_name == "chain6"
    assert cfg.to_case().system.n_states == 14
    f = tmp_path / "e.toml"
    f.write_text('preset = "chain"\nlinks = 4\n')
    assert load_experiment(p.parse_args([str(f), "--links", "5"])).to_case().system.info["n_links"] == 5
    assert load_experiment(p.parse_args(["--preset", "quintuple"])).to_case().system.info["n_links"] == 5


def test_paper_reference_meets_the_bar_by_default(paper_design):
    assert dense_defect_report(paper_design.trajectory).max_relative <= DEFECT_TOL
    assert paper_design.verify()["dense_defect"] <= DEFECT_TOL


@pytest.mark.slow
@pytest.mark.parametrize("name", ["double", "triple"])
def test_double_and_triple_references_meet_the_bar_by_default(name, request):
    traj = request.getfixturevalue(f"{name}_design").trajectory
    assert traj.transcription == "hermite_simpson" and traj.report.met_tolerance
    assert dense_defect_report(traj).max_relative <= DEFECT_TOL

