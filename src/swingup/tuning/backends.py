"""Where candidate evaluations run: in this process, in a local process pool, or on a Dask cluster.

Every backend runs ``fn(evaluator, arg)`` for a list of arguments and returns the results **in the
order of the arguments**, whatever order they finish in, so a search is deterministic for a given
seed on every backend. ``fn`` must be a module-level function. The evaluator is shipped to each
worker once (:meth:`Evaluator.to_bytes`); a worker keeps it in a per-process cache keyed by a hash
of its bytes.

* :class:`SerialBackend`: in this process.
* :class:`ProcessBackend`: ``concurrent.futures.ProcessPoolExecutor`` (``spawn`` start method;
  each worker limits its BLAS to one thread).
* :class:`DaskBackend`: a ``dask.distributed`` cluster given by its scheduler address (or a
  ``Client``); the evaluator is scattered to every worker with ``broadcast=True``.
"""

from __future__ import annotations

import abc
import contextlib
import multiprocessing
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from ..errors import ConfigError
from .evaluator import Evaluator, token

Task = Callable[[Evaluator, Any], Any]

_CACHE: dict[str, Evaluator] = {}
_CACHE_LOCK = threading.Lock()
_WORKER_TOKEN: list[str] = []


def default_workers() -> int:
    """The number of CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - non-Linux
        return max(1, os.cpu_count() or 1)


def _cached(tok: str, payload: bytes | None) -> Evaluator:
    with _CACHE_LOCK:
        ev = _CACHE.get(tok)
        if ev is None:
            if payload is None:  # pragma: no cover - defensive
                raise ConfigError("internal: the worker has no evaluator")
            ev = Evaluator.from_bytes(payload)
            _CACHE.clear()  # one search at a time per worker
            _CACHE[tok] = ev
        return ev


class Backend(abc.ABC):
    """Runs tasks on an evaluator; a context manager that releases its workers."""

    workers: int = 1

    @abc.abstractmethod
    def map(self, fn: Task, args: Sequence[Any]) -> list[Any]:
        """``[fn(evaluator, a) for a in args]``, possibly in parallel, in order."""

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

    def __init__(self, evaluator: Evaluator) -> None:
        self.evaluator = evaluator
        self.workers = 1

    def map(self, fn: Task, args: Sequence[Any]) -> list[Any]:
        return [fn(self.evaluator, a) for a in args]

    def describe(self) -> str:
        return "serial (1 process)"


def _init_process(payload: bytes) -> None:
    tok = token(payload)
    _cached(tok, payload)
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
    evaluator : Evaluator
    workers : int, optional
        Number of processes (default: the CPUs available).
    """

    def __init__(self, evaluator: Evaluator, workers: int | None = None) -> None:
        self.workers = int(workers or default_workers())
        if self.workers < 1:
            raise ConfigError(f"workers must be at least 1, got {workers}")
        payload = evaluator.to_bytes()
        ctx = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers, mp_context=ctx, initializer=_init_process, initargs=(payload,)
        )

    def map(self, fn: Task, args: Sequence[Any]) -> list[Any]:
        return list(self._pool.map(_run_in_process, [(fn, a) for a in args]))

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> str:
        return f"{self.workers} local processes"


def _run_on_dask(arg: Any, fn: Task, tok: str, payload: bytes) -> Any:
    return fn(_cached(tok, payload), arg)


class DaskBackend(Backend):
    """A ``dask.distributed`` cluster.

    Parameters
    ----------
    evaluator : Evaluator
    scheduler : str or distributed.Client
        The scheduler's address (``tcp://host:8786``) or a connected client (not closed here).
    """

    def __init__(self, evaluator: Evaluator, scheduler: Any) -> None:
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - optional dependency
            raise ConfigError("a Dask scheduler needs the 'dask[distributed]' package (pip install 'swingup[dask]')") from exc
        if isinstance(scheduler, Client):
            self._client, self._own = scheduler, False
        else:
            try:
                self._client, self._own = Client(str(scheduler), timeout=30), True
            except (OSError, TimeoutError) as exc:
                raise ConfigError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}") from exc
        payload = evaluator.to_bytes()
        self._token = token(payload)
        self._payload = self._client.scatter(payload, broadcast=True, hash=False)
        info = self._client.scheduler_info()
        self.workers = max(1, sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values()))

    def map(self, fn: Task, args: Sequence[Any]) -> list[Any]:
        futures = self._client.map(_run_on_dask, list(args), fn=fn, tok=self._token, payload=self._payload, pure=False)
        return list(self._client.gather(futures))

    def close(self) -> None:
        with contextlib.suppress(Exception):  # pragma: no cover - best effort on a closing cluster
            self._client.cancel(self._payload)
        if self._own:
            self._client.close()

    def describe(self) -> str:
        return f"Dask cluster ({self.workers} threads)"


def make_backend(evaluator: Evaluator, *, workers: int | None = None, scheduler: Any = None) -> Backend:
    """The backend for the options: ``scheduler`` -> Dask; ``workers == 1`` -> serial; else a process pool."""
    if scheduler is not None:
        return DaskBackend(evaluator, scheduler)
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise ConfigError(f"workers must be at least 1, got {workers}")
    if n == 1:
        return SerialBackend(evaluator)
    return ProcessBackend(evaluator, n)
