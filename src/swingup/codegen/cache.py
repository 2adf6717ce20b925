"""The private, verified cache of compiled libraries (internal).

The Riccati sweep and the closed-loop simulations are long sequential loops of a small step
function. Calling a CasADi function once per step from Python costs microseconds per call, and
CasADi's own ``mapaccum`` runs in its virtual machine. Here the step function is generated as C by
CasADi, a short driver loop is added, the whole is compiled once with the system's C compiler, and
the shared library is cached on disk (keyed by a hash of its source), so a given model compiles once
per machine. Without a C compiler (or with ``SWINGUP_NO_COMPILE=1``) the same loop runs in CasADi's
``mapaccum``: identical results, slower.

The cache runs code, so it trusts only what the user built: private folders (0700), libraries with a
SHA-256 record written at build time, checked (owner, mode, no links, size, hash) before loading, and
loaded from a private copy of exactly the bytes that were checked. Every fault of the cache or of the
compiler falls back to a private folder or to the VM with one warning; see :func:`load_library`.

Layout conventions: the step function's input 0 and output 0 are the carried state (a column);
every other input is either per-step (an array of shape ``(n_steps, size)``) or constant (shape
``(size,)``); every other output is per-step. Matrices are flattened column-major, as CasADi does.
A per-step input whose rows are contiguous is read in place whatever its row stride (a reversed or
strided view costs no copy).
"""

from __future__ import annotations

import atexit
import ctypes
import errno
import hashlib
import hmac
import json
import logging
import os
import platform
import shutil
import stat
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path

from .._util.files import atomic_write_bytes, atomic_write_text
from .compiler import _cc_words, arch_flags, compile_timeout, find_c_compiler, run_compiler

log = logging.getLogger(__name__)


#: Compile timeout in seconds when ``$SWINGUP_COMPILE_TIMEOUT`` is not set.
_VERSION_TIMEOUT = 30.0  # at most this long for ``cc --version``
_SIDECAR_MAX = 4096  # bytes: a hash record is a short JSON object
# how a shared library starts: ELF, Mach-O (both byte orders, 32/64 bit), universal Mach-O, PE
_LIBRARY_MAGIC = (b"\x7fELF", b"\xcf\xfa\xed\xfe", b"\xce\xfa\xed\xfe", b"\xfe\xed\xfa\xcf", b"\xfe\xed\xfa\xce", b"\xca\xfe\xba\xbe", b"MZ")
_GROUP_OTHER_WRITE = stat.S_IWGRP | stat.S_IWOTH

_lock = threading.RLock()  # the process's state (_state)
_lib_locks: dict[str, threading.Lock] = {}  # one per library file: its check and its build


def _after_fork_in_child() -> None:
    """A forked child starts with fresh locks (a build thread of the parent does not exist there)."""
    global _lock
    _lock = threading.RLock()
    _lib_locks.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def _lib_lock(lib: Path) -> threading.Lock:
    """The lock of one library file: different libraries are checked and built concurrently."""
    with _lock:
        return _lib_locks.setdefault(str(lib), threading.Lock())


class _State:
    """What this process has learnt about compiling; one object, so that it can be reset as a whole."""

    def __init__(self) -> None:
        self.warned: set[str] = set()  # causes already reported with a warning
        self.disabled: str | None = None  # why nothing is compiled any more in this process
        self.use_private = False  # the configured cache failed: the private directory is used instead
        self.private: Path | None = None
        self.cc_ids: dict[tuple[str, ...], str | None] = {}
        self.loaded: dict[str, object] = {}  # cache path of a library -> what its loader returned


_state = _State()


class _Refused(Exception):
    """A cached file fails a check (internal; never leaves this module)."""


class _NoRecord(_Refused):
    """A library without a hash record (a build that was interrupted, or a cache of an earlier version)."""


class _LoadFailed(Exception):
    """The loader did not accept verified bytes (internal)."""


class _CompileFailed(Exception):
    """The compiler exited with an error (internal); the message is its output."""


def _warn(cause: str, msg: str, *args: object) -> None:
    """Log ``msg`` as a warning the first time ``cause`` occurs in this process, later at info level."""
    with _lock:
        first = cause not in _state.warned
        _state.warned.add(cause)
    log.log(logging.WARNING if first else logging.INFO, msg, *args)


def _fault(cause: str, msg: str, *args: object) -> None:
    """A fault of the compiler or of every place to build in: warn once, compile nothing more in this process."""
    _warn(cause, msg + "; the compiled loops run in CasADi's VM for the rest of this run (same results, slower)", *args)
    with _lock:
        _state.disabled = cause


def cache_dir() -> Path:
    """Where compiled loops are kept (``$SWINGUP_CACHE_DIR/native``, else ``~/.cache/swingup/native``).

    ``$XDG_CACHE_HOME`` replaces ``~/.cache`` when it is set. The location is the configured one;
    a location that fails the checks of :func:`load_library` is not used (see there).
    """
    return _cache_location()[1]


def _cache_location() -> tuple[Path, Path]:
    """The user's base folder and the cache in it; the checks cover the base and everything below it."""
    env = os.environ.get("SWINGUP_CACHE_DIR")
    if env:
        base = Path(env).expanduser()
        return base, base / "native"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base, base / "swingup" / "native"


def _compiler() -> list[str] | None:
    """The compiler for the compiled loops, or ``None`` (none found, ``SWINGUP_NO_COMPILE=1``, or an earlier fault)."""
    if os.environ.get("SWINGUP_NO_COMPILE", "") not in ("", "0") or _state.disabled is not None:
        return None
    if not hasattr(os, "geteuid"):
        log.info("compiled loops need POSIX file ownership checks; the loops run in CasADi's VM")
        return None
    cc = find_c_compiler()
    env = os.environ.get("CC", "").strip()
    words = _cc_words()
    if env and not (words and shutil.which(words[0])):
        instead = f"compiling with {cc[0]} instead" if cc else "set CC to an installed C compiler"
        _warn("cc-missing", "$CC (%s) is not found; %s", env, instead)
    if cc is None:
        _warn(
            "no-compiler",
            "no C compiler found (install cc, gcc or clang, or set CC): the compiled loops run in CasADi's VM (same results, slower)",
        )
    return cc


def compiler_available() -> bool:
    """Whether a C compiler is found (and compilation is not disabled)."""
    return _compiler() is not None


def _compiler_id(cc: list[str]) -> str | None:
    """What identifies the compiler's output: its first ``--version`` line and the machine (memoised).

    ``None`` (after one warning) if the compiler cannot be run or does not answer in time.
    """
    key = tuple(cc)
    if key not in _state.cc_ids:
        limit = min(_VERSION_TIMEOUT, compile_timeout())
        ident: str | None
        try:
            out = run_compiler([*cc, "--version"], timeout=limit).stdout
        except subprocess.TimeoutExpired:
            _fault(
                "compiler-hang", "the C compiler %s did not answer '--version' within %g s (set CC to a working compiler)", cc[0], limit
            )
            ident = None
        except OSError as exc:
            _fault("compiler-run", "the C compiler %s cannot be run (%s; set CC to a working compiler)", cc[0], exc.strerror or exc)
            ident = None
        else:
            version = out.splitlines()[0] if out else ""
            ident = f"{' '.join(cc)}|{version}|{platform.machine()}|{platform.system()}"
        _state.cc_ids[key] = ident
    return _state.cc_ids[key]


def _mkdir_private(path: Path) -> None:
    """``mkdir`` with mode 0700 whatever the umask (an existing folder is left to the checks)."""
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        return
    os.chmod(path, 0o700)


def _unsafe_dir(path: Path, st: os.stat_result, *, leaf: bool) -> str | None:
    """Why a folder of the cache is unsafe, or ``None``.

    Refused: a symbolic link (below the base), owned by someone other than the user or root, writable
    by group or others (the cache folder itself in any case, a folder above it unless it has the
    sticky bit, as ``/tmp`` has). A path that is not a folder raises ``NotADirectoryError``.
    """
    if stat.S_ISLNK(st.st_mode):
        return f"{path} is a symbolic link"
    if not stat.S_ISDIR(st.st_mode):
        raise NotADirectoryError(errno.ENOTDIR, "not a directory", str(path))
    if st.st_uid not in (os.geteuid(), 0):
        return f"{path} is owned by uid {st.st_uid}, not by you (uid {os.geteuid()})"
    if st.st_mode & _GROUP_OTHER_WRITE and (leaf or not st.st_mode & stat.S_ISVTX):
        return f"{path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def _configured_cache() -> Path | None:
    """The configured cache, created (0700) and checked; ``None`` after one warning if it is unsafe or unusable.

    The base folder (``$SWINGUP_CACHE_DIR``, ``$XDG_CACHE_HOME`` or ``~/.cache``) is resolved once
    (symbolic links in the user's own path are allowed); it and every folder below it down to the
    cache are then checked without following links, so nobody but the user (and root) can add,
    replace or rename anything in them.
    """
    try:
        base, leaf = _cache_location()
        real = Path(os.path.realpath(base))
        missing = [p for p in (real, *real.parents) if not os.path.lexists(p)]
        for p in reversed(missing):
            _mkdir_private(p)
        chain = [real]
        for part in leaf.relative_to(base).parts:
            chain.append(chain[-1] / part)
        for i, p in enumerate(chain):
            if i and not os.path.lexists(p):
                _mkdir_private(p)
            st = os.stat(p) if i == 0 else os.lstat(p)
            why = _unsafe_dir(p, st, leaf=i == len(chain) - 1)
            if why is not None:
                _warn(
                    "cache-unsafe",
                    "the compile cache %s is not used: %s; make that directory yours and not writable by others (chmod 700), "
                    "or set SWINGUP_CACHE_DIR to a private directory. Compiling into a private temporary directory for this run",
                    leaf,
                    why,
                )
                return None
        target = chain[-1]
        if not os.access(target, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, "not writable", str(target))
        return target
    except (OSError, RuntimeError) as exc:
        where = getattr(exc, "filename", None) or ""
        _warn(
            "cache-unusable",
            "the compile cache cannot be used (%s%s%s; set SWINGUP_CACHE_DIR to a writable directory); compiling into a private "
            "temporary directory for this run",
            where,
            ": " if where else "",
            getattr(exc, "strerror", None) or exc,
        )
        return None


def _private_cache() -> Path | None:
    """A folder of this process only (``mkdtemp``, 0700, removed at exit); ``None`` after a warning if none can be made."""
    with _lock:
        if _state.private is None:
            try:
                path = Path(tempfile.mkdtemp(prefix="swingup-native-"))
                os.chmod(path, 0o700)
            except OSError as exc:
                _fault("private-unusable", "no private directory can be made for compiling (%s)", exc.strerror or exc)
                return None
            atexit.register(shutil.rmtree, path, True)
            _state.private = path
        return _state.private


def _workdir() -> Path | None:
    """Where to find and build libraries: the configured cache if safe and usable, else the private folder."""
    if not _state.use_private:
        target = _configured_cache()
        if target is not None:
            return target
        _state.use_private = True
    return _private_cache()


def _sidecar(lib: Path) -> Path:
    """The hash record of a library: ``name.so.json``."""
    return lib.with_name(lib.name + ".json")


def _read_private(path: Path, limit: int) -> bytes:
    """The bytes of a file that only the user can have written; at most ``limit`` (one more shows a larger file).

    Refused: a symbolic link, not a regular file, another owner, writable by group or others. The
    checks are made on the open descriptor (``O_NOFOLLOW``, ``fstat``) and the bytes are read from it,
    so they are the bytes of the file that was checked.

    Raises
    ------
    FileNotFoundError
        No such file (a cache miss).
    _Refused
        The file fails a check.
    """
    if stat.S_ISLNK(os.lstat(path).st_mode):
        raise _Refused(f"{path.name} is a symbolic link")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except PermissionError:
        raise _Refused(f"{path.name} cannot be read") from None
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.EMLINK):
            raise _Refused(f"{path.name} is a symbolic link") from None
        raise
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _Refused(f"{path.name} is not a regular file")
        if st.st_uid != os.geteuid():
            raise _Refused(f"{path.name} is owned by uid {st.st_uid}, not by you (uid {os.geteuid()})")
        if st.st_mode & _GROUP_OTHER_WRITE:
            raise _Refused(f"{path.name} is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o})")
        return fh.read(limit + 1)


def _read_verified(lib: Path) -> bytes:
    """The bytes of a cached library that passes every check (see :func:`load_library`).

    Raises
    ------
    FileNotFoundError
        The library is not there.
    _Refused
        It, or its hash record, fails a check.
    """
    os.lstat(lib)  # a miss raises FileNotFoundError here, before the hash record is looked at
    try:
        raw = _read_private(_sidecar(lib), _SIDECAR_MAX)
    except FileNotFoundError:
        raise _NoRecord("it has no hash record") from None
    try:
        meta = json.loads(raw) if len(raw) <= _SIDECAR_MAX else None
    except ValueError:  # UnicodeDecodeError included
        meta = None
    size, digest = (meta.get("size"), meta.get("sha256")) if isinstance(meta, dict) else (None, None)
    if not isinstance(size, int) or size <= 0 or not isinstance(digest, str):
        raise _Refused("its hash record is not readable")
    data = _read_private(lib, size)
    if len(data) != size:
        raise _Refused(f"it has {len(data)}{'+' if len(data) > size else ''} bytes where {size} were built")
    if not hmac.compare_digest(hashlib.sha256(data).hexdigest(), digest):
        raise _Refused("its SHA-256 differs from the one recorded when it was built")
    return data


def _compile_into(where: Path, lib: Path, src: str, prefix: str, cc: list[str], flags: list[str], cc_id: str) -> bytes | None:
    """Build ``lib`` in ``where`` and record its hash; its bytes, or ``None`` after a compiler fault.

    The compiler writes into a private temporary folder; the library is then written atomically
    (mode 0600) and its hash record after it (atomically too), so a reader sees either no library,
    or a library with a record that matches it, or (only while a build is replacing a bad file) a
    mismatch, which is rebuilt.

    Raises
    ------
    _CompileFailed
        The compiler reported an error.
    OSError
        Writing into ``where`` failed (read-only, full, ...).
    """
    with tempfile.TemporaryDirectory(prefix=".build-", dir=where, ignore_cleanup_errors=True) as tmp:
        _write_new(Path(tmp) / f"{prefix}.c", src.encode())
        out = Path(tmp) / lib.name
        limit = compile_timeout()
        started = time.perf_counter()
        try:
            proc = run_compiler([*cc, *flags, f"{prefix}.c", "-o", out.name, "-lm"], timeout=limit, cwd=tmp)
        except subprocess.TimeoutExpired:
            _fault(
                "compiler-hang",
                "the C compiler %s did not finish within %g s (raise SWINGUP_COMPILE_TIMEOUT, or set CC to a working compiler)",
                cc[0],
                limit,
            )
            return None
        except OSError as exc:
            _fault("compiler-run", "the C compiler %s cannot be run (%s; set CC to a working compiler)", cc[0], exc.strerror or exc)
            return None
        if proc.returncode != 0:
            code = _disk_fault(proc.stderr)
            if code is not None:  # the folder, not the source: the caller moves to the private folder
                raise OSError(code, os.strerror(code), str(where))
            raise _CompileFailed(proc.stderr[-2000:])
        try:
            data = out.read_bytes() if out.is_file() else b""
        except OSError:
            data = b""
        if not data.startswith(_LIBRARY_MAGIC):
            _fault(
                "compiler-output", "the C compiler %s exited without error but wrote no shared library (set CC to a C compiler)", cc[0]
            )
            return None
    atomic_write_bytes(lib, data, perms=0o600)
    record = {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data), "compiler": cc_id, "flags": flags}
    atomic_write_text(_sidecar(lib), json.dumps(record, indent=1) + "\n", perms=0o600)
    log.info("compiled %s into %s in %.2f s", prefix, lib, time.perf_counter() - started)
    return data


_DISK_FAULTS = tuple(getattr(errno, name) for name in ("ENOSPC", "EDQUOT", "EROFS") if hasattr(errno, name))


def _disk_fault(stderr: str) -> int | None:
    """The ``errno`` of a compiler that failed because it could not write its output (a full disk,
    a quota, a read-only folder: its message names the system's error text), else ``None``."""
    for code in _DISK_FAULTS:
        if os.strerror(code) in stderr:
            return code
    return None


def _write_new(path: Path, data: bytes) -> None:
    """Write a new file (``O_EXCL``, no link followed, mode 0600)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)


def _load_copy(data: bytes, name: str, where: Path, loader: Callable[[str], object]) -> object:
    """``loader(path)`` of a private copy of verified bytes; the copy is removed once loaded.

    The copy is a new file (``O_EXCL``) in a new 0700 folder, so what the dynamic loader maps is
    exactly the bytes that were hashed, whatever happens to the cached file meanwhile (a later
    truncation of it cannot fault the mapped code). Unlinking a loaded library is safe on POSIX.

    Raises
    ------
    _LoadFailed
        ``loader`` refused the bytes.
    OSError
        The copy could not be written.
    """
    folder = tempfile.mkdtemp(prefix=".load-", dir=where)
    path = Path(folder) / name
    try:
        _write_new(path, data)
        try:
            return loader(str(path))
        except (OSError, RuntimeError, AttributeError) as exc:
            raise _LoadFailed(str(exc)) from None
    finally:
        path.unlink(missing_ok=True)
        os.rmdir(folder)


def _ensure(src: str, prefix: str, opt: str, loader: Callable[[str], object] | None) -> tuple[Path, object] | None:
    """The cached library for ``src`` (verified, built if needed) and, with a ``loader``, what it returns."""
    cc = _compiler()
    if cc is None:
        return None
    cc_id = _compiler_id(cc)
    if cc_id is None:
        return None
    base = [opt, "-fPIC", "-shared", "-std=c99"]
    arch = arch_flags()
    candidates = [base + arch, base] if arch else [base]
    rebuild = False
    for _ in range(3):  # at most a write fault (moving to the private folder) and a rebuild of a cached file
        where = _workdir()
        if where is None:
            return None
        try:
            got = _ensure_in(where, src, prefix, cc, cc_id, candidates, rebuild)
            if got is None:
                return None
            lib, data, fresh = got
            if loader is None:
                return lib, None
            if data is None:  # loaded before in this process
                return lib, _state.loaded[str(lib)]
            try:
                obj = _load_copy(data, lib.name, where, loader)
            except _LoadFailed as exc:
                if fresh:
                    _fault("load-failed", "the freshly compiled library %s does not load (%s)", lib, exc)
                    return None
                _warn("cache-refused", "the cached library %s does not load (%s); rebuilding it", lib, exc)
                rebuild = True
                continue
            with _lock:
                _state.loaded[str(lib)] = obj
            return lib, obj
        except OSError as exc:
            if _state.use_private:
                _fault("private-write", "cannot write into the private compile directory %s (%s)", where, exc.strerror or exc)
                return None
            _warn(
                "cache-write",
                "cannot write into the compile cache %s (%s; free space or fix its permissions, or set SWINGUP_CACHE_DIR); "
                "compiling into a private temporary directory for this run",
                where,
                exc.strerror or exc,
            )
            _state.use_private = True
    return None


def _ensure_in(
    where: Path, src: str, prefix: str, cc: list[str], cc_id: str, candidates: list[list[str]], rebuild: bool
) -> tuple[Path, bytes | None, bool] | None:
    """The library in ``where``: ``(path, verified bytes or None if loaded before, freshly built)``, or ``None``.

    ``rebuild`` builds even if a cached file passes the checks.
    """
    for attempt, flags in enumerate(candidates, start=1):
        key = hashlib.sha256((src + " ".join(flags) + cc_id).encode()).hexdigest()[:20]
        lib = where / f"{prefix}_{key}.so"
        with _lib_lock(lib):
            if not rebuild:
                if str(lib) in _state.loaded:
                    return lib, None, False
                try:
                    return lib, _read_verified(lib), False
                except FileNotFoundError:
                    pass
                except _NoRecord:
                    log.info("the cached library %s has no hash record; rebuilding it", lib)
                except _Refused as why:
                    _warn("cache-refused", "the cached library %s is not loaded: %s; rebuilding it", lib, why)
            try:
                data = _compile_into(where, lib, src, prefix, cc, flags, cc_id)
            except _CompileFailed as exc:
                if attempt < len(candidates):
                    log.info("compiling %s with %s failed, retrying without", prefix, " ".join(flags[len(candidates[-1]) :]))
                    continue
                _warn("compile-error", "compiling %s failed, it runs in CasADi's VM (same results, slower): %s", prefix, exc)
                return None
            return None if data is None else (lib, data, True)
    return None


def compile_library(src: str, prefix: str, *, opt: str = "-O2") -> Path | None:
    """Make sure the compile cache holds a verified library of C source ``src``; its path, or ``None``.

    The file name holds a hash of the source, the flags, the compiler's identity and the machine, so a
    cache shared by several machines (a cluster's home folder) never hands one a library built for
    another. A cached file that fails a check of :func:`load_library` is rebuilt. The CPU flags of
    :func:`_arch_flags` are dropped if the compiler refuses them. To run the code, use
    :func:`load_library`, which loads exactly the bytes it verified; this function is for tools and
    tests that inspect the cache.

    Parameters
    ----------
    src : str
        C source.
    prefix : str
        Start of the file name.
    opt : str
        Optimisation flag.

    Returns
    -------
    Path or None
        ``None`` without a (working) compiler or place to build; the reason is logged once.
    """
    got = _ensure(src, prefix, opt, None)
    return None if got is None else got[0]


def compile_in_background(src: str, prefix: str, *, opt: str = "-O2") -> Future[Path | None]:
    """Start :func:`compile_library` in a thread of its own; its future.

    The compiler is a separate process, so the caller goes on working (solving a trajectory) while
    it runs; a later :func:`load_library` of the same source waits for the build and loads the
    verified file, with every check as usual. Different libraries are built concurrently. The
    thread is not a daemon: the interpreter waits for a build at exit rather than leave it half done.
    """
    fut: Future[Path | None] = Future()

    def work() -> None:
        try:
            fut.set_result(compile_library(src, prefix, opt=opt))
        except BaseException as exc:  # noqa: BLE001 - handed to whoever waits
            fut.set_exception(exc)

    threading.Thread(target=work, name=f"swingup-compile-{prefix}").start()
    return fut


def load_library(src: str, prefix: str, *, opt: str = "-O2", loader: Callable[[str], object] = ctypes.CDLL) -> object | None:
    """Compile C source once per machine (cached) and load it with ``loader``; ``None`` means: use the VM.

    Guarantees:

    * The cache folder and every folder the cache creates are 0700 whatever the umask. The base
      (``$SWINGUP_CACHE_DIR``, ``$XDG_CACHE_HOME`` or ``~/.cache``) and every folder below it must be
      the user's (or root's) and not writable by group or others (a folder above the cache itself may
      be, with the sticky bit). Otherwise, or if the cache cannot be created or written (read-only,
      full disk, a file in the way), a private folder of this process (``mkdtemp``, removed at exit) is
      used, after one warning that says why; if that fails too, the VM.
    * A library is built in a private temporary folder, written atomically (mode 0600), and followed
      by its hash record ``name.so.json`` (SHA-256 and size), written atomically after it.
    * Before loading, the library and its record must be regular files (symbolic links are refused,
      ``O_NOFOLLOW``), owned by the user and not writable by group or others; the library's size and
      SHA-256 must match the record. The bytes are read once from the checked descriptor, hashed, and
      exactly those bytes are written to a new file (``O_EXCL``) in a new 0700 folder, which is what
      ``loader`` opens (then it is removed). So the check and the load concern the same bytes: what
      is mapped cannot change under the process, even if the cached file is replaced or truncated
      meanwhile (a truncated mapped file would kill it with SIGBUS), and both :class:`ctypes.CDLL`
      and CasADi's importer can open it by an ordinary path. A library that fails a check is rebuilt
      (replacing the bad file atomically); one that passes them but does not load is rebuilt once.
    * Compiler faults (none found, cannot be run, does not finish within
      ``$SWINGUP_COMPILE_TIMEOUT`` seconds, where it is killed, exits 0 without writing a library)
      and a fresh library that does not load give one warning per cause and process, and ``None``
      from then on. A compiler error gives one warning and ``None`` for that source.

    Parameters
    ----------
    src : str
        C source.
    prefix : str
        Start of the file name.
    opt : str
        Optimisation flag.
    loader : callable
        Opens a library by path (default :class:`ctypes.CDLL`); may raise ``OSError`` or
        ``RuntimeError`` for a file it does not accept. What it returns is kept per library, so a
        library is loaded once per process.

    Returns
    -------
    object or None
        What ``loader`` returned.
    """
    got = _ensure(src, prefix, opt, loader)
    return None if got is None else got[1]


