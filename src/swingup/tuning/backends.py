"""Where candidate evaluations run: in this process, in a local process pool, or on a Dask cluster.

The machinery is :mod:`swingup._util.parallel` (shared with the trajectory multi-start); here the
context of every task is an :class:`Evaluator`. Every backend runs ``fn(evaluator, arg)`` for a list
of arguments and returns the results **in the order of the arguments**, whatever order they finish
in, so a search is deterministic for a given seed on every backend. ``fn`` must be a module-level
function. The evaluator is shipped to each worker once (:meth:`Evaluator.to_bytes`); a worker keeps
it in a per-process cache keyed by a hash of its bytes.

* :class:`SerialBackend`: in this process.
* :class:`ProcessBackend`: ``concurrent.futures.ProcessPoolExecutor`` (``spawn`` start method;
  each worker limits its BLAS to one thread).
* :class:`DaskBackend`: a ``dask.distributed`` cluster given by its scheduler address (or a
  ``Client``); the evaluator is scattered to every worker with ``broadcast=True``.
"""

from __future__ import annotations

from typing import Any

from .._util import parallel
from .._util.parallel import Backend as Backend
from .evaluator import Evaluator


class SerialBackend(parallel.SerialBackend):
    """Everything in this process."""

    def __init__(self, evaluator: Evaluator) -> None:
        super().__init__(evaluator)
        self.evaluator = evaluator


class ProcessBackend(parallel.ProcessBackend):
    """A local pool of worker processes (see :class:`swingup._util.parallel.ProcessBackend`).

    Parameters
    ----------
    evaluator : Evaluator
    workers : int, optional
        Number of processes (default: the CPUs available).
    """

    def __init__(self, evaluator: Evaluator, workers: int | None = None) -> None:
        super().__init__(evaluator.to_bytes(), Evaluator.from_bytes, workers)


class DaskBackend(parallel.DaskBackend):
    """A ``dask.distributed`` cluster.

    Parameters
    ----------
    evaluator : Evaluator
    scheduler : str or distributed.Client
        The scheduler's address (``tcp://host:8786``) or a connected client (not closed here).
    """

    def __init__(self, evaluator: Evaluator, scheduler: Any) -> None:
        super().__init__(evaluator.to_bytes(), Evaluator.from_bytes, scheduler)


def make_backend(evaluator: Evaluator, *, workers: int | None = None, scheduler: Any = None) -> Backend:
    """The backend for the options: ``scheduler`` -> Dask; ``workers == 1`` -> serial; else a process pool."""
    if scheduler is not None:
        return DaskBackend(evaluator, scheduler)
    n = parallel.check_workers(workers)
    if n == 1:
        return SerialBackend(evaluator)
    return ProcessBackend(evaluator, n)
