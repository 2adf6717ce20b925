"""The system's C compiler: which one, with which flags, killed after a timeout (internal)."""

from __future__ import annotations

import math
import os
import platform
import shlex
import shutil
import signal
import subprocess
from collections.abc import Sequence
from pathlib import Path

from ..errors import ConfigError

DEFAULT_COMPILE_TIMEOUT = 120.0
"""Seconds a compilation may take unless ``$SWINGUP_COMPILE_TIMEOUT`` says otherwise."""


def compile_timeout() -> float:
    """Seconds a compilation may take (``$SWINGUP_COMPILE_TIMEOUT``, default 120).

    Raises
    ------
    ConfigError
        The variable is set but is not a positive number.
    """
    raw = os.environ.get("SWINGUP_COMPILE_TIMEOUT", "").strip()
    if not raw:
        return DEFAULT_COMPILE_TIMEOUT
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"SWINGUP_COMPILE_TIMEOUT must be a positive number of seconds, got {raw!r}")
    return value


def run_compiler(
    cmd: Sequence[str], *, timeout: float | None = None, cwd: str | os.PathLike[str] | None = None
) -> subprocess.CompletedProcess:
    """Run a compiler command; after ``timeout`` seconds it is killed with everything it started.

    The command runs in a session of its own, so the kill reaches the compiler's own children (``cc1``,
    ``as``, a script's ``sleep``) that would otherwise keep its output pipes open.

    Parameters
    ----------
    cmd : sequence of str
        The command.
    timeout : float, optional
        Seconds (default :func:`compile_timeout`).
    cwd : path-like, optional
        The working folder.

    Returns
    -------
    subprocess.CompletedProcess
        With ``stdout`` and ``stderr`` as text.

    Raises
    ------
    subprocess.TimeoutExpired
        The command did not finish in time (it has been killed).
    OSError
        The command could not be started.
    """
    limit = compile_timeout() if timeout is None else timeout
    proc = subprocess.Popen(
        list(cmd),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
        cwd=cwd,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=limit)
    except BaseException:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (AttributeError, OSError):
            proc.kill()
        for pipe in (proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
        proc.wait()
        raise
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def _cc_words() -> list[str]:
    """``$CC`` split into words (empty if unset or not parseable)."""
    try:
        return shlex.split(os.environ.get("CC", ""))
    except ValueError:
        return []


def find_c_compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` if set and found, else ``cc``, ``gcc`` or ``clang``; ``None`` if none.

    Returns
    -------
    list of str or None
        The compiler command split into words (``$CC`` may carry flags).
    """
    words = _cc_words()
    if words and shutil.which(words[0]):
        return [shutil.which(words[0]) or words[0], *words[1:]]
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return [path]
    return None


_arch: list[list[str]] = []


def arch_flags() -> list[str]:
    """``-mavx`` where the CPU (x86-64, as Linux reports it) has AVX, else nothing; found once.

    VEX-encoded code, and the compiler's straight-line vectorisation with four doubles a register:
    the Riccati step of the triple pendulum runs twice as fast. AVX has no fused multiply-add (that is
    FMA, not enabled), and ``-ffp-contract=off`` forbids contracting anyway, so every operation is
    rounded as before: the results are the same to the last bit.
    """
    if not _arch:
        flags: list[str] = []
        if platform.machine().lower() in ("x86_64", "amd64"):
            try:
                info = Path("/proc/cpuinfo").read_text(errors="replace")
            except OSError:
                info = ""
            for line in info.splitlines():
                if line.startswith("flags"):
                    if "avx" in line.split(":", 1)[1].split():
                        flags = ["-mavx", "-ffp-contract=off"]
                    break
        _arch.append(flags)
    return _arch[0]
