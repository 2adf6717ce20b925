"""Closed-loop simulation of a design on a plant: one run type (:class:`ClosedLoopRun`) for every simulator.

The apparatus (drive, encoders, estimators, plant backends) is :mod:`swingup.simulation.apparatus`.
"""

from .ideal import SimulationResult, simulate
from .result import ApparatusCriteria, ClosedLoopRun, Outcome, SuccessCriteria, judge

__all__ = [
    "simulate",
    "ClosedLoopRun",
    "SimulationResult",
    "SuccessCriteria",
    "ApparatusCriteria",
    "Outcome",
    "judge",
]
