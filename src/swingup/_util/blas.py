"""BLAS threads off for the small matrices of the method (internal)."""

from __future__ import annotations

import ctypes
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_blas_lock = threading.Lock()
_blas_setters: list = []
_blas_scanned_at = -1  # len(sys.modules) at the last scan: new imports may load new libraries


def _openblas_local_setters() -> list:
    """``openblas_set_num_threads_local`` of every OpenBLAS loaded in the process (Linux; else empty)."""
    global _blas_setters, _blas_scanned_at
    with _blas_lock:
        if _blas_scanned_at != len(sys.modules):
            _blas_scanned_at = len(sys.modules)
            found = []
            try:
                paths = sorted(
                    {ln.split()[-1] for ln in Path("/proc/self/maps").read_text().splitlines() if "openblas" in ln.lower() and "/" in ln}
                )
            except OSError:
                paths = []
            for path in paths:
                try:
                    fn = ctypes.CDLL(path).openblas_set_num_threads_local
                except (OSError, AttributeError):
                    continue
                fn.restype = ctypes.c_int
                fn.argtypes = [ctypes.c_int]
                found.append(fn)
            _blas_setters = found
        return _blas_setters


@contextmanager
def single_thread_blas() -> Iterator[None]:
    """Run the enclosed BLAS/LAPACK calls on the calling thread only (OpenBLAS; otherwise a no-op).

    The CARE and the weight checks work on matrices of a few rows, where OpenBLAS's worker threads
    cost more than they save: waking them takes longer than the work, and after a call they keep
    spinning for a while, taking a core from the compiled loops that follow (badly so on a loaded
    two-core machine). The limit is OpenBLAS's thread-local one, so other threads are not affected;
    the previous value is restored on exit. Results are the same: the arithmetic per element does not
    depend on the number of threads.
    """
    setters = _openblas_local_setters()
    old = [fn(1) for fn in setters]
    try:
        yield
    finally:
        for fn, n in zip(setters, old, strict=True):
            fn(n)


