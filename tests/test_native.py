"""The compiled step loops: cache, identity of the compiler, recovery from a broken cached file."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from swingup.codegen import StepLoop, compiler_available
from swingup.codegen import cache as _native
from swingup.codegen.cache import compile_library


def _step(name: str) -> ca.Function:
    x = ca.SX.sym("x", 2)
    a = ca.SX.sym("a")
    return ca.Function(name, [x, a], [ca.vertcat(x[1], -a * x[0] + 0.5 * x[1]), x[0] * a])


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SWINGUP_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(_native, "_state", _native._State())
    if not compiler_available():
        pytest.skip("no C compiler on this machine")
    return tmp_path / "native"


def test_compiled_loop_equals_the_vm_and_is_cached(cache):
    fn = _step("native_test_a")
    a = np.linspace(0.5, 1.5, 50)[:, None]
    loop = StepLoop(fn)
    assert loop.compiled
    fin_c, states_c, (out_c,) = loop(np.array([1.0, 0.0]), [a], 50)
    fin_v, states_v, (out_v,) = StepLoop(fn, compile=False)(np.array([1.0, 0.0]), [a], 50)
    np.testing.assert_array_equal(states_c, states_v)
    np.testing.assert_array_equal(out_c, out_v)
    libs = sorted(cache.glob("*.so"))
    assert len(libs) == 1
    src = "double f(double x) { return 2.0 * x; }\n"
    first = compile_library(src, "native_test_b")
    assert first is not None and compile_library(src, "native_test_b") == first  # a cache hit


def test_a_broken_cached_library_is_rebuilt(cache, monkeypatch):
    """A cached file that fails its checks (here: not a library, its hash record gone) is built again."""
    import ctypes

    from swingup.codegen import load_library

    src = "double k(double x) { return 3.0 * x; }\n"
    lib = compile_library(src, "native_test_c")
    assert lib is not None
    lib.write_bytes(b"not a shared library")
    _native._sidecar(lib).unlink()
    monkeypatch.setattr(_native, "_state", _native._State())
    dll = load_library(src, "native_test_c")
    assert dll is not None and lib.read_bytes().startswith(b"\x7fELF")
    dll.k.restype, dll.k.argtypes = ctypes.c_double, [ctypes.c_double]
    assert dll.k(2.0) == 6.0


@pytest.mark.parametrize("cached", [True, False])
def test_a_library_that_does_not_load_is_rebuilt_once_then_the_vm_runs(cache, monkeypatch, caplog, cached):
    """Bytes that pass every check but that the loader refuses: a cached file is rebuilt once, a fresh one
    is not; then one warning, ``None``, and nothing more is compiled in this process."""
    import logging

    from swingup.codegen import load_library

    caplog.set_level(logging.INFO, logger="swingup.codegen.cache")
    src = "double r(double x) { return x; }\n"
    if cached:
        assert compile_library(src, "native_test_r") is not None
        monkeypatch.setattr(_native, "_state", _native._State())
    calls = []

    def refuse(path):
        calls.append(path)
        raise OSError("refused")

    assert load_library(src, "native_test_r", loader=refuse) is None
    assert len(calls) == (2 if cached else 1)
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warned) == len(calls) and "freshly compiled library" in warned[-1] and "CasADi's VM" in warned[-1]
    assert not compiler_available()


def test_the_key_names_the_compiler_and_the_machine(cache, monkeypatch):
    src = "double g(double x) { return x + 1.0; }\n"
    one = compile_library(src, "native_test_d")
    monkeypatch.setattr(_native, "_compiler_id", lambda cc: "another compiler|x|other-machine|Linux")
    other = compile_library(src, "native_test_d")
    assert one is not None and other is not None and one != other


def test_no_compiler_means_the_vm(monkeypatch):
    monkeypatch.setenv("SWINGUP_NO_COMPILE", "1")
    assert not compiler_available()
    assert compile_library("int h(void) { return 0; }\n", "native_test_e") is None
    assert not StepLoop(_step("native_test_f")).compiled
