"""Every way a command can fail ends in one line and a documented exit code (``swingup --help``).

Each row runs ``swingup.cli.main`` on one bad input and checks the exit code (2: bad input or
environment, 3: internal error), that stderr says what is wrong in one line starting with
``swingup COMMAND: error:``, and that no traceback is printed. The requests that are too large are
refused from their sizes, before anything is allocated: these rows would otherwise ask for 7 to
75 GiB (or run for hours).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from swingup.cli import EXIT_CODES, build_parser, main

PAPER_DESIGN = "design/design.npz"  # written once per module by the fixture below


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A folder with every bad input of the table (and one good design file)."""
    from swingup.io import write_design
    from swingup.pipeline import design

    d = tmp_path_factory.mktemp("bad-inputs")
    files: dict[str, bytes | str] = {
        "binary.toml": b"\x00\x01\x02\xff\xfe\x00",
        "latin1.toml": 'name = "caf\xe9"\n'.encode("latin-1"),
        "nested.toml": "x = " + "[" * 2000 + "]" * 2000 + "\n",
        "nested_q.toml": "[lqr]\nQ = " + "[" * 40 + "]" * 40 + "\n",
        "ragged.toml": "[lqr]\nQ = [[1, 0, 0, 0], [0, 1, 0]]\n",
        "unknown_key.toml": "[problem]\nhorizon = 2\n",
        "n_intervals.toml": f"[problem]\nn_intervals = {2**63 - 1}\n",
        "huge_T.toml": "[problem]\nT = 1e6\n",
        "tiny_dt.toml": "[simulation]\ndt = 1e-9\n",
        "huge_t_end.toml": "[simulation]\nt_end = 1e7\n",
        "long_t_end.toml": "[simulation]\nt_end = 1e5\n",
        "delay.toml": "[sensors]\ndelay = 100000000\n",
        "substeps.toml": "[plant]\nsubsteps = 1000000000\n",
        "q_1e300.toml": "[lqr]\nQ = [1e300, 10, 50, 180]\n[output]\nanimation = false\n",
        "offset.toml": "[scenario]\nx0_offset = {nope = 0.1}\n",
        "dotdot.toml": 'name = ".."\n',
        "slash.toml": 'name = "/"\n',
        "a_b.toml": 'name = "a/b"\n',
        "empty_name.toml": 'name = ""\n',
        "dot.toml": 'name = "."\n',
        "tuning_seed.toml": "[tuning]\nseed = -1\n",
        "draw_seed.toml": "[scenario.uncertainty]\nseed = -1\n",
        "tuning_scheduler.toml": '[tuning]\nscheduler = "tcp://host:port"\n',
        "l_1e308.toml": "[model]\nl = 1e308\n",
        "escape.toml": '[output]\ndir = "../escaped"\nanimation = false\n',
        "empty.npz": b"",
        "random.npz": bytes(np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8)),
        "garbage.mat": b"MATLAB 5.0 MAT-file" + bytes(100),
        "a_file": "not a folder\n",
    }
    files["absolute.toml"] = f'[output]\ndir = "{d.parent / "absolute-out"}"\nanimation = false\n'
    for name, data in files.items():
        (d / name).write_bytes(data if isinstance(data, bytes) else data.encode("utf-8"))
    good = write_design(design("paper"), d / "design", formats=["npz", "mat"])
    raw = good["npz"].read_bytes()
    (d / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    mat = good["mat"].read_bytes()
    (d / "truncated.mat").write_bytes(mat[: len(mat) // 2])
    # params of 2000 links for the tables of one: refused before a model of 2000 links is built
    with np.load(good["npz"], allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    params = json.loads(str(members["params"]))
    np.savez(d / "manylinks.npz", **{**members, "params": np.array(json.dumps({**params, "links": params["links"] * 2000}))})
    np.savez(d / "dt1000.npz", **{**members, "t": members["t"] * 1e6})  # a grid step of 1000 s: a horizon of 2e6 s
    # a small file whose K member declares 8e8 bytes: its header must be checked before its data is read
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (25000000, 1, 4), }"
    header += " " * (118 - len(header)) + "\n"
    with zipfile.ZipFile(d / "bomb.npz", "w", zipfile.ZIP_DEFLATED) as z, zipfile.ZipFile(good["npz"]) as src:
        for member in src.namelist():
            z.writestr(member, src.read(member) if member != "K.npy" else b"\x93NUMPY\x01\x00v\x00" + header.encode() + bytes(4096))
    return d


def _run(argv, workdir, monkeypatch, capsys):
    monkeypatch.chdir(workdir)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.err


RUNS_FIRST = {"Q = 1e300"}
"""Rows that fail in a stage (the others are refused before anything runs or is written)."""


ROWS = [
    # -- configuration files
    ("binary TOML", ["model", "binary.toml"], 2, ["binary.toml is not UTF-8 text", "save it as UTF-8"]),
    ("Latin-1 TOML", ["model", "latin1.toml"], 2, ["latin1.toml is not UTF-8 text (byte 0xe9 at offset 11)"]),
    ("deeply nested TOML", ["model", "nested.toml"], 2, ["nested too deeply"]),
    ("nested array in a key", ["model", "nested_q.toml"], 2, ["nested more than 16 levels deep"]),
    ("ragged Q", ["model", "ragged.toml"], 2, ["[lqr] Q as a matrix must be 4 x 4", "rows of lengths 4, 3"]),
    ("unknown key", ["model", "unknown_key.toml"], 2, ["unknown key 'horizon' in [problem]; valid keys: T"]),
    ("x0_offset of no state", ["model", "offset.toml"], 2, ["unknown state 'nope' in the initial offset; valid: phi1, dphi1, x, dx"]),
    ("name ..", ["model", "dotdot.toml"], 2, ["name must be a single folder name", "got '..'"]),
    ("name /", ["model", "slash.toml"], 2, ["name must be a single folder name", "got '/'"]),
    ("name a/b", ["model", "a_b.toml"], 2, ["name must be a single folder name", "got 'a/b'"]),
    ("empty name", ["model", "empty_name.toml"], 2, ["name must be a single folder name", "got ''"]),
    ("name .", ["model", "dot.toml"], 2, ["name must be a single folder name", "got '.'"]),
    ("[tuning] seed -1", ["model", "tuning_seed.toml"], 2, ["[tuning] seed must be a whole number >= 0, got -1"]),
    ("draw seed -1", ["model", "draw_seed.toml"], 2, ["uncertainty.seed must be a whole number >= 0, got -1"]),
    ("[tuning] scheduler", ["model", "tuning_scheduler.toml"], 2, ["'tcp://host:port': the port 'port' is not a number from 1 to 65535"]),
    ("[model] l = 1e308", ["run", "l_1e308.toml", "--out", "o17"], 2, ["[model] l must be a positive number of at most 1e+06 (SI units), got 1e+308"]),
    ("[output] dir with ..", ["run", "escape.toml"], 2, ["[output] dir '../escaped' leaves the current folder through '..'", "use --out"]),
    ("[output] dir absolute", ["run", "absolute.toml"], 2, ["absolute-out' is absolute", "use --out"]),
    # -- sizes, refused before anything is allocated
    ("n_intervals 2**63-1", ["run", "n_intervals.toml", "--out", "o1"], 2,
     ["the trajectory optimisation (9.22e+18 mesh intervals", "more than the limit of 2 GiB", "lower n_intervals", "--allow-large"]),
    ("huge T", ["run", "huge_T.toml", "--out", "o2"], 2, ["the grid of the horizon T (1e+06 s) at dt = 0.001 s", "7.45 GiB", "limit of 2 GiB"]),
    ("tiny dt", ["run", "tiny_dt.toml", "--out", "o3"], 2, ["at dt = 1e-09 s (2e+09 points)", "14.9 GiB"]),
    ("huge t_end", ["run", "huge_t_end.toml", "--out", "o4"], 2, ["the grid of t_end (1e+07 s)", "74.5 GiB"]),
    ("long t_end (the simulation)", ["run", "long_t_end.toml", "--out", "o5"], 2,
     ["the simulation (t_end = 100000 s at dt = 0.001 s, 1e+08 steps of 4 states)", "24.6 GiB", "shorten t_end or raise dt"]),
    ("delay 1e8 samples", ["run", "delay.toml", "--out", "o6"], 2, ["a measurement delay of 1e+08 samples is not shorter than the run (4000 samples)"]),
    ("substeps 1e9", ["run", "substeps.toml", "--out", "o7"], 2,
     ["the apparatus run (4000 steps x 1000000000 substeps) would need about 4e+12 integrator steps", "lower substeps"]),
    ("robust --runs 1e8", ["robust", "--runs", "100000000", "--out", "o8"], 2, ["the batch (1e+08 runs of 4000 steps", "lower the number of runs"]),
    ("robust --workers 100000", ["robust", "--workers", "100000", "--out", "o23"], 2,
     ["100000 at a time) would need about", "lower the workers (the runs at a time, --workers)"]),
    ("robust --runs 1e8 (spelt so)", ["robust", "--runs", "1e8"], 2, ["argument --runs: invalid int value: '1e8'"]),
    ("robust --runs 0", ["robust", "--runs", "0", "--out", "o9"], 2, ["--runs must be a whole number >= 1, got 0"]),
    # -- options
    ("robust --seed -1", ["robust", "--seed", "-1", "--out", "o10"], 2, ["--seed must be a whole number >= 0, got -1"]),
    ("tune --seed -1", ["tune", "--seed", "-1", "--out", "o11"], 2, ["--seed must be a whole number >= 0, got -1"]),
    ("robust --scheduler without port", ["robust", "--scheduler", "10.0.0.5", "--out", "o12"], 2, ["--scheduler '10.0.0.5' has no port"]),
    ("robust --scheduler bad port", ["robust", "--scheduler", "tcp://host:notaport", "--out", "o13"], 2, ["the port 'notaport' is not a number"]),
    ("tune --scheduler bad protocol", ["tune", "--scheduler", "http://host:8786", "--out", "o14"], 2, ["unknown protocol 'http'"]),
    ("tune --workers 0", ["tune", "--workers", "0", "--out", "o15"], 2, ["--workers must be >= 1, got 0"]),
    ("tune --free ''", ["tune", "--free", "", "--out", "o18"], 2, ["--free needs at least one weight name"]),
    ("tune --free ' , '", ["tune", "--free", " , ", "--out", "o19"], 2, ["--free needs at least one weight name"]),
    ("model --digits 0", ["model", "--latex", "--numeric", "--digits", "0"], 2,
     ["--digits must be at least 1 (and at most 17, the digits of a double), got 0"]),
    ("unknown preset", ["model", "--preset", "quad"], 2, ["valid presets: paper, double, triple"]),
    ("no command", [], 2, []),
    # -- the weights: too large for the Riccati equation, not "not detectable"
    ("Q = 1e300", ["run", "q_1e300.toml", "--out", "o16"], 2,
     ["the weights are too large or too badly scaled for the algebraic Riccati equation", "divide both by the same factor"]),
    # -- design files (read by export, realtime, rig)
    pytest.param("empty NPZ", ["export", "empty.npz", "--c", "c1"], 2, ["empty.npz"]),
    pytest.param("random-bytes NPZ", ["export", "random.npz", "--c", "c2"], 2, ["random.npz"]),
    pytest.param("truncated NPZ", ["export", "truncated.npz", "--c", "c3"], 2, ["truncated.npz"]),
    pytest.param("NPZ member declaring 800 MB", ["export", "bomb.npz", "--c", "c4"], 2, ["bomb.npz"]),
    pytest.param("garbage MAT", ["export", "garbage.mat", "--c", "c5"], 2, ["garbage.mat"]),
    pytest.param("truncated MAT", ["export", "truncated.mat", "--c", "c6"], 2, ["truncated.mat"]),
    pytest.param("realtime on an empty NPZ", ["realtime", "empty.npz", "--rig", "127.0.0.1:9"], 2, ["empty.npz"]),
    pytest.param("rig on a truncated NPZ", ["rig", "--plant", "truncated.npz", "--duration", "0.1"], 2, ["truncated.npz"]),
    pytest.param("realtime on params of 2000 links", ["realtime", "manylinks.npz", "--rig", "127.0.0.1:9"], 2,
                 ["manylinks.npz: its params describe 2000 links, whose cart pendulum has the 4002 states phi1, dphi1, phi2",
                  "the tables have the 4 states phi1, dphi1, x, dx: the file is inconsistent"]),
    pytest.param("rig on params of 2000 links", ["rig", "--plant", "manylinks.npz", "--duration", "0.1"], 2,
                 ["manylinks.npz: its params describe 2000 links"]),
    # -- output locations
    pytest.param("run --out on a file", ["run", "--out", "a_file", "--no-animation"], 2, ["a_file"]),
    pytest.param("export --c on a file", ["export", PAPER_DESIGN, "--c", "a_file"], 2, ["a_file"]),
    pytest.param("run --out of a name too long", ["run", "--out", "n" * 300, "--no-animation"], 2,
                 ["swingup run: error: --out nnnnnnnnnn", "nnn...nnn", "nnn (300 characters) is too long for the file system", "choose a shorter path"]),
    pytest.param("export --c of a path too long", ["export", PAPER_DESIGN, "--c", "/".join(["p" * 200] * 30)], 2,
                 ["--c pppp", "(6029 characters) is too long for the file system"]),
    # -- the rig link
    pytest.param("rig --port -1", ["rig", "--port", "-1", "--duration", "0.1"], 2, ["port"]),
    pytest.param("rig --port 70000", ["rig", "--port", "70000", "--duration", "0.1"], 2, ["port"]),
    pytest.param("realtime with a bad host", ["realtime", "paper", "--rig", "no such host:47000"], 2, ["no such host"]),
    pytest.param("realtime --t-end inf", ["realtime", "paper", "--rig", "local", "--t-end", "inf"], 2, ["--t-end"]),
    pytest.param("realtime --t-end 1e300", ["realtime", "paper", "--rig", "local", "--t-end", "1e300"], 2,
                 ["--t-end = 1e+300 s is 1e+303 periods of 1 ms, more than one session can last (2.15e+09 periods"]),
    pytest.param("realtime --t-end 1e5", ["realtime", "paper", "--rig", "local", "--t-end", "1e5"], 2,
                 ["the real-time run's traces (--t-end = 100000 s at 1 ms, 1e+08 ticks of 4 states) would need about 7.92 GiB",
                  "shorten --t-end"]),
    pytest.param("realtime on a design of dt = 1000 s", ["realtime", "dt1000.npz", "--rig", "local"], 2,
                 ["the real-time run's traces (the default run length of", "= 2e+06 s at 1 ms, 2e+09 ticks", "more than the limit of 2 GiB"]),
]


@pytest.mark.parametrize(
    ("label", "argv", "code", "needles"),
    ROWS,
    ids=[getattr(r, "values", r)[0] for r in ROWS],
)
def test_bad_input_gives_one_line_and_its_exit_code(label, argv, code, needles, workdir, monkeypatch, capsys):
    got, err = _run(argv, workdir, monkeypatch, capsys)
    assert got == code, f"{label}: exit {got}, stderr {err[-400:]!r}"
    assert "Traceback" not in err
    if argv:
        lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
        last = lines[-1]
        assert last.startswith(f"swingup {argv[0]}: error: "), last
        for needle in needles:
            assert needle in last, f"{needle!r} not in {last!r}"
        assert len(last) < 1000, "a long path is shortened"
        assert "pickle" not in err  # never suggested: a design file is data, not code
    if "--out" in argv and label not in RUNS_FIRST and len(argv[argv.index("--out") + 1]) < 255:
        assert not (workdir / argv[argv.index("--out") + 1]).is_dir(), "nothing is written before the refusal"
    assert not (workdir.parent / "escaped").exists() and not (workdir.parent / "absolute-out").exists()


def _patch_model_command(monkeypatch, func):
    """Make ``swingup model`` run ``func(args)``."""
    import swingup.cli.model as model_cmd

    original = model_cmd.register

    def register(sub):
        p = original(sub)
        p.set_defaults(func=func)
        return p

    monkeypatch.setattr(model_cmd, "register", register)


def test_allow_large_lifts_the_limits(monkeypatch, capsys):
    from swingup._util.limits import check_budget

    def large(args):
        check_budget("a request of 1e12 bytes", 1e12, "ask for less")
        check_budget("a request of 1e12 steps", 1e12, "ask for less", kind="work")
        return 0

    _patch_model_command(monkeypatch, large)
    assert main(["model"]) == 2
    assert "a request of 1e12 bytes would need about 931 GiB, more than the limit of 2 GiB" in capsys.readouterr().err
    assert main(["model", "--allow-large"]) == 0
    assert main(["--allow-large", "model"]) == 0
    assert main(["model"]) == 2  # the limits are back after the command
    capsys.readouterr()
    parser = build_parser()
    assert parser.parse_args(["model"]).allow_large is False and parser.parse_args(["model"]).debug is False


def test_tune_with_allow_large_needs_its_evaluations_in_this_process(tmp_path, monkeypatch, capsys):
    """The worker processes keep the default limits: a case over them is refused up front."""
    (tmp_path / "long.toml").write_text("[simulation]\nt_end = 10000\n")  # 1e7 steps: 2.5 GiB of simulation
    code, err = _run(["tune", "long.toml", "--allow-large", "--out", "t"], tmp_path, monkeypatch, capsys)
    assert code == 2 and not (tmp_path / "t").exists()
    assert err.strip().splitlines()[-1] == (
        "swingup tune: error: --allow-large lifts the limits in this process only, and the evaluations run in worker "
        "processes with the default limits: the simulation (t_end = 10000 s at dt = 0.001 s, 1e+07 steps of 4 states) "
        "would need about 2.46 GiB, more than the limit of 2 GiB; add --workers 1 to evaluate in this process"
    )


def test_internal_error_is_one_line_with_a_hint_and_the_traceback_only_with_debug(monkeypatch, capsys):
    def broken(args):
        raise RuntimeError("something\nunexpected")

    _patch_model_command(monkeypatch, broken)
    assert main(["model"]) == 3
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "swingup model: error: internal error (RuntimeError: something unexpected); this is a bug in swingup; "
        "please report it with the command and its `--debug` output"
    ]
    for argv in (["model", "--debug"], ["--debug", "model"]):
        assert main(argv) == 3
        err = capsys.readouterr().err
        assert "Traceback (most recent call last)" in err and 'raise RuntimeError("something' in err
        assert err.strip().splitlines()[-1].startswith("swingup model: error: internal error (RuntimeError")


@pytest.mark.parametrize(
    ("exc", "line"),
    [
        (PermissionError(13, "Permission denied", "out/paper"), "swingup model: error: Permission denied: out/paper"),
        (
            MemoryError("Unable to allocate 8 GiB"),
            "swingup model: error: not enough memory (Unable to allocate 8 GiB); ask for less (a shorter run, a coarser "
            "step, fewer runs) or free memory",
        ),
    ],
)
def test_environment_errors_are_exit_2(exc, line, monkeypatch, capsys):
    def failing(args):
        raise exc

    _patch_model_command(monkeypatch, failing)
    assert main(["model"]) == 2
    assert capsys.readouterr().err.strip().splitlines() == [line]


def test_exit_codes_are_documented(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert "exit codes:" in text
    for code in EXIT_CODES:
        assert f"\n  {code}  " in text
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert "## Exit codes" in readme or "### Exit codes" in readme
    for code in EXIT_CODES:
        assert f"| {code} |" in readme
