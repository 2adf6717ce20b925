"""The compile cache loads only the user's own, private, hash-verified libraries, and every fault of the
cache or of the compiler falls back (a private folder, or CasADi's VM) with one warning, never a crash."""

from __future__ import annotations

import errno
import json
import logging
import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import swingup
from swingup.codegen import StepLoop
from swingup.codegen import cache as _native
from swingup.errors import ConfigError

A = np.linspace(0.5, 1.5, 40)[:, None]
X0 = np.array([1.0, 0.0])
ROOT = os.geteuid() == 0
OTHER_UID = 65534  # "nobody"


def _step(name: str = "cache_sec_step", gain: float = 0.5) -> ca.Function:
    x = ca.SX.sym("x", 2)
    a = ca.SX.sym("a")
    return ca.Function(name, [x, a], [ca.vertcat(x[1], -a * x[0] + gain * x[1]), x[0] * a])


def _vm(fn: ca.Function) -> tuple[np.ndarray, np.ndarray]:
    _, states, (out,) = StepLoop(fn, compile=False)(X0, [A], len(A))
    return states, out


def _run(fn: ca.Function, *, compiled: bool) -> StepLoop:
    """A StepLoop of ``fn`` that computes what the VM computes, compiled or not as expected."""
    loop = StepLoop(fn)
    assert loop.compiled is compiled
    _, states, (out,) = loop(X0, [A], len(A))
    ref_states, ref_out = _vm(fn)
    np.testing.assert_array_equal(states, ref_states)
    np.testing.assert_array_equal(out, ref_out)
    return loop


def _warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == "swingup.codegen.cache" and r.levelno >= logging.WARNING]


@pytest.fixture()
def cache(tmp_path, monkeypatch, caplog):
    """A fresh cache under ``tmp_path/base`` and a fresh process state; the native directory is returned."""
    for var in ("SWINGUP_NO_COMPILE", "CC", "SWINGUP_COMPILE_TIMEOUT"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("SWINGUP_CACHE_DIR", str(tmp_path / "base"))
    monkeypatch.setattr(_native, "_state", _native._State())
    if _native.find_c_compiler() is None:
        pytest.skip("no C compiler on this machine")
    caplog.set_level(logging.INFO, logger="swingup.codegen.cache")
    return tmp_path / "base" / "native"


def _built(cache: Path) -> Path:
    """Build the library of the test step in ``cache`` and return its path."""
    _run(_step(), compiled=True)
    (lib,) = cache.glob("*.so")
    return lib


def _foreign_library(tmp_path: Path) -> bytes:
    """A valid library that exports the same loop as the test step's but computes something else."""
    state = _native._state
    _native._state = _native._State()
    old = os.environ["SWINGUP_CACHE_DIR"]
    os.environ["SWINGUP_CACHE_DIR"] = str(tmp_path / "elsewhere")
    try:
        loop = StepLoop(_step(gain=-3.0))
        assert loop.compiled
        (lib,) = (tmp_path / "elsewhere" / "native").glob("*.so")
        return lib.read_bytes()
    finally:
        os.environ["SWINGUP_CACHE_DIR"] = old
        _native._state = state


def _plant(lib: Path, data: bytes) -> None:
    """Put ``data`` under the library's name with a hash record that matches it."""
    import hashlib

    lib.write_bytes(data)
    record = {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}
    _native._sidecar(lib).write_text(json.dumps(record))


def _reset_process(monkeypatch) -> None:
    """What a new process would know: nothing loaded, nothing warned."""
    monkeypatch.setattr(_native, "_state", _native._State())


def _assert_rebuilt(lib: Path) -> None:
    """``lib`` is again the user's private library, matching its hash record."""
    st = os.lstat(lib)
    assert stat.S_ISREG(st.st_mode) and st.st_uid == os.geteuid() and stat.S_IMODE(st.st_mode) == 0o600
    assert _native._read_verified(lib) == lib.read_bytes()


# ------------------------------------------------------------------------------ permissions, owners
def test_under_umask_000_every_directory_is_0700_and_no_file_is_writable_by_others(tmp_path, cache, monkeypatch):
    base = tmp_path / "deep" / "base"
    monkeypatch.setenv("SWINGUP_CACHE_DIR", str(base))
    old = os.umask(0)
    try:
        _run(_step(), compiled=True)
    finally:
        os.umask(old)
    dirs = [tmp_path / "deep", base, *[p for p in base.rglob("*") if p.is_dir()]]
    files = [p for p in base.rglob("*") if not p.is_dir()]
    assert {stat.S_IMODE(os.lstat(d).st_mode) for d in dirs} == {0o700}
    assert sorted(p.suffix for p in files) == [".json", ".so"]  # no temporary left over
    assert {stat.S_IMODE(os.lstat(f).st_mode) for f in files} == {0o600}


def _give_to_another_user(path: Path, monkeypatch, how: str) -> None:
    """Make ``path`` another user's: really (``chown``, needs root), or as this process sees it (``fstat``)."""
    if how == "chown":
        if not ROOT:
            pytest.skip("giving a file to another user needs root")
        os.chown(path, OTHER_UID, OTHER_UID)
        return
    st0 = os.lstat(path)
    planted = (st0.st_dev, st0.st_ino, st0.st_ctime_ns)  # the change time tells a later file of the same inode apart
    real = os.fstat

    def fstat(fd):
        st = real(fd)
        if (st.st_dev, st.st_ino, st.st_ctime_ns) != planted:
            return st
        fields = list(st[:10])
        fields[4] = OTHER_UID
        return os.stat_result(fields)

    monkeypatch.setattr(os, "fstat", fstat)


@pytest.mark.parametrize("how", ["chown", "fstat"])
def test_a_planted_library_of_another_user_is_refused_and_rebuilt(tmp_path, cache, monkeypatch, caplog, how):
    lib = _built(cache)
    _plant(lib, _foreign_library(tmp_path))
    _give_to_another_user(lib, monkeypatch, how)
    _reset_process(monkeypatch)
    caplog.clear()
    _run(_step(), compiled=True)
    _run(_step(), compiled=True)
    (msg,) = _warnings(caplog)
    assert "is owned by uid" in msg and str(lib) in msg
    _assert_rebuilt(lib)


@pytest.mark.parametrize("mode", [0o620, 0o602, 0o666])
def test_a_library_writable_by_group_or_others_is_refused_and_rebuilt(tmp_path, cache, monkeypatch, caplog, mode):
    lib = _built(cache)
    _plant(lib, _foreign_library(tmp_path))
    os.chmod(lib, mode)
    _reset_process(monkeypatch)
    caplog.clear()
    _run(_step(), compiled=True)
    (msg,) = _warnings(caplog)
    assert "writable by group or others" in msg
    _assert_rebuilt(lib)


def test_a_hash_record_writable_by_others_is_refused(tmp_path, cache, monkeypatch, caplog):
    lib = _built(cache)
    _plant(lib, _foreign_library(tmp_path))
    os.chmod(_native._sidecar(lib), 0o666)
    _reset_process(monkeypatch)
    caplog.clear()
    _run(_step(), compiled=True)
    (msg,) = _warnings(caplog)
    assert ".so.json is writable by group or others" in msg
    _assert_rebuilt(lib)


@pytest.mark.parametrize("which", ["library", "record"])
def test_a_symbolic_link_is_refused_and_replaced(tmp_path, cache, monkeypatch, caplog, which):
    lib = _built(cache)
    foreign = tmp_path / "foreign.so"
    _plant(foreign, _foreign_library(tmp_path))
    if which == "library":  # the library is a link to another (valid, private) file whose record is copied
        shutil.copy(_native._sidecar(foreign), _native._sidecar(lib))
        lib.unlink()
        lib.symlink_to(foreign)
    else:
        lib.write_bytes(foreign.read_bytes())
        _native._sidecar(lib).unlink()
        _native._sidecar(lib).symlink_to(_native._sidecar(foreign))
    _reset_process(monkeypatch)
    caplog.clear()
    _run(_step(), compiled=True)
    (msg,) = _warnings(caplog)
    assert "is a symbolic link" in msg
    _assert_rebuilt(lib)
    assert not _native._sidecar(lib).is_symlink()


# ------------------------------------------------------------------------------ content (hash, size)
def test_a_different_valid_library_under_the_name_is_rebuilt(tmp_path, cache, monkeypatch, caplog):
    lib = _built(cache)
    lib.write_bytes(_foreign_library(tmp_path))  # the hash record is the genuine one
    _reset_process(monkeypatch)
    caplog.clear()
    _run(_step(), compiled=True)
    _run(_step(), compiled=True)
    (msg,) = _warnings(caplog)
    assert "SHA-256 differs" in msg or "bytes where" in msg
    _assert_rebuilt(lib)


def test_a_library_without_hash_record_is_rebuilt_quietly(cache, monkeypatch, caplog):
    """A cache of an earlier version, or a build killed between the library and its record."""
    lib = _built(cache)
    _native._sidecar(lib).unlink()
    lib.write_bytes(b"\x7fELF not really")
    _reset_process(monkeypatch)
    caplog.clear()
    _run(_step(), compiled=True)
    assert _warnings(caplog) == []
    assert any("no hash record" in r.getMessage() for r in caplog.records)
    _assert_rebuilt(lib)


def test_a_truncated_library_is_rebuilt_in_a_new_process(cache):
    """Run in a subprocess: loading a truncated library used to die of SIGBUS (exit 135)."""
    lib = _built(cache)
    good = lib.read_bytes()
    with open(lib, "r+b") as fh:
        fh.truncate(len(good) // 2)
    script = textwrap.dedent(
        """
        import logging, sys
        import numpy as np
        sys.path.insert(0, sys.argv[1])
        import test_cache_security as t
        logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
        loop = t.StepLoop(t._step())
        _, states, (out,) = loop(t.X0, [t.A], len(t.A))
        ref_states, ref_out = t._vm(t._step())
        assert loop.compiled
        assert np.array_equal(states, ref_states) and np.array_equal(out, ref_out)
        print("same results")
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(swingup.__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run(
        [sys.executable, "-c", script, str(Path(__file__).parent)], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
    assert "same results" in proc.stdout
    warned = [ln for ln in proc.stderr.splitlines() if ln.startswith("WARNING")]
    assert len(warned) == 1 and "bytes where" in warned[0], proc.stderr
    assert lib.read_bytes() == good


# ------------------------------------------------------------------------------ unsafe directories
@pytest.mark.parametrize("where, mode", [("native", 0o777), ("native", 0o1777), ("native", 0o720), ("base", 0o777), ("base", 0o722)])
def test_a_cache_directory_writable_by_others_is_not_used(tmp_path, cache, monkeypatch, caplog, where, mode):
    lib = _built(cache)
    os.chmod(cache if where == "native" else cache.parent, mode)
    _reset_process(monkeypatch)
    caplog.clear()
    loop = _run(_step(), compiled=True)
    _run(_step("cache_sec_other"), compiled=True)
    (msg,) = _warnings(caplog)
    assert "writable by group or others" in msg and "SWINGUP_CACHE_DIR" in msg
    assert loop.compiled and sorted(cache.glob("*.so")) == [lib]  # nothing loaded from or written to it
    assert _native._state.private is not None and len(list(_native._state.private.glob("*.so"))) == 2


def test_a_sticky_base_writable_by_others_is_accepted(cache, monkeypatch, caplog):
    """Like ``/tmp``: others may create entries, but not rename or remove the user's."""
    cache.parent.mkdir(mode=0o700)
    os.chmod(cache.parent, 0o1777)
    _run(_step(), compiled=True)
    assert _warnings(caplog) == [] and len(list(cache.glob("*.so"))) == 1


def test_a_cache_directory_of_another_user_is_not_used(cache, monkeypatch, caplog):
    cache.mkdir(parents=True)
    if ROOT:
        os.chown(cache, OTHER_UID, OTHER_UID)
    else:  # every directory is then someone else's
        uid = os.geteuid() + 1
        monkeypatch.setattr(os, "geteuid", lambda: uid)
    _run(_step(), compiled=True)
    (msg,) = _warnings(caplog)
    assert "is owned by uid" in msg and list(cache.glob("*")) == []


def test_a_symbolic_link_below_the_base_is_not_followed(tmp_path, cache, caplog):
    target = tmp_path / "target"
    target.mkdir(mode=0o700)
    cache.parent.mkdir(mode=0o700)
    cache.symlink_to(target)
    _run(_step(), compiled=True)
    (msg,) = _warnings(caplog)
    assert "is a symbolic link" in msg and list(target.glob("*")) == []


def test_a_linked_base_is_resolved_and_used(tmp_path, cache, monkeypatch, caplog):
    real = tmp_path / "real"
    real.mkdir(mode=0o700)
    (tmp_path / "link").symlink_to(real)
    monkeypatch.setenv("SWINGUP_CACHE_DIR", str(tmp_path / "link"))
    _run(_step(), compiled=True)
    assert _warnings(caplog) == [] and len(list((real / "native").glob("*.so"))) == 1


# ------------------------------------------------------------------------------ unusable caches
def test_a_read_only_cache_falls_back_to_a_private_directory(cache, monkeypatch, caplog):
    cache.mkdir(parents=True)
    os.chmod(cache, 0o500)
    if ROOT:  # permission bits do not bind root; report what the kernel reports for a read-only mount
        real = os.access
        monkeypatch.setattr(os, "access", lambda p, m, **kw: False if Path(p) == cache and m & os.W_OK else real(p, m, **kw))
    try:
        _run(_step(), compiled=True)
        _run(_step("cache_sec_other"), compiled=True)
    finally:
        os.chmod(cache, 0o700)
    (msg,) = _warnings(caplog)
    assert "compile cache cannot be used" in msg and str(cache) in msg
    assert list(cache.glob("*")) == []


@pytest.mark.parametrize("which", ["base", "native"])
def test_a_cache_path_that_is_a_file_falls_back(tmp_path, cache, caplog, which):
    if which == "base":
        (tmp_path / "base").write_text("not a folder")
    else:
        cache.parent.mkdir(mode=0o700)
        cache.write_text("not a folder")
    _run(_step(), compiled=True)
    _run(_step("cache_sec_other"), compiled=True)
    (msg,) = _warnings(caplog)
    assert "compile cache cannot be used" in msg and "directory" in msg


def _full_disk(monkeypatch, name: str, under: Path | None) -> None:
    """``_native.<name>`` raises ENOSPC for paths under ``under`` (everywhere if ``None``)."""
    real = getattr(_native, name)
    under = None if under is None else under.resolve()

    def full(path, *args, **kwargs):
        if under is None or Path(path).is_relative_to(under):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(path, *args, **kwargs)

    monkeypatch.setattr(_native, name, full)


@pytest.mark.parametrize("name", ["_write_new", "atomic_write_bytes", "atomic_write_text"])
def test_a_full_cache_disk_falls_back_to_a_private_directory(cache, monkeypatch, caplog, name):
    _full_disk(monkeypatch, name, cache)
    _run(_step(), compiled=True)
    _run(_step("cache_sec_other"), compiled=True)
    (msg,) = _warnings(caplog)
    assert "cannot write into the compile cache" in msg and "No space left on device" in msg


def test_full_disks_everywhere_fall_back_to_the_vm(cache, monkeypatch, caplog):
    _full_disk(monkeypatch, "_write_new", None)
    _run(_step(), compiled=False)
    _run(_step("cache_sec_other"), compiled=False)
    first, second = _warnings(caplog)
    assert "cannot write into the compile cache" in first
    assert "private compile directory" in second and "CasADi's VM" in second


# ------------------------------------------------------------------------------ compiler faults
def _fake_compiler(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "fake-cc"
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)
    return path


def test_a_compiler_that_finds_the_cache_disk_full_retries_in_the_private_directory(tmp_path, cache, monkeypatch, caplog):
    """The linker's "No space left on device" inside the cache was taken for a compile error: the loop
    ran in the VM. It is a fault of the folder: the build moves to the private one."""
    real = _native.find_c_compiler()
    cc = _fake_compiler(
        tmp_path,
        f'case "$PWD" in {cache.resolve()}/*) echo "/usr/bin/ld: final link failed: No space left on device" >&2; exit 1;; esac\n'
        f'exec {real[0]} "$@"\n',
    )
    monkeypatch.setenv("CC", str(cc))
    _run(_step(), compiled=True)
    (msg,) = _warnings(caplog)
    assert "cannot write into the compile cache" in msg and "No space left on device" in msg and "private temporary directory" in msg
    assert not list(cache.glob("*.so"))


def test_a_compiler_that_writes_nothing_falls_back_to_the_vm(tmp_path, cache, monkeypatch, caplog):
    true = shutil.which("true")
    if true is None:
        pytest.skip("no true(1)")
    monkeypatch.setenv("CC", true)
    _run(_step(), compiled=False)
    _run(_step("cache_sec_other"), compiled=False)
    (msg,) = _warnings(caplog)
    assert "wrote no shared library" in msg and "CasADi's VM" in msg


def test_a_compiler_that_writes_a_non_library_falls_back_to_the_vm(tmp_path, cache, monkeypatch, caplog):
    fake = _fake_compiler(tmp_path, 'while [ "$#" -gt 0 ]; do [ "$1" = -o ] && echo junk > "$2"; shift; done\n')
    monkeypatch.setenv("CC", str(fake))
    _run(_step(), compiled=False)
    (msg,) = _warnings(caplog)
    assert "wrote no shared library" in msg
    assert list(cache.glob("*.so")) == []


def _dead(pid: int) -> bool:
    """Whether a killed process has gone (waiting a little for the kernel to finish it)."""
    import time

    for _ in range(500):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except FileNotFoundError:
            return True
        if fields[0] in ("Z", "X"):  # a zombie waits for its new parent (init) to reap it
            return True
        time.sleep(0.01)
    return False


@pytest.mark.parametrize("hangs_on", ["compile", "version"])
def test_a_hanging_compiler_is_killed_after_the_timeout(tmp_path, cache, monkeypatch, caplog, hangs_on):
    pids = tmp_path / "pids"
    version = "sleep 60 & echo $! >> {p}; wait" if hangs_on == "version" else "echo fake-cc 1.0"
    body = f'if [ "$1" = --version ]; then {version}; else sleep 60 & echo $! >> {{p}}; wait; fi\n'
    monkeypatch.setenv("CC", str(_fake_compiler(tmp_path, body.format(p=pids))))
    monkeypatch.setenv("SWINGUP_COMPILE_TIMEOUT", "0.3")
    _run(_step(), compiled=False)
    _run(_step("cache_sec_other"), compiled=False)
    (msg,) = _warnings(caplog)
    assert "did not" in msg and "0.3 s" in msg and "CasADi's VM" in msg
    (pid,) = [int(v) for v in pids.read_text().split()]  # tried once, then not again
    assert _dead(pid)


def test_no_compiler_at_all_falls_back_to_the_vm(tmp_path, cache, monkeypatch, caplog):
    empty = tmp_path / "empty-path"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    _run(_step(), compiled=False)
    _run(_step("cache_sec_other"), compiled=False)
    (msg,) = _warnings(caplog)
    assert "no C compiler found" in msg


def test_a_missing_cc_is_reported_once_and_the_default_compiler_used(tmp_path, cache, monkeypatch, caplog):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    _run(_step(), compiled=True)
    _run(_step("cache_sec_other"), compiled=True)
    (msg,) = _warnings(caplog)
    assert "no-such-cc" in msg and "is not found" in msg


@pytest.mark.parametrize("raw", ["abc", "0", "-1", "nan", "inf"])
def test_a_bad_compile_timeout_is_a_config_error(monkeypatch, raw):
    monkeypatch.setenv("SWINGUP_COMPILE_TIMEOUT", raw)
    with pytest.raises(ConfigError, match="SWINGUP_COMPILE_TIMEOUT must be a positive number of seconds"):
        _native.compile_timeout()


def test_the_compile_timeout_default_and_setting(monkeypatch):
    monkeypatch.delenv("SWINGUP_COMPILE_TIMEOUT", raising=False)
    assert _native.compile_timeout() == 120.0
    monkeypatch.setenv("SWINGUP_COMPILE_TIMEOUT", "2.5")
    assert _native.compile_timeout() == 2.5


def test_the_c_export_kills_a_hanging_compiler(tmp_path, monkeypatch):
    from swingup.errors import CCompilerError
    from swingup.io import compile_shared, write_c_controller

    t = np.linspace(0.0, 1.0, 5)
    tables = {"t": t, "x_ref": np.zeros((5, 2)), "u_ref": np.zeros((5, 1)), "K": np.zeros((5, 1, 2))}
    mod = write_c_controller(tables, tmp_path / "gen")
    pids = tmp_path / "pids"
    fake = _fake_compiler(tmp_path, f"sleep 60 & echo $! >> {pids}; wait\n")
    monkeypatch.setenv("SWINGUP_COMPILE_TIMEOUT", "0.3")
    with pytest.raises(CCompilerError, match="did not finish within 0.3 s"):
        compile_shared(mod, tmp_path / "build", compiler=[str(fake)])
    assert _dead(int(pids.read_text()))


# ------------------------------------------------------------------------------ collocation kernels
def _kernels() -> list[ca.Function]:
    z = ca.SX.sym("z", 3)
    return [ca.Function("cache_sec_k1", [z], [ca.sumsqr(z)]), ca.Function("cache_sec_k2", [z], [ca.sin(z) * z[0]])]


def test_the_collocation_kernels_load_verified_and_fall_back(tmp_path, cache, monkeypatch, caplog):
    from swingup.trajectory.transcription.hermite_simpson import _compile

    funs = _kernels()
    z = np.array([0.3, -1.2, 2.0])
    compiled = _compile(funs)
    assert [f.name() for f in compiled] == [f.name() for f in funs] and compiled[0] is not funs[0]
    for f, g in zip(funs, compiled, strict=True):
        np.testing.assert_array_equal(np.asarray(f(z)), np.asarray(g(z)))
    (lib,) = cache.glob("hs_kernels_*.so")
    lib.write_bytes(lib.read_bytes()[:1000])  # truncated
    _reset_process(monkeypatch)
    again = _compile(funs)
    np.testing.assert_array_equal(np.asarray(again[1](z)), np.asarray(funs[1](z)))
    _assert_rebuilt(lib)
    _reset_process(monkeypatch)
    monkeypatch.setenv("CC", shutil.which("true") or "true")
    monkeypatch.setenv("SWINGUP_CACHE_DIR", str(tmp_path / "fresh"))
    caplog.clear()
    assert all(a is b for a, b in zip(_compile(funs), funs, strict=True))  # the SX functions themselves
    assert len(_warnings(caplog)) == 1
