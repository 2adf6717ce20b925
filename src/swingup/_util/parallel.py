"""Where independent tasks run: in this process, in a local process pool, or on a Dask cluster.

A backend runs ``fn(context, arg)`` for a list of arguments and returns the results **in the order
of the arguments**, whatever order they finish in, so a caller is deterministic on every backend.
``fn`` must be a module-level function. The context (the weight tuning's evaluator, the multi-start's
problem) is shipped to each worker once as bytes with a module-level ``load(bytes) -> context``; a
worker keeps it in a per-process cache keyed by a hash of the bytes.

* :class:`SerialBackend`: in this process, on the context itself.
* :class:`ProcessBackend`: ``concurrent.futures.ProcessPoolExecutor`` (``spawn`` start method).
* :class:`DaskBackend`: a ``dask.distributed`` cluster given by its scheduler address (or a
  ``Client``); the payload is scattered to every worker with ``broadcast=True``.
"""

from __future__ import annotations

import abc
import contextlib
import hashlib
import multiprocessing
import os
import re
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from ..errors import ConfigError

Task = Callable[[Any, Any], Any]
Loader = Callable[[bytes], Any]

_CACHE: dict[str, Any] = {}
_CACHE_LOCK = threading.Lock()
_WORKER_TOKEN: list[str] = []


def token(payload: bytes) -> str:
    """A short content hash of a payload."""
    return hashlib.sha1(payload).hexdigest()[:16]


def default_workers() -> int:
    """The number of CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def check_workers(workers: object) -> int:
    """``workers`` as an ``int`` >= 1 (``None``: :func:`default_workers`), else :class:`ConfigError`."""
    if workers is None:
        return default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers must be at least 1, got {workers!r}")
    return workers


SCHEDULER_SCHEMES: tuple[str, ...] = ("tcp", "tls", "ucx", "ws", "wss")
"""Protocols of a Dask scheduler address (``tcp`` when none is given)."""

_HOST = re.compile(r"[A-Za-z0-9_.-]+|\[[0-9A-Fa-f:.]+\]")


def check_scheduler_address(address: object, what: str = "scheduler address") -> str:
    """A Dask scheduler address: ``"local"`` or ``[PROTOCOL://]HOST:PORT``; else :class:`ConfigError`.

    ``PROTOCOL`` is one of :data:`SCHEDULER_SCHEMES`, ``HOST`` a name, an IPv4 address or an IPv6
    address in brackets, ``PORT`` 1 to 65535. The address is checked before anything runs, so that a
    typo is not found after the design.

    Examples
    --------
    >>> check_scheduler_address("tcp://10.0.0.5:8786")
    'tcp://10.0.0.5:8786'
    >>> check_scheduler_address("10.0.0.5")
    Traceback (most recent call last):
    ...
    swingup.errors.ConfigError: scheduler address '10.0.0.5' has no port; write 'local' or [tcp://]HOST:PORT, e.g. tcp://127.0.0.1:8786
    """
    form = "write 'local' or [tcp://]HOST:PORT, e.g. tcp://127.0.0.1:8786"
    if not isinstance(address, str):
        raise ConfigError(f"{what} must be a string ('local' or [tcp://]HOST:PORT), got {type(address).__name__}")
    text = address.strip()
    if text == "local":
        return text
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if scheme not in SCHEDULER_SCHEMES:
        raise ConfigError(f"{what} {address!r}: unknown protocol {scheme!r} (valid: {', '.join(SCHEDULER_SCHEMES)}); {form}")
    host, colon, port = rest.rpartition(":")
    if not colon:
        raise ConfigError(f"{what} {address!r} has no port; {form}")
    if _HOST.fullmatch(host) is None:
        raise ConfigError(f"{what} {address!r}: {host!r} is not a host name or address; {form}")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ConfigError(f"{what} {address!r}: the port {port!r} is not a number from 1 to 65535; {form}")
    return text


def _cached(tok: str, payload: bytes | None, load: Loader | None) -> Any:
    with _CACHE_LOCK:
        if tok not in _CACHE:
            if payload is None or load is None:  # pragma: no cover - defensive
                raise ConfigError("internal: the worker has no context")
            ctx = load(payload)
            _CACHE.clear()  # one context at a time per worker
            _CACHE[tok] = ctx
        return _CACHE[tok]


class Backend(abc.ABC):
    """Runs tasks on a context; a context manager that releases its workers."""

    workers: int = 1

    @abc.abstractmethod
    def map(self, fn: Task, args: Sequence[Any]) -> list[Any]:
        """``[fn(context, a) for a in args]``, possibly in parallel, in order."""

    def close(self) -> None:  # noqa: B027 - an optional hook: a backend without workers has nothing to release
        """Release the workers."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> str:
        """A short description for reports."""
        return type(self).__name__


class SerialBackend(Backend):
    """Everything in this process."""

    def __init__(self, context: Any) -> None:
        self.context = context
        self.workers = 1

    def map(self, fn: Task, args: Sequence[Any]) -> list[Any]:
        return [fn(self.context, a) for a in args]

    def describe(self) -> str:
        return "serial (1 process)"


def _init_process(payload: bytes, load: Loader) -> None:
    tok = token(payload)
    _cached(tok, payload, load)
    _WORKER_TOKEN[:] = [tok]


def _run_in_process(item: tuple[Task, Any]) -> Any:
    fn, arg = item
    return fn(_CACHE[_WORKER_TOKEN[0]], arg)


class ProcessBackend(Backend):
    """A local pool of worker processes.

    The workers are started with the ``spawn`` method (no state inherited from a threaded parent),
    so a script that creates a process pool needs the ``if __name__ == "__main__":`` guard, as for
    any ``spawn`` pool; the ``swingup`` command has it.

    Parameters
    ----------
    payload : bytes
        The context, serialised.
    load : callable
        A module-level function ``load(payload) -> context`` (run once in each worker).
    workers : int, optional
        Number of processes (default: the CPUs available).
    """

    def __init__(self, payload: bytes, load: Loader, workers: int | None = None) -> None:
        self.workers = check_workers(workers)
        ctx = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_init_process, initargs=(payload, load))

    def map(self, fn: Task, args: Sequence[Any]) -> list[Any]:
        return list(self._pool.map(_run_in_process, [(fn, a) for a in args]))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> str:
        return f"{self.workers} local processes"


def _run_on_dask(arg: Any, fn: Task, tok: str, payload: bytes, load: Loader) -> Any:
    return fn(_cached(tok, payload, load), arg)


class DaskBackend(Backend):
    """A ``dask.distributed`` cluster.

    Parameters
    ----------
    payload : bytes
    load : callable
        As for :class:`ProcessBackend`.
    scheduler : str or distributed.Client
        The scheduler's address (``tcp://host:8786``; ``"local"``: an in-process cluster of one
        worker) or a connected client (not closed here).
    """

    def __init__(self, payload: bytes, load: Loader, scheduler: Any) -> None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - optional dependency
            raise ConfigError("a Dask scheduler needs the 'dask[distributed]' package (pip install 'swingup[dask]')") from exc
        self._cluster: Any = None
        if isinstance(scheduler, Client):
            self._client, self._own = scheduler, False
        elif scheduler == "local":  # an in-process cluster, for trying a Dask set-up out
            from distributed import LocalCluster

            self._cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
            self._client, self._own = Client(self._cluster), True
        else:
            try:
                self._client, self._own = Client(str(scheduler), timeout=30), True
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}") from exc
        self._token = token(payload)
        self._load = load
        self._payload = self._client.scatter(payload, broadcast=True, hash=False)
        info = self._client.scheduler_info()
        self.workers = max(1, sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values()))

    def map(self, fn: Task, args: Sequence[Any]) -> list[Any]:
        futures = self._client.map(
            _run_on_dask, list(args), fn=fn, tok=self._token, payload=self._payload, load=self._load, pure=False
        )
        return list(self._client.gather(futures))

    def close(self) -> None:
        with contextlib.suppress(Exception):  # pragma: no cover - best effort on a closing cluster
            self._client.cancel(self._payload)
        if self._own:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()

    def describe(self) -> str:
        return f"Dask cluster ({self.workers} threads)"


def make_backend(
    context: Any, dump: Callable[[], bytes], load: Loader, *, workers: int | None = None, scheduler: Any = None
) -> Backend:
    """The backend for the options: ``scheduler`` -> Dask; ``workers == 1`` -> serial; else a process pool.

    Parameters
    ----------
    context : object
        What the tasks run on (used as it is by the serial backend).
    dump : callable
        ``dump() -> bytes``, the context serialised (called only for a pool or a cluster).
    load : callable
        A module-level ``load(bytes) -> context``.
    workers : int, optional
        Processes of a local pool (default: one per CPU).
    scheduler : str or distributed.Client, optional
    """
    if scheduler is not None:
        return DaskBackend(dump(), load, scheduler)
    n = check_workers(workers)
    if n == 1:
        return SerialBackend(context)
    return ProcessBackend(dump(), load, n)
