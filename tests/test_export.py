"""Design tables: NPZ/CSV/MAT files written and read back equal to the design, and the gain sign."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.io import loadmat

from swingup.control import TwoDofController
from swingup.errors import ConfigError, DesignFileError, ShapeError
from swingup.io import DesignTables, load_design, write_c_controller, write_design
from swingup.io.tables import FORMATS, NPZ_KEYS, angle_mask_from, design_tables


@pytest.fixture(scope="module")
def written(paper, tmp_path_factory):
    out = tmp_path_factory.mktemp("design")
    return write_design(paper, out)


def _expected(d):
    g = d.gains
    return {"t": g.t, "x_ref": g.x_ref, "u_ref": g.u_ref, "K": g.K, "S": g.S, "Q": g.Q, "R": g.R}


def test_write_design_returns_all_formats(written):
    assert set(written) == set(FORMATS)
    for fmt, path in written.items():
        assert path.name == f"design.{fmt}" and path.is_file()


def test_npz_has_exactly_the_keys_and_shapes(paper, written):
    with np.load(written["npz"], allow_pickle=False) as z:
        assert set(z.files) == set(NPZ_KEYS)
        N, n, m = paper.gains.t.size, 4, 1
        assert z["t"].shape == (N,)
        assert z["x_ref"].shape == (N, n)
        assert z["u_ref"].shape == (N, m)
        assert z["K"].shape == (N, m, n)
        assert z["S"].shape == (n, n) and z["Q"].shape == (n, n) and z["R"].shape == (m, m)
        assert z["state_names"].tolist() == ["phi1", "dphi1", "x", "dx"]
        assert z["input_names"].tolist() == ["u"]
        params = json.loads(str(z["params"]))
        for key, arr in _expected(paper).items():
            np.testing.assert_array_equal(z[key], arr)
    meaning = {"states": params.pop("states"), "inputs": params.pop("inputs")}
    assert params.pop("bounds") == {"u_min": [-25.0], "u_max": [25.0], "track": 0.52}  # the case's input bound and track
    assert params.pop("plant") == {"name": paper.system.name, "family": "cart_pendulum"}  # rebuilt from the parameters
    assert params.pop("run") == {"t_end": 4.0}
    assert params == json.loads(paper.system.params_json())
    assert set(params) == {"g", "links"} and set(params["links"][0]) == {"L", "a", "m", "J", "d"}
    assert [(d["name"], d["kind"], d["unit"], d["rate_of"]) for d in meaning["states"]] == [
        ("phi1", "angle", "rad", None), ("dphi1", "rate", "rad/s", "phi1"), ("x", "position", "m", None), ("dx", "rate", "m/s", "x")]
    assert meaning["inputs"] == [{"name": "u", "unit": "m/s^2", "label": "cart acceleration", "symbol": "u", "accelerates": "dx"}]
    assert params["links"][0]["L"] == pytest.approx(0.3) and params["links"][0]["a"] == pytest.approx(0.15)


def test_grid_is_1ms_from_0_to_T(written):
    t = load_design(written["npz"]).t
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.0, abs=1e-15)
    np.testing.assert_allclose(np.diff(t), 1e-3, rtol=1e-9)


@pytest.mark.parametrize("fmt", ["npz", "mat"])
def test_load_design_round_trip(paper, written, fmt):
    tables = load_design(written[fmt])
    for key, arr in _expected(paper).items():
        np.testing.assert_array_equal(getattr(tables, key), arr, err_msg=f"{fmt}: {key}")
    assert tables.state_names == ("phi1", "dphi1", "x", "dx")
    assert tables.input_names == ("u",)
    assert {k: v for k, v in tables.params_dict.items() if k not in ("states", "inputs", "bounds", "plant", "run")} == json.loads(paper.system.params_json())
    assert tables.states == paper.system.states and tables.inputs == paper.system.inputs
    np.testing.assert_array_equal(tables.angle_mask, paper.system.angle_mask)


def test_csv_header_and_values(paper, written):
    with open(written["csv"], newline="", encoding="utf-8") as fh:
        header = next(csv.reader(fh))
    states = ["phi1", "dphi1", "x", "dx"]
    assert header == ["t", *states, "u", *[f"K_u_{s}" for s in states]]
    data = np.loadtxt(written["csv"], delimiter=",", skiprows=1)
    g = paper.gains
    N = g.t.size
    assert data.shape == (N, 1 + 4 + 1 + 4)
    np.testing.assert_array_equal(data[:, 0], g.t)
    np.testing.assert_array_equal(data[:, 1:5], g.x_ref)
    np.testing.assert_array_equal(data[:, 5:6], g.u_ref)
    np.testing.assert_array_equal(data[:, 6:].reshape(N, 1, 4), g.K)


def test_mat_file_holds_the_same_keys_for_matlab(paper, written):
    raw = loadmat(str(written["mat"]))
    assert {k for k in raw if not k.startswith("__")} == set(NPZ_KEYS)
    assert raw["t"].shape == (paper.gains.t.size, 1)  # a column for Simulink From Workspace
    np.testing.assert_array_equal(raw["K"], paper.gains.K)
    assert [str(np.ravel(c)[0]) for c in np.ravel(raw["state_names"])] == ["phi1", "dphi1", "x", "dx"]


def test_gain_sign_from_loaded_tables_matches_two_dof_controller(paper, written):
    """u = u_ref + K (x - x_ref) recomputed from the file equals the controller of the design."""
    with np.load(written["npz"]) as z:
        t, x_ref, u_ref, K = z["t"], z["x_ref"], z["u_ref"], z["K"]
    ctrl = paper.controller()
    loaded = load_design(written["npz"]).controller()
    rng = np.random.default_rng(0)
    for i in rng.integers(0, t.size, 25):
        x = x_ref[i] + rng.normal(scale=0.2, size=4)
        e = x - x_ref[i]
        e[0] = np.pi - np.mod(np.pi - e[0], 2 * np.pi)
        u_manual = u_ref[i] + K[i] @ e
        np.testing.assert_allclose(ctrl(t[i], x), u_manual, rtol=1e-13, atol=1e-12)
        np.testing.assert_array_equal(loaded(t[i], x), ctrl(t[i], x))
    # a stabilising gain: pushing phi1 positive (leaning toward -x) accelerates the cart toward -x
    assert K[-1, 0, 0] < 0
    # between grid points and after the horizon the loaded controller equals the design's
    for tq in (0.0105, 1.2345, 2.0, 3.5):
        x = rng.normal(size=4)
        np.testing.assert_array_equal(loaded(tq, x), ctrl(tq, x))


def test_design_tables_feed_the_c_generator(written, tmp_path):
    tables = load_design(written["npz"])
    mod = write_c_controller(tables, tmp_path, prefix="pend")
    assert mod.header.name == "pend_controller.h" and mod.source.is_file()
    N = tables.t.size
    assert mod.footprint_bytes == 8 * (N * 4 + N * 1 + N * 4)  # the tables in doubles (the angle flags are in the code)
    header = mod.header.read_text()
    assert f"#define PEND_N_ROWS {N}" in header and "#define PEND_N_STATES 4" in header


def test_controller_method_options(written):
    tables = load_design(written["npz"])
    ff = tables.controller(feedback=False)
    x = np.ones(4)
    np.testing.assert_array_equal(ff(0.5, x), tables.controller().tables_at(0.5)[1])
    sat = tables.controller(u_min=[-1.0], u_max=[1.0])
    assert -1.0 <= float(sat(0.3, 10 * x)[0]) <= 1.0
    assert isinstance(sat, TwoDofController)


# ---------------------------------------------------------------------------------------------- angles
def test_files_of_format_1_keep_their_angle_rule():
    """A file written before the states were recorded: angles by its "angle_states" list, else by
    that format's name rule; every other state is of kind "other"."""
    names = ["phi1", "dphi1", "theta", "dtheta", "Theta2", "x", "dx", "alpha"]
    assert angle_mask_from(names).tolist() == [True, False, True, False, True, False, False, False]
    assert angle_mask_from(["phi", "q"], {"angle_states": ["q"]}).tolist() == [False, True]
    with pytest.raises(ConfigError, match="unknown states"):
        angle_mask_from(["a", "b"], {"angle_states": ["c"]})
    with pytest.raises(ConfigError, match="list of state names"):
        angle_mask_from(["a", "b"], {"angle_states": "a"})


def test_the_meaning_of_every_state_survives_the_round_trip(tmp_path):
    """A plant whose names say nothing: the file records kinds, units, labels and rates."""
    import casadi as ca

    from swingup.models import System

    plant = System.from_callable(
        lambda x, u, p: ca.vertcat(x[1], -p["k"] * ca.sin(x[0]) + u[0]),
        states=["q", "w"], inputs=["tau"], params={"k": 2.0}, angles=["q"], units={"tau": "N m"}, labels={"q": "arm"},
    )
    N = 11
    gains = SimpleNamespace(
        t=np.linspace(0.0, 0.01, N), x_ref=np.zeros((N, 2)), u_ref=np.zeros((N, 1)), K=-np.ones((N, 1, 2)),
        S=np.eye(2), Q=np.eye(2), R=np.eye(1), state_names=plant.state_names, input_names=plant.input_names,
        angle_mask=plant.angle_mask,
    )
    tables = design_tables(SimpleNamespace(gains=gains, system=plant))  # type: ignore[arg-type]
    back = load_design(tables.write(tmp_path, formats=["npz"])["npz"])
    assert back.states == plant.states and back.inputs == plant.inputs
    assert back.states[1].rate_of == "q" and back.states[1].unit == "rad/s" and back.states[0].label == "arm"
    assert back.angle_mask.tolist() == [True, False]
    assert back.params_dict["k"] == 2.0
    with pytest.raises(ConfigError, match='both "states" and "angle_states"'):
        DesignTables(**{**{k: getattr(back, k) for k in ("t", "x_ref", "u_ref", "K", "S", "Q", "R", "state_names", "input_names")},
                        "params": json.dumps({**back.params_dict, "angle_states": ["q"]})})
    bad = {**back.params_dict, "states": [{**back.params_dict["states"][0], "kind": "spin"}, back.params_dict["states"][1]]}
    with pytest.raises(ConfigError, match="unknown kind 'spin'"):
        DesignTables(**{**{k: getattr(back, k) for k in ("t", "x_ref", "u_ref", "K", "S", "Q", "R", "state_names", "input_names")},
                        "params": json.dumps(bad)})


# ---------------------------------------------------------------------------------------------- errors
def _arrays(written):
    with np.load(written["npz"]) as z:
        return {k: z[k] for k in z.files}


def test_the_bounds_are_written_and_used_by_realtime_and_export(paper, written, tmp_path, capsys):
    """A design file carries the case's input bounds and track: `realtime` clips to them and stops at
    the track's end, `export --c` saturates to them, by default (flags override; `none` switches off)."""
    from swingup.cli import main
    from swingup.cli.realtime import resolve_design
    from swingup.io.tables import DesignBounds

    for fmt in ("npz", "mat"):
        assert load_design(written[fmt]).bounds == DesignBounds((-25.0,), (25.0,), paper.case.track)
    rd = resolve_design(str(written["npz"]))
    assert rd.u_max == (25.0,) and rd.track == pytest.approx(0.52)
    header = tmp_path / "c" / "swingup_controller.h"
    assert main(["export", str(written["npz"]), "--c", str(tmp_path / "c")]) == 0
    assert "saturation: u in [-25; 25] (the design's bounds)" in capsys.readouterr().out
    assert "u is clipped to u_min = [-25.0], u_max = [25.0]" in header.read_text()
    assert main(["export", str(written["npz"]), "--c", str(tmp_path / "c"), "--u-max", "10"]) == 0
    assert "saturation: |u| <= 10 (--u-max)" in capsys.readouterr().out
    assert "u is clipped to u_min = [-10.0], u_max = [10.0]" in header.read_text()
    assert main(["export", str(written["npz"]), "--c", str(tmp_path / "c"), "--u-max", "none"]) == 0
    assert "saturation: none (--u-max none)" in capsys.readouterr().out
    assert "clipped" not in header.read_text() and "SWINGUP_HAS_U_MIN 0" in header.read_text()
    assert main(["export", str(written["npz"]), "--c", str(tmp_path / "c"), "--u-max", "-1"]) == 2
    assert "--u-max must be a finite number > 0, got -1.0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["export", str(written["npz"]), "--c", str(tmp_path / "c"), "--u-max", "lots"])
    assert "'lots' is not a number (or 'none' for no bound)" in capsys.readouterr().err


def _with_params(written, path, change):
    with np.load(written["npz"], allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    params = json.loads(str(members["params"]))
    change(params)
    np.savez(path, **{**members, "params": np.array(json.dumps(params))})
    return path


def test_the_rig_checks_the_chain_before_building_its_model(written, tmp_path, monkeypatch):
    """params of 2000 links for the tables of one were built into a model first (minutes); the links
    must give exactly the file's states, and the kinds it records, before anything is built."""
    import swingup.models as models
    from swingup.cli.realtime import resolve_design

    def many(p):
        p["links"] = p["links"] * 2000

    def kinds(p):
        p["states"][2]["kind"] = "other"

    built = []
    real = models.cart_pendulum
    monkeypatch.setattr(models, "cart_pendulum", lambda *a, **k: built.append(a) or real(*a, **k))
    with pytest.raises(ConfigError, match=r"its params describe 2000 links, whose cart pendulum has the 4002 states .* the tables have the 4 states"):
        resolve_design(str(_with_params(written, tmp_path / "many.npz", many)))
    with pytest.raises(ConfigError, match=r"its params record x as a state of kind 'other' \(rate of None\); in the cart pendulum it is of kind 'position'"):
        resolve_design(str(_with_params(written, tmp_path / "kinds.npz", kinds)))
    assert built == []
    assert resolve_design(str(written["npz"])).system.state_names == ("phi1", "dphi1", "x", "dx") and len(built) == 1


def test_missing_key_is_reported(written, tmp_path):
    data = _arrays(written)
    del data["S"]
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(DesignFileError, match=r"lacks S.*exactly: t, x_ref"):
        load_design(tmp_path / "bad.npz")


def test_unknown_key_is_reported(written, tmp_path):
    data = _arrays(written)
    data["P"] = np.zeros(3)
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(DesignFileError, match="unknown keys P"):
        load_design(tmp_path / "bad.npz")


def test_wrong_shape_is_reported(written, tmp_path):
    data = _arrays(written)
    data["K"] = data["K"][:, :, :3]
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(DesignFileError, match=r"K must have shape \(2001, 1, 4\).*declares \(2001, 1, 3\)"):
        load_design(tmp_path / "bad.npz")


def test_bad_params_json_is_reported(written, tmp_path):
    data = _arrays(written)
    data["params"] = np.array("{not json")
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(DesignFileError, match="not valid JSON"):
        load_design(tmp_path / "bad.npz")


def test_names_must_be_strings(written, tmp_path):
    data = _arrays(written)
    data["state_names"] = np.arange(4)
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(DesignFileError, match=r"state_names must be unicode text, got dtype int64"):
        load_design(tmp_path / "bad.npz")


def test_unsupported_extension_and_missing_file(written, tmp_path):
    with pytest.raises(ConfigError, match=r"valid extensions are \.npz, \.mat"):
        load_design(written["csv"])
    with pytest.raises(ConfigError, match="not found"):
        load_design(tmp_path / "nothing.npz")


def test_unknown_format(paper, tmp_path):
    with pytest.raises(ConfigError, match="valid formats: npz, csv, mat"):
        write_design(paper, tmp_path, formats=("npz", "xlsx"))
    assert not (tmp_path / "design.npz").exists()


def test_tables_validate_shapes_directly():
    N = 5
    good = dict(
        t=np.linspace(0, 1, N),
        x_ref=np.zeros((N, 2)),
        u_ref=np.zeros((N, 1)),
        K=np.zeros((N, 1, 2)),
        S=np.eye(2),
        Q=np.eye(2),
        R=np.eye(1),
        state_names=("phi", "dphi"),
        input_names=("u",),
        params="{}",
    )
    assert DesignTables(**good).angle_mask.tolist() == [True, False]
    with pytest.raises(ShapeError, match=r"R must have shape \(1, 1\)"):
        DesignTables(**{**good, "R": np.eye(2)})
    with pytest.raises(ShapeError, match="NaN"):
        DesignTables(**{**good, "x_ref": np.full((N, 2), np.nan)})
    with pytest.raises(ConfigError, match="JSON object"):
        DesignTables(**{**good, "params": "[1, 2]"})


def test_only_selected_formats_are_written(paper, tmp_path):
    files = write_design(paper, tmp_path, formats=["csv"])
    assert list(files) == ["csv"]
    assert sorted(p.name for p in Path(tmp_path).iterdir()) == ["design.csv"]
