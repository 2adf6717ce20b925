"""Tables from dataclasses (swingup.io.schema) and the explicit section registry of experiment files."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pytest

from swingup.errors import ConfigError
from swingup.io import BUILTIN_SECTIONS, config, load_config, register_section, schema_of, transcription_schema
from swingup.io.config import SECTIONS

SRC = Path(__file__).resolve().parents[1] / "src"


@dataclass(frozen=True)
class ToyDrive:
    """A first-order lag on the acceleration (a member of a registry, say).

    Parameters
    ----------
    tau : float
        Time constant of the lag (s).
    gain : float
        Static gain.
    mode : {"lag", "delay"}
        What the drive does.
    low, high : float, optional
        Limits of the command.
    """

    tau: float = 0.02
    gain: float = 1.0
    mode: Literal["lag", "delay"] = "lag"
    low: float | None = None
    high: float | None = None

    def __post_init__(self) -> None:
        if self.tau <= 0:
            raise ConfigError(f"tau must be positive, got {self.tau}")


@dataclass(frozen=True)
class NeedsMass:
    mass: float
    name: str = "cart"


@dataclass(frozen=True)
class WithArray:
    """A dataclass written for Python."""

    steps: int = 3
    table: np.ndarray | None = None


# ---------------------------------------------------------------------------------------------- schema
def test_the_schema_is_read_off_the_dataclass():
    s = schema_of(ToyDrive)
    assert s.names == ("tau", "gain", "mode", "low", "high")
    assert [k.default for k in s.keys] == [0.02, 1.0, "lag", None, None]
    assert s.key("tau").type is float and s.key("mode").type == Literal["lag", "delay"]
    assert s.key("tau").doc == "Time constant of the lag (s)."
    assert s.key("low").doc == s.key("high").doc == "Limits of the command."  # one entry for two names
    assert s.doc == "A first-order lag on the acceleration (a member of a registry, say)."
    text = s.describe().splitlines()
    assert text[1] == "  tau: a number (default 0.02); Time constant of the lag (s)."
    assert text[3] == "  mode: one of 'lag', 'delay' (default \"lag\"); What the drive does."
    with pytest.raises(ConfigError, match=r"ToyDrive has no key 'rate'; valid keys: tau, gain, mode, low, high"):
        s.key("rate")


def test_a_table_is_parsed_and_checked_against_the_fields():
    s = schema_of(ToyDrive)
    assert s.parse({"tau": 1, "mode": "delay"}, "[plant] drive") == ToyDrive(tau=1.0, mode="delay")
    assert s.parse({}, "[plant] drive") == ToyDrive()
    meant = r"^unknown key 'gian' in \[plant\] drive; valid keys: tau, gain, mode, low, high; did you mean 'gain' \(static gain\)\?$"
    with pytest.raises(ConfigError, match=meant):
        s.parse({"gian": 2.0}, "[plant] drive")
    with pytest.raises(ConfigError, match=r"^unknown keys 'a', 'b' in \[plant\] drive; valid keys: tau, gain, mode, low, high$"):
        s.parse({"a": 1, "b": 2}, "[plant] drive")
    with pytest.raises(ConfigError, match=r"^\[plant\] drive\.mode must be one of 'lag', 'delay', got \"fast\"$"):
        s.parse({"mode": "fast"}, "[plant] drive")
    with pytest.raises(ConfigError, match=r"^\[plant\] drive\.tau must be positive, got -1.0$"):
        s.parse({"tau": -1}, "[plant] drive")
    assert s.replace(ToyDrive(gain=3.0), {"tau": 0.5}, "[x]") == ToyDrive(tau=0.5, gain=3.0)
    assert s.to_dict(ToyDrive(gain=3.0)) == {"tau": 0.02, "gain": 3.0, "mode": "lag"}
    assert s.to_dict(ToyDrive(gain=3.0), changed_only=True) == {"gain": 3.0}


def test_a_required_field_must_be_given():
    s = schema_of(NeedsMass)
    assert s.key("mass").required and not s.key("name").required
    assert s.parse({"mass": 2}, "[cart]") == NeedsMass(2.0)
    with pytest.raises(ConfigError, match=r"^\[cart\] needs the key mass$"):
        s.parse({"name": "x"}, "[cart]")


def test_fields_toml_cannot_express():
    with pytest.raises(ConfigError, match=r"WithArray\.table: the type .*ndarray.* cannot be read from TOML"):
        schema_of(WithArray)
    s = schema_of(WithArray, toml_only=True)  # a dataclass written for Python: those fields keep their defaults
    assert s.names == ("steps",) and s.hidden == ("table",)
    with pytest.raises(ConfigError, match=r"^\[w\]: 'table' cannot be given in a TOML file; valid keys: steps$"):
        s.parse({"table": [1, 2]}, "[w]")
    s = schema_of(ToyDrive, exclude=("gain",))
    assert s.names == ("tau", "mode", "low", "high") and s.excluded == ("gain",)
    with pytest.raises(ConfigError, match=r"^\[x\]: 'gain' is set elsewhere, not here; valid keys: tau, mode, low, high$"):
        s.parse({"gain": 2.0}, "[x]")


# ---------------------------------------------------------------------------------------------- registry
def test_the_sections_are_the_one_list():
    assert list(SECTIONS) == [name for name, _ in BUILTIN_SECTIONS]
    assert [n for n, _ in BUILTIN_SECTIONS][:5] == ["model", "problem", "lqr", "simulation", "output"]


def test_importing_modules_registers_no_section():
    """Every module of the package imported: the registry still holds the built-in list only."""
    code = (
        "import importlib, pkgutil, swingup\n"
        "for m in pkgutil.walk_packages(swingup.__path__, 'swingup.'):\n"
        "    if m.name != 'swingup.simulation.backends.mujoco':\n"
        "        importlib.import_module(m.name)\n"
        "from swingup.io.config import SECTIONS, BUILTIN_SECTIONS\n"
        "assert list(SECTIONS) == [n for n, _ in BUILTIN_SECTIONS], list(SECTIONS)\n"
    )
    env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin", "SWINGUP_NO_COMPILE": "1"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_a_section_registered_in_a_test(monkeypatch):
    monkeypatch.setattr(config, "SECTIONS", dict(SECTIONS))
    register_section("drive", ToyDrive)
    cfg = load_config('[drive]\ntau = 0.05\nmode = "delay"\n')
    assert cfg.drive == ToyDrive(tau=0.05, mode="delay")
    assert load_config(cfg.to_toml()) == cfg
    assert load_config("").drive == ToyDrive()
    with pytest.raises(ConfigError, match=r"unknown key 'tua' in \[drive\]; valid keys: tau, gain, mode, low, high; did you mean 'tau'"):
        load_config("[drive]\ntua = 1\n")
    with pytest.raises(ConfigError, match=r"unknown section \[drives\]; valid sections: model, problem, .*, scenario, drive$"):
        load_config("[drives]\ntau = 1\n")


def test_register_section_refuses_what_toml_cannot_hold(monkeypatch):
    monkeypatch.setattr(config, "SECTIONS", dict(SECTIONS))

    @dataclass
    class Loose:
        n: int = 1

    with pytest.raises(ConfigError, match=r"section \[loose\] needs a frozen dataclass"):
        register_section("loose", Loose)
    with pytest.raises(ConfigError, match=r"WithArray\.table: the type"):
        register_section("arrays", WithArray)
    assert "loose" not in config.SECTIONS and "arrays" not in config.SECTIONS


# ---------------------------------------------------------------------------------------------- [problem] transcription_options
def test_transcription_options_come_from_the_options_dataclass():
    s = transcription_schema("hermite_simpson")
    assert s.names == ("tol", "constr_viol_tol", "max_iter", "scaling", "path_bounds", "warm_start")
    assert {"mesh", "initial_guess"} <= set(s.hidden) and s.excluded == ("n_intervals",)
    cfg = load_config("[problem]\ntranscription_options = {max_iter = 400, scaling = false}\n")
    case = cfg.to_case()
    assert (case.collocation.max_iter, case.collocation.scaling, case.collocation.tol) == (400, False, 1e-10)
    assert case.collocation.n_intervals == 100  # the preset's mesh is kept
    resolved = cfg.resolved()
    assert resolved.problem.transcription_options == {"max_iter": 400, "scaling": False}
    again = load_config(resolved.to_toml()).to_case()
    assert (again.collocation.max_iter, again.collocation.scaling) == (400, False)
    # the presets' options are the defaults: nothing is written
    assert load_config("").resolved().problem.transcription_options is None


@pytest.mark.parametrize(
    ("table", "match"),
    [
        ("{tolerance = 1e-8}", r"unknown key 'tolerance' in \[problem\] transcription_options; valid keys: tol, constr_viol_tol, max_iter, scaling"),
        ("{max_iters = 3}", r"did you mean 'max_iter' \(IPOPT iteration limit\)\?$"),
        ("{mesh = [0, 1, 2]}", r"\[problem\] transcription_options: 'mesh' cannot be given in a TOML file; valid keys: tol,"),
        ("{tol = \"small\"}", r"\[problem\] transcription_options\.tol must be a number, got \"small\""),
        ("{tol = -1}", r"\[problem\] transcription_options: tol and constr_viol_tol must be positive"),
        ("{n_intervals = 50}", r"\[problem\] transcription_options: the mesh is \[problem\] n_intervals; give n_intervals there"),
    ],
)
def test_transcription_options_errors(table, match):
    cfg = load_config(f"[problem]\ntranscription_options = {table}\n")
    with pytest.raises(ConfigError, match=match):
        cfg.to_case()


MAIN_FILE = """# written by swingup 0.1.0 (before the sections came from one list)
preset = "paper"
name = "paper"

[model]
g = 9.81
links = [
    {L = 0.3, a = 0.15, m = 0.1, J = 0.0007499999999999999, d = 0.00021},
]

[problem]
T = 2.0
track = 0.5
track_end = 0.52
u_max = 25.0
n_intervals = 100
reference = "dense"
paper_sample_dt = 0.01
x0 = [3.141592653589793, 0.0, 0.0, 0.0]
xT = [0.0, 0.0, 0.0, 0.0]

[lqr]
Q = [10.0, 10.0, 50.0, 180.0]
R = [1.0]

[simulation]
dt = 0.001
t_end = 4.0

[output]
animation = true
formats = ["npz", "csv", "mat"]

[tuning]
variants = ["all", "fixed-R"]
method = "multistart"
seed = 0
lower = 0.01
upper = 10.0
maxiter = 30
popsize = 10
n_trial = 256
n_local = 4
local_maxfev = 300
require_success = true
reference = "paper"
feedback_only = true
scenarios = "nominal"

[plant]
tau = 0.02

[sensors]
velocity = "kalman"
"""


def test_a_file_written_by_the_previous_release_loads():
    cfg = load_config(MAIN_FILE)
    assert cfg.resolved() == load_config('[plant]\ntau = 0.02\n[sensors]\nvelocity = "kalman"\n').resolved()
    assert cfg.plant.tau == 0.02 and cfg.sensors.velocity == "kalman" and cfg.tuning.n_trial == 256
    case = cfg.to_case()
    assert case.collocation.n_intervals == 100 and case.collocation.max_iter == 1000
    assert load_config(cfg.resolved().to_toml()) == cfg.resolved()


def test_a_field_read_under_another_key():
    import dataclasses

    from swingup.io.schema import section_to_dict

    @dataclasses.dataclass(frozen=True)
    class Source:
        from_file: str | None = dataclasses.field(default=None, metadata={"key": "from"})
        n: int = 1

    s = schema_of(Source)
    assert s.names == ("from", "n")
    obj = s.parse({"from": "a.toml"}, "[t]")
    assert obj.from_file == "a.toml"
    assert s.to_dict(obj) == {"from": "a.toml", "n": 1} and section_to_dict(obj) == {"from": "a.toml", "n": 1}
    assert s.replace(obj, {"from": "b.toml"}, "[t]").from_file == "b.toml"
    with pytest.raises(ConfigError, match="unknown key 'from_file' in \\[t\\]; valid keys: from, n"):
        s.parse({"from_file": "a.toml"}, "[t]")
