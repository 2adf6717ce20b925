"""Keep the BLAS of the evaluating process single-threaded (internal).

One evaluation does a CARE on a 2N+2 state system and a few small matrix products; a multi-threaded
OpenBLAS gains nothing there and, on a loaded machine, waking its threads costs milliseconds per call
(measured: the CARE of the paper's case took 10-25 ms with the default thread pool and 0.5 ms with
one thread). The search parallelises over processes instead, so each process uses one BLAS thread.

``threadpoolctl`` is used when it is installed; otherwise the OpenBLAS libraries already loaded in the
process (numpy's and scipy's) are found in ``/proc/self/maps`` and their ``set_num_threads`` entry
points are called directly. Where neither works the limiter is a no-op (results are the same, only
slower).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
from typing import Any, Callable, Iterator

__all__ = ["blas_threads", "limit_blas_threads"]

_TPC: list[Any] = []


def _threadpoolctl() -> Any:
    """``threadpoolctl.threadpool_limits`` if installed, else ``None`` (looked up once)."""
    if not _TPC:
        try:
            from threadpoolctl import threadpool_limits  # type: ignore[import-not-found]
        except ImportError:
            threadpool_limits = None
        _TPC.append(threadpool_limits)
    return _TPC[0]

_SET = ("openblas_set_num_threads", "scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads")
_GET = ("openblas_get_num_threads", "scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads")


_HANDLES: list[tuple[Callable[[int], None], Callable[[], int]]] | None = None


def _openblas_handles() -> list[tuple[Callable[[int], None], Callable[[], int]]]:
    """The ``(set, get)`` thread-count functions of the loaded OpenBLAS libraries (found once)."""
    global _HANDLES
    if _HANDLES is None:
        _HANDLES = _find_openblas()
    return _HANDLES


def _find_openblas() -> list[tuple[Callable[[int], None], Callable[[], int]]]:
    paths: set[str] = set()
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                parts = line.split()
                if len(parts) >= 6 and "openblas" in os.path.basename(parts[-1]).lower():
                    paths.add(parts[-1])
    except OSError:
        return []
    out = []
    for p in sorted(paths):
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        setter = next((getattr(lib, s) for s in _SET if hasattr(lib, s)), None)
        getter = next((getattr(lib, g) for g in _GET if hasattr(lib, g)), None)
        if setter is not None and getter is not None:
            setter.argtypes = [ctypes.c_int]
            getter.restype = ctypes.c_int
            out.append((setter, getter))
    return out


@contextlib.contextmanager
def blas_threads(n: int = 1) -> Iterator[None]:
    """Limit the BLAS thread pools of this process to ``n`` threads inside the block."""
    if _threadpoolctl() is not None:
        with _threadpoolctl()(limits=n, user_api="blas"):  # type: ignore[misc]
            yield
        return
    handles = _openblas_handles()
    previous = []
    for setter, getter in handles:
        previous.append((setter, int(getter())))
        setter(int(n))
    try:
        yield
    finally:
        for setter, prev in previous:
            setter(prev)


def limit_blas_threads(n: int = 1) -> None:
    """Limit the BLAS thread pools of this process for good (worker processes)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", str(n))
    os.environ.setdefault("OMP_NUM_THREADS", str(n))
    if _threadpoolctl() is not None:
        _threadpoolctl()(limits=n, user_api="blas")
        return
    for setter, _ in _openblas_handles():
        setter(int(n))
