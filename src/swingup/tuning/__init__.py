"""Optimal choice of the diagonal ``Q`` and ``R`` weights by global search (the paper's Table 1).

* :mod:`~swingup.tuning.cost`: the cost of eq. (23) on a closed-loop run, its definition and parts;
* :mod:`~swingup.tuning.scenarios`: what a candidate is simulated on, :class:`TuningScenario`
  (initial offset, mismatch, a hook for other plant models);
* :mod:`~swingup.tuning.evaluator`: one evaluation (TV-LQR + closed loop) with failure penalties;
* :mod:`~swingup.tuning.backends`: serial, process-pool and Dask execution;
* :mod:`~swingup.tuning.search`: the weight space, the search methods, :func:`tune` and :func:`table_1`;
* :mod:`~swingup.viz.tuning`: Table 1 as CSV and Markdown, the convergence plot.
"""

from .cost import CostDefinition
from .evaluator import Evaluation, Evaluator
from .scenarios import TuningScenario, scenario_set
from .search import SearchOptions, Table1, TuningResult, table_1, tune

__all__ = [
    "tune",
    "table_1",
    "SearchOptions",
    "TuningResult",
    "Table1",
    "CostDefinition",
    "TuningScenario",
    "scenario_set",
    "Evaluator",
    "Evaluation",
]


def __getattr__(name: str) -> object:
    """The deprecated name ``Scenario`` of :class:`TuningScenario` (warns)."""
    if name == "Scenario":
        from .scenarios import _renamed_scenario

        return _renamed_scenario(stacklevel=2)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
