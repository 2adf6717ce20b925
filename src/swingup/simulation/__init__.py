"""Closed-loop simulation of a design on a plant: one run type (:class:`ClosedLoopRun`) for every simulator."""

from .ideal import SimulationResult, closed_loop_step_function, simulate
from .result import ApparatusCriteria, ClosedLoopRun, Outcome, SuccessCriteria, judge

__all__ = [
    "simulate",
    "ClosedLoopRun",
    "Outcome",
    "judge",
    "SimulationResult",
    "SuccessCriteria",
    "ApparatusCriteria",
    "closed_loop_step_function",
]
