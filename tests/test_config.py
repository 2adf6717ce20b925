"""TOML experiment files: strict parsing, overrides applied to the case, resolved dump round trip."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pytest

from swingup.errors import ConfigError
from swingup.io import ExperimentConfig, load_config, register_section
from swingup.io.config import SECTIONS, LinkConfig, ModelConfig, SimulationConfig, parse_section
from swingup.models import links_from_params, paper_pendulum
from swingup.pipeline import get_case


def _same_case(a, b) -> None:
    assert a.name == b.name
    np.testing.assert_array_equal(a.Q, b.Q)
    np.testing.assert_array_equal(a.R, b.R)
    assert (a.reference, a.paper_sample_dt, a.dt, a.t_end) == (b.reference, b.paper_sample_dt, b.dt, b.t_end)
    assert a.collocation.n_intervals == b.collocation.n_intervals
    pa, pb = a.problem, b.problem
    assert pa.T == pb.T and pa.state_bounds == pb.state_bounds
    np.testing.assert_array_equal(pa.x0, pb.x0)
    np.testing.assert_array_equal(pa.xT, pb.xT)
    np.testing.assert_array_equal(pa.u_bounds[0], pb.u_bounds[0])
    np.testing.assert_array_equal(pa.u_bounds[1], pb.u_bounds[1])
    assert a.system.params == pytest.approx(b.system.params, rel=1e-15)
    assert a.system.state_names == b.system.state_names


# ---------------------------------------------------------------------------------------------- defaults
@pytest.mark.parametrize("preset", ["paper", "double", "triple"])
def test_empty_config_is_the_preset(preset):
    cfg = load_config(f'preset = "{preset}"')
    _same_case(cfg.to_case(), get_case(preset))


def test_no_preset_means_paper():
    assert load_config("").preset == "paper"
    assert load_config({}).to_case().name == "paper"


def test_load_from_path_and_name_defaults_to_file_stem(tmp_path):
    path = tmp_path / "heavy.toml"
    path.write_text('preset = "paper"\n[model]\ng = 9.0\n')
    for src in (path, str(path)):
        cfg = load_config(src)
        assert cfg.source == str(path)
        assert cfg.case_name == "heavy" and cfg.to_case().name == "heavy"
    path.write_text('name = "other"\n')
    assert load_config(path).to_case().name == "other"


# ---------------------------------------------------------------------------------------------- overrides
def test_problem_overrides_and_scaling_with_T():
    cfg = load_config(
        """
        [problem]
        T = 2.5
        track = 0.6
        u_max = 20
        reference = "paper"
        """
    )
    case = cfg.to_case()
    assert case.problem.T == 2.5
    assert case.problem.state_bounds["x"] == (-0.6, 0.6)
    np.testing.assert_array_equal(case.problem.u_bounds[1], [20.0])
    assert case.reference == "paper"
    assert case.collocation.n_intervals == 125  # same 20 ms mesh as the preset's 100 over 2 s
    assert case.t_end == 4.5  # the preset's 2 s after the horizon


def test_explicit_n_intervals_and_simulation():
    case = load_config("[problem]\nn_intervals = 60\n[simulation]\ndt = 0.002\nt_end = 5").to_case()
    assert case.collocation.n_intervals == 60 and case.dt == 0.002 and case.t_end == 5.0


def test_lqr_diagonal_full_and_scalar():
    case = load_config("[lqr]\nQ = [1, 2, 3, 4]\nR = 0.5").to_case()
    np.testing.assert_array_equal(case.Q, np.diag([1.0, 2, 3, 4]))
    np.testing.assert_array_equal(case.R, [[0.5]])
    full = [[2, 1, 0, 0], [1, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    case = load_config({"lqr": {"Q": full, "R": [[2.0]]}}).to_case()
    np.testing.assert_array_equal(case.Q, np.array(full, dtype=float))
    np.testing.assert_array_equal(case.R, [[2.0]])


def test_paper_style_l_and_b():
    case = load_config("[model]\nl = 0.2\nb = 0.1\ng = 9.7").to_case()
    ref = paper_pendulum(l=0.2, b=0.1, g=9.7)
    assert case.system.params == pytest.approx(ref.params, rel=1e-14)


def test_link_overrides_keep_rods_consistent():
    cfg = load_config('preset = "double"\n[model]\nlinks = [{L = 0.3}, {m = 0.2, d = 0.0}]')
    g, links = links_from_params(cfg.to_case().system.params)
    assert g == 9.81
    assert links[0].L == 0.3 and links[0].a == pytest.approx(0.15) and links[0].J == pytest.approx(0.1 * 0.09 / 12)
    assert links[1].m == 0.2 and links[1].J == pytest.approx(0.2 * 0.25**2 / 12) and links[1].d == 0.0
    explicit = load_config('preset = "double"\n[model]\nlinks = [{L = 0.3, a = 0.1, J = 0.001}, {}]').to_case()
    _, links = links_from_params(explicit.system.params)
    assert (links[0].a, links[0].J) == (0.1, 0.001)


def test_model_override_shares_the_compiled_model():
    base = get_case("paper").system
    case = load_config("[model]\ng = 9.0").to_case()
    assert case.system.structure_key == base.structure_key
    assert case.system.params["g"] == 9.0


def test_start_and_end_states():
    case = load_config("[problem]\nx0 = [3.141592653589793, 0, 0.1, 0]").to_case()
    np.testing.assert_array_equal(case.problem.x0, [np.pi, 0, 0.1, 0])


# ---------------------------------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "text, match",
    [
        ("[problem]\nhorizon = 2", r"unknown key 'horizon' in \[problem\]; valid keys: T, track, track_end, u_max, n_intervals"),
        ("[lqr]\nQ = [1, 2, 3, 4]\nS = 1\nW = 2", r"unknown keys 'S', 'W' in \[lqr\]; valid keys: Q, R"),
        ("[model]\nlinks = [{L = 1, q = 2}]", r"unknown key 'q' in \[model\] links\[0\]; valid keys: L, a, m, J, d"),
        ("[plants]\nm = 1", r"unknown section \[plants\]; valid sections: model, problem, lqr, simulation, output"),
        ("seed = 3", r"unknown top-level key 'seed'; valid top-level keys: preset, links, name"),
        ('[problem]\nT = "2"', r"\[problem\] T must be a number, got \"2\""),
        ("[problem]\nn_intervals = 2.5", r"\[problem\] n_intervals must be an integer, got 2.5"),
        ("[simulation]\ndt = true", r"\[simulation\] dt must be a number, got true"),
        ('[problem]\nreference = "exact"', r"reference must be one of 'dense', 'paper'"),
        ('[lqr]\nQ = "diag"', r"\[lqr\] Q must be a list of numbers or a list of lists of numbers"),
        ("[output]\nanimation = 1", r"\[output\] animation must be true or false, got 1"),
        ("[model]\nlinks = {L = 1}", r"\[model\] links must be a list of tables"),
        ("model = 3", r"model must be a section \[model\], got 3"),
        ('preset = "quad"', r"unknown preset 'quad'; valid presets: paper, double, triple"),
        ("preset = 2", r"preset must be a string"),
        ("[problem]\nT = -1", r"\[problem\] T must be a positive number"),
        ("[model]\nlinks = [{L = -0.3}]", r"\[model\] links\[0\]\.L must be a positive number"),
        ('[output]\nformats = ["xlsx"]', r"valid formats: npz, csv, mat"),
        ("[model]\nl = 0.2\nlinks = [{L = 0.3}]", r"either links = \[...\] or the paper's l and b"),
        ("[problem\nT = 2", r"invalid TOML"),
        ("x = " + "[" * 3000 + "]" * 3000, r"the configuration: arrays or tables nested too deeply"),
        ("[lqr]\nQ = " + "[" * 30 + "]" * 30, r"nested more than 16 levels deep"),
        ('name = ".."', r"name must be a single folder name .*\(not '\.' or '\.\.'\), got '\.\.'"),
        ('name = "."', r"got '\.'$"),
        ('name = "a/b"', r"got 'a/b'$"),
        ('name = "/"', r"got '/'$"),
        ('name = ""', r"got ''$"),
        ("[tuning]\nseed = -1", r"\[tuning\] seed must be a whole number >= 0, got -1"),
        ('[tuning]\nscheduler = "tcp://:8786"', r"\[tuning\] scheduler address 'tcp://:8786': '' is not a host name"),
        ("[scenario.uncertainty]\nseed = -2", r"uncertainty.seed must be a whole number >= 0, got -2"),
        # model parameters: finite, positive where physical, of a bounded magnitude (1e308 overflowed to inf)
        ("[model]\nl = 1e308", r"^\[model\] l must be a positive number of at most 1e\+06 \(SI units\), got 1e\+308$"),
        ("[model]\ng = 1e7", r"\[model\] g must be a positive number of at most 1e\+06"),
        ("[model]\nb = -1", r"\[model\] b must be a non-negative number of at most 1e\+06 \(SI units\), got -1"),
        ("[model]\nb = inf", r"\[model\] b must be a non-negative number"),
        ("[model]\nlinks = [{L = 1e308}]", r"\[model\] links\[0\]\.L must be a positive number of at most 1e\+06"),
        ("[model]\nlinks = [{m = nan}]", r"\[model\] links\[0\]\.m must be a positive number of at most 1e\+06 \(SI units\), got nan"),
        ("[model]\nlinks = [{J = 1e300}]", r"\[model\] links\[0\]\.J must be a non-negative number of at most 1e\+06"),
        # [output] dir stays below the current folder: a file from someone else chooses no other place
        ('[output]\ndir = "../../x"', r"\[output\] dir '\.\./\.\./x' leaves the current folder through '\.\.'.*use --out on the command line"),
        ('[output]\ndir = "out/../../x"', r"leaves the current folder through '\.\.'"),
        ('[output]\ndir = "/tmp/x"', r"\[output\] dir '/tmp/x' is absolute: an experiment file writes only below the current folder"),
    ],
)
def test_parse_errors(text, match):
    with pytest.raises(ConfigError, match=match):
        load_config(text)


@pytest.mark.parametrize(
    "text, match",
    [
        ("[lqr]\nQ = [1, 2, 3]", r"\[lqr\] Q as a list is the diagonal and needs 4 entries \(phi1, dphi1, x, dx\)"),
        ("[lqr]\nQ = [[1, 0], [0, 1]]", r"\[lqr\] Q as a matrix must be 4 x 4"),
        ("[lqr]\nQ = [1, 1, 1, -1]", r"\[lqr\] Q must be positive semi-definite"),
        ("[lqr]\nR = 0", r"\[lqr\] R must be positive definite"),
        ("[model]\nlinks = [{L = 0.3}, {L = 0.3}]", r"links lists 2 links, preset 'paper' has 1"),
        ('preset = "double"\n[model]\nl = 0.2', r"l and b describe the paper's single pendulum"),
        ("[problem]\nT = 2.0005", r"\[problem\] T = 2.0005 s is not a whole number of \[simulation\] dt"),
        ("[simulation]\nt_end = 1.5", r"t_end = 1.5 s is shorter than the horizon T = 2 s"),
        ("[problem]\nx0 = [0, 0]", r"\[problem\] x0 needs 4 entries"),
        ("[problem]\ntrack = 0.5\nx0 = [3.14, 0, 0.7, 0]", r"\[problem\].*outside its bounds"),
        ("[lqr]\nQ = [[1, 0, 0, 0], [0, 1, 0]]", r"\[lqr\] Q as a matrix must be 4 x 4 \(phi1, dphi1, x, dx\); got 2 rows of lengths 4, 3"),
        ("[lqr]\nQ = [nan, 1, 1, 1]", r"^\[lqr\] Q contains NaN or Inf$"),
        # names in sections that only the apparatus reads are checked with every case
        ("[scenario]\nx0_offset = {nope = 0.1}", r"unknown state 'nope' in the initial offset; valid: phi1, dphi1, x, dx"),
        ("[plant]\nmismatch = {mass = 0.1}", r"unknown parameter 'mass' in the mismatch; valid: g, L1"),
        ('[scenario]\ndisturbances = [{state = "x", value = 1.0}]', r"a disturbance acts on a velocity state \(dphi1, dx\), got 'x'"),
    ],
)
def test_case_errors(text, match):
    cfg = load_config(text)
    with pytest.raises(ConfigError, match=match):
        cfg.to_case()


def test_file_errors_name_the_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="not found"):
        load_config("missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[problem]\nhorizon = 1\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: unknown key 'horizon'"):
        load_config(bad)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"\x00\x01\xff\xfe", r"binary\.toml is not UTF-8 text \(byte 0xff at offset 2\): TOML files are UTF-8"),
        ('name = "caf\xe9"\n'.encode("latin-1"), r"is not UTF-8 text \(byte 0xe9 at offset 11\)"),
        (("x = " + "[" * 3000 + "]" * 3000).encode(), r"binary\.toml: arrays or tables nested too deeply"),
    ],
)
def test_files_that_are_not_utf8_toml(tmp_path, data, match):
    path = tmp_path / "binary.toml"
    path.write_bytes(data)
    with pytest.raises(ConfigError, match=match):
        load_config(path)


def test_a_byte_order_mark_is_not_part_of_the_text(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + b'preset = "double"\n[problem]\nT = 2.5\n')
    cfg = load_config(path)
    assert cfg.preset == "double" and cfg.problem.T == 2.5


def test_output_dir_below_the_current_folder_is_kept():
    assert load_config('[output]\ndir = "out/./heavy"').output.dir == "out/./heavy"


def test_a_file_far_larger_than_an_experiment_file_is_not_read(tmp_path, monkeypatch):
    import swingup.io.config as config

    monkeypatch.setattr(config, "MAX_CONFIG_BYTES", 1024**2)
    path = tmp_path / "big.toml"
    path.write_bytes(b"#" * (1024**2 + 1))
    with pytest.raises(ConfigError, match=r"big\.toml: 1048577 bytes is not an experiment file \(at most 1 MiB\); check the path"):
        load_config(path)


def test_a_case_name_from_the_file_name_is_one_folder_name(tmp_path):
    path = tmp_path / "..toml"  # its stem is "."
    path.write_text('preset = "paper"\n')
    cfg = load_config(path)
    with pytest.raises(ConfigError, match=r"the case name '\.' from the file name '\.\.toml' must be a single folder name.*set name"):
        cfg.to_case()
    assert load_config('name = "a.b-c+d_1"').case_name == "a.b-c+d_1"


# ---------------------------------------------------------------------------------------------- dump
@pytest.mark.parametrize(
    "text",
    [
        "",
        'preset = "double"\nname = "d2"\n[model]\nlinks = [{L = 0.3}, {m = 0.2}]\n[output]\ndir = "x y/z"',
        '[lqr]\nQ = [[2, 1, 0, 0], [1, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\nR = 1\n[problem]\nreference = "paper"',
        "[model]\nl = 0.2\nb = 0.1\n[simulation]\nt_end = 5\n[output]\nanimation = false\nformats = ['npz']",
    ],
)
def test_to_toml_round_trip(text):
    cfg = load_config(text)
    again = load_config(cfg.to_toml(comment="a comment\non two lines"))
    assert again == cfg
    resolved = cfg.resolved()
    back = load_config(resolved.to_toml())
    assert back == resolved
    _same_case(back.to_case(), cfg.to_case())
    # resolving is idempotent
    assert back.resolved() == resolved


def test_resolved_fills_every_value():
    r = load_config("").resolved()
    assert r.problem.T == 2.0 and r.problem.track == 0.5 and r.problem.u_max == 25.0
    assert r.problem.n_intervals == 100 and r.problem.reference == "dense"
    assert r.lqr.Q == (10.0, 10.0, 50.0, 180.0) and r.lqr.R == (1.0,)
    assert r.simulation == SimulationConfig(dt=0.001, t_end=4.0)
    assert r.model.g == 9.81 and r.model.links == (LinkConfig(L=0.3, a=0.15, m=0.1, J=0.1 * 0.09 / 12, d=0.00021),)
    assert r.name == "paper"
    d = r.to_dict()
    core = {"preset", "name", "model", "problem", "lqr", "simulation", "output"}
    assert core <= set(d)
    # anything else is a section another module registered, written out with its defaults
    assert set(d) - core <= set(SECTIONS)
    assert load_config(d) == r


def test_write_toml(tmp_path):
    cfg = load_config("[problem]\nT = 3")
    path = cfg.write_toml(tmp_path / "c.toml")
    assert load_config(path) == cfg


def test_with_values_is_type_checked():
    cfg = ExperimentConfig().with_values("problem", reference="paper", T=3)
    assert cfg.problem.reference == "paper" and cfg.problem.T == 3.0
    assert cfg.with_values("problem", T=None).problem.T is None
    with pytest.raises(ConfigError, match="reference must be one of"):
        cfg.with_values("problem", reference="other")
    with pytest.raises(ConfigError, match="unknown key 'Tend'"):
        cfg.with_values("simulation", Tend=3)
    with pytest.raises(ConfigError, match="unknown section"):
        cfg.with_values("nosuchsection", n=3)


def test_sections_can_be_given_as_objects():
    cfg = ExperimentConfig(sections={"model": ModelConfig(g=9.0)})
    assert cfg.model.g == 9.0 and cfg.problem.T is None
    with pytest.raises(ConfigError, match="must be a ModelConfig"):
        ExperimentConfig(sections={"model": SimulationConfig()})


# ---------------------------------------------------------------------------------------------- extension
@dataclass(frozen=True)
class _Tuning:
    method: Literal["grid", "nelder-mead"] = "grid"
    n_trials: int = 10
    bounds: dict[str, tuple[float, float]] | None = None
    enabled: bool = True

    def __post_init__(self) -> None:
        if self.n_trials < 1:
            raise ConfigError(f"n_trials must be >= 1, got {self.n_trials}")


def test_a_new_section_is_one_registry_line(monkeypatch):
    monkeypatch.setitem(SECTIONS, "extra", _Tuning)
    cfg = load_config('[extra]\nmethod = "nelder-mead"\nbounds = {q1 = [1, 100]}\n')
    assert cfg.extra == _Tuning(method="nelder-mead", bounds={"q1": (1.0, 100.0)})
    assert load_config(cfg.to_toml()) == cfg
    assert load_config("").extra == _Tuning()
    assert cfg.resolved().extra == cfg.extra
    with pytest.raises(ConfigError, match=r"\[extra\] n_trials must be >= 1"):
        load_config("[extra]\nn_trials = 0")
    with pytest.raises(ConfigError, match=r"\[extra\] bounds\.q1 must be a list of 2 entries"):
        load_config("[extra]\nbounds = {q1 = [1]}")
    with pytest.raises(ConfigError, match=r"valid keys: method, n_trials, bounds, enabled"):
        load_config("[extra]\ntrials = 3")
    with pytest.raises(AttributeError, match="no attribute or section 'nothing'"):
        cfg.nothing  # noqa: B018


def test_register_section_checks(monkeypatch):
    monkeypatch.setattr("swingup.io.config.SECTIONS", dict(SECTIONS))
    from swingup.io import config

    assert register_section("extra")(_Tuning) is _Tuning
    assert config.SECTIONS["extra"] is _Tuning
    register_section("extra", _Tuning)  # again: no-op
    with pytest.raises(ConfigError, match="already registered"):
        register_section("extra", SimulationConfig)
    with pytest.raises(ConfigError, match="cannot register"):
        register_section("preset", _Tuning)
    with pytest.raises(ConfigError, match="needs a dataclass"):
        register_section("plain", dict)


def test_parse_section_directly():
    assert parse_section(SimulationConfig, {"dt": 1}, "simulation") == SimulationConfig(dt=1.0)
    with pytest.raises(ConfigError, match=r"\[simulation\] must be a table"):
        parse_section(SimulationConfig, [1], "simulation")  # type: ignore[arg-type]


def test_track_end_is_the_physical_track_for_every_simulation():
    cfg = load_config("[problem]\ntrack = 0.35\ntrack_end = 0.52\n")
    case = cfg.to_case()
    assert case.problem.state_bounds["x"] == (-0.35, 0.35)
    assert case.track == pytest.approx(0.52)  # the design-model runs, the apparatus and the tuning use it
    assert load_config(cfg.resolved().to_toml()).to_case().track == pytest.approx(0.52)
    assert load_config("[problem]\ntrack = 0.4\n").to_case().track == pytest.approx(0.42)  # default margin
    with pytest.raises(ConfigError, match=r"track_end = 0.3 m is inside the planned track = 0.35 m"):
        load_config("[problem]\ntrack = 0.35\ntrack_end = 0.3\n")
