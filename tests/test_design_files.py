"""Design files are data, never code: what load_design, load_design_csv and the generators refuse.

The files here are small synthetic designs (11 grid points), so that every test runs in well under a
second; the round trip of a real design is in test_export.py.
"""

from __future__ import annotations

import io
import json
import shutil
import struct
import subprocess
import tempfile
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.io import savemat

from swingup._util.checks import uniform_step
from swingup.codegen import find_c_compiler
from swingup.errors import ConfigError, DesignFileError, ResourceLimitError, ShapeError, SwingupError
from swingup.io import DesignTables, load_design, load_design_csv, write_c_controller
from swingup.io.tables import DEFAULT_MAX_DESIGN_BYTES

N = 11
STATES = ("phi1", "dphi1", "x", "dx")
PARAMS = {"g": 9.81, "links": [{"L": 0.3, "a": 0.15, "m": 0.2, "J": 0.0015, "d": 0.0005}]}
# A backslash before a carriage return splices lines in GCC: "*\<CR>/" closes the comment and
# "/\<CR>*" opens a new one, so the code in between is compiled.
SPLICED = "phi1 *\\\r/ int evil(void) { return 42; } /\\\r*"


OBJECT = ("init", "set_limits", "step", "size")
"""The functions of the C module's controller object (after the prefix and ``_controller_``)."""


def tables(**changes) -> DesignTables:
    rng = np.random.default_rng(0)
    base = dict(
        t=np.linspace(0.0, 0.01, N),
        x_ref=rng.normal(size=(N, 4)),
        u_ref=rng.normal(size=(N, 1)),
        K=rng.normal(size=(N, 1, 4)),
        S=np.eye(4),
        Q=np.diag([10.0, 1.0, 50.0, 1.0]),
        R=np.eye(1),
        state_names=STATES,
        input_names=("u",),
        params=json.dumps(PARAMS),
    )
    base.update(changes)
    return DesignTables(**base)


def arrays(**changes) -> dict[str, np.ndarray]:
    """The NPZ members of a valid design, some replaced (without the checks of DesignTables)."""
    out = tables().arrays()
    out.update(changes)
    return out


def npz(path: Path, members: dict[str, np.ndarray]) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, **members)
    return path


def one_line_refusal(exc: BaseException) -> str:
    text = str(exc)
    assert "\n" not in text and "\r" not in text
    assert "allow_pickle" not in text and "pickle.load" not in text
    return text


@pytest.fixture(scope="module")
def cc() -> list[str]:
    cmd = find_c_compiler()
    if cmd is None or shutil.which("nm") is None:
        pytest.skip("no C compiler or no nm on this machine")
    return cmd


def exported_symbols(cc: list[str], source: Path) -> set[str]:
    """Compile the module strictly and list the symbols its object file defines."""
    obj = source.with_suffix(".o")
    strict = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror"]
    proc = subprocess.run([*cc, *strict, "-c", str(source), "-o", str(obj)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = subprocess.run(["nm", "-g", "--defined-only", str(obj)], capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


# ------------------------------------------------------------------------------ names are identifiers
def test_crafted_cr_spliced_name_is_refused(tmp_path):
    path = npz(tmp_path / "design.npz", arrays(state_names=np.array([SPLICED, *STATES[1:]])))
    with pytest.raises(DesignFileError, match=r"design\.npz: state name 'phi1 \*\\\\\\r/ int evil.* is not an identifier") as info:
        load_design(path)
    one_line_refusal(info.value)
    mat = tmp_path / "design.mat"
    data = dict(tables().arrays(), state_names=np.array([SPLICED, *STATES[1:]], dtype=object), input_names=np.array(["u"], dtype=object))
    savemat(str(mat), data)
    with pytest.raises(DesignFileError, match="state name .* is not an identifier"):
        load_design(mat)


def test_generator_rechecks_names_and_escapes_units(tmp_path, cc):
    t = tables()
    with pytest.raises(ConfigError, match="state name .* is not an identifier"):
        write_c_controller({"t": t.t, "x_ref": t.x_ref, "u_ref": t.u_ref, "K": t.K, "state_names": [SPLICED, *STATES[1:]]}, tmp_path)
    assert not list(tmp_path.iterdir())
    units = [SPLICED, "m/s*/", "/*x*/", "\\"]
    mod = write_c_controller({"t": t.t, "x_ref": t.x_ref, "u_ref": t.u_ref, "K": t.K, "state_names": STATES,
                              "state_units": units, "input_units": ["??/"]}, tmp_path, prefix="rig")
    header = mod.header.read_text()
    assert "\r" not in header and "\\" not in header and "??" not in header
    assert "<U+000D>" in header and "m/s* /" in header
    assert exported_symbols(cc, mod.source) == {"rig_step", "rig_footprint_bytes", *(f"rig_controller_{f}" for f in OBJECT)}


NASTY = st.sampled_from(["\r", "\n", "\r\n", "*/", "/*", "\\", "\\\r", "??/", "'", '"', "\x00", "é", "\u2028", "#",
                         "*", "/", "//", " ", "int evil(void){return 1;}", "\t", "\x0b", "$", "%", "{", "}"])
TEXT = st.lists(st.one_of(NASTY, st.text(max_size=3)), max_size=6).map("".join)
NAME = st.one_of(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}", fullmatch=True), TEXT, st.text(max_size=10))


@settings(max_examples=25, deadline=None, derandomize=True)
@given(name=NAME, unit=TEXT, input_unit=TEXT)
@example(name=SPLICED, unit="rad", input_unit="m/s^2")
@example(name="phi1", unit=SPLICED, input_unit="??/")
def test_fuzzed_names_are_refused_or_compile_to_the_expected_symbols(name, unit, input_unit):
    cmd = find_c_compiler()
    if cmd is None or shutil.which("nm") is None:
        pytest.skip("no C compiler or no nm on this machine")
    t = tables()
    spec = {"t": t.t, "x_ref": t.x_ref, "u_ref": t.u_ref, "K": t.K, "angle_mask": t.angle_mask,
            "state_names": [name, "dphi1", "x", "dx"], "state_units": [unit, "rad/s", "m", "m/s"], "input_units": [input_unit]}
    with tempfile.TemporaryDirectory() as tmp:
        try:
            mod = write_c_controller(spec, tmp, prefix="fz")
        except SwingupError as exc:
            assert isinstance(exc, ConfigError)
            assert any(w in str(exc) for w in ("is not an identifier", "appears twice", "collide as C macro names"))
            return
        assert exported_symbols(cmd, mod.source) == {"fz_step", "fz_footprint_bytes", *(f"fz_controller_{f}" for f in OBJECT)}


def test_system_names_must_be_identifiers():
    from swingup.models import System

    rhs = lambda x, u, p: [x[1], u[0]]  # noqa: E731
    for states, inputs, params in ((["q\r", "dq"], ["F"], {}), (["q", "dq"], ["F */"], {}), (["q", "dq"], ["F"], {"k-1": 1.0})):
        with pytest.raises(ShapeError, match="is not an identifier"):
            System.from_callable(rhs, states=states, inputs=inputs, params=params)


# ------------------------------------------------------------------------------ sizes before data
def zip_of(
    members: dict[str, np.ndarray], *, declare: dict[str, tuple[int, ...]] | None = None, method: int = zipfile.ZIP_DEFLATED
) -> bytes:
    """An NPZ archive written member by member; ``declare`` gives a member a .npy header with another shape."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", method) as zf:
        for key, arr in members.items():
            member = io.BytesIO()
            if declare and key in declare:
                np.lib.format.write_array_header_1_0(member, {"descr": "<f8", "fortran_order": False, "shape": declare[key]})
                member.write(np.ascontiguousarray(arr, dtype="<f8").tobytes())
            else:
                np.lib.format.write_array(member, np.asarray(arr), allow_pickle=False)
            zf.writestr(f"{key}.npy", member.getvalue())
    return buf.getvalue()


def patch_central_sizes(data: bytes, name: str, *, compressed: int, uncompressed: int) -> bytes:
    """Rewrite what the zip's central directory declares for one member (a forged archive)."""
    raw = bytearray(data)
    pos = raw.find(b"PK\x01\x02")
    while pos >= 0:
        name_len = struct.unpack_from("<H", raw, pos + 28)[0]
        if raw[pos + 46 : pos + 46 + name_len].decode() == name:
            struct.pack_into("<II", raw, pos + 20, compressed, uncompressed)
            return bytes(raw)
        pos = raw.find(b"PK\x01\x02", pos + 4)
    raise AssertionError(f"{name} not in the archive")


def peak_bytes(fn) -> tuple[int, BaseException]:
    tracemalloc.start()
    try:
        fn()
    except SwingupError as exc:
        caught = exc
    else:
        raise AssertionError("no error raised")
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak, caught


def test_declared_gigabytes_are_refused_before_anything_is_read(tmp_path):
    """The archive declares 1.6 GB from 1.6 MB compressed (as a real zip bomb does) but holds 1 KB."""
    path = tmp_path / "bomb.npz"
    data = zip_of(arrays())
    path.write_bytes(patch_central_sizes(data, "K.npy", compressed=1_600_000, uncompressed=1_600_000_000))
    peak, exc = peak_bytes(lambda: load_design(path))
    assert isinstance(exc, ResourceLimitError)
    text = one_line_refusal(exc)
    assert "1.49 GiB" in text and "limit of 1 GiB" in text and "from 1.53 MiB compressed" in text and "max_bytes=" in text and "--max-design-bytes" in text
    assert peak < 2 << 20
    # the same forgery beyond what deflate can expand is refused as such, whatever the limit
    path.write_bytes(patch_central_sizes(data, "K.npy", compressed=1_000, uncompressed=1_600_000_000))
    with pytest.raises(DesignFileError, match="more than deflate can expand: the archive is forged or corrupt"):
        load_design(path, max_bytes=1 << 40)
    stored = zip_of(arrays(), method=zipfile.ZIP_STORED)
    size = zipfile.ZipFile(io.BytesIO(stored)).getinfo("K.npy").compress_size
    path.write_bytes(patch_central_sizes(stored, "K.npy", compressed=size, uncompressed=size + 8))
    with pytest.raises(DesignFileError, match=rf"K.npy declares {size + 8:,d} bytes but stores {size:,d}"):
        load_design(path)


def test_compressible_array_above_the_limit_is_refused_before_allocation(tmp_path):
    path = tmp_path / "zeros.npz"
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays(K=np.zeros((500_000, 1, 4))))  # 16 MB of zeros, 16 KB on disk
    assert path.stat().st_size < 100_000
    peak, exc = peak_bytes(lambda: load_design(path, max_bytes=4 << 20))
    assert isinstance(exc, ResourceLimitError) and "limit of 4 MiB" in one_line_refusal(exc)
    assert peak < 2 << 20
    # under a larger limit the headers' shapes are checked before the 16 MB are read
    peak, exc = peak_bytes(lambda: load_design(path, max_bytes=64 << 20))
    assert isinstance(exc, DesignFileError)
    assert "K must have shape (11, 1, 4)" in one_line_refusal(exc) and "declares (500000, 1, 4)" in str(exc)
    assert peak < 2 << 20


def test_header_declaring_a_huge_shape_is_refused(tmp_path):
    path = tmp_path / "design.npz"
    path.write_bytes(zip_of(arrays(), declare={"K": (10**9, 1, 4)}))
    peak, exc = peak_bytes(lambda: load_design(path))
    assert isinstance(exc, DesignFileError)
    assert "K.npy is truncated or inconsistent: its header declares shape (1000000000, 1, 4)" in one_line_refusal(exc)
    assert peak < 2 << 20


def test_limit_is_raised_explicitly(tmp_path):
    path = tables().write(tmp_path, formats=["npz"])["npz"]
    with pytest.raises(ResourceLimitError, match="more than the limit of 1 KiB"):
        load_design(path, max_bytes=1024)
    assert load_design(path, max_bytes=1 << 20).K.shape == (N, 1, 4)
    for bad in (0, -1, 1.5, True, "1G"):
        with pytest.raises(ConfigError, match="max_bytes must be a positive number of bytes"):
            load_design(path, max_bytes=bad)
    assert DEFAULT_MAX_DESIGN_BYTES == 1 << 30


# ------------------------------------------------------------------------------ damaged files
def damaged_versions(good: bytes) -> dict[str, bytes]:
    rng = np.random.default_rng(1)
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0xFF
    out = {"empty": b"", "random": rng.bytes(3000), "flipped": bytes(flipped)}
    for cut in (10, 100, len(good) // 2, len(good) - 10):
        out[f"cut at {cut}"] = good[:cut]
    return out


@pytest.mark.parametrize("fmt", ["npz", "mat"])
def test_truncated_empty_random_and_corrupt_files(tmp_path, fmt):
    good = tables().write(tmp_path / "good", formats=[fmt])[fmt].read_bytes()
    for label, content in damaged_versions(good).items():
        path = tmp_path / f"{label}.{fmt}"
        path.write_bytes(content)
        with pytest.raises(DesignFileError) as info:
            load_design(path)
        text = one_line_refusal(info.value)
        assert str(path) in text, label
        assert any(w in text for w in ("not a swingup design file", "truncated", "empty", "corrupt")), (label, text)


def test_unknown_members_are_named_on_one_line(tmp_path):
    data = zip_of(arrays())
    buf = io.BytesIO(data)
    with zipfile.ZipFile(buf, "a") as zf:
        zf.writestr("run.py\r\nimport os", b"")
    path = tmp_path / "design.npz"
    path.write_bytes(buf.getvalue())
    with pytest.raises(DesignFileError, match=r"has unknown keys run.py\\r\\nimport os; a design file holds exactly") as info:
        load_design(path)
    one_line_refusal(info.value)


def test_pickled_object_arrays_are_refused_without_suggesting_pickles(tmp_path):
    path = npz(tmp_path / "design.npz", arrays(params=np.array([{"g": 9.81}], dtype=object)))
    with pytest.raises(DesignFileError, match="params holds Python objects") as info:
        load_design(path)
    one_line_refusal(info.value)


# ------------------------------------------------------------------------------ content
@pytest.mark.parametrize(
    "changes, message",
    [
        ({"t": np.array([0, 1, 2, 4, 5, 6, 7, 8, 9, 10, 11]) * 1e-3}, r"step from t\[2\] to t\[3\] is 0.002"),
        ({"t": np.linspace(0, 0.01, N)[[0, 1, 2, 4, 3, 5, 6, 7, 8, 9, 10]]}, r"t\[4\] = .* does not come after t\[3\]"),
        ({"state_names": np.array(["phi1", "dphi1", "x", "x"])}, "state name 'x' appears twice"),
        ({"K": np.ones((N, 1, 4)) * (1 + 1j)}, r"K is complex \(dtype complex128\)"),
        ({"t": np.arange(N)}, "t must be a floating-point array, got dtype int64"),
        ({"x_ref": np.full((N, 4), np.nan)}, "x_ref contains NaN or Inf"),
        ({"Q": -np.eye(4)}, "Q must be positive semi-definite"),
        ({"S": np.triu(np.ones((4, 4)))}, "S must be symmetric"),
        ({"R": np.zeros((1, 1))}, "R must be positive definite"),
        ({"u_ref": np.zeros((N, 2))}, r"u_ref must have shape \(11, 1\)"),
        ({"params": np.array('{"g": NaN}')}, "params holds NaN"),
        ({"params": np.array('{"g": 1e999}')}, "params 'g' must be a finite number, got inf"),
        ({"params": np.array('{"g": "9.81"}')}, "params 'g' must be a finite number"),
        ({"params": np.array('{"g": 1, "g": 2}')}, "params has the key 'g' twice"),
        ({"params": np.array('{"links": [{"L": 1}]}')}, 'params "links" entry 1 must be an object of exactly L, a, m, J and d'),
        ({"params": np.array('{"actuator": "rm -rf"}')}, 'params "actuator" must be one of speed_loop'),
        ({"params": np.array('{"bad key": 1}')}, "params key 'bad key' is not an identifier"),
        ({"params": np.array("[" * 100_000)}, "params nests too deeply|not valid JSON"),
        ({"params": np.array('{"angle_states": ["q"]}')}, r'"angle_states" lists unknown states \[\'q\'\]'),
        # the design's limits: finite, u_min <= u_max, one per input, a positive track
        ({"params": np.array('{"bounds": {"u_min": [5], "u_max": [-5]}}')}, r'"bounds" needs u_min <= u_max for every input'),
        ({"params": np.array('{"bounds": {"u_min": [-1e999], "u_max": [5]}}')}, r'"bounds" u_min entry 1 must be a finite number, got -inf'),
        ({"params": np.array('{"bounds": {"u_min": [-5, -5], "u_max": [5, 5]}}')}, r'"bounds" u_min and u_max have 2 entries, the tables have 1 inputs'),
        ({"params": np.array('{"bounds": {"u_max": [5]}}')}, r'"bounds" must give u_min and u_max together'),
        ({"params": np.array('{"bounds": {"u_min": "-5", "u_max": [5]}}')}, r'"bounds" u_min must be a non-empty list of numbers'),
        ({"params": np.array('{"bounds": {"track": 0}}')}, r'"bounds" track \(the half-length of the track, m\) must be > 0, got 0'),
        ({"params": np.array('{"bounds": {"track": true}}')}, r'"bounds" track must be a finite number, got True'),
        ({"params": np.array('{"bounds": {"speed": 1}}')}, r'"bounds" must be an object of u_min and u_max \(together\) and/or track'),
        ({"params": np.array('{"bounds": {}}')}, r'"bounds" must be an object of u_min and u_max'),
    ],
)
def test_load_design_refuses_bad_content(tmp_path, changes, message):
    path = npz(tmp_path / "design.npz", arrays(**changes))
    with pytest.raises(DesignFileError, match=message) as info:
        load_design(path)
    assert one_line_refusal(info.value).startswith(str(path))


def test_the_design_bounds_are_read_back(tmp_path):
    from swingup.io.tables import DesignBounds

    params = {**PARAMS, "bounds": {"u_min": [-30.0], "u_max": [20.0], "track": 0.52}}
    back = load_design(npz(tmp_path / "design.npz", arrays(params=np.array(json.dumps(params)))))
    assert back.bounds == DesignBounds((-30.0,), (20.0,), 0.52)
    assert back.bounds.symmetric_u_max == (20.0,)
    only_track = load_design(npz(tmp_path / "t.npz", arrays(params=np.array(json.dumps({**PARAMS, "bounds": {"track": 1.0}})))))
    assert only_track.bounds == DesignBounds(None, None, 1.0) and only_track.bounds.symmetric_u_max is None
    assert load_design(npz(tmp_path / "none.npz", arrays())).bounds is None  # a file of before: no limits


def test_mat_file_gets_the_same_checks(tmp_path):
    good = tables().arrays()
    cells = {"state_names": np.array(STATES, dtype=object), "input_names": np.array(["u"], dtype=object)}
    cases = [
        ({"K": good["K"] * 1j}, r"K is complex"),
        ({"t": good["t"][[0, 2, 1, 3, 4, 5, 6, 7, 8, 9, 10]]}, r"t\[2\] = .* does not come after t\[1\]"),
        ({"state_names": np.array(["x", "x", "a", "b"], dtype=object)}, "state name 'x' appears twice"),
        ({"input_names": np.array([1.0], dtype=object)}, "input_names must be a cell array of names, entry 1 is 1.0"),
        ({"params": 3.0}, "params must be one JSON string"),
        ({"extra": np.zeros(2)}, "has unknown keys extra"),
    ]
    for changes, message in cases:
        path = tmp_path / "design.mat"
        savemat(str(path), {**good, **cells, **changes})
        with pytest.raises(DesignFileError, match=message):
            load_design(path)
    savemat(str(path), {**good, **cells, "K": np.zeros((200_000, 4))}, do_compression=True)
    with pytest.raises(ResourceLimitError, match="for its variables, decompressed"):
        load_design(path, max_bytes=1 << 20)
    path.write_bytes(path.read_bytes()[:124] + b"\x00\x02IM" + path.read_bytes()[128:])
    with pytest.raises(DesignFileError, match="MATLAB 7.3"):
        load_design(path)


# ------------------------------------------------------------------------------ CSV
def test_csv_round_trip(tmp_path):
    t = tables()
    back = load_design_csv(t.write(tmp_path, formats=["csv"])["csv"])
    for key in ("t", "x_ref", "u_ref", "K", "angle_mask"):
        np.testing.assert_array_equal(getattr(back, key), getattr(t, key))
    assert back.state_names == STATES and back.input_names == ("u",)
    assert back.controller()(0.004, np.ones(4)).shape == (1,)


def test_a_csv_with_a_byte_order_mark_is_read(tmp_path):
    t = tables()
    text = t.write(tmp_path, formats=["csv"])["csv"].read_text()
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode("utf-8"))
    back = load_design_csv(path)
    np.testing.assert_array_equal(back.K, t.K)
    assert back.state_names == STATES


def test_csv_refusals(tmp_path):
    good = tables().write(tmp_path, formats=["csv"])["csv"].read_text()
    lines = good.splitlines(keepends=True)
    header = lines[0].rstrip("\r\n").split(",")
    cases = {
        "ragged": (lines[0] + lines[1] + lines[2].replace(",", ",1,", 1), "line 3 has 11 values, the header has 10 columns"),
        "text": (lines[0] + lines[1].replace(lines[1].split(",")[2], "abc", 1), "line 2, column dphi1: 'abc' is not a number"),
        "inf": (lines[0] + lines[1].replace(lines[1].split(",")[2], "inf", 1), "line 2, column dphi1: inf is not a finite number"),
        "uneven": ("".join(lines[:3] + lines[4:]), "must be a uniform, increasing time grid: the step from t\\[1\\] to t\\[2\\]"),
        "crafted": (lines[0].replace("phi1", "phi1 */", 1) + "".join(lines[1:]), r"column name 'phi1 \*/' is not an identifier"),
        "header": (",".join(["t", *header[1:5], "u", *header[6:9], "K_v_dx"]) + "\n" + "".join(lines[1:]), "the header is not t, the state names"),
        "no t": (lines[0].replace("t,", "time,", 1) + "".join(lines[1:]), "the first column must be t"),
        "long": (lines[0] + "1" * 100_000 + "\n", "line 2 is longer than"),
        "binary": (None, "not a swingup design file or is truncated"),
    }
    for label, (text, message) in cases.items():
        path = tmp_path / f"{label}.csv"
        if text is None:
            path.write_bytes(b"t,phi1\n\xff\xfe\x00\n")
        else:
            path.write_text(text, newline="")
        with pytest.raises(DesignFileError, match=message) as info:
            load_design_csv(path)
        one_line_refusal(info.value)
    size = (tmp_path / "long.csv").stat().st_size
    with pytest.raises(ResourceLimitError, match=rf"needs about 97.7 KiB \({size:,d} bytes\) for the file itself"):
        load_design_csv(tmp_path / "long.csv", max_bytes=16)
    path = tmp_path / "ok.csv"
    path.write_text(good, newline="")
    with pytest.raises(ResourceLimitError, match="11 rows of 10 numbers"):
        load_design_csv(path, max_bytes=800)


# ------------------------------------------------------------------------------ grids, LaTeX, HTML, CLI
def test_uniform_step_names_the_offending_index():
    assert uniform_step(np.linspace(0.0, 1.0, 5)) == pytest.approx(0.25)
    with pytest.raises(ShapeError, match=r"the step from t\[1\] to t\[2\] is 0.3, the typical step is 0.25"):
        uniform_step([0.0, 0.25, 0.55, 0.75, 1.0])
    with pytest.raises(ShapeError, match=r"t\[3\] = 0.5 does not come after t\[2\] = 0.5"):
        uniform_step([0.0, 0.25, 0.5, 0.5, 1.0])
    with pytest.raises(ShapeError, match=r"t contains NaN or Inf \(t\[1\] = nan\)"):
        uniform_step([0.0, np.nan, 1.0])


def test_latex_and_html_escape_the_system_name(tmp_path):
    from swingup.models import Link, cart_pendulum
    from swingup.models.symbolic_twin import equations_latex, tex_escape
    from swingup.viz.report import render_report

    name = "evil\r\\input{/etc/passwd}%<script>alert(1)</script>"
    system = cart_pendulum([Link(L=0.3, a=0.15, m=0.2, J=0.0015, d=0.0005)], name=name)
    latex = equations_latex(system)
    first = latex.splitlines()[0]
    assert "\r" not in latex and first.startswith("% Equations of motion of 'evil?\\textbackslash{}input\\{/etc/passwd\\}\\%")
    assert tex_escape("a_b^c~d&e#f$g") == r"a\_b\textasciicircum{}c\textasciitilde{}d\&e\#f\$g"
    page = render_report(tmp_path, system=system, summary={"case": "<script>x</script>"})
    assert "<script" not in page and "&lt;script&gt;" in page


def test_cli_reports_a_refused_design_on_one_line(tmp_path, capsys):
    from swingup.cli import main

    path = npz(tmp_path / "design.npz", arrays(state_names=np.array([SPLICED, *STATES[1:]])))
    assert main(["export", str(path), "--c", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swingup export: error: ") and "is not an identifier" in err and "\n" not in err
    assert not (tmp_path / "c" / "swingup_controller.h").exists()
    good = tables().write(tmp_path / "good", formats=["npz"])["npz"]
    assert main(["export", str(good), "--c", str(tmp_path / "c"), "--max-design-bytes", "1K"]) == 2
    assert "more than the limit of 1 KiB" in capsys.readouterr().err
    assert main(["export", str(good), "--c", str(tmp_path / "c"), "--max-design-bytes", "1M"]) == 0
    assert (tmp_path / "c" / "swingup_controller.h").is_file()
    capsys.readouterr()
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    for argv in (["realtime", str(empty), "--rig", "127.0.0.1:9"], ["rig", "--plant", str(empty), "--once"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err == f"swingup {argv[0]}: error: {empty} is empty (0 bytes): not a swingup design file; write one with write_design or `swingup run`"
    with pytest.raises(SystemExit):
        main(["export", str(good), "--c", str(tmp_path / "c"), "--max-design-bytes", "lots"])
    assert "is not a positive number of bytes" in capsys.readouterr().err
