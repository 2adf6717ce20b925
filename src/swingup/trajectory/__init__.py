"""Trajectory generation: the feed-forward reference of the 2-DOF structure."""

from .collocation import CollocationOptions, solve_transition
from .problem import TransitionProblem, paper_problem
from .reference import HermiteSimpsonReference, Reference, SampledReference, uniform_grid
from .refine import DefectReport, dense_defect_report, refine_mesh
from .robust import Attempt, RobustOptions, RobustTrajectory, SolveReport, solve_robust
from .trajectory import SolveStats, Trajectory
from .transitions import equilibrium_transition, link_state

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
    "solve_robust",
    "RobustOptions",
    "RobustTrajectory",
    "SolveReport",
    "Attempt",
    "DefectReport",
    "dense_defect_report",
    "refine_mesh",
    "equilibrium_transition",
    "link_state",
]
