"""Trajectory generation: the feed-forward reference of the 2-DOF structure.

The layer: :mod:`~swingup.trajectory.problem` (what to solve), :mod:`~swingup.trajectory.reference`
(the :class:`Reference` protocol), :mod:`~swingup.trajectory.result` (:class:`Trajectory`),
:mod:`~swingup.trajectory.transcription` (the :class:`Transcription` protocol, its registry and one
module per method), :mod:`~swingup.trajectory.nlp` (what the methods share),
:mod:`~swingup.trajectory.retry` and :mod:`~swingup.trajectory.refine` (retries, continuation and
refinement, written against the protocol), :mod:`~swingup.trajectory.multistart` (every local
optimum from many starts, the best kept), :mod:`~swingup.trajectory.min_time` (the shortest
horizon), :mod:`~swingup.trajectory.ensemble` (one input for several parameter draws).
"""

from .ensemble import EnsembleFeedback, EnsembleOptions, EnsembleTrajectory, solve_ensemble
from .min_time import MinTimeOptions, MinTimeResult, solve_min_time
from .multistart import CRITERIA, LocalOptimum, MultiStartOptions, MultiStartReport, register_criterion
from .problem import TransitionProblem, paper_problem
from .reference import Reference, SampledReference
from .result import SolveStats, Trajectory
from .retry import RetryOptions, RobustOptions, RobustTrajectory, solve_robust
from .transcription import (
    TRANSCRIPTIONS,
    Transcription,
    TranscriptionOptions,
    get_transcription,
    register_transcription,
)
from .transcription.hermite_simpson import CollocationOptions, HermiteSimpsonReference, solve_transition
from .transcription.lgr import LGROptions, LGRReference
from .transcription.multiple_shooting import ShootingOptions, ShootingReference

__all__ = [
    # the problem and its solution
    "TransitionProblem",
    "paper_problem",
    "solve_transition",
    "CollocationOptions",
    "LGROptions",
    "Trajectory",
    "SolveStats",
    # references
    "Reference",
    "SampledReference",
    "HermiteSimpsonReference",
    "ShootingOptions",
    "ShootingReference",
    "LGRReference",
    # transcriptions: the protocol and its registry
    "Transcription",
    "TranscriptionOptions",
    "TRANSCRIPTIONS",
    "register_transcription",
    "get_transcription",
    # retries, continuation and refinement
    "solve_robust",
    "RetryOptions",
    "RobustOptions",
    "RobustTrajectory",
    # multi-start: every local optimum, the best kept
    "MultiStartOptions",
    "MultiStartReport",
    "LocalOptimum",
    "CRITERIA",
    "register_criterion",
    # minimum time
    "solve_min_time",
    "MinTimeOptions",
    "MinTimeResult",
    # ensemble (scenario) optimisation: one input for several parameter draws
    "solve_ensemble",
    "EnsembleOptions",
    "EnsembleFeedback",
    "EnsembleTrajectory",
]
