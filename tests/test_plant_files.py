"""Your own plant everywhere: plant files on the command line and in TOML, and design files that
record their plant, so a loaded design simulates without rebuilding anything by hand."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from swingup import load_design, write_design
from swingup.cli import main
from swingup.control import TwoDofController
from swingup.errors import ConfigError
from swingup.io import load_config, load_plant_file
from swingup.lqr import tvlqr
from swingup.models import paper_pendulum
from swingup.pipeline import design
from swingup.simulation import SuccessCriteria, simulate
from swingup.trajectory import paper_problem, solve_transition

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_write_design_from_the_stage_by_stage_api(tmp_path):
    """The README's stages, then write_design(gains, dir, system=plant): the loaded file simulates alone."""
    plant = paper_pendulum()
    traj = solve_transition(paper_problem(plant))
    gains = tvlqr(plant, traj.reference, Q=np.diag([10, 10, 50, 180]), R=1.0)
    run = simulate(plant, TwoDofController.from_schedule(gains), t_end=4.0, criteria=SuccessCriteria(track=0.52))
    path = write_design(gains, tmp_path / "with", system=plant, formats=["npz"])["npz"]
    tables = load_design(path, verify=False)
    assert tables.plant_record == {"name": plant.name, "family": "cart_pendulum"}
    again = tables.simulate(t_end=4.0)
    np.testing.assert_array_equal(again.x, run.x)
    # the tables alone: written, loaded, and the plant asked for by name
    bare = load_design(write_design(gains, tmp_path / "bare", formats=["npz"])["npz"], verify=False)
    np.testing.assert_array_equal(bare.K, gains.K)
    assert bare.plant_record is None
    with pytest.raises(ConfigError, match="records no plant"):
        bare.simulate()
    np.testing.assert_array_equal(bare.simulate(system=plant, t_end=4.0).x, run.x)


def test_load_design_of_a_case_simulates_as_the_design(tmp_path):
    d = design("paper")
    tables = load_design(write_design(d, tmp_path, formats=["npz"])["npz"], verify=False)
    assert tables.t_end == d.case.t_end and tables.bounds.track == d.case.track
    closed, opened = d.simulate(), d.simulate(closed_loop=False)
    np.testing.assert_array_equal(tables.simulate().x, closed.x)
    np.testing.assert_array_equal(tables.simulate(closed_loop=False).x, opened.x)
    assert tables.simulate().success and not tables.simulate(closed_loop=False).success


def test_an_actuator_aware_design_reloads_with_its_speed_loop(tmp_path):
    """The design model with the speed loop (state vsp) is rebuilt from the family and the recorded tau."""
    from swingup.pipeline import apparatus_design, get_case

    d = apparatus_design(get_case("paper"), aware=True, tau=0.01)
    tables = load_design(write_design(d, tmp_path, formats=["npz"])["npz"], verify=False)
    assert tables.state_names[-1] == "vsp" and tables.plant().params["tau"] == 0.01
    run = tables.simulate()
    np.testing.assert_array_equal(run.x, d.simulate().x)
    assert run.success


def test_a_recorded_plant_is_checked_before_it_is_used(tmp_path):
    d = design("paper")
    tables = load_design(write_design(d, tmp_path, formats=["npz"])["npz"], verify=False)
    params = tables.params_dict
    params["plant"] = {"name": "x", "family": "no_such_family"}
    from dataclasses import replace

    with pytest.raises(ConfigError, match="unknown plant family 'no_such_family'"):
        replace(tables, params=json.dumps(params)).plant()
    for bad in ({"name": "x", "file": "p.py"}, {"name": "x", "file": "p.py", "sha256": "00"}, {"family": "a b"}, {"code": "import os"}):
        params["plant"] = bad
        with pytest.raises(ConfigError, match='params "plant"'):
            replace(tables, params=json.dumps(params))


def _copy_example(tmp_path: Path, name: str) -> Path:
    dst = tmp_path / f"{name}.py"
    shutil.copy(EXAMPLES / f"{name}.py", dst)
    return dst


def test_examples_are_plant_files_of_their_own_case():
    for name in ("acrobot", "furuta"):
        pf = load_plant_file(EXAMPLES / f"{name}.py")
        case = pf.case()
        own = pf.module.build_case()
        assert case.name == own.name == name
        assert case.problem.T == own.problem.T and case.t_end == own.t_end
        np.testing.assert_array_equal(case.Q, own.Q)
        np.testing.assert_array_equal(case.R, own.R)
        assert case.collocation.n_intervals == own.collocation.n_intervals
        assert case.system.info["plant_file"]["sha256"] == pf.sha256


def test_run_with_a_plant_file_records_it_and_the_design_reloads_only_with_it(tmp_path, capsys):
    plant = _copy_example(tmp_path, "acrobot")
    out = tmp_path / "out"
    assert main(["run", "--plant-file", str(plant), "--out", str(out), "--no-animation"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    digest = load_plant_file(plant).sha256
    assert summary["case"] == "acrobot" and summary["plant_file"]["sha256"] == digest
    tables = load_design(out / "design.npz")
    assert tables.plant_record == {"name": "acrobot", "file": "acrobot.py", "sha256": digest}
    with pytest.raises(ConfigError, match="pass that file"):
        tables.plant()
    run = tables.simulate(plant_file=plant)
    assert run.success
    # export builds the rig-side estimator on the plant, so it needs the plant file too
    capsys.readouterr()
    assert main(["export", str(out / "design.npz"), "--c", str(tmp_path / "c"), "--estimator", "backward"]) == 2
    assert "pass that file" in capsys.readouterr().err
    assert main(["export", str(out / "design.npz"), "--c", str(tmp_path / "c"), "--estimator", "backward", "--plant-file", str(plant)]) == 0
    assert "estimator: backward from the readings of th1, th2" in capsys.readouterr().out
    assert (tmp_path / "c" / "swingup_estimator.c").is_file()
    recorded = summary["closed_loop"]["final_error"]
    np.testing.assert_array_equal(run.final_error, [recorded[n] for n in tables.state_names] if isinstance(recorded, dict) else recorded)
    # another file of the same name is refused before it runs
    plant.write_text(plant.read_text() + "\nraise RuntimeError('must not run')\n")
    with pytest.raises(ConfigError, match="SHA-256"):
        tables.plant(plant_file=plant)


def test_plant_file_in_toml_relative_to_the_file(tmp_path):
    _copy_example(tmp_path, "furuta")
    cfg_path = tmp_path / "mine.toml"
    cfg_path.write_text('[plant]\nfile = "furuta.py"\n[lqr]\nR = 50\n[simulation]\nt_end = 3.0\n')
    cfg = load_config(cfg_path)
    case = cfg.to_case()
    assert case.system.name == "furuta" and case.name == "mine"
    assert case.R[0, 0] == 50.0 and case.t_end == 3.0 and case.problem.T == 1.5
    from swingup.io import apparatus_requested

    assert not apparatus_requested(cfg)  # [plant] file alone runs no apparatus
    assert "file" not in cfg.resolved(case).to_dict().get("plant", {})
    for bad, why in (("../furuta.py", r"'\.\.'"), ("/tmp/furuta.py", "absolute"), ("furuta.txt", r"\.py")):
        with pytest.raises(ConfigError, match=why):
            load_config(f'[plant]\nfile = "{bad}"\n')
    with pytest.raises(ConfigError, match=r"\[model\]"):
        _with_model(cfg_path)


def _with_model(cfg_path: Path) -> None:
    p = cfg_path.with_name("model.toml")
    p.write_text('[plant]\nfile = "furuta.py"\n[model]\ng = 9.8\n')
    load_config(p).to_case()


def test_plant_file_errors_are_one_line(tmp_path):
    cases = {
        "nosys.py": ("x = 1\n", "defines no system"),
        "boom.py": ("raise ValueError('bad constant')\n", "failed when it ran: ValueError: bad constant"),
        "syntax.py": ("def system(:\n", "line 1"),
        "wrong.py": ("def system():\n    return 42\n", "must return a swingup.models.System"),
    }
    for name, (text, why) in cases.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(ConfigError, match=why):
            load_plant_file(tmp_path / name)
    with pytest.raises(ConfigError, match="not found"):
        load_plant_file(tmp_path / "missing.py")
    nop = tmp_path / "noproblem.py"
    nop.write_text((EXAMPLES / "acrobot.py").read_text().replace("def problem(", "def _problem("))
    with pytest.raises(ConfigError, match="defines no problem"):
        load_plant_file(nop).case()


@pytest.mark.slow  # a search and a batch on the Furuta pendulum: about 25 s
def test_tune_and_robust_take_a_plant_file(tmp_path):
    plant = _copy_example(tmp_path, "furuta")
    cfg = tmp_path / "furuta_rig.toml"
    cfg.write_text(
        '[tuning]\nfree = ["R"]\nn_trial = 2\nn_local = 1\nlocal_maxfev = 3\nworkers = 1\n'
        '[plant]\ndrive = "ideal"\n[sensors]\nangle_counts = 4096\nvelocity = "backward"\n'
        "[scenario.uncertainty]\nruns = 3\nparam_rel = 0.01\ntau_range = [0.01, 0.01]\n"
    )
    assert main(["tune", str(cfg), "--plant-file", str(plant), "--out", str(tmp_path / "tune"), "--no-export"]) in (0, 1)
    tuned = json.loads((tmp_path / "tune" / "summary.json").read_text())
    assert tuned["case"] == "furuta_rig"
    assert main(["robust", str(cfg), "--plant-file", str(plant), "--out", str(tmp_path / "robust"), "--workers", "1"]) == 0
    rob = json.loads((tmp_path / "robust" / "summary.json").read_text())
    assert rob["runs"] == 3
    assert load_design(tmp_path / "robust" / "design.npz").plant_record["file"] == "furuta.py"


def test_robust_figures_of_a_plant_without_a_cart(tmp_path):
    """The acrobot has no state of kind position: its distributions figure has the angle panel alone."""
    plant = _copy_example(tmp_path, "acrobot")
    cfg = tmp_path / "acrobot_rig.toml"
    cfg.write_text('[plant]\ndrive = "ideal"\n[sensors]\nvelocity = "exact"\n[scenario.uncertainty]\nruns = 2\nparam_rel = 0.01\n')
    assert main(["robust", str(cfg), "--plant-file", str(plant), "--out", str(tmp_path / "robust"), "--workers", "1"]) == 0
    assert (tmp_path / "robust" / "distributions.png").is_file() and (tmp_path / "robust" / "envelope.png").is_file()
