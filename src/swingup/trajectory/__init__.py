"""Trajectory generation: the feed-forward reference of the 2-DOF structure."""

from .problem import TransitionProblem, paper_problem
from .reference import HermiteSimpsonReference, Reference, SampledReference
from .refine import DefectReport, dense_defect_report, refine_mesh
from .result import SolveStats, Trajectory
from .retry import Attempt, RobustOptions, RobustTrajectory, SolveReport, solve_robust
from .transcription.hermite_simpson import CollocationOptions, solve_transition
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
