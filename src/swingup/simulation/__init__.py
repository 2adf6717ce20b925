"""Closed-loop simulation of a design on a plant."""

from .ideal import SimulationResult, SuccessCriteria, closed_loop_step_function, simulate

__all__ = ["simulate", "SimulationResult", "SuccessCriteria", "closed_loop_step_function"]
