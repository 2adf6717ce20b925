"""Optimal choice of the diagonal ``Q`` and ``R`` weights by global search (the paper's Table 1).

* :mod:`~swingup.tuning.cost`: the cost of eq. (23) on a closed-loop run, its definition and parts;
* :mod:`~swingup.tuning.scenarios`: what a candidate is simulated on, :class:`TuningScenario`
  (initial offset, mismatch, a hook for other plant models);
* :mod:`~swingup.tuning.evaluator`: one evaluation (TV-LQR + closed loop) with failure penalties;
* :mod:`~swingup.tuning.backends`: serial, process-pool and Dask execution;
* :mod:`~swingup.tuning.search`: the weight space, the search methods, :func:`tune` and :func:`table_1`;
* :mod:`~swingup.viz.tuning`: Table 1 as CSV and Markdown, the convergence plot.
"""

from .backends import DaskBackend, ProcessBackend, SerialBackend, make_backend
from .cost import DEFAULT_ENERGY_WEIGHT, CostDefinition, CostParts, closed_loop_cost, mean_parts
from .evaluator import FAILURE_KINDS, Evaluation, Evaluator, GainSweep
from .scenarios import SCENARIO_SETS, TuningScenario, scenario_set
from .search import METHODS, VARIANTS, SearchOptions, Table1, TuningResult, WeightSpace, table_1, tune, weight_names

__all__ = [
    "CostDefinition",
    "CostParts",
    "closed_loop_cost",
    "mean_parts",
    "DEFAULT_ENERGY_WEIGHT",
    "TuningScenario",
    "SCENARIO_SETS",
    "scenario_set",
    "Evaluator",
    "Evaluation",
    "GainSweep",
    "FAILURE_KINDS",
    "SerialBackend",
    "ProcessBackend",
    "DaskBackend",
    "make_backend",
    "WeightSpace",
    "SearchOptions",
    "TuningResult",
    "Table1",
    "tune",
    "table_1",
    "weight_names",
    "VARIANTS",
    "METHODS",
]


def __getattr__(name: str) -> object:
    """The deprecated name ``Scenario`` of :class:`TuningScenario` (warns)."""
    if name == "Scenario":
        from .scenarios import _renamed_scenario

        return _renamed_scenario(stacklevel=2)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
