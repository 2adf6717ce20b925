"""The generated C controller computes what :class:`swingup.control.TwoDofController` computes.

Tolerances: in double precision the C command agrees with the Python one to
``1e-9 * (1 + |u|)`` (in practice to a few ulps: only the summation order of ``K e`` may differ).
In single precision the tables and the arithmetic are ``float``; the command agrees to
``SINGLE_RTOL * (1 + |u_ref| + sum_j |K_ij e_j|)``, i.e. relative to the magnitude of the terms
that make up ``u`` (float rounding of each term), away from the wrap discontinuity of the angle errors
(errors within ``1e-3`` rad of an odd multiple of pi, where either side of the jump is correct).
The largest single-precision deviations (a few 1e-5) come from angle errors of hundreds of rad:
``float(pi)`` differs from pi by about 9e-8, and the wrap accumulates that once per turn.
"""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from swingup.codegen import find_c_compiler
from swingup.control import TwoDofController
from swingup.errors import CCompilerError, CCompilerNotFoundError, ConfigError, ShapeError
from swingup.io import CModule, compile_shared, write_c_controller
from swingup.io.c_controller import load_shared
from swingup.models import Link, cart_pendulum

DOUBLE_TOL = 1e-9
SINGLE_RTOL = 1e-4
STRICT = ("-Wall", "-Wextra", "-pedantic", "-Werror", "-Wdouble-promotion", "-Wshadow")


@pytest.fixture(scope="module")
def cc() -> list[str]:
    cmd = find_c_compiler()
    if cmd is None:
        pytest.skip("no C compiler (cc, gcc, clang or $CC) on this machine")
    return cmd


# ------------------------------------------------------------------------------------------ tables
def make_tables(seed: int, N: int, n_links: int, m: int, T: float = 3.0) -> dict:
    """Smooth swing-up-like tables: angles from pi (hanging) to 0 (up), LQR-sized gains."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, T, N)
    n = 2 * n_links + 2
    names: list[str] = []
    for i in range(n_links):
        names += [f"phi{i + 1}", f"dphi{i + 1}"]
    names += ["x", "dx"]
    mask = np.array([nm.startswith("phi") for nm in names])

    def waves(k: int, amp: float) -> np.ndarray:
        f = rng.uniform(0.2, 2.0, (k, 3))
        ph = rng.uniform(0, 2 * np.pi, (k, 3))
        a = rng.uniform(0.2, 1.0, (k, 3)) * amp
        return np.sum(a[None] * np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None]), axis=-1)

    blend = 0.5 * (1.0 + np.cos(np.pi * np.clip(t / (0.8 * T), 0.0, 1.0)))  # 1 -> 0
    x_ref = waves(n, 0.5)
    x_ref[:, mask] += np.pi * blend[:, None]
    x_ref[:, ~mask] *= 2.0
    u_ref = waves(m, 8.0)
    base = rng.uniform(2.0, 60.0, (m, n)) * rng.choice([-1.0, 1.0], (m, n))
    K = base[None] * (1.0 + 0.3 * np.tanh(waves(m * n, 1.0).reshape(N, m, n)))
    return {
        "t": t,
        "x_ref": x_ref,
        "u_ref": u_ref,
        "K": K,
        "angle_mask": mask,
        "state_names": names,
        "input_names": ["u"] if m == 1 else [f"u{i + 1}" for i in range(m)],
        # what the states are, as the cart-pendulum family declares them (units in the header)
        "states": cart_pendulum([Link.rod(0.3, m=0.2)] * n_links).states,
        "inputs": cart_pendulum([Link.rod(0.3, m=0.2)] * n_links).inputs if m == 1 else None,
    }


def make_queries(ctrl: TwoDofController, seed: int, n_random: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """Times on, between and outside the grid; states with small and huge (angle) errors."""
    rng = np.random.default_rng(seed)
    tg, T, dt, N = ctrl.t, ctrl.horizon, ctrl.dt, ctrl.t.size
    on_grid = np.concatenate([tg[[0, 1, 2, N // 2, N - 2, N - 1]], tg[rng.integers(0, N, 200)], np.arange(N)[::37] * dt])
    between = np.concatenate([rng.uniform(0.0, T, n_random), tg[:-1][::11] + 0.5 * dt, tg[:-1][::13] + 1e-9 * dt])
    outside = np.array([-0.0, -1e-12, -1e-3, -0.5, -1e3, T, T * (1 + 1e-15), T + 1e-9, T + 0.5, T + 100.0, 1e9,
                        np.nan, np.inf, -np.inf])
    ts = np.concatenate([on_grid, between, outside])
    n = ctrl.n_states
    special = np.array([0.0, 3.5, -3.5, 7.0, -7.0, np.pi, -np.pi, 2 * np.pi, -2 * np.pi, 3 * np.pi, 1e3, -1e3, 40.0])
    X = np.empty((ts.size, n))
    scale = np.where(ctrl.angle_mask, 0.3, 0.2)
    for k, tk in enumerate(ts):
        xr = ctrl.tables_at(tk)[0]
        d = rng.normal(0.0, 1.0, n) * scale
        if k % 3 == 0:
            d[ctrl.angle_mask] = rng.choice(special, int(ctrl.angle_mask.sum()))
        elif k % 3 == 1:
            d[ctrl.angle_mask] += rng.uniform(-12.0, 12.0, int(ctrl.angle_mask.sum()))
        X[k] = xr + d
    return ts, X


def python_commands(ctrl: TwoDofController, ts: np.ndarray, X: np.ndarray) -> np.ndarray:
    return np.array([ctrl(float(tk), xk) for tk, xk in zip(ts, X, strict=True)])


def build(tables, tmp_path: Path, cc: list[str], **kw) -> tuple[CModule, object]:
    mod = write_c_controller(tables, tmp_path / "gen", **kw)
    lib = compile_shared(mod, tmp_path / "build", extra_flags=STRICT, compiler=cc)
    return mod, load_shared(lib, mod)


CASES = [
    # (N, n_links, m, saturation)
    (2001, 1, 1, None),
    (2001, 1, 1, "both"),
    (501, 1, 2, "min"),
    (1201, 3, 2, "max"),
    (1201, 3, 2, "both"),
]


def bounds(ctrl: TwoDofController, ts, X, which: str | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Bounds that make a good share of the commands saturate."""
    if which is None:
        return None, None
    u = python_commands(ctrl, ts[::7], X[::7])
    lo, hi = np.quantile(u, 0.25, axis=0), np.quantile(u, 0.75, axis=0)
    return (lo if which in ("min", "both") else None), (hi if which in ("max", "both") else None)


@pytest.mark.parametrize("N, n_links, m, sat", CASES)
def test_double_matches_python(tmp_path: Path, cc, N: int, n_links: int, m: int, sat: str | None) -> None:
    tables = make_tables(N + 10 * n_links + m, N, n_links, m)
    base = TwoDofController(tables["t"], tables["x_ref"], tables["u_ref"], tables["K"], tables["angle_mask"])
    ts, X = make_queries(base, seed=N + m)
    lo, hi = bounds(base, ts, X, sat)
    ctrl = TwoDofController(base.t, base.x_ref, base.u_ref, base.K, base.angle_mask, lo, hi)
    mod, lib = build(tables, tmp_path, cc, u_min=lo, u_max=hi)
    assert mod.precision == "double" and (mod.n_rows, mod.n_states, mod.n_inputs) == (N, 2 * n_links + 2, m)

    u_py = python_commands(ctrl, ts, X)
    u_c = lib.step_many(ts, X)
    # the C law is rendered from the Python law's one definition: the same operations in the same order
    np.testing.assert_array_equal(u_c, u_py)
    assert np.all(np.isfinite(u_c))
    # single calls through the plain step function
    for k in range(0, ts.size, 97):
        np.testing.assert_allclose(lib(ts[k], X[k]), u_py[k], rtol=DOUBLE_TOL, atol=DOUBLE_TOL)
    if lo is not None:
        assert np.mean(np.isclose(u_c, lo, rtol=0, atol=0)) > 0.1  # saturation active at the lower bound
        assert np.all(u_c >= lo)
    if hi is not None:
        assert np.mean(u_c == hi) > 0.1
        assert np.all(u_c <= hi)


@pytest.mark.parametrize("N, n_links, m, sat", CASES[1:4])
def test_single_matches_python(tmp_path: Path, cc, N: int, n_links: int, m: int, sat: str | None) -> None:
    tables = make_tables(N + 10 * n_links + m, N, n_links, m)
    base = TwoDofController(tables["t"], tables["x_ref"], tables["u_ref"], tables["K"], tables["angle_mask"])
    ts, X = make_queries(base, seed=N + m + 1)
    lo, hi = bounds(base, ts, X, sat)
    ctrl = TwoDofController(base.t, base.x_ref, base.u_ref, base.K, base.angle_mask, lo, hi)
    mod, lib = build(tables, tmp_path, cc, precision="single", u_min=lo, u_max=hi)
    assert mod.precision == "float"

    # the C side sees float inputs: compare with Python on the same (rounded) inputs
    ts32 = ts.astype(np.float32).astype(float)
    X32 = X.astype(np.float32).astype(float)
    u_c = lib.step_many(ts32, X32)
    u_py = python_commands(ctrl, ts32, X32)
    scale = np.empty_like(u_py)
    keep = np.ones(ts.size, dtype=bool)
    for k, (tk, xk) in enumerate(zip(ts32, X32, strict=True)):
        xr, ur, Kk = ctrl.tables_at(tk)
        raw = (xk - xr)[ctrl.angle_mask]
        y = np.mod(raw - np.pi, 2 * np.pi)
        dist = np.minimum(y, 2 * np.pi - y)  # distance of raw to the nearest odd multiple of pi
        keep[k] = not np.any(dist < 1e-3)
        scale[k] = 1.0 + np.abs(ur) + np.abs(Kk) @ np.abs(ctrl.error(xk, xr))
    assert keep.mean() > 0.8
    err = np.abs(u_c - u_py)[keep]
    rel = err / scale[keep]
    assert np.all(rel <= SINGLE_RTOL), f"max scaled error {rel.max():.3g}"
    assert np.median(rel) < 1e-6


def test_tables_round_trip_and_footprint(tmp_path: Path, cc) -> None:
    tables = make_tables(7, 2001, 1, 1)
    for precision, size, dtype in (("double", 8, np.float64), ("float", 4, np.float32)):
        mod, lib = build(tables, tmp_path / precision, cc, precision=precision)
        expected = 2001 * (4 + 1 + 4) * size  # x_ref + u_ref + K (the angle flags are in the code)
        assert mod.footprint_bytes == expected == lib.footprint_bytes
        header = mod.header.read_text()
        assert f"#define SWINGUP_FOOTPRINT_BYTES {expected}" in header
        assert f"{expected:,d} bytes" in header
        src = mod.source.read_text()
        body = src.split("swingup_x_ref[SWINGUP_N_ROWS][SWINGUP_N_STATES] = {", 1)[1].split("};", 1)[0]
        vals = np.array([float(v.rstrip("f")) for v in re.findall(r"[-+0-9.eE]+f?", body)])
        np.testing.assert_array_equal(vals.astype(dtype), tables["x_ref"].astype(dtype).ravel())
        assert vals.size == 2001 * 4


def test_header_documents_interface(tmp_path: Path) -> None:
    tables = make_tables(3, 101, 2, 1)
    mod = write_c_controller(tables, tmp_path, prefix="rig1", u_min=-20.0, u_max=20.0)
    h = mod.header.read_text()
    for nm in tables["state_names"]:
        assert re.search(rf"x\[\d\]\s+{nm}\s", h)
    assert "u = u_ref(t) + K(t) * (x - x_ref(t))" in h
    assert "[rad]" in h and "[rad/s]" in h and "[m/s]" in h and "m/s^2" in h
    assert "1 kHz" in h and "rig1_step(" in h
    assert "typedef double rig1_real;" in h
    assert "#define RIG1_STATE_DPHI2 3" in h and "#define RIG1_N_ROWS 101" in h
    for path in (mod.header, mod.source):
        includes = set(re.findall(r"#include\s*[<\"]([^>\"]+)[>\"]", path.read_text()))
        assert includes <= {"math.h", "stddef.h", "stdint.h", "rig1_controller.h"}
    assert mod.header.name == "rig1_controller.h" and mod.source.name == "rig1_controller.c"


def test_input_kinds(tmp_path: Path, cc) -> None:
    """A TwoDofController (with its bounds, or open loop) and an attribute object work like a dict."""
    tables = make_tables(11, 301, 1, 1)
    rng = np.random.default_rng(0)
    ts = np.concatenate([rng.uniform(-0.2, 3.5, 400), [0.0, 3.0]])
    X = rng.normal(0.0, 2.0, (ts.size, 4))
    arrays = [tables[k] for k in ("t", "x_ref", "u_ref", "K", "angle_mask")]
    bounded = TwoDofController(*arrays, u_min=-15.0, u_max=12.0)
    open_loop = TwoDofController(*arrays, feedback=False)
    cases = [
        ("controller", bounded, bounded),
        ("open loop", open_loop, open_loop),
        ("object", SimpleNamespace(**tables), TwoDofController(*arrays)),
    ]
    for k, (label, obj, ctrl) in enumerate(cases):
        _, lib = build(obj, tmp_path / str(k), cc)
        u_c, u_py = lib.step_many(ts, X), python_commands(ctrl, ts, X)
        assert np.all(np.abs(u_c - u_py) <= DOUBLE_TOL * (1 + np.abs(u_py))), label


def test_open_loop_has_no_gain_table(tmp_path: Path) -> None:
    tables = make_tables(5, 51, 1, 1)
    ctrl = TwoDofController(tables["t"], tables["x_ref"], tables["u_ref"], tables["K"], tables["angle_mask"], feedback=False)
    mod = write_c_controller(ctrl, tmp_path)
    assert "swingup_K" not in mod.source.read_text()
    assert "feed-forward only" in mod.header.read_text()
    assert mod.footprint_bytes == 51 * 5 * 8


# ------------------------------------------------------------------------------------------ errors
def test_bad_precision_lists_valid_names(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"unknown precision 'half'; valid names: double, float, single"):
        write_c_controller(make_tables(1, 11, 1, 1), tmp_path, precision="half")


def test_wrong_shapes_raise(tmp_path: Path) -> None:
    tables = make_tables(1, 11, 1, 1)
    with pytest.raises(ShapeError, match=r"K must have shape \(11, 1, 4\), got \(11, 1, 3\)"):
        write_c_controller({**tables, "K": tables["K"][:, :, :3]}, tmp_path)
    with pytest.raises(ShapeError, match=r"x_ref must have shape \(11, n\)"):
        write_c_controller({**tables, "x_ref": tables["x_ref"][:5]}, tmp_path)
    with pytest.raises(ShapeError, match="uniform"):
        write_c_controller({**tables, "t": tables["t"] ** 2}, tmp_path)
    with pytest.raises(ShapeError, match="3 state names for 4 states"):
        write_c_controller({**tables, "state_names": ["a", "b", "c"]}, tmp_path)
    with pytest.raises(ShapeError, match="lack K"):
        write_c_controller({k: v for k, v in tables.items() if k != "K"}, tmp_path)
    with pytest.raises(ShapeError, match=r"u_min must have shape \(1,\)"):
        write_c_controller(tables, tmp_path, u_min=[1.0, 2.0])
    assert not list(tmp_path.iterdir())  # nothing written on error


def test_bad_config_raises(tmp_path: Path) -> None:
    tables = make_tables(1, 11, 1, 1)
    with pytest.raises(ConfigError, match="C identifier"):
        write_c_controller(tables, tmp_path, prefix="2bad-name")
    with pytest.raises(ConfigError, match=r"prefix must be a C identifier .*, got 'pend\\n'"):
        write_c_controller(tables, tmp_path, prefix="pend\n")  # '$' of a regex matches before a final newline
    with pytest.raises(ConfigError, match="u_min must not exceed u_max"):
        write_c_controller(tables, tmp_path, u_min=1.0, u_max=-1.0)


def test_missing_compiler_is_reported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    mod = write_c_controller(make_tables(1, 11, 1, 1), tmp_path)
    with pytest.raises(CCompilerNotFoundError, match="could not run the C compiler"):
        compile_shared(mod, tmp_path, compiler=[str(tmp_path / "no-such-cc")])
    monkeypatch.setattr("swingup.io.c_controller.find_c_compiler", lambda: None)
    with pytest.raises(CCompilerNotFoundError, match="no C compiler found"):
        compile_shared(mod, tmp_path)


def test_a_compiler_that_writes_nothing_leaves_no_library_and_no_temporary(tmp_path: Path) -> None:
    mod = write_c_controller(make_tables(1, 11, 1, 1), tmp_path)
    before = {p.name for p in tmp_path.iterdir()}
    with pytest.raises(CCompilerError, match="reported success but wrote no library"):
        compile_shared(mod, tmp_path, compiler=["/bin/true"])
    after = {p.name for p in tmp_path.iterdir()}
    assert after - before == {f"{mod.prefix}_driver.c"}  # no library, no temporary file


# ------------------------------------------------------------------ a real design, a recorded run
@pytest.mark.parametrize("case", ["paper", "double"])
def test_recorded_closed_loop_run_through_design_npz(tmp_path: Path, cc, case: str) -> None:
    """The path a user takes: design -> design.npz -> C module; fed the states of a recorded run.

    The recorded run is the project's closed-loop simulation (its commands come from the compiled
    simulator), so this checks the C step against both the Python controller and the simulator.
    """
    from swingup.io import load_design, write_design
    from swingup.pipeline import design

    d = design(case)
    run = d.simulate()
    paths = write_design(d, tmp_path / "design", formats=("npz",))
    tables = load_design(paths["npz"])
    mod = write_c_controller(tables, tmp_path / "c", precision="double", prefix="rig")
    lib = load_shared(compile_shared(mod, tmp_path / "build", compiler=cc), mod)
    py = tables.controller()
    u_c = lib.step_many(run.t, run.x)
    u_py = np.array([py(t, x) for t, x in zip(run.t, run.x, strict=True)])
    scale = 1.0 + np.abs(u_py)
    assert np.max(np.abs(u_c - u_py) / scale) <= DOUBLE_TOL
    # the simulator applied exactly these commands (same law, same tables)
    assert np.max(np.abs(u_c - run.u) / scale) <= DOUBLE_TOL
    # and the run passes the horizon, so the hold after T is exercised
    assert run.t[-1] > d.gains.horizon + 1.0
