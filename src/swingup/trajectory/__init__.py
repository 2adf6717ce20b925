"""Trajectory generation: the feed-forward reference of the 2-DOF structure."""

from .collocation import CollocationOptions, solve_transition
from .problem import TransitionProblem, paper_problem
from .reference import HermiteSimpsonReference, Reference, SampledReference, uniform_grid
from .trajectory import SolveStats, Trajectory

__all__ = [
    "TransitionProblem",
    "paper_problem",
    "CollocationOptions",
    "solve_transition",
    "Trajectory",
    "SolveStats",
    "Reference",
    "SampledReference",
    "HermiteSimpsonReference",
    "uniform_grid",
]
