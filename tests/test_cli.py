"""The ``swingup`` command: run, model and export through ``swingup.cli.main``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from swingup.cli import SUBCOMMANDS, build_parser, main
from swingup.io import load_config, load_design, write_design
from swingup.io.tables import NPZ_KEYS

FIGURES = ("fig7_8_reference.png", "fig9_open_vs_closed.png", "fig10_tracking.png", "gains.png")


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    """One default run of the paper's case (no animation), from a fresh working directory."""
    cwd = tmp_path_factory.mktemp("cwd")
    mp = pytest.MonkeyPatch()
    mp.chdir(cwd)
    try:
        import io
        from contextlib import redirect_stderr, redirect_stdout

        out, err = io.StringIO(), io.StringIO()
        with redirect_stdout(out), redirect_stderr(err):
            code = main(["run", "--no-animation"])
    finally:
        mp.undo()
    return code, cwd / "out" / "paper", out.getvalue(), err.getvalue()


def test_subcommands_are_registered():
    parser = build_parser()
    for name in ("run", "model", "export"):
        assert name in SUBCOMMANDS
        args = parser.parse_args([name, "x.npz", "--c", "d"] if name == "export" else [name])
        assert callable(args.func)


def test_run_default_writes_everything_into_out_paper(paper_run):
    code, out, stdout, _ = paper_run
    assert code == 0
    names = {p.name for p in out.iterdir()}
    assert set(FIGURES) <= names
    assert {"design.npz", "design.csv", "design.mat", "summary.json", "config.toml"} <= names
    assert "swingup.gif" not in names  # --no-animation
    with np.load(out / "design.npz") as z:
        assert set(z.files) == set(NPZ_KEYS)


def test_run_prints_a_summary(paper_run):
    _, _, stdout, stderr = paper_run
    for stage in ("trajectory", "TV-LQR", "closed loop", "open loop", "figures", "export", "total"):
        assert stage in stdout
    lines = stdout.splitlines()
    assert any(line.startswith("closed loop") and line.rstrip().endswith("success") for line in lines)
    assert any(line.startswith("open loop") and "failed" in line for line in lines)
    assert "final error" in stdout
    assert "hermite_simpson" in stdout and "dense defect" in stdout


def test_summary_json(paper_run):
    _, out, _, _ = paper_run
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["timings_s"]) == {"trajectory", "TV-LQR", "closed loop", "open loop", "figures", "export", "total"}
    assert all(v >= 0 for v in summary["timings_s"].values())
    assert summary["trajectory"]["success"] is True and summary["trajectory"]["iterations"] > 0
    assert summary["closed_loop"]["success"] is True and summary["closed_loop"]["closed_loop"] is True
    assert summary["open_loop"]["success"] is False and summary["open_loop"]["closed_loop"] is False
    assert abs(summary["closed_loop"]["final_error"]["phi1"]) < 1e-3
    assert summary["config"]["preset"] == "paper"
    assert summary["config"]["lqr"]["Q"] == [10.0, 10.0, 50.0, 180.0]
    # the dense defect (relative, the measure of the refinement) is reported, and meets the bar
    assert summary["trajectory"]["transcription"] == "hermite_simpson"
    assert 0 < summary["trajectory"]["dense_defect"] <= 1e-3
    assert "dense_defect" in (out / "report.html").read_text()


def test_design_file_of_the_run_equals_the_design(paper_design, paper_run):
    _, out, _, _ = paper_run
    tables = load_design(out / "design.npz")
    d = paper_design
    np.testing.assert_allclose(tables.K, d.gains.K, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(tables.x_ref, d.gains.x_ref, rtol=1e-9, atol=1e-12)


def test_saved_config_reproduces_the_run(paper_run, tmp_path):
    _, out, _, _ = paper_run
    cfg = load_config(out / "config.toml")
    assert cfg.resolved() == cfg
    assert cfg.problem.T == 2.0 and cfg.output.animation is False
    assert main(["run", str(out / "config.toml"), "--out", str(tmp_path), "--no-animation"]) == 0
    with np.load(out / "design.npz") as a, np.load(tmp_path / "design.npz") as b:
        for key in NPZ_KEYS:
            np.testing.assert_array_equal(a[key], b[key])


def test_run_with_a_config_file(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "light.toml"
    path.write_text('[lqr]\nQ = [10, 10, 50, 100]\n[output]\nformats = ["npz"]\nanimation = false\n')
    assert main(["run", str(path), "--reference", "paper"]) == 0
    out = tmp_path / "out" / "light"
    assert (out / "design.npz").is_file() and not (out / "design.csv").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["case"] == "light"
    assert summary["config"]["problem"]["reference"] == "paper"
    assert summary["config"]["lqr"]["Q"] == [10.0, 10.0, 50.0, 100.0]
    assert "reference paper" in capsys.readouterr().out


def test_run_rejects_a_bad_config(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("[problem]\nhorizon = 2\n")
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'horizon' in [problem]; valid keys: T, track" in err
    assert not (tmp_path / "o").exists()


def test_run_rejects_an_unknown_preset(capsys):
    assert main(["run", "--preset", "quad"]) == 2
    assert "valid presets: paper, double, triple" in capsys.readouterr().err


def test_model_summary(capsys):
    assert main(["model"]) == 0
    out = capsys.readouterr().out
    assert "states (n = 4): phi1 (angle), dphi1, x, dx" in out
    assert "inputs (m = 1): u" in out
    assert "g = 9.81" in out and "0.15" in out and "0.00021" in out
    assert main(["model", "--preset", "double"]) == 0
    assert "phi2 (angle)" in capsys.readouterr().out


def test_model_latex_triple(capsys):
    assert main(["model", "--preset", "triple", "--latex"]) == 0
    out = capsys.readouterr().out
    assert r"\begin{align}" in out and r"\ddot{\phi}_{3}" in out and "M_{33}" in out
    assert main(["model", "--latex", "--numeric"]) == 0
    assert "9.81" in capsys.readouterr().out


@pytest.mark.parametrize("precision, real", [("double", 8), ("single", 4)])
def test_export_c(paper_design, tmp_path, capsys, precision, real):
    npz = write_design(paper_design, tmp_path, formats=["npz"])["npz"]
    cdir = tmp_path / "c"
    assert main(["export", str(npz), "--c", str(cdir), "--precision", precision, "--prefix", "pend"]) == 0
    out = capsys.readouterr().out
    header, source = cdir / "pend_controller.h", cdir / "pend_controller.c"
    assert header.is_file() and source.is_file()
    assert str(header) in out and str(source) in out
    N = 2001
    footprint = real * (N * 4 + N + N * 4 + 2)  # x_ref, u_ref, K, the saturation u_min and u_max
    assert f"{footprint} bytes" in out
    assert "saturation: u in [-25; 25] (the design's bounds)" in out
    ctype = "double" if precision == "double" else "float"
    assert f"typedef {ctype} pend_real;" in header.read_text()


def test_export_errors(paper_design, tmp_path, capsys):
    assert main(["export", str(tmp_path / "none.npz"), "--c", str(tmp_path)]) == 2
    assert "not found" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", "x.npz", "--c", str(tmp_path), "--precision", "half"])
    npz = write_design(paper_design, tmp_path, formats=["npz"])["npz"]
    assert main(["export", str(npz), "--c", str(tmp_path), "--prefix", "9bad"]) == 2
    assert "prefix must be a C identifier" in capsys.readouterr().err


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for name in ("run", "model", "export"):
        assert name in out


def test_report_embeds_only_what_this_run_wrote(tmp_path, capsys):
    """A reused output folder keeps older figures; the new report must not show them."""
    import re

    out = tmp_path / "reused"
    out.mkdir()
    from PIL import Image

    Image.new("RGB", (7, 5), "red").save(out / "left_over_from_an_earlier_run.png")
    assert main(["run", "--no-animation", "--out", str(out)]) == 0
    html = (out / "report.html").read_text(encoding="utf-8")
    figures = json.loads((out / "summary.json").read_text())["files"]
    embedded = len(re.findall(r'<img[^>]+src="data:image/(?:png|gif);base64,', html))
    assert "left_over_from_an_earlier_run" not in html
    written = [v for v in figures.values() if v.endswith((".png", ".gif"))]
    assert written and "swingup.gif" not in written
    assert embedded >= len(written)  # every figure of the run (plus the typeset equations)


def test_model_numeric_needs_latex(capsys):
    assert main(["model", "--numeric"]) == 2
    assert "add --latex" in capsys.readouterr().err


def test_a_misspelt_mismatch_fails_before_the_run(tmp_path, capsys):
    path = tmp_path / "mm.toml"
    path.write_text("[plant]\nmismatch = {l = 0.02}\n")
    out = tmp_path / "mm"
    assert main(["run", str(path), "--out", str(out)]) == 2
    assert "unknown parameter 'l' in the mismatch; valid: g, L1" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())  # nothing was run, nothing written


@pytest.mark.parametrize("command", ["run", "model", "export", "tune", "robust", "rig", "realtime"])
def test_help_describes_the_command_whole(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    head = text.split("positional arguments:")[0].split("options:")[0].rstrip()
    assert not head.endswith(":"), f"the description of {command} stops mid-sentence: {head[-80:]!r}"
    assert "``" not in text and ":func:" not in text


def test_run_on_the_apparatus_counts_in_the_exit_status(tmp_path, capsys):
    out = tmp_path / "rig"
    assert main(["run", "--plant", "own", "--no-animation", "--out", str(out)]) == 0
    app = json.loads((out / "apparatus.json").read_text())
    assert app["success"] is True and app["engine"] == "own" and (out / "apparatus.png").is_file()
    assert "apparatus (own): success" in capsys.readouterr().out
    # a drive far slower than the design assumed: the ideal closed loop still succeeds, the rig does not
    slow = tmp_path / "slow.toml"
    slow.write_text('[plant]\ndrive = "speed_loop"\ntau = 0.15\n[output]\nanimation = false\n')
    out2 = tmp_path / "slow"
    assert main(["run", str(slow), "--out", str(out2)]) == 1
    summary = json.loads((out2 / "summary.json").read_text())
    assert summary["closed_loop"]["success"] is True
    app = json.loads((out2 / "apparatus.json").read_text())
    assert app["success"] is False and app["failure"]
    assert f"FAILED ({app['failure']})" in capsys.readouterr().out


def test_run_exports_the_actuator_aware_design_it_ran(tmp_path, capsys):
    from swingup.io import load_design

    cfg = tmp_path / "aware.toml"
    cfg.write_text('[plant]\ndrive = "speed_loop"\ntau = 0.01\ndesign = "aware"\n[sensors]\nvelocity = "kalman"\n'
                   '[output]\nanimation = false\n')
    out = tmp_path / "aware"
    assert main(["run", str(cfg), "--out", str(out)]) == 0
    tables = load_design(out / "aware" / "design.npz")
    assert tables.state_names[-1] == "vsp" and tables.K.shape[1:] == (1, 5)
    assert "actuator-aware design (state vsp appended)" in capsys.readouterr().out
    # the design file records the sensors the rig ran it with, and export builds the C module's estimator from them
    assert tables.sensors.velocity == "kalman"
    assert main(["export", str(out / "aware" / "design.npz"), "--c", str(tmp_path / "c")]) == 0
    printed = capsys.readouterr().out
    assert "estimator: kalman from the readings of phi1, x and vsp" in printed and "saturation: u in [-25; 25]" in printed
    assert (tmp_path / "c" / "swingup_estimator.c").is_file()


@pytest.mark.slow
def test_run_preset_double_writes_the_same_files_with_one_params_entry_per_link(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--preset", "double", "--no-animation"]) == 0
    out = tmp_path / "out" / "double"
    for f in ("fig7_8_reference.png", "fig9_open_vs_closed.png", "fig10_tracking.png", "gains.png", "design.npz",
              "design.csv", "design.mat", "summary.json", "config.toml", "report.html"):
        assert (out / f).is_file(), f
    with np.load(out / "design.npz") as z:
        assert len(json.loads(str(z["params"]))["links"]) == 2 and z["K"].shape[1:] == (1, 6)
    assert "dense defect" in capsys.readouterr().out


def test_version_is_printed_from_the_one_source(capsys):
    import re
    import subprocess
    import sys
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    source = (root / "src" / "swingup" / "_version.py").read_text(encoding="utf-8")
    (version,) = re.findall(r'^__version__ = "([^"]+)"$', source, re.M)
    meta = tomllib.loads((root / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" in meta["project"]["dynamic"]  # pyproject reads it from the package, no second copy
    assert meta["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "swingup._version.__version__"}
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out == f"swingup {version}\n"
    proc = subprocess.run([sys.executable, "-m", "swingup", "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout == f"swingup {version}\n"


def test_run_writes_its_figures_in_the_formats_asked_for(tmp_path, capsys):
    out = tmp_path / "vec"
    assert main(["run", "--out", str(out), "--no-animation", "--format", "svg,pdf", "--dpi", "200"]) == 0
    for stem in FIGURES:
        stem = stem.removesuffix(".png")
        assert (out / f"{stem}.svg").is_file() and (out / f"{stem}.pdf").is_file() and not (out / f"{stem}.png").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["files"]["gains"] == "gains.svg" and summary["files"]["gains_pdf"] == "gains.pdf"
    assert {"gains.svg", "gains.pdf"} <= {e["name"] for e in summary["manifest"]}
    html = (out / "report.html").read_text()
    assert html.count('<img class="figure"') == 4 and "data:image/svg+xml;base64," in html


@pytest.mark.parametrize("option", [["--format", "jpeg"], ["--dpi", "0"], ["--dpi", "abc"]])
def test_bad_figure_options_are_refused(option, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", *option])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert ("png, svg, pdf" in err) if option[0] == "--format" else ("dots per inch" in err)
